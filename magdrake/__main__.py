"""``python -m magdrake``: the command line (:mod:`magdrake.cli`)."""
import sys

from .cli import main

sys.exit(main())

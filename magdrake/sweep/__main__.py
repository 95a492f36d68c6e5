"""``python -m magdrake.sweep STUDY ...``: the same as ``magdrake sweep STUDY ...``."""
import sys

from .cli import sweep_main

sys.exit(sweep_main(sys.argv[1:]))

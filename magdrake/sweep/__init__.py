"""Design-study execution: parameter sweeps and optimisation, serial or on Dask.

``magdrake sweep STUDY [--workers N [--host HOST] | --scheduler ADDRESS] [--out DIR] [--resume]``

Every variant is an independent simulation: the worker receives the base scenario as YAML
*text* with ``--set`` overrides (Drake objects do not pickle), applies and validates them
(:func:`magdrake.scenario_io.parse_scenario_text`), runs :func:`magdrake.runner.run_scenario`
into its own run folder ``runs/<variant_id>/`` and returns one row.  Rows go to
``results.csv`` (appended and fsync'ed as each variant finishes: the journal an interrupted sweep
resumes from) and ``results.parquet`` (rewritten at most once a second and at the end).

Statuses: ``ok``, ``diverged``, ``failed`` (from the run), ``invalid`` (the override or the
resulting scenario does not validate, or the scenario cannot be built; the message says why) and
``crashed`` (the worker process died or the task raised outside the run).  None aborts the
sweep; ``--resume`` skips every variant whose id already has a row, except ``crashed`` ones and
those whose run folder does not back up their row (:func:`verify_resumed_rows`; one line each).
A damaged ``results.csv`` or ``sweep.json`` is a :class:`SweepError` naming the file.

Executors: ``--workers 0`` runs serially in this process; ``--workers N`` (default: one per
core) starts a local Dask cluster of N worker processes with one thread each, every listening
socket (scheduler, workers, nannies, dashboard) on 127.0.0.1 unless ``--host`` names another
address (with a warning: the cluster is then reachable from the network); ``--scheduler
ADDRESS`` connects to an existing scheduler.

A study with an ``objective`` runs ``scipy.optimize.differential_evolution`` instead of the
sampling design; its ``workers=`` map function evaluates each generation as one batch through
the same executor (``updating='deferred'``), and every evaluation is recorded as a row
(``source`` = optimizer, ``batch`` = generation).  Constraints are handled by penalties
(Deb's feasibility rule as a scalar, Deb, Comput. Methods Appl. Mech. Eng. 186 (2000)):
feasible rows have energy sign * objective, infeasible ones INFEASIBLE * (1 + relative
violation), rows without a usable objective FAILED_ENERGY.

Modules: :mod:`.tasks` (the worker side), :mod:`.executors`, :mod:`.results` (the store),
:mod:`.resume`, :mod:`.driver` (:func:`run_sweep`), :mod:`.optimisation`, :mod:`.cli`.
"""

from .cli import make_sweep_parser, sweep_main
from .driver import SweepSummary, run_sweep
from .errors import SweepError
from .executors import open_executor
from .results import ResultsStore, load_results

__all__ = ["SweepError", "SweepSummary", "ResultsStore", "load_results", "make_sweep_parser", "open_executor",
           "run_sweep", "sweep_main"]

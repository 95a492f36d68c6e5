"""``magdrake sweep`` (and ``python -m magdrake.sweep``): the command line."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..study import StudyError, bundled_studies, load_study
from .driver import run_sweep
from .errors import SweepError
from .executors import check_listen_host
from .results import load_results


def make_sweep_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="magdrake sweep", description="Run a design study: every variant an "
                                "independent simulation, serially, on a local Dask cluster or on a scheduler.")
    p.add_argument("study", nargs="?", help="bundled study name or study YAML path")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", type=int, metavar="N",
                   help="local Dask cluster of N worker processes (default: one per core; 0: serial in this process)")
    g.add_argument("--scheduler", metavar="ADDRESS",
                   help="an existing Dask scheduler, e.g. tcp://10.0.0.5:8786 (its workers need magdrake installed)")
    p.add_argument("--host", metavar="HOST",
                   help="listen address of the local Dask cluster (scheduler, workers, nannies, dashboard; "
                        "default 127.0.0.1, loopback only). Anything else makes the cluster reachable from "
                        "the network, without authentication")
    p.add_argument("--out", help="results folder (default: sweeps/<study name>)")
    p.add_argument("--resume", action="store_true", help="continue the results in --out, skipping finished variants")
    p.add_argument("--set", action="append", default=[], metavar="PATH=VALUE",
                   help="extra override of the base scenario for every variant (repeatable)")
    p.add_argument("--no-plots", action="store_true", help="do not write plots/ at the end")
    p.add_argument("--list", action="store_true", help="list the bundled studies")
    p.add_argument("--quiet", action="store_true", help="print only the summary")
    return p


def sweep_main(argv=None) -> int:
    """``magdrake sweep`` (``argv`` without the word 'sweep'); exit 0 when the sweep completed
    (individual variants may have failed: they are rows), 2 on a user error, 130 on interrupt."""
    from ..scenario_io import ScenarioError

    args = make_sweep_parser().parse_args(argv)
    if args.list:
        items = bundled_studies()
        width = max((len(n) for n in items), default=0)
        for name, desc in items.items():
            print(f"{name.ljust(width)}  {desc}")
        return 0
    if not args.study:
        print("magdrake sweep: error: name a study (or --list)", file=sys.stderr)
        return 2
    if args.workers is not None and args.workers < 0:
        print("magdrake sweep: error: --workers must be >= 0", file=sys.stderr)
        return 2
    if args.host is not None and (args.scheduler or args.workers == 0):
        print("magdrake sweep: error: --host applies to the local Dask cluster only (not with --scheduler "
              "or --workers 0)", file=sys.stderr)
        return 2
    log = (lambda *a, **k: None) if args.quiet else (lambda msg: print(msg, flush=True))
    try:
        if args.host is not None and not check_listen_host(args.host):
            print(f"magdrake sweep: warning: --host {args.host}: the local Dask cluster (scheduler, workers, "
                  f"nannies, dashboard) listens on {args.host} and is reachable from the network; Dask has "
                  f"no authentication by default", file=sys.stderr, flush=True)
        study = load_study(args.study)
        out = Path(args.out) if args.out else Path("sweeps") / study.name
        summary = run_sweep(study, out, workers=args.workers, scheduler=args.scheduler, resume=args.resume,
                            extra_overrides=args.set, log=log, host=args.host)
    except (SweepError, StudyError, ScenarioError, ValueError, FileNotFoundError, OSError) as exc:
        print(f"magdrake sweep: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("magdrake sweep: interrupted; finished rows are in results.csv / results.parquet, "
              "continue with --resume", file=sys.stderr)
        return 130
    counts = ", ".join(f"{n} {s}" for s, n in sorted(summary.statuses.items())) or "no rows"
    print(f"{study.name}: {summary.executed} run, {summary.skipped} skipped; rows: {counts}; "
          f"in {summary.wall_time_s:.1f} s on {summary.executor or 'nothing (all done)'}")
    if summary.optimum:
        o = summary.optimum
        print(f"  optimum: {o['variant_id']} {o['params']} -> {o['objective']} = {o['objective_value']} "
              f"({'feasible' if o['feasible'] else 'INFEASIBLE'}; {o['nfev']} evaluations, {o['message']})")
    if not args.no_plots:
        try:
            from ..analysis.sweep_plots import write_sweep_plots

            files = write_sweep_plots(load_results(out), study, out / "plots")
            if files:
                print(f"  plots: {', '.join(str(f) for f in files)}")
        except Exception as exc:  # plots are a convenience; never fail a finished sweep over them
            print(f"  (plots skipped: {type(exc).__name__}: {exc})")
    print(f"results: {out / 'results.parquet'}, {out / 'results.csv'}")
    return 0

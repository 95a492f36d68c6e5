"""Real-time factor of the bundled scenarios against their Drake-only bound, headless, in one run.

Usage: python benchmarks/scenarios.py [--duration S] [--repeat N] [--no-bound] [NAME ...]
       python benchmarks/scenarios.py --start-only [--before TREE] [--repeat N] [NAME ...]

For each scenario (default: every bundled one), side by side in one process:

* ``RTFcpu``: simulated time / process CPU time of the simulation loop (``Simulator.AdvanceTo``;
  the issue-16 measure, steadier than wall time when other jobs share the machine);
* ``RTF``: simulated time / wall time of the loop;
* ``ratio``: Drake's share of a step, from the instrumented run of ``benchmarks/step_breakdown.py``
  (Drake = instrumented wall - Python self time of every callback and ``InputPort.Eval``, the
  low end of that script's bound), as a share of that same run's wall time, so that load from
  other jobs scales both alike (issue 16 goal: >= 0.75, i.e. Python at most 25 % of a step);
* ``bound``: the Drake-only bound in CPU terms, RTFcpu / ratio (the RTFcpu if every Python
  system cost nothing); ``RTFcpu / bound`` is the ratio;
* ``build s``: the runner's ``build_time_s`` (diagram build, initial conditions, Initialize) of
  the first run of the scenario (a cold start-up cache, magdrake.models.cache, unless an earlier
  scenario or run filled it) and ``build2`` that of the second (instrumented) run, warm;
* ``first s``: start to first step, warm: loading the scenario file + ``build2`` + one plant step
  (the loop's mean wall time per step).  The process's import time (pydrake, magdrake) is printed
  once above the table; a fresh ``magdrake run`` pays it too.
* ``goal``: the issue-16 RTFcpu goal of the scenario and whether it is met.

``--no-bound`` skips the instrumented run (half the time; ratio not printed).  ``--repeat`` keeps
the fastest plain and instrumented run per scenario.

``--start-only`` skips the loop: start to first step of fresh processes
(``benchmarks/startup_probe.py``: interpreter start, imports, scenario file, build, Simulator and
Initialize, one plant step), cold (an empty start-up cache) and warm (the cache the cold run
filled), wall and process CPU seconds, and the warm run's slowest build stages.  With ``--before
TREE`` (e.g. ``/work/baseline``) the same probe runs on that tree too, alternately with this one,
each with its own empty cache: before/after side by side.  ``--repeat`` keeps the fastest warm run.
"""
from __future__ import annotations

import time

_T_IMPORT0 = time.perf_counter()

import argparse  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
from pathlib import Path  # noqa: E402

from magdrake.runner import run_scenario  # noqa: E402
from magdrake.scenario import ContinuumRobot  # noqa: E402
from magdrake.scenario_io import bundled_scenarios, load_scenario  # noqa: E402

try:  # the CPU clock around Simulator.AdvanceTo and the instrumented run of step_breakdown.py
    from bench_common import DEFAULT_GOAL, RTF_GOALS, CpuClock
    from step_breakdown import measure
except ImportError:  # pragma: no cover - imported as benchmarks.scenarios
    from benchmarks.bench_common import DEFAULT_GOAL, RTF_GOALS, CpuClock
    from benchmarks.step_breakdown import measure

_T_IMPORT = time.perf_counter() - _T_IMPORT0


def plain_run(name: str, duration: float, tmp: Path) -> dict:
    """One uninstrumented run: metrics plus ``load_s`` and ``simulate_cpu_time_s``."""
    t0 = time.perf_counter()
    s = load_scenario(name, [f"simulation.duration={duration}"])
    load_s = time.perf_counter() - t0
    with CpuClock() as clock:
        m = run_scenario(s, tmp / name)
    m["load_s"] = load_s
    m["simulate_cpu_time_s"] = clock.cpu
    m["time_step_s"] = s.plant_config.time_step
    m["segments"] = ",".join(str(r.n_segments) for r in s.robots if isinstance(r, ContinuumRobot)) or "-"
    return m


_PROBE = Path(__file__).resolve().parent / "startup_probe.py"


def probe(name: str, tree: Path, cache: Path) -> dict:
    """``startup_probe.py`` on ``name`` in a fresh process importing magdrake from ``tree``."""
    env = dict(os.environ, MAGDRAKE_CACHE_DIR=str(cache), PYTHONPATH=str(tree))
    r = subprocess.run([sys.executable, str(_PROBE), name], cwd=str(tree), env=env, capture_output=True, text=True)
    lines = [x for x in r.stdout.splitlines() if x.startswith("{")]
    if r.returncode or not lines:
        raise RuntimeError(f"startup probe of {name} in {tree} failed:\n{r.stderr[-2000:]}")
    return json.loads(lines[-1])


def start_only(names, trees: dict, repeat: int) -> None:
    """Cold and warm start to first step per scenario and tree (see the module docstring)."""
    print(f"{'scenario':30s} {'tree':>6s} {'cold':>6s} {'cpu':>6s} {'warm':>6s} {'cpu':>6s} {'import':>6s} "
          f"{'build':>6s} {'init':>6s}  slowest warm stages (wall s)")
    print(f"{'':30s} {'':>6s} {'s':>6s} {'s':>6s} {'s':>6s} {'s':>6s} {'s':>6s} {'s':>6s} {'s':>6s}")
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            for label, tree in trees.items():
                cache = Path(tmp) / f"{label}-{name}"
                cold = probe(name, tree, cache)
                warm = min((probe(name, tree, cache) for _ in range(max(repeat, 1))), key=lambda m: m["total_cpu"])
                st = sorted(warm["stages"].items(), key=lambda kv: -kv[1])[:2]
                print(f"{name:30s} {label:>6s} {cold['total']:6.2f} {cold['total_cpu']:6.2f} {warm['total']:6.2f} "
                      f"{warm['total_cpu']:6.2f} {warm['imports']:6.2f} {warm['build']:6.2f} {warm['init']:6.2f}  "
                      + "; ".join(f"{k.split(' (')[0]} {v:.2f}" for k, v in st), flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", help="scenarios (default: every bundled scenario)")
    ap.add_argument("--duration", type=float, default=4.0, help="simulated seconds per scenario")
    ap.add_argument("--repeat", type=int, default=1, help="runs per scenario (fastest kept)")
    ap.add_argument("--no-bound", action="store_true", help="skip the instrumented run (no bound, no ratio)")
    ap.add_argument("--start-only", action="store_true", help="start to first step only (cold and warm), no loop")
    ap.add_argument("--before", type=Path, default=None, help="with --start-only: also this tree (before)")
    args = ap.parse_args(argv)
    names = args.names or sorted(bundled_scenarios())
    if args.start_only:
        here = Path(__file__).resolve().parents[1]
        trees = {"before": args.before.resolve(), "after": here} if args.before else {"this": here}
        start_only(names, trees, args.repeat)
        return 0
    print(f"imports (pydrake, magdrake): {_T_IMPORT:.2f} s")
    print(f"{'scenario':30s} {'sim s':>5s} {'step':>4s} {'segs':>4s} {'RTFcpu':>6s} {'RTF':>6s} {'bound':>6s} "
          f"{'ratio':>5s} {'build':>6s} {'build2':>6s} {'first':>6s} {'goal':>9s}  status")
    print(f"{'':30s} {'':>5s} {'ms':>4s} {'':>4s} {'':>6s} {'':>6s} {'':>6s} {'':>5s} {'s':>6s} {'s':>6s} {'s':>6s}")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for name in names:
            best = None
            for _ in range(args.repeat):
                m = plain_run(name, args.duration, tmp)
                if best is None or m["simulate_cpu_time_s"] < best["simulate_cpu_time_s"]:
                    best = m
            m = best
            sim = m["sim_time_s"]
            cpu = m["simulate_cpu_time_s"]
            rtf_cpu = sim / cpu if cpu > 0 else float("nan")
            rtf = m["realtime_factor"] or float("nan")
            steps = max(round(sim / m["time_step_s"]), 1)
            step_s = m.get("simulate_wall_time_s", 0.0) / steps
            first = m["load_s"] + m.get("build_time_s", float("nan")) + step_s
            bound = ratio = build2 = float("nan")
            if not args.no_bound:
                r = measure(name, args.duration, args.repeat)
                ratio = r["drake"] / r["wall_inst"] if r["wall_inst"] > 0 else float("nan")
                bound = rtf_cpu / ratio if ratio > 0 else float("inf")
                build2 = r["build_inst"]
                first = m["load_s"] + build2 + step_s
                if best.get("simulate_wall_time_s") and r["wall"] < best["simulate_wall_time_s"]:
                    rtf = r["rtf"]  # the fastest plain run of the two
            g = RTF_GOALS.get(name, DEFAULT_GOAL)
            goal = "-" if g is None else f"{g:g} {'met' if rtf_cpu >= g else 'no'}"
            print(f"{name:30s} {sim:5.2f} {1e3 * m['time_step_s']:4.1f} {m['segments']:>4s} {rtf_cpu:6.2f} "
                  f"{rtf:6.2f} {bound:6.2f} {ratio:5.2f} {m.get('build_time_s', float('nan')):6.2f} {build2:6.2f} "
                  f"{first:6.2f} {goal:>9s}  {m['status']}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Real-time factor of the bundled scenarios, headless, side by side in one run.

Usage: python benchmarks/scenarios.py [--duration S] [NAME ...]

For each scenario: the simulated duration (a --duration override, default 5 s), the plant time
step, the wall time of the simulation loop (excluding the diagram build), the real-time factor
RTF (simulated time / simulation wall time), RTFcpu (simulated time / process CPU time of the
loop: steadier when other jobs share the machine) and the run status.  Goal (issue 3): >= 5x
real time for the capsule scenarios on the 2-core CI machine; the ``goal`` column says whether a
capsule scenario meets it.  ``benchmarks/step_breakdown.py`` shows where a step's time goes and
the Drake-only bound (the RTF if the Python systems cost nothing).
"""
from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from magdrake.runner import run_scenario
from magdrake.scenario_io import bundled_scenarios, load_scenario

try:  # the scenario lists and the CPU clock around Simulator.AdvanceTo, shared with step_breakdown.py
    from bench_common import CAPSULE_SCENARIOS, ROD_SCENARIOS, CpuClock
except ImportError:  # pragma: no cover - run from elsewhere
    from benchmarks.bench_common import CAPSULE_SCENARIOS, ROD_SCENARIOS, CpuClock

GOAL_RTF = 5.0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", help="scenarios (default: the capsule, then the continuum-robot scenarios)")
    ap.add_argument("--duration", type=float, default=5.0, help="simulated seconds per scenario")
    args = ap.parse_args(argv)
    names = args.names or [n for n in CAPSULE_SCENARIOS + ROD_SCENARIOS if n in bundled_scenarios()]
    print(f"{'scenario':32s} {'sim s':>6s} {'step ms':>8s} {'segments':>8s} {'wall s':>8s} {'RTF':>7s} "
          f"{'RTFcpu':>7s} {'goal':>5s}  status")
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            s = load_scenario(name, [f"simulation.duration={args.duration}"])
            if CpuClock is not None:
                with CpuClock() as clock:
                    m = run_scenario(s, Path(tmp) / name)
                rtf_cpu = m["sim_time_s"] / clock.cpu if clock.cpu > 0 else float("nan")
            else:
                m = run_scenario(s, Path(tmp) / name)
                rtf_cpu = float("nan")
            from magdrake.scenario import ContinuumRobot

            segs = ",".join(str(r.n_segments) for r in s.robots if isinstance(r, ContinuumRobot)) or "-"
            rtf = m["realtime_factor"] or 0.0
            goal = ("met" if rtf >= GOAL_RTF else "no") if name in CAPSULE_SCENARIOS else "-"
            print(f"{name:32s} {m['sim_time_s']:6.2f} {1e3 * s.plant_config.time_step:8.2f} {segs:>8s} "
                  f"{m.get('simulate_wall_time_s', float('nan')):8.2f} {rtf:7.2f} {rtf_cpu:7.2f} {goal:>5s}  "
                  f"{m['status']}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Typical wall time of each bundled scenario at its own duration, for ``magdrake list``.

Usage: python benchmarks/scenario_wall_times.py [--probe S] [--write] [NAME ...]

Each scenario runs headless (no report) in this process for min(duration, probe) simulated
seconds (default probe 4 s).  Printed side by side, in wall time and in process CPU time: the
build, the loop, RTF (simulated / loop wall time), RTFcpu (simulated / loop CPU time) and the
estimate for the whole duration, build + loop x duration / probe (exact for the scenarios no
longer than the probe; an extrapolation at the probe's speed otherwise).  The table keeps the
CPU-time estimate: a run is single-threaded, so on an idle machine its wall time is its CPU
time, while on a shared one (6 jobs on 2 cores) the wall time measures the other jobs too.
``--write`` stores the estimates in ``magdrake/scenarios/wall_times.csv``, which ``magdrake
list`` shows; docs/benchmarks.md records a run with its machine.
"""
from __future__ import annotations

import argparse
import csv
import datetime
import os
import platform
import tempfile
import time
from pathlib import Path

from magdrake.runner import run_scenario
from magdrake.scenario_io import bundled_scenarios, load_scenario

TABLE = Path(__file__).resolve().parents[1] / "magdrake" / "scenarios" / "wall_times.csv"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", help="scenarios (default: every bundled one)")
    ap.add_argument("--probe", type=float, default=4.0, help="simulated seconds run per scenario at most")
    ap.add_argument("--write", action="store_true", help=f"write the estimates to {TABLE.name}")
    args = ap.parse_args(argv)
    names = args.names or list(bundled_scenarios())
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
          f"load average {os.getloadavg()[0]:.2f}, {datetime.date.today()}")
    print(f"{'scenario':32s} {'dur s':>6s} {'probe s':>7s} {'build s':>7s} {'loop s':>7s} {'RTF':>6s} "
          f"{'est. wall s':>11s} {'build cpu':>9s} {'loop cpu':>8s} {'RTFcpu':>6s} {'est. cpu s':>10s}  status")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            full = load_scenario(name).simulation.duration
            probe = min(full, args.probe)
            s = load_scenario(name, [f"simulation.duration={probe}"])
            marks = []  # process CPU time at each build stage line; the last ends the build
            cpu0 = time.process_time()
            m = run_scenario(s, Path(tmp) / name, stage=lambda text: marks.append(time.process_time()))
            cpu_end = time.process_time()
            build_cpu = (marks[-1] if marks else cpu0) - cpu0
            loop_cpu = cpu_end - (marks[-1] if marks else cpu0)
            build, loop = m.get("build_time_s") or 0.0, m.get("simulate_wall_time_s") or 0.0
            sim = m.get("sim_time_s") or 0.0
            est = build + loop * full / sim if sim > 0 else float("nan")
            est_cpu = build_cpu + loop_cpu * full / sim if sim > 0 else float("nan")
            rtf = sim / loop if loop > 0 else float("nan")
            rtf_cpu = sim / loop_cpu if loop_cpu > 0 else float("nan")
            print(f"{name:32s} {full:6.1f} {probe:7.1f} {build:7.1f} {loop:7.1f} {rtf:6.2f} {est:11.0f} "
                  f"{build_cpu:9.1f} {loop_cpu:8.1f} {rtf_cpu:6.2f} {est_cpu:10.0f}  {m['status']}", flush=True)
            rows.append({"scenario": name, "duration_s": full, "probe_s": probe, "build_cpu_s": round(build_cpu, 1),
                         "loop_cpu_s": round(loop_cpu, 1),
                         "typical_wall_s": round(est_cpu) if est_cpu == est_cpu else ""})
    if args.write:
        with open(TABLE, "w", newline="") as f:
            f.write(f"# magdrake list: typical wall time (benchmarks/scenario_wall_times.py, {datetime.date.today()}, "
                    f"{platform.machine()} {os.cpu_count()} cores; see docs/benchmarks.md)\n")
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
        print(f"wrote {TABLE}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

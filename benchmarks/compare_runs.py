"""Before/after check of a change: the same scenarios run with two source trees, side by side.

Usage: python benchmarks/compare_runs.py --before TREE [--after TREE] [--duration S] [NAME ...]

Each scenario runs over its FULL duration (unless ``--duration`` shortens it, for a quick look
only) once with ``PYTHONPATH=<before tree>`` and once with the after tree (default: this
checkout), alternately, in fresh processes; each worker times the simulation loop's CPU
(``Simulator.AdvanceTo``, bench_common.CpuClock) and writes ``metrics.json``.  The script then
checks issue 16's rules on the two ``metrics.json``:

* per robot, ``position_rms_m`` within 5 % (relative) of the before run;
* every ``*contact_force*`` metric within 10 %;
* ``collision_count``, ``targets_reached``/``n_targets_reached`` and the status identical;
* the event lists identical (kind, detail, time to 1 us);

and prints RTFcpu before and after (measured in the same run of this script) with the check
result per scenario.  Exit status 1 when any check fails.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent


def worker(name: str, out: str, duration: float | None) -> int:
    """Run one scenario in this process (PYTHONPATH selects the tree); write metrics.json and cpu.json."""
    sys.path.insert(0, str(HERE))
    from bench_common import CpuClock
    from magdrake.runner import run_scenario
    from magdrake.scenario_io import load_scenario

    s = load_scenario(name, [] if duration is None else [f"simulation.duration={duration}"])
    with CpuClock() as clock:
        m = run_scenario(s, Path(out))
    Path(out, "cpu.json").write_text(json.dumps({"simulate_cpu_time_s": clock.cpu,
                                                 "build_time_s": m.get("build_time_s")}))
    return 0


def run_tree(tree: Path, name: str, out: Path, duration: float | None) -> tuple[dict, dict]:
    env = dict(os.environ, PYTHONPATH=str(tree))
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", name, str(out)]
    if duration is not None:
        cmd += ["--duration", str(duration)]
    subprocess.run(cmd, env=env, check=True, cwd=str(tree), stdout=subprocess.DEVNULL)
    return (json.loads((out / "metrics.json").read_text()), json.loads((out / "cpu.json").read_text()))


def _walk(d, prefix=""):
    if isinstance(d, dict):
        for k, v in d.items():
            yield from _walk(v, f"{prefix}.{k}" if prefix else k)
    else:
        yield prefix, d


def compare(before: dict, after: dict) -> list[str]:
    """Rule violations of ``after`` against ``before`` (empty: the results stay)."""
    bad = []
    if before["status"] != after["status"]:
        bad.append(f"status {before['status']} -> {after['status']}")
    a = dict(_walk(after.get("robots", {})))
    for key, vb in _walk(before.get("robots", {})):
        va = a.get(key)
        leaf = key.rsplit(".", 1)[-1]
        if leaf == "position_rms_m" or "contact_force" in leaf:
            tol = 0.05 if leaf == "position_rms_m" else 0.10
            if vb is None or va is None:
                if (vb is None) != (va is None):
                    bad.append(f"{key}: {vb} -> {va}")
                continue
            if abs(va - vb) > tol * abs(vb) + 1e-12:
                bad.append(f"{key}: {vb:.6g} -> {va:.6g} ({100 * (va - vb) / vb:+.1f} %, limit {100 * tol:.0f} %)")
        elif leaf in ("collision_count", "targets_reached", "n_targets_reached") and va != vb:
            bad.append(f"{key}: {vb} -> {va}")

    def ev(m):
        return [(e.get("kind"), e.get("detail"), round(float(e.get("time", 0.0)), 6)) for e in m.get("events", [])]

    eb, ea = ev(before), ev(after)
    if eb != ea:
        diff = [x for x in eb if x not in ea][:2] + [x for x in ea if x not in eb][:2]
        bad.append(f"events differ ({len(eb)} -> {len(ea)}): {diff}")
    return bad


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*")
    ap.add_argument("--before", type=Path, help="source tree of the code before the change")
    ap.add_argument("--after", type=Path, default=HERE.parent, help="source tree after (default: this checkout)")
    ap.add_argument("--duration", type=float, default=None, help="simulated seconds (default: each scenario's own)")
    ap.add_argument("--worker", nargs=2, metavar=("NAME", "OUT"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        return worker(args.worker[0], args.worker[1], args.duration)
    if args.before is None or not args.names:
        ap.error("give --before TREE and at least one scenario name")
    failed = False
    print(f"{'scenario':30s} {'sim s':>6s} {'RTFcpu before':>13s} {'after':>6s} {'x':>5s} "
          f"{'build before':>12s} {'after':>6s}  check")
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.names:
            mb, cb = run_tree(args.before.resolve(), name, Path(tmp) / f"{name}-before", args.duration)
            ma, ca = run_tree(args.after.resolve(), name, Path(tmp) / f"{name}-after", args.duration)
            rb = mb["sim_time_s"] / cb["simulate_cpu_time_s"]
            ra = ma["sim_time_s"] / ca["simulate_cpu_time_s"]
            bad = compare(mb, ma)
            failed |= bool(bad)
            print(f"{name:30s} {ma['sim_time_s']:6.2f} {rb:13.2f} {ra:6.2f} {ra / rb:5.2f} "
                  f"{cb['build_time_s'] or float('nan'):12.2f} {ca['build_time_s'] or float('nan'):6.2f}  "
                  f"{'same results' if not bad else 'DIFFERENT: ' + '; '.join(bad)}", flush=True)
            for side, m in (("before", mb), ("after", ma)):
                rob = {r: {k: v for k, v in d.items() if k in ("position_rms_m", "max_contact_force_N",
                                                              "mean_contact_force_N", "collision_count")}
                       for r, d in m.get("robots", {}).items() if isinstance(d, dict)}
                print(f"    {side:6s} {json.dumps(rob)}  events {len(m.get('events', []))}")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())

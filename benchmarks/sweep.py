"""Wall time of one design sweep, serial and on a local Dask cluster, side by side.

Usage: python benchmarks/sweep.py [--variants 8] [--duration 0.7] [--workers 2] [--repeats 1]

The sweep: ``--variants`` variants of demo_capsule_helmholtz (Helmholtz current x capsule moment;
each an independent simulation of ``--duration`` s, about 1-2 s of wall time), run
(a) serially in this process (``--workers 0``) and (b) on a local Dask cluster of ``--workers``
processes x 1 thread.  Both are warmed first (one throw-away variant each: imports and Drake's
first-run costs), so the timed sweeps compare like with like; the cluster start-up (processes,
imports) is reported separately.  The timed sweeps alternate serial / Dask ``--repeats`` times
and the best of each is reported (the machine may be shared with other jobs).  Goal (issue 8): speed-up >= 1.8x with 2 workers on 2 cores.
"""
from __future__ import annotations

import argparse
import os
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np

from magdrake.study import parse_study_text
from magdrake.sweep import open_executor, run_sweep


def study_text(n: int, duration: float, offset: float = 0.0) -> str:
    currents = ", ".join(f"{c:.4g}" for c in np.linspace(1.0, 4.0, n) + offset)
    return textwrap.dedent(f"""
        name: bench
        base: demo_capsule_helmholtz
        overrides: ["simulation.duration={duration}"]
        parameters:
        - path: "actuators[0].currents[0]"
          values: [{currents}]
        metrics: [robots.capsule.orientation_rms_deg, realtime_factor]
    """)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variants", type=int, default=8)
    ap.add_argument("--duration", type=float, default=0.7, help="simulated seconds per variant")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3, help="timed sweeps per executor, interleaved (best is kept)")
    args = ap.parse_args(argv)
    quiet = lambda *_: None  # noqa: E731
    load = os.getloadavg()[0]
    serial, parallel = [], []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        warm = parse_study_text(study_text(1, args.duration, offset=0.5), "warm-up")

        def timed(label, r, **kw):
            study = parse_study_text(study_text(args.variants, args.duration), "bench")
            t0 = time.perf_counter()
            s = run_sweep(study, tmp / f"{label}-{r}", log=quiet, **kw)
            assert s.statuses == {"ok": args.variants}, s.statuses
            return time.perf_counter() - t0

        t0 = time.perf_counter()
        with open_executor(workers=args.workers, out_dir=tmp, log=quiet) as ex:
            startup = time.perf_counter() - t0
            run_sweep(warm, tmp / "warm-serial", workers=0, log=quiet)
            run_sweep(warm, tmp / "warm-dask", client=ex.client, log=quiet)
            for r in range(args.repeats):  # interleaved, so that load from other jobs hits both
                serial.append(timed("serial", r, workers=0))
                parallel.append(timed("dask", r, client=ex.client))
            desc = ex.description
    runs = lambda xs: ", ".join(f"{x:.2f}" for x in xs)  # noqa: E731
    print(f"serial runs: {runs(serial)} s; Dask runs: {runs(parallel)} s; "
          f"speed-up per repeat: {runs([a / b for a, b in zip(serial, parallel)])}")
    serial, parallel = min(serial), min(parallel)
    print(f"sweep of {args.variants} variants x {args.duration} s simulated (demo_capsule_helmholtz); "
          f"{os.cpu_count()} cores, load average {load:.2f} at start")
    print(f"{'executor':44s} {'wall s':>8s} {'per variant s':>14s} {'speed-up':>9s}")
    print(f"{'serial (this process)':44s} {serial:8.2f} {serial / args.variants:14.2f} {1.0:9.2f}")
    print(f"{f'Dask local cluster, {args.workers} workers x 1 thread':44s} {parallel:8.2f} "
          f"{parallel / args.variants:14.2f} {serial / parallel:9.2f}")
    print(f"cluster start-up (processes + imports, once per sweep): {startup:.2f} s; "
          f"speed-up including it: {serial / (parallel + startup):.2f}x")
    print(f"({desc})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Wall time of one design sweep, serial and on a local Dask cluster, side by side.

Usage: python benchmarks/sweep.py [--variants 8] [--duration 2.0] [--workers 2] [--repeats 3]

The sweep: ``--variants`` variants of demo_capsule_helmholtz (Helmholtz current x capsule moment;
each an independent simulation of ``--duration`` s, about 1-2 s of wall time), run
(a) serially in this process (``--workers 0``) and (b) on a local Dask cluster of ``--workers``
processes x 1 thread.  Both are warmed first (one throw-away variant each: imports and Drake's
first-run costs), so the timed sweeps compare like with like; the cluster start-up (processes,
imports) is reported separately.  The timed sweeps alternate serial / Dask ``--repeats`` times;
each is printed with the CPU load other processes put on the machine meanwhile, and the pairs
during which other processes used at most QUIET_CORES cores are summarised (the machine may be
shared with other jobs).  Goal (issue 8): speed-up >= 1.8x with 2 workers on 2 cores.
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


QUIET_CORES = 0.15  # a timed sweep counts as quiet when other processes used at most this many cores


class ForeignLoad:
    """CPU cores used by *other* processes during a timed block: (busy CPU time of the machine -
    CPU time of this process and its children, e.g. the Dask workers) / wall time.  A figure
    taken while other jobs ran (foreign load well above 0) understates the speed-up."""

    def __init__(self):
        import psutil  # installed with distributed

        self.psutil = psutil

    def _snap(self):
        t = self.psutil.cpu_times()
        busy = sum(t) - t.idle - getattr(t, "iowait", 0.0)
        me = self.psutil.Process()
        ours = 0.0
        for p in [me] + me.children(recursive=True):
            try:
                c = p.cpu_times()
                ours += c.user + c.system
            except self.psutil.Error:
                pass
        return busy, ours, time.perf_counter()

    def __enter__(self):
        self.start = self._snap()
        return self

    def __exit__(self, *exc):
        b1, o1, t1 = self._snap()
        b0, o0, t0 = self.start
        self.wall = t1 - t0
        self.cores = max(0.0, ((b1 - b0) - (o1 - o0)) / self.wall)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variants", type=int, default=8)
    ap.add_argument("--duration", type=float, default=2.0, help="simulated seconds per variant")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3, help="serial/Dask pairs, interleaved")
    args = ap.parse_args(argv)
    quiet = lambda *_: None  # noqa: E731
    pairs = []  # (serial wall, serial foreign load, dask wall, dask foreign load)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        warm = parse_study_text(study_text(1, args.duration, offset=0.5), "warm-up")

        def timed(label, r, **kw):
            study = parse_study_text(study_text(args.variants, args.duration), "bench")
            with ForeignLoad() as fl:
                s = run_sweep(study, tmp / f"{label}-{r}", log=quiet, **kw)
            assert s.statuses == {"ok": args.variants}, s.statuses
            return fl.wall, fl.cores

        t0 = time.perf_counter()
        with open_executor(workers=args.workers, out_dir=tmp, log=quiet) as ex:
            startup = time.perf_counter() - t0
            run_sweep(warm, tmp / "warm-serial", workers=0, log=quiet)
            run_sweep(warm, tmp / "warm-dask", client=ex.client, log=quiet)
            for r in range(args.repeats):  # interleaved, so that load from other jobs hits both
                pairs.append(timed("serial", r, workers=0) + timed("dask", r, client=ex.client))
            desc = ex.description
    print(f"sweep of {args.variants} variants x {args.duration} s simulated (demo_capsule_helmholtz), "
          f"{os.cpu_count()} cores; foreign load = cores used by other processes meanwhile")
    print(f"{'repeat':>6s} {'serial s':>9s} {'(foreign)':>9s} {f'Dask {args.workers}w s':>10s} {'(foreign)':>9s} "
          f"{'speed-up':>9s}")
    for r, (s_w, s_l, d_w, d_l) in enumerate(pairs):
        print(f"{r:6d} {s_w:9.2f} {s_l:9.2f} {d_w:10.2f} {d_l:9.2f} {s_w / d_w:9.2f}")
    quiet = [p for p in pairs if max(p[1], p[3]) <= QUIET_CORES]
    if not quiet:
        print(f"no pair ran on a quiet machine (foreign load <= {QUIET_CORES} cores in both): the speed-ups "
              f"above are distorted by other jobs; run again when the machine is idle")
    for s_w, s_l, d_w, d_l in quiet:
        print(f"quiet pair: serial {s_w:.2f} s ({s_w / args.variants:.2f} s per variant), Dask {d_w:.2f} s "
              f"({d_w / args.variants:.2f} s per variant): speed-up {s_w / d_w:.2f}x; with the cluster start-up "
              f"({startup:.2f} s, once per sweep) {s_w / (d_w + startup):.2f}x")
    print(f"({desc})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Benchmark: magdrake dipole field + gradient against magpylib's dipole getB.

Run:  python benchmarks/fields.py [--quick]

Prints, in one run and side by side,
  * time per call for 8 points: magdrake dipole_field + dipole_field_gradient (two calls), the
    combined dipole_field_and_gradient, magpylib object interface
    magpylib.misc.Dipole(...).getB(points), and magpylib functional interface
    magpylib.func.dipole_field("B", points, moments, positions) (magpylib >= 5; v4's
    magpylib.getB("Dipole", ...) no longer exists);
  * time per point for 10^6 points (same calls);
  * ratios (magpylib time / magdrake time; > 1 means magdrake is faster), and the circular-loop
    field/gradient costs for reference.

Goals: small call (field + gradient, two calls) >= 10x faster than magpylib object getB (field
only); at 10^6 points the field no slower per point than magpylib's functional dipole.

Timings take the minimum over interleaved repeats, which suppresses noise from other processes.
"""
from __future__ import annotations

import argparse
import platform
import timeit

import magpylib as magpy
import numpy as np

from magdrake.models.dipole import dipole_field, dipole_field_and_gradient, dipole_field_gradient
from magdrake.models.loop import loop_field, loop_field_and_gradient


def best_time(fns, number, repeat):
    """Minimum seconds per call for each callable, measured in interleaved rounds."""
    best = {k: float("inf") for k in fns}
    for _ in range(repeat):
        for k, f in fns.items():
            t = timeit.timeit(f, number=number) / number
            best[k] = min(best[k], t)
    return best


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats (noisier)")
    args = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    m = np.array([0.1, 0.2, 1.0])
    p0 = np.array([0.01, 0.02, 0.03])

    print(f"python {platform.python_version()}, numpy {np.__version__}, magpylib {magpy.__version__}")
    print(f"machine: {platform.machine()} {platform.processor() or ''}".rstrip())

    # ---- small call: 8 points ------------------------------------------------------------------
    pts = rng.normal(size=(8, 3))
    dip = magpy.misc.Dipole(moment=m, position=p0)
    small = {
        "magdrake field + gradient (2 calls)": lambda: (
            dipole_field(m, p0, pts),
            dipole_field_gradient(m, p0, pts),
        ),
        "magdrake field only": lambda: dipole_field(m, p0, pts),
        "magdrake dipole_field_and_gradient": lambda: dipole_field_and_gradient(m, p0, pts),
        "magpylib Dipole(...).getB (object)": lambda: dip.getB(pts),
        "magpylib func.dipole_field (functional)": lambda: magpy.func.dipole_field("B", pts, m, p0),
    }
    rounds = 15 if args.quick else 60
    t = best_time(small, number=200, repeat=rounds)
    print("\n8 points, time per call (us):")
    for k, v in t.items():
        print(f"  {k:42s} {v * 1e6:9.2f}")
    obj = t["magpylib Dipole(...).getB (object)"]
    fun = t["magpylib func.dipole_field (functional)"]
    ours = t["magdrake field + gradient (2 calls)"]
    print(f"  ratio magpylib object getB / magdrake field+gradient (2 calls): {obj / ours:6.1f}x  (goal >= 10)")
    print(f"  ratio magpylib object getB / magdrake combined field+gradient:  {obj / t['magdrake dipole_field_and_gradient']:6.1f}x")
    print(f"  ratio magpylib functional / magdrake field+gradient (2 calls):  {fun / ours:6.1f}x")

    # ---- large call: 10^6 points ----------------------------------------------------------------
    n = 10**6
    big = rng.normal(size=(n, 3))
    large = {
        "magdrake dipole_field": lambda: dipole_field(m, p0, big),
        "magdrake dipole_field_gradient": lambda: dipole_field_gradient(m, p0, big),
        "magdrake dipole_field_and_gradient": lambda: dipole_field_and_gradient(m, p0, big),
        "magpylib func.dipole_field (functional)": lambda: magpy.func.dipole_field("B", big, m, p0),
        "magpylib Dipole(...).getB (object)": lambda: dip.getB(big),
    }
    t = best_time(large, number=1, repeat=3 if args.quick else 7)
    print("\n10^6 points, time per point (ns):")
    for k, v in t.items():
        print(f"  {k:42s} {v / n * 1e9:9.2f}")
    fun = t["magpylib func.dipole_field (functional)"]
    print(f"  ratio magpylib functional / magdrake field:           {fun / t['magdrake dipole_field']:6.2f}x  (goal >= 1)")
    print(f"  ratio magpylib functional / magdrake field+gradient:  {fun / t['magdrake dipole_field_and_gradient']:6.2f}x")
    print(f"  ratio magpylib object / magdrake field:               {t['magpylib Dipole(...).getB (object)'] / t['magdrake dipole_field']:6.2f}x")

    # ---- circular loop (reference figures) ------------------------------------------------------
    c = np.zeros(3)
    axis = np.array([0.0, 0.0, 1.0])
    loop_pts = rng.normal(scale=0.1, size=(10**5, 3))
    circ = magpy.current.Circle(current=1.0, diameter=0.1)
    loop = {
        "magdrake loop_field": lambda: loop_field(c, axis, 0.05, 1.0, loop_pts),
        "magdrake loop_field_and_gradient": lambda: loop_field_and_gradient(c, axis, 0.05, 1.0, loop_pts),
        "magpylib Circle(...).getB (object)": lambda: circ.getB(loop_pts),
    }
    t = best_time(loop, number=1, repeat=3 if args.quick else 7)
    print("\ncircular loop, 10^5 points, time per point (ns):")
    for k, v in t.items():
        print(f"  {k:42s} {v / loop_pts.shape[0] * 1e9:9.2f}")


if __name__ == "__main__":
    main()

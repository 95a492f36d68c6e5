"""Field and force authority of the use case II coil arrays along the centerline, side by side.

Usage: python benchmarks/coil_authority.py [NAME ...]   (default: the three case2_aortic scenarios)

For each scenario, at insertions q every 20 mm, with the tip magnet (0.04 A m^2) on the
centerline and along its tangent, the coils within their limits (the cores' saturation-equivalent
limits, as the controller allocates them) and the allocation residual kept within 10 %:

* the largest field normal to the tip, in the arch plane, with 5 mT along the magnet and zero
  force (what bends the tube: 1.32 mN m = 33 mT for the 35 mm arch);
* the largest lateral force in the direction of the statics feed-forward's force, with the
  feed-forward's torque field (what holds the tube in the straight ascending aorta: up to 27 mN);
* an upper bound on |B| whatever the currents: sum_j |B_j(I_max)| (triangle inequality).

The largest magnitudes are found on a grid (1 mT, 0.5 mN steps) as the largest feasible one.
Each coil's moment at its limit and its core's saturation bound M_s V are printed first.
"""
from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from magdrake.builders import build_simulation
from magdrake.models.allocation import ElectromagnetAllocator
from magdrake.models.coil_core import core_saturation_moment
from magdrake.scenario_io import load_scenario

DEFAULT = ["case2_aortic_three_coils", "case2_aortic_six_coils", "case2_aortic_eight_coils"]


def largest(feasible, hi: float, step: float) -> float:
    """Largest grid value in (0, hi] that is feasible (0 if none)."""
    best = 0.0
    for x in np.arange(step, hi + 0.5 * step, step):
        if feasible(x):
            best = float(x)
    return best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", default=DEFAULT)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.names:
            s = load_scenario(name, ["rod_control.feedforward=statics", "rod_control.statics_force_scale=0"])
            out = Path(tmp) / name
            out.mkdir()
            sim = build_simulation(s, out)
            w = sim.handles["rods"]
            ctrl, path = w.controller, w.path
            src = ctrl.backend.source
            limits = src.equivalent_limits() if getattr(src, "saturating", False) else src.limits
            alloc = ElectromagnetAllocator(limits, mode="field_force", field_ref=0.035, force_ref=0.01)
            m = float(s.robots[0].tip_magnet_moment)
            print(f"{name}: {src.n_inputs} coils")
            for c, k, lim in zip(src.coils, s.actuators[0].coils, src.limits):
                m_lim = float(c.effective_current(lim)) * c.turns * np.pi * c.radius**2
                core = (f", core M_s V {core_saturation_moment(k.core_radius, k.core_length or k.length, k.core_polarization):.0f}"
                        if k.core_radius > 0 else "")
                print(f"  {k.name}: gain {c.core_gain:.2f}, I_sat {c.saturation_current or float('inf'):.1f} A, "
                      f"moment at {lim:g} A {m_lim:.0f} A m^2{core}")
            print(f"  {'q mm':>5s} {'B_perp max mT':>14s} {'needs mT':>9s} {'F_lat max mN':>13s} {'exact needs mN':>15s}"
                  f" {'|B| bound mT':>13s}")
            for q in np.arange(0.01, 0.151, 0.02):
                sc = q - w.path_q_ref
                p = path.position_at_arclength(np.array([sc]))[0]
                t = path.tangent_at_arclength(np.array([sc]))[0]
                A = src.per_unit_actuation(p)
                n = np.cross([0.0, 0.0, 1.0], t)
                n /= np.linalg.norm(n)
                f_ff, tau_ff = ctrl.statics_wrench(q)
                b_ff = np.cross(tau_ff, m * t) / m**2
                f_dir = f_ff / np.linalg.norm(f_ff) if np.linalg.norm(f_ff) > 1e-6 else -n

                def ok(target):
                    return alloc.solve(A, m * t, target).relative_residual <= 0.1

                b_max = largest(lambda b: ok(np.concatenate([0.005 * t + b * n, np.zeros(3)])), 0.2, 1e-3)
                f_max = largest(lambda f: ok(np.concatenate([0.005 * t + b_ff, f * f_dir])), 0.04, 5e-4)
                bound = float(src.field_magnitude_bound(p)[0])
                print(f"  {1e3 * q:5.0f} {1e3 * b_max:14.1f} {1e3 * np.linalg.norm(tau_ff) / m:9.1f} "
                      f"{1e3 * f_max:13.1f} {1e3 * np.linalg.norm(f_ff):15.1f} {1e3 * bound:13.1f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

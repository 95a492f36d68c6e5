"""FEM tissue (issue 18): validation sequences and speed, printed side by side in one run.

    python benchmarks/deformable.py [--quick] [--part hertz|beam|speed|compare|all]

* hertz: rigid sphere (R 10 mm, 1 N) on an E = 0.1 MPa block (60 x 60 x 30 mm, graded cells),
  depth / Hertz depth against the element count; nu 0.45 and 0.3 and the material models.
* beam: tip sag of a clamped 100 x 10 x 10 mm beam under gravity / Euler-Bernoulli, with the
  observed order and the Richardson-extrapolated limit.
* speed: RTFcpu (simulated time / process CPU time inside Simulator.AdvanceTo) of the deformable
  scenarios at three element counts and of their hydroelastic / point-contact versions, same run.
* compare: each deformable scenario and the hydroelastic (case III) / point-contact (floor) run of
  the same case over the scenario's duration: tracking error, contact force, wall penetration
  (the FEM wall's indentation), tissue displacement and strain.
Figures are recorded in docs/deformable.md and docs/benchmarks.md.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

try:
    from bench_common import CpuClock
except ImportError:  # run as python benchmarks/deformable.py from the repository root
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from bench_common import CpuClock

from magdrake.analysis.deformable_validation import (cantilever_sag, capsule_on_wall, euler_bernoulli_cantilever_tip,
                                                     hertz_depth, sphere_indentation)


def hertz(quick: bool):
    print("== Hertz: rigid sphere R 10 mm, F 1 N, on E 0.1 MPa (block 60 x 60 x 30 mm, grading 4) ==")
    print(f"{'nu':>5} {'model':>17} {'cells':>12} {'tets':>6} {'d/d_Hertz':>9} {'cpu s':>6}")
    levels = [(6, 6, 3), (8, 8, 4), (12, 12, 6)] + ([] if quick else [(16, 16, 8)])
    runs = [(0.45, "linear_corotated", c) for c in levels]
    runs += [(0.3, "linear_corotated", c) for c in levels[:3]]
    runs += [(0.0, "linear_corotated", c) for c in levels[:2]]
    runs += [(0.45, mm, (8, 8, 4)) for mm in ("corotated", "neo_hookean", "linear")]
    for nu, mm, c in runs:
        m = sphere_indentation(c, poisson_ratio=nu, material_model=mm)
        print(f"{nu:5.2f} {mm:>17} {str(c):>12} {m.num_elements:6d} {m.value / hertz_depth(1.0, 0.01, 1e5, nu):9.4f} "
              f"{m.cpu_s:6.1f}", flush=True)


def beam(quick: bool):
    print("== Cantilever under gravity: 100 x 10 x 10 mm, E 10 MPa, nu 0.3, 1000 kg/m^3 ==")
    ref = euler_bernoulli_cantilever_tip(1000.0, 9.81, 0.1, 0.01, 0.01, 1e7)
    print(f"Euler-Bernoulli tip sag {ref * 1e3:.4f} mm (Timoshenko shear adds ~1.0 %)")
    levels = [(20, 2, 2), (40, 4, 4), (60, 6, 6)] + ([] if quick else [(80, 8, 8)])
    w, hs = [], []
    for c in levels:
        m = cantilever_sag(c)
        w.append(m.value)
        hs.append(0.1 / c[0])
        print(f"  cells {str(c):>12} tets {m.num_elements:6d} sag/EB {m.value / ref:.4f}  cpu {m.cpu_s:.1f} s", flush=True)
    # order from the last three levels (unequal ratios: solve e_i = C h_i^p by the last two errors'
    # ratio against the limit, iterated), Richardson limit
    h, ww = np.array(hs[-3:]), np.array(w[-3:])
    p = 2.0
    for _ in range(50):
        winf = ww[-1] + (ww[-1] - ww[-2]) / ((h[-2] / h[-1]) ** p - 1.0)
        p = np.log((winf - ww[-3]) / (winf - ww[-2])) / np.log(h[-3] / h[-2])
    print(f"  observed order p = {p:.2f}; Richardson limit sag/EB = {winf / ref:.4f}")


def _row(label, variant, m, cpu, dur, dt, out, scenario):
    r = m["robots"]["capsule"]
    t = m.get("tissue", {})
    rms = r.get("position_rms_m")
    fem = bool(t)
    # wall penetration: hydroelastic / point contact: how deep the capsule sinks into the static wall;
    # FEM: the wall gives way instead, its indentation (largest vertex displacement along the wall normal)
    pen = t.get("max_indentation_m", 0.0) if fem else r.get("max_penetration_m", float("nan"))
    f_mean, f_max = r.get("mean_contact_force_N", float("nan")), r.get("max_contact_force_N", float("nan"))
    if scenario.environment.anatomy == "floor" and not fem:
        # the point-contact floor is not watched by the contact monitor: the capsule's depth below the
        # floor's top face (z = 0) from its logged centre height, over the last half of the run
        import pandas as pd

        df = pd.read_csv(Path(out) / "timeseries.csv")
        late = df["time_s"] > 0.5 * dur
        pen = 0.5 * scenario.robots[0].diameter - float(df.loc[late, "capsule.z_m"].min())
    print(f"{label:>26} {variant:>30} {t.get('elements', 0):5d} {dur / cpu:7.3f} {1e3 * cpu * dt / dur:7.2f} "
          f"{(rms * 1e3 if rms is not None else float('nan')):8.3f} {1e3 * f_mean:7.1f} "
          f"{1e3 * f_max:7.1f} {pen * 1e6:8.1f}{'*' if fem else ' '} "
          f"{t.get('max_displacement_m', 0) * 1e6:8.1f} {t.get('max_strain', 0):8.4f}", flush=True)


def _header():
    print(f"{'scenario':>26} {'variant':>30} {'tets':>5} {'RTFcpu':>7} {'ms/step':>7} {'RMS mm':>8} {'mean mN':>7} "
          f"{'max mN':>7} {'pen. um':>9} {'max u um':>8} {'strain':>8}")
    print("  (pen. um: the capsule's depth into the static wall; * FEM: the wall's indentation, it gives way)")


def _run_cases(cases, tmp):
    from magdrake.runner import run_scenario
    from magdrake.scenario_io import load_scenario

    for k, (name, sets, dur) in enumerate(cases):
        s = load_scenario(name, list(sets) + [f"simulation.duration={dur}"])
        out = Path(tmp) / f"{k}_{name}"
        with CpuClock() as clock:
            m = run_scenario(s, out)
        variant = " ".join(x.split(".")[-1] for x in sets) or ("FEM, as bundled" if "deformable" in name
                                                                else "hydroelastic")
        variant = "point-contact floor" if variant == "model=rigid" else variant
        _row(name, variant, m, clock.cpu, dur, s.plant_config.time_step, out, s)


def speed(quick: bool):
    dur = 0.5 if quick else 2.0
    print(f"== Speed: RTFcpu = simulated time / CPU time in AdvanceTo, {dur} s simulated each ==")
    cases = [
        ("capsule_rest_deformable", ["environment.deformable.target_elements=300"], dur),
        ("capsule_rest_deformable", [], dur),                                            # 600: the scenario's
        ("capsule_rest_deformable", ["environment.deformable.target_elements=1200"], dur),
        ("capsule_rest_deformable", ["environment.model=rigid"], dur),   # today's floor (point contact)
        ("case3_dual_arm_deformable", ["environment.deformable.target_elements=300"], dur),
        ("case3_dual_arm_deformable", [], dur),
        ("case3_dual_arm_deformable", ["environment.deformable.target_elements=1200"], dur),
        ("case3_dual_arm_deformable", ["environment.deformable.hold=outer_surface"], dur),
        ("case3_dual_arm", [], dur),                                     # hydroelastic (soft) stomach
    ]
    _header()
    with tempfile.TemporaryDirectory() as tmp:
        _run_cases(cases, tmp)
    print("== FEM alone: capsule resting on a slab (60 x 40 x 6 mm), per-step cost ==")
    for cells in [(6, 4, 2), (12, 8, 2), (18, 12, 3)] + ([] if quick else [(24, 16, 4)]):
        m = capsule_on_wall(cells, duration=0.2)
        print(f"  tets {m.num_elements:6d}: {m.cpu_s / 100 * 1e3:6.2f} ms per 2 ms step, RTFcpu {m.extra['rtf_cpu']:.3f} "
              f"(0.2 s from the drop: a cost, not yet at rest)", flush=True)


def compare(quick: bool):
    """Each deformable scenario against the hydroelastic (case III) / point-contact (floor) run of
    the same case, over the scenario's whole duration (case III: the full square)."""
    from magdrake.scenario_io import load_scenario

    d3 = 4.0 if quick else load_scenario("case3_dual_arm_deformable").simulation.duration
    d0 = load_scenario("capsule_rest_deformable").simulation.duration
    print(f"== FEM against the static wall, same case: capsule at rest {d0} s, case III {d3} s ==")
    _header()
    cases = [("capsule_rest_deformable", [], d0), ("capsule_rest_deformable", ["environment.model=rigid"], d0),
             ("case3_dual_arm_deformable", [], d3), ("case3_dual_arm", [], d3)]
    with tempfile.TemporaryDirectory() as tmp:
        _run_cases(cases, tmp)
    print(f"== The same slab as FEM and as compliant hydroelastic (E_h = E / 2), capsule at rest, {d0} s, "
          f"5 ms step as the scenario ==")
    print("   (deformable_validation.capsule_on_wall, 60 x 40 x 6 mm, 9 x 6 x 2 cells as the scenario; depth: the "
          "capsule's lowest point below the undeformed top face)")
    ref = 0.0086 * 9.81 - 0.0148
    for wall in ("fem", "hydroelastic"):
        m = capsule_on_wall((9, 6, 2), dt=0.005, duration=d0, wall=wall, robot_modulus=1e7)
        print(f"  {wall:>12}: tets {m.num_elements:4d}  force / (m g - B) {m.value / ref:.4f}  depth "
              f"{m.extra['depth'] * 1e6:7.1f} um  wall max displacement {m.extra['max_displacement'] * 1e6:6.1f} um  "
              f"speed {m.extra['speed'] * 1e3:.2f} mm/s  RTFcpu {m.extra['rtf_cpu']:.3f}", flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--part", default="all", choices=["hertz", "beam", "speed", "compare", "all"])
    a = ap.parse_args(argv)
    import platform

    model = next((ln.split(":", 1)[1].strip() for ln in open("/proc/cpuinfo") if ln.startswith("model name")),
                 platform.processor() or platform.machine()) if os.path.exists("/proc/cpuinfo") else platform.machine()
    print(f"machine: {model}, {os.cpu_count()} cores, "
          f"load {os.getloadavg()[0]:.1f}; {time.strftime('%Y-%m-%d %H:%M')}")
    for part, fn in (("hertz", hertz), ("beam", beam), ("speed", speed), ("compare", compare)):
        if a.part in (part, "all"):
            fn(a.quick)
    return 0


if __name__ == "__main__":
    sys.exit(main())

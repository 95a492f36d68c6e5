"""Catheter contact benchmark: a 40-segment catheter pushed 200 mm through the aortic arch.

Usage: python benchmarks/catheter_contact.py [--only NAME,...] [--reference NAME]
           [--catheter validation|case2] [--distance M] [--save FILE.npz] [--list] [--verbose]

The catheter (default: the paper's validation catheter, OD 1.5 mm, ID 1.0 mm, E = 120 MPa,
rho = 1100 kg/m^3, L = 300 mm, 40 segments; ``--catheter case2``: 1.6 / 0.9 mm, 160 MPa) starts
with its tip at the procedural aortic arch's ``descending_aorta`` entry point, its axis along
the centerline tangent there, and is pushed by the prismatic insertion drive at 35 mm/s for
200 mm (5.71 s).  Gravity is off (the catheter is nearly neutrally buoyant in blood: 1100 vs
1060 kg/m^3, a net weight of 4 % of its own); friction mu = 0.1; tissue E = 1 MPa, nu = 0.45.
The plant uses the "lagged" discrete contact approximation unless a variant says otherwise.

Approach (d), "simulate only the part inside the anatomy", is the introducer sheath of
:class:`magdrake.plant.anatomy_contact.SheathLock`: the bending joints behind the entry plane are
locked (SAP drops locked DoFs) and unlocked when they come within one segment of the entry
(checked every 10 ms).  The ``*_nolock`` variants run without it.

Printed per variant: RTF (simulated time / wall time of the simulation loop; the diagram build
and the metrics are excluded) and RTFcpu (the same with process CPU time, robust to other load
on the machine); "inside" and "exc mm": the largest excursion of the rod axis (body origins and
the tip cap centre) beyond the exact lumen wall (the smooth union of the centerline tubes),
positive = outside; "pen mm": the largest penetration of the rod surface (3 axis samples per
body + radius) beyond that wall; the wall force = sum over bodies of |F_b| (normal + friction),
read every step by a simulator monitor (its time is subtracted) and averaged over 10 ms windows:
"Fmean" over the windows after the first contact, "Fmax" the largest window; "drops": the
fraction of in-contact steps followed by a step without contact (chatter); the agreement with
the reference variant: tip path deviation at equal times (max / mean), relative difference of
Fmean and Fmax.  Points beyond an opening (outside the anatomy) are not excursions; the branch
where the tip ends is printed (it follows the outer wall into the left subclavian artery and
leaves that 45 mm stub through its opening at about t = 5.1 s).
"""
from __future__ import annotations

import argparse
import time
from dataclasses import dataclass, field, replace

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, EventStatus
from pydrake.systems.primitives import TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from magdrake.builders.anatomy_contact import connect_anatomy_contact
from magdrake.models.anatomy.anatomy_files import load_bundled_anatomy
from magdrake.models.rod import RodParameters
from magdrake.plant.anatomy_contact import ContactMaterial, add_anatomy_contact, robot_body_contact_forces
from magdrake.plant.continuum_robot import add_continuum_robot, centerline_points, desired_state, tip_pose
from magdrake.models.anatomy.lumen_geometry import LumenGeometry

SPEED = 0.035          # m/s
DISTANCE = 0.200       # m
SAMPLE = 0.010         # s, metrics and sheath update period

CATHETERS = {
    "validation": dict(length=0.3, outer_diameter=1.5e-3, inner_diameter=1.0e-3, youngs_modulus=120e6, density=1100.0),
    "case2": dict(length=0.3, outer_diameter=1.6e-3, inner_diameter=0.9e-3, youngs_modulus=160e6, density=1100.0),
}


@dataclass
class Variant:
    name: str
    method: str
    time_step: float
    label: str = ""
    lock_outside: bool = True
    mass_scale: float = 1.0
    near_rigid_threshold: float = 1.0
    approximation: str = "lagged"
    material: dict = field(default_factory=dict)
    contact_kw: dict = field(default_factory=dict)


VARIANTS = [
    Variant("reference", "hydroelastic_tissue", 5e-4, "(a) compliant tissue mesh, rigid rod, dt 0.5 ms"),
    Variant("b_boxes_2ms", "wall_boxes", 2e-3, "(b)+(d) tiles 16 x 4 mm + junction spheres, dt 2 ms"),
    Variant("b_boxes_5ms", "wall_boxes", 5e-3, "(b)+(d) as default, dt 5 ms"),
    Variant("b_boxes_fine", "wall_boxes", 5e-4, "(b)+(d) tiles 32 x 2 mm + junction spheres, dt 0.5 ms",
            contact_kw=dict(box_sectors=32, box_spacing=0.002)),
    Variant("b_junction_boxes", "wall_boxes", 2e-3, "(b)+(d) as default but boxes at junctions too",
            contact_kw=dict(box_options=dict(refine=1))),
    Variant("b_boxes_sap", "wall_boxes", 2e-3, "(b)+(d) as default but SAP approximation", approximation="sap"),
    Variant("b_boxes_nolock", "wall_boxes", 2e-3, "(b) as default without the sheath lock (d)", lock_outside=False),
    Variant("c_lumen_1ms", "lumen_force", 1e-3, "(c)+(d) explicit penalty, dt 1 ms"),
    Variant("ce_lumen_x100", "lumen_force", 1e-3, "(c)+(d)+(e) penalty, mass x100, dt 1 ms", mass_scale=100.0),
    Variant("ce_lumen_x100_2ms", "lumen_force", 2e-3, "(c)+(d)+(e) penalty, mass x100, dt 2 ms", mass_scale=100.0),
    Variant("a_hydro_tissue", "hydroelastic_tissue", 2e-3, "(a)+(d) compliant tissue, rigid rod, dt 2 ms [default method]"),
    Variant("a_hydro_tissue_5ms", "hydroelastic_tissue", 5e-3, "(a)+(d) compliant tissue, rigid rod, dt 5 ms"),
    Variant("a_hydro_sap", "hydroelastic_tissue", 2e-3, "(a)+(d) as a_hydro_tissue but SAP approximation",
            approximation="sap"),
    Variant("a_hydro_wall", "hydroelastic_wall", 2e-3, "(a)+(d) rigid wall mesh, compliant rod, dt 2 ms"),
    Variant("a_hydro_nolock", "hydroelastic_tissue", 2e-3, "(a) compliant tissue without the sheath lock",
            lock_outside=False),
]


def entry_transform(anatomy, entry="descending_aorta", length=0.3) -> RigidTransform:
    """X_WEntry of the rod: x_E along the entry direction, proximal end ``length`` behind it."""
    e = anatomy.entry_points[entry]
    d = np.asarray(e.direction, float) / np.linalg.norm(e.direction)
    R = RotationMatrix.MakeFromOneVector(d, 0)          # column 0 = x_E = d
    return RigidTransform(R, np.asarray(e.position, float) - length * d)


@dataclass
class Case:
    """A built benchmark simulation (see :func:`build_case`)."""

    variant: Variant
    sim: Simulator
    plant: object
    robot: object
    contact: object
    params: RodParameters
    duration: float
    locked: np.ndarray

    @property
    def root(self):
        return self.sim.get_mutable_context()

    @property
    def plant_context(self):
        return self.plant.GetMyContextFromRoot(self.sim.get_mutable_context())

    def update_sheath(self) -> None:
        """Unlock the bending joints that came within one segment of the entry plane."""
        if not self.locked.any():
            return
        ctx = self.plant_context
        q = self.robot.insertion_joint.get_translation(ctx)
        p = self.params
        for k in np.nonzero(self.locked)[0]:
            if p.joint_arc_lengths[k] + q - p.length > -p.element_length:
                self.robot.bend_y_joints[k].Unlock(ctx)
                self.robot.bend_z_joints[k].Unlock(ctx)
                self.locked[k] = False


def build_case(v: Variant, anatomy, geometry: LumenGeometry, *, catheter="validation", distance=DISTANCE,
               speed=SPEED) -> Case:
    """Plant (SAP, gravity off), catheter at the entry, anatomy contact ``v.method``, insertion ramp."""
    base = RodParameters(n_segments=40, **CATHETERS[catheter])
    params = replace(base, density=base.density * v.mass_scale, damping_time=base.damping_time_constant)
    L = params.length
    builder = DiagramBuilder()
    plant, sg = AddMultibodyPlant(MultibodyPlantConfig(time_step=v.time_step, discrete_contact_approximation=v.approximation,
                                                       sap_near_rigid_threshold=v.near_rigid_threshold),
                                  builder)
    plant.mutable_gravity_field().set_gravity_vector([0.0, 0.0, 0.0])
    h = add_continuum_robot(plant, params, X_WEntry=entry_transform(anatomy, length=L), scene_graph=sg,
                            visual=False, collision=v.method != "lumen_force")
    contact = add_anatomy_contact(plant, sg, anatomy, method=v.method, robots=[h], geometry=geometry,
                                  material=ContactMaterial(**v.material), **v.contact_kw)
    plant.Finalize()
    T = distance / speed
    x0 = desired_state(plant, h, insertion_position=0.0, insertion_velocity=speed)
    x1 = desired_state(plant, h, insertion_position=distance, insertion_velocity=speed)
    x2 = desired_state(plant, h, insertion_position=distance, insertion_velocity=0.0)
    traj = PiecewisePolynomial.FirstOrderHold([0.0, T, T + 1e-6, T + 100.0], np.column_stack([x0, x1, x2, x2]))
    src = builder.AddSystem(TrajectorySource(traj))
    builder.Connect(src.get_output_port(), plant.get_desired_state_input_port(h.model_instance))
    connect_anatomy_contact(builder, contact)
    diagram = builder.Build()
    sim = Simulator(diagram)
    ctx = plant.GetMyContextFromRoot(sim.get_mutable_context())
    locked = np.zeros(params.num_elements, bool)
    if v.lock_outside:
        for jy, jz in zip(h.bend_y_joints, h.bend_z_joints):
            jy.Lock(ctx)
            jz.Lock(ctx)
        locked[:] = True
    sim.Initialize()
    return Case(v, sim, plant, h, contact, params, T, locked)


def run_variant(v: Variant, anatomy, geometry: LumenGeometry, *, catheter="validation",
                distance=DISTANCE, speed=SPEED, verbose=False, sample=SAMPLE) -> dict:
    """Run one variant; forces are read every step by a simulator monitor whose own time is
    measured and subtracted from the simulation time (the contact results it reads are the ones
    the next step uses, so it adds no contact solve)."""
    case = build_case(v, anatomy, geometry, catheter=catheter, distance=distance, speed=speed)
    sim, plant, h, contact, params = case.sim, case.plant, case.robot, case.contact, case.params
    ctx = case.plant_context
    entry = anatomy.entry_points["descending_aorta"]
    n_steps = int(round(case.duration / sample))
    a = 0.5 * params.outer_diameter
    acc = dict(sum=0.0, n=0, step_max=0.0, body_max=0.0, wall=0.0, cpu=0.0, on=0, drops=0, prev=0.0)

    def monitor(context):
        t0, c0 = time.perf_counter(), time.process_time()
        Fb = np.linalg.norm(robot_body_contact_forces(plant, context, contact, h), axis=1)
        tot = float(Fb.sum())
        acc["sum"] += tot
        acc["n"] += 1
        acc["step_max"] = max(acc["step_max"], tot)
        acc["body_max"] = max(acc["body_max"], float(Fb.max()))
        acc["on"] += tot > 0.0
        acc["drops"] += (acc["prev"] > 0.0) and tot == 0.0      # contact lost for one step: chatter
        acc["prev"] = tot
        acc["wall"] += time.perf_counter() - t0
        acc["cpu"] += time.process_time() - c0
        return EventStatus.Succeeded()

    sim.set_monitor(monitor)
    wall = cpu = 0.0
    times, tips, fwin, exc, pen = [], [], [], [], []
    S = 3
    s_rel = (np.arange(S) + 0.5) / S
    status = "ok"
    for i in range(1, n_steps + 1):
        t = i * sample
        acc["wall"] = acc["cpu"] = 0.0
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            sim.AdvanceTo(t)
        except RuntimeError as err:   # solver failure: report, do not hide
            status = f"failed at t={t:.3f}: {str(err).splitlines()[0][:80]}"
        case.update_sheath()
        wall += time.perf_counter() - t0 - acc["wall"]
        cpu += time.process_time() - c0 - acc["cpu"]
        if status != "ok":
            break
        cp = centerline_points(plant, ctx, h)
        if not np.all(np.isfinite(cp)):
            status = f"diverged (NaN) at t={t:.3f}"
            break
        # rod axis: body origins and the centre of the tip cap (the apex at s = L is a surface point)
        X_WT = tip_pose(plant, ctx, h)
        axis = np.vstack([cp[:-1], X_WT.translation() - a * X_WT.rotation().matrix()[:, 0]])
        past = (axis - entry.position) @ entry.direction > 1e-4
        phi = geometry.signed_distance(axis[past]) if past.any() else np.array([-np.inf])
        fin = np.isfinite(phi)
        exc.append(phi[fin].max() if fin.any() else -np.inf)
        # rod surface: axis samples of every body, 3 per body
        surf = (axis[:-1, None, :] + s_rel[None, :, None] * (axis[1:] - axis[:-1])[:, None, :]).reshape(-1, 3)
        ins = (surf - entry.position) @ entry.direction > a
        ph = geometry.signed_distance(surf[ins]) if ins.any() else np.array([-np.inf])
        pen.append(ph[np.isfinite(ph)].max() + a if np.isfinite(ph).any() else -np.inf)
        fwin.append(acc["sum"] / max(acc["n"], 1))
        acc["sum"], acc["n"] = 0.0, 0
        times.append(t); tips.append(cp[-1].copy())
        if verbose and i % max(1, int(round(0.5 / sample))) == 0:
            print(f"  {v.name} t={t:.2f} tip={np.round(cp[-1] * 1e3, 1)} mm  F={fwin[-1] * 1e3:.2f} mN  "
                  f"exc={exc[-1] * 1e3:.2f} mm  wall={wall:.1f} s", flush=True)
    ftot = np.array(fwin)
    tips = np.array(tips)
    tip_q = geometry.query(tips[-1:], exact=True) if len(tips) else None
    sim_t = times[-1] if times else 0.0
    if tip_q is not None and np.isneginf(tip_q.phi[0]):
        tip_where = "outside (beyond an opening)"
    elif tip_q is not None and tip_q.branch[0] >= 0:
        tip_where = geometry.names[tip_q.branch[0]]
    else:
        tip_where = "?"
    return dict(
        variant=v, status=status, sim_time=sim_t, wall=wall, rtf=sim_t / wall if wall > 0 else float("nan"),
        cpu=cpu, rtf_cpu=sim_t / cpu if cpu > 0 else float("nan"),
        max_surface_penetration=float(np.max(pen)) if pen else float("nan"),
        times=np.array(times), tips=tips, ftot=ftot, f_step_max=acc["step_max"], f_body_max=acc["body_max"],
        drop_fraction=acc["drops"] / max(acc["on"], 1),
        max_excursion=float(np.max(exc)) if exc else float("nan"), exc_series=np.array(exc), rod_radius=a, tip_branch=tip_where,
        point_stiffness=contact.point_stiffness, hydroelastic_modulus=contact.hydroelastic_modulus,
        stability=(contact.force_system.stability_numbers() if contact.force_system is not None else None),
    )


def force_stats(r: dict) -> dict:
    """Mean and max total wall force after the first contact, and the jitter mean|dF| / mean F."""
    f = r["ftot"]
    on = np.nonzero(f > 0)[0]
    if not len(on):
        return dict(mean=0.0, max=0.0, jitter=0.0)
    g = f[on[0]:]
    return dict(mean=float(g.mean()), max=float(g.max()),
                jitter=float(np.abs(np.diff(g)).mean() / g.mean()) if len(g) > 1 and g.mean() > 0 else 0.0)


def compare(r: dict, ref: dict) -> dict:
    """Tip path deviation from the reference at equal times and relative wall-force differences."""
    n = min(len(r["times"]), len(ref["times"]))
    if n == 0:
        return dict(tip_max=float("nan"), tip_mean=float("nan"), f_mean_rel=float("nan"), f_max_rel=float("nan"))
    d = np.linalg.norm(r["tips"][:n] - ref["tips"][:n], axis=1)
    a, b = force_stats(r), force_stats(ref)
    rel = lambda x, y: (x - y) / y if y > 0 else float("nan")
    return dict(tip_max=float(d.max()), tip_mean=float(d.mean()), f_mean_rel=rel(a["mean"], b["mean"]),
                f_max_rel=rel(a["max"], b["max"]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default="", help="comma-separated variant names (the reference always runs)")
    ap.add_argument("--reference", default="reference", help="variant used as the reference (default: reference)")
    ap.add_argument("--catheter", default="validation", choices=sorted(CATHETERS))
    ap.add_argument("--distance", type=float, default=DISTANCE)
    ap.add_argument("--list", action="store_true")
    ap.add_argument("--save", default="", help="write the time series of every variant to this .npz file")
    ap.add_argument("--verbose", action="store_true")
    args = ap.parse_args(argv)
    if args.list:
        for v in VARIANTS:
            print(f"{v.name:18s} {v.label}")
        return 0
    names = [s for s in args.only.split(",") if s]
    unknown = set(names) - {v.name for v in VARIANTS}
    if unknown:
        raise SystemExit(f"unknown variants {sorted(unknown)}; --list shows them")
    if args.reference not in {v.name for v in VARIANTS}:
        raise SystemExit(f"unknown reference {args.reference!r}; --list shows the variants")
    chosen = [v for v in VARIANTS if v.name == args.reference]
    chosen += [v for v in VARIANTS if v.name != args.reference and (not names or v.name in names)]
    anatomy = load_bundled_anatomy("aortic_arch")
    t0 = time.perf_counter()
    geometry = LumenGeometry.from_anatomy(anatomy)
    print(f"lumen geometry (cell table) built in {time.perf_counter() - t0:.1f} s; catheter {args.catheter}, "
          f"{args.distance * 1e3:.0f} mm at {SPEED * 1e3:.0f} mm/s", flush=True)
    results = []
    for v in chosen:
        r = run_variant(v, anatomy, geometry, catheter=args.catheter, distance=args.distance, verbose=args.verbose)
        results.append(r)
        print(f"  done {v.name}: RTF {r['rtf']:.2f}, {r['status']}", flush=True)
    if args.save:
        series = {}
        for r in results:
            n = r["variant"].name
            series[f"{n}/times"], series[f"{n}/tips"], series[f"{n}/force"] = r["times"], r["tips"], r["ftot"]
            series[f"{n}/excursion"] = r["exc_series"]
        np.savez_compressed(args.save, **series)
    ref = results[0]
    print()
    print(f"{'variant':18s} {'RTF':>5s} {'RTFcpu':>6s} {'inside':>6s} {'exc mm':>6s} {'pen mm':>6s} "
          f"{'Fmean mN':>8s} {'Fmax mN':>7s} {'drops':>5s} {'tip dev max/mean mm':>19s} {'dFmean':>7s} "
          f"{'dFmax':>7s}  tip ends in / status")
    for r in results:
        c, fs = compare(r, ref), force_stats(r)
        inside = "yes" if r["max_excursion"] <= 0 else "NO"
        print(f"{r['variant'].name:18s} {r['rtf']:5.2f} {r['rtf_cpu']:6.2f} {inside:>6s} {r['max_excursion'] * 1e3:6.2f} "
              f"{r['max_surface_penetration'] * 1e3:6.2f} {fs['mean'] * 1e3:8.2f} {fs['max'] * 1e3:7.1f} {r['drop_fraction']:5.2f} "
              f"{c['tip_max'] * 1e3:9.2f} / {c['tip_mean'] * 1e3:6.2f} {c['f_mean_rel'] * 100:6.1f}% {c['f_max_rel'] * 100:6.1f}%  "
              f"{r['tip_branch']} / {r['status']}")
    print()
    for r in results:
        extra = [f"{r['variant'].approximation}", f"step-max force {r['f_step_max'] * 1e3:.1f} mN",
                 f"body-max force {r['f_body_max'] * 1e3:.1f} mN"]
        if r["point_stiffness"]:
            extra.append(f"point stiffness {r['point_stiffness']:.0f} N/m")
        if r["hydroelastic_modulus"]:
            extra.append(f"hydroelastic modulus {r['hydroelastic_modulus']:.3g} Pa")
        if r["stability"]:
            extra.append("explicit numbers " + ", ".join(f"{k} {x:.2f}" for k, x in r["stability"].items()))
        print(f"{r['variant'].name:18s} {r['variant'].label}; {'; '.join(extra)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

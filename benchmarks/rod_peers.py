"""The same rod problems with magdrake and with PyElastica, side by side in one run (issue 16, goal 4).

Usage: python benchmarks/rod_peers.py [--duration S] [--n 20 60 120] [--pe-n 20 60] [--loads magnet ...]
                                      [--md-time-step S] [--no-pyelastica]

The rod: a soft cantilever, L = 120 mm, solid, r = 0.6 mm, E = 3 MPa, rho = 1100 kg/m^3, clamped
at s = 0 along +x, every load in the x-z plane (gravity along -z).  Loads, each applied as a step
at t = 0 and held until the rod has settled:

* ``magnet``: a massless tip magnet along the rod axis in a uniform field at 90 deg to the rod
  (along +z), m B L / EI = 3 (the torque m x B follows the tip: the tip angle solves
  theta = 3 sin(pi/2 - theta), 1.17 rad);
* ``tip_moment``: a dead end moment, M L / EI = 1.5 (a circular arc of 1.5 rad);
* ``tip_force``: a dead tip force along -z, F L^2 / EI = 3 (the tip drops by ~0.6 L);
* ``gravity``: the rod's own weight, q L^3 / EI = 69 (the rod hangs down).

Error: |tip - tip_ref| / L, the tip position of the settled rod against the planar Kirchhoff
elastica (inextensible, unshearable), solved here with scipy's ``solve_bvp`` with continuation in
the load (``elastica_reference``; checked against closed forms in tests/test_rod_peers.py).

* magdrake: ``add_continuum_robot`` (N elastic joints bending about two axes, N + 1 rigid bodies,
  stiffness as SAP-implicit PD actuators, Kelvin-Voigt damping with zeta_1 = 1) in a discrete
  MultibodyPlant (SAP, ``--md-time-step``, default 1 ms); the magnet torque from a Python
  LeafSystem on the plant's body poses (what magdrake's MagneticWrench reads), the dead loads
  from a ConstantValueSource.
* PyElastica: ``CosseratRod.straight_rod`` with N elements (shear and stretch included; G = E/3),
  ``OneEndFixedBC``, PositionVerlet at its largest stable step (found here per problem by
  bisection on short runs, then 0.9x of it for the timed run), ``AnalyticalLinearDamper`` with a
  uniform rate 2 w_1 (critical for the fundamental mode); the tip torque from a forcing class
  (m d_3 x B on the last element), end force ``EndpointForces``, ``GravityForces``.  The numba
  kernels are compiled in a warm-up run before any timing.

RTF = simulated time / process CPU time of the time-stepping loop alone (``Simulator.AdvanceTo``;
PyElastica's ``stepper.step`` loop).  ``settle`` is the largest node/body speed at the end
(m/s).  The summary gives, per load, magdrake's speed-up at N = 20 over the cheapest PyElastica
run that is at least as accurate, and each code's cost growth exponent in N (cost per simulated
second ~ N^k over the N range).
"""
from __future__ import annotations

import argparse
import logging
import math
import time
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_bvp

L_ROD = 0.12          # m
RADIUS = 0.6e-3       # m
E_MOD = 3.0e6         # Pa
DENSITY = 1100.0      # kg/m^3
GRAVITY = 9.81        # m/s^2
LOADS = ("magnet", "tip_moment", "tip_force", "gravity")
MAGNET_MOMENT = 0.01  # A m^2 (the field is set from m B L / EI)
LAMBDA_MAGNET = 3.0   # m B L / EI
MOMENT_LOAD = 1.5     # M L / EI
FORCE_LOAD = 3.0      # F L^2 / EI


@dataclass(frozen=True)
class Rod:
    L: float = L_ROD
    r: float = RADIUS
    E: float = E_MOD
    rho: float = DENSITY

    @property
    def EI(self):
        return self.E * math.pi * self.r**4 / 4.0

    @property
    def mu(self):  # mass per length, kg/m
        return self.rho * math.pi * self.r**2

    @property
    def w1(self):  # clamped-free fundamental bending mode, rad/s
        return 1.8751040687119611**2 * math.sqrt(self.EI / (self.mu * self.L**4))


def load_values(rod: Rod, load: str) -> dict:
    """World-frame loads: tip force F (3,), tip moment M (3,), field B (3,), gravity g (3,)."""
    z = np.zeros(3)
    out = dict(F=z, M=z, B=z, g=z, m=0.0)
    if load == "magnet":
        out.update(B=np.array([0.0, 0.0, LAMBDA_MAGNET * rod.EI / (MAGNET_MOMENT * rod.L)]), m=MAGNET_MOMENT)
    elif load == "tip_moment":  # bends toward +z: a rotation about -y
        out.update(M=np.array([0.0, -MOMENT_LOAD * rod.EI / rod.L, 0.0]))
    elif load == "tip_force":
        out.update(F=np.array([0.0, 0.0, -FORCE_LOAD * rod.EI / rod.L**2]))
    elif load == "gravity":
        out.update(g=np.array([0.0, 0.0, -GRAVITY]))
    else:
        raise ValueError(f"load must be one of {LOADS}, got {load!r}")
    return out


# ------------------------------------------------------------------------------ the reference
def elastica_reference(L, EI, *, F=(0.0, 0.0), M=0.0, q=0.0, mB=0.0, phi=0.0, steps=24, nodes=201,
                       tol=1e-7):
    """Planar Kirchhoff elastica clamped at s = 0 along +x; returns (x_tip, z_tip, theta_tip, sol).

    theta(s): tangent angle from +x toward +z; n(s), m(s): the force and the moment (about the
    out-of-plane axis e = x_hat cross z_hat) that the part beyond s exerts on the part before it.
    Balance and the constitutive law (Antman, ch. 4):

        x' = cos theta, z' = sin theta, theta' = m / EI,
        m' = -(cos theta n_z - sin theta n_x),  n_x' = 0,  n_z' = q,

    with q the weight per length (load -q along z).  Boundary conditions: x = z = theta = 0 at
    s = 0; at s = L: n = F (tip force, (F_x, F_z)) and m = M + mB sin(phi - theta(L)) (a dead
    end moment and a tip magnet of moment m along the tangent in a uniform field B at angle phi).
    Continuation in the load from 0 to 1 over ``steps`` steps; ``sol`` is solve_bvp's last result
    in units of L and EI.
    """
    # Solved in units of L and EI (s/L, m L/EI, n L^2/EI, q L^3/EI): every unknown is O(1).
    Fx, Fz = float(F[0]) * L**2 / EI, float(F[1]) * L**2 / EI
    Mt, mBt, qt = float(M) * L / EI, float(mB) * L / EI, float(q) * L**3 / EI
    s = np.linspace(0.0, 1.0, nodes)
    y = np.zeros((6, s.size))
    y[0] = s
    sol = None
    for lam in np.linspace(1.0 / steps, 1.0, steps):
        def f(s, y, lam=lam):
            th = y[2]
            return np.vstack([np.cos(th), np.sin(th), y[3], -(np.cos(th) * y[5] - np.sin(th) * y[4]),
                              np.zeros_like(th), np.full_like(th, lam * qt)])

        def bc(ya, yb, lam=lam):
            return np.array([ya[0], ya[1], ya[2], yb[4] - lam * Fx, yb[5] - lam * Fz,
                             yb[3] - lam * (Mt + mBt * math.sin(phi - yb[2]))])

        sol = solve_bvp(f, bc, s, y, tol=tol, max_nodes=100000)
        if not sol.success:
            raise RuntimeError(f"elastica_reference: solve_bvp failed at load factor {lam:.3f}: {sol.message}")
        s, y = sol.x, sol.y
    return float(L * y[0, -1]), float(L * y[1, -1]), float(y[2, -1]), sol


def reference_tip(rod: Rod, load: str) -> np.ndarray:
    v = load_values(rod, load)
    # world (x, y, z) -> plane (x, z); a moment about -y is positive in the plane.
    x, z, _, _ = elastica_reference(rod.L, rod.EI, F=(v["F"][0], v["F"][2]), M=-v["M"][1],
                                    q=rod.mu * -v["g"][2], mB=v["m"] * np.linalg.norm(v["B"]),
                                    phi=math.atan2(v["B"][2], v["B"][0]) if v["m"] else 0.0)
    return np.array([x, 0.0, z])


# ------------------------------------------------------------------------------ magdrake
def run_magdrake(rod: Rod, load: str, N: int, duration: float, time_step: float) -> dict:
    from pydrake.common.value import AbstractValue
    from pydrake.math import RigidTransform
    from pydrake.multibody.math import SpatialForce
    from pydrake.multibody.plant import AddMultibodyPlant, ExternallyAppliedSpatialForce, MultibodyPlantConfig
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder, LeafSystem
    from pydrake.systems.primitives import ConstantValueSource

    from magdrake.models.rod import RodParameters, tip_magnet
    from magdrake.plant.continuum_robot import add_continuum_robot, connect_constant_desired_state, tip_pose

    class TipMagnetTorque(LeafSystem):
        """tau = m_W x B on the magnet's body (uniform field), from the plant's body poses."""

        def __init__(self, body_index, m_B, B_W):
            super().__init__()
            self._i, self._m, self._B = int(body_index), [float(c) for c in m_B], [float(c) for c in B_W]
            self._index = body_index
            self._poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
            self.DeclareAbstractOutputPort(
                "spatial_forces", lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]), self._calc)

        def _calc(self, context, output):
            R = self._poses.Eval(context)[self._i].rotation().matrix()
            mx, my, mz = (R[k, 0] * self._m[0] + R[k, 1] * self._m[1] + R[k, 2] * self._m[2] for k in range(3))
            bx, by, bz = self._B
            f = ExternallyAppliedSpatialForce()
            f.body_index = self._index
            f.p_BoBq_B = np.zeros(3)
            f.F_Bq_W = SpatialForce([my * bz - mz * by, mz * bx - mx * bz, mx * by - my * bx], [0.0, 0.0, 0.0])
            output.set_value([f])

    v = load_values(rod, load)
    p = RodParameters(length=rod.L, outer_diameter=2 * rod.r, inner_diameter=0.0, youngs_modulus=rod.E,
                      density=rod.rho, n_segments=N, damping_ratio=1.0)
    builder = DiagramBuilder()
    plant, sg = AddMultibodyPlant(MultibodyPlantConfig(time_step=time_step, discrete_contact_approximation="sap"),
                                  builder)
    plant.mutable_gravity_field().set_gravity_vector(v["g"])
    magnets = [tip_magnet(p, v["m"])] if v["m"] else []
    h = add_continuum_robot(plant, p, insertion="fixed", magnets=magnets, scene_graph=sg, collision=False,
                            visual=False)
    plant.Finalize()
    connect_constant_desired_state(builder, plant, h)
    if v["m"]:
        mag = h.magnets[0]
        torque = builder.AddSystem(TipMagnetTorque(mag.body.index(), mag.moment_B, v["B"]))
        builder.Connect(plant.get_body_poses_output_port(), torque.get_input_port(0))
        builder.Connect(torque.get_output_port(0), plant.get_applied_spatial_force_input_port())
    elif np.any(v["F"]) or np.any(v["M"]):
        f = ExternallyAppliedSpatialForce()
        f.body_index = h.tip_body.index()
        f.p_BoBq_B = np.array([p.body_lengths[-1], 0.0, 0.0])  # the tip point s = L
        f.F_Bq_W = SpatialForce(v["M"], v["F"])
        src = builder.AddSystem(ConstantValueSource(AbstractValue.Make([f])))
        builder.Connect(src.get_output_port(), plant.get_applied_spatial_force_input_port())
    sim = Simulator(builder.Build())
    sim.Initialize()
    ctx = plant.GetMyContextFromRoot(sim.get_mutable_context())
    c0 = time.process_time()
    sim.AdvanceTo(duration)
    cpu = time.process_time() - c0
    tip = tip_pose(plant, ctx, h).translation()
    speeds = [np.linalg.norm(plant.EvalBodySpatialVelocityInWorld(ctx, b).translational()) for b in h.bodies]
    steps = round(duration / time_step)
    return dict(code="magdrake", N=N, dt=time_step, tip=tip, cpu=cpu, rtf=duration / cpu,
                us_step=1e6 * cpu / steps, settle=float(max(speeds)))


# ------------------------------------------------------------------------------ PyElastica
def _pyelastica():
    import elastica as ea

    # PyElastica's factory warns on the root logger when rho I l < 1e-8 kg m^2 (ours is ~7e-13: a
    # thin soft rod); the check is a sanity message, the values are used as given.
    logging.getLogger().addFilter(lambda rec: "smaller than tolerance" not in rec.getMessage())

    class Collection(ea.BaseSystemCollection, ea.Constraints, ea.Forcing, ea.Damping):
        pass

    class TipMagnet(ea.NoForces):
        """Torque m d_3 x B on the last element (uniform field, no force), in its material frame."""

        def __init__(self, moment, B):
            super().__init__()
            self.m, self.B = float(moment), np.asarray(B, float)

        def apply_torques(self, system, time=0.0):
            Q = system.director_collection[:, :, -1]
            tau_W = np.cross(self.m * Q[2], self.B)
            system.external_torques[:, -1] += Q @ tau_W

    class TipMoment(ea.NoForces):
        def __init__(self, M_W):
            super().__init__()
            self.M = np.asarray(M_W, float)

        def apply_torques(self, system, time=0.0):
            system.external_torques[:, -1] += system.director_collection[:, :, -1] @ self.M

    return ea, Collection, TipMagnet, TipMoment


def build_pyelastica(rod: Rod, load: str, N: int, dt: float):
    ea, Collection, TipMagnet, TipMoment = _pyelastica()
    v = load_values(rod, load)
    sim = Collection()
    cr = ea.CosseratRod.straight_rod(N, np.zeros(3), np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]),
                                     rod.L, rod.r, rod.rho, youngs_modulus=rod.E, shear_modulus=rod.E / 3.0)
    sim.append(cr)
    sim.constrain(cr).using(ea.OneEndFixedBC, constrained_position_idx=(0,), constrained_director_idx=(0,))
    if v["m"]:
        sim.add_forcing_to(cr).using(TipMagnet, v["m"], v["B"])
    if np.any(v["M"]):
        sim.add_forcing_to(cr).using(TipMoment, v["M"])
    if np.any(v["F"]):
        sim.add_forcing_to(cr).using(ea.EndpointForces, np.zeros(3), v["F"], ramp_up_time=1e-12)
    if np.any(v["g"]):
        sim.add_forcing_to(cr).using(ea.GravityForces, acc_gravity=v["g"])
    sim.dampen(cr).using(ea.AnalyticalLinearDamper, uniform_damping_constant=2.0 * rod.w1, time_step=dt)
    sim.finalize()
    return sim, cr, ea.PositionVerlet()


def _stable(rod, load, N, dt, horizon):
    sim, cr, stepper = build_pyelastica(rod, load, N, dt)
    t = 0.0
    for _ in range(max(1, round(horizon / dt))):
        t = stepper.step(sim, t, dt)
    x = cr.position_collection
    return bool(np.all(np.isfinite(x)) and np.abs(x).max() < 2 * rod.L
                and np.all(np.isfinite(cr.velocity_collection)) and np.abs(cr.velocity_collection).max() < 10.0)


def largest_stable_step(rod: Rod, load: str, N: int, horizon: float = 0.1, iters: int = 5) -> float:
    """Largest PositionVerlet step that stays bounded over ``horizon`` s (bisection in log dt)."""
    hi = 1e-3
    while _stable(rod, load, N, hi, horizon):
        hi *= 2.0
    lo = hi / 2.0
    while not _stable(rod, load, N, lo, horizon):
        hi, lo = lo, lo / 2.0
        if lo < 1e-8:
            raise RuntimeError(f"PyElastica: no stable step above 1e-8 s for {load}, N = {N}")
    for _ in range(iters):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if _stable(rod, load, N, mid, horizon) else (lo, mid)
    return lo


def run_pyelastica(rod: Rod, load: str, N: int, duration: float) -> dict:
    dt_max = largest_stable_step(rod, load, N)
    dt = 0.9 * dt_max
    for _ in range(3):
        steps = max(1, round(duration / dt))
        dt = duration / steps
        sim, cr, stepper = build_pyelastica(rod, load, N, dt)
        t = 0.0
        c0 = time.process_time()
        for _ in range(steps):
            t = stepper.step(sim, t, dt)
        cpu = time.process_time() - c0
        if np.all(np.isfinite(cr.position_collection)):
            break
        dt *= 0.5  # unstable over the full run: halve and rerun
    tip = cr.position_collection[:, -1].copy()
    settle = float(np.linalg.norm(cr.velocity_collection, axis=0).max())
    return dict(code="PyElastica", N=N, dt=dt, dt_max=dt_max, tip=tip, cpu=cpu, rtf=duration / cpu,
                us_step=1e6 * cpu / steps, settle=settle)


def warm_up_pyelastica(rod: Rod):
    """Compile (or load from numba's cache) every kernel used, before any timing."""
    for load in LOADS:
        sim, cr, stepper = build_pyelastica(rod, load, 10, 1e-5)
        t = 0.0
        for _ in range(20):
            t = stepper.step(sim, t, 1e-5)


# ------------------------------------------------------------------------------ main
def growth_exponent(rows):
    """k in cost per simulated second ~ N^k, from the smallest and largest N."""
    rows = sorted(rows, key=lambda r: r["N"])
    a, b = rows[0], rows[-1]
    if a["N"] == b["N"]:
        return float("nan")
    return math.log(b["cpu"] / a["cpu"]) / math.log(b["N"] / a["N"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=5.0, help="simulated seconds per run (settles the rod)")
    ap.add_argument("--n", type=int, nargs="+", default=[20, 60, 120], help="numbers of elements (magdrake)")
    ap.add_argument("--pe-n", type=int, nargs="+", default=[20, 60],
                    help="numbers of elements (PyElastica; its step shrinks with the element length)")
    ap.add_argument("--loads", nargs="+", default=list(LOADS), choices=LOADS)
    ap.add_argument("--md-time-step", type=float, default=1e-3, help="magdrake plant step, s")
    ap.add_argument("--no-pyelastica", action="store_true")
    args = ap.parse_args(argv)
    rod = Rod()
    print(f"rod: L {1e3 * rod.L:g} mm, r {1e3 * rod.r:g} mm, E {rod.E / 1e6:g} MPa, rho {rod.rho:g} kg/m^3, "
          f"EI {rod.EI:.4g} N m^2, w1 {rod.w1:.3f} rad/s, q L^3/EI {rod.mu * GRAVITY * rod.L**3 / rod.EI:.1f}; "
          f"{args.duration:g} s simulated per run")
    if not args.no_pyelastica:
        from importlib.metadata import version

        print(f"PyElastica {version('pyelastica')}, numba {version('numba')}")
        warm_up_pyelastica(rod)
    results = {}
    print(f"{'load':10s} {'code':10s} {'N':>4s} {'dt s':>8s} {'dt_max s':>8s} {'us/step':>8s} {'RTF':>7s} "
          f"{'error %L':>9s} {'settle m/s':>10s}")
    for load in args.loads:
        ref = reference_tip(rod, load)
        rows = []
        for N in sorted(set(args.n) | set(args.pe_n)):
            runs = [run_magdrake(rod, load, N, args.duration, args.md_time_step)] if N in args.n else []
            if not args.no_pyelastica and N in args.pe_n:
                runs.append(run_pyelastica(rod, load, N, args.duration))
            for r in runs:
                r["err"] = float(np.linalg.norm(r["tip"] - ref) / rod.L)
                rows.append(r)
                print(f"{load:10s} {r['code']:10s} {N:4d} {r['dt']:8.2e} {r.get('dt_max', float('nan')):8.2e} "
                      f"{r['us_step']:8.1f} {r['rtf']:7.3f} {100 * r['err']:9.4f} {r['settle']:10.2e}", flush=True)
        results[load] = rows
    print()
    print("summary: magdrake at N = %d against the cheapest PyElastica run at least as accurate" % min(args.n))
    for load, rows in results.items():
        md = [r for r in rows if r["code"] == "magdrake"]
        pe = [r for r in rows if r["code"] == "PyElastica"]
        md0 = min(md, key=lambda r: r["N"])
        line = f"  {load:10s} magdrake N={md0['N']}: err {100 * md0['err']:.4f} %L, RTF {md0['rtf']:.3f}"
        if pe:
            ok = [r for r in pe if r["err"] <= md0["err"]]
            if ok:
                best = min(ok, key=lambda r: r["cpu"])
                line += (f"; PyElastica N={best['N']} err {100 * best['err']:.4f} %L, RTF {best['rtf']:.3f}: "
                         f"speed-up {md0['rtf'] / best['rtf']:.1f}x")
            else:
                best = min(pe, key=lambda r: r["err"])
                line += (f"; no PyElastica run as accurate (best N={best['N']}: err {100 * best['err']:.4f} %L, "
                         f"RTF {best['rtf']:.3f}): speed-up > {md0['rtf'] / best['rtf']:.1f}x")
            line += f"; cost ~ N^k: magdrake k = {growth_exponent(md):.2f}, PyElastica k = {growth_exponent(pe):.2f}"
        else:
            line += f"; cost ~ N^k: magdrake k = {growth_exponent(md):.2f}"
        print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

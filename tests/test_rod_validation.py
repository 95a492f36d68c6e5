"""Continuum robot in a MultibodyPlant against independent beam theory.

References are solved here, never taken from the code under test: Euler-Bernoulli closed forms,
the elastica (scipy solve_bvp) and the implicit tip-angle equation (scipy brentq).  The rod is
along +x of its entry frame, clamped at s = 0 (insertion "fixed") unless stated otherwise.
"""
import math

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import (
    AddMultibodyPlant,
    ExternallyAppliedSpatialForce,
    MultibodyPlantConfig,
)
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantValueSource
from scipy.integrate import solve_bvp
from scipy.optimize import brentq

from magdrake.models.rod import RodParameters, tip_magnet
from magdrake.plant.continuum_robot import (
    add_continuum_robot,
    centerline_points,
    connect_constant_desired_state,
    desired_state,
    insertion_position,
    tip_direction,
    tip_pose,
)

TIME_STEP = 1e-3
# Paper Table I (validation I): L 300 mm, OD 1.5 mm, ID 1.0 mm, E 120 MPa, tip moment 0.025 A m^2.
CATHETER = dict(length=0.3, outer_diameter=1.5e-3, inner_diameter=1.0e-3, youngs_modulus=120e6,
                density=1100.0)
TIP_MOMENT = 0.025


def rod(**kw):
    args = dict(CATHETER)
    args.update(kw)
    return RodParameters(**args)


# ------------------------------------------------------------------------------------------------
# Test systems and harness
# ------------------------------------------------------------------------------------------------
class UniformFieldTorque(LeafSystem):
    """tau = m_W x B on each magnet's body (uniform field: no force), from the true body poses."""

    def __init__(self, handle, B_W):
        super().__init__()
        self._mags = [(m.body.index(), np.asarray(m.moment_B, float)) for m in handle.magnets]
        self._B = np.asarray(B_W, float)
        self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self.DeclareAbstractOutputPort(
            "spatial_forces", lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]), self._calc)

    def _calc(self, context, output):
        poses = self.get_input_port(0).Eval(context)
        forces = []
        for index, m_B in self._mags:
            m_W = poses[int(index)].rotation() @ m_B
            f = ExternallyAppliedSpatialForce()
            f.body_index = index
            f.p_BoBq_B = np.zeros(3)
            f.F_Bq_W = SpatialForce(np.cross(m_W, self._B), np.zeros(3))
            forces.append(f)
        output.set_value(forces)


class InsertionCommand(LeafSystem):
    """Desired state for the rod: insertion ramp q_d(t), v_d(t); zero bend targets."""

    def __init__(self, plant, handle, profile):
        super().__init__()
        self._plant, self._handle, self._profile = plant, handle, profile
        n = 2 * plant.num_actuators(handle.model_instance)
        self.DeclareVectorOutputPort("desired_state", n, self._calc)

    def _calc(self, context, output):
        q, v = self._profile(context.get_time())
        output.SetFromVector(desired_state(self._plant, self._handle, insertion_position=q,
                                           insertion_velocity=v))


def simulate(params, *, T, gravity=True, insertion="fixed", magnets=(), tip_force_W=None,
             tip_torque_W=None, field_W=None, X_WEntry=None, command=None, check=None, **add_kw):
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(
        MultibodyPlantConfig(time_step=TIME_STEP, discrete_contact_approximation="sap"), builder)
    if not gravity:
        plant.mutable_gravity_field().set_gravity_vector([0.0, 0.0, 0.0])
    h = add_continuum_robot(plant, params, insertion=insertion, magnets=list(magnets),
                            scene_graph=scene_graph, X_WEntry=X_WEntry, **add_kw)
    plant.Finalize()
    if command is None:
        connect_constant_desired_state(builder, plant, h)
    else:
        cmd = builder.AddSystem(InsertionCommand(plant, h, command))
        builder.Connect(cmd.get_output_port(), plant.get_desired_state_input_port(h.model_instance))
    if tip_force_W is not None or tip_torque_W is not None:
        f = ExternallyAppliedSpatialForce()
        f.body_index = h.tip_body.index()
        f.p_BoBq_B = np.array([params.body_lengths[-1], 0.0, 0.0])  # the tip point s = L
        tau = np.zeros(3) if tip_torque_W is None else np.asarray(tip_torque_W, float)
        force = np.zeros(3) if tip_force_W is None else np.asarray(tip_force_W, float)
        f.F_Bq_W = SpatialForce(tau, force)
        src = builder.AddSystem(ConstantValueSource(AbstractValue.Make([f])))
        builder.Connect(src.get_output_port(), plant.get_applied_spatial_force_input_port())
    if field_W is not None:
        torque = builder.AddSystem(UniformFieldTorque(h, field_W))
        builder.Connect(plant.get_body_poses_output_port(), torque.get_input_port(0))
        builder.Connect(torque.get_output_port(0), plant.get_applied_spatial_force_input_port())
    diagram = builder.Build()
    sim = Simulator(diagram)
    ctx = plant.GetMyContextFromRoot(sim.get_mutable_context())
    if check is None:
        sim.AdvanceTo(T)
    else:
        check(sim, plant, ctx, h)
    return plant, ctx, h, scene_graph, sim


# ------------------------------------------------------------------------------------------------
# Independent references
# ------------------------------------------------------------------------------------------------
def elastica_clamped(L, load, *, steps=8):
    """Planar elastica, clamped at s = 0, free at s = L, loaded by a vertical force.

    theta(s) is the tangent angle from +x toward +z.  With n(s) the internal force and the load
    pointing -z, moment balance m' + r' x n = 0 gives EI theta'' = W(s) cos(theta), where
    W(s)/EI = ``load(s)`` is the downward load carried beyond s (P for a tip force P,
    q (L - s) for a uniform weight q).  BCs: theta(0) = 0, theta'(L) = 0 (free end).
    Solved with continuation in the load.  Returns the tip (x, z).
    """
    s = np.linspace(0.0, L, 101)
    y = np.vstack([np.zeros_like(s), np.zeros_like(s), s, np.zeros_like(s)])
    for lam in np.linspace(1.0 / steps, 1.0, steps):
        def f(s, y, lam=lam):
            return np.vstack([y[1], lam * load(s) * np.cos(y[0]), np.cos(y[0]), np.sin(y[0])])

        def bc(ya, yb):
            return np.array([ya[0], yb[1], ya[2], ya[3]])

        sol = solve_bvp(f, bc, s, y, tol=1e-9, max_nodes=100000)
        assert sol.success, sol.message
        s, y = sol.x, sol.y
    return y[2, -1], y[3, -1]


def end_moment_tip_angle(lam, phi):
    """Root of theta = lam sin(phi - theta), lam = m B L / EI, on the stable branch.

    A pure end moment M = m B sin(phi - theta_tip) is uniform along the rod (no force), so the
    curvature is uniform and theta_tip = M L / EI.  The equilibrium is stable where
    1 + lam cos(phi - theta) > 0; on [phi - pi/2, phi] the residual is monotonic.
    """
    f = lambda th: th - lam * math.sin(phi - th)
    lo = max(0.0, phi - math.pi / 2)
    return brentq(f, lo, phi, xtol=1e-14)


def end_moment_elastica_bvp(L, EI, mB, phi, theta_guess):
    """The same problem as a BVP of the full elastica with the moment as unknown parameter.

    theta' = M/EI, x' = cos theta, y' = sin theta; theta(0) = x(0) = y(0) = 0,
    M = m B sin(phi - theta(L)).  Returns (theta_tip, x_tip, y_tip).
    """
    s = np.linspace(0.0, L, 51)
    y0 = np.vstack([theta_guess * s / L, s, np.zeros_like(s)])

    def f(s, y, p):
        return np.vstack([np.full_like(s, p[0] / EI), np.cos(y[0]), np.sin(y[0])])

    def bc(ya, yb, p):
        return np.array([ya[0], ya[1], ya[2], p[0] - mB * math.sin(phi - yb[0])])

    sol = solve_bvp(f, bc, s, y0, p=[EI * theta_guess / L], tol=1e-10)
    assert sol.success, sol.message
    return sol.y[0, -1], sol.y[1, -1], sol.y[2, -1]


# ------------------------------------------------------------------------------------------------
# 1. Cantilever with a tip force
# ------------------------------------------------------------------------------------------------
def tip_force_error(N, *, load_factor, L=0.1, T=1.0):
    """Relative tip-deflection error vs Euler-Bernoulli F L^3 / (3 EI), F = load_factor EI/L^2."""
    p = rod(length=L, n_segments=N, damping_ratio=1.0)
    F = load_factor * p.bending_rigidity / L**2
    plant, ctx, h, _, _ = simulate(p, T=T, gravity=False, tip_force_W=[0.0, 0.0, -F])
    w = -tip_pose(plant, ctx, h).translation()[2]
    return w / (F * L**3 / (3 * p.bending_rigidity)) - 1.0, plant, ctx, h


def test_cantilever_tip_force_small_deflection():
    # F L^2 / EI = 1e-3: geometric nonlinearity ~1e-7, far below the tolerance.
    N = 20
    err, plant, ctx, h = tip_force_error(N, load_factor=1e-3)
    assert abs(err) < 5e-3
    # Midpoint-rule quadrature of w = int F (L-s)^2 / EI ds over N joints: sum (k-1/2)^2 gives
    # a relative error of exactly -1/(4 N^2) (derived by hand, docs/continuum_robot.md).
    assert err == pytest.approx(-1.0 / (4 * N * N), abs=2e-5)
    assert np.all(np.isfinite(plant.GetPositions(ctx)))


def test_cantilever_tip_force_large_deflection_vs_elastica():
    L, N = 0.1, 20
    p = rod(length=L, n_segments=N, damping_ratio=1.0)
    F = 3.0 * p.bending_rigidity / L**2  # tip drops by ~0.6 L
    plant, ctx, h, _, _ = simulate(p, T=1.0, gravity=False, tip_force_W=[0.0, 0.0, -F])
    x, _, z = tip_pose(plant, ctx, h).translation()
    x_ref, z_ref = elastica_clamped(L, lambda s: np.full_like(s, F / p.bending_rigidity))
    assert z == pytest.approx(z_ref, rel=5e-3)
    assert x == pytest.approx(x_ref, rel=5e-3)
    assert math.hypot(x - x_ref, z - z_ref) < 2e-3 * L


# ------------------------------------------------------------------------------------------------
# 2. Tip magnet in a uniform field
# ------------------------------------------------------------------------------------------------
def magnet_case(N, theta_deg, *, alpha_deg=45.0, T=2.5):
    """Rod with a tip magnet in a uniform field at angle phi = theta + alpha from the rod (x-y
    plane).  The load lam = m B L / EI = theta / sin(alpha) is chosen for a tip angle near
    theta; the reference angle is then solved independently from (lam, phi)."""
    p = rod(n_segments=N, damping_ratio=1.0)
    L, EI = p.length, p.bending_rigidity
    phi = math.radians(theta_deg + alpha_deg)
    lam = math.radians(theta_deg) / math.sin(math.radians(alpha_deg))
    B = lam * EI / (TIP_MOMENT * L)
    B_W = B * np.array([math.cos(phi), math.sin(phi), 0.0])
    plant, ctx, h, _, _ = simulate(p, T=T, gravity=False, magnets=[tip_magnet(p, TIP_MOMENT)],
                                   field_W=B_W)
    t = tip_direction(plant, ctx, h)
    angle = math.atan2(t[1], t[0])
    return dict(angle=angle, tip=tip_pose(plant, ctx, h).translation(), lam=lam, phi=phi, B=B,
                L=L, EI=EI, t=t, plant=plant, ctx=ctx, h=h)


@pytest.mark.parametrize("theta_deg", [10.0, 45.0, 90.0, 120.0])
def test_tip_magnet_uniform_field_vs_elastica(theta_deg):
    N = 20
    c = magnet_case(N, theta_deg)
    ref = end_moment_tip_angle(c["lam"], c["phi"])
    # The residual changes sign only once on [0, phi]: the stable root is the one reached.
    grid = np.linspace(0, c["phi"], 2001)
    res = grid - c["lam"] * np.sin(c["phi"] - grid)
    assert np.count_nonzero(np.diff(np.sign(res))) == 1
    # Cross-check the closed-form reasoning with the full elastica BVP.
    th_bvp, x_bvp, y_bvp = end_moment_elastica_bvp(c["L"], c["EI"], TIP_MOMENT * c["B"], c["phi"],
                                                   theta_guess=0.5 * c["phi"])
    assert th_bvp == pytest.approx(ref, rel=1e-8)
    R = c["L"] / ref
    assert x_bvp == pytest.approx(R * math.sin(ref), rel=1e-7)
    assert y_bvp == pytest.approx(R * (1 - math.cos(ref)), rel=1e-7, abs=1e-12)
    assert 0.9 * math.radians(theta_deg) < ref < 1.1 * math.radians(theta_deg)
    # The simulated tip angle (exact for any N: uniform moment) and position (O(1/N^2)).
    assert c["angle"] == pytest.approx(ref, rel=5e-3)
    assert abs(c["t"][2]) < 1e-9  # planar
    assert np.linalg.norm(c["tip"] - [x_bvp, y_bvp, 0.0]) < 5e-3 * c["L"]


# ------------------------------------------------------------------------------------------------
# 3. Gravity sag of a horizontal cantilever (large deflection)
# ------------------------------------------------------------------------------------------------
def gravity_case(N, *, L=0.3, T=3.0):
    p = rod(length=L, n_segments=N, damping_ratio=1.0)
    plant, ctx, h, _, _ = simulate(p, T=T, gravity=True)
    g = -plant.gravity_field().gravity_vector()[2]
    q_over_EI = p.mass_per_length * g / p.bending_rigidity
    x_ref, z_ref = elastica_clamped(L, lambda s: q_over_EI * (L - s))
    x, _, z = tip_pose(plant, ctx, h).translation()
    return x, z, x_ref, z_ref, q_over_EI * L**3, plant, ctx, h


def test_gravity_sag_catheter_vs_heavy_elastica():
    # The paper's catheter sags far beyond small-deflection theory (q L^3 / EI ~ 12; the linear
    # q L^4 / 8 EI would be 0.45 m > L), so the reference is the heavy elastica BVP.
    x, z, x_ref, z_ref, load, plant, ctx, h = gravity_case(20)
    assert load > 10.0
    assert z == pytest.approx(z_ref, rel=5e-3)
    assert x == pytest.approx(x_ref, rel=5e-3)
    assert np.abs(plant.GetVelocities(ctx)).max() < 1e-4  # settled


def test_gravity_sag_small_deflection_closed_form():
    L, N = 0.03, 20
    p = rod(length=L, n_segments=N, damping_ratio=1.0)
    plant, ctx, h, _, _ = simulate(p, T=0.3, gravity=True)
    g = -plant.gravity_field().gravity_vector()[2]
    w_ref = p.mass_per_length * g * L**4 / (8 * p.bending_rigidity)
    assert w_ref < 2e-3 * L  # small deflection: nonlinear terms ~ (w/L)^2
    w = -tip_pose(plant, ctx, h).translation()[2]
    assert w == pytest.approx(w_ref, rel=5e-3)
    # Midpoint rule for w = int q (L-s)^3 / (2 EI) ds: sum (k-1/2)^3 = N^4/4 - N^2/8, i.e. a
    # relative error of exactly -1/(2 N^2) for the discrete model.
    assert w / w_ref - 1 == pytest.approx(-1.0 / (2 * N * N), abs=5e-5)


# ------------------------------------------------------------------------------------------------
# 4. Torsion, entry pose, pre-curvature, geometry
# ------------------------------------------------------------------------------------------------
def test_torsion_tip_torque():
    L, N = 0.1, 10
    p = rod(length=L, n_segments=N, torsion=True, damping_ratio=1.0)
    Tq = 0.2 * p.torsional_rigidity / L  # 0.2 rad of twist
    plant, ctx, h, _, _ = simulate(p, T=0.3, gravity=False, tip_torque_W=[Tq, 0.0, 0.0])
    R = tip_pose(plant, ctx, h).rotation().matrix()
    twist = math.atan2(R[2, 1], R[1, 1])
    assert twist == pytest.approx(Tq * L / p.torsional_rigidity, rel=5e-3)
    np.testing.assert_allclose(R[:, 0], [1, 0, 0], atol=1e-6)


def test_entry_pose_and_constant_insertion():
    p = rod(length=0.1, n_segments=5)
    X_WE = RigidTransform(RollPitchYaw(0.3, -0.4, 1.1), [0.1, -0.2, 0.3])

    def run(insertion, q):
        builder = DiagramBuilder()
        plant, sg = AddMultibodyPlant(MultibodyPlantConfig(time_step=TIME_STEP, discrete_contact_approximation="sap"), builder)
        plant.mutable_gravity_field().set_gravity_vector([0, 0, 0])
        h = add_continuum_robot(plant, p, insertion=insertion, X_WEntry=X_WE, scene_graph=sg,
                                initial_insertion=q)
        plant.Finalize()
        connect_constant_desired_state(builder, plant, h, insertion_position=q)
        sim = Simulator(builder.Build())
        sim.AdvanceTo(0.05)
        ctx = plant.GetMyContextFromRoot(sim.get_context())
        return plant, ctx, h

    plant, ctx, h = run("fixed", 0.0)
    np.testing.assert_allclose(tip_pose(plant, ctx, h).translation(), X_WE @ np.array([0.1, 0, 0]), atol=1e-9)
    np.testing.assert_allclose(tip_direction(plant, ctx, h), X_WE.rotation().matrix()[:, 0], atol=1e-9)
    pts = centerline_points(plant, ctx, h)
    assert pts.shape == (7, 3)
    np.testing.assert_allclose(pts[0], X_WE.translation(), atol=1e-12)
    plant, ctx, h = run("prismatic", 0.02)
    np.testing.assert_allclose(tip_pose(plant, ctx, h).translation(), X_WE @ np.array([0.12, 0, 0]), atol=1e-9)
    assert insertion_position(plant, ctx, h) == pytest.approx(0.02, abs=1e-9)


def test_precurved_rest_shape_via_desired_state():
    # Rest angle theta0 at every bend_z joint: with no load the tip turns by N theta0 (statics
    # of k (q - q_d) = 0), the chord of a circular arc.
    p = rod(length=0.1, n_segments=5, damping_ratio=1.0)
    theta0 = 0.1
    builder = DiagramBuilder()
    plant, sg = AddMultibodyPlant(MultibodyPlantConfig(time_step=TIME_STEP, discrete_contact_approximation="sap"), builder)
    plant.mutable_gravity_field().set_gravity_vector([0, 0, 0])
    h = add_continuum_robot(plant, p, insertion="fixed", scene_graph=sg)
    plant.Finalize()
    from pydrake.systems.primitives import ConstantVectorSource
    xd = desired_state(plant, h, joint_positions={j.name(): theta0 for j in h.bend_z_joints})
    src = builder.AddSystem(ConstantVectorSource(xd))
    builder.Connect(src.get_output_port(), plant.get_desired_state_input_port(h.model_instance))
    sim = Simulator(builder.Build())
    sim.AdvanceTo(0.5)
    ctx = plant.GetMyContextFromRoot(sim.get_context())
    t = tip_direction(plant, ctx, h)
    assert math.atan2(t[1], t[0]) == pytest.approx(5 * theta0, rel=1e-6)
    with pytest.raises(ValueError, match="insertion"):
        desired_state(plant, h, insertion_position=0.01)
    with pytest.raises(ValueError, match="no actuated joint"):
        desired_state(plant, h, joint_positions={"nope": 0.1})


@pytest.mark.parametrize("self_collision", [False, True])
def test_collision_geometry_and_self_filter(self_collision):
    p = rod(length=0.1, n_segments=10)
    calls = []

    def props(i, body):
        calls.append(i)
        return None

    plant, ctx, h, sg, sim = simulate(p, T=0.0, gravity=False, proximity_properties=props,
                                      self_collision=self_collision)
    assert len(h.collision_geometries) == p.num_bodies == len(calls)
    inspector = sg.model_inspector()
    ids = h.collision_geometries
    assert inspector.CollisionFiltered(ids[0], ids[1])  # overlapping neighbours
    assert inspector.CollisionFiltered(ids[3], ids[5])
    assert inspector.CollisionFiltered(ids[0], ids[6]) == (not self_collision)
    sg_ctx = sg.GetMyContextFromRoot(sim.get_context())
    assert len(sg.get_query_output_port().Eval(sg_ctx).ComputePointPairPenetration()) == 0


def test_builder_argument_validation():
    p = rod(n_segments=4)
    builder = DiagramBuilder()
    plant, sg = AddMultibodyPlant(MultibodyPlantConfig(time_step=TIME_STEP, discrete_contact_approximation="sap"), builder)
    with pytest.raises(ValueError, match="insertion"):
        add_continuum_robot(plant, p, insertion="sliding", scene_graph=sg)
    with pytest.raises(ValueError, match="scene_graph"):
        add_continuum_robot(plant, p, name="a")
    with pytest.raises(ValueError, match="proximity_properties"):
        add_continuum_robot(plant, p, name="b", scene_graph=sg, proximity_properties=3.0)
    builder2 = DiagramBuilder()
    plant2, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.0), builder2)
    with pytest.raises(ValueError, match="discrete"):
        add_continuum_robot(plant2, p, collision=False)
    builder3 = DiagramBuilder()
    plant3, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=TIME_STEP, discrete_contact_approximation="tamsi"), builder3)
    with pytest.raises(ValueError, match="SAP"):
        add_continuum_robot(plant3, p, collision=False)


# ------------------------------------------------------------------------------------------------
# 5. Stability of the paper's catheter and the insertion drive
# ------------------------------------------------------------------------------------------------
ADVANCE = 0.02   # m
SPEED = 0.035    # m/s (paper use case II insertion speed)
T0 = 0.2


def insertion_profile(t):
    """Advance ADVANCE at SPEED starting at T0, then hold."""
    t1 = T0 + ADVANCE / SPEED
    if t < T0:
        return 0.0, 0.0
    if t < t1:
        return SPEED * (t - T0), SPEED
    return ADVANCE, 0.0


@pytest.fixture(scope="module")
def catheter_run():
    p = rod(n_segments=40)  # 1.5/1.0 mm, E 120 MPa, 300 mm, default damping ratio 0.5
    record = {"t": [], "q": [], "qd": [], "finite": True}

    def check(sim, plant, ctx, h):
        for t in np.arange(0.05, 2.0 + 1e-9, 0.05):
            sim.AdvanceTo(t)
            x = plant.GetPositionsAndVelocities(ctx)
            record["finite"] &= bool(np.all(np.isfinite(x)))
            record["t"].append(t)
            record["q"].append(insertion_position(plant, ctx, h))
            record["qd"].append(insertion_profile(t)[0])

    plant, ctx, h, _, _ = simulate(p, T=2.0, gravity=True, insertion="prismatic",
                                   command=insertion_profile, check=check)
    record.update(plant=plant, ctx=ctx, h=h, p=p)
    return record


def test_catheter_40_segments_stable_with_gravity(catheter_run):
    r = catheter_run
    assert r["finite"]
    plant, ctx, h = r["plant"], r["ctx"], r["h"]
    pts = centerline_points(plant, ctx, h)
    # Inextensible: the polyline through joints is no longer than the rod.
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    assert seg.sum() <= r["p"].length + 1e-9
    np.testing.assert_allclose(seg, r["p"].body_lengths, rtol=1e-9)
    assert tip_pose(plant, ctx, h).translation()[2] < -0.1  # it sags under gravity


def test_insertion_drive_advances_commanded_distance(catheter_run):
    r = catheter_run
    q = np.array(r["q"])
    qd = np.array(r["qd"])
    assert q[-1] == pytest.approx(ADVANCE, abs=5e-5)
    assert np.max(np.abs(q - qd)) < 5e-4  # tracks the ramp (velocity feed-forward)
    base = r["plant"].EvalBodyPoseInWorld(r["ctx"], r["h"].bodies[0]).translation()
    np.testing.assert_allclose(base, [ADVANCE, 0.0, 0.0], atol=5e-5)


# ------------------------------------------------------------------------------------------------
# 6. Convergence sweeps (slow): errors shrink ~ 1/N^2
# ------------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_convergence_tip_force():
    errs = [abs(tip_force_error(N, load_factor=1e-3)[0]) for N in (5, 10, 20, 40, 80)]
    print("tip force |err|:", errs)
    for a, b in zip(errs, errs[1:]):
        assert 3.5 < a / b < 4.5


@pytest.mark.slow
def test_convergence_magnet_tip_position():
    errs = []
    for N in (5, 10, 20, 40):
        c = magnet_case(N, 120.0)
        ref = end_moment_tip_angle(c["lam"], c["phi"])
        R = c["L"] / ref
        errs.append(np.linalg.norm(c["tip"] - [R * math.sin(ref), R * (1 - math.cos(ref)), 0.0]) / c["L"])
        assert c["angle"] == pytest.approx(ref, rel=1e-4)
    print("magnet tip position err/L:", errs)
    for a, b in zip(errs, errs[1:]):
        assert 3.5 < a / b < 4.5


@pytest.mark.slow
def test_convergence_gravity():
    errs = []
    for N in (10, 20, 40):
        x, z, x_ref, z_ref, *_ = gravity_case(N, T=4.0)
        errs.append(abs(z / z_ref - 1))
    print("gravity tip drop |err|:", errs)
    for a, b in zip(errs, errs[1:]):
        assert 3.5 < a / b < 4.5

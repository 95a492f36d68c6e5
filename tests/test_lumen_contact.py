"""Lumen-wall contact: geometry, the penalty force system and catheter pushes through bent tubes.

Independent references: closed-form distances to a cylinder and a torus, finite differences of
the smooth minimum, the generator's own smooth_min, hand-computed penalty/friction forces,
direct iteration of the semi-implicit Euler map, numerical integration of the Winkler pressure,
the Lame form of the confined modulus, and the procedural anatomy's lumen mesh.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.math import SpatialVelocity
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import BodyIndex
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import TrajectorySource
from pydrake.trajectories import PiecewisePolynomial
from scipy.integrate import quad

from magdrake.builders.anatomy_contact import connect_anatomy_contact
from magdrake.models.anatomy.data_model import Anatomy, Branch, EntryPoint
from magdrake.models.anatomy.sdf import smooth_min
from magdrake.models.rod import RodParameters
from magdrake.plant.anatomy_contact import (
    METHODS,
    ContactMaterial,
    SheathLock,
    add_anatomy_contact,
    robot_body_contact_forces,
    tissue_hydroelastic_modulus,
    winkler_line_contact_stiffness,
)
from magdrake.plant.continuum_robot import add_continuum_robot, centerline_points, desired_state
from magdrake.systems.lumen_contact import (
    LumenContactForce,
    LumenGeometry,
    explicit_stability_numbers,
    smooth_min_weights,
    stable_penalty,
)

R_TUBE = 2.5e-3


def straight_tube(length=0.06, radius=R_TUBE, **kw):
    z = np.linspace(0.0, length, 31)
    pts = np.column_stack([z, np.zeros_like(z), np.zeros_like(z)])      # along +x
    return LumenGeometry([(pts, np.full(len(z), radius))], **kw)


def bent_tube_points(straight=0.010, bend_radius=0.020, angle=math.pi / 2, tail=0.020, ds=5e-4):
    """Centerline: +x for ``straight``, a bend of ``bend_radius`` towards +y, then straight."""
    a = np.arange(0.0, straight, ds)
    p1 = np.column_stack([a, 0 * a, 0 * a])
    phi = np.arange(0.0, angle, ds / bend_radius)
    p2 = np.column_stack([straight + bend_radius * np.sin(phi), bend_radius * (1 - np.cos(phi)), 0 * phi])
    end = np.array([straight + bend_radius * math.sin(angle), bend_radius * (1 - math.cos(angle)), 0.0])
    d = np.array([math.cos(angle), math.sin(angle), 0.0])
    b = np.arange(0.0, tail + 1e-12, ds)
    p3 = end + b[:, None] * d
    return np.vstack([p1, p2, p3]), d


def bent_tube_anatomy(radius=R_TUBE):
    pts, d_end = bent_tube_points()
    br = Branch(0, "tube", -1, 0, 0, pts, np.full(len(pts), radius))
    info = {"openings": [
        {"name": "inlet", "center": pts[0].tolist(), "outward_normal": [-1.0, 0.0, 0.0], "radius": radius, "branch_id": 0},
        {"name": "outlet", "center": pts[-1].tolist(), "outward_normal": d_end.tolist(), "radius": radius, "branch_id": 0},
    ]}
    e = np.zeros((0, 3))
    return Anatomy("bent_tube", {"wall_thickness": 0.001}, e, np.zeros((0, 3), int), e, np.zeros((0, 3), int),
                   e, np.zeros((0, 4), int), [br], {},
                   {"inlet": EntryPoint("inlet", pts[0].copy(), np.array([1.0, 0.0, 0.0]), 0)}, info)


# ------------------------------------------------------------------------------------------------
# Geometry
# ------------------------------------------------------------------------------------------------
def test_straight_tube_distance_and_normal_closed_form():
    g = straight_tube()
    rng = np.random.default_rng(1)
    P = np.column_stack([rng.uniform(0.005, 0.055, 400), rng.uniform(-4e-3, 4e-3, (400, 2))])
    rho = np.hypot(P[:, 1], P[:, 2])
    for exact in (True, False):
        q = g.query(P, exact=exact)
        band = (rho - R_TUBE > -g.band_inside + 2e-3) | exact
        assert np.allclose(q.phi[band], (rho - R_TUBE)[band], atol=1e-12)
        radial = np.column_stack([np.zeros(400), P[:, 1] / rho, P[:, 2] / rho])
        near = band & (np.abs(rho - R_TUBE) < 1e-3)
        assert np.allclose(q.normal[near], radial[near], atol=1e-12)
        assert np.allclose(q.radius[near], R_TUBE)


def test_torus_distance_closed_form_and_table_equals_exact():
    """Bent tube (quarter torus) against the exact torus distance; the cell table equals brute force."""
    Rb, r = 0.02, R_TUBE
    phi = np.linspace(0.0, math.pi / 2, 158)         # 0.2 mm chords: sagitta 0.25 um
    c = np.column_stack([Rb * np.sin(phi), Rb * (1 - np.cos(phi)), 0 * phi])
    g = LumenGeometry([(c, np.full(len(c), r))])
    rng = np.random.default_rng(2)
    ang = rng.uniform(0.1, math.pi / 2 - 0.1, 600)
    th = rng.uniform(0, 2 * math.pi, 600)
    rad = rng.uniform(0.5 * r, 1.6 * r, 600)
    # point at polar angle ang on the centre circle (centre (0, Rb, 0)), tube angle th, radius rad
    ctr = np.column_stack([Rb * np.sin(ang), Rb * (1 - np.cos(ang)), 0 * ang])
    outward = np.column_stack([np.sin(ang), -np.cos(ang), 0 * ang])        # away from the bend centre
    P = ctr + rad[:, None] * (np.cos(th)[:, None] * outward + np.sin(th)[:, None] * np.array([0, 0, 1.0]))
    ring = np.hypot(P[:, 0], P[:, 1] - Rb)
    ref = np.hypot(ring - Rb, P[:, 2]) - r
    qe = g.query(P, exact=True)
    assert np.max(np.abs(qe.phi - ref)) < 1e-6
    qt = g.query(P)
    inband = ref > -g.band_inside + g.cell_size
    assert np.array_equal(qt.phi[inband], qe.phi[inband])
    assert np.all(qt.phi[~inband] <= -g.band_inside + 1e-12)


def test_openings_free_beyond_plane():
    pts, d_end = bent_tube_points()
    a = bent_tube_anatomy()
    g = LumenGeometry.from_anatomy(a)
    P = np.array([pts[0] - [0.003, 0.0, 0.0], pts[-1] + 0.004 * d_end, pts[len(pts) // 2]])
    q = g.query(P, exact=True)
    assert np.isneginf(q.phi[0]) and np.isneginf(q.phi[1])
    # from_anatomy resamples to 2 mm chords: the centerline is off by at most the sagitta s^2 / (8 R)
    assert q.phi[2] == pytest.approx(-R_TUBE, abs=0.002**2 / (8 * 0.020))
    assert np.all(np.isfinite(g.query(pts[1:-1], exact=True).phi))     # the centerline itself stays inside


def test_smooth_min_weights_match_generator_and_finite_differences():
    rng = np.random.default_rng(3)
    a, b = rng.uniform(-1, 1, 500), rng.uniform(-1, 1, 500)
    k = 0.7
    v, wa, wb = smooth_min_weights(a, b, k)
    assert np.allclose(v, smooth_min(a, b, k), atol=1e-15)
    eps = 1e-7
    fa = (smooth_min(a + eps, b, k) - smooth_min(a - eps, b, k)) / (2 * eps)
    fb = (smooth_min(a, b + eps, k) - smooth_min(a, b - eps, k)) / (2 * eps)
    ok = np.abs(np.abs(a - b) - k) > 1e-5
    assert np.allclose(wa[ok], fa[ok], atol=1e-6) and np.allclose(wb[ok], fb[ok], atol=1e-6)
    assert np.allclose(wa + wb, 1.0)


def test_procedural_arch_lumen_mesh_on_zero_level():
    """The generator's lumen mesh (marching cubes of its own SDF) lies on phi = 0 of our union."""
    from magdrake.models.anatomy.anatomy_files import load_bundled_anatomy

    a = load_bundled_anatomy("aortic_arch")
    g = LumenGeometry.from_anatomy(a)
    v = a.lumen_vertices[::7]
    phi = g.signed_distance(v, exact=True)
    fin = np.isfinite(phi)
    assert fin.mean() > 0.99
    # tolerance: the documented mesh accuracy (edge sagitta + marching cubes), ~0.15 mm here
    assert np.max(np.abs(phi[fin])) < 2.0e-4
    for b in a.branches:                                       # centerline points are inside
        q = g.signed_distance(b.points, exact=True)
        assert np.all(q[np.isfinite(q)] < 0)


def _inside_any_box(P, C, R, S):
    covered = np.zeros(len(P), bool)
    for c, rm, s in zip(C, R, S):
        covered |= np.all(np.abs((P - c) @ rm) <= 0.5 * s + 1e-12, axis=1)
    return covered


def test_wall_boxes_cover_straight_tube_without_intruding():
    """No tile reaches into the lumen; every point between the circumscribed polygon's vertex
    radius r / cos(pi/M) and 0.3 mm outside the wall is inside a tile (no gap to slip through)."""
    g = straight_tube(length=0.03)
    M = 16
    w = g.wall_pieces(spacing=0.003, sectors=M, thickness=0.002)
    C, R, S = w.box_centres, w.box_rotations, w.box_sizes
    assert len(w.sphere_centres) == 0                    # a plain tube has no junction
    rng = np.random.default_rng(4)
    th = rng.uniform(0, 2 * math.pi, 3000)
    x = rng.uniform(0.005, 0.025, 3000)
    ring = lambda rad: np.column_stack([x, rad * np.cos(th), rad * np.sin(th)])
    assert not _inside_any_box(ring(np.full(3000, R_TUBE * (1 - 1e-6))), C, R, S).any()
    rad = rng.uniform(R_TUBE / math.cos(math.pi / M) + 1e-7, R_TUBE + 3e-4, 3000)
    assert _inside_any_box(ring(rad), C, R, S).all()
    # the tile faces touch the wall: points just outside the wall mid-sector are covered
    mid = np.column_stack([x, (R_TUBE + 1e-6) * np.cos(2 * math.pi * np.arange(3000) / M),
                           (R_TUBE + 1e-6) * np.sin(2 * math.pi * np.arange(3000) / M)])
    assert _inside_any_box(mid, C, R, S).all()


def test_geometry_argument_errors():
    with pytest.raises(ValueError, match="branches"):
        LumenGeometry([])
    with pytest.raises(ValueError, match="radii"):
        LumenGeometry([(np.zeros((3, 3)), np.zeros(3))])
    with pytest.raises(ValueError, match="points"):
        straight_tube().query(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="sectors"):
        straight_tube().wall_pieces(sectors=3)


# ------------------------------------------------------------------------------------------------
# Force model and explicit stability
# ------------------------------------------------------------------------------------------------
def test_explicit_stability_bound_matches_iteration():
    """a + 2b < 4 against direct iteration of v+ = v + dt/m(-kx - cv), x+ = x + dt v+."""
    m, dt = 1.0, 1.0
    for a, b in [(3.9, 0.0), (4.1, 0.0), (2.0, 0.9), (2.0, 1.1), (0.5, 1.7), (0.5, 1.8)]:
        num = explicit_stability_numbers(stiffness=a, damping=b, point_mass=m, time_step=dt)["normal"]
        x, v, peak = 1.0, 0.0, 0.0
        for _ in range(2000):
            v += dt / m * (-a * x - b * v)
            x += dt * v
            peak = max(peak, abs(x))
        # stable (|z| <= 1: bounded; an undamped one keeps oscillating) or growing without bound
        assert (peak < 100.0) == (num < 4.0), (a, b, peak)
        assert peak < 100.0 or peak > 1e6
    k, c = stable_penalty(2e-6, 1e-3)
    assert explicit_stability_numbers(stiffness=k, damping=c, point_mass=2e-6, time_step=1e-3)["normal"] == pytest.approx(3.0)


def _one_rod_plant(X_WE, n=2, length=0.015):
    builder = DiagramBuilder()
    plant, sg = AddMultibodyPlant(MultibodyPlantConfig(time_step=1e-3, discrete_contact_approximation="lagged"), builder)
    p = RodParameters(length=length, outer_diameter=1.5e-3, inner_diameter=1.0e-3, youngs_modulus=120e6,
                      density=1100.0, n_segments=n)
    h = add_continuum_robot(plant, p, X_WEntry=X_WE, insertion="fixed", scene_graph=sg, collision=False, visual=False)
    plant.Finalize()
    return plant, h, p


def test_penalty_force_single_segment_in_straight_tube():
    """A body parallel to the wall at penetration delta: force S k delta inward; friction mu N."""
    g = straight_tube()
    delta = 1e-4
    a = 0.75e-3
    y0 = R_TUBE - a + delta
    plant, h, p = _one_rod_plant(RigidTransform([0.01, y0, 0.0]))
    k, c, mu, S = 200.0, 0.05, 0.2, 3
    sys_ = LumenContactForce(plant, g, [h], stiffness=k, damping=c, friction=mu, samples_per_body=S,
                             slip_velocity=1e-4, friction_stability=1e9)
    ctx = plant.CreateDefaultContext()
    poses = [plant.EvalBodyPoseInWorld(ctx, plant.get_body(BodyIndex(i))) for i in range(plant.num_bodies())]
    zero = [SpatialVelocity(np.zeros(3), np.zeros(3)) for _ in poses]
    F, T, summ = sys_.compute(poses, zero)
    nb = len(h.bodies)
    for i in range(nb):
        assert F[i] == pytest.approx([0.0, -S * k * delta, 0.0], abs=1e-12)
    assert summ[0] == pytest.approx(nb * S * k * delta)
    assert summ[3] == pytest.approx(delta, abs=1e-12)
    # moment about the body origin: samples at (j + 1/2) l / S along x, force -y  ->  tau_z = -k delta sum(x)
    l0 = p.body_lengths[0]
    assert T[0] == pytest.approx([0, 0, -k * delta * l0 * S / 2], abs=1e-12)
    # sliding along the wall (+x, 20 mm/s) and moving into it (+y, 1 mm/s)
    vt, vn = 0.02, 1e-3
    moving = [SpatialVelocity(np.zeros(3), np.array([vt, vn, 0.0])) for _ in poses]
    F, T, _ = sys_.compute(poses, moving)
    N = k * delta + c * vn
    ft = mu * N * vt / math.sqrt(vt**2 + 1e-4**2)
    assert F[0] == pytest.approx([-S * ft, -S * N, 0.0], rel=1e-12)
    assert S * ft <= S * mu * N                               # Coulomb bound
    # moving away fast enough: the dashpot cannot pull (no adhesion)
    away = [SpatialVelocity(np.zeros(3), np.array([0.0, -1.0, 0.0])) for _ in poses]
    F, _, summ = sys_.compute(poses, away)
    assert np.all(F == 0.0)


def test_winkler_stiffness_against_pressure_integral():
    E, nu, hw, a, l, F = 1e6, 0.45, 2e-3, 0.75e-3, 7.5e-3, 0.01
    k = winkler_line_contact_stiffness(E, nu, thickness=hw, rod_radius=a, contact_length=l, force=F)
    d0 = F / k
    b = math.sqrt(2 * a * d0)
    # quadrature of the Winkler pressure E d(y) / h over the contact width: with the parabolic
    # profile d = d0 - y^2 / (2a) of the formula it must match to quadrature accuracy ...
    par = l * quad(lambda y: E / hw * (d0 - y * y / (2 * a)), -b, b)[0]
    assert par == pytest.approx(F, rel=1e-9)
    # ... and with the exact circular profile to O(d0 / a) (here d0 / a = 1.9 %)
    depth = lambda y: d0 - (a - math.sqrt(a * a - y * y))
    yb = math.sqrt(a * a - (a - d0) ** 2)
    exact = l * quad(lambda y: E / hw * depth(y), -yb, yb)[0]
    assert exact == pytest.approx(F, rel=0.5 * d0 / a)
    assert d0 == pytest.approx(1.39e-5, rel=0.01)                  # the 14 um quoted in the docs


def test_tissue_hydroelastic_modulus_mapping():
    E, nu, h = 1e6, 0.45, 2e-3
    assert tissue_hydroelastic_modulus(E, nu, thickness=h) == pytest.approx(E / 2)
    lam, mu_ = E * nu / ((1 + nu) * (1 - 2 * nu)), E / (2 * (1 + nu))
    assert tissue_hydroelastic_modulus(E, nu, thickness=h, foundation_depth=h, confined=True) == pytest.approx(lam + 2 * mu_)
    with pytest.raises(ValueError, match="poisson_ratio"):
        tissue_hydroelastic_modulus(E, 0.5, thickness=h)


# ------------------------------------------------------------------------------------------------
# Short pushes through a bent tube
# ------------------------------------------------------------------------------------------------
def push_through_bent_tube(method, *, dt, distance=0.02, mass_scale=1.0, material=None):
    an = bent_tube_anatomy()
    base = RodParameters(length=0.05, outer_diameter=1.5e-3, inner_diameter=1.0e-3, youngs_modulus=120e6,
                         density=1100.0, n_segments=10)
    p = RodParameters(length=base.length, outer_diameter=base.outer_diameter, inner_diameter=base.inner_diameter,
                      youngs_modulus=base.youngs_modulus, density=base.density * mass_scale, n_segments=10,
                      damping_time=base.damping_time_constant)
    builder = DiagramBuilder()
    plant, sg = AddMultibodyPlant(MultibodyPlantConfig(time_step=dt, discrete_contact_approximation="lagged"), builder)
    plant.mutable_gravity_field().set_gravity_vector([0, 0, 0])
    X = RigidTransform(RotationMatrix(), [-p.length, 0.0, 0.0])             # tip at the inlet, axis +x
    h = add_continuum_robot(plant, p, X_WEntry=X, scene_graph=sg, visual=False, collision=method != "lumen_force")
    contact = add_anatomy_contact(plant, sg, an, method=method, robots=[h], material=material,
                                  box_spacing=0.002, box_sectors=12)
    plant.Finalize()
    v = 0.035
    T = distance / v
    xs = [desired_state(plant, h, insertion_position=q, insertion_velocity=v) for q in (0.0, distance)]
    src = builder.AddSystem(TrajectorySource(PiecewisePolynomial.FirstOrderHold([0.0, T], np.column_stack(xs))))
    builder.Connect(src.get_output_port(), plant.get_desired_state_input_port(h.model_instance))
    connect_anatomy_contact(builder, contact)
    sim = Simulator(builder.Build())
    ctx = plant.GetMyContextFromRoot(sim.get_mutable_context())
    sheath = SheathLock(h, an.entry_points["inlet"].position, an.entry_points["inlet"].direction)
    # joints at x = s_k - L = -47.5 ... -2.5 mm; those behind -margin (one 5 mm element) are locked
    assert sheath.lock_all(ctx) == 9
    sim.Initialize()
    worst, fmax, t = -np.inf, 0.0, 0.0
    while t < T - 1e-9:
        t = min(T, t + 0.01)
        sim.AdvanceTo(t)
        sheath.update(ctx)
        cp = centerline_points(plant, ctx, h)
        phi = contact.geometry.signed_distance(cp)
        worst = max(worst, phi[np.isfinite(phi)].max())
        fmax = max(fmax, np.linalg.norm(robot_body_contact_forces(plant, sim.get_context(), contact, h), axis=1).sum())
    return centerline_points(plant, ctx, h), worst, fmax, sheath.locked(ctx)


@pytest.mark.parametrize("method,dt,scale", [("wall_boxes", 2e-3, 1.0), ("lumen_force", 1e-3, 100.0)])
def test_push_through_bent_tube_stays_inside(method, dt, scale):
    """Push 30 mm into a tube bent by 90 deg (radius 20 mm) after 10 mm: the tip must follow the bend.

    A straight rod along y = 0 leaves the 2.5 mm tube through the outer wall (radius 22.5 mm about
    the bend centre (10, 20) mm) at x = 10 + sqrt(22.5^2 - 20^2) = 20.3 mm; 30 mm pushed takes the
    tip well past that, so staying inside requires the wall to bend the rod.
    """
    cp, worst, fmax, locked = push_through_bent_tube(method, dt=dt, mass_scale=scale, distance=0.03)
    assert worst < 0.0                      # the centreline never leaves the lumen
    tip = cp[-1]
    centre = np.array([0.010, 0.020, 0.0])
    assert tip[0] > 0.0215 and tip[1] > 0.001
    assert 0.0175 < np.linalg.norm(tip - centre) < 0.0225
    polar = math.degrees(math.atan2(tip[0] - centre[0], centre[1] - tip[1]))   # 0 at the bend start
    assert polar > 25.0
    heading = (cp[-1] - cp[-2]) / np.linalg.norm(cp[-1] - cp[-2])
    assert math.degrees(math.atan2(heading[1], heading[0])) > 10.0          # a straight rod: 0
    assert fmax > 1e-3                      # the wall did push
    assert not locked[-6:].any()           # read from the joints


def test_add_anatomy_contact_arguments():
    builder = DiagramBuilder()
    plant, sg = AddMultibodyPlant(MultibodyPlantConfig(time_step=1e-3), builder)
    with pytest.raises(ValueError, match="method"):
        add_anatomy_contact(plant, sg, bent_tube_anatomy(), method="magic")
    with pytest.raises(ValueError, match="SceneGraph"):
        add_anatomy_contact(plant, None, bent_tube_anatomy())
    with pytest.raises(ValueError, match="friction"):
        ContactMaterial(friction=-1.0)
    assert METHODS[0] == "hydroelastic_tissue"
    with pytest.raises(ValueError, match="tissue volume"):
        add_anatomy_contact(plant, sg, bent_tube_anatomy(), method="hydroelastic_tissue")
    with pytest.raises(ValueError, match="wall surface"):
        add_anatomy_contact(plant, sg, bent_tube_anatomy(), method="hydroelastic_wall")


def push_into_arch_wall(method, *, tilt_deg=20.0, distance=0.045, dt=2e-3):
    """Rod entering the aortic arch's descending aorta tilted by ``tilt_deg``: it meets the wall."""
    from magdrake.models.anatomy.anatomy_files import load_bundled_anatomy

    an = load_bundled_anatomy("aortic_arch")
    p = RodParameters(length=0.08, outer_diameter=1.5e-3, inner_diameter=1.0e-3, youngs_modulus=120e6,
                      density=1100.0, n_segments=16)
    e = an.entry_points["descending_aorta"]
    th = math.radians(tilt_deg)
    d = np.array([math.sin(th), 0.0, math.cos(th)])
    builder = DiagramBuilder()
    plant, sg = AddMultibodyPlant(MultibodyPlantConfig(time_step=dt, discrete_contact_approximation="lagged"), builder)
    plant.mutable_gravity_field().set_gravity_vector([0, 0, 0])
    X = RigidTransform(RotationMatrix.MakeFromOneVector(d, 0), e.position - p.length * d)
    h = add_continuum_robot(plant, p, X_WEntry=X, scene_graph=sg, visual=False)
    contact = add_anatomy_contact(plant, sg, an, method=method, robots=[h])
    plant.Finalize()
    v = 0.035
    T = distance / v
    xs = [desired_state(plant, h, insertion_position=q, insertion_velocity=v) for q in (0.0, distance)]
    src = builder.AddSystem(TrajectorySource(PiecewisePolynomial.FirstOrderHold([0.0, T], np.column_stack(xs))))
    builder.Connect(src.get_output_port(), plant.get_desired_state_input_port(h.model_instance))
    sim = Simulator(builder.Build())
    ctx = plant.GetMyContextFromRoot(sim.get_mutable_context())
    sheath = SheathLock(h, e.position, d)
    sheath.lock_all(ctx)
    sim.Initialize()
    geo = LumenGeometry.from_anatomy(an)
    worst, t, F = -np.inf, 0.0, 0.0
    while t < T - 1e-9:
        t = min(T, t + 0.01)
        sim.AdvanceTo(t)
        sheath.update(ctx)
        phi = geo.signed_distance(centerline_points(plant, ctx, h)[:-1])
        if np.isfinite(phi).any():
            worst = max(worst, phi[np.isfinite(phi)].max())
        F = max(F, np.linalg.norm(robot_body_contact_forces(plant, sim.get_context(), contact, h), axis=1).sum())
    return centerline_points(plant, ctx, h), worst, F


def _deflected_inside(cp, worst, F):
    assert worst < 0.0                      # the centreline never left the lumen
    assert F > 1e-4                         # the wall pushed
    heading = cp[-1] - cp[-2]
    # the straight 20-deg path leaves the 12 mm descending aorta after 35 mm; 45 mm were pushed
    assert math.degrees(math.atan2(heading[0], heading[2])) < 15.0      # turned back towards the axis


def test_hydroelastic_tissue_push_into_arch_wall():
    _deflected_inside(*push_into_arch_wall("hydroelastic_tissue"))


@pytest.mark.slow
def test_hydroelastic_tissue_and_wall_tiles_agree_in_the_arch():
    """Two independent wall models (tissue tet mesh with a pressure field; tiles from the exact
    centerline with point contact) deflect the same tilted catheter the same way (~35 s)."""
    cp_h, worst_h, F_h = push_into_arch_wall("hydroelastic_tissue")
    cp_b, worst_b, F_b = push_into_arch_wall("wall_boxes")
    _deflected_inside(cp_h, worst_h, F_h)
    _deflected_inside(cp_b, worst_b, F_b)
    assert np.linalg.norm(cp_h[-1] - cp_b[-1]) < 1.0e-3


def test_posed_anatomy_geometry_is_transformed():
    """from_anatomy(anatomy, X_WA): a world point X_WA p has the local point's distance and the
    rotated normal."""
    an = bent_tube_anatomy()
    X = RigidTransform(RotationMatrix.MakeXRotation(0.7) @ RotationMatrix.MakeZRotation(-0.4), [0.1, -0.2, 0.95])
    g0, g1 = LumenGeometry.from_anatomy(an), LumenGeometry.from_anatomy(an, X)
    rng = np.random.default_rng(5)
    P = np.array([0.012, 0.001, 0.0]) + rng.uniform(-2e-3, 2e-3, (50, 3))
    q0 = g0.query(P, exact=True)
    q1 = g1.query((X.GetAsMatrix4()[:3, :3] @ P.T).T + X.translation(), exact=True)
    assert np.allclose(q1.phi, q0.phi, atol=1e-12)
    assert np.allclose(q1.normal, (X.rotation().matrix() @ q0.normal.T).T, atol=1e-9)

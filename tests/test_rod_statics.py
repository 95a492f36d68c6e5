"""Quasi-static clamped Kirchhoff rod (magdrake/models/rod_statics.py) against independent references:
the circular arc of a pure end moment (kappa = tau / EI), the linear Euler-Bernoulli cantilever
(delta = F L^3/3EI + M L^2/2EI, theta = F L^2/2EI + M L/EI; Gere & Timoshenko, Mechanics of
Materials, table of cantilever deflections), Euler's planar elastica and the 3-D Kirchhoff
equations r' = t, t' = (M/EI) x t, M' = F x t integrated here with scipy's solve_ivp.
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from magdrake.models.rod_statics import clamped_rod_tip_wrench, integrate_clamped_rod, tip_wrench_table

# A catheter-like tube: E 160 MPa, OD 1.6 mm, ID 0.9 mm -> EI ~ 4.6e-5 N m^2; 80 mm free length.
EI = 4.6e-5
ELL = 0.08
F_UNIT = EI / ELL**2  # force that bends the free length by ~1 rad (7 mN)
M_UNIT = EI / ELL     # moment that bends it by 1 rad
NS = 100  # RK4 steps of the module in the recovery tests (0.8 mm: discretisation error ~1e-9 relative)
ODE = dict(method="DOP853", rtol=1e-12, atol=1e-15)


def _rot(seed):
    return Rotation.random(random_state=seed).as_matrix()


# ---------------------------------------------------------------------------------------------
# independent integrators


def _elastica(F, m0, ell=ELL, EI=EI):
    """Planar elastica in the x-y plane from the clamp at the origin along +x:
    x' = cos th, y' = sin th, th' = m / EI, m' = (F x t)_z = Fx sin th - Fy cos th."""
    Fx, Fy = F

    def rhs(s, z):
        x, y, th, m = z
        return [np.cos(th), np.sin(th), m / EI, Fx * np.sin(th) - Fy * np.cos(th)]

    sol = solve_ivp(rhs, (0.0, ell), [0.0, 0.0, 0.0, m0], **ODE)
    x, y, th, m = sol.y[:, -1]
    return np.array([x, y]), th, m


def _kirchhoff(r0, t0, M0, F, s_span, EI=EI, dense=False):
    """3-D Kirchhoff rod, bending only: r' = t, t' = (M/EI) x t, M' = F x t from s_span[0] to
    s_span[1] (may run backwards)."""
    F = np.asarray(F, float)

    def rhs(s, z):
        t, M = z[3:6], z[6:9]
        return np.concatenate([t, np.cross(M / EI, t), np.cross(F, t)])

    sol = solve_ivp(rhs, s_span, np.concatenate([r0, t0, M0]), dense_output=dense, **ODE)
    return sol if dense else (sol.y[0:3, -1], sol.y[3:6, -1], sol.y[6:9, -1])


def _perp(v, t):
    return v - (v @ t) * t


# ---------------------------------------------------------------------------------------------
# pure end moment: circular arc


@pytest.mark.parametrize("seed,bend", [(0, 0.4), (1, 1.2), (2, 2.5)])
@pytest.mark.parametrize("axial", [False, True])
def test_pure_end_moment_is_a_circular_arc(seed, bend, axial):
    R = _rot(seed)
    p0 = np.array([0.01, -0.02, 0.3])
    t0, n, b = R[:, 0], R[:, 1], R[:, 2]
    rad = ELL / bend
    p_tip = p0 + rad * (np.sin(bend) * t0 + (1.0 - np.cos(bend)) * n)
    t_tip = np.cos(bend) * t0 + np.sin(bend) * n
    sol = clamped_rod_tip_wrench(p0, t0, p_tip, t_tip, ELL, EI, axial=axial, tol=1e-9, n_steps=NS)
    assert sol.converged
    np.testing.assert_allclose(sol.tip_torque, EI / rad * b, rtol=0, atol=1e-6 * EI / rad)
    np.testing.assert_allclose(sol.clamp_moment, EI / rad * b, rtol=0, atol=1e-6 * EI / rad)
    assert np.linalg.norm(sol.tip_force) < 1e-6 * F_UNIT
    assert sol.position_error < 1e-9 and sol.angle_error < 1e-8


# ---------------------------------------------------------------------------------------------
# small deflection: linear cantilever


@pytest.mark.parametrize("seed,delta_rel,theta", [(3, 1e-4, 1e-4), (4, -1e-4, 3e-4), (5, 1e-4, -2e-4)])
def test_small_deflection_is_the_linear_cantilever(seed, delta_rel, theta):
    R = _rot(seed)
    p0 = np.zeros(3)
    t0, n, b = R[:, 0], R[:, 1], R[:, 2]
    L = ELL
    delta = delta_rel * L
    # delta = F L^3/(3EI) + M L^2/(2EI),  theta = F L^2/(2EI) + M L/EI
    K = np.array([[L**3 / (3 * EI), L**2 / (2 * EI)], [L**2 / (2 * EI), L / EI]])
    F_lin, M_lin = np.linalg.solve(K, [delta, theta])
    p_tip = p0 + L * t0 + delta * n  # axial shortening O(delta^2 / L) is not constrained (lateral mode)
    t_tip = np.cos(theta) * t0 + np.sin(theta) * n
    sol = clamped_rod_tip_wrench(p0, t0, p_tip, t_tip, L, EI, tol=1e-13, n_steps=64)
    # (tol 1e-13 m is below what double precision resolves in the tip position, so the pose is checked)
    # the pose reached, checked with the independent integrator:
    r1, t1, _ = _kirchhoff(p0, t0, sol.clamp_moment, sol.tip_force, (0.0, L))
    assert np.linalg.norm(_perp(r1 - p_tip, t_tip)) < 1e-12
    assert np.linalg.norm(np.cross(t1, t_tip)) < 1e-10
    # neglected terms are relatively O(delta / L)^2, O(theta^2) ~ 1e-7; 1e-4 leaves room for the
    # solver's 1e-13 m tolerance on an 8 um deflection (~1e-8 relative)
    F_scale = max(abs(F_lin), abs(M_lin) / L)
    n_tip = np.cos(theta) * n - np.sin(theta) * t0  # the force is normal to the tip (lateral mode)
    np.testing.assert_allclose(sol.tip_force, F_lin * n_tip, rtol=0, atol=1e-4 * F_scale)
    np.testing.assert_allclose(sol.tip_torque, M_lin * b, rtol=0, atol=1e-4 * F_scale * L)
    # and the clamp moment is the tip moment plus the force's lever arm: M(0) = tau + L t0 x F
    np.testing.assert_allclose(sol.clamp_moment, (M_lin + F_lin * L) * b, rtol=0, atol=1e-4 * F_scale * L)


# ---------------------------------------------------------------------------------------------
# large planar deflection: Euler's elastica


_PLANAR_LOADS = [((-1.0, 1.5), -1.5), ((0.5, 2.0), 2.5), ((-2.0, -0.5), -2.5)]  # 104, 112, 100 deg  # (F / F_UNIT, m0 / M_UNIT)


@pytest.mark.parametrize("seed,load", list(enumerate(_PLANAR_LOADS)))
def test_large_planar_deflection_axial(seed, load):
    F2 = np.array(load[0]) * F_UNIT
    m0 = load[1] * M_UNIT
    tip2, th, m_tip = _elastica(F2, m0)
    assert np.radians(90) <= abs(th) <= np.radians(150), np.degrees(th)  # a large bend, as intended
    R = _rot(10 + seed)
    p0 = np.array([0.0, 0.1, -0.05])
    p_tip = p0 + R @ np.array([tip2[0], tip2[1], 0.0])
    t_tip = R @ np.array([np.cos(th), np.sin(th), 0.0])
    sol = clamped_rod_tip_wrench(p0, R[:, 0], p_tip, t_tip, ELL, EI, axial=True, tol=1e-10, n_steps=NS)
    assert sol.position_error < 1e-9  # not .converged at this tol: see test_angle_error_resolves_small_angles
    np.testing.assert_allclose(sol.tip_force, R @ np.array([*F2, 0.0]), rtol=0, atol=1e-6 * F_UNIT)
    np.testing.assert_allclose(sol.tip_torque, R @ np.array([0.0, 0.0, m_tip]), rtol=0, atol=1e-6 * M_UNIT)
    np.testing.assert_allclose(sol.clamp_moment, R @ np.array([0.0, 0.0, m0]), rtol=0, atol=1e-6 * M_UNIT)


def _lateral_case(seed, bend_hint):
    """A planar tip load with the force normal to the tip tangent, integrated backwards from the
    tip (tip at the origin along +x, F along +y): the clamp pose is wherever the rod starts."""
    f, tau = bend_hint
    F = np.array([0.0, f * F_UNIT, 0.0])
    tau_v = np.array([0.0, 0.0, tau * M_UNIT])
    r0, t0, M0 = _kirchhoff(np.zeros(3), np.array([1.0, 0.0, 0.0]), tau_v, F, (ELL, 0.0))
    return r0, t0, M0, F, tau_v


@pytest.mark.parametrize("seed,load", [(0, (2.0, 1.0)), (1, (3.0, 0.5)), (2, (4.0, 0.5))])  # 104, 102, 121 deg
def test_large_planar_deflection_lateral(seed, load):
    r0, t0, M0, F, tau = _lateral_case(seed, load)
    bend = np.arccos(np.clip(t0[0], -1, 1))
    assert np.radians(90) <= bend <= np.radians(150), np.degrees(bend)
    R = _rot(20 + seed)
    sol = clamped_rod_tip_wrench(R @ r0, R @ t0, np.zeros(3), R[:, 0], ELL, EI, tol=1e-10, n_steps=NS)
    assert sol.position_error < 1e-9  # not .converged at this tol: see test_angle_error_resolves_small_angles
    np.testing.assert_allclose(sol.tip_force, R @ F, rtol=0, atol=1e-6 * F_UNIT)
    np.testing.assert_allclose(sol.tip_torque, R @ tau, rtol=0, atol=1e-6 * M_UNIT)
    np.testing.assert_allclose(sol.clamp_moment, R @ M0, rtol=0, atol=1e-6 * M_UNIT)
    assert abs(sol.tip_force @ R[:, 0]) < 1e-9 * F_UNIT  # normal to the tip by construction


# ---------------------------------------------------------------------------------------------
# 3-D (out of plane)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_three_dimensional_rod(seed):
    rng = np.random.default_rng(100 + seed)
    R = _rot(30 + seed)
    p0, t0 = rng.normal(size=3) * 0.05, R[:, 0]
    M0 = M_UNIT * (rng.uniform(0.5, 1.2) * R[:, 1] + rng.uniform(-1.0, 1.0) * R[:, 2])  # normal to t0
    F = F_UNIT * rng.uniform(-1.5, 1.5, size=3)
    r1, t1, M1 = _kirchhoff(p0, t0, M0, F, (0.0, ELL))
    # out of plane: the tip is off the plane of (t0, t1) through p0
    nrm = np.cross(t0, t1)
    assert abs((r1 - p0) @ nrm / np.linalg.norm(nrm)) > 0.05 * ELL
    assert abs(M1 @ t1) < 1e-12 * M_UNIT  # twist-free in the reference too
    sol = clamped_rod_tip_wrench(p0, t0, r1, t1, ELL, EI, axial=True, tol=1e-10, n_steps=NS)
    assert sol.position_error < 1e-9  # not .converged at this tol: see test_angle_error_resolves_small_angles
    np.testing.assert_allclose(sol.tip_force, F, rtol=0, atol=1e-6 * F_UNIT)
    np.testing.assert_allclose(sol.tip_torque, M1, rtol=0, atol=1e-6 * M_UNIT)
    np.testing.assert_allclose(sol.clamp_moment, M0, rtol=0, atol=1e-6 * M_UNIT)
    # lateral mode on the same tip: F_perp differs from F, but the tip pose is still reached and
    # the solution must satisfy the independent ODE
    lat = clamped_rod_tip_wrench(p0, t0, r1, t1, ELL, EI, tol=1e-10, n_steps=NS)
    assert lat.position_error < 1e-9  # not .converged at this tol: see test_angle_error_resolves_small_angles
    assert abs(lat.tip_force @ t1) < 1e-9 * F_UNIT
    r2, t2, M2 = _kirchhoff(p0, t0, lat.clamp_moment, lat.tip_force, (0.0, ELL))
    assert np.linalg.norm(_perp(r2 - r1, t1)) < 1e-8
    assert np.linalg.norm(t2 - t1) < 1e-8
    np.testing.assert_allclose(lat.tip_torque, M2, rtol=0, atol=1e-6 * M_UNIT)


# ---------------------------------------------------------------------------------------------
# weighted (force-limited) mode


def _weighted_case():
    r0, t0, M0, F, tau = _lateral_case(0, (2.0, 1.0))  # 104 deg, |F| = 2 EI / ell^2
    return r0, t0, np.zeros(3), np.array([1.0, 0.0, 0.0]), F


def test_weighted_mode_small_budget():
    r0, t0, p_tip, t_tip, F = _weighted_case()
    Fex = np.linalg.norm(F)
    tol = 1e-7
    sol = clamped_rod_tip_wrench(r0, t0, p_tip, t_tip, ELL, EI, tol=tol, force_scale=0.01 * Fex)
    assert np.linalg.norm(sol.tip_force) < 0.5 * Fex  # a budget far below the need: much less force ...
    # ... the tip still on the line through p_tip along t_tip (checked with the independent ODE) ...
    r1, t1, M1 = _kirchhoff(r0, t0, sol.clamp_moment, sol.tip_force, (0.0, ELL))
    assert np.linalg.norm(_perp(r1 - p_tip, t_tip)) <= 10 * tol
    assert sol.position_error <= 10 * tol
    # ... and a real heading error instead, reported correctly
    ang = np.arctan2(np.linalg.norm(np.cross(t1, t_tip)), t1 @ t_tip)
    assert ang > 0.05
    assert sol.angle_error == pytest.approx(ang, abs=1e-6)
    np.testing.assert_allclose(sol.tip_torque, M1, rtol=0, atol=1e-5 * M_UNIT)
    # The reported tip direction is the independent ODE's.
    np.testing.assert_allclose(sol.tip_tangent, t1 / np.linalg.norm(t1), atol=1e-6)


def test_table_tip_tangents():
    """with_tangents: the solved rods' tip directions; the path tangent for exact solves, t0 at zero length."""
    r0, t0, p_tip, t_tip, F = _weighted_case()
    P, T, L = np.array([r0, p_tip]), np.array([t0, t_tip]), np.array([0.0, ELL])
    F2, tau2, ok2 = tip_wrench_table(r0, t0, P, T, L, EI)
    Fx, taux, okx, Tt = tip_wrench_table(r0, t0, P, T, L, EI, with_tangents=True)
    np.testing.assert_array_equal(F2, Fx)
    np.testing.assert_allclose(Tt, [t0, t_tip], atol=1e-6)
    Fw, tauw, okw, Tw = tip_wrench_table(r0, t0, P, T, L, EI, with_tangents=True, force_scale=0.01 * np.linalg.norm(F))
    r1, t1, _ = _kirchhoff(r0, t0, clamped_rod_tip_wrench(r0, t0, p_tip, t_tip, ELL, EI, force_scale=0.01 * np.linalg.norm(F)).clamp_moment,
                           Fw[1], (0.0, ELL))
    np.testing.assert_allclose(Tw[1], t1 / np.linalg.norm(t1), atol=1e-6)
    assert np.arccos(np.clip(Tw[1] @ t_tip, -1, 1)) > 0.05  # off the path tangent: the compromise


def test_weighted_mode_approaches_exact_solution():
    r0, t0, p_tip, t_tip, F = _weighted_case()
    Fex = np.linalg.norm(F)
    norms, dist = [], []
    for k in (0.01, 1.0, 100.0):
        sol = clamped_rod_tip_wrench(r0, t0, p_tip, t_tip, ELL, EI, force_scale=k * Fex)
        norms.append(np.linalg.norm(sol.tip_force))
        dist.append(np.linalg.norm(sol.tip_force - F))
    assert np.all(np.diff(norms) > 0) and norms[-1] <= Fex * (1 + 1e-3)
    assert np.all(np.diff(dist) < 0)
    assert dist[-1] < 1e-2 * Fex


@pytest.mark.parametrize("delta", [1e-9, 5e-9])
def test_angle_error_resolves_small_angles(delta):
    """No iteration (max_iter=0) from the arc guess: the reported angle error is the angle between
    the module's own tip tangent and t_tip, here rotated from it by exactly delta."""
    p0, t0, bend = np.zeros(3), np.array([1.0, 0.0, 0.0]), 1.0
    M0 = np.array([0.0, 0.0, EI * bend / ELL])
    _, r, t, _ = integrate_clamped_rod(p0, t0, M0, np.zeros(3), ELL, EI, n_steps=NS)
    t_tip = np.cos(delta) * t[-1] + np.sin(delta) * np.cross([0.0, 0.0, 1.0], t[-1])
    sol = clamped_rod_tip_wrench(p0, t0, r[-1], t_tip, ELL, EI, guess=(M0, np.zeros(3)), max_iter=0, n_steps=NS,
                                 tol=1e-11)
    assert sol.iterations == 0
    np.testing.assert_allclose(sol.tip_torque, M0, rtol=1e-12)
    assert sol.angle_error == pytest.approx(delta, rel=1e-2)
    assert sol.converged == (ELL * delta < 1e-10)


# ---------------------------------------------------------------------------------------------
# tip_wrench_table


def test_table_along_a_circle():
    """Tip points on one circle of radius rho through the clamp tangent: every free length is an
    arc of that circle, tau = EI / rho about the binormal, F = 0; a zero length gets zero."""
    R = _rot(40)
    p0, t0, n, b = np.array([0.0, 0.0, 0.1]), R[:, 0], R[:, 1], R[:, 2]
    rho = 0.05
    L = np.array([0.0, 0.01, 0.03, 0.06, 0.09])
    ph = L / rho
    P = p0 + rho * (np.sin(ph)[:, None] * t0 + (1 - np.cos(ph))[:, None] * n)
    T = np.cos(ph)[:, None] * t0 + np.sin(ph)[:, None] * n
    F, tau, ok = tip_wrench_table(p0, t0, P, T, L, EI, tol=1e-9, n_steps=100)
    assert ok.all()
    np.testing.assert_array_equal(F[0], 0.0)
    np.testing.assert_array_equal(tau[0], 0.0)
    np.testing.assert_allclose(tau[1:], np.tile(EI / rho * b, (4, 1)), rtol=0, atol=1e-6 * EI / rho)
    assert np.max(np.abs(F)) < 1e-6 * EI / rho**2


# ---------------------------------------------------------------------------------------------
# input errors


def _arc_args():
    return np.zeros(3), np.array([1.0, 0.0, 0.0]), np.array([ELL, 0.0, 0.0]), np.array([1.0, 0.0, 0.0])


@pytest.mark.parametrize("ell", [0.0, -0.1, float("nan")])
def test_bad_length(ell):
    p0, t0, p, t = _arc_args()
    with pytest.raises(ValueError, match="ell"):
        clamped_rod_tip_wrench(p0, t0, p, t, ell, EI)


@pytest.mark.parametrize("ei", [0.0, -1e-5, float("inf")])
def test_bad_stiffness(ei):
    p0, t0, p, t = _arc_args()
    with pytest.raises(ValueError, match="EI"):
        clamped_rod_tip_wrench(p0, t0, p, t, ELL, ei)


def test_zero_tangents():
    p0, t0, p, t = _arc_args()
    with pytest.raises(ValueError, match="t0"):
        clamped_rod_tip_wrench(p0, np.zeros(3), p, t, ELL, EI)
    with pytest.raises(ValueError, match="t_tip"):
        clamped_rod_tip_wrench(p0, t0, p, np.zeros(3), ELL, EI)
    with pytest.raises(ValueError, match="t0"):
        integrate_clamped_rod(p0, np.zeros(3), np.zeros(3), np.zeros(3), ELL, EI)


def test_table_errors():
    p0, t0, _, _ = _arc_args()
    P = np.array([[0.01, 0, 0], [0.02, 0, 0], [0.03, 0, 0]])
    T = np.tile([1.0, 0, 0], (3, 1))
    with pytest.raises(ValueError, match="lengths"):
        tip_wrench_table(p0, t0, P, T, [0.01, 0.02], EI)
    with pytest.raises(ValueError, match="path_tangents"):
        tip_wrench_table(p0, t0, P, T[:2], [0.01, 0.02, 0.03], EI)
    with pytest.raises(ValueError, match="lengths"):
        tip_wrench_table(p0, t0, P, T, [0.01, 0.03, 0.02], EI)
    with pytest.raises(ValueError, match="lengths"):
        tip_wrench_table(p0, t0, P, T, [-0.01, 0.02, 0.03], EI)


def test_weighted_scale_errors():
    p0, t0, p, t = _arc_args()
    for kw in (dict(force_scale=0.0), dict(force_scale=-1.0), dict(force_scale=1.0, heading_scale=0.0)):
        with pytest.raises(ValueError, match="force_scale"):
            clamped_rod_tip_wrench(p0, t0, p, t, ELL, EI, **kw)


# ---------------------------------------------------------------------------------------------
# integrate_clamped_rod: invariants and 4th-order convergence


def _twisted_load():
    rng = np.random.default_rng(7)
    t0 = np.array([0.0, 0.6, 0.8])
    M0 = M_UNIT * np.array([1.5, -0.4, 0.9])  # with a twist component M0 . t0 != 0
    F = F_UNIT * np.array([2.0, -1.0, 1.5])
    return rng.normal(size=3) * 0.01, t0, M0, F


def test_integrate_conserves_twist_and_unit_tangent():
    p0, t0, M0, F = _twisted_load()
    s, r, t, M = integrate_clamped_rod(p0, t0, M0, F, ELL, EI)
    assert s.shape == (r.shape[0],) and r.shape == t.shape == M.shape and r.shape[1] == 3
    assert s[0] == 0.0 and s[-1] == pytest.approx(ELL, rel=1e-15)
    np.testing.assert_allclose(r[0], p0, atol=0)
    np.testing.assert_allclose(np.linalg.norm(t, axis=1), 1.0, rtol=0, atol=1e-13)
    twist0 = M0 @ t0
    assert abs(twist0) > 0.1 * M_UNIT
    # RK4 keeps M . t to its truncation error (a quadratic invariant): ~5e-7 relative with the
    # default 2.5 mm steps on this heavily loaded rod, and 4th order: 4x the steps, ~1/256
    np.testing.assert_allclose(np.einsum("ij,ij->i", M, t), twist0, rtol=0, atol=2e-6 * abs(twist0))
    _, _, t4, M4 = integrate_clamped_rod(p0, t0, M0, F, ELL, EI, n_steps=4 * (len(s) - 1))
    np.testing.assert_allclose(np.einsum("ij,ij->i", M4, t4), twist0, rtol=0, atol=1e-8 * abs(twist0))
    # moment balance (eq. 1): M(s) = M(ell) + (r(ell) - r(s)) x F at every node
    np.testing.assert_allclose(M, M[-1] + np.cross(r[-1] - r, F), rtol=0, atol=1e-9 * M_UNIT)
    # and the whole shape matches the independent integrator
    ref = _kirchhoff(p0, t0, M0, F, (0.0, ELL), dense=True)
    z = ref.sol(s).T
    # (default 2.5 mm RK4 steps: global truncation error ~1e-7 ell on this heavily loaded rod)
    np.testing.assert_allclose(r, z[:, 0:3], rtol=0, atol=1e-6 * ELL)
    np.testing.assert_allclose(t, z[:, 3:6], rtol=0, atol=1e-5)


def test_integrate_rk4_is_fourth_order():
    p0, t0, M0, F = _twisted_load()
    r_ref, t_ref, M_ref = _kirchhoff(p0, t0, M0, F, (0.0, ELL))
    errs = []
    for n in (8, 16, 32):
        _, r, t, M = integrate_clamped_rod(p0, t0, M0, F, ELL, EI, n_steps=n)
        errs.append(np.linalg.norm(r[-1] - r_ref) / ELL + np.linalg.norm(t[-1] - t_ref))
    assert errs[-1] > 1e-12  # still above round-off, so the ratios measure the method
    ratios = np.array(errs[:-1]) / np.array(errs[1:])
    assert np.all((ratios > 12) & (ratios < 22)), ratios

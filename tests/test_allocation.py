"""Tests for magdrake.models.allocation (electromagnet and arm-carried permanent-magnet allocation).

Independent references: magpylib dipoles (fields), central finite differences of magpylib fields
(gradients, forces f = grad(m.B)), KKT conditions and scipy.optimize.minimize for the bounded
least squares, central finite differences of dipole.py for the analytic pose derivatives.
"""
import magpylib as magpy
import numpy as np
import pytest
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

from magdrake.models.allocation import (ElectromagnetAllocator, PermanentMagnetAllocator,
                                        dipole_field_hessian, magnet_pose_jacobian)
from magdrake.models.dipole import dipole_field, dipole_field_gradient

# Use case II eight-coil array (reference scene files; radius 0.05 m, 100 turns), vessel ~(0, 0.3, 0.97)
COILS8 = np.array([
    [-0.17, 0.30, 1.15, 1, 0, 0], [0.17, 0.30, 1.15, -1, 0, 0], [0, 0.13, 1.15, 0, 1, 0], [0, 0.47, 1.15, 0, -1, 0],
    [0.1012, 0.4012, 1.2034, -0.6247, -0.6247, -0.4685], [-0.1012, 0.4012, 1.2034, 0.6247, -0.6247, -0.4685],
    [-0.1012, 0.1988, 1.2034, 0.6247, 0.6247, -0.4685], [0.1012, 0.1988, 1.2034, -0.6247, 0.6247, -0.4685]])
COILS3 = np.array([[0, 0.16, 1.2034, 0, 0.8666, -0.4991], [0.1312, 0.4012, 1.2034, -0.6247, -0.6247, -0.4685],
                   [-0.1312, 0.4012, 1.2034, 0.6247, -0.6247, -0.4685]])
M_PER_A = 100 * np.pi * 0.05**2  # N I pi R^2 per ampere
P_ROBOT = np.array([0.0, 0.3, 1.05])
M_ROBOT = np.array([0.0, 0.0, 0.03])  # catheter-tip scale moment, A m^2


def _coil_moments(coils):
    ax = coils[:, 3:] / np.linalg.norm(coils[:, 3:], axis=1, keepdims=True)
    return M_PER_A * ax


def _B_bar(coils, p):
    """Per-ampere [b; g] (8, n) with dipole.py (the code path the simulator uses)."""
    cols = []
    for c, m in zip(coils, _coil_moments(coils)):
        b = dipole_field(m, c[:3], p)[0]
        G = dipole_field_gradient(m, c[:3], p)[0]
        cols.append(np.r_[b, G[0, 0], G[0, 1], G[0, 2], G[1, 1], G[1, 2]])
    return np.array(cols).T


def _magpy_B(moments, positions, x):
    return sum(magpy.misc.Dipole(moment=m, position=p).getB(x) for m, p in zip(moments, positions))


def _magpy_force(moments, positions, x, m_r, h=1e-5):
    """f = grad(m_r . B) by central differences of magpylib fields."""
    f = np.zeros(3)
    for j in range(3):
        d = np.zeros(3)
        d[j] = h
        f[j] = (m_r @ _magpy_B(moments, positions, x + d) - m_r @ _magpy_B(moments, positions, x - d)) / (2 * h)
    return f


def _objective(A, w, y, lam):
    Aw, yw = w[:, None] * A, w * y
    return (lambda I: float(np.sum((Aw @ I - yw) ** 2) + lam * I @ I),
            lambda I: 2 * Aw.T @ (Aw @ I - yw) + 2 * lam * I)


def _check_kkt(res, lim, lam, tol):
    _, grad = _objective(res.matrix, res.weights, res.target, lam)
    g = grad(res.currents)
    scale = np.max(np.abs(2 * (res.weights[:, None] * res.matrix).T @ (res.weights * res.target))) + 1e-300
    up = res.currents >= lim * (1 - 1e-9)
    lo = res.currents <= -lim * (1 - 1e-9)
    free = ~(up | lo)
    assert np.all(np.abs(g[free]) <= tol * scale)
    assert np.all(g[up] <= tol * scale)  # pushing further up would not decrease the objective
    assert np.all(g[lo] >= -tol * scale)


# ================================================================================= electromagnets

def test_eight_coils_reproduce_an_achievable_target_exactly():
    Bb = _B_bar(COILS8, P_ROBOT)
    lim = np.full(8, 20.0)
    I_true = np.array([3.0, -2.0, 5.0, 1.0, -4.0, 2.5, 0.5, -1.5])
    alloc = ElectromagnetAllocator(lim, mode="field_force")
    A = alloc.wrench_map(M_ROBOT) @ Bb
    target = A @ I_true
    res = alloc.solve(Bb, M_ROBOT, target)
    assert res.rank == 6 and res.n_targets == 6
    assert res.relative_residual < 1e-9
    assert res.feasible and not res.saturated.any() and res.events == []
    # minimum-norm solution: orthogonal to the null space of A
    _, _, Vt = np.linalg.svd(res.weights[:, None] * A)
    np.testing.assert_allclose(Vt[6:] @ res.currents, 0.0, atol=1e-9 * np.linalg.norm(res.currents))
    # independent physics: magpylib field and force of the coils at those currents
    mom = _coil_moments(COILS8) * res.currents[:, None]
    b = _magpy_B(mom, COILS8[:, :3], P_ROBOT)
    f = _magpy_force(mom, COILS8[:, :3], P_ROBOT, M_ROBOT)
    np.testing.assert_allclose(b, target[:3], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(f, target[3:], rtol=1e-5, atol=1e-6 * np.linalg.norm(target[3:]))


def test_field_direction_and_force_request():
    # open-loop heading: b* = 0.3 mT along the desired heading, f* from a position controller
    # (these air-core coils give only ~18 uT/A at the tip: this needs ~150 A in some coil)
    Bb = _B_bar(COILS8, P_ROBOT)
    heading = np.array([1.0, 1.0, 0.0]) / np.sqrt(2)
    target = np.r_[3e-4 * heading, 0.0, 0.0, 2e-6]
    res = ElectromagnetAllocator(200.0).solve(Bb, 0.03 * heading, target)
    assert res.feasible and not res.saturated.any()
    assert ElectromagnetAllocator(100.0).solve(Bb, 0.03 * heading, target).saturated.any()
    np.testing.assert_allclose(res.achieved, target, rtol=0, atol=1e-9 * np.linalg.norm(target) + 1e-15)


def test_saturation_gives_the_bounded_optimum():
    Bb = _B_bar(COILS8, P_ROBOT)
    lim = np.full(8, 10.0)
    heading = np.array([0.0, 1.0, 0.0])
    # 20 mT and 50 mN at a 0.03 A m^2 tip: far beyond 10 A per coil
    target = np.r_[0.02 * heading, 0.0, 0.0, 0.05]
    for lam in (0.0, 1e-6):
        alloc = ElectromagnetAllocator(lim, mode="field_force", regularization=lam)
        res = alloc.solve(Bb, 0.03 * heading, target)
        assert res.saturated.any() and not res.feasible
        assert res.peak_current_ratio > 1.0
        assert np.all(np.abs(res.currents) <= lim + 1e-12)
        assert any("saturation" in e for e in res.events) and any("not met" in e for e in res.events)
        _check_kkt(res, lim, lam, tol=1e-8)
        # brute-force reference: bounded quasi-Newton from several starts on the same objective
        fun, jac = _objective(res.matrix, res.weights, res.target, lam)
        rng = np.random.default_rng(1)
        best = min(minimize(fun, rng.uniform(-lim, lim), jac=jac, method="L-BFGS-B",
                            bounds=list(zip(-lim, lim)), options=dict(ftol=1e-15, gtol=1e-14, maxiter=5000)).fun
                   for _ in range(5))
        assert fun(res.currents) <= best * (1 + 1e-6) + 1e-14


def test_three_coils_six_targets_rank_deficient():
    Bb = _B_bar(COILS3, P_ROBOT)
    res = ElectromagnetAllocator(20.0, mode="field_force").solve(Bb, M_ROBOT, np.r_[0.001, 0.002, 0.0, 1e-4, 0, 0])
    assert res.rank <= 3 and res.n_targets == 6
    assert any("rank deficient" in e for e in res.events)
    assert not res.feasible
    _check_kkt(res, np.full(3, 20.0), 0.0, tol=1e-8)


def test_torque_mode_eq34():
    # torque only (eq. 34): achievable torques are normal to m; the rank is 2 < 3 and says so
    Bb = _B_bar(COILS8, P_ROBOT)
    m = np.array([0.0, 0.0, 0.03])
    tau = np.array([4e-6, -2e-6, 0.0])
    res = ElectromagnetAllocator(20.0, mode="torque").solve(Bb, m, tau)
    assert res.rank == 2 and res.task_dof == 2 and res.feasible and res.events == []
    b = _magpy_B(_coil_moments(COILS8) * res.currents[:, None], COILS8[:, :3], P_ROBOT)
    np.testing.assert_allclose(np.cross(m, b), tau, atol=1e-9 * np.linalg.norm(tau))
    res = ElectromagnetAllocator(100.0, mode="torque_force").solve(Bb, m, np.r_[tau, 0, 0, 2e-6])
    assert res.rank == 5 and res.task_dof == 5 and res.condition_number < 100
    assert res.feasible and res.relative_residual < 1e-9


def test_electromagnet_validation():
    with pytest.raises(ValueError, match="current_limits"):
        ElectromagnetAllocator([1.0, -1.0])
    with pytest.raises(ValueError, match="mode"):
        ElectromagnetAllocator(1.0, mode="bhat_force")
    alloc = ElectromagnetAllocator(np.ones(3))
    with pytest.raises(ValueError, match="current_limits has 3"):
        alloc.solve(np.zeros((8, 4)), M_ROBOT, np.zeros(6))
    with pytest.raises(ValueError, match="target"):
        alloc.solve(np.zeros((8, 3)), M_ROBOT, np.zeros(3))
    with pytest.raises(ValueError, match="B_bar"):
        alloc.solve(np.zeros((6, 3)), M_ROBOT, np.zeros(6))


# ================================================================================= permanent magnets

def test_dipole_hessian_matches_finite_differences():
    m, p = np.array([3.0, -1.0, 20.0]), np.array([0.01, 0.02, 0.2])
    x = np.array([[0.0, 0.0, 0.0], [0.05, -0.03, 0.1], [-0.1, 0.1, 0.3]])
    H = dipole_field_hessian(m, p, x)
    h = 1e-6
    for l in range(3):
        d = np.zeros(3)
        d[l] = h
        fd = (dipole_field_gradient(m, p, x + d) - dipole_field_gradient(m, p, x - d)) / (2 * h)
        np.testing.assert_allclose(H[..., l], fd, rtol=1e-6, atol=1e-7 * np.abs(H).max())
    np.testing.assert_allclose(H, np.swapaxes(H, 1, 3), atol=1e-12 * np.abs(H).max())  # symmetric
    np.testing.assert_allclose(np.einsum("kiil->kl", H), 0.0, atol=1e-12 * np.abs(H).max())  # div-free


def _pose_fd(pa, ma, x, fun, h_ang=1e-6, h_pos=1e-7):
    """Central differences of fun(p, m) over the twist [dtheta; dp]."""
    cols = []
    for l in range(6):
        d = np.zeros(3)
        if l < 3:
            d[l] = h_ang
            plus = fun(pa, Rotation.from_rotvec(d).apply(ma))
            minus = fun(pa, Rotation.from_rotvec(-d).apply(ma))
            cols.append((plus - minus) / (2 * h_ang))
        else:
            d[l - 3] = h_pos
            cols.append((fun(pa + d, ma) - fun(pa - d, ma)) / (2 * h_pos))
    return np.stack(cols, axis=-1)


def test_pose_jacobian_matches_finite_differences():
    pa, ma = np.array([0.02, -0.01, 0.15]), np.array([5.0, 10.0, 60.0])
    x = np.array([[0.0, 0.0, 0.0], [0.03, 0.02, -0.01]])
    b, G, db, dG = magnet_pose_jacobian(pa, ma, x)
    fd_b = _pose_fd(pa, ma, x, lambda p, m: dipole_field(m, p, x))
    fd_G = _pose_fd(pa, ma, x, lambda p, m: dipole_field_gradient(m, p, x))
    np.testing.assert_allclose(db, fd_b, rtol=1e-5, atol=1e-6 * np.abs(db).max())
    np.testing.assert_allclose(dG, fd_G, rtol=1e-5, atol=1e-6 * np.abs(dG).max())


@pytest.mark.parametrize("mode", ["bhat_force", "torque_force", "field", "bhat"])
def test_task_values_and_jacobian_two_magnets_two_robots(mode):
    pa = np.array([[0.02, -0.01, 0.15], [-0.1, 0.05, 0.12]])
    ma = np.array([[5.0, 10.0, 60.0], [-30.0, 0.0, 20.0]])
    pr = np.array([[0.0, 0.0, 0.0], [0.03, 0.02, -0.01]])
    mr = np.array([[0.0, 0.1, 0.05], [0.126, 0.0, 0.0]])
    alloc = PermanentMagnetAllocator(mode=mode)
    y, J, b, G = alloc.task(pa, ma, pr, mr)
    # values against magpylib
    for j in range(2):
        B = _magpy_B(ma, pa, pr[j])
        f = _magpy_force(ma, pa, pr[j], mr[j])
        ref = {"bhat": B / np.linalg.norm(B), "field": B, "torque": np.cross(mr[j], B), "force": f}
        for i, blk in enumerate(alloc.blocks):
            np.testing.assert_allclose(y[j, 3 * i:3 * i + 3], ref[blk], rtol=2e-5,
                                       atol=1e-6 * np.linalg.norm(ref[blk]))
    # Jacobian against central differences of the task values
    for k in range(2):
        def fun(p, m, k=k):
            P, Mm = pa.copy(), ma.copy()
            P[k], Mm[k] = p, m
            return alloc.task(P, Mm, pr, mr)[0].ravel()
        fd = _pose_fd(pa[k], ma[k], None, fun)
        Jk = J[:, 6 * k:6 * k + 6]
        np.testing.assert_allclose(Jk, fd, rtol=1e-5, atol=1e-6 * np.abs(Jk).max())


# --- synthetic arm: q = [rotation vector; position] of one magnet, exact kinematics ------------

M_BODY = np.array([0.0, 0.0, 40.0])  # A m^2 in the magnet frame
P_CAPSULE = np.zeros((1, 3))
M_CAPSULE = np.array([[0.126, 0.0, 0.0]])


def _left_jacobian(th):
    phi = np.linalg.norm(th)
    Kx = np.array([[0, -th[2], th[1]], [th[2], 0, -th[0]], [-th[1], th[0], 0]])
    if phi < 1e-8:
        return np.eye(3) + 0.5 * Kx
    return np.eye(3) + (1 - np.cos(phi)) / phi**2 * Kx + (phi - np.sin(phi)) / phi**3 * Kx @ Kx


def _kinematics(q, zero_rows=()):
    m = Rotation.from_rotvec(q[:3]).apply(M_BODY)
    J = np.zeros((6, 6))
    J[:3, :3] = _left_jacobian(q[:3])  # spatial angular velocity = J_l(theta) theta_dot
    J[3:, 3:] = np.eye(3)
    for r in zero_rows:
        J[r] = 0.0
    return q[3:][None, :], m[None, :], J[None]


def _true_targets():
    q_true = np.r_[0.3, -0.2, 0.1, 0.02, -0.015, 0.14]
    p, m, _ = _kinematics(q_true)
    B = _magpy_B(m, p, P_CAPSULE[0])
    f = _magpy_force(m, p, P_CAPSULE[0], M_CAPSULE[0])
    return q_true, np.r_[B / np.linalg.norm(B), f][None, :]


def test_synthetic_arm_converges_to_requested_heading_and_force():
    q_true, targets = _true_targets()
    q0 = q_true + np.r_[0.25, 0.2, -0.15, 0.02, 0.015, 0.02]
    alloc = PermanentMagnetAllocator(mode="bhat_force", max_joint_speed=0.2, tolerance=1e-3)
    res = alloc.solve(q0, _kinematics, P_CAPSULE, M_CAPSULE, targets, dt=1.0, max_iterations=60)
    assert res.converged and res.iterations < 60
    # verify the found pose independently with magpylib
    p, m, _ = _kinematics(res.q_new)
    B = _magpy_B(m, p, P_CAPSULE[0])
    f = _magpy_force(m, p, P_CAPSULE[0], M_CAPSULE[0])
    heading_err = np.arccos(np.clip(B @ targets[0, :3] / np.linalg.norm(B), -1, 1))
    f_ref = np.linalg.norm(M_CAPSULE[0]) * 0.1
    assert heading_err < 1e-3
    assert np.linalg.norm(f - targets[0, 3:]) < 1e-3 * f_ref + 1e-5 * np.linalg.norm(targets[0, 3:])


def test_per_tick_steps_track_with_bounded_increments():
    q_true, targets = _true_targets()
    q = q_true + np.r_[0.2, -0.1, 0.1, -0.01, 0.01, 0.015]
    dt, vmax = 0.02, 0.5
    alloc = PermanentMagnetAllocator(mode="bhat_force", max_joint_speed=vmax)
    errs = []
    for _ in range(300):
        res = alloc.step(q, *_kinematics(q), P_CAPSULE, M_CAPSULE, targets, dt)
        assert np.all(np.abs(res.dq) <= vmax * dt * (1 + 1e-12))
        errs.append(res.weighted_error_norm)
        q = res.q_new
    assert res.targets_met
    assert errs[-1] < 1e-2 * errs[0]


def test_singular_arm_is_reported_and_step_stays_bounded():
    q_true, targets = _true_targets()
    q = q_true + np.r_[0.2, -0.1, 0.1, -0.01, 0.01, 0.015]
    dt, vmax = 0.02, 0.5
    alloc = PermanentMagnetAllocator(mode="bhat_force", max_joint_speed=vmax)
    # the arm cannot translate along z (a zero singular value)
    res = alloc.step(q, *_kinematics(q, zero_rows=(5,)), P_CAPSULE, M_CAPSULE, targets, dt)
    assert res.arm_singular[0] and res.manipulability[0] < 1e-12
    assert any("arm singularity" in e for e in res.events)
    assert np.all(np.isfinite(res.dq)) and np.all(np.abs(res.dq) <= vmax * dt * (1 + 1e-12))
    # an arm that can only rotate the magnet: 3 joints for 5 task dof -> task singular, max damping
    res = alloc.step(q, *_kinematics(q, zero_rows=(3, 4, 5)), P_CAPSULE, M_CAPSULE, targets, dt)
    assert res.sigma_min < 1e-12 and res.damping == pytest.approx(alloc.damping_max**2)
    assert any("near-singular" in e for e in res.events)
    assert np.all(np.isfinite(res.dq)) and np.all(np.abs(res.dq) <= vmax * dt * (1 + 1e-12))
    assert np.all(res.dq[3:] == 0.0)  # joints without effect are not moved


def test_joint_limits_are_respected():
    q_true, targets = _true_targets()
    q = q_true + np.r_[0.0, 0.0, 0.0, 0.02, 0.0, 0.03]
    lower = np.r_[-np.pi * np.ones(3), -0.1, -0.1, q[5] - 0.005]
    upper = np.r_[np.pi * np.ones(3), 0.1, 0.1, q[5] + 0.005]  # z cannot reach q_true[5]
    alloc = PermanentMagnetAllocator(mode="bhat_force", joint_lower=lower, joint_upper=upper, max_joint_speed=0.5)
    hits, events = [], []
    for _ in range(100):
        res = alloc.step(q, *_kinematics(q), P_CAPSULE, M_CAPSULE, targets, 0.02)
        assert np.all(res.q_new >= lower - 1e-15) and np.all(res.q_new <= upper + 1e-15)
        hits += res.joint_limits_hit
        events += res.events
        q = res.q_new
    assert 5 in hits and any("joint limits" in e for e in events)
    assert q[5] == pytest.approx(lower[5])  # it went as far as allowed towards the target
    assert not res.targets_met  # and says that the request is out of reach from there


def _two_arm_kinematics(q):
    p1, m1, J1 = _kinematics(q[:6])
    p2, m2, J2 = _kinematics(q[6:])
    J = np.zeros((2, 6, 12))
    J[0, :, :6], J[1, :, 6:] = J1[0], J2[0]
    return np.vstack([p1, p2]), np.vstack([m1, m2]), J


def test_dual_magnets_dual_capsules_converge():
    # use case III(c): two arm-carried magnets steer two capsules (targets from a true pose pair)
    pr = np.array([[-0.04, 0.0, 0.0], [0.04, 0.0, 0.0]])
    mr = np.array([[0.126, 0.0, 0.0], [0.0, 0.126, 0.0]])
    q_true = np.r_[0.3, -0.2, 0.1, -0.05, 0.0, 0.13, -0.2, 0.3, 0.0, 0.06, 0.01, 0.14]
    p, m, _ = _two_arm_kinematics(q_true)
    targets = []
    for j in range(2):
        B = _magpy_B(m, p, pr[j])
        targets.append(np.r_[B / np.linalg.norm(B), _magpy_force(m, p, pr[j], mr[j])])
    targets = np.array(targets)
    alloc = PermanentMagnetAllocator(mode="bhat_force", max_joint_speed=0.2, tolerance=1e-3)
    q0 = q_true + 0.5 * np.r_[0.2, 0.1, -0.1, 0.01, 0.01, 0.01, -0.1, 0.1, 0.1, -0.01, 0.01, 0.01]
    res = alloc.solve(q0, _two_arm_kinematics, pr, mr, targets, max_iterations=80)
    assert res.converged, res.events
    assert res.manipulability.shape == (2,) and not res.arm_singular.any()
    p, m, _ = _two_arm_kinematics(res.q_new)
    for j in range(2):
        B = _magpy_B(m, p, pr[j])
        f = _magpy_force(m, p, pr[j], mr[j])
        assert np.arccos(np.clip(B @ targets[j, :3] / np.linalg.norm(B), -1, 1)) < 1e-3
        assert np.linalg.norm(f - targets[j, 3:]) < 1e-3 * 0.0126 + 1e-5 * np.linalg.norm(targets[j, 3:])


def test_unreachable_request_stops_within_the_iteration_budget():
    # two capsules 1 mm apart asking for opposite field directions, magnet kept >= 0.1 m away
    pr = np.array([[0.0, 0.0, 0.0], [0.001, 0.0, 0.0]])
    mr = np.array([[0.126, 0.0, 0.0], [0.126, 0.0, 0.0]])
    targets = np.array([[0, 0, 1, 0, 0, 0], [0, 0, -1, 0, 0, 0]], float)
    lower = np.r_[-np.pi * np.ones(3), -0.1, -0.1, 0.1]
    upper = np.r_[np.pi * np.ones(3), 0.1, 0.1, 0.3]
    alloc = PermanentMagnetAllocator(joint_lower=lower, joint_upper=upper, max_joint_speed=0.2)
    res = alloc.solve(np.r_[0, 0, 0, 0, 0, 0.15], _kinematics, pr, mr, targets, max_iterations=30)
    assert not res.converged and res.iterations <= 30
    assert any("stalled" in e or "did not converge" in e for e in res.events)
    assert np.all(res.q_new >= lower) and np.all(res.q_new <= upper)
    assert np.all(res.heading_error > 1.0)  # the residual is reported, not hidden


def test_permanent_magnet_validation():
    alloc = PermanentMagnetAllocator()
    p, m, J = _kinematics(np.r_[0, 0, 0, 0, 0, 0.15])
    with pytest.raises(ValueError, match="targets"):
        alloc.step(np.zeros(6), p, m, J, P_CAPSULE, M_CAPSULE, np.zeros(3), 0.01)
    with pytest.raises(ValueError, match="magnet_jacobians"):
        alloc.step(np.zeros(6), p, m, J[:, :, :5], P_CAPSULE, M_CAPSULE, np.r_[1, 0, 0, 0, 0, 0], 0.01)
    with pytest.raises(ValueError, match="dt"):
        alloc.step(np.zeros(6), p, m, J, P_CAPSULE, M_CAPSULE, np.r_[1, 0, 0, 0, 0, 0], 0.0)
    with pytest.raises(ValueError, match="mode"):
        PermanentMagnetAllocator(mode="bhat_field")


def test_magnets_closer_than_the_minimum_distance_are_pushed_apart():
    # Two synthetic magnets 4 cm apart steering one capsule each; with a 10 cm minimum distance
    # the separation rows drive them apart (measured independently from the kinematics) and
    # the magnetic targets stay met to first order when the task has spare joints.
    pr = np.array([[-0.04, 0.0, 0.0], [0.04, 0.0, 0.0]])
    mr = np.array([[0.126, 0.0, 0.0], [0.0, 0.126, 0.0]])
    q = np.r_[0.3, -0.2, 0.1, -0.02, 0.0, 0.13, -0.2, 0.3, 0.0, 0.02, 0.0, 0.13]
    p, m, _ = _two_arm_kinematics(q)
    targets = []
    for j in range(2):
        B = _magpy_B(m, p, pr[j])
        targets.append(np.r_[B / np.linalg.norm(B), _magpy_force(m, p, pr[j], mr[j])])
    targets = np.array(targets)
    d0 = np.linalg.norm(p[0] - p[1])
    plain = PermanentMagnetAllocator(mode="bhat_force", max_joint_speed=0.05)
    res0 = plain.step(q, *_two_arm_kinematics(q), pr, mr, targets, 1.0)
    # targets met (to the finite-difference accuracy of the magpylib force): nothing moves
    assert np.max(np.abs(res0.dq)) < 1e-6
    sep = PermanentMagnetAllocator(mode="bhat_force", max_joint_speed=0.05, min_magnet_distance=0.10)
    for _ in range(40):
        res = sep.step(q, *_two_arm_kinematics(q), pr, mr, targets, 1.0)
        q = res.q_new
    p1, _, _ = _two_arm_kinematics(q)
    assert np.linalg.norm(p1[0] - p1[1]) > d0 + 0.03
    # 12 joints for 10 magnetic rows + 1 separation row: the headings stay close to their targets
    assert np.max(res.heading_error) < 0.05

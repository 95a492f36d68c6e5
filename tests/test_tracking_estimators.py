"""EKF (eqs. 41-52, Algorithm 1 corrected) and Levenberg-Marquardt pose estimators.

Truth comes from magpylib (independent field code) or from the measurement model in noise-free
recovery tests (the estimator must invert it); the LM optimum is cross-checked against
scipy.optimize.least_squares; filter consistency against the chi-square distribution.
"""
import magpylib as magpy
import numpy as np
import pytest
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from magdrake.models.tracking import (
    DipoleEkf,
    DipoleLmTracker,
    MagnetOnRobotModel,
    SensorArray,
    SensorOnRobotModel,
    SensorPoseEkf,
    SensorPoseLmTracker,
    dipole_prior,
    direction_rate_matrix,
    grid_positions,
    multistart_magnet_pose,
    multistart_sensor_pose,
    quaternion_angle,
    quaternion_rate_matrix,
    retract_direction,
    retract_quaternion,
    sensor_pose_prior,
    solve_magnet_pose,
    solve_sensor_pose,
)

MAG = 0.1  # A m^2
SIGMA = 1e-7  # T
S16 = grid_positions(4, 4, 0.1)
P_TRUE = np.array([0.012, -0.023, 0.1])
M_TRUE = np.array([0.3, -0.4, 0.866])
M_TRUE = M_TRUE / np.linalg.norm(M_TRUE)
BOX = np.array([[-0.15, -0.15, 0.03], [0.15, 0.15, 0.25]])

COILS = np.array([[-0.15, -0.1, 0.0], [0.15, -0.1, 0.0], [-0.15, 0.1, 0.0], [0.15, 0.1, 0.0],
                  [0.0, -0.18, 0.02], [0.0, 0.18, 0.02], [-0.2, 0.0, 0.03], [0.2, 0.0, 0.03]])
COIL_M = 0.5 * np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [0, 1, 1], [1, 0, 1],
                         [1, -1, 1], [-1, 1, 1]], dtype=float)
COIL_M /= np.linalg.norm(COIL_M, axis=1)[:, None] / 0.5
PS_TRUE = np.array([0.02, -0.01, 0.12])
Q_TRUE = np.array([0.8, 0.1, -0.4, 0.3]) / np.linalg.norm([0.8, 0.1, -0.4, 0.3])


def magpy_readings(p, m_hat, S=S16, R=None):
    """Independent noise-free readings (sensor frames) from magpylib."""
    B = magpy.misc.Dipole(moment=MAG * m_hat, position=p).getB(S)
    return B if R is None else np.einsum("nij,nj->ni", R, B)


COIL_SOURCES = [magpy.misc.Dipole(moment=m, position=c) for c, m in zip(COILS, COIL_M)]


def magpy_coil_readings(p, q):
    """Independent readings of the body-frame sensor (scipy quaternion convention, scalar-last)."""
    Rbw = Rotation.from_quat([q[1], q[2], q[3], q[0]]).as_matrix()
    return magpy.getB(COIL_SOURCES, p) @ Rbw  # row j: (R^T b_j)^T


def saturate_strongest(R, B):
    """Saturation level that clips exactly the sensor with the largest |reading| component."""
    peak = np.sort(np.abs(np.einsum("nij,nj->ni", R, B)).max(axis=1))
    return 0.5 * (peak[-1] + peak[-2]), int(np.argmax(np.abs(np.einsum("nij,nj->ni", R, B)).max(axis=1)))


def angle(a, b):
    return np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1))


# ============================================================================ LM
def test_lm_single_shot_noise_free_magnet():
    model = MagnetOnRobotModel(S16, MAG)
    z = magpy_readings(P_TRUE, M_TRUE)
    res = solve_magnet_pose(model, z, P_TRUE + [0.008, -0.006, 0.01],
                            retract_direction(M_TRUE, [0.15, -0.1]), noise_std=SIGMA)
    assert res.converged, res.status
    # magpylib's mu0 = 4 pi 1e-7 differs from CODATA by 5e-10 relative: negligible here
    assert np.linalg.norm(res.position - P_TRUE) < 1e-6
    assert angle(res.orientation, M_TRUE) < 1e-5
    assert res.dof == 48 - 5 and res.covariance.shape == (5, 5)
    assert np.all(np.linalg.eigvalsh(res.covariance) > 0)


def test_lm_single_shot_noise_free_sensor_pose():
    model = SensorOnRobotModel(COILS, COIL_M)
    z = magpy_coil_readings(PS_TRUE, Q_TRUE)
    res = solve_sensor_pose(model, z, PS_TRUE + [0.01, 0.005, -0.008],
                            retract_quaternion(Q_TRUE, [0.2, -0.1, 0.15]), noise_std=SIGMA)
    assert res.converged, res.status
    assert np.linalg.norm(res.position - PS_TRUE) < 1e-6
    assert quaternion_angle(res.orientation, Q_TRUE) < 1e-5
    assert res.dof == 24 - 6 and res.covariance.shape == (6, 6)


def test_lm_matches_scipy_least_squares_on_noisy_sample():
    """Same weighted problem, independent optimiser (MINPACK lm) -> same optimum."""
    model = MagnetOnRobotModel(S16, MAG)
    rng = np.random.default_rng(1)
    z = magpy_readings(P_TRUE, M_TRUE) + SIGMA * rng.standard_normal((16, 3))
    p0, m0 = P_TRUE + 0.003, retract_direction(M_TRUE, [0.05, 0.05])
    res = solve_magnet_pose(model, z, p0, m0, noise_std=SIGMA)

    def resid(x):  # spherical-angle parametrisation, independent of our tangent chart
        th, ph = x[3], x[4]
        m = np.array([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)])
        return (magpy.misc.Dipole(moment=MAG * m, position=x[:3]).getB(S16) - z).ravel() / SIGMA

    th0 = np.arccos(m0[2])
    sp = least_squares(resid, np.r_[p0, th0, np.arctan2(m0[1], m0[0])], method="lm",
                       xtol=1e-14, ftol=1e-14, gtol=1e-14)
    assert np.linalg.norm(res.position - sp.x[:3]) < 1e-9
    assert res.cost == pytest.approx(sp.cost, rel=1e-6)
    assert res.nis == pytest.approx(2 * sp.cost, rel=1e-6)


def test_lm_multistart_without_prior():
    model = MagnetOnRobotModel(S16, MAG)
    rng = np.random.default_rng(4)
    z = magpy_readings(P_TRUE, M_TRUE) + SIGMA * rng.standard_normal((16, 3))
    res = multistart_magnet_pose(model, z, BOX, noise_std=SIGMA, n_starts=6, seed=0)
    assert res.n_starts == 6 and res.converged
    assert np.linalg.norm(res.position - P_TRUE) < 5 * res.position_std
    grid = multistart_magnet_pose(model, z, BOX, noise_std=SIGMA, n_starts=8, method="grid")
    np.testing.assert_allclose(grid.position, res.position, atol=1e-9)
    smodel = SensorOnRobotModel(COILS, COIL_M)
    zs = magpy_coil_readings(PS_TRUE, Q_TRUE)
    sres = multistart_sensor_pose(smodel, zs, BOX, noise_std=SIGMA, n_starts=6, seed=1)
    assert np.linalg.norm(sres.position - PS_TRUE) < 1e-6
    assert quaternion_angle(sres.orientation, Q_TRUE) < 1e-5


def test_lm_tracker_warm_start_follows_motion():
    tr = DipoleLmTracker(S16, MAG, noise_std=SIGMA, bounds=BOX, seed=2)
    with pytest.raises(ValueError, match="prior"):
        DipoleLmTracker(S16, MAG, noise_std=SIGMA).solve(np.zeros((16, 3)))
    its = []
    for k in range(20):
        p = P_TRUE + [0.002 * k, 0.0, 0.0]
        res = tr.step(magpy_readings(p, M_TRUE), t=0.01 * k)
        assert np.linalg.norm(res.position - p) < 1e-6 and res.t == pytest.approx(0.01 * k)
        its.append(res.iterations)
    assert max(its[1:]) < its[0]  # warm start needs fewer iterations than the multi-start
    st = SensorPoseLmTracker(COILS, COIL_M, noise_std=SIGMA, initial_position=PS_TRUE + 0.005,
                             initial_quaternion=Q_TRUE)
    res = st.step(magpy_coil_readings(PS_TRUE, Q_TRUE), t=0.0)
    assert np.linalg.norm(res.position - PS_TRUE) < 1e-6


def test_lm_excludes_nan_dead_and_saturated_sensors():
    R = Rotation.random(16, random_state=5).as_matrix()
    B = magpy_readings(P_TRUE, M_TRUE)
    sat, strongest = saturate_strongest(R, B)
    assert strongest not in (0, 3, 7)
    arr = SensorArray(S16, orientations=R, noise_std=0.0, saturation=sat, dead_sensors=[0, 7])
    z, valid = arr.read(B)
    z[3, 1] = np.nan  # a glitch
    assert valid.sum() == 13
    model = MagnetOnRobotModel(S16, MAG, R)
    res = solve_magnet_pose(model, z, P_TRUE + 0.005, M_TRUE, noise_std=SIGMA, mask=valid)
    assert res.dof == 3 * 13 - 1 - 5  # 13 valid sensors, row (3, y) NaN: 38 rows, 5 parameters
    assert np.linalg.norm(res.position - P_TRUE) < 1e-6
    assert res.valid_rows.sum() == 38
    # without the mask the clipped reading biases the estimate: shows the mask matters
    bad = solve_magnet_pose(model, z, P_TRUE + 0.005, M_TRUE, noise_std=SIGMA)
    assert np.linalg.norm(bad.position - P_TRUE) > 1e-4


# ============================================================================ EKF
def run_static(ekf, z, n, dt=1e-3, mask=None):
    for k in range(1, n + 1):
        r = ekf.step(z, k * dt, mask)
    return r


def test_ekf_update_equals_textbook_algorithm_at_predicted_state():
    """One step against Algorithm 1 written out here with S^-1 explicitly, linearised at the
    predicted state x_k^-, Joseph form, then renormalisation with its Jacobian."""
    R = Rotation.random(16, random_state=3).as_matrix()
    z = magpy_readings(P_TRUE, M_TRUE, R=R) + SIGMA * np.random.default_rng(0).standard_normal((16, 3))
    x0, P0 = dipole_prior(P_TRUE + [0.002, -0.001, 0.002], retract_direction(M_TRUE, [0.02, 0.01]),
                          velocity=[0.01, 0.0, -0.02], position_std=0.003, velocity_std=0.02,
                          direction_std=0.05)
    mask = np.ones(16, bool)
    mask[4] = False
    ekf = DipoleEkf(S16, MAG, x0, P0, sensor_orientations=R, noise_std=SIGMA, sigma_a=2.0,
                    sigma_omega=1.0, t0=0.5)
    dt = 2e-3
    ekf.predict(dt)
    xm, Pm = ekf.state, ekf.covariance
    A = np.eye(9)
    A[:3, 3:6] = dt * np.eye(3)
    m = x0[6:]
    Cm = np.array([[0, m[2], -m[1]], [-m[2], 0, m[0]], [m[1], -m[0], 0]])  # eq. 47
    G = np.zeros((9, 6))
    G[:3, :3], G[3:6, :3], G[6:, 3:] = 0.5 * dt**2 * np.eye(3), dt * np.eye(3), Cm * dt
    np.testing.assert_allclose(xm, A @ x0, rtol=1e-15)
    np.testing.assert_allclose(Pm, A @ P0 @ A.T + G @ np.diag([4, 4, 4, 1, 1, 1.0]) @ G.T,
                               rtol=1e-12, atol=1e-20)
    model = MagnetOnRobotModel(S16, MAG, R)
    h, Jp, Jm = model.jacobian(xm[:3], xm[6:])
    rows = np.repeat(mask, 3)
    H = np.zeros((45, 9))
    H[:, :3], H[:, 6:] = Jp[rows], Jm[rows]
    U = SIGMA**2 * np.eye(45)
    nu = z.ravel()[rows] - h[rows]
    S = H @ Pm @ H.T + U
    K = Pm @ H.T @ np.linalg.inv(S)
    x = xm + K @ nu
    I_KH = np.eye(9) - K @ H
    P = I_KH @ Pm @ I_KH.T + K @ U @ K.T
    n = np.linalg.norm(x[6:])
    T = np.eye(9)
    T[6:, 6:] = (np.eye(3) - np.outer(x[6:], x[6:]) / n**2) / n
    x[6:] /= n
    P = T @ P @ T.T
    r = ekf.update(z, mask)
    np.testing.assert_allclose(r.state, x, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(r.covariance, P, rtol=1e-7, atol=1e-9 * np.abs(P).max())
    assert r.nis == pytest.approx(nu @ np.linalg.solve(S, nu), rel=1e-9)
    assert r.dof == 45


def test_ekf_recovers_static_magnet_from_offset_prior():
    z = magpy_readings(P_TRUE, M_TRUE)
    x0, P0 = dipole_prior(P_TRUE + [0.006, -0.004, 0.005], retract_direction(M_TRUE, [0.1, 0.05]),
                          position_std=0.01, velocity_std=0.01, direction_std=0.2)
    ekf = DipoleEkf(S16, MAG, x0, P0, noise_std=SIGMA, sigma_a=1.0, sigma_omega=1.0)
    r = run_static(ekf, z, 400)
    assert np.linalg.norm(r.position - P_TRUE) < 1e-6
    assert angle(r.orientation, M_TRUE) < 1e-5
    assert np.linalg.norm(r.orientation) == pytest.approx(1.0, abs=1e-14)
    assert abs(r.covariance[6:, 6:] @ r.orientation).max() < 1e-12 * np.abs(r.covariance).max()
    assert r.dof == 48 and not r.nis_exceeded


def test_ekf_recovers_static_sensor_pose_from_offset_prior():
    z = magpy_coil_readings(PS_TRUE, Q_TRUE)
    x0, P0 = sensor_pose_prior(PS_TRUE + [0.005, 0.004, -0.006], retract_quaternion(Q_TRUE, [0.1, -0.05, 0.08]),
                               position_std=0.01, velocity_std=0.01, angle_std=0.2)
    ekf = SensorPoseEkf(COILS, COIL_M, x0, P0, noise_std=SIGMA, sigma_a=1.0, sigma_omega=1.0)
    r = run_static(ekf, z, 400)
    assert np.linalg.norm(r.position - PS_TRUE) < 1e-6
    assert quaternion_angle(r.orientation, Q_TRUE) < 1e-5
    assert np.linalg.norm(r.orientation) == pytest.approx(1.0, abs=1e-14)


def test_ekf_uses_actual_irregular_dt():
    """Constant-velocity magnet sampled at irregular times: the CV model is exact, so the
    estimate converges to the truth only if each step uses its real dt."""
    rng = np.random.default_rng(8)
    v = np.array([0.05, -0.02, 0.01])
    p_start = np.array([-0.03, 0.0, 0.09])
    x0, P0 = dipole_prior(p_start + 0.003, M_TRUE, position_std=0.01, velocity_std=0.1,
                          direction_std=0.1)
    ekf = DipoleEkf(S16, MAG, x0, P0, noise_std=SIGMA, sigma_a=1.0, sigma_omega=0.5)
    t = 0.0
    for _ in range(800):
        t += rng.uniform(0.3e-3, 2e-3)
        r = ekf.step(magpy_readings(p_start + v * t, M_TRUE), t)
    assert np.linalg.norm(r.position - (p_start + v * t)) < 1e-6
    assert np.linalg.norm(r.velocity - v) < 1e-4
    with pytest.raises(ValueError, match="previous step time"):
        ekf.step(magpy_readings(p_start, M_TRUE), t - 1e-3)


def test_ekf_excludes_invalid_sensors():
    R = Rotation.random(16, random_state=9).as_matrix()
    B = magpy_readings(P_TRUE, M_TRUE)
    sat, strongest = saturate_strongest(R, B)
    assert strongest not in (2, 10)
    arr = SensorArray(S16, orientations=R, noise_std=0.0, saturation=sat, dead_sensors=[2])
    z, valid = arr.read(B)
    z[10, 2] = np.nan
    x0, P0 = dipole_prior(P_TRUE + 0.004, M_TRUE, position_std=0.01, velocity_std=0.01,
                          direction_std=0.1)
    ekf = DipoleEkf.from_sensor_array(SensorArray(S16, orientations=R, noise_std=SIGMA), MAG,
                                      x0, P0, sigma_a=1.0, sigma_omega=1.0)
    r = run_static(ekf, z, 400, mask=valid)
    assert r.dof == 3 * 14 - 1
    assert np.all(np.isnan(r.innovation[~r.valid_rows]))
    assert np.linalg.norm(r.position - P_TRUE) < 1e-6
    # all sensors invalid: prediction only, no crash, no update
    r2 = ekf.step(np.full((16, 3), np.nan), 1.0)
    assert r2.dof == 0 and np.isnan(r2.nis) and not r2.nis_exceeded


def test_ekf_nis_flags_inconsistent_measurement():
    z = magpy_readings(P_TRUE, M_TRUE)
    x0, P0 = dipole_prior(P_TRUE + 0.002, M_TRUE, position_std=0.01, velocity_std=0.01,
                          direction_std=0.1)
    ekf = DipoleEkf(S16, MAG, x0, P0, noise_std=SIGMA, sigma_a=1.0, sigma_omega=1.0)
    r = run_static(ekf, z, 100)
    assert not r.nis_exceeded
    assert r.nis_threshold == pytest.approx(chi2.ppf(0.999, 48))
    r = ekf.step(z + [3e-6, 0.0, 0.0], 0.101)  # unmodelled uniform disturbance (30 sigma)
    assert r.nis_exceeded and r.nis > r.nis_threshold


def test_ekf_nis_consistent_with_chi_square_on_long_noisy_run():
    """Truth simulated with the filter's own process model (white acceleration and angular
    rate) and the physical field from magpylib; the time-averaged NIS must be consistent with
    chi2(dof): sum NIS ~ chi2(N dof) (two-sided 99.9 % interval)."""
    rng = np.random.default_rng(3)
    dt, sa, sw, n = 1e-3, 0.2, 0.5, 2500
    arr = SensorArray(S16, noise_std=SIGMA, seed=5)
    p0, m0 = np.array([0.0, 0.0, 0.1]), np.array([0.0, 0.6, 0.8])
    x0, P0 = dipole_prior(p0, m0, position_std=0.002, velocity_std=0.01, direction_std=0.03)
    # honest prior: the truth is a draw from N(x0, P0), never x0 itself
    p = p0 + 0.002 * rng.standard_normal(3)
    v = 0.01 * rng.standard_normal(3)
    m = retract_direction(m0, 0.03 * rng.standard_normal(2))
    ekf = DipoleEkf(S16, MAG, x0, P0, noise_std=SIGMA, sigma_a=sa, sigma_omega=sw)
    nis = np.empty(n)
    for k in range(n):
        a, w = sa * rng.standard_normal(3), sw * rng.standard_normal(3)
        p, v = p + v * dt + 0.5 * a * dt * dt, v + a * dt
        m = m + direction_rate_matrix(m) @ w * dt
        m /= np.linalg.norm(m)
        B = magpy.misc.Dipole(moment=MAG * m, position=p).getB(S16)
        z, valid = arr.read(B)
        nis[k] = ekf.step(z, (k + 1) * dt, valid).nis
    dof = 48
    lo, hi = chi2.ppf([0.0005, 0.9995], n * dof) / n
    assert lo < nis.mean() < hi, (nis.mean(), lo, hi)
    assert np.mean(nis > chi2.ppf(0.999, dof)) < 0.005


def test_sensor_pose_ekf_nis_consistent():
    rng = np.random.default_rng(12)
    dt, sa, sw, n = 1e-3, 0.2, 0.5, 1500
    x0, P0 = sensor_pose_prior(PS_TRUE, Q_TRUE, position_std=0.002, velocity_std=0.01, angle_std=0.03)
    p = PS_TRUE + 0.002 * rng.standard_normal(3)
    v = 0.01 * rng.standard_normal(3)
    q = retract_quaternion(Q_TRUE, 0.03 * rng.standard_normal(3))
    ekf = SensorPoseEkf(COILS, COIL_M, x0, P0, noise_std=SIGMA, sigma_a=sa, sigma_omega=sw)
    nis = np.empty(n)
    for k in range(n):
        a, w = sa * rng.standard_normal(3), sw * rng.standard_normal(3)
        p, v = p + v * dt + 0.5 * a * dt * dt, v + a * dt
        q = q + 0.5 * quaternion_rate_matrix(q) @ w * dt
        q /= np.linalg.norm(q)
        z = magpy_coil_readings(p, q) + SIGMA * rng.standard_normal((8, 3))
        nis[k] = ekf.step(z, (k + 1) * dt).nis
    lo, hi = chi2.ppf([0.0005, 0.9995], n * 24) / n
    assert lo < nis.mean() < hi, (nis.mean(), lo, hi)


def test_ekf_rejects_bad_arguments():
    x0, P0 = dipole_prior(P_TRUE, M_TRUE, position_std=0.01, velocity_std=0.01, direction_std=0.1)
    with pytest.raises(ValueError, match="x0"):
        DipoleEkf(S16, MAG, x0[:6], P0, noise_std=SIGMA, sigma_a=1, sigma_omega=1)
    with pytest.raises(ValueError, match="P0"):
        DipoleEkf(S16, MAG, x0, -P0, noise_std=SIGMA, sigma_a=1, sigma_omega=1)
    with pytest.raises(ValueError, match="noise_std"):
        DipoleEkf(S16, MAG, x0, P0, noise_std=0.0, sigma_a=1, sigma_omega=1)
    ekf = DipoleEkf(S16, MAG, x0, P0, noise_std=SIGMA, sigma_a=1, sigma_omega=1)
    with pytest.raises(ValueError, match="readings"):
        ekf.step(np.zeros((15, 3)), 0.1)

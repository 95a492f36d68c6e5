"""Cramer-Rao lower bounds: Fisher information against finite differences of magpylib's field
(independent model and derivative), and Monte Carlo efficiency of the LM estimator."""
import matplotlib

matplotlib.use("Agg")

import magpylib as magpy  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

from magdrake.analysis.crlb import (  # noqa: E402
    crlb_from_fisher,
    magnet_crlb,
    magnet_crlb_map,
    plot_crlb_map,
    sensor_pose_crlb,
)
from magdrake.models.tracking import (  # noqa: E402
    MagnetOnRobotModel,
    SensorArray,
    SensorOnRobotModel,
    grid_positions,
    quaternion_angle,
    retract_direction,
    retract_quaternion,
    solve_magnet_pose,
    solve_sensor_pose,
)

MAG, SIGMA = 0.1, 1e-7
S16 = grid_positions(4, 4, 0.1)
P_TRUE = np.array([0.0, 0.0, 0.1])
M_TRUE = np.array([0.2, 0.3, 0.9]) / np.linalg.norm([0.2, 0.3, 0.9])
COILS = np.array([[-0.15, -0.1, 0.0], [0.15, -0.1, 0.0], [-0.15, 0.1, 0.0], [0.15, 0.1, 0.0],
                  [0.0, -0.18, 0.02], [0.0, 0.18, 0.02], [-0.2, 0.0, 0.03], [0.2, 0.0, 0.03]])
COIL_M = 0.5 * Rotation.random(8, random_state=2).apply([0.0, 0.0, 1.0])
PS_TRUE = np.array([0.02, -0.01, 0.12])
Q_TRUE = np.array([0.8, 0.1, -0.4, 0.3]) / np.linalg.norm([0.8, 0.1, -0.4, 0.3])


def rodrigues(axis, angle, v):
    axis = axis / np.linalg.norm(axis)
    return (v * np.cos(angle) + np.cross(axis, v) * np.sin(angle)
            + axis * (axis @ v) * (1 - np.cos(angle)))


def magpy_fisher_magnet(p, m, S, R, sigma):
    """F from central differences of magpylib's field; own orthonormal tangent basis."""
    def h(pp, mm):
        return np.einsum("nij,nj->ni", R, magpy.misc.Dipole(moment=MAG * mm, position=pp).getB(S)).ravel()
    a = np.cross(m, [1.0, 0.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(m, a)
    eps, cols = 1e-6, []
    for e in np.eye(3):
        cols.append((h(p + eps * e, m) - h(p - eps * e, m)) / (2 * eps))
    for ax in (a, b):  # rotating m about ax by +-eps moves it along the tangent ax x m
        cols.append((h(p, rodrigues(ax, eps, m)) - h(p, rodrigues(ax, -eps, m))) / (2 * eps))
    J = np.column_stack(cols)
    return J.T @ J / sigma**2


def test_magnet_fisher_matches_magpylib_finite_differences():
    R = Rotation.random(16, random_state=4).as_matrix()
    S = S16 + np.random.default_rng(0).normal(scale=0.01, size=(16, 3))
    res = magnet_crlb(P_TRUE, M_TRUE, MAG, S, SIGMA, sensor_orientations=R)
    ref = crlb_from_fisher(magpy_fisher_magnet(P_TRUE, M_TRUE, S, R, SIGMA))
    assert res.position_rms == pytest.approx(ref.position_rms, rel=1e-5)
    assert res.orientation_rms_deg == pytest.approx(ref.orientation_rms_deg, rel=1e-5)
    np.testing.assert_allclose(res.position_std, ref.position_std, rtol=1e-5)
    # bound scales linearly with the noise
    assert magnet_crlb(P_TRUE, M_TRUE, MAG, S, 2 * SIGMA, sensor_orientations=R).position_rms == \
        pytest.approx(2 * res.position_rms, rel=1e-12)


def test_sensor_pose_fisher_matches_magpylib_finite_differences():
    srcs = [magpy.misc.Dipole(moment=m, position=c) for c, m in zip(COILS, COIL_M)]
    R0 = Rotation.from_quat([Q_TRUE[1], Q_TRUE[2], Q_TRUE[3], Q_TRUE[0]])

    def h(p, rot):
        return (magpy.getB(srcs, p) @ rot.as_matrix()).ravel()

    eps, cols = 1e-6, []
    for e in np.eye(3):
        cols.append((h(PS_TRUE + eps * e, R0) - h(PS_TRUE - eps * e, R0)) / (2 * eps))
    for e in np.eye(3):  # body-frame rotation vector: R0 * Exp(theta)
        cols.append((h(PS_TRUE, R0 * Rotation.from_rotvec(eps * e))
                     - h(PS_TRUE, R0 * Rotation.from_rotvec(-eps * e))) / (2 * eps))
    J = np.column_stack(cols)
    ref = crlb_from_fisher(J.T @ J / SIGMA**2)
    res = sensor_pose_crlb(PS_TRUE, Q_TRUE, COILS, COIL_M, SIGMA)
    assert res.position_rms == pytest.approx(ref.position_rms, rel=1e-5)
    assert res.orientation_rms_deg == pytest.approx(ref.orientation_rms_deg, rel=1e-5)


def test_vectorised_grid_and_unobservable_cases():
    P = np.array([[0.0, 0.0, 0.08], [0.05, 0.02, 0.1], [-0.04, 0.03, 0.15]])
    batch = magnet_crlb(P, M_TRUE, MAG, S16, SIGMA)
    for k in range(3):
        single = magnet_crlb(P[k], M_TRUE, MAG, S16, SIGMA)
        assert batch.position_rms[k] == pytest.approx(single.position_rms, rel=1e-12)
    assert batch.position_rms[2] > batch.position_rms[0]  # farther from the array: worse
    one = magnet_crlb(P_TRUE, M_TRUE, MAG, S16[:1], SIGMA)  # 3 rows < 5 parameters
    assert np.isinf(one.position_rms) and np.isinf(one.orientation_rms_deg)
    mask = np.zeros(16, bool)
    mask[[0, 5]] = True  # 6 rows for 5 parameters: observable but poor
    two = magnet_crlb(P_TRUE, M_TRUE, MAG, S16, SIGMA, mask=mask)
    assert np.isfinite(two.position_rms) and two.position_rms > magnet_crlb(P_TRUE, M_TRUE, MAG, S16, SIGMA).position_rms


def test_crlb_map_and_plot():
    u = np.linspace(-0.1, 0.1, 9)
    cmap = magnet_crlb_map(u, u, 0.1, [0.0, 0.0, 1.0], MAG, S16, SIGMA)
    assert cmap.position_rms.shape == (9, 9) and np.all(np.isfinite(cmap.position_rms))
    ref = magnet_crlb([u[2], u[7], 0.1], [0.0, 0.0, 1.0], MAG, S16, SIGMA).position_rms
    assert cmap.position_rms[7, 2] == pytest.approx(ref, rel=1e-12)
    ax = plot_crlb_map(cmap, "position")
    assert ax.get_xlabel() == "x (mm)" and ax.get_ylabel() == "y (mm)"
    assert "mm" in ax.figure.axes[-1].get_ylabel()
    ax2 = plot_crlb_map(magnet_crlb_map(u, u, 0.0, [1.0, 0.0, 0.0], MAG, S16 + [0, 0, -0.1],
                                        SIGMA, plane="xz"), "orientation")
    assert ax2.get_ylabel() == "z (mm)" and "deg" in ax2.figure.axes[-1].get_ylabel()
    with pytest.raises(ValueError, match="quantity"):
        plot_crlb_map(cmap, "speed")
    import matplotlib.pyplot as plt
    plt.close("all")


def test_lm_monte_carlo_efficiency_magnet():
    """4x4 grid, 0.1 m spacing, magnet 0.1 m above, 0.1 A m^2, 1e-7 T: the single-shot LM
    position RMS must be close to the CRLB (within 1.3x; below 0.8x would mean a wrong bound)."""
    bound = magnet_crlb(P_TRUE, M_TRUE, MAG, S16, SIGMA)
    B = magpy.misc.Dipole(moment=MAG * M_TRUE, position=P_TRUE).getB(S16)
    arr = SensorArray(S16, noise_std=SIGMA, seed=2024)
    model = MagnetOnRobotModel(S16, MAG)
    rng = np.random.default_rng(7)
    n = 400
    perr, aerr, covs = np.empty((n, 3)), np.empty(n), np.empty((n, 3, 3))
    for k in range(n):
        z, valid = arr.read(B)
        start = P_TRUE + rng.uniform(-0.003, 0.003, 3)
        res = solve_magnet_pose(model, z, start, retract_direction(M_TRUE, rng.uniform(-0.05, 0.05, 2)),
                                noise_std=SIGMA, mask=valid)
        assert res.converged
        perr[k] = res.position - P_TRUE
        aerr[k] = np.arccos(np.clip(res.orientation @ M_TRUE, -1, 1))
        covs[k] = res.position_covariance
    pos_ratio = np.sqrt(np.mean(np.sum(perr**2, axis=1))) / bound.position_rms
    ang_ratio = np.degrees(np.sqrt(np.mean(aerr**2))) / bound.orientation_rms_deg
    assert 0.8 < pos_ratio < 1.3, pos_ratio
    assert 0.8 < ang_ratio < 1.3, ang_ratio
    # LM's reported covariance (J^T W J)^-1 agrees with its empirical scatter
    assert 0.8 < np.trace(np.cov(perr.T)) / np.trace(covs.mean(axis=0)) < 1.25


def test_lm_monte_carlo_efficiency_sensor_pose():
    bound = sensor_pose_crlb(PS_TRUE, Q_TRUE, COILS, COIL_M, SIGMA)
    model = SensorOnRobotModel(COILS, COIL_M)
    h = model.measure(PS_TRUE, Q_TRUE)
    rng = np.random.default_rng(11)
    n = 300
    perr, aerr = np.empty((n, 3)), np.empty(n)
    for k in range(n):
        z = h + SIGMA * rng.standard_normal(h.shape)
        res = solve_sensor_pose(model, z, PS_TRUE + rng.uniform(-0.003, 0.003, 3),
                                retract_quaternion(Q_TRUE, rng.uniform(-0.05, 0.05, 3)), noise_std=SIGMA)
        perr[k] = res.position - PS_TRUE
        aerr[k] = quaternion_angle(res.orientation, Q_TRUE)
    pos_ratio = np.sqrt(np.mean(np.sum(perr**2, axis=1))) / bound.position_rms
    ang_ratio = np.degrees(np.sqrt(np.mean(aerr**2))) / bound.orientation_rms_deg
    assert 0.8 < pos_ratio < 1.3, pos_ratio
    assert 0.8 < ang_ratio < 1.3, ang_ratio

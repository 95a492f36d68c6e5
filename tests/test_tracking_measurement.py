"""Measurement models (eqs. 35-40), sensor arrays and background subtraction.

References: magpylib's Dipole (independent field code), scipy's Rotation (independent
quaternion convention), central finite differences (Jacobians).
"""
import magpylib as magpy
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from magdrake.models.dipole import dipole_field, dipole_field_gradient
from magdrake.models.tracking import (
    MagnetOnRobotModel,
    SensorArray,
    SensorOnRobotModel,
    grid_positions,
    magnet_measurement,
    magnet_measurement_jacobian,
    magnet_measurement_jacobian_tangent,
    quaternion_rate_matrix,
    quaternion_to_rotation,
    retract_direction,
    retract_quaternion,
    ring_orientations,
    ring_positions,
    rotation_to_quaternion,
    sensor_measurement,
    sensor_measurement_jacobian,
    sensor_measurement_jacobian_tangent,
    subtract_background,
    tangent_basis,
    valid_rows,
    world_to_sensor_rotation,
)

RNG = np.random.default_rng(20240611)


def random_rotations(n, seed):
    return Rotation.random(n, random_state=seed).as_matrix()


def unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


@pytest.fixture
def magnet_setup():
    S = grid_positions(4, 4, 0.1) + RNG.normal(scale=0.01, size=(16, 3))
    R = random_rotations(16, 3)  # world -> sensor
    p = np.array([0.013, -0.021, 0.094])
    m_hat = unit([0.3, -0.5, 0.8])
    return S, R, p, m_hat, 0.1


@pytest.fixture
def coil_setup():
    C = np.array([[-0.15, -0.1, 0.0], [0.15, -0.1, 0.0], [-0.15, 0.1, 0.0], [0.15, 0.1, 0.0],
                  [0.0, -0.18, 0.02], [0.0, 0.18, 0.02], [-0.2, 0.0, 0.03], [0.2, 0.0, 0.03]])
    Mc = 0.5 * np.array([unit(v) for v in RNG.normal(size=(8, 3))])
    p = np.array([0.02, -0.01, 0.12])
    q = unit([0.8, 0.1, -0.4, 0.3])
    return C, Mc, p, q


# -------------------------------------------------------------------------- field vs magpylib
def test_magnet_model_matches_magpylib(magnet_setup):
    S, R, p, m_hat, mag = magnet_setup
    h = magnet_measurement(p, m_hat, mag, S, R).reshape(-1, 3)
    B_world = magpy.misc.Dipole(moment=mag * m_hat, position=p).getB(S)
    ref = np.einsum("nij,nj->ni", R, B_world)
    np.testing.assert_allclose(h, ref, rtol=1e-8, atol=1e-18)  # magpylib: mu0 = 4 pi 1e-7 (CODATA differs by 5e-10)
    # physical field, not 3x: the on-axis field of a dipole at distance d is mu0 m / (2 pi d^3)
    d = 0.1
    on_axis = magnet_measurement([0, 0, 0], [0, 0, 1], mag, [[0, 0, d]])
    assert on_axis[2] == pytest.approx(4e-7 * np.pi * mag / (2 * np.pi * d**3), rel=1e-6)


def test_world_field_and_kernel_match_dipole_module(magnet_setup):
    S, R, p, m_hat, mag = magnet_setup
    model = MagnetOnRobotModel(S, mag)
    np.testing.assert_allclose(model.world_field(p, m_hat), dipole_field(mag * m_hat, p, S),
                               rtol=1e-12, atol=1e-20)
    _, Jp, _ = magnet_measurement_jacobian(p, m_hat, mag, S)
    G = dipole_field_gradient(mag * m_hat, p, S)  # dB/dx at the sensors
    np.testing.assert_allclose(Jp.reshape(-1, 3, 3), -G, rtol=1e-10, atol=1e-16)


def test_sensor_model_matches_magpylib_and_scipy_rotation(coil_setup):
    C, Mc, p, q = coil_setup
    h = sensor_measurement(p, q, C, Mc).reshape(-1, 3)
    R_body_to_world = Rotation.from_quat([q[1], q[2], q[3], q[0]]).as_matrix()  # scalar-last
    ref = np.array([R_body_to_world.T @ magpy.misc.Dipole(moment=m, position=c).getB(p)
                    for c, m in zip(C, Mc)])
    np.testing.assert_allclose(h, ref, rtol=1e-8, atol=1e-18)  # magpylib: mu0 = 4 pi 1e-7 (CODATA differs by 5e-10)
    # scale invariance in q (q is normalised internally)
    np.testing.assert_allclose(sensor_measurement(p, 3.0 * q, C, Mc).reshape(-1, 3), h, rtol=1e-13)


def test_eq38_corrected_diagonal():
    q = unit([0.7, 0.2, -0.5, 0.4])
    q0, q1, q2, q3 = q
    Rsw = world_to_sensor_rotation(q)
    ref = Rotation.from_quat([q1, q2, q3, q0]).as_matrix().T
    np.testing.assert_allclose(Rsw, ref, atol=1e-14)
    assert Rsw[0, 0] == pytest.approx(1 - 2 * q2**2 - 2 * q3**2)
    assert Rsw[1, 1] == pytest.approx(1 - 2 * q1**2 - 2 * q3**2)  # printed: 1-2q2^2-2q3^2
    assert Rsw[2, 2] == pytest.approx(1 - 2 * q1**2 - 2 * q2**2)  # printed: 1-2q2^2-2q3^2
    # off-diagonal entries as printed in eq. 38
    assert Rsw[0, 1] == pytest.approx(2 * q1 * q2 + 2 * q3 * q0)
    assert Rsw[1, 2] == pytest.approx(2 * q2 * q3 + 2 * q1 * q0)
    assert Rsw[2, 0] == pytest.approx(2 * q1 * q3 + 2 * q2 * q0)
    printed = Rsw.copy()
    printed[1, 1] = printed[2, 2] = 1 - 2 * q2**2 - 2 * q3**2
    assert np.abs(printed @ printed.T - np.eye(3)).max() > 1e-2  # the misprint is not a rotation


def test_rotation_quaternion_roundtrip_and_rate_matrix():
    for s in range(5):
        R = Rotation.random(random_state=s).as_matrix()
        q = rotation_to_quaternion(R)
        np.testing.assert_allclose(quaternion_to_rotation(q), R, atol=1e-12)
    q = unit([0.5, -0.1, 0.3, 0.8])
    C = quaternion_rate_matrix(q)
    np.testing.assert_allclose(C.T @ C, np.eye(3), atol=1e-14)
    np.testing.assert_allclose(C.T @ q, 0.0, atol=1e-14)
    # q_dot = 1/2 C_s omega matches the body-rate kinematics R_dot = R [omega]_x
    w, dt = np.array([0.3, -0.2, 0.5]), 1e-6
    Rdot_fd = (quaternion_to_rotation(q + 0.5 * dt * C @ w) - quaternion_to_rotation(q - 0.5 * dt * C @ w)) / (2 * dt)
    Wx = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    np.testing.assert_allclose(Rdot_fd, quaternion_to_rotation(q) @ Wx, atol=1e-7)


# -------------------------------------------------------------------------- Jacobians vs FD
def fd(f, x, eps):
    cols = []
    for e in np.eye(len(x)):
        cols.append((f(x + eps * e) - f(x - eps * e)) / (2 * eps))
    return np.column_stack(cols)


def test_magnet_jacobians_finite_differences(magnet_setup):
    S, R, p, m_hat, mag = magnet_setup
    h, Jp, Jm = magnet_measurement_jacobian(p, m_hat, mag, S, R)
    scale = np.abs(h).max()
    Jp_fd = fd(lambda x: magnet_measurement(x, m_hat, mag, S, R), p, 1e-6)
    Jm_fd = fd(lambda x: magnet_measurement(p, x, mag, S, R), m_hat, 1e-6)
    np.testing.assert_allclose(Jp, Jp_fd, atol=1e-7 * scale / 1e-2)
    np.testing.assert_allclose(Jm, Jm_fd, atol=1e-8 * scale)
    h2, J5, E = magnet_measurement_jacobian_tangent(p, m_hat, mag, S, R)
    np.testing.assert_allclose(E.T @ E, np.eye(2), atol=1e-14)
    np.testing.assert_allclose(E.T @ m_hat, 0.0, atol=1e-14)
    Jt_fd = fd(lambda d: magnet_measurement(p, retract_direction(m_hat, d, E), mag, S, R), np.zeros(2), 1e-6)
    np.testing.assert_allclose(J5[:, 3:], Jt_fd, atol=1e-8 * scale)
    np.testing.assert_allclose(J5[:, :3], Jp, rtol=1e-14)


def test_sensor_jacobians_finite_differences(coil_setup):
    C, Mc, p, q = coil_setup
    h, J = sensor_measurement_jacobian(p, q, C, Mc)
    scale = np.abs(h).max()
    Jp_fd = fd(lambda x: sensor_measurement(x, q, C, Mc), p, 1e-6)
    Jq_fd = fd(lambda x: sensor_measurement(p, x, C, Mc), q, 1e-6)
    np.testing.assert_allclose(J[:, :3], Jp_fd, atol=1e-7 * scale / 1e-2)
    np.testing.assert_allclose(J[:, 3:], Jq_fd, atol=1e-8 * scale)
    _, J6 = sensor_measurement_jacobian_tangent(p, q, C, Mc)
    Jth_fd = fd(lambda th: sensor_measurement(p, retract_quaternion(q, th), C, Mc), np.zeros(3), 1e-6)
    np.testing.assert_allclose(J6[:, 3:], Jth_fd, atol=1e-8 * scale)


def test_fast_internal_paths_equal_public_functions(magnet_setup, coil_setup):
    S, R, p, m_hat, mag = magnet_setup
    for Rs in (R, None):
        model = MagnetOnRobotModel(S, mag, Rs)
        for a, b in zip(model._eval(p, m_hat), model.jacobian(p, m_hat)):
            np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-22)
    C, Mc, p, q = coil_setup
    model = SensorOnRobotModel(C, Mc)
    h, J = model.jacobian(p, 2.0 * q)
    h2, Jp, Jq = model._eval(p, 2.0 * q)
    np.testing.assert_allclose(np.column_stack([Jp, Jq]), J, rtol=1e-13, atol=1e-22)
    _, J6 = model.jacobian_tangent(p, q)
    np.testing.assert_allclose(model._eval(p, q, tangent=True)[2], J6[:, 3:], rtol=1e-13, atol=1e-22)


def test_batched_poses_equal_loop(magnet_setup, coil_setup):
    S, R, _, _, mag = magnet_setup
    P = np.array([[0.0, 0.0, 0.1], [0.05, -0.02, 0.12], [-0.03, 0.04, 0.08]])
    D = np.array([unit(v) for v in [[0, 0, 1], [1, 1, 0], [0.2, -0.3, 0.9]]])
    hb, Jb, Eb = magnet_measurement_jacobian_tangent(P, D, mag, S, R)
    for k in range(3):
        h, J, E = magnet_measurement_jacobian_tangent(P[k], D[k], mag, S, R)
        np.testing.assert_allclose(hb[k], h, rtol=1e-14)
        np.testing.assert_allclose(Jb[k], J, rtol=1e-14)
    C, Mc, _, q = coil_setup
    hb, Jb = sensor_measurement_jacobian(P + [0, 0, 0.05], q, C, Mc)  # one broadcast quaternion
    for k in range(3):
        h, J = sensor_measurement_jacobian(P[k] + [0, 0, 0.05], q, C, Mc)
        np.testing.assert_allclose(Jb[k], J, rtol=1e-14)


def test_argument_errors(magnet_setup):
    S, R, p, m_hat, mag = magnet_setup
    with pytest.raises(ValueError, match="sensor_positions"):
        magnet_measurement(p, m_hat, mag, S[:, :2])
    with pytest.raises(ValueError, match="moment_magnitude"):
        magnet_measurement(p, m_hat, -1.0, S)
    with pytest.raises(ValueError, match="singular"):
        magnet_measurement(S[3], m_hat, mag, S)
    with pytest.raises(ValueError, match="sensor_orientations"):
        magnet_measurement(p, m_hat, mag, S, 2 * R)
    with pytest.raises(ValueError, match="quaternion"):
        sensor_measurement(p, np.zeros(4), S[:2], S[:2])
    with pytest.raises(ValueError, match="mask"):
        valid_rows(np.zeros((16, 3)), np.ones(5, bool))


def test_tangent_basis_is_orthonormal_for_axes():
    for m in [[1, 0, 0], [0, 1, 0], [0, 0, 1], [0, 0, -1], [1, 1, 1]]:
        E = tangent_basis(unit(m))
        B = np.column_stack([E, unit(m)])
        np.testing.assert_allclose(B.T @ B, np.eye(3), atol=1e-14)


# -------------------------------------------------------------------------- background
def test_background_subtraction(magnet_setup):
    S, R, p, m_hat, mag = magnet_setup
    actuator = magpy.misc.Dipole(moment=(50.0, 20.0, -30.0), position=(0.3, 0.4, 0.5))
    earth = np.array([2e-5, 0.0, -4.5e-5])
    B_total = magpy.misc.Dipole(moment=mag * m_hat, position=p).getB(S) + actuator.getB(S) + earth
    z = np.einsum("nij,nj->ni", R, B_total)
    z[2] = np.nan
    expected = magnet_measurement(p, m_hat, mag, S, R).reshape(-1, 3)
    out = subtract_background(z, [actuator.getB, np.tile(earth, (16, 1))], sensor_positions=S,
                              sensor_orientations=R, frame="world")
    np.testing.assert_allclose(np.delete(out, 2, 0), np.delete(expected, 2, 0), rtol=1e-9, atol=1e-15)
    assert np.all(np.isnan(out[2]))
    # sensor-frame array and a flat (3n,) input
    bg_sensor = np.einsum("nij,nj->ni", R, actuator.getB(S) + earth)
    out2 = subtract_background(z.reshape(-1), bg_sensor, sensor_orientations=R)
    np.testing.assert_allclose(out2.reshape(-1, 3)[3:], expected[3:], rtol=1e-9, atol=1e-15)
    with pytest.raises(ValueError, match="sensor_positions"):
        subtract_background(z, actuator.getB)


# -------------------------------------------------------------------------- sensor arrays
def test_layouts():
    P = grid_positions(4, 3, (0.1, 0.05), height=-0.02, center=(0.1, 0.2))
    assert P.shape == (12, 3)
    np.testing.assert_allclose(P.mean(axis=0), [0.1, 0.2, -0.02], atol=1e-15)
    assert np.unique(np.round(P[:, 0], 12)).size == 4 and np.allclose(np.diff(np.unique(P[:, 0])), 0.1)
    assert np.allclose(np.diff(np.unique(P[:, 1])), 0.05)
    Q = ring_positions(6, 0.07, height=0.01, center=(0.0, 0.1))
    np.testing.assert_allclose(np.hypot(Q[:, 0], Q[:, 1] - 0.1), 0.07)
    R = ring_orientations(6)
    radial = (Q[:, :2] - [0.0, 0.1]) / 0.07
    np.testing.assert_allclose(R[:, 0, :2], radial, atol=1e-14)  # sensor x axis points outward
    np.testing.assert_allclose(np.linalg.det(R), 1.0)
    arr = SensorArray.ring(6, 0.07, radial_axes=True)
    field = np.tile([1e-5, 0.0, 0.0], (6, 1))
    z = arr.to_sensor_frame(field)
    np.testing.assert_allclose(z[:, 0], 1e-5 * radial[:, 0], atol=1e-20)


def test_sensor_array_noise_bias_and_seed():
    S = grid_positions(4, 4, 0.1)
    R = random_rotations(16, 7)
    std = np.linspace(1e-7, 4e-7, 16)
    field = RNG.normal(scale=1e-5, size=(16, 3))
    kw = dict(positions=S, orientations=R, noise_std=std, bias=2e-7, seed=11)
    a, b = SensorArray(**kw), SensorArray(**kw)
    za, va = a.read(field)
    zb, _ = b.read(field)
    np.testing.assert_array_equal(za, zb)  # reproducible
    assert va.all()
    ideal = np.einsum("nij,nj->ni", R, field) + 2e-7
    samples = np.array([a.read(field)[0] - ideal for _ in range(3000)])  # (3000, 16, 3)
    np.testing.assert_allclose(samples.std(axis=(0, 2)) / std, 1.0, atol=0.05)
    assert np.abs(samples.mean(axis=0)).max() < 5 * 4e-7 / np.sqrt(3000)
    np.testing.assert_allclose(a.measurement_std(), np.repeat(std, 3))
    assert a.dt == pytest.approx(1e-3)


def test_sensor_array_saturation_dead_and_nan():
    S = grid_positions(2, 2, 0.1)
    arr = SensorArray(S, noise_std=0.0, saturation=1e-4, dead_sensors=[1])
    field = np.array([[5e-5, 0, 0], [1e-6, 0, 0], [0, -3e-4, 0], [np.nan, 0, 0]])
    z, valid = arr.read(field)
    assert valid.tolist() == [True, False, False, False]
    assert np.all(np.isnan(z[1]))           # dead sensor outputs NaN
    assert z[2, 1] == pytest.approx(-1e-4)  # clipped to the range and flagged
    assert np.isnan(z[3, 0])
    assert z[0, 0] == pytest.approx(5e-5)
    with pytest.raises(ValueError, match="dead_sensors"):
        SensorArray(S, dead_sensors=[4])
    with pytest.raises(ValueError, match="noise_std"):
        SensorArray(S, noise_std=np.ones(3))
    with pytest.raises(ValueError, match="field_world"):
        arr.read(np.zeros((3, 3)))

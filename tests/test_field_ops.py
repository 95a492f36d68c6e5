"""g-vector bookkeeping (eq. 7), M_G (eq. 13), S (eq. 15), wrench matrix (eq. 17) and the
magnetic wrench, checked against finite differences of the dipole energy U = -m.B."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from magdrake.models.dipole import dipole_field, dipole_field_gradient
from magdrake.models.field_ops import (
    field_gradient_vector,
    force_matrix,
    g5_to_gradient,
    gradient_to_g5,
    magnetic_wrench,
    torque_matrix,
    wrench_matrix,
)

RNG = np.random.default_rng(7)


def rotation(axis_angle):
    """Rodrigues rotation matrix for a rotation vector (independent of the code under test)."""
    v = np.asarray(axis_angle, dtype=float)
    th = np.linalg.norm(v)
    if th == 0:
        return np.eye(3)
    k = v / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K


def test_g5_layout_and_roundtrip():
    G = np.array([[1.0, 2.0, 3.0], [2.0, 4.0, 5.0], [3.0, 5.0, -5.0]])
    np.testing.assert_array_equal(gradient_to_g5(G), [1.0, 2.0, 3.0, 4.0, 5.0])
    np.testing.assert_array_equal(g5_to_gradient([1.0, 2.0, 3.0, 4.0, 5.0]), G)
    # batched, from physical (symmetric traceless) dipole gradients
    Gs = dipole_field_gradient([0.1, -0.5, 0.3], [0, 0, 0], RNG.normal(size=(20, 3)) + 0.5)
    g = gradient_to_g5(Gs)
    assert g.shape == (20, 5)
    np.testing.assert_allclose(g5_to_gradient(g), Gs, rtol=0, atol=1e-14 * np.abs(Gs).max())
    assert g5_to_gradient(np.zeros((2, 4, 5))).shape == (2, 4, 3, 3)


def test_force_matrix_equals_eq13_layout_and_gradient_contraction():
    m = np.array([0.3, -0.7, 1.1])
    expected = np.array(
        [[0.3, -0.7, 1.1, 0, 0], [0, 0.3, 0, -0.7, 1.1], [-1.1, 0, 0.3, -1.1, -0.7]]
    )
    np.testing.assert_array_equal(force_matrix(m), expected)
    for _ in range(10):
        g = RNG.normal(size=5)
        G = g5_to_gradient(g)
        np.testing.assert_allclose(force_matrix(m) @ g, G.T @ m, rtol=1e-14, atol=1e-15)


def test_torque_matrix_is_cross_product():
    m = RNG.normal(size=3)
    b = RNG.normal(size=3)
    S = torque_matrix(m)
    np.testing.assert_allclose(S @ b, np.cross(m, b), rtol=1e-15, atol=1e-16)
    np.testing.assert_array_equal(S, -S.T)


def test_batched_matrices_shapes_and_values():
    ms = RNG.normal(size=(4, 3))
    MG = force_matrix(ms)
    S = torque_matrix(ms)
    W = wrench_matrix(ms)
    assert MG.shape == (4, 3, 5) and S.shape == (4, 3, 3) and W.shape == (4, 6, 8)
    for k in range(4):
        np.testing.assert_array_equal(MG[k], force_matrix(ms[k]))
        np.testing.assert_array_equal(S[k], torque_matrix(ms[k]))
        np.testing.assert_array_equal(W[k, :3, :3], S[k])
        np.testing.assert_array_equal(W[k, 3:, 3:], MG[k])
        assert not W[k, :3, 3:].any() and not W[k, 3:, :3].any()


def test_wrench_matrix_reproduces_magnetic_wrench():
    src_m, src_p = np.array([0.0, 0.0, 50.0]), np.array([0.0, 0.0, -0.3])
    pts = RNG.normal(scale=0.05, size=(6, 3))
    ms = RNG.normal(scale=0.05, size=(6, 3))
    b = dipole_field(src_m, src_p, pts)
    G = dipole_field_gradient(src_m, src_p, pts)
    tau, f = magnetic_wrench(ms, b, G)
    bg = field_gradient_vector(b, G)
    assert bg.shape == (6, 8)
    wf = np.einsum("kij,kj->ki", wrench_matrix(ms), bg)
    scale = np.abs(wf).max()
    np.testing.assert_allclose(wf[:, :3], tau, rtol=0, atol=1e-13 * scale)
    np.testing.assert_allclose(wf[:, 3:], f, rtol=0, atol=1e-13 * scale)


def energy(m, src_m, src_p, x):
    return -float(np.dot(m, dipole_field(src_m, src_p, x)[0]))


@pytest.mark.parametrize("seed", range(5))
def test_wrench_matches_energy_finite_differences(seed):
    rng = np.random.default_rng(seed)
    src_m = rng.normal(size=3) * 30
    src_p = np.zeros(3)
    x = rng.normal(size=3)
    x = 0.2 * x / np.linalg.norm(x)
    m = rng.normal(size=3) * 0.1
    b = dipole_field(src_m, src_p, x)[0]
    G = dipole_field_gradient(src_m, src_p, x)[0]
    tau, f = magnetic_wrench(m, b, G)
    # force = -grad U (U = -m.B at fixed m)
    h = 1e-6
    f_fd = np.array([-(energy(m, src_m, src_p, x + h * e) - energy(m, src_m, src_p, x - h * e)) / (2 * h) for e in np.eye(3)])
    np.testing.assert_allclose(f, f_fd, rtol=0, atol=1e-6 * np.linalg.norm(f))
    # torque about axis e = -dU/dtheta for m rotated by theta about e
    th = 1e-6
    tau_fd = np.array(
        [
            -(energy(rotation(th * e) @ m, src_m, src_p, x) - energy(rotation(-th * e) @ m, src_m, src_p, x)) / (2 * th)
            for e in np.eye(3)
        ]
    )
    np.testing.assert_allclose(tau, tau_fd, rtol=0, atol=1e-6 * np.linalg.norm(tau))


def test_force_convention_with_non_symmetric_gradient():
    # For a field with curl (B(x) = b0 + A x, A not symmetric) the force on a dipole is
    # f = grad(m.B): f_j = sum_i m_i A_ij = (A^T m)_j, not A m. Checked by differentiating U.
    A = RNG.normal(size=(3, 3))
    b0 = RNG.normal(size=3)
    m = RNG.normal(size=3)
    x0 = RNG.normal(size=3)

    def U(x):
        return -m @ (b0 + A @ x)

    h = 1e-5
    f_fd = np.array([-(U(x0 + h * e) - U(x0 - h * e)) / (2 * h) for e in np.eye(3)])
    _, f = magnetic_wrench(m, b0 + A @ x0, A)
    np.testing.assert_allclose(f, f_fd, rtol=1e-9)
    assert not np.allclose(f, A @ m)  # the other contraction would be wrong here


vec = st.tuples(*[st.floats(-10, 10, allow_nan=False)] * 3)


@settings(max_examples=50, deadline=None)
@given(m=vec, b=vec, g=st.tuples(*[st.floats(-10, 10, allow_nan=False)] * 5))
def test_property_blockdiag_wrench_equals_physics(m, b, g):
    m, b, g = np.array(m), np.array(b), np.array(g)
    tau, f = magnetic_wrench(m, b, g5_to_gradient(g))
    w = wrench_matrix(m) @ np.concatenate([b, g])
    scale = 1.0 + np.abs(m).max() * (np.abs(b).max() + np.abs(g).max())
    assert np.allclose(w, np.concatenate([tau, f]), rtol=0, atol=1e-12 * scale)


def test_shape_errors():
    with pytest.raises(ValueError, match="G must have shape"):
        gradient_to_g5(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="g must have shape"):
        g5_to_gradient(np.zeros(4))
    with pytest.raises(ValueError, match="moment must have shape"):
        force_matrix(np.zeros(2))
    with pytest.raises(ValueError, match="gradient must have shape"):
        magnetic_wrench(np.zeros(3), np.zeros(3), np.zeros(3))

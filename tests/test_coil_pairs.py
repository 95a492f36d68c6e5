"""Helmholtz and Maxwell pairs: textbook centre constants (derived here from the on-axis closed
form), 4th-order uniformity and its measured region, ideal constant-based pairs, 3-axis system."""
import numpy as np
import pytest

from magdrake.models.coil_pairs import (
    HELMHOLTZ_COEFFICIENT,
    MAXWELL_COEFFICIENT,
    HelmholtzMaxwellSystem,
    HelmholtzPair,
    MaxwellPair,
)
from magdrake.models.constants import MU0

RNG = np.random.default_rng(2024)
R = 0.2
N = 50
C0 = np.array([0.01, 0.02, -0.03])
AX = np.array([1.0, -2.0, 2.0]) / 3.0


def on_axis_loop(z, z0):
    """On-axis field per ampere-turn of one loop at axial position z0 (closed form)."""
    return MU0 * R**2 / (2 * (R**2 + (z - z0) ** 2) ** 1.5)


def d_on_axis_loop(z, z0):
    """Its z-derivative, differentiated by hand: -3 mu0 R^2 (z - z0) / (2 (R^2 + (z-z0)^2)^(5/2))."""
    return -3 * MU0 * R**2 * (z - z0) / (2 * (R**2 + (z - z0) ** 2) ** 2.5)


def sphere_points(radius, n=4000):
    d = RNG.normal(size=(n, 3))
    return C0 + radius * d / np.linalg.norm(d, axis=1)[:, None]


def test_helmholtz_centre_constant_and_axis_profile():
    h = HelmholtzPair(C0, AX, radius=R, turns=N)
    assert h.separation == pytest.approx(R)
    b0 = N * (on_axis_loop(0.0, R / 2) + on_axis_loop(0.0, -R / 2))
    # textbook (4/5)^(3/2) = 0.71554..., paper eq. 10 rounds it to 0.72
    assert b0 * R / (MU0 * N) == pytest.approx(0.8**1.5, rel=1e-14)
    assert HELMHOLTZ_COEFFICIENT == pytest.approx(0.7155417527999327, rel=1e-15)
    assert abs(HELMHOLTZ_COEFFICIENT - 0.72) < 0.005
    B = h.field_per_ampere(C0)[0]
    np.testing.assert_allclose(B, b0 * AX, rtol=1e-14, atol=1e-14 * b0)
    assert h.center_field_constant == pytest.approx(b0, rel=1e-14)
    z = R * np.linspace(-1, 1, 21)
    Bz = h.field_per_ampere(C0 + np.outer(z, AX)) @ AX
    np.testing.assert_allclose(Bz, N * (on_axis_loop(z, R / 2) + on_axis_loop(z, -R / 2)), rtol=1e-13)
    np.testing.assert_allclose(h.field(C0, 2.5), 2.5 * h.field_per_ampere(C0), rtol=1e-15)


def test_helmholtz_fourth_order_flatness_and_uniform_region():
    h = HelmholtzPair(C0, AX, radius=R, turns=N)
    B0 = h.field_per_ampere(C0)[0]
    # on axis: B(z)/B0 = 1 - (144/125)(z/R)^4 + O(z^6)
    z = 0.01 * R
    Bz = h.field_per_ampere(C0 + z * AX)[0] @ AX
    assert (Bz / np.linalg.norm(B0) - 1) / (z / R) ** 4 == pytest.approx(-144 / 125, rel=2e-4)

    def max_dev(r):
        B = h.field_per_ampere(sphere_points(r))
        return (np.linalg.norm(B - B0, axis=1) / np.linalg.norm(B0)).max()

    # 4th-order growth of the worst deviation on a sphere, ~1.15 (r/R)^4
    assert max_dev(0.1 * R) / max_dev(0.05 * R) == pytest.approx(16, rel=0.03)
    # measured region of 1e-3 uniformity: radius 0.17 R (0.18 R already exceeds it)
    assert max_dev(0.17 * R) < 1e-3 < max_dev(0.18 * R)
    G = h.gradient_per_ampere(C0)[0]
    assert np.abs(G).max() < 1e-12 * np.linalg.norm(B0) / R


def test_maxwell_centre_gradient_constant_and_axis_profile():
    m = MaxwellPair(C0, AX, radius=R, turns=N)
    d = np.sqrt(3) / 2 * R
    assert m.separation == pytest.approx(2 * d)
    # +I in the loop at +d, -I at -d (opposite senses)
    g0_closed = N * (d_on_axis_loop(0.0, d) - d_on_axis_loop(0.0, -d))
    assert g0_closed == pytest.approx(3 * MU0 * N * R**2 * d / (R**2 + d**2) ** 2.5, rel=1e-14)
    # independent numerical check of the derivative of the on-axis closed form
    hz = 1e-6 * R
    g0_fd = N * ((on_axis_loop(hz, d) - on_axis_loop(hz, -d)) - (on_axis_loop(-hz, d) - on_axis_loop(-hz, -d))) / (2 * hz)
    assert g0_fd == pytest.approx(g0_closed, rel=1e-8)
    coeff = g0_closed * R**2 / (MU0 * N)
    assert coeff == pytest.approx(0.6413, abs=1e-4)  # paper eq. 11 rounds to 0.64
    assert MAXWELL_COEFFICIENT == pytest.approx(coeff, rel=1e-14)
    G = m.gradient_per_ampere(C0)[0]
    G_ref = g0_closed * (1.5 * np.outer(AX, AX) - 0.5 * np.eye(3))
    np.testing.assert_allclose(G, G_ref, rtol=0, atol=1e-13 * g0_closed)
    assert m.center_gradient_constant == pytest.approx(g0_closed, rel=1e-14)
    assert np.linalg.norm(m.field_per_ampere(C0)) < 1e-15 * g0_closed * R
    z = R * np.linspace(-1, 1, 21)
    Bz = m.field_per_ampere(C0 + np.outer(z, AX)) @ AX
    np.testing.assert_allclose(Bz, N * (on_axis_loop(z, d) - on_axis_loop(z, -d)), rtol=1e-12, atol=1e-15 * g0_closed * R)


def test_maxwell_gradient_uniformity_region():
    m = MaxwellPair(C0, AX, radius=R, turns=N)
    G0 = m.gradient_per_ampere(C0)[0]

    def max_dev(r):
        G = m.gradient_per_ampere(sphere_points(r))
        return (np.linalg.norm(G - G0, axis=(1, 2)) / np.linalg.norm(G0)).max()

    # the sqrt(3) R spacing cancels the 3rd-order term of B_z(z): gradient error grows as r^4
    assert max_dev(0.1 * R) / max_dev(0.05 * R) == pytest.approx(16, rel=0.03)
    # measured: ~2.56 (r/R)^4, i.e. 1e-3 within 0.14 R and 1e-2 within 0.25 R
    assert max_dev(0.14 * R) < 1e-3 < max_dev(0.15 * R)
    assert max_dev(0.25 * R) < 1e-2


def fd_jacobian(fn, pts, h):
    return np.stack([(fn(pts + h * e) - fn(pts - h * e)) / (2 * h) for e in np.eye(3)], axis=-1)


def test_ideal_pairs_from_constants():
    kb, kg = 8.9e-4, 1.8e-2
    h = HelmholtzPair.from_field_constant(C0, AX, kb)
    m = MaxwellPair.from_gradient_constant(C0, AX, kg)
    assert h.ideal and m.ideal and h.separation is None
    pts = C0 + RNG.normal(scale=0.3, size=(50, 3))
    np.testing.assert_allclose(h.field(pts, 2.0), np.tile(2.0 * kb * AX, (50, 1)), rtol=1e-15)
    assert not h.gradient(pts, 2.0).any()
    # ideal Maxwell field in the pair frame: k_g (-x/2, -y/2, z)
    r = pts - C0
    z = r @ AX
    xp = r - np.outer(z, AX)
    np.testing.assert_allclose(m.field_per_ampere(pts), kg * (np.outer(z, AX) - 0.5 * xp), rtol=1e-13, atol=1e-18)
    # divergence- and curl-free, gradient consistent with the field (finite differences)
    J = fd_jacobian(m.field_per_ampere, pts, 1e-4)
    G = m.gradient_per_ampere(pts)
    np.testing.assert_allclose(G, J, rtol=0, atol=1e-9 * kg)
    assert np.abs(np.trace(J, axis1=1, axis2=2)).max() < 1e-9 * kg
    assert np.abs(J - J.transpose(0, 2, 1)).max() < 1e-9 * kg
    assert m.center_gradient_constant == kg and h.center_field_constant == kb


def test_constant_constructors_with_geometry_reproduce_constants():
    h = HelmholtzPair.from_field_constant(C0, AX, 8.9e-4, radius=0.375)
    m = MaxwellPair.from_gradient_constant(C0, AX, 1.89e-3, radius=0.56)
    assert not h.ideal and not m.ideal
    assert h.field_per_ampere(C0)[0] @ AX == pytest.approx(8.9e-4, rel=1e-13)
    assert m.gradient_per_ampere(C0)[0] @ AX @ AX == pytest.approx(1.89e-3, rel=1e-13)
    # exact and ideal Maxwell agree near the centre to 4th order
    ideal = MaxwellPair.from_gradient_constant(C0, AX, 1.89e-3)
    p = sphere_points(0.05 * 0.56, 200)
    dG = np.linalg.norm(m.gradient_per_ampere(p) - ideal.gradient_per_ampere(p), axis=(1, 2)).max()
    assert dG < 3 * 0.05**4 * np.linalg.norm(ideal.gradient_per_ampere(C0)[0])


def test_helmholtz_maxwell_system_table3():
    exact = HelmholtzMaxwellSystem.paper_table3(center=C0)
    ideal = HelmholtzMaxwellSystem.paper_table3(center=C0, exact=False)
    A_exact = exact.actuation_matrix(C0)
    A_ideal = ideal.actuation_matrix(C0)
    assert A_exact.shape == (8, 6)
    np.testing.assert_allclose(A_exact, A_ideal, rtol=0, atol=1e-12 * np.abs(A_ideal).max())
    gauss = 1e-4
    np.testing.assert_allclose(np.diag(A_ideal[:3, :3]), np.array([8.90, 8.80, 8.55]) * gauss, rtol=1e-15)
    # Maxwell-x column: G = k (1.5 e_x e_x^T - I/2) -> g = [k, 0, 0, -k/2, 0]
    np.testing.assert_allclose(A_ideal[3:, 3], [18.9 * gauss, 0, 0, -9.45 * gauss, 0], rtol=1e-15)
    # superposition at an off-centre point
    p = C0 + np.array([0.02, -0.01, 0.015])
    currents = np.array([1.0, -2.0, 0.5, 3.0, 1.0, -0.7])
    bg = exact.actuation_matrix(p) @ currents
    B = exact.field(p, currents)[0]
    G = exact.gradient(p, currents)[0]
    np.testing.assert_allclose(bg[:3], B, rtol=1e-13)
    np.testing.assert_allclose(bg[3:], [G[0, 0], G[0, 1], G[0, 2], G[1, 1], G[1, 2]], rtol=1e-12, atol=1e-14 * np.abs(G).max())
    assert [round(c.turns) for c in exact.coils] == [371, 259, 162, 735, 583, 1751]


def test_invalid_inputs():
    with pytest.raises(ValueError, match="exactly one of radius"):
        HelmholtzPair(C0, AX)
    with pytest.raises(ValueError, match="exactly one of radius"):
        MaxwellPair(C0, AX, radius=0.1, constant=1.0)
    with pytest.raises(ValueError, match="radius must be positive"):
        HelmholtzPair(C0, AX, radius=-0.1)
    with pytest.raises(ValueError, match="axis must be a finite non-zero"):
        MaxwellPair(C0, [0, 0, 0], radius=0.1)
    with pytest.raises(ValueError, match="turns must be positive"):
        MaxwellPair(C0, AX, radius=0.1, turns=0)
    with pytest.raises(ValueError, match="points must be finite"):
        HelmholtzPair(C0, AX, radius=0.1).field_per_ampere([np.nan, 0, 0])
    with pytest.raises(ValueError, match="three HelmholtzPair"):
        HelmholtzMaxwellSystem((), ())
    with pytest.raises(ValueError, match="currents must have shape"):
        HelmholtzMaxwellSystem.paper_table3().field(C0, [1.0, 2.0])

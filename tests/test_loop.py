"""Exact circular-loop field and analytic gradient: magpylib, Biot-Savart quadrature, closed forms,
finite differences, Maxwell's equations, limits and singular inputs."""
import magpylib as magpy
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.constants import mu_0 as SCIPY_MU0
from scipy.integrate import quad
from scipy.spatial.transform import Rotation

from magdrake.models.constants import MU0
from magdrake.models.dipole import dipole_field, dipole_field_gradient
from magdrake.models.loop import loop_field, loop_field_and_gradient, loop_field_gradient, loop_moment

# magpylib uses scipy.constants.mu_0 (CODATA 2022); magdrake uses CODATA 2018 (see constants.py).
MU0_RATIO = MU0 / SCIPY_MU0
RNG = np.random.default_rng(12345)

C = np.array([0.02, -0.01, 0.05])
N_AX = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
A = 0.04
I = 3.0


def magpy_loop(center, axis, radius, current):
    # orientation from an explicit right-handed frame (local z = axis): scipy's align_vectors is
    # off by ~2e-5 rad for an axis nearly opposite +z
    n, e1, e2 = local_frame(np.asarray(axis, float))
    rot = Rotation.from_matrix(np.column_stack([e1, e2, n]))
    return magpy.current.Circle(current=current, diameter=2 * radius, position=center, orientation=rot)


def local_frame(axis):
    n = axis / np.linalg.norm(axis)
    e1 = np.cross(n, [1.0, 0.0, 0.0])
    if np.linalg.norm(e1) < 0.1:
        e1 = np.cross(n, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    return n, e1, np.cross(n, e1)


def points_rho_z(rho, z, phi, center=C, axis=N_AX):
    n, e1, e2 = local_frame(axis)
    return center + np.outer(z, n) + np.outer(rho * np.cos(phi), e1) + np.outer(rho * np.sin(phi), e2)


def rel_err(a, b):
    return np.linalg.norm(a - b, axis=-1) / np.linalg.norm(b, axis=-1)


def gradient_scale(G, pts, current=I):
    """Per-point scale for gradient errors: max(|G|, mu0 I a^2 / (a^2 + r^2)^2), the natural
    magnitude near (mu0 I / a^2) and far (~ dipole) from the loop; G vanishes at the centre."""
    r2 = np.sum((pts - C) ** 2, axis=1)
    return np.maximum(np.abs(G).max(axis=(1, 2)), MU0 * abs(current) * A**2 / (A**2 + r2) ** 2)


def fd_jacobian(fn, pts, h):
    return np.stack([(fn(pts + h * e) - fn(pts - h * e)) / (2 * h) for e in np.eye(3)], axis=-1)


def test_matches_magpylib_random_points():
    # generic points in and around the loop, kept 1e-3 a away from the wire
    rho = A * RNG.uniform(0, 3, 3000)
    z = A * RNG.uniform(-3, 3, 3000)
    keep = np.hypot(rho - A, z) > 1e-3 * A
    pts = points_rho_z(rho[keep], z[keep], RNG.uniform(0, 2 * np.pi, keep.sum()))
    B = loop_field(C, N_AX, A, I, pts)
    Bm = magpy_loop(C, N_AX, A, I).getB(pts) * MU0_RATIO
    assert rel_err(B, Bm).max() < 1e-9
    assert np.median(rel_err(B, Bm)) < 1e-14


@pytest.mark.parametrize("scale", [0.0, 1e-12, 1e-8, 1e-4, 1e-2])
def test_near_axis_and_centre_match_magpylib(scale):
    z = A * np.linspace(-2.0, 2.0, 41)
    rho = np.full_like(z, scale * A)
    pts = points_rho_z(rho, z, np.full_like(z, 0.7))
    B = loop_field(C, N_AX, A, I, pts)
    Bm = magpy_loop(C, N_AX, A, I).getB(pts) * MU0_RATIO
    assert rel_err(B, Bm).max() < 1e-12


def test_on_axis_closed_form_and_centre():
    z = A * np.linspace(-5, 5, 101)
    pts = points_rho_z(np.zeros_like(z), z, np.zeros_like(z))
    B = loop_field(C, N_AX, A, I, pts, turns=7)
    Bz_ref = MU0 * 7 * I * A**2 / (2 * (A**2 + z**2) ** 1.5)
    np.testing.assert_allclose(B @ N_AX, Bz_ref, rtol=1e-14)
    assert np.abs(B - np.outer(B @ N_AX, N_AX)).max() < 1e-15 * np.abs(Bz_ref).max()
    B0 = loop_field(C, N_AX, A, I, C)[0]
    np.testing.assert_allclose(B0, MU0 * I / (2 * A) * N_AX, rtol=1e-15, atol=1e-22)


@pytest.mark.parametrize("rho", [0.0, 1e-15 * A])  # off-axis terms are O(rho)
def test_on_axis_gradient_closed_form(rho):
    # d/dz of the on-axis field; div B = 0 and axial symmetry give dB_perp/dx_perp = -(1/2) dBz/dz
    z = A * np.linspace(-4, 4, 81)
    pts = points_rho_z(np.full_like(z, rho), z, np.full_like(z, 0.3))
    G = loop_field_gradient(C, N_AX, A, I, pts)
    dBz_dz = -3 * MU0 * I * A**2 * z / (2 * (A**2 + z**2) ** 2.5)
    n = N_AX
    P = np.eye(3) - np.outer(n, n)
    G_ref = dBz_dz[:, None, None] * (np.outer(n, n) - 0.5 * P)
    scale = MU0 * I / A**2
    assert np.abs(G - G_ref).max() < 1e-13 * scale


def biot_savart(center, axis, radius, current, x):
    """Independent reference: adaptive quadrature of dB = mu0 I/(4 pi) dl x R / |R|^3."""
    n, e1, e2 = local_frame(axis)
    out = np.zeros(3)
    for k in range(3):
        def integrand(phi, k=k):
            p = center + radius * (np.cos(phi) * e1 + np.sin(phi) * e2)
            dl = radius * (-np.sin(phi) * e1 + np.cos(phi) * e2)
            R = x - p
            return np.cross(dl, R)[k] / np.linalg.norm(R) ** 3
        out[k] = quad(integrand, 0, 2 * np.pi, epsabs=0, epsrel=1e-13, limit=400)[0]
    return MU0 * current / (4 * np.pi) * out


def test_matches_biot_savart_quadrature():
    # current sense: right-handed about axis, i.e. e1 -> e2 with e1 x e2 = n
    pts = points_rho_z(A * np.array([0.0, 0.3, 0.9, 1.2, 2.5]), A * np.array([0.5, -0.2, 0.1, 0.4, -1.5]), np.array([0, 1, 2, 3, 4.0]))
    B = loop_field(C, N_AX, A, I, pts)
    for b, x in zip(B, pts):
        ref = biot_savart(C, N_AX, A, I, x)
        assert np.linalg.norm(b - ref) < 1e-11 * np.linalg.norm(ref)


def test_far_field_tends_to_dipole_without_cancellation():
    m = loop_moment(N_AX, A, I)
    dirs = RNG.normal(size=(20, 3))
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    for R_over_a in [1e2, 1e4, 1e6]:
        pts = C + R_over_a * A * dirs
        B, G = loop_field_and_gradient(C, N_AX, A, I, pts)
        Bd = dipole_field(m, C, pts)
        Gd = dipole_field_gradient(m, C, pts)
        eps = (1.0 / R_over_a) ** 2  # next multipole (octupole) is O((a/r)^2) relative
        assert rel_err(B, Bd).max() < 3 * eps
        assert (np.abs(G - Gd).max(axis=(1, 2)) / np.abs(Gd).max(axis=(1, 2))).max() < 5 * eps


def test_near_wire_tends_to_straight_wire_field():
    d = 1e-7 * A
    pts = points_rho_z(np.array([A - d, A + d, A]), np.array([0.0, 0.0, d]), np.zeros(3))
    B = loop_field(C, N_AX, A, I, pts)
    np.testing.assert_allclose(np.linalg.norm(B, axis=1) * 2 * np.pi * d / (MU0 * I), 1.0, rtol=1e-5)


def test_gradient_matches_central_differences():
    rho = A * np.concatenate([RNG.uniform(0, 2.5, 300), [0.0, 1e-6, 1e-3, 0.0]])
    z = A * np.concatenate([RNG.uniform(-2.5, 2.5, 300), [0.0, 0.0, 0.3, 1.0]])
    keep = np.hypot(rho - A, z) > 0.05 * A
    pts = points_rho_z(rho[keep], z[keep], RNG.uniform(0, 2 * np.pi, keep.sum()))
    G = loop_field_gradient(C, N_AX, A, I, pts)
    Gfd = fd_jacobian(lambda x: loop_field(C, N_AX, A, I, x), pts, 1e-6 * A)
    scale = gradient_scale(G, pts)
    assert (np.abs(G - Gfd).max(axis=(1, 2)) / scale).max() < 1e-6
    # far field as well (step scaled with distance)
    far = C + 300 * A * RNG.normal(size=(10, 3))
    G = loop_field_gradient(C, N_AX, A, I, far)
    Gfd = fd_jacobian(lambda x: loop_field(C, N_AX, A, I, x), far, 1e-4 * 300 * A)
    assert (np.abs(G - Gfd).max(axis=(1, 2)) / np.abs(G).max(axis=(1, 2))).max() < 1e-6


def test_maxwell_equations_from_analytic_gradient_and_from_field():
    rho = A * RNG.uniform(0, 3, 500)
    z = A * RNG.uniform(-3, 3, 500)
    keep = np.hypot(rho - A, z) > 0.02 * A
    pts = points_rho_z(rho[keep], z[keep], RNG.uniform(0, 2 * np.pi, keep.sum()))
    # analytic gradient: the transverse/axial blocks and dBz/dz are computed from separate
    # formulas, so tracelessness and symmetry are genuine checks
    G = loop_field_gradient(C, N_AX, A, I, pts)
    scale = gradient_scale(G, pts)
    assert (np.abs(np.trace(G, axis1=1, axis2=2)) / scale).max() < 1e-12
    assert (np.abs(G - G.transpose(0, 2, 1)).max(axis=(1, 2)) / scale).max() < 1e-12
    # finite differences of the field alone
    J = fd_jacobian(lambda x: loop_field(C, N_AX, A, I, x), pts, 1e-6 * A)
    curl = np.stack([J[:, 2, 1] - J[:, 1, 2], J[:, 0, 2] - J[:, 2, 0], J[:, 1, 0] - J[:, 0, 1]], -1)
    assert (np.abs(np.trace(J, axis1=1, axis2=2)) / scale).max() < 1e-6
    assert (np.abs(curl).max(axis=1) / scale).max() < 1e-6


def test_linearity_turns_axis_sign_and_normalisation():
    pts = points_rho_z(A * RNG.uniform(0, 2, 50), A * RNG.uniform(-2, 2, 50), RNG.uniform(0, 6, 50))
    B1 = loop_field(C, N_AX, A, 1.0, pts)
    np.testing.assert_allclose(loop_field(C, N_AX, A, 2.5, pts, turns=4), 10.0 * B1, rtol=1e-14)
    np.testing.assert_allclose(loop_field(C, 7.0 * N_AX, A, 1.0, pts), B1, rtol=1e-14)
    np.testing.assert_allclose(loop_field(C, -N_AX, A, 1.0, pts), -B1, rtol=1e-14)
    np.testing.assert_allclose(loop_field(C, N_AX, A, -1.0, pts), -B1, rtol=1e-14)
    B, G = loop_field_and_gradient(C, N_AX, A, 1.0, pts)
    np.testing.assert_array_equal(B, B1)
    np.testing.assert_array_equal(G, loop_field_gradient(C, N_AX, A, 1.0, pts))
    assert loop_field(C, N_AX, A, 1.0, pts[0]).shape == (1, 3)


def test_singular_and_invalid_inputs_raise():
    on_wire = points_rho_z(np.array([A]), np.array([0.0]), np.array([1.0]))
    for fn in (loop_field, loop_field_gradient, loop_field_and_gradient):
        with pytest.raises(ValueError, match="singular on the wire"):
            fn(C, N_AX, A, I, np.vstack([C + 0.1, on_wire]))
        with pytest.raises(ValueError, match="radius must be a positive"):
            fn(C, N_AX, 0.0, I, C + 0.1)
        with pytest.raises(ValueError, match="radius must be a positive"):
            fn(C, N_AX, -A, I, C + 0.1)
        with pytest.raises(ValueError, match="radius must be a positive"):
            fn(C, N_AX, np.nan, I, C + 0.1)
        with pytest.raises(ValueError, match="axis must be non-zero"):
            fn(C, [0, 0, 0], A, I, C + 0.1)
        with pytest.raises(ValueError, match="axis must be a finite"):
            fn(C, [0, np.nan, 1], A, I, C + 0.1)
        with pytest.raises(ValueError, match="center must be a finite"):
            fn([np.nan, 0, 0], N_AX, A, I, C + 0.1)
        with pytest.raises(ValueError, match="current must be finite"):
            fn(C, N_AX, A, np.nan, C + 0.1)
        with pytest.raises(ValueError, match="turns must be positive"):
            fn(C, N_AX, A, I, C + 0.1, turns=0)
        with pytest.raises(ValueError, match=r"rows \[1\]"):
            fn(C, N_AX, A, I, [C + 0.1, [np.nan, 0, 0]])
        with pytest.raises(ValueError, match="points must have shape"):
            fn(C, N_AX, A, I, [[1.0, 2.0]])


pos = st.floats(0.0, 3.0, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(rho=pos, z=st.floats(-3.0, 3.0, allow_nan=False), phi=st.floats(0, 6.3),
       ax=st.tuples(*[st.floats(-1, 1, allow_nan=False)] * 3), radius=st.floats(1e-3, 10.0))
def test_property_matches_magpylib(rho, z, phi, ax, radius):
    axis = np.array(ax)
    if np.linalg.norm(axis) < 1e-3:
        axis = np.array([0.0, 0.0, 1.0])
    if np.hypot(rho - 1.0, z) < 1e-3:
        z += 0.01
    x = points_rho_z(np.array([rho * radius]), np.array([z * radius]), np.array([phi]), C, axis)
    B = loop_field(C, axis, radius, 1.0, x)
    Bm = magpy_loop(C, axis / np.linalg.norm(axis), radius, 1.0).getB(x) * MU0_RATIO
    assert rel_err(B, Bm).max() < 1e-9


def test_vectorised_loops_match_single_loop_evaluation():
    # loops_field_and_gradient (all loops at once) against loop_field_and_gradient, loop by loop
    from magdrake.models.loop import loop_field_and_gradient, loops_field_and_gradient

    rng = np.random.default_rng(7)
    L = 6
    c = rng.normal(size=(L, 3)) * 0.1
    n = rng.normal(size=(L, 3))
    a = rng.uniform(0.02, 0.3, L)
    I = rng.normal(size=L) * 50
    x = rng.normal(size=(9, 3)) * 0.3
    B, G = loops_field_and_gradient(c, n, a, I, x)
    for k in range(L):
        b, g = loop_field_and_gradient(c[k], n[k], a[k], I[k], x)
        np.testing.assert_allclose(B[k], b, rtol=1e-12, atol=1e-12 * np.abs(b).max())
        np.testing.assert_allclose(G[k], g, rtol=1e-12, atol=1e-12 * np.abs(g).max())
    with pytest.raises(ValueError, match="radii"):
        loops_field_and_gradient(c, n, -a, I, x)


def test_loop_set_combine_matches_magpylib_sums():
    # LoopSet.combine: weighted sums of loops (series and elliptic-integral branches mixed, on the
    # axis, near and far) against magpylib's sum of the same loops at the same A-turns.
    from magdrake.models.loop import LoopSet

    rng = np.random.default_rng(11)
    L = 7
    c = rng.normal(size=(L, 3)) * 0.05
    n = rng.normal(size=(L, 3))
    a = rng.uniform(0.02, 0.2, L)
    S = rng.normal(size=(3, L)) * 40.0  # three weighted sums (A-turns per loop)
    x = np.concatenate([rng.normal(size=(20, 3)) * 0.15, c[:2] + 0.5 * a[:2, None] * n[:2] / np.linalg.norm(n[:2], axis=1)[:, None]])
    loops = LoopSet(c, n, a)
    B, G = loops.combine(x, S)
    assert B.shape == (3, len(x), 3) and G.shape == (3, len(x), 3, 3)
    for k in range(3):
        Bm = sum(magpy_loop(c[l], n[l], a[l], S[k, l]).getB(x) for l in range(L)) * MU0_RATIO
        assert rel_err(B[k], Bm).max() < 1e-9
    # the gradient against central differences of the magpylib sum (h = 1e-6 m)
    h = 1e-6
    fd = fd_jacobian(lambda p: sum(magpy_loop(c[l], n[l], a[l], S[0, l]).getB(p) for l in range(L)) * MU0_RATIO, x, h)
    scale = np.abs(G[0]).max(axis=(1, 2))
    assert (np.abs(G[0] - fd).max(axis=(1, 2)) / scale).max() < 1e-5
    Bf, Gf = loops.combine(x, S[:1], want_gradient=False)
    assert Gf is None
    np.testing.assert_allclose(Bf, B[:1], rtol=1e-13, atol=1e-13 * np.abs(B[0]).max())


def test_loop_set_validates_once_and_rejects_bad_inputs():
    from magdrake.models.loop import LoopSet

    with pytest.raises(ValueError, match="radii must be positive"):
        LoopSet([[0, 0, 0]], [[0, 0, 1]], [0.0])
    with pytest.raises(ValueError, match="axes must be non-zero"):
        LoopSet([[0, 0, 0]], [[0, 0, 0]], [0.1])
    with pytest.raises(ValueError, match="must be finite"):
        LoopSet([[0, 0, np.nan]], [[0, 0, 1]], [0.1])
    loops = LoopSet([[0, 0, 0], [0, 0, 1]], [[0, 0, 2], [1, 0, 0]], [0.1, 0.2])
    with pytest.raises(ValueError, match="singular on the wire"):
        loops.combine([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]], [[1.0, 1.0]])
    with pytest.raises(ValueError, match=r"rows \[1\]"):
        loops.combine([[0.0, 0.0, 0.5], [np.inf, 0.0, 0.0]], [[1.0, 1.0]])
    with pytest.raises(ValueError, match="points must have shape"):
        loops.combine(np.zeros((2, 2)), [[1.0, 1.0]])


def _coil_sources():
    from magdrake import scenario as sc
    from magdrake.builders.field_sources import make_current_source

    hm = sc.HelmholtzMaxwellCoils(name="hm", helmholtz_constants=[8.9e-4, 8.8e-4, 8.55e-4],
                                  maxwell_constants=[1.89e-3, 3.17e-3, 1.8e-2],
                                  helmholtz_radii=[0.375, 0.265, 0.17], maxwell_radii=[0.56, 0.385, 0.28],
                                  current_limit=10.0)
    ideal = sc.HelmholtzMaxwellCoils(name="ideal", helmholtz_constants=[8.9e-4, 8.8e-4, 8.55e-4],
                                     maxwell_constants=[1.89e-3, 3.17e-3, 1.8e-2], ideal_pairs=True,
                                     current_limit=10.0)
    coil = sc.ElectromagnetArray(name="em", coils=[
        sc.CoilConfig(center=[0.12, 0, 0], axis=[-1, 0, 0], radius=0.04, turns=400, core="ferrous", core_gain=20,
                      current_limit=20),
        sc.CoilConfig(center=[0, 0.1, 0.02], axis=[0, -1, 0.2], radius=0.03, turns=300, length=0.05,
                      current_limit=20),
        sc.CoilConfig(center=[0.08, 0.08, 0.08], axis=[-1, -1, -1], radius=0.04, turns=200, core="ferrous",
                      core_gain=5, saturation_current=4.0, current_limit=20)])
    dip = sc.ElectromagnetArray(name="dip", coils=[
        sc.CoilConfig(center=[0.12, 0, 0], axis=[-1, 0, 0], radius=0.04, turns=400, model="dipole",
                      current_limit=20),
        sc.CoilConfig(center=[0, 0, 0.15], axis=[0, 0, -1], radius=0.04, turns=400, current_limit=20)])
    return [make_current_source(a, a.name) for a in (hm, ideal, coil, dip)]


@pytest.mark.parametrize("index", range(4))
def test_per_unit_actuation_equals_actuation_matrix(index):
    # The coil allocation (rolling field, current allocation) uses per_unit_actuation (one
    # vectorised evaluation) in place of actuation_matrix (coil by coil): the same matrix.
    src = _coil_sources()[index]
    rng = np.random.default_rng(3)
    for p in rng.normal(size=(5, 3)) * 0.02:
        A = src.actuation_matrix(p)
        Bu = src.per_unit_actuation(p)
        assert Bu.shape == A.shape == (8, src.n_inputs)
        # per column (field rows in T/A and gradient rows in T/m/A), relative to its largest entry
        assert (np.abs(Bu - A) / np.abs(A).max(axis=0)).max() < 1e-12
    # and the total field at given currents (the wrench's path) is B-bar c(u), c the current law
    from magdrake.models.field_ops import gradient_to_g5

    u = rng.normal(size=src.n_inputs) * 5.0
    B, G = src.field_and_gradient(p[None], u)
    bg = src.actuation_matrix(p) @ src.current_law(u)
    np.testing.assert_allclose(B[0], bg[:3], rtol=1e-12, atol=1e-12 * np.abs(bg[:3]).max())
    np.testing.assert_allclose(gradient_to_g5(G[0]), bg[3:], rtol=1e-12, atol=1e-12 * np.abs(bg[3:]).max())

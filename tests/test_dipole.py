"""Point-dipole field and gradient (eqs. 4-5) against magpylib, finite differences and identities."""
import magpylib as magpy
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.constants import mu_0 as SCIPY_MU0

from magdrake.models.constants import MU0
from magdrake.models.dipole import dipole_field, dipole_field_and_gradient, dipole_field_gradient

# magpylib computes B = mu0 H with scipy.constants.mu_0 (CODATA 2022, 1.25663706127e-6) while
# magdrake uses CODATA 2018 (1.25663706212e-6); they differ by 6.8e-10 relative. Comparisons
# rescale magpylib's B by MU0 / SCIPY_MU0 so that tolerances measure the field formulas only.
MU0_RATIO = MU0 / SCIPY_MU0

RNG = np.random.default_rng(20240611)


def rel_err(a, b):
    """Per-point relative error |a - b| / |b| (vectors along the last axis)."""
    return np.linalg.norm(a - b, axis=-1) / np.linalg.norm(b, axis=-1)


def random_points(n, center, scale, min_dist):
    pts = center + RNG.normal(scale=scale, size=(n, 3))
    keep = np.linalg.norm(pts - center, axis=1) > min_dist
    return pts[keep]


def test_mu0_values_agree_to_codata_precision():
    # Both are CODATA recommendations of the same quantity; they agree well below 1e-9.
    assert abs(MU0 / SCIPY_MU0 - 1.0) < 1e-9


@pytest.mark.parametrize("n", [8, 300, 5000])  # 5000 exercises the chunked large-N kernel
def test_field_matches_magpylib_object_and_functional(n):
    m = np.array([0.3, -1.2, 0.7])
    p0 = np.array([0.05, -0.02, 0.1])
    pts = random_points(n + 20, p0, 0.2, 1e-3)[:n]
    B = dipole_field(m, p0, pts)
    B_obj = magpy.misc.Dipole(moment=m, position=p0).getB(pts) * MU0_RATIO
    B_fun = magpy.func.dipole_field("B", pts, m, p0) * MU0_RATIO
    assert B.shape == (n, 3)
    assert rel_err(B, B_obj).max() < 1e-12
    assert rel_err(B, B_fun).max() < 1e-12


def test_single_point_shape():
    B = dipole_field([0, 0, 1.0], [0, 0, 0], [0.1, 0.0, 0.0])
    G = dipole_field_gradient([0, 0, 1.0], [0, 0, 0], [0.1, 0.0, 0.0])
    assert B.shape == (1, 3) and G.shape == (1, 3, 3)
    # Equatorial field of a z dipole: -mu0 m / (4 pi r^3) z_hat.
    np.testing.assert_allclose(B[0], [0, 0, -MU0 / (4 * np.pi) / 0.1**3], rtol=1e-14, atol=0)


def central_difference_gradient(field_fn, pts, h):
    cols = []
    for e in np.eye(3):
        cols.append((field_fn(pts + h * e) - field_fn(pts - h * e)) / (2 * h))
    return np.stack(cols, axis=-1)  # [k, i, j] = dB_i/dx_j


@pytest.mark.parametrize("n", [50, 5000])
def test_gradient_matches_central_differences(n):
    m = np.array([-0.4, 0.9, 2.0])
    p0 = np.array([0.1, 0.2, -0.3])
    pts = random_points(n + 50, p0, 0.1, 0.02)[:n]
    G = dipole_field_gradient(m, p0, pts)
    Gfd = central_difference_gradient(lambda x: dipole_field(m, p0, x), pts, 1e-6)
    scale = np.abs(G).max(axis=(1, 2))
    assert (np.abs(G - Gfd).max(axis=(1, 2)) / scale).max() < 1e-6


@pytest.mark.parametrize("n", [40, 5000])
def test_gradient_symmetric_traceless(n):
    m = np.array([1.0, 2.0, -0.5])
    p0 = np.zeros(3)
    pts = random_points(n + 50, p0, 1.0, 1e-2)[:n]
    G = dipole_field_gradient(m, p0, pts)
    scale = np.abs(G).max(axis=(1, 2))
    assert (np.abs(np.trace(G, axis1=1, axis2=2)) / scale).max() < 1e-14
    assert (np.abs(G - G.transpose(0, 2, 1)).max(axis=(1, 2)) / scale).max() < 1e-14


def test_maxwell_equations_from_finite_differences_of_field():
    # div B = 0 and curl B = 0, independently of the analytic gradient.
    m = np.array([0.2, -0.3, 1.0])
    p0 = np.array([0.0, 0.1, 0.0])
    pts = random_points(200, p0, 0.2, 0.05)
    J = central_difference_gradient(lambda x: dipole_field(m, p0, x), pts, 1e-6)
    scale = np.abs(J).max(axis=(1, 2))
    div = np.trace(J, axis1=1, axis2=2)
    curl = np.stack([J[:, 2, 1] - J[:, 1, 2], J[:, 0, 2] - J[:, 2, 0], J[:, 1, 0] - J[:, 0, 1]], -1)
    assert (np.abs(div) / scale).max() < 1e-6
    assert (np.abs(curl).max(axis=1) / scale).max() < 1e-6


def test_field_and_gradient_combined_equals_separate():
    m = np.array([0.5, 0.1, -0.2])
    p0 = np.array([1.0, 2.0, 3.0])
    for n in (7, 4500):
        pts = random_points(n + 10, p0, 0.3, 1e-3)[:n]
        B, G = dipole_field_and_gradient(m, p0, pts)
        np.testing.assert_array_equal(B, dipole_field(m, p0, pts))
        np.testing.assert_array_equal(G, dipole_field_gradient(m, p0, pts))


finite = st.floats(min_value=-1.0, max_value=1.0, allow_nan=False)
vec = st.tuples(finite, finite, finite)


@settings(max_examples=60, deadline=None)
@given(m=vec, p0=vec, d=vec)
def test_euler_homogeneity_property(m, p0, d):
    # B is homogeneous of degree -3 in r, so (Euler) G r = -3 B: ties the gradient to the field.
    d = np.asarray(d)
    if np.linalg.norm(d) < 1e-3:
        d = d + np.array([0.0, 0.0, 0.01])
    x = np.asarray(p0) + d
    B = dipole_field(m, p0, x)[0]
    G = dipole_field_gradient(m, p0, x)[0]
    scale = np.linalg.norm(G) * np.linalg.norm(d) + 1e-300
    assert np.linalg.norm(G @ d + 3.0 * B) <= 1e-13 * scale


@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")  # inf * 0 in m.r
@pytest.mark.parametrize("fn", [dipole_field, dipole_field_gradient, dipole_field_and_gradient])
def test_singular_and_invalid_inputs_raise(fn):
    m = np.array([0, 0, 1.0])
    p0 = np.array([0.1, 0.2, 0.3])
    with pytest.raises(ValueError, match="singular at the source"):
        fn(m, p0, [[1, 1, 1], [0.1, 0.2, 0.3]])
    with pytest.raises(ValueError, match="points must be finite"):
        fn(m, p0, [[1, 1, 1], [np.nan, 0, 0]])
    with pytest.raises(ValueError, match="points must be finite"):
        fn(m, p0, [[np.inf, 0, 0]])
    with pytest.raises(ValueError, match="moment must be finite"):
        fn([np.nan, 0, 1], p0, [[1, 1, 1]])
    with pytest.raises(ValueError, match="source_position must be finite"):
        fn(m, [0, np.inf, 0], [[1, 1, 1]])
    with pytest.raises(ValueError, match="moment must have shape"):
        fn([0, 1], p0, [[1, 1, 1]])
    with pytest.raises(ValueError, match="points must have shape"):
        fn(m, p0, [[1, 1]])
    # large (chunked) inputs: the offending row index is reported in the full array
    pts = random_points(6000, p0, 1.0, 1e-3)[:5000]
    pts[4321] = p0
    with pytest.raises(ValueError, match=r"rows \[4321\]"):
        fn(m, p0, pts)
    pts[4321] = [np.nan, 0, 0]
    with pytest.raises(ValueError, match=r"rows \[4321\]"):
        fn(m, p0, pts)

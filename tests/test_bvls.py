"""The allocation's bounded least squares (magdrake.models.allocation.bvls) against scipy's
``lsq_linear``: random and saturated problems, square, over- and under-determined, and the
warm start on a guessed active set."""
import numpy as np
import pytest
from scipy.optimize import lsq_linear

from magdrake.models.allocation.bvls import bvls, solve_on_active_set
from magdrake.models.allocation.electromagnets import ElectromagnetAllocator

SHAPES = [(3, 3), (6, 6), (6, 8), (8, 6), (3, 8), (6, 4)]


def _problem(rng, m, n, scale):
    A = rng.normal(size=(m, n)) * rng.uniform(0.05, 2.0, size=n)  # uneven columns
    b = rng.normal(size=m) * scale
    lim = rng.uniform(0.5, 2.0, size=n)
    return A, b, lim


def _scipy(A, b, lim, tol=1e-12):
    return lsq_linear(A, b, bounds=(-lim, lim), method="bvls", tol=tol, max_iter=100)


def _cost(A, b, x):
    r = A @ x - b
    return 0.5 * float(r @ r)


@pytest.mark.parametrize("m,n", SHAPES)
def test_bvls_matches_lsq_linear(m, n):
    rng = np.random.default_rng(100 * m + n)
    n_sat = 0
    for k in range(60):
        A, b, lim = _problem(rng, m, n, scale=rng.choice([0.3, 3.0, 30.0]))
        ref = _scipy(A, b, lim)
        if ref.status == 3:  # unbounded optimum inside the limits: no BVLS in scipy either
            continue
        x, on_bound = bvls(A, b, -lim, lim, tol=1e-12, max_iter=100)
        n_sat += 1
        # the same algorithm: the same point, also where the minimiser is not unique (m < n)
        np.testing.assert_allclose(x, ref.x, rtol=1e-9, atol=1e-12 * float(np.max(lim)))
        np.testing.assert_array_equal(on_bound, ref.active_mask)
        assert np.all(np.abs(x) <= lim * (1 + 1e-15))
    assert n_sat >= 30  # most of the draws saturate


@pytest.mark.parametrize("m,n", [(3, 3), (6, 6), (8, 6), (6, 4)])
def test_active_set_guess_unique_minimiser(m, n):
    """Full column rank (unique minimiser): the right active set gives scipy's point; a wrong
    one is either refused (None) or, if accepted, is the same point (KKT => optimum)."""
    rng = np.random.default_rng(7 * m + n)
    refused = 0
    for k in range(60):
        A, b, lim = _problem(rng, m, n, scale=rng.choice([3.0, 30.0]))
        ref = _scipy(A, b, lim)
        if ref.status == 3:
            continue
        x = solve_on_active_set(A, b, -lim, lim, ref.active_mask, tol=1e-12)
        assert x is not None
        np.testing.assert_allclose(x, ref.x, rtol=1e-9, atol=1e-12 * float(np.max(lim)))
        wrong = ref.active_mask.copy()
        j = int(rng.integers(n))
        wrong[j] = 0.0 if wrong[j] != 0 else rng.choice([-1.0, 1.0])
        xw = solve_on_active_set(A, b, -lim, lim, wrong, tol=1e-12)
        if xw is None:
            refused += 1
        else:
            np.testing.assert_allclose(xw, ref.x, rtol=1e-9, atol=1e-12 * float(np.max(lim)))
    assert refused >= 20


def test_allocator_warm_start_matches_lsq_linear():
    """ElectromagnetAllocator.solve (six coils, field + force rows, saturated), cold and warm
    started from the previous call's active set along a drifting target, against lsq_linear on
    the same weighted problem."""
    rng = np.random.default_rng(3)
    n = 6
    B = rng.normal(size=(8, n)) * np.r_[[2e-3] * 3, [5e-2] * 5][:, None]  # T/A, T/(m A)
    alloc = ElectromagnetAllocator(np.full(n, 10.0), mode="field_force", force_ref=1e-3)
    m = np.array([0.0, 0.0, 0.03])
    y0 = np.r_[0.03, -0.01, 0.02, 2e-3, -1e-3, 1e-3]
    active = None
    n_sat = n_warm = 0
    for k in range(80):
        y = y0 * (1 + 0.5 * np.sin(0.1 * k)) + 1e-4 * rng.normal(size=6) * np.r_[[10] * 3, [1] * 3]
        res = alloc.solve(B, m, y, active_set=active)
        cold = alloc.solve(B, m, y)
        w = res.weights
        ref = _scipy(w[:, None] * res.matrix, w * y, alloc.current_limits * np.ones(n))
        np.testing.assert_allclose(res.currents, ref.x, rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(cold.currents, ref.x, rtol=1e-9, atol=1e-10)
        if res.saturated_indices:
            n_sat += 1
            n_warm += active is not None and np.array_equal(active, res.active_set)
        active = res.active_set
    assert n_sat >= 40 and n_warm >= 20

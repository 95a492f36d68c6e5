"""Bounded-variable least squares ``min 0.5 ||A x - b||^2  s.t. lb <= x <= ub`` for the small,
dense problems of the current allocation (a handful of coils), without scipy's per-call overhead.

* :func:`bvls` is the Stark-Parker algorithm exactly as ``scipy.optimize.lsq_linear(method="bvls")``
  runs it (same initialisation from the clipped unbounded solution, same loops, the same
  ``numpy.linalg.lstsq`` sub-solves and termination tests), so it returns the same point to
  rounding, also where the minimiser is not unique (more coils than target rows). It drops the
  argument checking and the result object, which cost more than the arithmetic at this size.
* :func:`solve_on_active_set` tries a guessed active set (e.g. the previous control tick's): the
  least-squares solution on the free variables with the others at their bounds. It is returned
  only if it is feasible and satisfies the KKT conditions to the tolerance at which
  :func:`bvls` stops; when A has full column rank the minimiser is unique, so that point is
  the one :func:`bvls` would find. Otherwise None (the caller then runs :func:`bvls`).

tests/test_bvls.py checks both against scipy's ``lsq_linear`` on random and saturated problems.
"""
from __future__ import annotations

import numpy as np
from numpy.linalg import lstsq

__all__ = ["bvls", "solve_on_active_set", "unbounded_solution"]


def unbounded_solution(A, b):
    """The unbounded least-squares solution as ``lsq_linear`` computes it (lstsq, rcond=-1)."""
    return lstsq(A, b, rcond=-1)[0]


def _optimality(g, on_bound):
    """Largest violation of the KKT conditions (scipy's ``compute_kkt_optimality``)."""
    g_kkt = g * on_bound
    free = on_bound == 0
    g_kkt[free] = np.abs(g[free])
    return np.max(g_kkt)


def bvls(A, b, lb, ub, x_lsq=None, tol: float = 1e-10, max_iter=None):
    """(x, on_bound) of the bounded problem; ``on_bound`` (n,) is -1 / 0 / +1 for a variable at
    its lower bound / free / at its upper bound.  ``x_lsq``: the unbounded solution (computed as
    :func:`unbounded_solution` if None).  Arguments as ``lsq_linear(..., method="bvls")``."""
    A = np.asarray(A, dtype=float)
    b = np.asarray(b, dtype=float)
    n = A.shape[1]
    if x_lsq is None:
        x_lsq = unbounded_solution(A, b)
    x = x_lsq.copy()
    on_bound = np.zeros(n)
    mask = x <= lb
    x[mask] = lb[mask]
    on_bound[mask] = -1
    mask = x >= ub
    x[mask] = ub[mask]
    on_bound[mask] = 1
    free_set = on_bound == 0
    active_set = ~free_set
    free_set, = np.nonzero(free_set)
    r = A.dot(x) - b
    cost = 0.5 * np.dot(r, r)
    g = A.T.dot(r)
    iteration = 0
    # initialisation: least squares on the free variables until feasible
    while free_set.size > 0:
        iteration += 1
        z = lstsq(A[:, free_set], b - A.dot(x * active_set), rcond=None)[0]
        lbv = z < lb[free_set]
        ubv = z > ub[free_set]
        v = lbv | ubv
        if np.any(lbv):
            ind = free_set[lbv]
            x[ind] = lb[ind]
            active_set[ind] = True
            on_bound[ind] = -1
        if np.any(ubv):
            ind = free_set[ubv]
            x[ind] = ub[ind]
            active_set[ind] = True
            on_bound[ind] = 1
        ind = free_set[~v]
        x[ind] = z[~v]
        r = A.dot(x) - b
        cost = 0.5 * np.dot(r, r)
        g = A.T.dot(r)
        if np.any(v):
            free_set = free_set[~v]
        else:
            break
    if max_iter is None:
        max_iter = n
    max_iter += iteration
    optimality = _optimality(g, on_bound)
    for iteration in range(iteration, max_iter):  # main loop (scipy's "Loop A")
        if optimality < tol:
            break
        on_bound[np.argmax(g * on_bound)] = 0
        while True:  # "Loop B"
            free_set = on_bound == 0
            active_set = ~free_set
            free_set, = np.nonzero(free_set)
            x_free = x[free_set]
            lb_free = lb[free_set]
            ub_free = ub[free_set]
            z = lstsq(A[:, free_set], b - A.dot(x * active_set), rcond=None)[0]
            lbv, = np.nonzero(z < lb_free)
            ubv, = np.nonzero(z > ub_free)
            v = np.hstack((lbv, ubv))
            if v.size > 0:
                alphas = np.hstack((lb_free[lbv] - x_free[lbv], ub_free[ubv] - x_free[ubv])) / (z[v] - x_free[v])
                i = np.argmin(alphas)
                i_free = v[i]
                alpha = alphas[i]
                x_free *= 1 - alpha
                x_free += alpha * z
                x[free_set] = x_free
                on_bound[free_set[i_free]] = -1 if i < lbv.size else 1
            else:
                x[free_set] = z
                break
        r = A.dot(x) - b
        cost_new = 0.5 * np.dot(r, r)
        stop = cost - cost_new < tol * cost
        cost = cost_new
        g = A.T.dot(r)
        optimality = _optimality(g, on_bound)
        if stop:
            break
    return x, on_bound


def solve_on_active_set(A, b, lb, ub, on_bound, tol: float = 1e-10):
    """x with the variables of ``on_bound`` != 0 at their bounds and least squares on the rest, if
    it is feasible and KKT-optimal (largest violation below ``tol``, :func:`bvls`'s stopping
    test); else None.  ``on_bound``: (n,) of -1 / 0 / +1."""
    on_bound = np.asarray(on_bound, dtype=float)
    low, high, free = on_bound < 0, on_bound > 0, on_bound == 0
    x = np.zeros(on_bound.shape)
    x[low] = lb[low]
    x[high] = ub[high]
    if free.any():
        z = lstsq(A[:, free], b - A.dot(x), rcond=None)[0]
        if (z < lb[free]).any() or (z > ub[free]).any():
            return None
        x[free] = z
    g = A.T.dot(A.dot(x) - b)
    if _optimality(g, on_bound) >= tol:
        return None
    return x

"""Quasi-static tip wrench that holds a clamped elastic rod on a path (Kirchhoff rod, bending only).

A rod of bending stiffness EI leaves a clamp at ``p0`` along the unit tangent ``t0`` (an
introducer's exit); its free length ``ell`` carries only an end load, the tip force ``F`` and tip
torque ``tau`` of its magnet (gravity and contact neglected).  The moment in the rod about the
point r(s) is

    M(s) = tau + (r(ell) - r(s)) x F,                          (1)  (moment balance of the distal part)

and an inextensible, unshearable, isotropic rod bends by Euler-Bernoulli, kappa b = M_perp / EI, so

    r' = t,    t' = (M / EI) x t,    M' = F x t                (2)  (Antman, Nonlinear Problems of
                                                                    Elasticity, ch. 8; the planar case
                                                                    is Euler's elastica)

with ' = d/ds.  M . t is the twisting moment, constant along the rod ((M . t)' = 0 by (2)); a
magnet's torque m x B has no component along its own moment (the tip's axis), so M . t = 0.

:func:`clamped_rod_tip_wrench` solves the two-point problem: the M(0) (normal to t0) and F such
that the tip lands at ``p_tip`` with the tangent ``t_tip``: by default with a force normal to
the tip (four unknowns for the tip's lateral position and direction), or with a free force
landing on the point itself (five for five).
It shoots (2) with fixed-step RK4 (on Python floats: for the handful of finite-difference
perturbations of the unknowns numpy's per-call cost on 3-vectors was 95 % of the time), and takes damped Gauss-Newton (Levenberg-Marquardt) steps.  :func:`tip_wrench_table`
solves it along a path for a range of free lengths (each warm-started from the last), which is
what a path-following controller uses as a feed-forward.

Checks (tests/test_rod_statics.py): a pure end torque gives the circular arc tau = EI theta / ell;
small tip loads give the linear cantilever; the planar solution matches scipy's solve_bvp.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from .vectors import unit_vector

__all__ = ["RodStaticsResult", "integrate_clamped_rod", "clamped_rod_tip_wrench", "tip_wrench_table"]


def _normal_basis(t):
    a = np.array([1.0, 0.0, 0.0]) if abs(t[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(t, a)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(t, e1)


def _rates(tx, ty, tz, mx, my, mz, fx, fy, fz, EI):
    """One RK4 stage's rates of eq. (2) on floats: t' = (M / EI) x t and M' = F x t (numpy.cross's
    products and differences, in its order)."""
    ax, ay, az = mx / EI, my / EI, mz / EI
    return (ay * tz - az * ty, az * tx - ax * tz, ax * ty - ay * tx,
            fy * tz - fz * ty, fz * tx - fx * tz, fx * ty - fy * tx)


def _shoot_row(p0, t0, M0, F, h: float, n: int, EI: float, keep: bool):
    """RK4 of eq. (2) for one parameter set, on Python floats: the same operations in the same
    order as the vectorised form (numpy.cross's products and differences, numpy.linalg.norm's
    sum), so the same bits, but without numpy's per-call cost on 3-vectors (for the K = 5 rows of
    a finite-difference Jacobian that cost was 190 us per RK4 step; this is about 6x less).
    Returns [(r, t, M)] per step (with ``keep``) or the tip's, each a 3-tuple of floats."""
    rx, ry, rz = p0
    tx, ty, tz = t0
    mx, my, mz = M0
    fx, fy, fz = F
    hh, h6 = 0.5 * h, h / 6.0
    out = [((rx, ry, rz), (tx, ty, tz), (mx, my, mz))] if keep else None
    for _ in range(n):
        k1tx, k1ty, k1tz, k1mx, k1my, k1mz = _rates(tx, ty, tz, mx, my, mz, fx, fy, fz, EI)
        t2x, t2y, t2z = tx + hh * k1tx, ty + hh * k1ty, tz + hh * k1tz
        m2x, m2y, m2z = mx + hh * k1mx, my + hh * k1my, mz + hh * k1mz
        k2tx, k2ty, k2tz, k2mx, k2my, k2mz = _rates(t2x, t2y, t2z, m2x, m2y, m2z, fx, fy, fz, EI)
        t3x, t3y, t3z = tx + hh * k2tx, ty + hh * k2ty, tz + hh * k2tz
        m3x, m3y, m3z = mx + hh * k2mx, my + hh * k2my, mz + hh * k2mz
        k3tx, k3ty, k3tz, k3mx, k3my, k3mz = _rates(t3x, t3y, t3z, m3x, m3y, m3z, fx, fy, fz, EI)
        t4x, t4y, t4z = tx + h * k3tx, ty + h * k3ty, tz + h * k3tz
        m4x, m4y, m4z = mx + h * k3mx, my + h * k3my, mz + h * k3mz
        k4tx, k4ty, k4tz, k4mx, k4my, k4mz = _rates(t4x, t4y, t4z, m4x, m4y, m4z, fx, fy, fz, EI)
        rx = rx + h6 * (tx + 2.0 * t2x + 2.0 * t3x + t4x)
        ry = ry + h6 * (ty + 2.0 * t2y + 2.0 * t3y + t4y)
        rz = rz + h6 * (tz + 2.0 * t2z + 2.0 * t3z + t4z)
        tx = tx + h6 * (k1tx + 2.0 * k2tx + 2.0 * k3tx + k4tx)
        ty = ty + h6 * (k1ty + 2.0 * k2ty + 2.0 * k3ty + k4ty)
        tz = tz + h6 * (k1tz + 2.0 * k2tz + 2.0 * k3tz + k4tz)
        nt = math.sqrt(tx * tx + ty * ty + tz * tz)
        tx, ty, tz = tx / nt, ty / nt, tz / nt
        mx = mx + h6 * (k1mx + 2.0 * k2mx + 2.0 * k3mx + k4mx)
        my = my + h6 * (k1my + 2.0 * k2my + 2.0 * k3my + k4my)
        mz = mz + h6 * (k1mz + 2.0 * k2mz + 2.0 * k3mz + k4mz)
        if keep:
            out.append(((rx, ry, rz), (tx, ty, tz), (mx, my, mz)))
    return out if keep else [((rx, ry, rz), (tx, ty, tz), (mx, my, mz))]


def integrate_clamped_rod(p0, t0, M0, F, ell: float, EI: float, n_steps: int | None = None):
    """Shape of the clamped rod under eq. (2) from the clamp: (s (n+1,), r (n+1, 3), t (n+1, 3),
    M (n+1, 3)) for the moment ``M0`` at the clamp and the tip force ``F`` (N), fixed-step RK4
    (``n_steps`` default: one per millimetre, at least 16)."""
    p0, t0 = np.asarray(p0, float).reshape(3), unit_vector(t0, "t0")
    r, t, M = _shoot(p0, t0, np.asarray(M0, float).reshape(1, 3), np.asarray(F, float).reshape(1, 3), float(ell),
                     float(EI), n_steps, keep=True)
    s = np.linspace(0.0, float(ell), r.shape[0])
    return s, r[:, 0], t[:, 0], M[:, 0]


def _shoot(p0, t0, M0, F, ell, EI, n_steps=None, keep=False):
    """RK4 of eq. (2) for K parameter sets: M0, F (K, 3).  Returns the tip (r, t, M) each
    (K, 3), or with ``keep`` the whole shape (n+1, K, 3) each.  r' = t integrates with the same
    stages (Simpson weights on the t stages).  Row by row on floats (:func:`_shoot_row`)."""
    K = M0.shape[0]
    n = n_steps or max(16, int(math.ceil(ell / 2.5e-3)))
    h = ell / n
    p0l, t0l = np.asarray(p0, float).tolist(), np.asarray(t0, float).tolist()
    EI = float(EI)
    rows = [_shoot_row(p0l, t0l, m, f, h, n, EI, keep) for m, f in zip(np.asarray(M0, float).tolist(),
                                                                       np.asarray(F, float).tolist())]
    # rows[k][step][0 r | 1 t | 2 M] -> (steps, K, 3) each
    arr = np.array(rows, dtype=float).reshape(K, len(rows[0]) if K else (n + 1 if keep else 1), 3, 3)
    r, t, M = (np.ascontiguousarray(arr[:, :, i].transpose(1, 0, 2)) for i in range(3))
    return (r, t, M) if keep else (r[0], t[0], M[0])


@dataclass
class RodStaticsResult:
    """Solution of :func:`clamped_rod_tip_wrench` (world frame, SI)."""

    tip_force: np.ndarray        # F (3,) N, applied at the tip
    tip_torque: np.ndarray       # tau = M(ell) (3,) N m, normal to the tip tangent
    clamp_moment: np.ndarray     # M(0) (3,) N m
    position_error: float        # |r(ell) - p_tip| m (its part normal to t_tip unless axial)
    angle_error: float           # angle between t(ell) and t_tip, rad
    iterations: int
    converged: bool
    tip_tangent: np.ndarray = None  # t(ell) (3,): the solved rod's tip direction


def clamped_rod_tip_wrench(p0, t0, p_tip, t_tip, ell: float, EI: float, *, guess=None, tol: float = 1e-7,
                           max_iter: int = 40, n_steps: int | None = None, axial: bool = False,
                           force_scale: float | None = None, heading_scale: float = 0.2) -> RodStaticsResult:
    """Tip force and torque that hold the free length ``ell`` of a rod clamped at (p0, t0) with
    its tip at ``p_tip`` along ``t_tip`` (eqs. 1-2; module docstring).

    Default (``axial`` False, a rod pushed through its clamp): the tip force is normal to
    ``t_tip`` and the tip is placed on the line through ``p_tip`` along ``t_tip`` (where along it
    is the insertion's business: an inextensible rod cannot be stretched to a point by a tip
    force).  Unknowns x = [M(0) in the clamp's normal plane (2), F in the tip's normal plane (2)];
    residuals [r(ell) - p_tip and t(ell), both in the tip's normal plane (2 + 2)].  With ``axial``
    the force has all three components and the tip lands on ``p_tip`` itself (5 x 5).  Residuals
    are in metres (the angle times ell).

    ``force_scale`` F_s (N, default None: exact): for an actuator that cannot supply the exact
    wrench, a weighted compromise instead, the tip still on the line (position residuals over
    ``tol``) but the tangent error (over ``heading_scale``, rad) traded against the force (over
    F_s): least squares of [theta_err / heading_scale, F / F_s] subject to the tip's lateral
    position error (a Gauss-Newton / KKT step per iteration); ``converged`` then also means a
    stationary point was reached.
    ``guess``: (M0 (3,), F (3,)) to start from (default the circular arc's M0 with F = 0).
    ``tol``: position and ell * angle tolerance (m).  The solution is unique for the moderate
    bends of a path-following rod; far from it (a rod asked to loop) the iteration may stop at
    ``max_iter`` with ``converged`` False.
    """
    p0, p_tip = np.asarray(p0, float).reshape(3), np.asarray(p_tip, float).reshape(3)
    t0, t_tip = unit_vector(t0, "t0"), unit_vector(t_tip, "t_tip")
    ell, EI = float(ell), float(EI)
    if not (math.isfinite(ell) and ell > 0):
        raise ValueError(f"ell (free length) must be > 0 m, got {ell!r}")
    if not (math.isfinite(EI) and EI > 0):
        raise ValueError(f"EI (bending stiffness) must be > 0 N m^2, got {EI!r}")
    a1, a2 = _normal_basis(t0)
    b1, b2 = _normal_basis(t_tip)
    m_scale, f_scale = EI / ell, EI / ell**2  # the loads that bend the rod by ~1 rad

    nx = 5 if axial else 4

    def unpack(x):
        x = np.atleast_2d(x)
        M0 = m_scale * (x[:, :1] * a1 + x[:, 1:2] * a2)
        F = f_scale * (x[:, 2:5] if axial else x[:, 2:3] * b1 + x[:, 3:4] * b2)
        return M0, F

    weighted = force_scale is not None
    if weighted and not (math.isfinite(force_scale) and force_scale > 0 and heading_scale > 0):
        raise ValueError(f"force_scale and heading_scale must be > 0, got {force_scale!r}, {heading_scale!r}")

    def parts(X):
        """(constraint c (K, 2|3) m: the tip's lateral (or full) position error; soft residuals
        (K, 5) of the weighted mode: tangent error / heading_scale, F / F_s; square residuals
        (K, 4|5) of the exact mode) for a batch X (K, nx)."""
        M0, F = unpack(X)
        r, t, _ = _shoot(p0, t0, M0, F, ell, EI, n_steps)
        dr = r - p_tip
        c = dr if axial else np.column_stack([dr @ b1, dr @ b2])
        ang = np.column_stack([t @ b1, t @ b2])
        soft = np.column_stack([ang / heading_scale, F / force_scale]) if weighted else None
        return c, soft, np.column_stack([c, ell * ang])

    if guess is None:
        k = np.cross(t0, t_tip)  # arc guess: bend about t0 x t_tip by the angle between them
        ang = math.atan2(np.linalg.norm(k), float(t0 @ t_tip))
        axis = k / np.linalg.norm(k) if np.linalg.norm(k) > 1e-12 else np.zeros(3)
        M0g, Fg = EI * ang / ell * axis, np.zeros(3)
    else:
        M0g, Fg = (np.asarray(g, float).reshape(3) for g in guess)
    x = np.array([M0g @ a1 / m_scale, M0g @ a2 / m_scale,
                  *((Fg / f_scale) if axial else (Fg @ b1 / f_scale, Fg @ b2 / f_scale))])
    eps = 1e-6
    E = eps * np.vstack([np.zeros(nx), np.eye(nx)])
    it, stationary = 0, False
    if not weighted:
        # Exact mode: Levenberg-Marquardt on the square system.
        lam = 1e-3
        res = parts(x[None])[2][0]
        cost = float(res @ res)
        for it in range(1, max_iter + 1):
            if math.sqrt(cost) < tol:
                it -= 1
                break
            R = parts(x[None] + E)[2]
            J = (R[1:] - R[0]).T / eps
            JTJ, g = J.T @ J, J.T @ R[0]
            improved = False
            for _ in range(12):
                xn = x + np.linalg.solve(JTJ + lam * np.diag(np.diag(JTJ) + 1e-12), -g)
                rn = parts(xn[None])[2][0]
                cn = float(rn @ rn)
                if cn < cost:
                    x, cost, lam, improved = xn, cn, max(lam / 10.0, 1e-9), True
                    break
                lam *= 10.0
            if not improved:
                break
    else:
        # Weighted mode: Gauss-Newton on the soft residuals with the tip position as an equality
        # constraint (a KKT step per iteration; backtracking on ||soft||^2 + rho ||c|| / tol).
        rho = 1e3

        def merit(c, so):
            return float(so @ so) + rho * float(np.linalg.norm(c)) / tol

        c, so, _ = parts(x[None])
        c, so = c[0], so[0]
        phi = merit(c, so)
        nc = c.size
        for it in range(1, max_iter + 1):
            C, S, _ = parts(x[None] + E)
            Jc, Js = (C[1:] - C[0]).T / eps, (S[1:] - S[0]).T / eps
            H = Js.T @ Js
            K = np.block([[H + 1e-12 * np.eye(nx), Jc.T], [Jc, np.zeros((nc, nc))]])
            dx = np.linalg.solve(K, np.concatenate([-Js.T @ S[0], -C[0]]))[:nx]
            step = 1.0
            accepted = False
            for _ in range(20):
                xn = x + step * dx
                cn, sn, _ = parts(xn[None])
                pn = merit(cn[0], sn[0])
                if pn < phi:
                    accepted = True
                    break
                step *= 0.5
            if not accepted:
                stationary = float(np.linalg.norm(dx)) < 1e-6
                break
            x, phi = xn, pn
            if float(np.linalg.norm(step * dx)) < 1e-9:
                stationary = True
                break
    M0, F = unpack(x)
    r, t, M = _shoot(p0, t0, M0, F, ell, EI, n_steps)
    d = r[0] - p_tip
    perr = float(np.linalg.norm(d if axial else d - (d @ t_tip) * t_tip))
    aerr = float(math.atan2(np.linalg.norm(np.cross(t[0], t_tip)), float(t[0] @ t_tip)))
    ok = perr < 10 * tol and (stationary if weighted else ell * aerr < 10 * tol)
    return RodStaticsResult(tip_force=F[0].copy(), tip_torque=M[0].copy(), clamp_moment=M0[0].copy(),
                            position_error=perr, angle_error=aerr, iterations=it, converged=bool(ok),
                            tip_tangent=t[0].copy())


def tip_wrench_table(p0, t0, path_points, path_tangents, lengths, EI: float, *, with_tangents: bool = False, **kw):
    """:func:`clamped_rod_tip_wrench` for each free length ``lengths[i]`` (m, increasing) with the
    tip at ``path_points[i]`` along ``path_tangents[i]``, each solve warm-started from the last.
    Returns (F (n, 3) N, tau (n, 3) N m, converged (n,) bool); a zero length gets a zero wrench.
    ``with_tangents``: also the solved rods' tip directions (n, 3) (the path tangent where a
    weighted compromise does not bend the tip off it; t0 at zero length)."""
    P = np.asarray(path_points, float).reshape(-1, 3)
    T = np.asarray(path_tangents, float).reshape(-1, 3)
    L = np.asarray(lengths, float).reshape(-1)
    if not (len(P) == len(T) == len(L)):
        raise ValueError(f"path_points, path_tangents and lengths must have the same length, got "
                         f"{len(P)}, {len(T)}, {len(L)}")
    if np.any(np.diff(L) < 0) or np.any(L < 0):
        raise ValueError("lengths must be >= 0 and increasing")
    F = np.zeros((len(L), 3))
    tau = np.zeros((len(L), 3))
    ok = np.ones(len(L), bool)
    Tt = np.tile(unit_vector(np.asarray(t0, float), "t0"), (len(L), 1))
    guess = None
    for i, ell in enumerate(L):
        if ell <= 1e-6:
            continue
        sol = clamped_rod_tip_wrench(p0, t0, P[i], T[i], ell, EI, guess=guess, **kw)
        if not sol.converged:  # retry from the arc guess (a bad warm start)
            alt = clamped_rod_tip_wrench(p0, t0, P[i], T[i], ell, EI, **kw)
            sol = alt if alt.position_error < sol.position_error else sol
        F[i], tau[i], ok[i], Tt[i] = sol.tip_force, sol.tip_torque, sol.converged, sol.tip_tangent
        guess = (sol.clamp_moment, sol.tip_force)
    return (F, tau, ok, Tt) if with_tangents else (F, tau, ok)

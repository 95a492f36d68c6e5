"""Exact field and analytic field gradient of a thin circular current loop.

Geometry: a loop of radius a centred at ``center``, normal ``axis`` (normalised internally), carrying
``current`` I (A) in ``turns`` coincident turns. Positive current circulates right-handed about
``axis``, so the magnetic moment is m = turns * I * pi a^2 * axis_hat and far away the field tends
to the dipole field of m.

Formulation (see docs/magnetics.md for the derivation). With local cylindrical coordinates
(rho, z) about the loop axis, lengths scaled by a (rho~ = rho/a, z~ = z/a) and
s = 1 + rho~^2 + z~^2, the azimuthal vector potential is

    A_phi = (mu0 I a / 4) rho~ s^(-3/2) H(w),   H = 2F1(3/4, 5/4; 2; w),   w = (2 rho~ / s)^2,

which equals the classical elliptic-integral form (Jackson, Classical Electrodynamics, 3rd ed.,
eq. 5.37; Smythe, Static and Dynamic Electricity, 7.10) by a quadratic transformation of the
hypergeometric function. Because w is a function of rho^2 and tends to 0 both on the axis and far
away, every field and gradient term below is a polynomial in (rho^2, z) times s^(-k) and H, H',
H''; none divides by rho and none suffers the cancellation of the textbook K/E expressions for
small modulus. H, H', H'' are summed as a power series for w <= 0.3 and otherwise from the complete
elliptic integrals K(m), E(m) (scipy.special.ellipkm1 / ellipe, parameter m = k^2):

    t = sqrt(w) = 2 rho~ / s,  m = 2t/(1+t),  1 - m = alpha^2 / beta^2,
    H  = 4 sqrt(1+t) [(2 - m) K - 2 E] / (pi t^2),
    H' from dN/dm = (E - (1-m) K) / (2 (1-m)) with N = (2-m)K - 2E,
    H'' from the hypergeometric equation w(1-w)H'' + (2 - 3w)H' - (15/16)H = 0.

With P = B_rho/rho, the field and gradient in the loop frame (n = axis, x_perp = transverse part of
x - center) are B = P x_perp + B_z n and

    G = P (I - n n^T) + Q x_perp x_perp^T + R1 x_perp n^T + R2 n x_perp^T + T n n^T,

with Q = (dP/drho)/rho, R1 = dP/dz, R2 = (dB_z/drho)/rho, T = dB_z/dz, each computed from its own
closed formula (so that div B = 0 and curl B = 0 are properties the tests check, not identities).

Inputs are validated: radius must be positive and finite, axis non-zero and finite, current and
turns finite (turns > 0), points finite and not on the wire (within 1e-12 radius of it).
"""
from __future__ import annotations

import math

import numpy as np
from scipy.special import ellipe, ellipkm1

from .constants import MU0

__all__ = ["loop_field", "loop_field_gradient", "loop_field_and_gradient", "loop_moment"]

# Relative distance to the wire (in units of the radius) below which a point counts as "on" it.
_WIRE_TOL = 1e-12
# w below which the hypergeometric series is used, and its number of terms (error < 1e-17).
_W_SERIES = 0.3
_N_SERIES = 36


def _series_coefficients(n):
    a, b, c = 0.75, 1.25, 2.0
    coef = np.empty(n + 2)
    coef[0] = 1.0
    for k in range(n + 1):
        coef[k + 1] = coef[k] * (a + k) * (b + k) / ((c + k) * (k + 1))
    k = np.arange(n + 2)
    h0 = coef[:n]
    h1 = (k[1 : n + 1]) * coef[1 : n + 1]
    h2 = (k[1 : n + 1] * k[2 : n + 2]) * coef[2 : n + 2]
    return h0[::-1].copy(), h1[::-1].copy(), h2[::-1].copy()


_H0, _H1, _H2 = _series_coefficients(_N_SERIES)


# Smallest series length n (4..36) whose truncation error bound (n + 2)^2 w^n stays below 1e-17
# for w <= _W_LIMITS[n]: points close to the loop axis (w small) need only a few terms.
_N_MIN = 4
_W_LIMITS = np.array([(1e-17 / (n + 2) ** 2) ** (1.0 / n) if n > 0 else 0.0 for n in range(_N_SERIES + 1)])


def _series_terms(w_max: float) -> int:
    n = int(np.searchsorted(_W_LIMITS[_N_MIN:], w_max)) + _N_MIN
    return min(n, _N_SERIES)


def _horner(rev_coef, w, n=None):
    """Polynomial with coefficients ``rev_coef`` (highest order first), truncated to its n
    lowest orders (all by default)."""
    coef = rev_coef if n is None else rev_coef[len(rev_coef) - n:]
    out = np.full_like(w, coef[0])
    for c in coef[1:]:
        out *= w
        out += c
    return out


def _hypergeometric(t, tc):
    """H(w), H'(w), H''(w) for H = 2F1(3/4, 5/4; 2; w), w = t^2, given t and tc = 1 - t (stable)."""
    w = t * t
    H = np.empty_like(t)
    H1 = np.empty_like(t)
    H2 = np.empty_like(t)
    small = w <= _W_SERIES
    if np.any(small):
        ws = w[small]
        n = _series_terms(float(ws.max()))
        H[small] = _horner(_H0, ws, n)
        H1[small] = _horner(_H1, ws, n)
        H2[small] = _horner(_H2, ws, n)
    big = ~small
    if np.any(big):
        tb = t[big]
        tcb = tc[big]
        opt = 1.0 + tb
        m = 2.0 * tb / opt
        p = tcb / opt  # 1 - m, exact from the geometry (no cancellation near the wire)
        K = ellipkm1(p)
        E = ellipe(m)
        Hb = 4.0 * np.sqrt(opt) * ((2.0 - m) * K - 2.0 * E) / (math.pi * tb * tb)
        dN_dm = (E - p * K) / (2.0 * p)
        dH_dt = Hb * (0.5 / opt - 2.0 / tb) + (8.0 / math.pi) * opt**-1.5 * dN_dm / (tb * tb)
        H1b = dH_dt / (2.0 * tb)
        wb = tb * tb
        H2b = ((15.0 / 16.0) * Hb - (2.0 - 3.0 * wb) * H1b) / (wb * tcb * opt)
        H[big] = Hb
        H1[big] = H1b
        H2[big] = H2b
    return H, H1, H2


def _validate(center, axis, radius, current, points, turns):
    c = np.asarray(center, dtype=float)
    n = np.asarray(axis, dtype=float)
    if c.shape != (3,) or not np.all(np.isfinite(c)):
        raise ValueError(f"center must be a finite vector of shape (3,), got {center!r}")
    if n.shape != (3,) or not np.all(np.isfinite(n)):
        raise ValueError(f"axis must be a finite vector of shape (3,), got {axis!r}")
    norm = math.sqrt(float(n @ n))
    if not norm > 0.0:
        raise ValueError(f"axis must be non-zero, got {axis!r}")
    a = float(radius)
    if not (math.isfinite(a) and a > 0.0):
        raise ValueError(f"radius must be a positive finite length in m, got {radius!r}")
    i = float(current)
    if not math.isfinite(i):
        raise ValueError(f"current must be finite (A), got {current!r}")
    nt = float(turns)
    if not (math.isfinite(nt) and nt > 0.0):
        raise ValueError(f"turns must be positive and finite, got {turns!r}")
    x = np.asarray(points, dtype=float)
    if x.ndim == 1:
        x = x.reshape(1, -1)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3) or (3,), got {np.shape(points)}")
    if not math.isfinite(np.add.reduce(x, axis=None)):
        bad = np.flatnonzero(~np.all(np.isfinite(x), axis=1))
        if bad.size:
            raise ValueError(f"points must be finite: rows {bad[:5].tolist()} contain NaN or inf")
    return c, n / norm, a, i * nt, x


def _local(c, n, a, x):
    """Scaled local coordinates: z~, x_perp~ (N, 3), rho~^2, s, t, tc."""
    r = (x - c) / a
    z = r @ n
    xp = r - z[:, None] * n
    u = np.einsum("ij,ij->i", xp, xp)  # rho~^2
    rho = np.sqrt(u)
    s = 1.0 + u + z * z
    t = 2.0 * rho / s
    tc = ((1.0 - rho) ** 2 + z * z) / s  # 1 - t, computed without cancellation near the wire
    on_wire = np.flatnonzero(tc * s < _WIRE_TOL**2)
    if on_wire.size:
        raise ValueError(
            f"circular-loop field is singular on the wire: points rows {on_wire[:5].tolist()} lie "
            f"on the loop (radius {a} m, center {c.tolist()})"
        )
    return z, xp, u, s, t, tc


def _field_terms(z, u, s, w, H, H1):
    """Dimensionless P = B_rho/rho and B_z (in units mu0 I / (4 a) and mu0 I / (4 a^2))."""
    us = u / s
    c = 1.0 - 2.0 * us  # (1 + z^2 - rho^2)/s
    sm32 = s**-1.5
    g = 3.0 * H + 4.0 * w * H1
    P = z * sm32 / s * g
    e = (2.0 - 3.0 * us) * H + 2.0 * w * c * H1
    Bz = sm32 * e
    return P, Bz, g, e, us, c


def _gradient_terms(z, u, s, w, H, H1, H2, g, e, us, c):
    """Dimensionless Q = (dP/drho)/rho, R1 = dP/dz, R2 = (dBz/drho)/rho, T = dBz/dz."""
    sm52 = s**-2.5
    h = 7.0 * H1 + 4.0 * w * H2
    zs = z * z / s
    Q = z * sm52 / s * (-5.0 * g + 8.0 * (c / s) * h)
    R1 = sm52 * ((1.0 - 5.0 * zs) * g - 4.0 * w * zs * h)
    one_us = 1.0 - us
    two_s_eu = (
        -6.0 * one_us * H
        + (8.0 * c / s) * (4.0 - 7.0 * us) * H1
        - 8.0 * w * one_us * H1
        + (16.0 * w * c * c / s) * H2
    )
    R2 = sm52 * (-3.0 * e + two_s_eu)
    T = sm52 * z * (-3.0 * e + 6.0 * us * H - 4.0 * w * (4.0 - 9.0 * us) * H1 - 8.0 * w * w * c * H2)
    return Q, R1, R2, T


def _evaluate(center, axis, radius, current, points, turns, want_field, want_gradient):
    c, n, a, ni, x = _validate(center, axis, radius, current, points, turns)
    z, xp, u, s, t, tc = _local(c, n, a, x)
    H, H1, H2 = _hypergeometric(t, tc)
    w = t * t
    P, Bz, g, e, us, cc = _field_terms(z, u, s, w, H, H1)
    kB = MU0 * ni / (4.0 * a)
    out = []
    if want_field:
        B = kB * (P[:, None] * xp + Bz[:, None] * n)
        out.append(B)
    if want_gradient:
        Q, R1, R2, T = _gradient_terms(z, u, s, w, H, H1, H2, g, e, us, cc)
        kG = kB / a
        eye_t = np.eye(3) - np.outer(n, n)
        G = P[:, None, None] * eye_t
        G += Q[:, None, None] * (xp[:, :, None] * xp[:, None, :])
        G += (R1[:, None] * xp)[:, :, None] * n[None, None, :]
        G += n[None, :, None] * (R2[:, None] * xp)[:, None, :]
        G += T[:, None, None] * np.outer(n, n)
        G *= kG
        out.append(G)
    for arr in out:
        if not math.isfinite(np.add.reduce(arr, axis=None)):
            raise ValueError(
                "circular-loop field overflowed or is undefined at some points "
                "(check that points are not extremely close to the wire)"
            )
    return out


def loop_field(center, axis, radius, current, points, turns=1):
    """Exact magnetic field (N, 3) in T of a circular current loop at points (N, 3).

    center (3,) m, axis (3,) loop normal (any non-zero length; current right-handed about it),
    radius a > 0 m, current I in A, turns N (field scales with N I). Exact Biot-Savart field
    (Jackson eq. 5.37-5.38 in hypergeometric form; see module docstring), stable on the axis,
    at the centre (B = mu0 N I / (2a) n) and far away (tends to the dipole of m = N I pi a^2 n).
    """
    return _evaluate(center, axis, radius, current, points, turns, True, False)[0]


def loop_field_gradient(center, axis, radius, current, points, turns=1):
    """Analytic field gradient (N, 3, 3) in T/m of a circular current loop, G[k, i, j] = dB_i/dx_j.

    Same arguments as ``loop_field``. Symmetric and traceless off the wire.
    """
    return _evaluate(center, axis, radius, current, points, turns, False, True)[0]


def loop_field_and_gradient(center, axis, radius, current, points, turns=1):
    """(field (N, 3), gradient (N, 3, 3)) of a circular loop in one evaluation."""
    B, G = _evaluate(center, axis, radius, current, points, turns, True, True)
    return B, G


def loop_moment(axis, radius, current, turns=1):
    """Magnetic moment (3,) A*m^2 of a planar loop: m = N I pi a^2 axis_hat."""
    n = np.asarray(axis, dtype=float)
    norm = math.sqrt(float(n @ n)) if n.shape == (3,) else float("nan")
    if not (math.isfinite(norm) and norm > 0.0):
        raise ValueError(f"axis must be a finite non-zero vector of shape (3,), got {axis!r}")
    a = float(radius)
    if not (math.isfinite(a) and a > 0.0):
        raise ValueError(f"radius must be a positive finite length in m, got {radius!r}")
    return float(turns) * float(current) * math.pi * a * a * (n / norm)


def loops_field_and_gradient(centers, axes, radii, currents, points):
    """Field (L, N, 3) T and gradient (L, N, 3, 3) T/m of L circular loops at N points, in one
    vectorised evaluation (the same formulas as ``loop_field_and_gradient``, for every
    loop-point pair at once: coil sets with many loops cost about one loop's Python overhead).

    centers (L, 3) m, axes (L, 3) (normalised here), radii (L,) m, currents (L,) A-turns.
    """
    c = np.asarray(centers, dtype=float).reshape(-1, 3)
    n = np.asarray(axes, dtype=float).reshape(-1, 3)
    a = np.asarray(radii, dtype=float).reshape(-1)
    ni = np.asarray(currents, dtype=float).reshape(-1)
    x = np.asarray(points, dtype=float)
    if x.ndim == 1:
        x = x.reshape(1, -1)
    L, N = c.shape[0], x.shape[0]
    if not (n.shape[0] == a.shape[0] == ni.shape[0] == L) or x.ndim != 2 or x.shape[1] != 3:
        raise ValueError("loops_field_and_gradient: centers/axes (L, 3), radii/currents (L,), points (N, 3)")
    if not (np.all(np.isfinite(c)) and np.all(np.isfinite(n)) and np.all(np.isfinite(ni)) and np.all(np.isfinite(x))):
        raise ValueError("loops_field_and_gradient: inputs must be finite (NaN or inf found)")
    if not np.all(np.isfinite(a) & (a > 0)):
        raise ValueError(f"loops_field_and_gradient: radii must be positive lengths in m, got {a.tolist()}")
    nn = np.linalg.norm(n, axis=1)
    if not np.all(nn > 0):
        raise ValueError("loops_field_and_gradient: axes must be non-zero")
    n = n / nn[:, None]
    # element k = (loop l, point j), flattened loop-major
    ck = np.repeat(c, N, axis=0)
    nk = np.repeat(n, N, axis=0)
    ak = np.repeat(a, N)
    xk = np.tile(x, (L, 1))
    r = (xk - ck) / ak[:, None]
    z = np.einsum("ij,ij->i", r, nk)
    xp = r - z[:, None] * nk
    u = np.einsum("ij,ij->i", xp, xp)
    rho = np.sqrt(u)
    s = 1.0 + u + z * z
    t = 2.0 * rho / s
    tc = ((1.0 - rho) ** 2 + z * z) / s
    if np.any(tc * s < _WIRE_TOL**2):
        raise ValueError("circular-loop field is singular on the wire: a point lies on one of the loops")
    H, H1, H2 = _hypergeometric(t, tc)
    w = t * t
    P, Bz, g, e, us, cc = _field_terms(z, u, s, w, H, H1)
    Q, R1, R2, T = _gradient_terms(z, u, s, w, H, H1, H2, g, e, us, cc)
    kB = MU0 * np.repeat(ni / (4.0 * a), N)
    kG = kB / ak
    B = kB[:, None] * (P[:, None] * xp + Bz[:, None] * nk)
    nnT = nk[:, :, None] * nk[:, None, :]
    G = P[:, None, None] * (np.eye(3)[None] - nnT)
    G += Q[:, None, None] * (xp[:, :, None] * xp[:, None, :])
    G += (R1[:, None] * xp)[:, :, None] * nk[:, None, :]
    G += nk[:, :, None] * (R2[:, None] * xp)[:, None, :]
    G += T[:, None, None] * nnT
    G *= kG[:, None, None]
    if not (math.isfinite(np.add.reduce(B, axis=None)) and math.isfinite(np.add.reduce(G, axis=None))):
        raise ValueError("circular-loop field overflowed or is undefined at some points")
    return B.reshape(L, N, 3), G.reshape(L, N, 3, 3)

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
In units of mu0 I/(4a) (P, B_z) and mu0 I/(4a^2) (Q, R1, R2, T), with us = rho~^2/s, zs = z~^2/s,
c = 1 - 2 us, g = 3H + 4wH', e = (2 - 3us)H + 2wcH', h = 7H' + 4wH'':

    P  = z~ s^(-5/2) g,                         B_z = s^(-3/2) e,
    Q  = z~ s^(-7/2) (-5g + 8 (c/s) h),         R1  = s^(-5/2) ((1 - 5zs) g - 4w zs h),
    R2 = s^(-5/2) (-3e - 6(1-us)H + 8(c/s)(4 - 7us)H' - 8w(1-us)H' + 16 w c^2 H''/s),
    T  = z~ s^(-5/2) (-3e + 6us H - 4w(4 - 9us)H' - 8w^2 c H'').

Evaluation: ``LoopSet`` holds a set of loops validated once. ``LoopSet.combine`` evaluates every
loop-point pair and their weighted sums in one call of the compiled kernel of
``magdrake.models.loop_kernel`` (numba; the same formulas, with K and E from the AGM). Without
numba, and as the kernel's test oracle, ``LoopSet.combine_numpy`` does it in one vectorised pass (the six quantities above as one matrix product of their monomials in
us, zs, 1/s, w, c with a constant coefficient table, ``_TERMS``), then any weighted sums of the
loops (a coil set's total field at its currents, or its per-ampere columns) by one matrix
product. The public functions validate their arguments on every call and use the same pass.

Inputs are validated: radius must be positive and finite, axis non-zero and finite, current and
turns finite (turns > 0), points finite and not on the wire (within 1e-12 radius of it).
"""
from __future__ import annotations

import math

import numpy as np
from scipy.special import ellipe, ellipkm1

from .constants import MU0

__all__ = [
    "loop_field",
    "loop_field_gradient",
    "loop_field_and_gradient",
    "loop_moment",
    "loops_field_and_gradient",
    "LoopSet",
    "compiled_kernel",
]

# Relative distance to the wire (in units of the radius) below which a point counts as "on" it.
_WIRE_TOL = 1e-12
# w below which the hypergeometric series is used, and its number of terms (truncation < 1e-16).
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
    return np.array([h0, h1, h2])


# Series coefficients of H, H', H'' (lowest order first) as a (3, n) matrix: [H; H'; H''] = C @ w^k.
_SERIES = _series_coefficients(_N_SERIES)
_POWERS = np.arange(_N_SERIES, dtype=float)[:, None]

# Polynomial coefficients of the six dimensionless outputs [P, Bz, Q, R1, R2, T] in H, H', H''
# (the formulas of the module docstring expanded): output o = pref_o * sum_k alpha_ok H^(k),
# alpha_ok = sum_j MONO_j * _ALPHA[j, 3 o + k] with the monomials (us = rho~^2/s, zs = z~^2/s,
# v = 1/s, w, c = 1 - 2 us)
#   1, us, zs, w, w c, c v, w c v, w zs, w^2 zs, w us, c v us, w c^2 v, w^2 c
# and prefactors z s^-5/2, s^-3/2, z s^-7/2, s^-5/2, s^-5/2, z s^-5/2.
_MONO = ("1", "us", "zs", "w", "wc", "cv", "wcv", "wzs", "wwzs", "wus", "cvus", "wccv", "wwc")
_TERMS = {  # (output, derivative order): {monomial: coefficient}
    ("P", 0): {"1": 3.0}, ("P", 1): {"w": 4.0},
    ("Bz", 0): {"1": 2.0, "us": -3.0}, ("Bz", 1): {"wc": 2.0},
    ("Q", 0): {"1": -15.0}, ("Q", 1): {"w": -20.0, "cv": 56.0}, ("Q", 2): {"wcv": 32.0},
    ("R1", 0): {"1": 3.0, "zs": -15.0}, ("R1", 1): {"w": 4.0, "wzs": -48.0}, ("R1", 2): {"wwzs": -16.0},
    ("R2", 0): {"1": -12.0, "us": 15.0},
    ("R2", 1): {"wc": -6.0, "cv": 32.0, "cvus": -56.0, "w": -8.0, "wus": 8.0}, ("R2", 2): {"wccv": 16.0},
    ("T", 0): {"1": -6.0, "us": 15.0}, ("T", 1): {"wc": -6.0, "w": -16.0, "wus": 36.0}, ("T", 2): {"wwc": -8.0},
}
_OUTPUTS = ("P", "Bz", "Q", "R1", "R2", "T")
_ALPHA = np.zeros((len(_MONO), 18))
for (_o, _k), _row in _TERMS.items():
    for _m, _v in _row.items():
        _ALPHA[_MONO.index(_m), 3 * _OUTPUTS.index(_o) + _k] = _v
_ALPHA_T = np.ascontiguousarray(_ALPHA.T)
_OVERFLOW = ("circular-loop field overflowed or is undefined at some points "
             "(check that points are not extremely close to the wire)")


def _hypergeometric_all(t, tc, w):
    """[H; H'; H''] (3, M) for w = t^2 and tc = 1 - t (computed stably by the caller): the series
    for w <= 0.3 (36 terms, truncation error < 1e-16), otherwise the elliptic-integral formulas of
    the module docstring; both branches over all elements, selected with np.where."""
    all_small = np.maximum.reduce(w) <= _W_SERIES
    small = None if all_small else w <= _W_SERIES
    HH = None
    if all_small or np.minimum.reduce(w) <= _W_SERIES:
        ws = w if all_small else np.minimum(w, _W_SERIES)
        HH = _SERIES @ (ws ** _POWERS)  # (3, n) @ (n, M)
        if all_small:
            return HH
    # Elliptic-integral branch; elements of the series branch are clipped to harmless values.
    if HH is not None:
        t = np.maximum(t, 0.5)
        tc = np.minimum(tc, 0.5)
        w = t * t
    opt = 1.0 + t
    io = 1.0 / opt
    m = 2.0 * t * io
    p = tc * io  # 1 - m, exact from the geometry (no cancellation near the wire)
    K = ellipkm1(p)
    E = ellipe(m)
    it = 1.0 / t
    it2 = it * it
    sq = np.sqrt(opt)
    Hb = (4.0 / math.pi) * sq * ((2.0 - m) * K - 2.0 * E) * it2
    dN_dm = (E - p * K) / (2.0 * p)
    dH_dt = Hb * (0.5 * io - 2.0 * it) + (8.0 / math.pi) * io / sq * dN_dm * it2
    H1b = 0.5 * dH_dt * it
    H2b = ((15.0 / 16.0) * Hb - (2.0 - 3.0 * w) * H1b) / (w * tc * opt)
    big = np.stack((Hb, H1b, H2b))
    return big if HH is None else np.where(small, HH, big)


def _check_points(points):
    """Points as a float (N, 3) array; raises ValueError for another shape or non-finite rows."""
    x = np.asarray(points, dtype=float)
    if x.ndim == 1:
        x = x.reshape(1, -1)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3) or (3,), got {np.shape(points)}")
    if not math.isfinite(np.add.reduce(x, axis=None)):
        bad = np.flatnonzero(~np.all(np.isfinite(x), axis=1))
        if bad.size:
            raise ValueError(f"points must be finite: rows {bad[:5].tolist()} contain NaN or inf")
    return x


class LoopSet:
    """L circular loops (validated once) evaluated together at N points, for repeated evaluation.

    ``LoopSet(centers (L, 3) m, axes (L, 3), radii (L,) m)``; :meth:`combine` returns the fields
    of K weighted sums of the loops: B_k = sum_l S[k, l] b_l, G_k = sum_l S[k, l] G_l, where
    b_l, G_l are the field (T) and gradient (T/m) of loop l carrying 1 A-turn (the formulas of the
    module docstring, every loop-point pair in one vectorised pass). Linear superposition: a
    coil set's total field at its currents is S = (A-turns of each loop) as one row; its
    per-ampere columns are one row per coil.
    """

    def __init__(self, centers, axes, radii):
        c = np.asarray(centers, dtype=float).reshape(-1, 3)
        n = np.asarray(axes, dtype=float).reshape(-1, 3)
        a = np.asarray(radii, dtype=float).reshape(-1)
        L = c.shape[0]
        if not (n.shape[0] == a.shape[0] == L) or L == 0:
            raise ValueError(f"LoopSet: centers and axes must be (L, 3) and radii (L,) with L >= 1, got "
                             f"{np.shape(centers)}, {np.shape(axes)}, {np.shape(radii)}")
        if not (np.all(np.isfinite(c)) and np.all(np.isfinite(n))):
            raise ValueError("LoopSet: centers and axes must be finite (NaN or inf found)")
        if not np.all(np.isfinite(a) & (a > 0)):
            raise ValueError(f"LoopSet: radii must be positive lengths in m, got {a.tolist()}")
        nn = np.linalg.norm(n, axis=1)
        if not np.all(nn > 0):
            raise ValueError("LoopSet: axes must be non-zero")
        self._setup(c, n / nn[:, None], a)

    @classmethod
    def _trusted(cls, centers, unit_axes, radii):
        """A LoopSet from already validated (L, 3), unit (L, 3) and (L,) float arrays."""
        self = cls.__new__(cls)
        self._setup(centers, unit_axes, radii)
        return self

    def _setup(self, c, n, a):
        # own writable C-contiguous float copies (the compiled kernel's argument types)
        c, n, a = (np.array(v, dtype=float, order="C") for v in (c, n, a))
        self.centers, self.axes, self.radii = c, n, a
        self.n_loops = c.shape[0]
        self._a3 = a[:, None, None]
        self._n_col = n[:, :, None]  # (L, 3, 1)
        self._n_row = n[:, None, :]  # (L, 1, 3)
        self._eye_t = (np.eye(3) - n[:, :, None] * n[:, None, :])[:, None]  # (L, 1, 3, 3)
        self.kB = MU0 / (4.0 * a)  # field unit per A-turn, mu0 / (4 a)
        self.kG = self.kB / a

    def _dimensionless(self, x):
        """Per loop-point pair (L, N): V = [x_perp~; n] (L, N, 2, 3) and [P, Bz, Q, R1, R2, T] (6, L N)
        (the quantities of the module docstring, in units of mu0 I/(4a) and mu0 I/(4a^2))."""
        L, N = self.n_loops, x.shape[0]
        M = L * N
        r = x[None] - self.centers[:, None]
        r /= self._a3  # (L, N, 3), lengths in units of the radius
        z = r @ self._n_col  # (L, N, 1)
        V = np.empty((L, N, 2, 3))
        xp = V[:, :, 0]
        np.multiply(z, self._n_row, out=xp)
        np.subtract(r, xp, out=xp)
        V[:, :, 1] = self._n_row
        z = z.reshape(M)
        u = np.add.reduce(xp * xp, axis=-1).reshape(M)  # rho~^2
        zz = z * z
        s = u + zz
        s += 1.0
        v = 1.0 / s
        rho = np.sqrt(u)
        t = rho * v
        t *= 2.0
        q = 1.0 - rho
        q *= q
        q += zz  # s (1 - t), without cancellation near the wire
        if np.minimum.reduce(q) < _WIRE_TOL**2:
            raise _OnWire(np.flatnonzero(q < _WIRE_TOL**2))
        tc = q * v
        w = t * t
        HH = _hypergeometric_all(t, tc, w)  # (3, M): H, H', H''
        mono = np.empty((_ALPHA.shape[0], M))  # the monomials listed at _MONO
        mono[0] = 1.0
        us = np.multiply(u, v, out=mono[1])
        zs = np.multiply(zz, v, out=mono[2])
        mono[3] = w
        c = 1.0 - 2.0 * us
        wc = np.multiply(w, c, out=mono[4])
        cv = np.multiply(c, v, out=mono[5])
        np.multiply(wc, v, out=mono[6])
        wzs = np.multiply(w, zs, out=mono[7])
        np.multiply(w, wzs, out=mono[8])
        np.multiply(w, us, out=mono[9])
        np.multiply(cv, us, out=mono[10])
        np.multiply(wc, cv, out=mono[11])
        np.multiply(w, wc, out=mono[12])
        alpha = (_ALPHA_T @ mono).reshape(6, 3, M)
        alpha *= HH
        out = np.add.reduce(alpha, axis=1)  # (6, M)
        pref = np.empty((6, M))  # z s^-5/2, s^-3/2, z s^-7/2, s^-5/2, s^-5/2, z s^-5/2
        s32 = np.multiply(v, np.sqrt(v), out=pref[1])
        s52 = np.multiply(s32, v, out=pref[3])
        pref[4] = s52
        zs52 = np.multiply(z, s52, out=pref[0])
        pref[5] = zs52
        np.multiply(zs52, v, out=pref[2])
        out *= pref
        return V, out

    def combine(self, points, S, want_gradient=True):
        """(B (K, N, 3) T, G (K, N, 3, 3) T/m or None) of K weighted loop sums; S (K, L) in A-turns.

        Points are checked (shape (N, 3), finite, not on a wire). Evaluated by the compiled kernel
        of ``loop_kernel`` (the same formulas, a few us for a coil set at one point) when numba is
        available, else by :meth:`combine_numpy`."""
        kernel = compiled_kernel()
        if kernel is None:
            return self.combine_numpy(points, S, want_gradient)
        x = np.asarray(points, dtype=float)
        if x.ndim == 1:
            x = x.reshape(1, -1)
        if x.ndim != 2 or x.shape[1] != 3:
            x = _check_points(points)  # raises for the shape
        W = np.asarray(S, dtype=float)
        if W.ndim != 2 or W.shape[1] != self.n_loops:
            raise ValueError(f"LoopSet.combine: weights must have shape (K, {self.n_loops}), got {W.shape}")
        # writable C-contiguous arrays: the argument types the kernel was compiled for
        W = W if W.flags.c_contiguous and W.flags.writeable else np.array(W, order="C")
        x = x if x.flags.c_contiguous and x.flags.writeable else np.array(x, order="C")
        status, B, G = kernel.combine(self.centers, self.axes, self.radii, W, x, bool(want_gradient))
        if status != kernel.OK:
            if status == kernel.NOT_FINITE:
                _check_points(x)  # raises with the offending rows
            if status == kernel.OVERFLOW:
                raise ValueError(_OVERFLOW)
            flat = np.flatnonzero(self._on_wire_mask(x))
            on_wire = _OnWire(flat if flat.size else [status])
            raise ValueError(f"circular-loop field is singular on the wire: {on_wire.where(self, x)}")
        return B, G

    def _on_wire_mask(self, x):
        """(L N,) True for the loop-point pairs within the wire tolerance (for the error message)."""
        r = (x[None] - self.centers[:, None]) / self._a3
        z = (r @ self._n_col)[..., 0]
        rho = np.sqrt(np.maximum(np.add.reduce(r * r, axis=-1) - z * z, 0.0))
        return ((1.0 - rho) ** 2 + z * z).reshape(-1) < _WIRE_TOL**2

    def combine_numpy(self, points, S, want_gradient=True):
        """:meth:`combine` by the vectorised numpy pass (scipy's elliptic integrals): the
        fallback without numba and the compiled kernel's test oracle."""
        x = _check_points(points)
        try:
            V, out = self._dimensionless(x)
        except _OnWire as exc:
            raise ValueError(f"circular-loop field is singular on the wire: {exc.where(self, x)}") from None
        L, N = self.n_loops, x.shape[0]
        K = len(S)
        # B = kB (P x_perp + Bz n) = kB V^T [P, Bz];  G = kG (P (I - n n^T) + V^T [[Q, R1], [R2, T]] V).
        # The weighted sums are products then sums (not a matrix product, which may fuse multiply-adds):
        # the fields of symmetric loops then cancel exactly where they cancel in exact arithmetic.
        ot = out.T.reshape(L, N, 6)
        Vt = V.swapaxes(-1, -2)
        Bl = Vt @ ot[..., :2, None]  # (L, N, 3, 1)
        B = np.add.reduce((S * self.kB)[:, :, None] * Bl.reshape(L, N * 3), axis=1).reshape(K, N, 3)
        if not math.isfinite(np.add.reduce(B, axis=None)):
            raise ValueError(_OVERFLOW)
        if not want_gradient:
            return B, None
        Gl = Vt @ (ot[..., 2:].reshape(L, N, 2, 2) @ V)
        Gl += ot[..., :1, None] * self._eye_t
        G = np.add.reduce((S * self.kG)[:, :, None] * Gl.reshape(L, N * 9), axis=1).reshape(K, N, 3, 3)
        if not math.isfinite(np.add.reduce(G, axis=None)):
            raise ValueError(_OVERFLOW)
        return B, G

    def per_loop(self, points, amp_turns):
        """Field (L, N, 3) and gradient (L, N, 3, 3) of each loop at its own A-turns (L,)."""
        return self.combine(points, np.diag(np.asarray(amp_turns, dtype=float).reshape(self.n_loops)))


_KERNEL = []


def compiled_kernel():
    """The ``loop_kernel`` module when its compiled kernel is available, else None (imported on
    first use, so that scenarios without coils do not import numba)."""
    if not _KERNEL:
        from . import loop_kernel

        if loop_kernel.KERNEL is not None:
            loop_kernel.warm_up()
        _KERNEL.append(loop_kernel if loop_kernel.KERNEL is not None else None)
    return _KERNEL[0]


class _OnWire(Exception):
    def __init__(self, flat):
        self.flat = flat

    def where(self, loops, x):
        N = x.shape[0]
        l, k = divmod(int(self.flat[0]), N)
        rows = sorted({int(f) % N for f in self.flat})[:5]
        return (f"points rows {rows} lie on the loop (radius {loops.radii[l]} m, center "
                f"{loops.centers[l].tolist()})")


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
    return c, n / norm, a, i * nt, _check_points(points)


def _evaluate(center, axis, radius, current, points, turns, want_field, want_gradient):
    c, n, a, ni, x = _validate(center, axis, radius, current, points, turns)
    B, G = LoopSet._trusted(c[None], n[None], np.array([a])).combine(x, [[ni]], want_gradient)
    return [arr[0] for arr, want in ((B, want_field), (G, want_gradient)) if want]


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
    return LoopSet._trusted(c, n / nn[:, None], a).per_loop(x, ni)

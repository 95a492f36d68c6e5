"""Compiled (numba) kernel of the circular-loop field and gradient: every loop-point pair in one
call, summed into K weighted loop sums (the hot path of ``LoopSet.combine``).

The formulas are those of ``magdrake.models.loop`` (its module docstring): dimensionless
P, B_z, Q, R1, R2, T from the hypergeometric function H = 2F1(3/4, 5/4; 2; w) and its first two
derivatives, summed as the same 36-term power series for w <= 0.3 and otherwise from the complete
elliptic integrals K(m), E(m). Here K and E come from the arithmetic-geometric mean (AGM; Abramowitz
& Stegun 17.6: K = pi / (2 AGM(1, sqrt(1 - m))), E = K (1 - sum_n 2^(n-1) c_n^2)), started from
sqrt(1 - m) with 1 - m computed without cancellation, so near the wire it is as accurate as
scipy's ``ellipkm1``; the numpy path of ``loop.py`` (scipy's Cephes polynomials) is an
independent formulation and the test oracle (tests/test_loop_kernel.py).

Why a compiled kernel: a capsule in coils evaluates 2-80 loops at one point every 1 ms step;
numpy's per-call overhead on such tiny arrays made this 150-500 us per step, the kernel takes a
few microseconds (docs/benchmarks.md).

Caching: ``@njit(cache=True)`` stores the machine code next to this file or in numba's per-user
cache directory; where no cache directory is writable (numba raises RuntimeError when the
decorator runs) the kernel is compiled in memory in each process instead (slower start-up, same
results). ``KERNEL`` is None if numba cannot be imported; ``LoopSet`` then uses its numpy path.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["KERNEL", "CACHED", "OK", "NOT_FINITE", "OVERFLOW", "ellip_ke", "combine", "warm_up"]

#: Status codes returned by the kernel (>= 0: the flat index l * N + n of a pair on the wire).
OK = -1
NOT_FINITE = -2
OVERFLOW = -3

_W_SERIES = 0.3
_N_SERIES = 36
_WIRE_TOL2 = 1e-24  # (1e-12 radius)^2, as loop._WIRE_TOL


def _series_table(n):
    """Coefficients (3, n) of H, H', H'' in powers of w (lowest order first)."""
    a, b, c = 0.75, 1.25, 2.0
    coef = [1.0]
    for k in range(n + 1):
        coef.append(coef[k] * (a + k) * (b + k) / ((c + k) * (k + 1)))
    h0 = [coef[k] for k in range(n)]
    h1 = [(k + 1) * coef[k + 1] for k in range(n)]
    h2 = [(k + 1) * (k + 2) * coef[k + 2] for k in range(n)]
    return np.array([h0, h1, h2])


_SERIES = _series_table(_N_SERIES)
# _SERIES_W_MAX[n]: the largest w at which n terms leave a tail below 1e-17 in H, H' and H''
# (terms of H'' are at most (k + 2)^2 w^k here); near the axis and far away w is tiny and a few
# terms do. A global array: numba compiles it in as a constant.
_SERIES_W_MAX = np.array([0.0] + [(1e-17 / (n + 2) ** 2) ** (1.0 / n) for n in range(1, _N_SERIES)])


def _jit(fn):
    """numba.njit with an on-disk cache where one is writable (else in memory); None without numba."""
    try:
        from numba import njit
    except ImportError:  # pragma: no cover - numba is a dependency; numpy path then
        return None
    global CACHED
    try:
        return njit(cache=True, nogil=True)(fn)
    except RuntimeError:  # numba found no writable cache directory: compile in each process
        CACHED = False
        return njit(cache=False, nogil=True)(fn)


#: False when numba found no writable cache directory (the kernel is then compiled in memory).
CACHED = True


def _py_ellip_ke(m, pm):
    """Complete elliptic integrals (K(m), E(m)) for 0 <= m < 1 given m and pm = 1 - m (pass 1 - m
    computed without cancellation near m = 1), by the AGM (Abramowitz & Stegun 17.6.1-17.6.4):
    a_0 = 1, b_0 = sqrt(pm), c_0^2 = m; K = pi / (2 a_N), E = K (1 - sum_n 2^(n-1) c_n^2)."""
    ga = 1.0
    gb = math.sqrt(pm)
    acc = 0.5 * m
    pw = 1.0
    for _ in range(40):
        gc = 0.5 * (ga - gb)
        an = 0.5 * (ga + gb)
        gb = math.sqrt(ga * gb)
        ga = an
        acc += pw * gc * gc
        pw *= 2.0
        if gc <= 1e-17 * ga:
            break
    Kc = 0.5 * math.pi / ga
    return Kc, Kc * (1.0 - acc)


ellip_ke = _jit(_py_ellip_ke) or _py_ellip_ke


def _py_combine(centers, axes, radii, S, x, want_gradient, B, G, series):  # pragma: no cover - compiled
    """B (K, N, 3) and G (K, N, 3, 3) (zeroed by the caller) += sum_l S[k, l] (field, gradient of
    loop l at 1 A-turn) at points x (N, 3). Returns OK, NOT_FINITE (a point has NaN/inf), OVERFLOW
    (a result is not finite) or the flat index l * N + n of the first pair on the wire."""
    L = centers.shape[0]
    N = x.shape[0]
    K = S.shape[0]
    for n in range(N):
        for i in range(3):
            if not math.isfinite(x[n, i]):
                return NOT_FINITE
    ns = series.shape[1]
    four_pi = 4.0 / math.pi
    eight_pi = 8.0 / math.pi
    for l in range(L):
        a = radii[l]
        ia = 1.0 / a
        n0 = axes[l, 0]
        n1 = axes[l, 1]
        n2 = axes[l, 2]
        kB = 1.25663706127e-6 / (4.0 * a)  # MU0 / (4 a), as loop.LoopSet
        kG = kB / a
        for p in range(N):
            r0 = (x[p, 0] - centers[l, 0]) * ia
            r1 = (x[p, 1] - centers[l, 1]) * ia
            r2 = (x[p, 2] - centers[l, 2]) * ia
            z = r0 * n0 + r1 * n1 + r2 * n2
            x0 = r0 - z * n0
            x1 = r1 - z * n1
            x2 = r2 - z * n2
            u = x0 * x0 + x1 * x1 + x2 * x2
            zz = z * z
            s = u + zz + 1.0
            v = 1.0 / s
            rho = math.sqrt(u)
            t = 2.0 * rho * v
            q = (1.0 - rho) * (1.0 - rho) + zz  # s (1 - t), no cancellation near the wire
            if q < _WIRE_TOL2:
                return l * N + p
            tc = q * v
            w = t * t
            if w <= _W_SERIES:
                nt = 1  # terms needed at this w (all ns = 36 at the switch)
                while nt < ns and w > _SERIES_W_MAX[nt]:
                    nt += 1
                H = series[0, nt - 1]
                H1 = series[1, nt - 1]
                H2 = series[2, nt - 1]
                for k in range(nt - 2, -1, -1):
                    H = H * w + series[0, k]
                    H1 = H1 * w + series[1, k]
                    H2 = H2 * w + series[2, k]
            else:
                opt = 1.0 + t
                io = 1.0 / opt
                m = 2.0 * t * io
                pm = tc * io  # 1 - m, exact from the geometry
                Kc, Ec = ellip_ke(m, pm)
                it = 1.0 / t
                it2 = it * it
                sq = math.sqrt(opt)
                H = four_pi * sq * ((2.0 - m) * Kc - 2.0 * Ec) * it2
                dN_dm = (Ec - pm * Kc) / (2.0 * pm)
                dH_dt = H * (0.5 * io - 2.0 * it) + eight_pi * io / sq * dN_dm * it2
                H1 = 0.5 * dH_dt * it
                H2 = ((15.0 / 16.0) * H - (2.0 - 3.0 * w) * H1) / (w * tc * opt)
            us = u * v
            zs = zz * v
            c = 1.0 - 2.0 * us
            s32 = v * math.sqrt(v)
            s52 = s32 * v
            zs52 = z * s52
            g = 3.0 * H + 4.0 * w * H1
            e = (2.0 - 3.0 * us) * H + 2.0 * w * c * H1
            P = zs52 * g
            Bz = s32 * e
            # field of loop l per A-turn
            b0 = kB * (P * x0 + Bz * n0)
            b1 = kB * (P * x1 + Bz * n1)
            b2 = kB * (P * x2 + Bz * n2)
            for k in range(K):
                wk = S[k, l]
                B[k, p, 0] += wk * b0
                B[k, p, 1] += wk * b1
                B[k, p, 2] += wk * b2
            if not want_gradient:
                continue
            cv = c * v
            Q = zs52 * v * (-15.0 * H + (-20.0 * w + 56.0 * cv) * H1 + 32.0 * w * cv * H2)
            R1 = s52 * ((3.0 - 15.0 * zs) * H + (4.0 * w - 48.0 * w * zs) * H1 - 16.0 * w * w * zs * H2)
            R2 = s52 * ((-12.0 + 15.0 * us) * H
                        + (-6.0 * w * c + 32.0 * cv - 56.0 * cv * us - 8.0 * w + 8.0 * w * us) * H1
                        + 16.0 * w * c * cv * H2)
            T = zs52 * ((-6.0 + 15.0 * us) * H + (-6.0 * w * c - 16.0 * w + 36.0 * w * us) * H1
                        - 8.0 * w * w * c * H2)
            # G = P (I - n n^T) + Q xp xp^T + R1 xp n^T + R2 n xp^T + T n n^T, per A-turn
            xp = (x0, x1, x2)
            nv = (n0, n1, n2)
            for i in range(3):
                for j in range(3):
                    nn = nv[i] * nv[j]
                    gij = Q * xp[i] * xp[j] + R1 * xp[i] * nv[j] + R2 * nv[i] * xp[j] + T * nn
                    gij += P * ((1.0 if i == j else 0.0) - nn)
                    gij *= kG
                    for k in range(K):
                        G[k, p, i, j] += S[k, l] * gij
    for k in range(K):
        for p in range(N):
            for i in range(3):
                if not math.isfinite(B[k, p, i]):
                    return OVERFLOW
                if want_gradient:
                    for j in range(3):
                        if not math.isfinite(G[k, p, i, j]):
                            return OVERFLOW
    return OK


KERNEL = _jit(_py_combine)


def combine(centers, axes, radii, S, x, want_gradient):
    """Run the kernel: (status, B (K, N, 3), G (K, N, 3, 3) or None). Arrays must be float64 and
    C-contiguous (``LoopSet`` ensures it)."""
    K, N = S.shape[0], x.shape[0]
    B = np.zeros((K, N, 3))
    G = np.zeros((K, N, 3, 3)) if want_gradient else np.zeros((1, 1, 3, 3))
    status = KERNEL(centers, axes, radii, S, x, want_gradient, B, G, _SERIES)
    return status, B, (G if want_gradient else None)


def warm_up():
    """Load (or compile) the kernel's machine code now, with the argument types every caller
    uses (float64 C-contiguous writable arrays), so that the first simulation step does not
    pay for it: ``loop.compiled_kernel`` calls this on first use, i.e. while a scenario builds."""
    combine(np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]]), np.ones(1), np.ones((1, 1)), np.array([[0.5, 0.0, 0.1]]),
            True)

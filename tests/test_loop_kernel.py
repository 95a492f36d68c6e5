"""The compiled loop kernel (models/loop_kernel.py) against independent references, in every regime
of the formula: near the axis and the centre, near the wire, the far field, and either side of
the series/elliptic switch (w = 0.3).

References:
- ``LoopSet.combine_numpy``: the numpy pass, with scipy's (Cephes) elliptic integrals instead of
  the kernel's AGM and the series summed as a matrix product instead of Horner's rule;
- Biot-Savart quadrature of the field and of its gradient (scipy.integrate.quad on the wire),
  which shares nothing with either;
- scipy.special.ellipkm1 / ellipe for the kernel's elliptic integrals.
"""
import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import IntegrationWarning, quad
from scipy.special import ellipe, ellipkm1

from magdrake.models import loop_kernel
from magdrake.models.constants import MU0
from magdrake.models.loop import LoopSet

pytestmark = pytest.mark.skipif(loop_kernel.KERNEL is None, reason="numba not available")

A = 0.04
C = np.array([0.02, -0.01, 0.05])
N_AX = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])


def frame(n):
    e1 = np.cross(n, [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(n, e1)


def pts_rho_z(rho, z, phi):
    e1, e2 = frame(N_AX)
    rho, z, phi = np.broadcast_arrays(np.asarray(rho, float), np.asarray(z, float), np.asarray(phi, float))
    return C + np.outer(z, N_AX) + np.outer(rho * np.cos(phi), e1) + np.outer(rho * np.sin(phi), e2)


def w_of(rho_a, z_a):
    s = 1.0 + rho_a**2 + z_a**2
    return (2.0 * rho_a / s) ** 2


def rho_for_w(w, z_a):
    """rho/a < sqrt(1 + z^2) with w(rho, z) = w: 2 rho / (1 + z^2 + rho^2) = sqrt(w), the root
    inside the loop's radius."""
    t = np.sqrt(w)
    b = 1.0 + z_a**2
    return (1.0 - np.sqrt(1.0 - t * t * b)) / t


REGIMES = {
    # rho/a, z/a
    "near axis and centre": (np.array([0.0, 1e-12, 1e-8, 1e-4, 1e-2, 0.0, 1e-6, 0.0]),
                             np.array([0.0, 0.0, 0.3, -2.0, 0.5, 1e-9, -1e-3, 4.0])),
    "near the wire": (1.0 + np.array([1e-10, -1e-10, 1e-7, -3e-6, 1e-4, -1e-3, 0.0, 0.0, 2e-2]),
                      np.array([0.0, 0.0, 1e-7, 2e-6, -1e-4, 1e-3, 1e-9, -1e-5, 1e-2])),
    "far field": (np.array([10.0, 0.0, 700.0, 3e4, 1e5, 2e3]), np.array([-10.0, 1e3, 700.0, 1e4, 0.0, -1e6])),
}
# either side of the switch, close to it and a little further, at several heights
_z = np.array([0.0, 0.1, 0.3, -0.25, 0.05, 0.0])
_w = 0.3 * (1.0 + np.array([-1e-12, 1e-12, -1e-6, 1e-6, -1e-3, 1e-3]))
REGIMES["series/elliptic switch"] = (rho_for_w(_w, _z), _z)


def test_switch_points_straddle_w_03():
    rho, z = REGIMES["series/elliptic switch"]
    w = w_of(rho, z)
    np.testing.assert_allclose(w, _w, rtol=1e-9)
    assert np.any(w <= 0.3) and np.any(w > 0.3)


def test_elliptic_integrals_match_scipy():
    # the elliptic branch has m = 2t/(1+t) in (0.708, 1); 1 - m down to 1e-24 (1e-12 a from the wire)
    pm = np.concatenate([np.logspace(-24, np.log10(0.3), 400), [0.2919, 0.25, 1e-300]])
    m = 1.0 - pm
    K = np.array([loop_kernel.ellip_ke(a, b)[0] for a, b in zip(m, pm)])
    E = np.array([loop_kernel.ellip_ke(a, b)[1] for a, b in zip(m, pm)])
    np.testing.assert_allclose(K, ellipkm1(pm), rtol=2e-15, atol=0)
    # E = K (1 - sum): the sum's rounding is amplified by K (<= 350 here)
    np.testing.assert_allclose(E, ellipe(m), rtol=1e-13, atol=0)
    np.testing.assert_allclose(E[:-1], ellipe(m[:-1]), rtol=2e-14, atol=0)


def _loops():
    # the test loop, a second one offset and tilted, and one far away with another radius
    n2 = np.array([0.0, 0.6, 0.8])
    return LoopSet(np.array([C, C + [0.01, 0.0, -0.02], C + [1.0, -2.0, 0.5]]),
                   np.array([N_AX, n2, [1.0, 0.0, 0.0]]), np.array([A, 0.7 * A, 0.3]))


def gradient_scale(G, x, current=1.0):
    """Per-point scale of gradient errors: max(|G|, mu0 I a^2 / (a^2 + r^2)^2), the gradient's
    natural size near (mu0 I / a^2) and far from the loop (G vanishes at the centre)."""
    r2 = np.sum((x - C) ** 2, axis=1)
    return np.maximum(np.abs(G).max(axis=(-1, -2)), MU0 * abs(current) * A**2 / (A**2 + r2) ** 2)


def wire_conditioning(rho, z):
    """1 + a/d with d the distance to the wire: a point's coordinates carry a rounding of about
    eps a, so near the wire the field itself is known to eps a/d relative only (B ~ 1/d); both
    implementations see that rounding differently."""
    return 1.0 + 1.0 / np.hypot(rho - 1.0, z)


@pytest.mark.parametrize("regime", list(REGIMES))
def test_kernel_matches_numpy_pass(regime):
    rho, z = REGIMES[regime]
    phi = np.linspace(0.0, 6.0, rho.size)
    x = pts_rho_z(A * rho, A * z, phi)
    tol = 1e-13 + 4 * np.finfo(float).eps * wire_conditioning(rho, z)
    ls = LoopSet(C[None], N_AX[None], np.array([A]))
    for S in ([[1.0]], [[-3.0], [250.0]]):
        B, G = ls.combine(x, S)
        B0, G0 = ls.combine_numpy(x, S)
        for k, wk in enumerate(np.abs(S)[:, 0]):
            assert np.all(np.linalg.norm(B[k] - B0[k], axis=-1) / np.linalg.norm(B0[k], axis=-1) < tol)
            assert np.all(np.abs(G[k] - G0[k]).max(axis=(-1, -2)) / gradient_scale(G0[k], x, wk) < tol)
        Bf, Gf = ls.combine(x, S, want_gradient=False)
        assert Gf is None and np.array_equal(Bf, B)
    # several loops and weighted sums at once (the regime's points at least 1e-3 a from the wire)
    ls3 = _loops()
    S = np.array([[1.0, -2.0, 0.5], [0.0, 3.0, 0.0]])
    xs = x[wire_conditioning(rho, z) < 1e3]
    B, G = ls3.combine(xs, S)
    B0, G0 = ls3.combine_numpy(xs, S)
    for k in range(2):
        Bs = np.linalg.norm(B0[k], axis=-1)
        Gs = np.abs(G0[k]).max(axis=(-1, -2))
        assert np.all(np.linalg.norm(B[k] - B0[k], axis=-1) <= 1e-12 * Bs)
        assert np.all(np.abs(G[k] - G0[k]).max(axis=(-1, -2)) <= 1e-12 * Gs)


def _biot_savart(x, current=1.0):
    """Field (3,) and gradient (3, 3) of loop (C, N_AX, A) at x by quadrature over the wire."""
    e1, e2 = frame(N_AX)
    phi0 = np.arctan2((x - C) @ e2, (x - C) @ e1)

    def parts(ph):
        xp = C + A * (np.cos(ph) * e1 + np.sin(ph) * e2)
        dl = A * (-np.sin(ph) * e1 + np.cos(ph) * e2)
        R = x - xp
        r = np.linalg.norm(R)
        b = np.cross(dl, R) / r**3
        g = np.stack([np.cross(dl, e) for e in np.eye(3)], axis=1) / r**3 - 3.0 * np.outer(np.cross(dl, R), R) / r**5
        return np.concatenate([b, g.ravel()])

    # epsrel 1e-13 is near the limit of double precision: where the integrand cancels (components
    # that vanish by symmetry near the axis, the far field, some gradient entries) quad warns that
    # it cannot certify it. The test's tolerance allows for that cancellation (2e-13 (1 + a/d + r/a),
    # on whole vectors and matrices); a reference that really missed would fail the test, not pass it.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IntegrationWarning)
        out = np.array([quad(lambda ph, k=k: parts(ph)[k], phi0 - np.pi, phi0 + np.pi, points=[phi0],
                             epsabs=0, epsrel=1e-13, limit=500)[0] for k in range(12)])
    out *= MU0 * current / (4.0 * np.pi)
    return out[:3], out[3:].reshape(3, 3)


@pytest.mark.parametrize("regime", list(REGIMES))
def test_kernel_matches_biot_savart_quadrature(regime):
    rho, z = REGIMES[regime]
    # quadrature resolves wire distances down to 1e-3 a; far away its integrand cancels to r/a
    r = np.hypot(rho, z)
    keep = (np.hypot(rho - 1.0, z) > 1e-3) & (r <= 1e3)
    x = pts_rho_z(A * rho[keep], A * z[keep], np.linspace(0.3, 5.0, keep.sum()))
    B, G = LoopSet(C[None], N_AX[None], np.array([A])).combine(x, [[2.5]])
    scale = gradient_scale(G[0], x, 2.5)
    tol = 2e-13 * (wire_conditioning(rho, z) + r)[keep]
    for k in range(len(x)):
        b, g = _biot_savart(x[k], 2.5)
        assert np.linalg.norm(B[0, k] - b) < tol[k] * np.linalg.norm(b)
        assert np.abs(G[0, k] - g).max() < tol[k] * scale[k]


def test_kernel_rejects_points_on_the_wire_and_non_finite_points():
    ls = LoopSet(C[None], N_AX[None], np.array([A]))
    x = pts_rho_z(A * np.array([0.5, 1.0, 1.0]), A * np.array([0.0, 0.0, 0.0]), np.zeros(3))
    with pytest.raises(ValueError, match="singular on the wire"):
        ls.combine(x, [[1.0]])
    with pytest.raises(ValueError, match="finite"):
        ls.combine(np.array([[0.0, np.nan, 0.0]]), [[1.0]])
    with pytest.raises(ValueError, match="weights must have shape"):
        ls.combine(x[:1], [[1.0, 2.0]])


def test_kernel_works_without_a_writable_cache_directory(tmp_path):
    """No locator but a cache dir that cannot be created: numba raises at decoration, the module
    then compiles in memory; the results are the same as with the cached kernel."""
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(blocker / "cache"),
               NUMBA_CACHE_LOCATOR_CLASSES="_UserProvidedCacheLocator")
    code = ("import json; from magdrake.models import loop_kernel as k; "
            "from magdrake.models.loop import LoopSet; "
            "B, G = LoopSet([[0, 0, 0]], [[0, 0, 1]], [0.1]).combine([[0.02, 0.01, 0.03]], [[1.0]]); "
            "print(json.dumps([k.CACHED, B.ravel().tolist(), G.ravel().tolist()]))")
    root = Path(__file__).resolve().parents[1]
    env["PYTHONPATH"] = str(root) + os.pathsep + env.get("PYTHONPATH", "")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300,
                         cwd=root)
    assert out.returncode == 0, out.stderr
    cached, b, g = json.loads(out.stdout.strip().splitlines()[-1])
    assert cached is False and loop_kernel.CACHED is True
    B, G = LoopSet([[0, 0, 0]], [[0, 0, 1]], [0.1]).combine([[0.02, 0.01, 0.03]], [[1.0]])
    assert b == B.ravel().tolist() and g == G.ravel().tolist()


def test_one_compiled_signature_for_every_caller():
    """``compiled_kernel`` loads the kernel for the argument types that every caller passes
    (LoopSet copies or converts its inputs), so no evaluation during a run loads or compiles
    another specialisation (each costs 0.2-2 s)."""
    from magdrake.models.loop import compiled_kernel

    kernel = compiled_kernel()
    signatures = list(kernel.KERNEL.signatures)
    assert len(signatures) >= 1
    ls = LoopSet([[0.0, 0.0, 0.0]], [[0, 0, 2]], [0.1])  # integer lists
    ro = np.array([[0.01, 0.02, 0.03], [0.0, 0.0, 0.5]])
    ro.setflags(write=False)
    for x, S in (([0.01, 0.0, 0.0], [[1]]), (ro, np.ones((1, 1))), (ro[:, ::-1], np.ones((3, 1))[::2]),
                 (np.asfortranarray(np.ones((4, 3)) * 0.3), [[2.0]])):
        ls.combine(x, S)
        ls.combine(x, S, want_gradient=False)
    assert list(kernel.KERNEL.signatures) == signatures

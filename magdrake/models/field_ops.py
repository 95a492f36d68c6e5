"""Field-gradient bookkeeping and the magnetic wrench on a dipole (paper eqs. 7, 12-17).

Conventions (SI): field b in T, gradient matrix G in T/m with G[..., i, j] = dB_i/dx_j, moment m in
A*m^2, force in N, torque in N*m.

In a current-free region (div B = 0, curl B = 0, paper eq. 6) G is symmetric and traceless, so
five numbers determine it. The paper's field-derivative vector (eq. 7) is

    g = [dBx/dx, dBx/dy, dBx/dz, dBy/dy, dBy/dz].

The force on a point dipole is f = grad(m . B) (eq. 12), i.e. f_j = sum_i m_i dB_i/dx_j = (G^T m)_j.
The torque is tau = m x B (eq. 14). With a symmetric traceless G, f = M_G(m) g (eq. 13) and
tau = S(m) b (eq. 15), and [tau; f] = blockdiag(S, M_G) [b; g] (eq. 17).
"""
from __future__ import annotations

import numpy as np

__all__ = [
    "gradient_to_g5",
    "g5_to_gradient",
    "force_matrix",
    "torque_matrix",
    "wrench_matrix",
    "magnetic_wrench",
    "field_gradient_vector",
]


def _as_trailing(value, shape, name):
    a = np.asarray(value, dtype=float)
    if a.shape[a.ndim - len(shape) :] != shape or a.ndim < len(shape):
        raise ValueError(f"{name} must have shape (..., {', '.join(map(str, shape))}), got {a.shape}")
    return a


def gradient_to_g5(G):
    """Field-derivative vector g of eq. (7) from gradient matrices G (..., 3, 3) -> (..., 5).

    g = [G_xx, G_xy, G_xz, G_yy, G_yz] with G_ij = dB_i/dx_j. The remaining entries are implied by
    symmetry (curl B = 0) and zero trace (div B = 0); they are not checked here.
    """
    G = _as_trailing(G, (3, 3), "G")
    return np.stack(
        (G[..., 0, 0], G[..., 0, 1], G[..., 0, 2], G[..., 1, 1], G[..., 1, 2]), axis=-1
    )


def g5_to_gradient(g):
    """Symmetric traceless gradient matrix (..., 3, 3) from the eq. (7) vector g (..., 5).

    G = [[g0, g1, g2], [g1, g3, g4], [g2, g4, -g0 - g3]].
    """
    g = _as_trailing(g, (5,), "g")
    G = np.empty(g.shape[:-1] + (3, 3))
    G[..., 0, 0] = g[..., 0]
    G[..., 0, 1] = G[..., 1, 0] = g[..., 1]
    G[..., 0, 2] = G[..., 2, 0] = g[..., 2]
    G[..., 1, 1] = g[..., 3]
    G[..., 1, 2] = G[..., 2, 1] = g[..., 4]
    G[..., 2, 2] = -g[..., 0] - g[..., 3]
    return G


def force_matrix(moment):
    """M_G(m) of eq. (13), such that f = M_G(m) g for a symmetric traceless gradient.

    M_G = [[ mx,  my,  mz,   0,  0],
           [  0,  mx,   0,  my, mz],
           [-mz,   0,  mx, -mz, my]].

    moment (3,) -> (3, 5); (M, 3) -> (M, 3, 5).
    """
    m = _as_trailing(moment, (3,), "moment")
    mx, my, mz = m[..., 0], m[..., 1], m[..., 2]
    M = np.zeros(m.shape[:-1] + (3, 5))
    M[..., 0, 0] = mx
    M[..., 0, 1] = my
    M[..., 0, 2] = mz
    M[..., 1, 1] = mx
    M[..., 1, 3] = my
    M[..., 1, 4] = mz
    M[..., 2, 0] = -mz
    M[..., 2, 2] = mx
    M[..., 2, 3] = -mz
    M[..., 2, 4] = my
    return M


def torque_matrix(moment):
    """Skew matrix S(m) of eq. (15), such that tau = m x b = S(m) b.

    moment (3,) -> (3, 3); (M, 3) -> (M, 3, 3).
    """
    m = _as_trailing(moment, (3,), "moment")
    mx, my, mz = m[..., 0], m[..., 1], m[..., 2]
    S = np.zeros(m.shape[:-1] + (3, 3))
    S[..., 0, 1] = -mz
    S[..., 0, 2] = my
    S[..., 1, 0] = mz
    S[..., 1, 2] = -mx
    S[..., 2, 0] = -my
    S[..., 2, 1] = mx
    return S


def wrench_matrix(moment):
    """M_{tau,f}(m) = blockdiag(S(m), M_G(m)) of eq. (17): [tau; f] = M [b; g].

    moment (3,) -> (6, 8); (M, 3) -> (M, 6, 8). Rows: torque (3) then force (3); columns: field b
    (3) then the eq. (7) gradient vector g (5).
    """
    m = _as_trailing(moment, (3,), "moment")
    W = np.zeros(m.shape[:-1] + (6, 8))
    W[..., :3, :3] = torque_matrix(m)
    W[..., 3:, 3:] = force_matrix(m)
    return W


def field_gradient_vector(field, gradient):
    """Stack [b; g] (..., 8) from field (..., 3) and gradient matrices (..., 3, 3) (eqs. 7-8)."""
    b = _as_trailing(field, (3,), "field")
    g = gradient_to_g5(gradient)
    lead = np.broadcast_shapes(b.shape[:-1], g.shape[:-1])
    return np.concatenate(
        (np.broadcast_to(b, lead + (3,)), np.broadcast_to(g, lead + (5,))), axis=-1
    )


def magnetic_wrench(moment, field, gradient):
    """Torque and force on point dipoles in an external field (eqs. 12, 14).

    tau = m x B,   f = grad(m . B),  f_j = sum_i m_i dB_i/dx_j  (f = G^T m).

    The force uses the full gradient matrix and is exact for any G (it does not assume curl B = 0;
    for a current-free field G is symmetric and this equals M_G(m) g of eq. 13).

    moment (M, 3), field (M, 3), gradient (M, 3, 3) -> (torque (M, 3), force (M, 3)); single
    magnets (3,), (3,), (3, 3) -> ((3,), (3,)). Leading dimensions broadcast.
    """
    m = _as_trailing(moment, (3,), "moment")
    b = _as_trailing(field, (3,), "field")
    G = _as_trailing(gradient, (3, 3), "gradient")
    torque = np.cross(m, b)
    force = np.einsum("...i,...ij->...j", m, G)
    return torque, force

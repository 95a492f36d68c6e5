"""Derivatives of a dipole's field with respect to its pose: the field Hessian and the Jacobian
of field and gradient with respect to the magnet pose twist (for arm-carried magnets)."""
from __future__ import annotations

import numpy as np

from ..constants import MU0_4PI
from ..dipole import dipoles_field_and_gradient
from .targets import rows3, vec3


def dipole_field_hessian(moment, source_position, points):
    """Second spatial derivatives of the dipole field (derivative of eq. 5), analytic.

    H[k, i, j, l] = d^2 B_i / dx_j dx_l at point k (fully symmetric in i, j, l), with c = mu0/4pi,
    r = x - p, rho = |r|, mr = m . r:
      H_ijl = 3c/rho^5 (m_i d_jl + m_j d_il + m_l d_ij)
              - 15c/rho^7 [m_i r_j r_l + m_j r_i r_l + m_l r_i r_j + mr (d_ij r_l + d_il r_j + d_jl r_i)]
              + 105c mr r_i r_j r_l / rho^9.
    Returns (N, 3, 3, 3) in T/m^2.
    """
    m = vec3(moment, "moment")
    p = vec3(source_position, "source_position")
    x = rows3(points, "points")
    return _hessian(m, p, x)


def _hessian(m, p, x):
    """``dipole_field_hessian`` on validated inputs.  With the index-symmetric part
    P_ijl = a1 m_i d_jl - a2 (m_i r_j r_l + mr r_i d_jl) (symmetric in j, l), the formula above is
    H_ijl = P_ijl + P_jil + P_lij + a3 r_i r_j r_l."""
    r = x - p
    rho2 = np.einsum("ij,ij->i", r, r)
    if np.any(rho2 < 1e-24):
        raise ValueError("dipole_field_hessian is singular at the source position")
    mr = r @ m
    c = MU0_4PI
    inv2 = 1.0 / rho2
    a1 = 3 * c * inv2 * inv2 * np.sqrt(inv2)  # 3c / rho^5
    a2 = 5 * a1 * inv2  # 15c / rho^7
    a3 = 7 * a2 * mr * inv2  # 105 c mr / rho^9
    rr = r[:, :, None] * r[:, None, :]  # (N, 3, 3)
    P = -a2[:, None, None, None] * (m[None, :, None, None] * rr[:, None, :, :]
                                    + (mr[:, None] * r)[:, :, None, None] * _I3[None, None])
    P += a1[:, None, None, None] * (m[:, None, None] * _I3[None])[None]
    H = P + P.transpose(0, 2, 1, 3) + P.transpose(0, 2, 3, 1)
    H += (a3[:, None] * r)[:, :, None, None] * rr[:, None, :, :]
    return H


_I3 = np.eye(3)
# e_l x m = _CROSS_E[l] @ m (rows of the rotation generators)
_CROSS_E = np.array([[[0.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]],
                     [[0.0, 0.0, 1.0], [0.0, 0.0, 0.0], [-1.0, 0.0, 0.0]],
                     [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]]])


def magnet_pose_jacobian(magnet_position, magnet_moment, points):
    """Field, gradient and their derivatives wrt the magnet pose twist xi = [dtheta; dp].

    A small rotation dtheta of the magnet changes its moment by dm = dtheta x m (linear in m);
    a translation dp moves r = x - p by -dp. Hence (c = mu0/4pi, B_m(r) = c (3 r^ r^T - I)/|r|^3):
      db/dtheta = -B_m(r) S(m),   db/dp = -G,
      dG/dtheta_l = G(r; e_l x m),   dG_ij/dp_l = -H_ijl.
    Returns b (N, 3), G (N, 3, 3), db (N, 3, 6), dG (N, 3, 3, 6).
    """
    p = vec3(magnet_position, "magnet_position")
    m = vec3(magnet_moment, "magnet_moment")
    x = rows3(points, "points")
    # m and the three rotated moments e_l x m, all at p: one vectorised dipole evaluation.
    moments = np.vstack([m[None], _CROSS_E @ m])
    Bs, Gs = dipoles_field_and_gradient(moments, np.broadcast_to(p, (4, 3)), x)
    b, G = Bs[0], Gs[0]
    N = x.shape[0]
    db = np.empty((N, 3, 6))
    dG = np.empty((N, 3, 3, 6))
    db[:, :, :3] = np.moveaxis(Bs[1:], 0, -1)
    dG[:, :, :, :3] = np.moveaxis(Gs[1:], 0, -1)
    db[:, :, 3:] = -G
    dG[:, :, :, 3:] = -_hessian(m, p, x)
    return b, G, db, dG

"""Point-dipole field and field gradient (paper eqs. 4-5).

All functions are vectorised over N evaluation points given as an (N, 3) array (a single
point of shape (3,) is accepted and returned with a leading axis of 1). SI units: moment in
A*m^2, positions in m, field in T, gradient in T/m.
"""
from __future__ import annotations

import numpy as np

from .constants import MU0_4PI

__all__ = ["dipole_field", "dipole_field_gradient"]

# Distances below this (m) are treated as "at the source": the dipole field is singular there.
_MIN_DISTANCE = 1e-12


def _prepare(moment, source_position, points):
    m = np.asarray(moment, dtype=float)
    p0 = np.asarray(source_position, dtype=float)
    x = np.atleast_2d(np.asarray(points, dtype=float))
    if m.shape != (3,):
        raise ValueError(f"moment must have shape (3,), got {m.shape}")
    if p0.shape != (3,):
        raise ValueError(f"source_position must have shape (3,), got {p0.shape}")
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {np.shape(points)}")
    if not (np.all(np.isfinite(m)) and np.all(np.isfinite(p0))):
        raise ValueError("moment and source_position must be finite (got NaN or inf)")
    if not np.all(np.isfinite(x)):
        bad = np.flatnonzero(~np.all(np.isfinite(x), axis=1))
        raise ValueError(f"points must be finite: rows {bad[:5].tolist()} contain NaN or inf")
    r = x - p0
    d = np.sqrt(np.einsum("ij,ij->i", r, r))
    if np.any(d < _MIN_DISTANCE):
        bad = np.flatnonzero(d < _MIN_DISTANCE)
        raise ValueError(
            f"dipole field is singular at the source position: points rows {bad[:5].tolist()} "
            f"coincide with source_position {p0.tolist()}"
        )
    return m, r, d


def dipole_field(moment, source_position, points):
    """Field of a point dipole, eq. (4).

    B(r) = mu0/(4 pi) [3 (m.r) r / |r|^5 - m / |r|^3],  r = points - source_position.

    Returns an (N, 3) array in tesla.
    """
    m, r, d = _prepare(moment, source_position, points)
    inv_d = 1.0 / d
    inv_d3 = inv_d**3
    mr = r @ m
    return MU0_4PI * (3.0 * (mr * inv_d3 * inv_d * inv_d)[:, None] * r - inv_d3[:, None] * m)


def dipole_field_gradient(moment, source_position, points):
    """Spatial gradient of the dipole field, eq. (5), analytic.

    G[k, i, j] = dB_i/dx_j at point k
               = 3 mu0 / (4 pi |r|^4) [m r^T + r^ m^T + (r^.m)(I - 5 r^ r^^T)]_{ij},  r^ = r/|r|.

    The result is symmetric and traceless away from the source (curl B = 0, div B = 0).
    Returns an (N, 3, 3) array in T/m.
    """
    m, r, d = _prepare(moment, source_position, points)
    rh = r / d[:, None]
    rm = rh @ m
    scale = 3.0 * MU0_4PI / d**4
    G = (
        m[None, :, None] * rh[:, None, :]
        + rh[:, :, None] * m[None, None, :]
        + rm[:, None, None] * (np.eye(3)[None] - 5.0 * rh[:, :, None] * rh[:, None, :])
    )
    return scale[:, None, None] * G

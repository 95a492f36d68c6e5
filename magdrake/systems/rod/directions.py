"""Direction helpers of the rod control: angles between headings, bend directions."""
from __future__ import annotations

import math

import numpy as np

from ...models.pid import orientation_error
from ...models.vectors import cross3, unit_vector

__all__ = ["angle_deg", "bend_direction", "cross3", "orientation_error3"]


def orientation_error3(m, m_des) -> np.ndarray:
    """:func:`magdrake.models.pid.orientation_error` of one pair of 3-vectors, in scalar
    arithmetic (the same formula step by step: unit vectors, angle = atan2(|u x v|, u . v), the
    axis with its rounding along m removed); the general function handles non-finite or zero
    input and the near-parallel and antiparallel cases (|u x v| <= 1e-12)."""
    a0, a1, a2 = float(m[0]), float(m[1]), float(m[2])
    b0, b1, b2 = float(m_des[0]), float(m_des[1]), float(m_des[2])
    na = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    nb = math.sqrt(b0 * b0 + b1 * b1 + b2 * b2)
    if not (0.0 < na < math.inf and 0.0 < nb < math.inf):
        return orientation_error(m, m_des)
    u0, u1, u2 = a0 / na, a1 / na, a2 / na
    v0, v1, v2 = b0 / nb, b1 / nb, b2 / nb
    c = (u0 * v0 + u2 * v2) + u1 * v1  # the summation order of numpy's einsum for 3 terms
    x0, x1, x2 = u1 * v2 - u2 * v1, u2 * v0 - u0 * v2, u0 * v1 - u1 * v0
    s = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    if not s > 1e-12:
        return orientation_error(m, m_des)
    ang = math.atan2(s, c)
    d = (x0 * u0 + x2 * u2) + x1 * u1
    x0, x1, x2 = x0 - d * u0, x1 - d * u1, x2 - d * u2
    nx = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    r = s / nx if nx > 0 else 0.0
    k = ang / s
    return np.array([k * (x0 * r), k * (x1 * r), k * (x2 * r)])


def angle_deg(a, b) -> np.ndarray:
    """Angle between row vectors a and b (N, 3) or (3,), degrees, atan2(|a x b|, a . b)."""
    if np.ndim(a) == 1 and np.ndim(b) == 1 and len(a) == 3 and len(b) == 3:  # one pair: scalar arithmetic
        a0, a1, a2 = float(a[0]), float(a[1]), float(a[2])
        b0, b1, b2 = float(b[0]), float(b[1]), float(b[2])
        c = (a0 * b0 + a2 * b2) + a1 * b1  # numpy einsum's order for 3 terms
        x0, x1, x2 = a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0
        return np.degrees(np.array([math.atan2(math.sqrt(x0 * x0 + x1 * x1 + x2 * x2), c)]))
    a = np.atleast_2d(np.asarray(a, float))
    b = np.atleast_2d(np.asarray(b, float))
    c = np.einsum("ij,ij->i", a, b)
    s = np.linalg.norm(np.cross(a, b), axis=1)
    return np.degrees(np.arctan2(s, c))


def bend_direction(axis, bend_deg: float, plane_deg: float, basis=None) -> np.ndarray:
    """Unit direction at ``bend_deg`` from ``axis`` in the plane at ``plane_deg`` about it.

    d = cos(b) e0 + sin(b) (cos(p) e1 + sin(p) e2), with e0 = axis and (e1, e2) ``basis`` (two
    unit vectors normal to the axis; default: any right-handed pair).  Negative b bends the
    other way (bidirectional bending).
    """
    e0 = unit_vector(axis, "axis", dim=3, tol=1e-12)
    if basis is None:
        helper = np.eye(3)[int(np.argmin(np.abs(e0)))]
        e1 = unit_vector(np.cross(e0, np.cross(helper, e0)), "basis", dim=3, tol=1e-12)
        e2 = np.cross(e0, e1)
    else:
        e1, e2 = (np.asarray(b, float) for b in basis)
    b, p = math.radians(bend_deg), math.radians(plane_deg)
    return math.cos(b) * e0 + math.sin(b) * (math.cos(p) * e1 + math.sin(p) * e2)

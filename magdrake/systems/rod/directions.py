"""Direction helpers of the rod control: angles between headings, bend directions."""
from __future__ import annotations

import math

import numpy as np

from ...models.vectors import unit_vector

__all__ = ["angle_deg", "bend_direction", "cross3"]


def cross3(a, b) -> np.ndarray:
    """a x b of two 3-vectors: the same products and differences as ``np.cross`` (the same
    value), without its axis handling, which costs ten times the arithmetic for one pair."""
    a0, a1, a2 = float(a[0]), float(a[1]), float(a[2])
    b0, b1, b2 = float(b[0]), float(b[1]), float(b[2])
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def angle_deg(a, b) -> np.ndarray:
    """Angle between row vectors a and b (N, 3) or (3,), degrees, atan2(|a x b|, a . b)."""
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

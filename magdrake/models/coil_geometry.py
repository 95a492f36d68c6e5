"""Coil bodies as solid cylinders, and which of them intersect (a plausibility check of a layout).

A ``CoilBody`` is the solid cylinder a coil occupies: its winding's outer radius and its length
(core included), centred on the coil's centre along its axis (a flat coil, length 0, is taken as
1 mm thick). Two bodies intersect if a point of one's surface lies strictly inside the other:
for two convex solids one surface always does, unless they are disjoint. The surfaces are sampled
on a grid of spacing ``resolution``, so overlaps shallower than about resolution^2 / radius can be
missed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["CoilBody", "cylinder_surface_points", "penetration_depth", "overlapping_pairs"]

_MIN_LENGTH = 1e-3


@dataclass(frozen=True)
class CoilBody:
    """Solid cylinder: center (3,) m, axis (3,), radius m (outer), length m (0: 1 mm)."""

    center: np.ndarray
    axis: np.ndarray
    radius: float
    length: float

    def __post_init__(self):
        c, n = np.asarray(self.center, float), np.asarray(self.axis, float)
        if c.shape != (3,) or n.shape != (3,) or not np.linalg.norm(n) > 0:
            raise ValueError(f"CoilBody: center and axis must be (3,) vectors, axis non-zero; got {self.center!r}, {self.axis!r}")
        if not (math.isfinite(self.radius) and self.radius > 0 and math.isfinite(self.length) and self.length >= 0):
            raise ValueError(f"CoilBody: radius must be > 0 and length >= 0 (m), got {self.radius!r}, {self.length!r}")
        object.__setattr__(self, "center", c)
        object.__setattr__(self, "axis", n / np.linalg.norm(n))
        object.__setattr__(self, "length", max(float(self.length), _MIN_LENGTH))

    def frame(self):
        """Two unit vectors completing the axis to a right-handed frame (u, v, axis)."""
        n = self.axis
        a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        u = np.cross(n, a)
        u /= np.linalg.norm(u)
        return u, np.cross(n, u)


def cylinder_surface_points(body: CoilBody, resolution: float = 2e-3) -> np.ndarray:
    """Points (N, 3) on the body's surface (side and both end caps), about ``resolution`` apart."""
    u, v = body.frame()
    R, L = body.radius, body.length
    nt = max(int(math.ceil(2 * math.pi * R / resolution)), 8)
    th = np.linspace(0.0, 2 * math.pi, nt, endpoint=False)
    z = np.linspace(-L / 2, L / 2, max(int(math.ceil(L / resolution)) + 1, 2))
    ring = np.cos(th)[:, None] * u + np.sin(th)[:, None] * v  # (nt, 3)
    side = (R * ring[None, :, :] + z[:, None, None] * body.axis).reshape(-1, 3)
    caps = []
    for r in np.linspace(0.0, R, max(int(math.ceil(R / resolution)) + 1, 2))[:-1]:
        k = max(int(math.ceil(2 * math.pi * r / resolution)), 1)
        t = np.linspace(0.0, 2 * math.pi, k, endpoint=False)
        pts = r * (np.cos(t)[:, None] * u + np.sin(t)[:, None] * v)
        caps += [pts + L / 2 * body.axis, pts - L / 2 * body.axis]
    return body.center + np.concatenate([side] + caps)


def penetration_depth(body: CoilBody, points) -> np.ndarray:
    """Per point: how deep inside the body it lies (m): min(R - r, L/2 - |z|), <= 0 outside."""
    d = np.asarray(points, float) - body.center
    z = d @ body.axis
    r = np.linalg.norm(d - z[:, None] * body.axis, axis=1)
    return np.minimum(body.radius - r, body.length / 2 - np.abs(z))


def overlapping_pairs(bodies, resolution: float = 2e-3, tolerance: float = 1e-9):
    """[(i, j, depth m)] for the pairs of bodies that intersect, depth the deepest sampled
    surface point of one inside the other."""
    bodies = list(bodies)
    surf = [cylinder_surface_points(b, resolution) for b in bodies]
    out = []
    for i in range(len(bodies)):
        for j in range(i + 1, len(bodies)):
            # Bounding spheres first.
            reach = math.hypot(bodies[i].radius, bodies[i].length / 2) + math.hypot(bodies[j].radius, bodies[j].length / 2)
            if np.linalg.norm(bodies[i].center - bodies[j].center) >= reach:
                continue
            depth = max(float(np.max(penetration_depth(bodies[j], surf[i]))),
                        float(np.max(penetration_depth(bodies[i], surf[j]))))
            if depth > tolerance:
                out.append((i, j, depth))
    return out

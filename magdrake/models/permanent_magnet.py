"""Permanent magnet modelled as a point dipole (paper eqs. 4-5).

A uniformly magnetised body of volume V and remanence B_r (T) has magnetisation M = B_r / mu0 and
moment m = M V = B_r V / mu0 (A*m^2). Its external field is exactly that dipole for a sphere, and
tends to it far from any shape (relative error O((size/distance)^2) for a cylinder).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .constants import MU0
from .dipole import dipole_field, dipole_field_and_gradient, dipole_field_gradient
from .vectors import unit_vector

__all__ = ["PermanentMagnet", "cylinder_volume", "sphere_volume", "moment_from_remanence"]


def cylinder_volume(radius, length):
    """Volume pi r^2 L (m^3) of a cylinder of radius r (m) and length L (m)."""
    r, L = float(radius), float(length)
    if not (math.isfinite(r) and r > 0 and math.isfinite(L) and L > 0):
        raise ValueError(f"cylinder radius and length must be positive, got {radius!r}, {length!r}")
    return math.pi * r * r * L


def sphere_volume(radius):
    """Volume 4/3 pi r^3 (m^3) of a sphere of radius r (m)."""
    r = float(radius)
    if not (math.isfinite(r) and r > 0):
        raise ValueError(f"sphere radius must be positive, got {radius!r}")
    return 4.0 / 3.0 * math.pi * r**3


def moment_from_remanence(remanence, volume):
    """Dipole moment magnitude B_r V / mu0 (A*m^2) from remanence B_r (T) and volume V (m^3)."""
    br, v = float(remanence), float(volume)
    if not (math.isfinite(br) and br > 0):
        raise ValueError(f"remanence must be positive (T), got {remanence!r}")
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"volume must be positive (m^3), got {volume!r}")
    return br * v / MU0


@dataclass(frozen=True, eq=False)
class PermanentMagnet:
    """Point-dipole permanent magnet: position (3,) m and moment (3,) A*m^2."""

    position: np.ndarray
    moment: np.ndarray

    def __post_init__(self):
        p = np.asarray(self.position, dtype=float)
        m = np.asarray(self.moment, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError(f"PermanentMagnet.position must be a finite (3,) vector, got {self.position!r}")
        if m.shape != (3,) or not np.all(np.isfinite(m)):
            raise ValueError(f"PermanentMagnet.moment must be a finite (3,) vector, got {self.moment!r}")
        object.__setattr__(self, "position", p)
        object.__setattr__(self, "moment", m)

    @classmethod
    def from_magnitude(cls, position, magnitude, axis):
        """Magnet with moment magnitude (A*m^2) along axis (any non-zero length)."""
        mag = float(magnitude)
        if not (math.isfinite(mag) and mag >= 0):
            raise ValueError(f"magnitude must be finite and >= 0 (A*m^2), got {magnitude!r}")
        return cls(position, mag * unit_vector(axis, "axis"))

    @classmethod
    def from_remanence(cls, position, remanence, volume, axis):
        """Magnet of remanence B_r (T) and volume V (m^3) magnetised along axis: m = B_r V / mu0."""
        return cls(position, moment_from_remanence(remanence, volume) * unit_vector(axis, "axis"))

    @property
    def magnitude(self):
        """|m| in A*m^2."""
        return float(np.linalg.norm(self.moment))

    def moved(self, position=None, axis=None):
        """Copy at a new position and/or with the moment turned to a new axis (same magnitude)."""
        p = self.position if position is None else position
        m = self.moment if axis is None else self.magnitude * unit_vector(axis, "axis")
        return PermanentMagnet(p, m)

    def field(self, points):
        """Field (N, 3) in T at points (N, 3), eq. (4)."""
        return dipole_field(self.moment, self.position, points)

    def gradient(self, points):
        """Gradient (N, 3, 3) in T/m at points, eq. (5), G[k, i, j] = dB_i/dx_j."""
        return dipole_field_gradient(self.moment, self.position, points)

    def field_and_gradient(self, points):
        """(field (N, 3), gradient (N, 3, 3)) in one evaluation."""
        return dipole_field_and_gradient(self.moment, self.position, points)

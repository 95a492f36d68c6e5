"""Helmholtz and Maxwell coil pairs, and a 3-axis Helmholtz-Maxwell system (paper eqs. 10-11).

Exact pairs are two coaxial thin loops (``magdrake.models.loop``) of radius R and N turns each,
centred at ``center +- (separation/2) axis``:

* Helmholtz: separation R, same current sense. Centre field (exact, from the on-axis formula
  B_z(z) = mu0 N I R^2 / (2 (R^2 + z^2)^(3/2)) summed over both loops):
      B_0 = (4/5)^(3/2) mu0 N I / R ~= 0.71554 mu0 N I / R   (paper eq. 10 rounds to 0.72).
  The first non-vanishing on-axis correction is 4th order: B_z(z)/B_0 = 1 - (144/125)(z/R)^4 + ...
* Maxwell: separation sqrt(3) R, opposite senses (the loop at +sqrt(3)/2 R carries +I about
  ``axis``, the other -I), so B = 0 at the centre and the 3rd-order term of B_z(z) vanishes.
  Centre gradient:
      dB_z/dz = 3 mu0 N I R^2 d / (R^2 + d^2)^(5/2) with d = sqrt(3)/2 R
              = (48/49) sqrt(3/7) mu0 N I / R^2 ~= 0.64135 mu0 N I / R^2  (paper eq. 11: 0.64).

Ideal pairs (constructed from per-ampere constants instead of geometry):

* ``HelmholtzPair.from_field_constant(center, axis, k_b)``: uniform field b = k_b I axis_hat,
  zero gradient, everywhere.
* ``MaxwellPair.from_gradient_constant(center, axis, k_g)``: the divergence- and curl-free linear
  field b = k_g I (z axis_hat - x_perp / 2), where z = (x - center).axis_hat and x_perp the
  transverse part of x - center; in the pair frame b = k_g I (-x/2, -y/2, z), gradient
  k_g I (3/2 n n^T - I/2).

Passing ``radius=`` to these constructors instead builds an exact pair whose (possibly
non-integer) turn count reproduces the given centre constant.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .constants import MU0
from .electromagnet import currents_vector, per_ampere_columns, point_rows
from .loop import LoopSet
from .vectors import unit_vector

__all__ = [
    "HELMHOLTZ_COEFFICIENT",
    "MAXWELL_COEFFICIENT",
    "HelmholtzPair",
    "MaxwellPair",
    "HelmholtzMaxwellSystem",
]

#: B_0 R / (mu0 N I) at the centre of a Helmholtz pair: (4/5)^(3/2).
HELMHOLTZ_COEFFICIENT = (4.0 / 5.0) ** 1.5
#: (dB_z/dz) R^2 / (mu0 N I) at the centre of a Maxwell pair: (48/49) sqrt(3/7).
MAXWELL_COEFFICIENT = 48.0 / 49.0 * math.sqrt(3.0 / 7.0)


def _point3(v, name):
    a = np.asarray(v, dtype=float)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be a finite (3,) vector, got {v!r}")
    return a


def _as_points(points):
    x = np.asarray(points, dtype=float)
    if x.ndim == 1:
        x = x.reshape(1, -1)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3) or (3,), got {np.shape(points)}")
    if not np.all(np.isfinite(x)):
        raise ValueError("points must be finite (got NaN or inf)")
    return x


@dataclass(frozen=True, eq=False)
class _CoilPair:
    center: np.ndarray
    axis: np.ndarray
    radius: float | None = None
    turns: float = 1.0
    constant: float | None = None
    _loops: tuple = field(init=False, repr=False)
    _loop_set: object = field(init=False, repr=False)  # the two loops, validated once (exact pairs)

    _SEPARATION = 1.0  # in units of R
    _SENSE = 1.0  # current sense of the second loop
    _KIND = "pair"

    def __post_init__(self):
        c = _point3(self.center, f"{self._KIND}.center")
        n = unit_vector(self.axis, f"{self._KIND}.axis")
        object.__setattr__(self, "center", c)
        object.__setattr__(self, "axis", n)
        if (self.radius is None) == (self.constant is None):
            raise ValueError(f"{self._KIND}: give exactly one of radius (geometry) or the ideal constant")
        if self.constant is not None:
            if not math.isfinite(self.constant):
                raise ValueError(f"{self._KIND} constant must be finite, got {self.constant!r}")
            object.__setattr__(self, "_loops", ())
            object.__setattr__(self, "_loop_set", None)
            return
        if not (math.isfinite(self.radius) and self.radius > 0):
            raise ValueError(f"{self._KIND}.radius must be positive (m), got {self.radius!r}")
        if not (math.isfinite(self.turns) and self.turns > 0):
            raise ValueError(f"{self._KIND}.turns must be positive, got {self.turns!r}")
        h = 0.5 * self._SEPARATION * self.radius
        loops = ((c + h * n, 1.0), (c - h * n, self._SENSE))
        object.__setattr__(self, "_loops", loops)
        object.__setattr__(self, "_loop_set", LoopSet(np.array([c + h * n, c - h * n]), np.tile(n, (2, 1)),
                                                      np.full(2, float(self.radius))))

    @property
    def ideal(self):
        """True for a pair defined by a per-ampere constant (ideal uniform/linear field)."""
        return self.constant is not None

    @property
    def separation(self):
        """Distance between the two loops (m); None for an ideal pair."""
        return None if self.radius is None else self._SEPARATION * self.radius

    # ideal fields (overridden)
    def _ideal(self, x):
        raise NotImplementedError

    def loop_elements(self):
        """The exact pair as loops: (centers (2, 3), axes (2, 3), radii (2,), A-turns per
        ampere (2,)), or None for an ideal pair."""
        if self.ideal:
            return None
        centers = np.array([c for c, _ in self._loops])
        weights = np.array([sense * self.turns for _, sense in self._loops])
        return centers, np.tile(self.axis, (2, 1)), np.full(2, self.radius), weights

    def _exact(self, x, want_field, want_gradient):
        S = np.array([[sense * self.turns for _, sense in self._loops]])
        B, G = self._loop_set.combine(x, S, want_gradient)
        return (B[0] if want_field else None), (G[0] if want_gradient else None)

    def field_and_gradient_per_ampere(self, points):
        """(field (N, 3) T/A, gradient (N, 3, 3) T/m/A) for 1 A in both loops."""
        x = _as_points(points)
        if self.ideal:
            return self._ideal(x)
        return self._exact(x, True, True)

    def field_per_ampere(self, points):
        """Field per ampere (N, 3) in T/A."""
        x = _as_points(points)
        return self._ideal(x)[0] if self.ideal else self._exact(x, True, False)[0]

    def gradient_per_ampere(self, points):
        """Gradient per ampere (N, 3, 3) in T/m/A, G[k, i, j] = dB_i/dx_j."""
        x = _as_points(points)
        return self._ideal(x)[1] if self.ideal else self._exact(x, False, True)[1]

    def field(self, points, current):
        """Field (N, 3) in T at the given pair current (A); linear in the current."""
        return float(current) * self.field_per_ampere(points)

    def gradient(self, points, current):
        """Gradient (N, 3, 3) in T/m at the given pair current (A)."""
        return float(current) * self.gradient_per_ampere(points)


@dataclass(frozen=True, eq=False)
class HelmholtzPair(_CoilPair):
    """Helmholtz pair: loops of radius R (m), N turns each, separated by R, same current sense.

    ``HelmholtzPair(center, axis, radius, turns)`` is exact; ``from_field_constant`` builds an ideal
    uniform-field pair (``constant`` = field per ampere in T/A).
    """

    _SEPARATION = 1.0
    _SENSE = 1.0
    _KIND = "HelmholtzPair"

    @classmethod
    def from_field_constant(cls, center, axis, field_constant, radius=None):
        """Pair with centre field ``field_constant`` (T/A) along axis.

        Without radius: ideal uniform field b = field_constant I axis_hat. With radius (m): exact
        geometry with turns = field_constant R / ((4/5)^(3/2) mu0).
        """
        if radius is None:
            return cls(center, axis, constant=float(field_constant))
        turns = float(field_constant) * float(radius) / (HELMHOLTZ_COEFFICIENT * MU0)
        return cls(center, axis, radius=float(radius), turns=turns)

    @property
    def center_field_constant(self):
        """Field per ampere at the centre (T/A): (4/5)^(3/2) mu0 N / R, or the ideal constant."""
        if self.ideal:
            return self.constant
        return HELMHOLTZ_COEFFICIENT * MU0 * self.turns / self.radius

    def _ideal(self, x):
        n = x.shape[0]
        B = np.broadcast_to(self.constant * self.axis, (n, 3)).copy()
        return B, np.zeros((n, 3, 3))


@dataclass(frozen=True, eq=False)
class MaxwellPair(_CoilPair):
    """Maxwell pair: loops of radius R (m), N turns each, separated by sqrt(3) R, opposite senses.

    ``MaxwellPair(center, axis, radius, turns)`` is exact; ``from_gradient_constant`` builds an
    ideal linear-gradient pair (``constant`` = dB_z/dz per ampere along the axis, T/m/A).
    """

    _SEPARATION = math.sqrt(3.0)
    _SENSE = -1.0
    _KIND = "MaxwellPair"

    @classmethod
    def from_gradient_constant(cls, center, axis, gradient_constant, radius=None):
        """Pair with centre gradient dB_z/dz = ``gradient_constant`` (T/m/A) along axis.

        Without radius: ideal field b = k_g I (z n - x_perp/2). With radius (m): exact geometry with
        turns = gradient_constant R^2 / ((48/49) sqrt(3/7) mu0).
        """
        if radius is None:
            return cls(center, axis, constant=float(gradient_constant))
        turns = float(gradient_constant) * float(radius) ** 2 / (MAXWELL_COEFFICIENT * MU0)
        return cls(center, axis, radius=float(radius), turns=turns)

    @property
    def center_gradient_constant(self):
        """dB_z/dz per ampere at the centre (T/m/A): (48/49) sqrt(3/7) mu0 N / R^2, or the constant."""
        if self.ideal:
            return self.constant
        return MAXWELL_COEFFICIENT * MU0 * self.turns / self.radius**2

    def _ideal(self, x):
        n = self.axis
        r = x - self.center
        z = r @ n
        xp = r - z[:, None] * n
        k = self.constant
        B = k * (z[:, None] * n - 0.5 * xp)
        G0 = k * (1.5 * np.outer(n, n) - 0.5 * np.eye(3))
        return B, np.broadcast_to(G0, (x.shape[0], 3, 3)).copy()


@dataclass(frozen=True, eq=False)
class HelmholtzMaxwellSystem:
    """Three Helmholtz and three Maxwell pairs on the x, y, z axes of a common frame.

    Coil order (for currents and actuation columns): [Hx, Hy, Hz, Mx, My, Mz].
    """

    helmholtz: tuple
    maxwell: tuple

    def __post_init__(self):
        h = tuple(self.helmholtz)
        m = tuple(self.maxwell)
        if len(h) != 3 or not all(isinstance(c, HelmholtzPair) for c in h):
            raise ValueError("HelmholtzMaxwellSystem.helmholtz must be three HelmholtzPair (x, y, z)")
        if len(m) != 3 or not all(isinstance(c, MaxwellPair) for c in m):
            raise ValueError("HelmholtzMaxwellSystem.maxwell must be three MaxwellPair (x, y, z)")
        object.__setattr__(self, "helmholtz", h)
        object.__setattr__(self, "maxwell", m)

    @property
    def coils(self):
        """The six pairs in actuation order [Hx, Hy, Hz, Mx, My, Mz]."""
        return self.helmholtz + self.maxwell

    @classmethod
    def from_constants(
        cls,
        center,
        helmholtz_field_constants,
        maxwell_gradient_constants,
        helmholtz_radii=None,
        maxwell_radii=None,
    ):
        """System from per-ampere constants (T/A and T/m/A) along x, y, z.

        Without radii the pairs are ideal; with radii (m) they are exact loops whose turn counts
        reproduce the constants at the centre.
        """
        axes = np.eye(3)
        hr = [None] * 3 if helmholtz_radii is None else list(helmholtz_radii)
        mr = [None] * 3 if maxwell_radii is None else list(maxwell_radii)
        kb = list(helmholtz_field_constants)
        kg = list(maxwell_gradient_constants)
        if not (len(kb) == len(kg) == len(hr) == len(mr) == 3):
            raise ValueError("from_constants expects three values (x, y, z) for each argument")
        h = tuple(HelmholtzPair.from_field_constant(center, axes[i], kb[i], hr[i]) for i in range(3))
        m = tuple(MaxwellPair.from_gradient_constant(center, axes[i], kg[i], mr[i]) for i in range(3))
        return cls(h, m)

    @classmethod
    def paper_table3(cls, center=(0.0, 0.0, 0.0), exact=True):
        """The paper's Table III system (G/A, G/m/A and radii converted to SI).

        exact=True: exact loops with turns matched to the tabulated centre constants; False: ideal.
        """
        gauss = 1e-4
        kb = [8.90 * gauss, 8.80 * gauss, 8.55 * gauss]
        kg = [18.90 * gauss, 31.70 * gauss, 180.0 * gauss]
        hr = [0.375, 0.265, 0.170] if exact else None
        mr = [0.560, 0.385, 0.280] if exact else None
        return cls.from_constants(center, kb, kg, hr, mr)

    def actuation_matrix(self, point):
        """Per-ampere [b; g] matrix (8, 6) at point (3,), or (P, 8, 6) at points (P, 3) (eq. 9)."""
        p, single = point_rows(point)
        A = per_ampere_columns(self.coils, p)
        return A[0] if single else A

    def field(self, points, currents):
        """Total field (N, 3) in T for currents (6,) in A ordered [Hx, Hy, Hz, Mx, My, Mz]."""
        i = currents_vector(self.coils, currents)
        return sum(c.field(points, ij) for c, ij in zip(self.coils, i))

    def gradient(self, points, currents):
        """Total gradient (N, 3, 3) in T/m for currents (6,) in A."""
        i = currents_vector(self.coils, currents)
        return sum(c.gradient(points, ij) for c, ij in zip(self.coils, i))

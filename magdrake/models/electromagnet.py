"""Electromagnet (coil) model and the electromagnetic actuation matrix (paper eq. 9).

An ``Electromagnet`` is a circular coil: ``turns`` turns of radius ``radius`` around ``axis``
through ``center``. With ``length > 0`` the turns are spread uniformly over the length and the
coil is modelled as ``n_layers`` coaxial loops of turns/n_layers each, placed at the midpoints of
n_layers equal slices of the length (midpoint rule for a uniform current sheet).

Field models
------------
* ``model="loop"``: exact thin-loop fields (``magdrake.models.loop``) summed over the layers.
* ``model="dipole"``: a point dipole at ``center`` with m = gain * N I pi R^2 * axis_hat (paper
  eq. 9 with eqs. 4-5; valid far from a small coil).

Core
----
* ``core="air"``: no core, gain 1.
* ``core="ferrous"``: a soft-iron core of effective (apparent) relative permeability multiplies
  the coil's dipole moment by ``core_gain`` >= 1. Assumption: the core's magnetisation has the same
  spatial field distribution as the winding (exact in the far field, where both are dipoles;
  approximate close to the coil), so the whole coil field is scaled. Without saturation the
  field is linear: B = core_gain * I * b_air(x).
* Saturation (optional, ferrous only): the core magnetisation saturates smoothly,

      I_eff(I) = I + (core_gain - 1) * I_sat * tanh(I / I_sat),    B = I_eff(I) * b_air(x),

  i.e. the winding's own field stays linear and the core contributes (core_gain - 1) I at small
  currents, saturating at (core_gain - 1) I_sat equivalent ampere. The small-signal gain is
  dI_eff/dI = 1 + (core_gain - 1) sech^2(I / I_sat): core_gain at I = 0, tending to 1.

Actuation matrix
----------------
``actuation_matrix(coils, point)`` returns the (8, n) matrix B-bar of eq. (9): column j is
[b_j; g_j] for 1 A in coil j, with g the eq. (7) gradient vector. For saturating cores this is the
small-current (I -> 0) matrix. ``actuation_linearization(coils, point, currents)`` returns the
exact nonlinear [b; g] at the given currents and its Jacobian d[b; g]/dI (the local linearisation).
Any object with ``field_per_ampere(points)`` and ``gradient_per_ampere(points)`` (and optionally
``effective_current(I)`` / ``differential_gain(I)``) can be used as a coil, e.g. the coil pairs of
``magdrake.models.coil_pairs``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .dipole import dipole_field, dipole_field_and_gradient, dipole_field_gradient
from .field_ops import gradient_to_g5
from .loop import LoopSet

__all__ = [
    "Electromagnet",
    "actuation_matrix",
    "actuation_linearization",
    "total_field",
    "total_gradient",
]

_CORES = ("air", "ferrous")
_MODELS = ("loop", "dipole")


@dataclass(frozen=True, eq=False)
class Electromagnet:
    """Circular coil: center (3,) m, axis (3,) (normalised), radius m, turns, optional length m.

    core: "air" or "ferrous"; core_gain: moment gain of a ferrous core (1 for air);
    saturation_current: I_sat in A for the tanh saturation of the core (None: linear);
    model: "loop" (exact) or "dipole"; n_layers: loops used for length > 0 (default 10).
    """

    center: np.ndarray
    axis: np.ndarray
    radius: float
    turns: float = 1.0
    length: float = 0.0
    n_layers: int | None = None
    core: str = "air"
    core_gain: float = 1.0
    saturation_current: float | None = None
    model: str = "loop"
    _layers: tuple = field(init=False, repr=False, compare=False)
    _loop_set: object = field(init=False, repr=False, compare=False)  # layers as a LoopSet (loop model)

    def __post_init__(self):
        c = np.asarray(self.center, dtype=float)
        n = np.asarray(self.axis, dtype=float)
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise ValueError(f"Electromagnet.center must be a finite (3,) vector, got {self.center!r}")
        if n.shape != (3,) or not np.all(np.isfinite(n)) or not np.linalg.norm(n) > 0:
            raise ValueError(f"Electromagnet.axis must be a finite non-zero (3,) vector, got {self.axis!r}")
        n = n / np.linalg.norm(n)
        if not (math.isfinite(self.radius) and self.radius > 0):
            raise ValueError(f"Electromagnet.radius must be positive (m), got {self.radius!r}")
        if not (math.isfinite(self.turns) and self.turns > 0):
            raise ValueError(f"Electromagnet.turns must be positive, got {self.turns!r}")
        if not (math.isfinite(self.length) and self.length >= 0):
            raise ValueError(f"Electromagnet.length must be >= 0 (m), got {self.length!r}")
        if self.core not in _CORES:
            raise ValueError(f"Electromagnet.core must be one of {_CORES}, got {self.core!r}")
        if self.model not in _MODELS:
            raise ValueError(f"Electromagnet.model must be one of {_MODELS}, got {self.model!r}")
        if not math.isfinite(self.core_gain):
            raise ValueError(f"Electromagnet.core_gain must be finite, got {self.core_gain!r}")
        if self.core == "air" and self.core_gain != 1.0:
            raise ValueError(f"Electromagnet.core_gain must be 1 for an air core, got {self.core_gain!r}")
        if self.core == "ferrous" and not self.core_gain >= 1.0:
            raise ValueError(f"Electromagnet.core_gain must be >= 1 for a ferrous core, got {self.core_gain!r}")
        if self.saturation_current is not None:
            if self.core != "ferrous":
                raise ValueError("Electromagnet.saturation_current requires core='ferrous'")
            if not (math.isfinite(self.saturation_current) and self.saturation_current > 0):
                raise ValueError(
                    f"Electromagnet.saturation_current must be positive (A), got {self.saturation_current!r}"
                )
        nl = self.n_layers
        if nl is None:
            nl = 10 if self.length > 0 else 1
        if int(nl) != nl or nl < 1:
            raise ValueError(f"Electromagnet.n_layers must be a positive integer, got {self.n_layers!r}")
        nl = int(nl)
        if self.length == 0 and nl != 1:
            raise ValueError("Electromagnet.n_layers > 1 requires length > 0")
        offsets = (np.arange(nl) + 0.5) / nl * self.length - 0.5 * self.length
        layers = tuple(c + o * n for o in offsets)
        object.__setattr__(self, "center", c)
        object.__setattr__(self, "axis", n)
        object.__setattr__(self, "n_layers", nl)
        object.__setattr__(self, "_layers", layers)
        # The layers validated once as a loop set; the per-ampere field is its sum at turns/n_layers each.
        loop_set = None if self.model == "dipole" else LoopSet(np.array(layers), np.tile(n, (nl, 1)), np.full(nl, self.radius))
        object.__setattr__(self, "_loop_set", loop_set)

    # -- moment and current law ------------------------------------------------------------------
    @property
    def moment_per_ampere(self):
        """Small-signal dipole moment per ampere (3,) A*m^2/A: core_gain * N pi R^2 * axis."""
        return self.core_gain * self.turns * math.pi * self.radius**2 * self.axis

    def effective_current(self, current):
        """I_eff(I) such that B = I_eff * b_air (A). Linear: core_gain * I; saturating: see module."""
        i = np.asarray(current, dtype=float)
        if self.saturation_current is None:
            return self.core_gain * i
        isat = self.saturation_current
        return i + (self.core_gain - 1.0) * isat * np.tanh(i / isat)

    def current_for_effective(self, effective):
        """The current I with effective_current(I) = ``effective`` (A): the inverse of the
        saturation law (monotonic, I_eff' >= 1), by Newton's method from I = I_eff / core_gain."""
        e = np.asarray(effective, dtype=float)
        if self.saturation_current is None:
            return e / self.core_gain
        isat, g = self.saturation_current, self.core_gain
        if e.ndim == 0:  # one current (the rod allocation's per-coil call): the same Newton in floats
            return np.float64(self._current_for_effective_scalar(float(e), isat, g))
        # Start on the saturated branch if the request is beyond the core's (g - 1) I_sat share.
        i = np.where(np.abs(e) > g * isat, e - np.sign(e) * (g - 1.0) * isat, e / g)
        for _ in range(50):
            r = self.effective_current(i) - e
            step = r / self.differential_gain(i)
            i = i - step
            if np.all(np.abs(step) <= 1e-12 * (1.0 + np.abs(i))):
                break
        return i

    @staticmethod
    def _current_for_effective_scalar(e: float, isat: float, g: float) -> float:
        i = e - math.copysign((g - 1.0) * isat, e) if abs(e) > g * isat else e / g
        for _ in range(50):
            r = i + (g - 1.0) * isat * math.tanh(i / isat) - e
            x = abs(i / isat)
            step = r / (1.0 + (g - 1.0) / math.cosh(x) ** 2 if x < 300.0 else 1.0)  # cosh^2 beyond 1e260: gain 1
            i = i - step
            if abs(step) <= 1e-12 * (1.0 + abs(i)):
                break
        return i

    def differential_gain(self, current):
        """dI_eff/dI at the given current (dimensionless): core_gain without saturation."""
        i = np.asarray(current, dtype=float)
        if self.saturation_current is None:
            return np.full_like(i, self.core_gain)
        # sech^2 x = 4 e^(-2|x|) / (1 + e^(-2|x|))^2: no overflow (cosh overflows past |x| ~ 710,
        # far into saturation, where the gain is 1)
        e = np.exp(-2.0 * np.abs(i / self.saturation_current))
        return 1.0 + (self.core_gain - 1.0) * 4.0 * e / (1.0 + e) ** 2

    # -- fields ----------------------------------------------------------------------------------
    def loop_elements(self):
        """The winding as loops for the small-signal per-ampere field (core gain included):
        (centers (n_layers, 3), axes, radii, A-turns per ampere), or None for the dipole model."""
        if self.model == "dipole":
            return None
        nl = self.n_layers
        return (np.array(self._layers), np.tile(self.axis, (nl, 1)), np.full(nl, self.radius),
                np.full(nl, self.core_gain * self.turns / nl))

    def _air(self, points, want_field=True, want_gradient=True):
        """Field and/or gradient per ampere of the winding alone (no core gain)."""
        if self.model == "dipole":
            m = self.turns * math.pi * self.radius**2 * self.axis
            if want_field and want_gradient:
                return dipole_field_and_gradient(m, self.center, points)
            if want_field:
                return dipole_field(m, self.center, points), None
            return None, dipole_field_gradient(m, self.center, points)
        S = np.full((1, self.n_layers), self.turns / self.n_layers)
        B, G = self._loop_set.combine(points, S, want_gradient)
        return (B[0] if want_field else None), (G[0] if want_gradient else None)

    def field_and_gradient_per_ampere(self, points):
        """(field (N, 3) T/A, gradient (N, 3, 3) T/m/A) per ampere, small-signal (with core_gain)."""
        B, G = self._air(points)
        return self.core_gain * B, self.core_gain * G

    def field_per_ampere(self, points):
        """Field per ampere (N, 3) in T/A (small-signal, including core_gain)."""
        return self.core_gain * self._air(points, want_gradient=False)[0]

    def gradient_per_ampere(self, points):
        """Gradient per ampere (N, 3, 3) in T/m/A (small-signal), G[k, i, j] = dB_i/dx_j."""
        return self.core_gain * self._air(points, want_field=False)[1]

    def field(self, points, current):
        """Field (N, 3) in T at the given current (nonlinear if the core saturates)."""
        return float(self.effective_current(current)) * self._air(points, want_gradient=False)[0]

    def gradient(self, points, current):
        """Gradient (N, 3, 3) in T/m at the given current (nonlinear if the core saturates)."""
        return float(self.effective_current(current)) * self._air(points, want_field=False)[1]


# ----------------------------------------------------------------------------------------------
# actuation matrix (eq. 9)


def per_ampere_columns(coils, points):
    """Per-ampere [b; g] (P, 8, n) for the coils at points (P, 3)."""
    cols = []
    for coil in coils:
        if hasattr(coil, "field_and_gradient_per_ampere"):
            b, G = coil.field_and_gradient_per_ampere(points)
        else:
            b, G = coil.field_per_ampere(points), coil.gradient_per_ampere(points)
        cols.append(np.concatenate((b, gradient_to_g5(G)), axis=-1))
    return np.stack(cols, axis=-1)


def point_rows(point):
    """A point (3,) or points (P, 3) as rows (P, 3) and whether a single point was given."""
    p = np.asarray(point, dtype=float)
    if p.shape == (3,):
        return p.reshape(1, 3), True
    if p.ndim == 2 and p.shape[1] == 3:
        return p, False
    raise ValueError(f"point must have shape (3,) or (P, 3), got {p.shape}")


def actuation_matrix(coils, point):
    """Per-ampere actuation matrix B-bar of eq. (9): (8, n) for point (3,), (P, 8, n) for (P, 3).

    Column j = [b_j; g_j] produced by 1 A in coil j (b in T/A, g = eq. 7 vector in T/m/A), so that
    [b; g] = B-bar I. For saturating cores this is the small-current matrix (use
    ``actuation_linearization`` at finite currents).
    """
    coils = list(coils)
    if not coils:
        raise ValueError("coils must contain at least one coil")
    p, single = point_rows(point)
    A = per_ampere_columns(coils, p)
    return A[0] if single else A


def currents_vector(coils, currents):
    """``currents`` as a float vector with one entry per coil (ValueError otherwise)."""
    i = np.asarray(currents, dtype=float)
    if i.shape != (len(coils),):
        raise ValueError(f"currents must have shape ({len(coils)},) (one per coil), got {i.shape}")
    if not np.all(np.isfinite(i)):
        raise ValueError(f"currents must be finite, got {i.tolist()}")
    return i


def _current_law(coil, i):
    """(I_eff/core-normalised factor, d/dI) relative to the coil's small-signal per-ampere field."""
    if hasattr(coil, "effective_current"):
        g0 = float(coil.differential_gain(0.0))
        return float(coil.effective_current(i)) / g0, float(coil.differential_gain(i)) / g0
    return i, 1.0


def actuation_linearization(coils, point, currents):
    """Nonlinear [b; g] (8,) at the given currents and its Jacobian d[b; g]/dI (8, n).

    [b; g](I + dI) ~= bg + J dI. Without saturation, bg = B-bar I and J = B-bar (eq. 9).
    """
    coils = list(coils)
    i = currents_vector(coils, currents)
    p, single = point_rows(point)
    if not single:
        raise ValueError("actuation_linearization takes a single point of shape (3,)")
    A = per_ampere_columns(coils, p)[0]
    law = np.array([_current_law(c, ij) for c, ij in zip(coils, i)])
    return A @ law[:, 0], A * law[:, 1]


def total_field(coils, points, currents):
    """Total field (N, 3) in T of the coils at the given currents (nonlinear cores included)."""
    coils = list(coils)
    i = currents_vector(coils, currents)
    B = None
    for coil, ij in zip(coils, i):
        b = coil.field(points, ij)
        B = b if B is None else B + b
    return B


def total_gradient(coils, points, currents):
    """Total gradient (N, 3, 3) in T/m of the coils at the given currents."""
    coils = list(coils)
    i = currents_vector(coils, currents)
    G = None
    for coil, ij in zip(coils, i):
        g = coil.gradient(points, ij)
        G = g if G is None else G + g
    return G

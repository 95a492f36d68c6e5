"""Discretised elastic rod (catheter, bronchoscope) for a rigid-body-and-joint model.

Pure numpy: tube section properties, the discretisation into rigid bodies and elastic joints,
the joint stiffness and damping, and the placement of embedded magnets.  The MultibodyPlant
builder in :mod:`magdrake.plant.continuum_robot` consumes these numbers.

Section (hollow circular tube, outer/inner diameters D, d; Timoshenko & Gere, *Mechanics of
Materials*):
    A = pi/4 (D^2 - d^2),  I = pi/64 (D^4 - d^4),  J = 2 I,  G = E / (2 (1 + nu)).
The diameters enter as diameters: the reference simulator's stiffness was 1/16 of the tube's
because a radius was halved twice; ``second_moment_of_area`` is the true I.

Discretisation (midpoint / pseudo-rigid-body rule).  The rod of length L is cut into N
elastic elements of length l = L/N.  The bending of element k (arc length [k l, (k+1) l]) is
lumped into one elastic joint at its centre s_k = (k + 1/2) l with stiffness k_b = E I / l
(torsion k_t = G J / l), so the N+1 rigid bodies are a proximal half body [0, l/2], N-1 full
bodies and a distal half body [L - l/2, L].  For a clamped-free rod the joint moments are the
exact beam moments at s_k, and the tip deflection is the midpoint-rule quadrature of
w = int M (L - s) / EI ds: relative error -1/(4 N^2) for a tip force and -1/(2 N^2) for a
uniform load (small deflection); a pure end moment is exact for any N.

Damping is Kelvin-Voigt (stiffness-proportional, Rayleigh beta): joint damping d = beta k, so a
mode of angular frequency w has damping ratio zeta = beta w / 2.  By default beta is set from a
damping ratio of the fundamental clamped-free bending mode of the full-length rod,
w_1 = 1.8751^2 sqrt(E I / (rho A L^4)) (Euler-Bernoulli), i.e. beta = 2 zeta_1 / w_1; every
higher (overdamped) mode then relaxes quasi-statically with time constant ~ beta.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "RodParameters",
    "Magnet",
    "MagnetPlacement",
    "tube_section",
    "hollow_cylinder_inertia",
    "clamped_free_fundamental_frequency",
    "tip_magnet",
    "place_magnets",
]

#: First root of 1 + cos(x) cosh(x) = 0 (clamped-free Euler-Bernoulli beam).
CLAMPED_FREE_ROOT_1 = 1.8751040687119611

#: Number of elastic elements when neither ``n_segments`` nor ``segment_length`` is given.
DEFAULT_N_SEGMENTS = 20


def _positive(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive number, got {value!r}") from None
    if not (math.isfinite(v) and v > 0.0):
        raise ValueError(f"{name} must be positive and finite, got {value!r}")
    return v


def tube_section(outer_diameter, inner_diameter):
    """Area, second moment of area and polar moment of a hollow circular tube.

    A = pi/4 (D^2 - d^2), I = pi/64 (D^4 - d^4), J = 2 I (thin or thick walls alike).
    Vectorised over numpy arrays; returns ``(A, I, J)`` in m^2, m^4, m^4.
    """
    D = np.asarray(outer_diameter, dtype=float)
    d = np.asarray(inner_diameter, dtype=float)
    if np.any(D <= 0.0) or np.any(d < 0.0) or np.any(d >= D):
        raise ValueError(
            "tube_section expects outer_diameter > inner_diameter >= 0, "
            f"got outer_diameter={outer_diameter!r}, inner_diameter={inner_diameter!r}"
        )
    A = np.pi / 4.0 * (D**2 - d**2)
    I = np.pi / 64.0 * (D**4 - d**4)
    return A, I, 2.0 * I


def hollow_cylinder_inertia(mass, outer_diameter, inner_diameter, length):
    """Central principal moments of inertia of a hollow cylinder whose axis is x.

    Ixx = m (R^2 + r^2) / 2,  Iyy = Izz = m (3 (R^2 + r^2) + h^2) / 12  (R, r radii, h length).
    Vectorised; returns ``(Ixx, Iyy, Izz)`` in kg m^2.
    """
    m = np.asarray(mass, dtype=float)
    R2 = (0.5 * np.asarray(outer_diameter, dtype=float)) ** 2
    r2 = (0.5 * np.asarray(inner_diameter, dtype=float)) ** 2
    h = np.asarray(length, dtype=float)
    Ixx = 0.5 * m * (R2 + r2)
    Iyy = m * (3.0 * (R2 + r2) + h**2) / 12.0
    return Ixx, Iyy, Iyy.copy()


def clamped_free_fundamental_frequency(bending_rigidity, mass_per_length, length):
    """Fundamental angular frequency of a clamped-free Euler-Bernoulli beam, rad/s.

    w_1 = beta_1^2 sqrt(E I / (mu L^4)), beta_1 = 1.8751 (Rao, *Vibration of Continuous Systems*).
    """
    EI = _positive("bending_rigidity", bending_rigidity)
    mu = _positive("mass_per_length", mass_per_length)
    L = _positive("length", length)
    return CLAMPED_FREE_ROOT_1**2 * math.sqrt(EI / (mu * L**4))


@dataclass(frozen=True)
class RodParameters:
    """Geometry, material and discretisation of an elastic tube (SI units).

    Fields
    ------
    length, outer_diameter, inner_diameter : m (``inner_diameter`` 0 for a solid rod).
    youngs_modulus : Pa.
    density : kg/m^3 of the wall material (mass per length rho A).
    poisson_ratio : in (-1, 0.5); gives G = E / (2 (1 + nu)) unless ``shear_modulus`` is set.
    shear_modulus : Pa, optional; overrides ``poisson_ratio`` for G.
    n_segments : number N of elastic elements (= bending joints), >= 2.  Or give
        ``segment_length`` (target element length, m): N = max(2, ceil(L / segment_length)).
        Neither: N = 20.  Both: ValueError.
    torsion : add an elastic twist joint (k_t = G J / l) at every bending joint; if False the rod
        is rigid in torsion.
    damping_ratio : damping ratio zeta_1 of the fundamental clamped-free bending mode; sets the
        Kelvin-Voigt time beta = 2 zeta_1 / w_1 (see module docstring).  >= 0.
    damping_time : beta in s, optional; overrides ``damping_ratio``.  Joint damping d = beta k.
    """

    length: float
    outer_diameter: float
    inner_diameter: float
    youngs_modulus: float
    density: float
    poisson_ratio: float = 0.45
    shear_modulus: float | None = None
    n_segments: int | None = None
    segment_length: float | None = None
    torsion: bool = False
    damping_ratio: float = 0.5
    damping_time: float | None = None

    def __post_init__(self):
        L = _positive("length", self.length)
        D = _positive("outer_diameter", self.outer_diameter)
        try:
            d = float(self.inner_diameter)
        except (TypeError, ValueError):
            raise ValueError(f"inner_diameter must be a number >= 0, got {self.inner_diameter!r}") from None
        if not (math.isfinite(d) and d >= 0.0):
            raise ValueError(f"inner_diameter must be finite and >= 0, got {self.inner_diameter!r}")
        if d >= D:
            raise ValueError(
                f"inner_diameter ({d!r} m) must be smaller than outer_diameter ({D!r} m)"
            )
        _positive("youngs_modulus", self.youngs_modulus)
        _positive("density", self.density)
        nu = float(self.poisson_ratio)
        if not (-1.0 < nu < 0.5):
            raise ValueError(f"poisson_ratio must lie in (-1, 0.5), got {self.poisson_ratio!r}")
        if self.shear_modulus is not None:
            _positive("shear_modulus", self.shear_modulus)
        if self.n_segments is not None and self.segment_length is not None:
            raise ValueError("give either n_segments or segment_length, not both")
        if self.n_segments is not None:
            if isinstance(self.n_segments, bool) or int(self.n_segments) != self.n_segments:
                raise ValueError(f"n_segments must be an integer >= 2, got {self.n_segments!r}")
            if self.n_segments < 2:
                raise ValueError(f"n_segments must be >= 2, got {self.n_segments!r}")
        if self.segment_length is not None:
            _positive("segment_length", self.segment_length)
        zeta = float(self.damping_ratio)
        if not (math.isfinite(zeta) and zeta >= 0.0):
            raise ValueError(f"damping_ratio must be finite and >= 0, got {self.damping_ratio!r}")
        if self.damping_time is not None:
            beta = float(self.damping_time)
            if not (math.isfinite(beta) and beta >= 0.0):
                raise ValueError(f"damping_time must be finite and >= 0 s, got {self.damping_time!r}")

    # --- section and material -------------------------------------------------------------
    @property
    def area(self) -> float:
        """Wall cross-section A = pi/4 (D^2 - d^2), m^2."""
        return float(tube_section(self.outer_diameter, self.inner_diameter)[0])

    @property
    def second_moment_of_area(self) -> float:
        """I = pi/64 (D^4 - d^4), m^4 (true tube value, not the reference code's I/16)."""
        return float(tube_section(self.outer_diameter, self.inner_diameter)[1])

    @property
    def polar_moment_of_area(self) -> float:
        """J = 2 I, m^4."""
        return 2.0 * self.second_moment_of_area

    @property
    def shear_modulus_value(self) -> float:
        """G: ``shear_modulus`` if given, else E / (2 (1 + nu)), Pa."""
        if self.shear_modulus is not None:
            return float(self.shear_modulus)
        return float(self.youngs_modulus) / (2.0 * (1.0 + float(self.poisson_ratio)))

    @property
    def bending_rigidity(self) -> float:
        """E I, N m^2."""
        return float(self.youngs_modulus) * self.second_moment_of_area

    @property
    def torsional_rigidity(self) -> float:
        """G J, N m^2."""
        return self.shear_modulus_value * self.polar_moment_of_area

    @property
    def mass_per_length(self) -> float:
        """rho A, kg/m."""
        return float(self.density) * self.area

    @property
    def total_mass(self) -> float:
        return self.mass_per_length * float(self.length)

    # --- discretisation --------------------------------------------------------------------
    @property
    def num_elements(self) -> int:
        """N, the number of elastic elements (= bending joints)."""
        if self.n_segments is not None:
            return int(self.n_segments)
        if self.segment_length is not None:
            return max(2, math.ceil(float(self.length) / float(self.segment_length) - 1e-9))
        return DEFAULT_N_SEGMENTS

    @property
    def element_length(self) -> float:
        """l = L / N, m."""
        return float(self.length) / self.num_elements

    @property
    def num_bodies(self) -> int:
        """N + 1 rigid bodies (two half-length end bodies)."""
        return self.num_elements + 1

    @property
    def joint_arc_lengths(self) -> np.ndarray:
        """Arc lengths s_k = (k + 1/2) l of the N elastic joints, m."""
        return (np.arange(self.num_elements) + 0.5) * self.element_length

    @property
    def body_arc_bounds(self) -> np.ndarray:
        """(N+1, 2) array of [s_start, s_end] of each rigid body, m."""
        edges = np.concatenate([[0.0], self.joint_arc_lengths, [float(self.length)]])
        return np.stack([edges[:-1], edges[1:]], axis=1)

    @property
    def body_lengths(self) -> np.ndarray:
        b = self.body_arc_bounds
        return b[:, 1] - b[:, 0]

    @property
    def body_masses(self) -> np.ndarray:
        """Wall mass of each rigid body, rho A (s_end - s_start), kg."""
        return self.mass_per_length * self.body_lengths

    @property
    def body_central_inertias(self) -> np.ndarray:
        """(N+1, 3) central principal moments (Ixx, Iyy, Izz) of each body, x = rod axis, kg m^2."""
        Ixx, Iyy, Izz = hollow_cylinder_inertia(
            self.body_masses, self.outer_diameter, self.inner_diameter, self.body_lengths
        )
        return np.stack([Ixx, Iyy, Izz], axis=1)

    # --- stiffness and damping -------------------------------------------------------------
    @property
    def bending_stiffness(self) -> float:
        """Per-joint bending stiffness k_b = E I / l, N m/rad (each of the two bending axes)."""
        return self.bending_rigidity / self.element_length

    @property
    def torsion_stiffness(self) -> float:
        """Per-joint torsion stiffness k_t = G J / l, N m/rad."""
        return self.torsional_rigidity / self.element_length

    @property
    def fundamental_frequency(self) -> float:
        """w_1 of the full-length rod clamped at s = 0, rad/s."""
        return clamped_free_fundamental_frequency(
            self.bending_rigidity, self.mass_per_length, self.length
        )

    @property
    def damping_time_constant(self) -> float:
        """Kelvin-Voigt time beta (s): ``damping_time`` or 2 zeta_1 / w_1."""
        if self.damping_time is not None:
            return float(self.damping_time)
        return 2.0 * float(self.damping_ratio) / self.fundamental_frequency

    @property
    def bending_damping(self) -> float:
        """Per-joint bending damping d_b = beta k_b, N m s/rad."""
        return self.damping_time_constant * self.bending_stiffness

    @property
    def torsion_damping(self) -> float:
        """Per-joint torsion damping d_t = beta k_t, N m s/rad."""
        return self.damping_time_constant * self.torsion_stiffness

    def body_index_at(self, arc_length) -> np.ndarray:
        """Index of the rigid body containing arc length s (a joint point goes distal)."""
        s = np.asarray(arc_length, dtype=float)
        if np.any(~np.isfinite(s)) or np.any(s < 0.0) or np.any(s > float(self.length) * (1 + 1e-12)):
            raise ValueError(
                f"arc_length must lie in [0, length={self.length!r}] m, got {arc_length!r}"
            )
        return np.searchsorted(self.joint_arc_lengths, s, side="right")


@dataclass(frozen=True)
class Magnet:
    """An embedded permanent magnet at arc length ``arc_length`` (m from the proximal end).

    ``moment`` (A m^2, shape (3,)) is expressed in the rod's local frame at rest: x along the
    rod (distal), y and z the rod's base-frame y and z.  The magnet rides on (magnetises) the
    rigid body that contains ``arc_length``.  ``mass`` (kg, >= 0) is added to that body as a
    point mass at the magnet position.
    """

    arc_length: float
    moment: tuple | np.ndarray
    mass: float = 0.0
    name: str = ""

    def __post_init__(self):
        s = float(self.arc_length)
        if not (math.isfinite(s) and s >= 0.0):
            raise ValueError(f"Magnet.arc_length must be finite and >= 0, got {self.arc_length!r}")
        m = np.asarray(self.moment, dtype=float)
        if m.shape != (3,) or not np.all(np.isfinite(m)):
            raise ValueError(f"Magnet.moment must be a finite 3-vector (A m^2), got {self.moment!r}")
        object.__setattr__(self, "moment", m)
        mass = float(self.mass)
        if not (math.isfinite(mass) and mass >= 0.0):
            raise ValueError(f"Magnet.mass must be finite and >= 0, got {self.mass!r}")


def tip_magnet(params: RodParameters, moment_magnitude: float, *, mass: float = 0.0,
               name: str = "tip_magnet") -> Magnet:
    """The tip magnet: moment ``moment_magnitude`` (A m^2, sign = polarity) along the rod axis."""
    m = float(moment_magnitude)
    if not math.isfinite(m):
        raise ValueError(f"moment_magnitude must be finite, got {moment_magnitude!r}")
    return Magnet(arc_length=float(params.length), moment=(m, 0.0, 0.0), mass=mass, name=name)


@dataclass(frozen=True)
class MagnetPlacement:
    """A magnet mapped onto the discretisation: body index, position in the body frame B
    (origin at the body's proximal end, x along the rod) and the moment in B."""

    body_index: int
    p_BM: np.ndarray
    moment_B: np.ndarray
    magnet: Magnet = field(repr=False)


def place_magnets(params: RodParameters, magnets) -> list[MagnetPlacement]:
    """Map magnets onto rigid bodies: body containing s, p_BM = (s - s_start, 0, 0).

    Bodies are rigid and aligned with the rod at rest, so the rod-frame moment is the body-frame
    moment.  Raises ValueError for an arc length outside [0, L].
    """
    out = []
    bounds = params.body_arc_bounds
    for k, mag in enumerate(magnets):
        if not isinstance(mag, Magnet):
            raise ValueError(f"magnets[{k}] must be a Magnet, got {type(mag).__name__}")
        if mag.arc_length > float(params.length) * (1 + 1e-12):
            raise ValueError(
                f"magnets[{k}].arc_length = {mag.arc_length!r} m exceeds the rod length "
                f"{params.length!r} m"
            )
        i = int(min(params.body_index_at(mag.arc_length), params.num_bodies - 1))
        p = np.array([mag.arc_length - bounds[i, 0], 0.0, 0.0])
        out.append(MagnetPlacement(i, p, np.array(mag.moment, dtype=float), mag))
    return out

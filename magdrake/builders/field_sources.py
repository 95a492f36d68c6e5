"""Scenario actuator configs -> field-source models (glue between scenario.py and models/)."""
from __future__ import annotations

import numpy as np

from .. import scenario as sc
from ..models.coil_pairs import HelmholtzMaxwellSystem, HelmholtzPair, MaxwellPair
from ..models.electromagnet import Electromagnet
from ..models.field_sources import LinearCurrentSource


class CoilSetSource(LinearCurrentSource):
    """Stationary coils (electromagnets or coil pairs), one input current each.

    B(p) = sum_j c_j(i_j) b_j(p), with b_j the small-signal per-ampere field of element j and
    c_j its current law (i for air cores; I_eff(i)/core_gain for a saturating ferrous core, see
    ``Electromagnet.effective_current``).  Gradients likewise.  ``coils`` keeps the models.
    """

    def __init__(self, name, coils, limits, input_names):
        self.coils = list(coils)
        elements = [getattr(c, "loop_elements", lambda: None)() for c in self.coils]
        if all(e is not None for e in elements):
            # Every coil is made of exact loops: all loops in one evaluation, summed per coil
            # (LoopSet.combine with one row of A-turns per ampere per coil).
            def per_unit(points):
                loop_set, _, _, S = self._loop_set()
                B, G = loop_set.combine(np.asarray(points, dtype=float), S)  # (n, N, 3), (n, N, 3, 3)
                return np.moveaxis(B, 0, 1), np.moveaxis(G, 0, 1)
        else:
            def per_unit(points):
                cols = [c.field_and_gradient_per_ampere(points) for c in self.coils]
                return np.stack([b for b, _ in cols], axis=1), np.stack([g for _, g in cols], axis=1)

        super().__init__(name=name, per_unit_fn=per_unit, n_inputs=len(self.coils), limits=limits,
                         input_names=tuple(input_names))

    def current_law(self, u):
        u = np.asarray(u, dtype=float).reshape(self.n_inputs)
        out = u.copy()
        sat = self._saturating_coils
        if sat is not None:  # Electromagnet.effective_current(u) / core_gain, for all such coils at once
            j, gm1_isat, isat, gain = sat
            i = u[j]
            out[j] = (i + gm1_isat * np.tanh(i / isat)) / gain
        return out

    @property
    def _saturating_coils(self):
        """(indices, (core_gain - 1) I_sat, I_sat, core_gain) of the coils with a saturating core
        (the factors of ``Electromagnet.effective_current``), gathered once; None if there is none."""
        if "_sat" not in self.__dict__:
            coils = [(j, c) for j, c in enumerate(self.coils)
                     if isinstance(c, Electromagnet) and c.saturation_current is not None]
            self.__dict__["_sat"] = None if not coils else (
                np.array([j for j, _ in coils]),
                np.array([(c.core_gain - 1.0) * c.saturation_current for _, c in coils]),
                np.array([c.saturation_current for _, c in coils]), np.array([c.core_gain for _, c in coils]))
        return self.__dict__["_sat"]

    @property
    def saturating(self) -> bool:
        """True when some coil has a saturating core (its current law is not linear)."""
        return any(isinstance(c, Electromagnet) and c.saturation_current is not None for c in self.coils)

    def equivalent_limits(self) -> np.ndarray:
        """The current law at the limits, c_j(I_max,j) (A): the largest small-signal-equivalent
        current each coil can deliver (below I_max for a saturating core)."""
        return np.abs(self.current_law(np.asarray(self.limits, float)))

    def current_for_equivalent(self, u_eq):
        """Currents i with current_law(i) = ``u_eq`` (the inverse of the cores' saturation law),
        so that an allocation made on the small-signal matrix is delivered by the real coils."""
        u = np.asarray(u_eq, dtype=float).reshape(self.n_inputs)
        out = u.copy()
        for j, c in enumerate(self.coils):
            if isinstance(c, Electromagnet) and c.saturation_current is not None:
                out[j] = float(c.current_for_effective(u[j] * c.core_gain))
        return out

    def evaluate(self, points, u=None, R_WS=None, p_WS=None):
        u = np.zeros(self.n_inputs) if u is None else self.current_law(u)
        return super().evaluate(points, u)

    def field_magnitude_bound(self, points) -> np.ndarray:
        """Largest |B| (T) any currents within the limits can give at each of points (N, 3):
        sum_j |B_j(p, I_max,j)| (triangle inequality; the cores' saturation included)."""
        pts = np.asarray(points, float).reshape(-1, 3)
        return sum(np.linalg.norm(c.field(pts, float(lim)), axis=1) for c, lim in zip(self.coils, self.limits))

    def actuation_matrix(self, point) -> np.ndarray:
        """Per-ampere small-signal [b; g] (8, n) at ``point`` (paper eq. 9)."""
        from ..models.electromagnet import actuation_matrix
        return actuation_matrix(self.coils, np.asarray(point, float))


def make_current_source(a, path: str) -> CoilSetSource:
    """The field source of an ``ElectromagnetArray`` or ``HelmholtzMaxwellCoils`` config."""
    if isinstance(a, sc.HelmholtzMaxwellCoils):
        c = np.asarray(a.center, float)
        axes = np.eye(3)
        if a.helmholtz_constants:
            h = [HelmholtzPair.from_field_constant(c, axes[i], a.helmholtz_constants[i],
                                                   None if a.ideal_pairs else a.helmholtz_radii[i]) for i in range(3)]
        else:
            h = [HelmholtzPair(c, axes[i], radius=a.helmholtz_radii[i], turns=a.helmholtz_turns[i]) for i in range(3)]
        if a.maxwell_constants:
            m = [MaxwellPair.from_gradient_constant(c, axes[i], a.maxwell_constants[i],
                                                    None if a.ideal_pairs else a.maxwell_radii[i]) for i in range(3)]
        else:
            m = [MaxwellPair(c, axes[i], radius=a.maxwell_radii[i], turns=a.maxwell_turns[i]) for i in range(3)]
        system = HelmholtzMaxwellSystem(tuple(h), tuple(m))
        return CoilSetSource(a.name, system.coils, np.full(6, a.current_limit),
                             ["hx", "hy", "hz", "mx", "my", "mz"])
    if isinstance(a, sc.ElectromagnetArray):
        if not a.coils:
            raise ValueError(f"{path}.coils: an electromagnet array needs at least one coil")
        coils = []
        for j, k in enumerate(a.coils):
            try:
                gain, isat = _core_law(k)
                coils.append(Electromagnet(
                    center=np.asarray(k.center, float), axis=np.asarray(k.axis, float), radius=k.radius,
                    turns=k.turns, length=k.length, core=k.core, core_gain=gain,
                    saturation_current=isat, model=k.model))
            except ValueError as exc:
                raise ValueError(f"{path}.coils[{j}]: {exc}") from None
        names = [k.name if k.name != "coil" else f"coil{j}" for j, k in enumerate(a.coils)]
        _check_clearance(path, a.coils, names)
        return CoilSetSource(a.name, coils, [k.current_limit for k in a.coils], names)
    raise TypeError(f"{path}: {type(a).__name__} is not a current-driven actuator")


def _core_law(k: "sc.CoilConfig"):
    """(core_gain, saturation_current or None) of a coil config: given, or derived from the core's
    dimensions (``models.coil_core.cored_coil_parameters``)."""
    if k.core_radius > 0:
        if k.core != "ferrous":
            raise ValueError(f"core_radius {k.core_radius!r} m needs core: ferrous, got core: {k.core!r}")
        if k.core_gain != 1.0 or k.saturation_current != 0.0:
            raise ValueError("give either the core's dimensions (core_radius, core_length) or core_gain / "
                             "saturation_current, not both: the dimensions determine the gain and saturation")
        from ..models.coil_core import cored_coil_parameters

        return cored_coil_parameters(k.radius, k.turns, k.length, k.core_radius, k.core_length or k.length,
                                     k.core_polarization, k.core_permeability)
    return (k.core_gain if k.core == "ferrous" else 1.0), (k.saturation_current or None)


def _check_clearance(path: str, coils, names) -> None:
    """Coils whose bodies (winding cylinders, cores included) intersect are an error."""
    from ..models.coil_geometry import CoilBody, overlapping_pairs

    bodies = []
    for k in coils:
        outer = k.outer_radius or ((2.0 * k.radius - k.core_radius) if k.core_radius > 0 else k.radius)
        if outer < k.radius:
            raise ValueError(f"{path}: coil {k.name!r}: outer_radius {outer:g} m is below its mean radius {k.radius:g} m")
        bodies.append(CoilBody(np.asarray(k.center, float), np.asarray(k.axis, float), outer,
                               max(k.length, k.core_length)))
    for i, j, depth in overlapping_pairs(bodies):
        raise ValueError(f"{path}.coils: coils {names[i]!r} and {names[j]!r} intersect (by about {1e3 * depth:.0f} mm): "
                         "move them apart or make them smaller (radius, outer_radius, length, core_length)")

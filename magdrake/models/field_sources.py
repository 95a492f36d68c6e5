"""Field sources with a uniform evaluation interface, for superposition at robot magnets.

Every source evaluates the field ``B`` (N, 3) in T and gradient ``G`` (N, 3, 3) in T/m,
``G[k, i, j] = dB_i/dx_j``, at N world points, given its command vector ``u`` (coil currents in
A; empty for a permanent magnet) and, for a source carried by a moving body, its world pose
(rotation ``R_WS`` (3, 3) and position ``p_WS`` (3,)).

Current-driven sources are linear in ``u`` (paper eq. 9): ``[b; g] = B_bar(p) u``; their
:meth:`per_unit` gives the per-ampere field and gradient of each input, from which the
actuation matrix is built.  Superposition over sources is a plain sum (linear magnetostatics
in air).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from .dipole import dipole_field_and_gradient

__all__ = ["FieldSource", "DipoleSource", "LinearCurrentSource", "FixedPointField", "superpose"]


class FieldSource:
    """Base class.  Subclasses set ``name``, ``n_inputs`` and implement :meth:`evaluate`."""

    name: str = "source"
    n_inputs: int = 0
    #: True when the source is carried by a plant body (its pose is an input).
    moving: bool = False

    def evaluate(self, points, u=None, R_WS=None, p_WS=None):
        raise NotImplementedError


@dataclass
class DipoleSource(FieldSource):
    """A permanent magnet modelled as a point dipole (eq. 4-5).

    ``moment_S`` is the moment in the source frame S (A*m^2).  For a fixed magnet, S is the
    world frame placed at ``position``; for a magnet carried by a body the caller passes the
    body pose of the magnet frame at every evaluation.
    """

    name: str = "magnet"
    moment_S: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    moving: bool = False
    n_inputs: int = 0

    def __post_init__(self):
        self.moment_S = np.asarray(self.moment_S, dtype=float).reshape(3)
        self.position = np.asarray(self.position, dtype=float).reshape(3)

    def world_moment_and_position(self, R_WS=None, p_WS=None):
        if R_WS is None:
            return self.moment_S, self.position
        return np.asarray(R_WS) @ self.moment_S, np.asarray(p_WS, dtype=float)

    def evaluate(self, points, u=None, R_WS=None, p_WS=None):
        m, p = self.world_moment_and_position(R_WS, p_WS)
        return dipole_field_and_gradient(m, p, points)


@dataclass
class LinearCurrentSource(FieldSource):
    """A set of stationary current-driven elements, linear in their currents (eq. 9).

    ``per_unit(points) -> (Bu (N, n, 3), Gu (N, n, 3, 3))`` gives the field and gradient of each
    input at 1 A.  ``limits`` are the largest allowed |u| per input (A).
    """

    name: str = "coils"
    per_unit_fn: Callable = None
    n_inputs: int = 0
    limits: np.ndarray = None
    input_names: Sequence[str] = ()

    def __post_init__(self):
        if self.limits is None:
            self.limits = np.full(self.n_inputs, np.inf)
        self.limits = np.asarray(self.limits, dtype=float).reshape(self.n_inputs)

    def per_unit(self, points):
        return self.per_unit_fn(np.atleast_2d(points))

    def _loop_set(self):
        """(LoopSet of every loop, A-turns per ampere (L,), input index (L,), per-ampere
        weights (n, L)) when each input is a coil made of exact loops
        (``coils[j].loop_elements()``), else None; built and validated once, then cached."""
        cached = self.__dict__.get("_loops_cache")
        if cached is None:
            coils = getattr(self, "coils", None)
            elements = [getattr(c, "loop_elements", lambda: None)() for c in coils] if coils else [None]
            if len(elements) != self.n_inputs or any(e is None for e in elements):
                cached = False
            else:
                from .loop import LoopSet

                centers, axes, radii, weights = (np.concatenate([e[i] for e in elements]) for i in range(4))
                index = np.concatenate([np.full(len(e[3]), j) for j, e in enumerate(elements)])
                S = np.zeros((self.n_inputs, len(index)))
                S[index, np.arange(len(index))] = weights
                cached = (LoopSet(centers, axes, radii), weights, index, S)
            self.__dict__["_loops_cache"] = cached
        return cached or None

    def per_unit_actuation(self, point) -> np.ndarray:
        """Per-ampere actuation matrix B-bar (8, n) at ``point`` (3,) (eq. 9): column j is
        [b_j; g_j] for 1 A in input j, g the 5-vector [G_xx, G_xy, G_xz, G_yy, G_yz] of eq. 7,
        from one vectorised evaluation of all inputs (the cached loop set when the inputs are
        coils made of loops, else :meth:`per_unit`)."""
        loops = self._loop_set()
        x = np.asarray(point, dtype=float).reshape(1, 3)
        if loops is None:
            Bu, Gu = self.per_unit(x)
            Bu, Gu = Bu[0], Gu[0]
        else:
            B, G = loops[0].combine(x, loops[3])  # (n, 1, 3), (n, 1, 3, 3)
            Bu, Gu = B[:, 0], G[:, 0]
        g = Gu.reshape(-1, 9)[:, [0, 1, 2, 4, 5]]
        return np.concatenate((Bu, g), axis=1).T

    def loop_plan(self):
        """(LoopSet, A-turns per ampere (L,), input index (L,), current law or None) when every
        input is a coil made of exact loops, else None: what a caller needs to evaluate
        :meth:`field_and_gradient` itself (``MagneticWrench``'s per-step float path)."""
        loops = self._loop_set()
        if loops is None:
            return None
        return loops[0], loops[1], loops[2], getattr(self, "current_law", None)

    def field_and_gradient(self, points, u=None):
        """Total field (N, 3) and gradient (N, 3, 3) for command ``u``: the same quantity as
        :meth:`evaluate` (B = sum_j c_j(u_j) b_j, eq. 9, with the source's ``current_law`` c_j
        when it has one).  For coils made of loops it evaluates every loop once at its own
        current (A-turns per ampere x c_j(u_j)) and sums (``LoopSet.combine`` with one row of
        weights): the field of a loop is linear in its current, so this is eq. 9 without forming
        the per-ampere columns."""
        loops = self._loop_set()
        if loops is None:
            return self.evaluate(points, u)
        law = getattr(self, "current_law", None)
        if u is None:
            ueff = np.zeros(self.n_inputs)
        else:
            ueff = law(u) if law is not None else np.asarray(u, dtype=float).reshape(self.n_inputs)
        loop_set, weights, index, _ = loops
        B, G = loop_set.combine(np.atleast_2d(points), (weights * ueff[index])[None])
        return B[0], G[0]

    def evaluate(self, points, u=None, R_WS=None, p_WS=None):
        u = np.zeros(self.n_inputs) if u is None else np.asarray(u, dtype=float).reshape(self.n_inputs)
        Bu, Gu = self.per_unit(points)
        return np.einsum("knc,n->kc", Bu, u), np.einsum("knij,n->kij", Gu, u)

    def fixed_point_field(self, points) -> "FixedPointField":
        """The field at fixed ``points`` (N, 3) as a function of the command: the per-ampere
        fields (N, n, 3) are evaluated once (the geometry is constant), each call is then one
        product, with no gradient.  Equal to ``evaluate(points, u)[0]`` to the last bit (the same
        per-ampere columns, the same contraction, the source's ``current_law`` when it has one)."""
        Bu, _ = self.per_unit(np.atleast_2d(np.asarray(points, dtype=float)))
        return FixedPointField(np.ascontiguousarray(Bu), self.n_inputs, getattr(self, "current_law", None))


class FixedPointField:
    """``B(u)`` (N, 3) at fixed points from constant per-ampere fields ``Bu`` (N, n, 3) T/A
    (see :meth:`LinearCurrentSource.fixed_point_field`); ``law`` maps commands to the effective
    currents (None: linear)."""

    def __init__(self, Bu: np.ndarray, n_inputs: int, law=None):
        self.Bu = np.asarray(Bu, dtype=float)
        self.Bu.setflags(write=False)
        self.n_inputs = int(n_inputs)
        self._law = law

    def __call__(self, u=None) -> np.ndarray:
        if u is None:
            u = np.zeros(self.n_inputs)
        elif self._law is not None:
            u = self._law(u)
        else:
            u = np.asarray(u, dtype=float).reshape(self.n_inputs)
        return np.einsum("knc,n->kc", self.Bu, u)


def superpose(contributions):
    """Sum a sequence of (B, G) pairs (all of the same point count)."""
    B = None
    G = None
    for b, g in contributions:
        B = b if B is None else B + b
        G = g if G is None else G + g
    return B, G

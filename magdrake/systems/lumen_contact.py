"""Lumen-wall contact from the exact centerline: geometry (pure numpy) and a vectorised force system.

The geometry (:class:`LumenGeometry`, :func:`tube_frames`, :func:`smooth_min_weights`: signed
distance, wall normal, wall pieces) lives in :mod:`magdrake.models.anatomy.lumen_geometry` and is
re-exported here; :func:`explicit_stability_numbers` and :func:`stable_penalty` use numpy only;
the Drake part is :class:`LumenContactForce`.

Contact force (:class:`LumenContactForce`)
------------------------------------------
Every rod body carries ``samples_per_body`` = S points at the midpoints of S equal parts of its
axis.  A point at signed lumen distance phi with rod radius a penetrates the wall by
delta = phi + a, and the wall force on the rod there is

    f_n = -(k delta + c v_n)_+ n                 (linear spring-dashpot, never adhesive)
    f_t = -mu f_N v_t / sqrt(|v_t|^2 + v_s^2)     (Coulomb friction, regularised below v_s)

with v_n = v_P . n, v_t = v_P - v_n n the point velocity relative to the fixed wall and f_N the
normal force magnitude.  The forces are summed per body and applied as
``ExternallyAppliedSpatialForce``, i.e. *explicitly*: the plant sees a force computed from the
state at the start of the step.  The semi-implicit Euler step of m x'' = -k x - c x' is stable
iff a + 2 b < 4 and b < 2 with a = k dt^2 / m and b = c dt / m (Stormer-Verlet interval), and the
friction regularisation acts like a damper c_t = mu f_N / v_s (b_t = c_t dt / m < 2); m is the
mass share of a sample point, m_body / S (:func:`explicit_stability_numbers` has the argument).
Explicit penalty contact is therefore limited to k <~ m / dt^2: for the 2.7 mg sample point of a
7.5 mm catheter segment at 1 ms that is 2.7 N/m, i.e. millimetre penetrations, unless the mass
is scaled up (docs/contact.md).
"""
from __future__ import annotations

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialForce, SpatialVelocity
from pydrake.multibody.plant import ExternallyAppliedSpatialForce
from pydrake.multibody.tree import BodyIndex
from pydrake.systems.framework import LeafSystem

from ..models.anatomy.lumen_geometry import LumenGeometry, LumenQuery, WallPieces, smooth_min_weights, tube_frames
from .magnetic_wrench import applied_force

__all__ = [
    "LumenGeometry",
    "tube_frames",
    "LumenQuery",
    "WallPieces",
    "smooth_min_weights",
    "explicit_stability_numbers",
    "stable_penalty",
    "LumenContactForce",
]


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (n,3) arrays (faster than np.cross for small n)."""
    return np.stack([a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1],
                     a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                     a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]], axis=1)


def explicit_stability_numbers(*, stiffness: float, damping: float, point_mass: float, time_step: float,
                               friction_damping: float = 0.0) -> dict:
    """Stability numbers of an explicit spring-dashpot force on a sample point of mass m.

    With a = k dt^2 / m and b = c dt / m the semi-implicit Euler step of m x'' = -k x - c x' has
    the characteristic polynomial z^2 - (2 - a - b) z + (1 - b), stable iff 0 <= b < 2 and
    a + 2 b < 4 (the Stormer-Verlet interval, Hairer, Lubich & Wanner, *Geometric Numerical
    Integration*, for b = 0).  The tangential friction regularisation acts as a damper of
    coefficient c_t = mu f_N / v_s: b_t = c_t dt / m < 2.  Returns ``{"normal": a + 2 b,
    "friction": b_t}`` (limits 4 and 2).  For S equally spaced samples per body (midpoint
    positions) m = m_body / S is the right mass: the translation mode of a rigid body on S
    springs has w^2 = S k / m_body, its rotation w^2 = (S^2 - 1) k / (S m_body), and the joints
    only constrain the bodies further, which cannot raise the largest eigenvalue of M^-1 K
    (Rayleigh quotient on a subspace).
    """
    for name, v in (("stiffness", stiffness), ("point_mass", point_mass), ("time_step", time_step)):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be positive and finite, got {v!r}")
    if not (math.isfinite(damping) and damping >= 0):
        raise ValueError(f"damping must be finite and >= 0, got {damping!r}")
    h, m = time_step, point_mass
    return {"normal": (stiffness * h * h + 2.0 * damping * h) / m, "friction": friction_damping * h / m}


def stable_penalty(point_mass: float, time_step: float, *, stability: float = 1.0,
                   damping_ratio: float = 0.5) -> tuple[float, float]:
    """Penalty stiffness k = s m / dt^2 and damping c = 2 zeta sqrt(k m) for a stability number s.

    With s = 1 and zeta = 0.5 the explicit number a + 2 b = s + 4 zeta sqrt(s) = 3 < 4 (see
    :func:`explicit_stability_numbers`).  Returns (k N/m, c N s/m).
    """
    k = stability * point_mass / time_step**2
    return k, 2.0 * damping_ratio * math.sqrt(k * point_mass)


class LumenContactForce(LeafSystem):
    """Penalty lumen-wall contact on continuum-robot bodies, as ExternallyAppliedSpatialForce.

    For every body of the given robots, ``samples_per_body`` points at the midpoints of equal
    sub-intervals of the body's axis (x from its proximal end, length = the body length) are
    tested against the :class:`LumenGeometry`: penetration delta = phi + a (a = rod radius), force
    on the rod  f = -(k delta + c v_n)_+ n - mu f_N v_t / sqrt(|v_t|^2 + v_s^2)  (module
    docstring).  The friction regularisation is adapted per point so that its explicit number
    stays below ``friction_stability``: v_s = max(``slip_velocity``, mu f_N dt / (s_f m)), with m
    the point's mass share; the friction is then exact Coulomb for |v_t| >> v_s.  Forces are
    summed per body (force and moment about the body origin, world frame).

    Ports
    -----
    Inputs ``body_poses`` and ``body_spatial_velocities`` (the plant's outputs of those names).
    Outputs ``spatial_forces`` (list of ExternallyAppliedSpatialForce, for the plant's
    ``applied_spatial_force`` input) and ``contact_summary`` = [total normal force N (sum of
    f_N), largest body contact force |F_b| N, sum of |F_b| N, max penetration m (0 if none),
    number of points in contact, tip-body contact force |F| N].

    Parameters: ``plant`` (finalised), ``geometry``, ``robots`` (ContinuumRobotHandle list),
    ``stiffness`` N/m per point, ``damping`` N s/m per point, ``friction`` mu, ``time_step`` s
    (default the plant's), ``samples_per_body``, ``slip_velocity`` m/s.
    """

    SUMMARY = ("total_normal_force_N", "max_body_force_N", "sum_body_force_N", "max_penetration_m",
               "contact_points", "tip_force_N")

    def __init__(self, plant, geometry: LumenGeometry, robots, *, stiffness: float, damping: float = 0.0,
                 friction: float = 0.1, time_step: float | None = None, samples_per_body: int = 3,
                 slip_velocity: float = 1e-3, friction_stability: float = 0.5):
        super().__init__()
        if not plant.is_finalized():
            raise ValueError("LumenContactForce needs a finalised plant")
        if not isinstance(geometry, LumenGeometry):
            raise ValueError(f"geometry must be a LumenGeometry, got {type(geometry).__name__}")
        for name, v in (("stiffness", stiffness), ("slip_velocity", slip_velocity),
                        ("friction_stability", friction_stability)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be positive and finite, got {v!r}")
        for name, v in (("damping", damping), ("friction", friction)):
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {v!r}")
        if int(samples_per_body) != samples_per_body or samples_per_body < 1:
            raise ValueError(f"samples_per_body must be an integer >= 1, got {samples_per_body!r}")
        robots = list(robots) if isinstance(robots, (list, tuple)) else [robots]
        if not robots:
            raise ValueError("robots must hold at least one ContinuumRobotHandle")
        self._geometry = geometry
        self._k, self._c, self._mu = float(stiffness), float(damping), float(friction)
        self._vs, self._sf = float(slip_velocity), float(friction_stability)
        self._dt = float(plant.time_step() if time_step is None else time_step)
        if not self._dt > 0:
            raise ValueError("time_step must be > 0 (or a discrete plant)")
        S = int(samples_per_body)
        idx, s, a, m, tip = [], [], [], [], []
        for h in robots:
            lengths = np.asarray(h.params.body_lengths, float)
            for i, body in enumerate(h.bodies):
                idx.append(int(body.index()))
                s.append((np.arange(S) + 0.5) / S * lengths[i])
                a.append(0.5 * float(h.params.outer_diameter))
                m.append(body.default_mass() / S)
                tip.append(body.index() == h.tip_body.index())
        self._idx = np.array(idx)
        self._s = np.array(s)                         # (n, S) arc offsets from the body origin
        self._a = np.repeat(np.array(a)[:, None], S, axis=1).ravel()
        self._m = np.repeat(np.array(m)[:, None], S, axis=1).ravel()
        self._tip = np.array(tip)
        self._S = S
        self._body_indices = [BodyIndex(int(i)) for i in self._idx]  # force objects are made per evaluation
        self._poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self._vels = self.DeclareAbstractInputPort("body_spatial_velocities", AbstractValue.Make([SpatialVelocity()]))
        self.DeclareAbstractOutputPort("spatial_forces", lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]),
                                       self._calc_forces)
        self.DeclareVectorOutputPort("contact_summary", len(self.SUMMARY), self._calc_summary)

    @property
    def geometry(self) -> LumenGeometry:
        return self._geometry

    def stability_numbers(self) -> dict:
        """Explicit stability numbers at the lightest sample point (limits: normal 4, friction 2)."""
        return explicit_stability_numbers(stiffness=self._k, damping=self._c, point_mass=float(self._m.min()),
                                          time_step=self._dt, friction_damping=self._sf * float(self._m.min()) / self._dt)

    def compute(self, poses, velocities):
        """Per-body wall force and moment (n,3), (n,3) world, and the summary vector."""
        n, S = len(self._idx), self._S
        M = np.array([poses[i].GetAsMatrix34() for i in self._idx])            # (n,3,4)
        o = M[:, :, 3]
        r = (self._s[:, :, None] * M[:, None, :, 0]).reshape(-1, 3)            # p - o, (n S, 3)
        P = np.repeat(o, S, axis=0) + r
        q = self._geometry.query(P)
        delta = q.phi + self._a
        hi = np.nonzero((delta > 0.0) & (delta < np.inf))[0]     # beyond an opening / far out: none
        F = np.zeros((n, 3))
        T = np.zeros((n, 3))
        summary = np.zeros(len(self.SUMMARY))
        if not len(hi):
            return F, T, summary
        body = hi // S
        Vb = np.array([velocities[self._idx[i]].get_coeffs() for i in np.unique(body)])
        V = np.zeros((n, 6))
        V[np.unique(body)] = Vb
        w, v0 = V[body, :3], V[body, 3:]
        rh = r[hi]
        v = v0 + _cross(w, rh)
        nrm = q.normal[hi]
        vn = (v * nrm).sum(axis=1)
        fN = np.maximum(self._k * delta[hi] + self._c * vn, 0.0)
        vt = v - vn[:, None] * nrm
        vs = np.maximum(self._vs, self._mu * fN * self._dt / (self._sf * self._m[hi]))
        ft = -(self._mu * fN / np.sqrt((vt * vt).sum(axis=1) + vs * vs))[:, None] * vt
        f = -fN[:, None] * nrm + ft
        fa = np.zeros((n * S, 3))
        fa[hi] = f
        ta = np.zeros((n * S, 3))
        ta[hi] = _cross(rh, f)
        F = fa.reshape(n, S, 3).sum(axis=1)
        T = ta.reshape(n, S, 3).sum(axis=1)
        Fb = np.sqrt((F * F).sum(axis=1))
        summary[:] = [fN.sum(), Fb.max(), Fb.sum(), delta[hi].max(), len(hi),
                      Fb[self._tip].max() if self._tip.any() else 0.0]
        return F, T, summary

    def _eval(self, context):
        return self.compute(self._poses.Eval(context), self._vels.Eval(context))

    def _calc_forces(self, context, output):
        F, T, _ = self._eval(context)
        out = []
        for i in np.nonzero(np.any(F != 0.0, axis=1))[0]:
            out.append(applied_force(self._body_indices[i], np.zeros(3), T[i], F[i]))
        output.set_value(out)

    def _calc_summary(self, context, output):
        output.SetFromVector(self._eval(context)[2])

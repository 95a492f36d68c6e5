"""``RodController``: steering law + actuator allocation for one rod (``rod`` package docstring)."""
from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from ...models.pid import PID
from ...models.vectors import unit_vector
from ..events import EventWriter, declare_event_state
from .directions import cross3, orientation_error3
from .ports import COMMAND_SIZE, TIP_STATE_SIZE

__all__ = ["RodController"]


_SHARED = frozenset((bool, int, float, str, type(None), np.float64, np.int64, np.bool_))


def _copy_value(v, memo):
    """A copy of an attribute value: arrays and tuples of arrays copied flat, immutable scalars
    shared, anything else deep-copied."""
    t = type(v)
    if t is np.ndarray:
        return v.copy()
    if t in _SHARED:
        return v
    if isinstance(v, np.ndarray):
        return v.copy()
    if v is None or isinstance(v, (bool, int, float, str, np.floating, np.integer)):
        return v
    if t is tuple and all(type(x) is np.ndarray for x in v):
        return tuple([x.copy() for x in v])
    if isinstance(v, tuple) and all(isinstance(x, np.ndarray) for x in v):
        return tuple(x.copy() for x in v)
    return copy.deepcopy(v, memo)


def _clone(obj, memo):
    """Deep copy of a plain object (a PID) attribute by attribute, without copy.deepcopy's
    generic machinery (Drake clones the controller's abstract state at every update)."""
    c = object.__new__(type(obj))
    c.__dict__.update({k: _copy_value(v, memo) for k, v in obj.__dict__.items()})
    return c


@dataclass
class _CtrlState:
    pid: object
    lateral: object
    targets: np.ndarray
    desired: np.ndarray
    diagnostics: np.ndarray
    backend: dict

    def __deepcopy__(self, memo):
        return _CtrlState(_clone(self.pid, memo), _clone(self.lateral, memo), self.targets.copy(), self.desired.copy(),
                          self.diagnostics.copy(), {k: _copy_value(v, memo) for k, v in self.backend.items()})


class RodController(LeafSystem):
    """Steering law + allocation for one rod (module docstring).

    Parameters: ``backend`` (:class:`CurrentBackend` / :class:`ArmBackend`), ``steering``
    ("field" / "heading"), ``force`` ("none" / "zero" / "lateral"), ``field_magnitude`` (T),
    orientation PID ``gains`` (kp, ki, kd) with ``max_torque``, lateral ``lateral_gains`` with
    ``max_force`` and ``path`` (a ``PathTrajectory``; needed for "lateral"); ``bending_stiffness``
    EI > 0 adds the path-curvature feed-forward torque EI t x t' (:meth:`curvature_torque`);
    ``lookahead`` l_a > 0 steers the heading PID to unit(d + e_lat / l_a) instead of d (e_lat the
    lateral error to the closest path point: the tip aims back at the path; the logged desired
    heading stays d, the path tangent). ``feedforward`` "statics" adds the tabled tip wrench of
    ``statics_table`` (q, F, tau[, tip heading]) at the insertion; with the heading column the
    heading PID aims at the table's tip direction instead of d (:meth:`statics_heading`).
    Inputs ``command`` (4), ``tip_state`` (13).  Outputs ``desired_heading`` (3), ``targets``
    (3 or 6: the allocation rows), ``diagnostics`` (5: rank (coils) or smallest singular value
    of the weighted task Jacobian (arm), model |b| (T), |f| (N), |tau| (N m) at the magnet, and
    the allocation residual), plus the backend's ports.
    """

    DIAGNOSTICS = ("alloc_rank", "model_field_T", "model_force_N", "model_torque_Nm", "alloc_residual")

    def __init__(self, backend, *, period: float, offset: float, steering: str, force: str,
                 field_magnitude: float, initial_direction, gains=(2e-4, 4e-4, 0.0), max_torque: float = 1e-3,
                 lateral_gains=(0.05, 0.0, 0.0), max_force: float = 2e-3, path=None, events: bool = True,
                 torque_as_field: bool = False, bending_stiffness: float = 0.0, parallel_field: float = 0.0,
                 lookahead: float = 0.0, feedforward: str = "curvature", statics_table=None,
                 axial_gain: float = 0.0, path_q_ref: float = 0.0):
        super().__init__()
        if steering not in ("field", "heading"):
            raise ValueError(f"steering must be 'field' or 'heading', got {steering!r}")
        if force not in ("none", "zero", "lateral"):
            raise ValueError(f"force must be 'none', 'zero' or 'lateral', got {force!r}")
        if force == "lateral" and path is None:
            raise ValueError("force 'lateral' needs a path")
        self.backend, self.period = backend, float(period)
        self.steering, self.force, self.bmag = steering, force, float(field_magnitude)
        self.events = bool(events)
        self.path = path
        self.torque_as_field = bool(torque_as_field) and steering == "heading"
        self.bending_stiffness = float(bending_stiffness)
        self.max_torque = float(max_torque)
        if feedforward not in ("curvature", "uniform_bending", "statics"):
            raise ValueError(f"feedforward must be 'curvature', 'uniform_bending' or 'statics', got {feedforward!r}")
        if feedforward == "statics" and statics_table is None:
            raise ValueError("feedforward 'statics' needs statics_table (free lengths, tip forces, tip torques)")
        self.feedforward = feedforward
        self._statics = None
        self._statics_heading = None
        if statics_table is not None:
            q, F, tau, *rest = (np.asarray(a, float) for a in statics_table)
            heading = rest[0] if rest else None
            if (q.ndim != 1 or F.shape != (len(q), 3) or tau.shape != (len(q), 3) or np.any(np.diff(q) <= 0)
                    or len(rest) > 1 or (heading is not None and heading.shape != (len(q), 3))):
                raise ValueError("statics_table must be (q (n,) increasing, F (n, 3), tau (n, 3)[, tip heading (n, 3)])")
            self._statics = (q, F, tau)
            self._statics_heading = heading
        self.lookahead = float(lookahead)
        if not (math.isfinite(self.lookahead) and self.lookahead >= 0) or (self.lookahead > 0 and path is None):
            raise ValueError(f"lookahead must be >= 0 (m) and needs a path, got {lookahead!r}")
        self.parallel_field = float(parallel_field)
        if not (math.isfinite(self.parallel_field) and self.parallel_field >= 0):
            raise ValueError(f"parallel_field must be >= 0 (T), got {parallel_field!r}")
        if self.bending_stiffness < 0 or (self.bending_stiffness > 0 and path is None):
            raise ValueError("bending_stiffness (curvature feed-forward) must be >= 0 and needs a path")
        first = "field" if steering == "field" or self.torque_as_field else "torque"
        self.mode = first + ("" if force == "none" else "_force")
        self.rows = 3 if force == "none" else 6
        if path is not None:
            n = max(int(math.ceil(path.total_length / 5e-4)), 2)
            self._s_grid = np.linspace(0.0, path.total_length, n + 1)
            self._p_grid = path.position_at_arclength(self._s_grid)
            # the tangents at the same samples, evaluated once (the same values per sample)
            self._t_grid = path.tangent_at_arclength(self._s_grid)
        kp, ki, kd = gains
        pid = PID(kp, ki, kd, dim=3, derivative_tau=2.0 * self.period, output_limit=max_torque,
                  integral_limit=max_torque / ki if ki > 0 else None)
        lkp, lki, lkd = lateral_gains
        self.max_force = float(max_force)
        self.axial_gain, self.path_q_ref = float(axial_gain), float(path_q_ref)
        if not (math.isfinite(self.axial_gain) and self.axial_gain >= 0):
            raise ValueError(f"axial_gain must be >= 0 (N/m), got {axial_gain!r}")
        lat = PID(lkp, lki, lkd, dim=3, derivative_tau=2.0 * self.period, output_limit=max_force,
                  integral_limit=max_force / lki if lki > 0 else None)
        d0 = unit_vector(initial_direction, "initial_direction", dim=3, tol=1e-12)
        init = _CtrlState(pid, lat, np.zeros(self.rows), d0, np.zeros(5), backend.initial())
        self._state = self.DeclareAbstractState(AbstractValue.Make(init))
        if self.events:  # the allocation's saturation / rank / singularity events: Context state
            declare_event_state(self)
        self._command = self.DeclareVectorInputPort("command", COMMAND_SIZE)
        self._tip = self.DeclareVectorInputPort("tip_state", TIP_STATE_SIZE)
        self.DeclarePeriodicUnrestrictedUpdateEvent(self.period, offset, self._update)
        get = lambda c: c.get_abstract_state(self._state).get_value()
        self.DeclareVectorOutputPort("desired_heading", 3, lambda c, o: o.SetFromVector(get(c).desired),
                                     prerequisites_of_calc={self.all_state_ticket()})
        self.DeclareVectorOutputPort("targets", self.rows, lambda c, o: o.SetFromVector(get(c).targets),
                                     prerequisites_of_calc={self.all_state_ticket()})
        self.DeclareVectorOutputPort("diagnostics", 5, lambda c, o: o.SetFromVector(get(c).diagnostics),
                                     prerequisites_of_calc={self.all_state_ticket()})
        backend.declare_outputs(self, self._state)

    def field_for_torque(self, tau, m):
        """Field of magnitude B_ref whose torque on m is tau, on the stable side of m.

        b = B_ref (cos(a) m^ + sin(a) (t^ x m^)), sin(a) = min(1, |tau| / (|m| B_ref)), so that
        m x b = |m| B_ref sin(a) t^ = tau (saturated at a = 90 deg, the maximum torque).  A pure
        torque target (eq. 33) is also met by a field *anti*-parallel to m, an unstable
        equilibrium into which a permanent magnet's allocation can drift (the tip then flips).
        """
        nm, nt = np.linalg.norm(m), np.linalg.norm(tau)
        mh = m / nm
        if nt <= 1e-300:
            return self.bmag * mh
        a = math.asin(min(1.0, nt / (nm * self.bmag)))
        return self.bmag * (math.cos(a) * mh + math.sin(a) * cross3(tau / nt, mh))

    def perpendicular_field_for_torque(self, tau, m):
        """b = B_par m^ + (tau x m) / |m|^2: the least field whose torque on m is tau (m x b = tau
        for tau normal to m), plus a fixed component ``parallel_field`` along m that keeps the
        magnet on the stable side (a field anti-parallel to m is an unstable equilibrium)."""
        nm = np.linalg.norm(m)
        return self.parallel_field * m / nm + cross3(tau, m) / nm**2

    def uniform_bending_torque(self, p, q, q_min: float = 1e-3, ds: float = 2e-3):
        """Feed-forward tip torque that bends the free length q uniformly by the path's turning
        over the last q of arc length before the tip's closest path point s: a clamped rod under
        an end moment tau is an arc of curvature tau / EI, so tau_ff = EI K / q with
        K = int_{s-q}^{s} t x t' ds' (the turning angle times the bending axis, summed as
        t_i x t_{i+1} over ds samples; well defined at a 180 deg turn)."""
        _, _, s = self.closest_path_point(p)
        q = max(float(q), q_min)
        s0 = max(s - q, 0.0)
        n = max(int(math.ceil((s - s0) / ds)), 1)
        T = self.path.tangent_at_arclength(np.linspace(s0, s, n + 1))
        K = np.sum(np.cross(T[:-1], T[1:]), axis=0)
        return self.bending_stiffness * K / q

    def curvature_torque(self, p, ds: float = 2e-3):
        """Feed-forward tip torque tau_ff = EI t x dt/ds at the path point closest to p: the end
        moment that bends the tip to the path's curvature (Euler-Bernoulli M = EI kappa, with
        kappa b = t x t'); central difference over +-ds."""
        _, tan, s = self.closest_path_point(p)
        L = self.path.total_length
        s0, s1 = max(s - ds, 0.0), min(s + ds, L)
        if s1 - s0 <= 0:
            return np.zeros(3)
        t0, t1 = self.path.tangent_at_arclength(np.array([s0, s1]))
        return self.bending_stiffness * cross3(tan, (t1 - t0) / (s1 - s0))

    def statics_wrench(self, q):
        """(F, tau) of the quasi-static feed-forward table at insertion q (linear interpolation,
        held beyond its ends): the tip wrench that holds the rod's free length on the path
        (:func:`magdrake.models.rod_statics.tip_wrench_table`)."""
        qs, F, tau = self._statics
        f = np.array([np.interp(q, qs, F[:, k]) for k in range(3)])
        t = np.array([np.interp(q, qs, tau[:, k]) for k in range(3)])
        return f, t

    def statics_heading(self, q):
        """Unit tip direction of the feed-forward table's rod shape at insertion q (interpolated)."""
        qs, H = self._statics[0], self._statics_heading
        return unit_vector(np.array([np.interp(q, qs, H[:, k]) for k in range(3)]), "statics heading", dim=3, tol=1e-12)

    def closest_path_point(self, p):
        """(point, unit tangent, arc length) of the path sample closest to p."""
        k = int(np.argmin(np.einsum("ij,ij->i", self._p_grid - p, self._p_grid - p)))
        return self._p_grid[k], self._t_grid[k], self._s_grid[k]

    def targets_for(self, s: _CtrlState, u, x):
        """Allocation rows for command u and tip state x (updates the PID states in s)."""
        # the feed-forward table's (F, tau) at this tick's insertion, interpolated once
        statics = self.statics_wrench(float(x[6])) if self.feedforward == "statics" else None
        d = u[1:4]
        nd = np.linalg.norm(d)
        d = d / nd if nd > 1e-12 else s.desired
        h = x[3:6] / np.linalg.norm(x[3:6])
        m = x[10:13]
        if self.steering == "field":
            first = self.bmag * d
        else:
            aim = d
            if self.feedforward == "statics" and self._statics_heading is not None:
                # Steer to the tip direction of the feed-forward's rod shape (the path tangent for
                # the exact wrench; off it where a weak array's compromise trades heading for force).
                aim = self.statics_heading(float(x[6]))
            if self.lookahead > 0:
                # Path guidance: aim at the path, a look-ahead distance ahead (d + e_lat / l_a).
                c, tan, _ = self.closest_path_point(x[0:3])
                e = c - x[0:3]
                aim = unit_vector(d + (e - (e @ tan) * tan) / self.lookahead, "aimed heading", dim=3, tol=1e-12)
            tau = s.pid.update(orientation_error3(h, aim), self.period)
            if self.feedforward == "statics":
                tau = tau + statics[1]
            elif self.bending_stiffness > 0:
                tau = tau + (self.uniform_bending_torque(x[0:3], float(x[6])) if self.feedforward == "uniform_bending"
                             else self.curvature_torque(x[0:3]))
            if self.feedforward == "statics" or self.bending_stiffness > 0:
                nt = float(np.linalg.norm(tau))
                if nt > self.max_torque:  # feed-forward + PID within the torque clamp
                    tau = tau * (self.max_torque / nt)
            mh = m / np.linalg.norm(m) if np.linalg.norm(m) > 0 else h
            first = tau - (tau @ mh) * mh
            if self.torque_as_field:
                first = (self.perpendicular_field_for_torque(first, m) if self.parallel_field > 0
                         else self.field_for_torque(first, m))
        rows = [first]
        if self.force == "zero":
            rows.append(np.zeros(3))
        elif self.force == "lateral":
            c, tan, s_tip = self.closest_path_point(x[0:3])
            e = c - x[0:3]
            f = s.lateral.update(e - (e @ tan) * tan, self.period)
            if self.axial_gain > 0:
                # Pull along the path on the tip's lag behind its commanded arc length q - q_ref.
                if s_tip >= self.path.total_length or s_tip <= 0.0:  # past an end: along its tangent line
                    s_tip -= float(e @ tan)
                s_cmd = min(max(float(x[6]) - self.path_q_ref, 0.0), self.path.total_length)
                f = f + self.axial_gain * (s_cmd - s_tip) * tan
            if self.feedforward == "statics":
                f = f + statics[0]
                nf = float(np.linalg.norm(f))
                if nf > self.max_force:  # feed-forward + PID within the force clamp
                    f = f * (self.max_force / nf)
            rows.append(f)
        return d, np.concatenate(rows)

    def _update(self, context, state):
        # Drake hands the update a copy of the context's state (``state``): change that copy's
        # value in place instead of deep-copying the context's value once more.
        s = state.get_mutable_abstract_state(self._state).get_mutable_value()
        u = self._command.Eval(context)
        x = self._tip.Eval(context)
        s.desired, s.targets = self.targets_for(s, u, x)
        t = context.get_time()
        events = EventWriter(self, context, state) if self.events else None
        s.diagnostics = self.backend.solve(s.backend, s.targets, x[7:10], x[10:13], t, self.period, events)

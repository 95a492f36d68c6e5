"""``RollingFieldController``: a rotating uniform field makes a capsule roll (validation II).

A capsule whose magnet is magnetised across its long axis follows a field rotating about an
axis a; lying on a surface with normal n it rolls about a and moves along d = a x n at
v = omega r (no slip).  To move towards the desired point p* the controller sets

    d = unit(t + e_lat / L)          (path tangent t = v*/|v*| plus the lateral error over a
                                      look-ahead distance L, all in the surface plane)
    a = n x d                        (rotation axis, turned at most ``max_turn_rate``)
    b(t) = B0 [cos(phi) n + sin(phi) (a x n)],  dphi/dt = omega = v_ref / r

with v_ref = max(0, |v*| + k_p e_along) (e_along: along-track error), and solves
the coil currents for b at the capsule with the bounded least-squares field allocation.

Ports
-----
Inputs: ``desired`` (9: p*, v*, heading*), ``poses`` (6: p, m_hat).
Outputs: ``currents`` (n, A); ``rotation_axis`` (3).
"""
from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from ..models.allocation import ElectromagnetAllocator
from .events import EventWriter, declare_event_state


@dataclass
class _State:
    phi: float
    axis: np.ndarray
    currents: np.ndarray
    corner: np.ndarray | None = None  # target rotation axis of a corner being turned


class RollingFieldController(LeafSystem):
    def __init__(self, source, *, field_magnitude: float, capsule_radius: float, period: float,
                 surface_normal=(0.0, 0.0, 1.0), kp: float = 2.0, max_turn_rate: float = np.radians(180.0),
                 initial_axis=None, lookahead: float = 0.01, tolerance: float = 0.002, events: bool = True,
                 name: str = "coils"):
        super().__init__()
        self._src = source
        # The per-ampere actuation matrix: one vectorised evaluation of all coils when the source
        # offers it (LinearCurrentSource.per_unit_actuation, the same matrix as actuation_matrix).
        self._actuation = getattr(source, "per_unit_actuation", None) or source.actuation_matrix
        self._alloc = ElectromagnetAllocator(source.limits, mode="field", field_ref=field_magnitude)
        self._b0 = float(field_magnitude)
        self._r = float(capsule_radius)
        self._period = float(period)
        n = np.asarray(surface_normal, float)
        self._n = n / np.linalg.norm(n)
        self._kp = float(kp)
        self._turn = float(max_turn_rate)
        self._lookahead = float(lookahead)
        self._corner = np.radians(15.0)
        self._corner_rate = 0.5 * np.pi  # rad/s: field brought horizontal within ~1 s at a corner
        self._tolerance = float(tolerance)
        self._events = bool(events)
        self._name = name
        a0 = np.array([0.0, 1.0, 0.0]) if initial_axis is None else np.asarray(initial_axis, float)
        a0 = a0 - (a0 @ self._n) * self._n
        self._desired = self.DeclareVectorInputPort("desired", 9)
        self._poses = self.DeclareVectorInputPort("poses", 6)
        init = _State(0.0, a0 / np.linalg.norm(a0), np.zeros(source.n_inputs))
        self._state = self.DeclareAbstractState(AbstractValue.Make(init))
        if self._events:
            declare_event_state(self)
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._period, 0.0, self._update)
        self.DeclareVectorOutputPort("currents", source.n_inputs, lambda c, o: o.SetFromVector(
            c.get_abstract_state(self._state).get_value().currents), prerequisites_of_calc={self.all_state_ticket()})
        self.DeclareVectorOutputPort("rotation_axis", 3, lambda c, o: o.SetFromVector(
            c.get_abstract_state(self._state).get_value().axis), prerequisites_of_calc={self.all_state_ticket()})

    @staticmethod
    def _rotate(v, n, angle):
        c, sn = np.cos(angle), np.sin(angle)
        out = c * v + sn * np.cross(n, v)
        return out / np.linalg.norm(out)

    def _update(self, context, state):
        s = copy.deepcopy(context.get_abstract_state(self._state).get_value())
        d = self._desired.Eval(context)
        p = self._poses.Eval(context)[:3]
        n = self._n
        e = d[:3] - p
        e_plane = e - (e @ n) * n
        v_des = d[3:6] - (d[3:6] @ n) * n
        speed = np.linalg.norm(v_des)
        if speed > 1e-9:  # follow the path: its tangent plus a lateral correction
            t_hat = v_des / speed
            e_along = e_plane @ t_hat
            e_lat = e_plane - e_along * t_hat
            direction = t_hat + e_lat / self._lookahead
            v_ref = max(0.0, speed + self._kp * e_along)
        else:  # path finished: approach the end point, then stop
            dist = np.linalg.norm(e_plane)
            direction = e_plane if dist > 1e-12 else np.cross(s.axis, n)
            v_ref = self._kp * dist if dist > self._tolerance else 0.0
        direction = direction / np.linalg.norm(direction)
        target_axis = np.cross(n, direction)
        target_axis /= np.linalg.norm(target_axis)
        # Turn the axis towards the target axis at a bounded rate (about n).  A large turn (a path
        # corner) is made in place: rolling stops with the field horizontal (phi = pi/2 mod pi),
        # where turning the rotation axis yaws the capsule's moment, and resumes once aligned.
        ang = np.arctan2(np.cross(s.axis, target_axis) @ n, s.axis @ target_axis)
        if s.corner is None and abs(ang) > self._corner:
            if abs(ang) > 0.6 * np.pi:
                # The capsule's long axis is a line: reverse the rotation sense instead of turning
                # by more than 90 deg (a -> -a, phi -> -phi leaves the field unchanged).
                s.axis = -s.axis
                s.phi = -s.phi
                ang = np.arctan2(np.cross(s.axis, target_axis) @ n, s.axis @ target_axis)
            if abs(ang) > self._corner:
                s.corner = target_axis  # held until the turn is done (no chattering at corners)
        if s.corner is not None:
            ang = np.arctan2(np.cross(s.axis, s.corner) @ n, s.axis @ s.corner)
            omega = max(v_ref / self._r, self._corner_rate)
            target_phi = np.pi * np.floor(s.phi / np.pi) + 0.5 * np.pi
            if target_phi < s.phi - 1e-9:
                target_phi += np.pi
            if abs(np.cos(s.phi)) < 0.2:  # field (nearly) horizontal: yaw the capsule
                step = np.clip(ang, -self._turn * self._period, self._turn * self._period)
                s.axis = self._rotate(s.axis, n, step)
                if abs(ang - step) < np.radians(2.0):
                    s.corner = None
            else:
                s.phi = min(s.phi + omega * self._period, target_phi)
        else:
            step = np.clip(ang, -self._turn * self._period, self._turn * self._period)
            s.axis = self._rotate(s.axis, n, step)
            s.phi += v_ref / self._r * self._period
        a = s.axis
        b = self._b0 * (np.cos(s.phi) * n + np.sin(s.phi) * np.cross(a, n))
        B_bar = self._actuation(p)
        res = self._alloc.solve(B_bar, np.array([1.0, 0.0, 0.0]), b)
        if self._events and res.saturated_indices is not None and len(res.saturated_indices):
            EventWriter(self, context, state).add(context.get_time(), "saturation", f"{self._name}: rotating field needs currents "
                             f"beyond the limits ({res.peak_current_ratio:.3g}x)", once_key=f"sat:{self._name}:{int(context.get_time())}")
        s.currents = res.currents
        state.get_mutable_abstract_state(self._state).set_value(s)

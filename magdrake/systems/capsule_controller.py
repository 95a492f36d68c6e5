"""``CapsulePositionController``: position PID -> desired magnetic force (paper eqs. 25-26, 31).

For each capsule k, at the control rate:

    f*_k = k_p e + k_i int e dt + k_d de/dt + f_ff,   e = p*_k - p_k          (eq. 26)
    f_ff = (m_k |g| - b_k) e_up + f_0 (weight minus buoyancy, when enabled, plus a constant
                                      offset f_0, e.g. a preload against a wall)

and the orientation target is either open loop, b_hat* = heading*_k (eq. 25), or closed loop,
tau* = PID(angle(m, m*) unit(m x m*)) (eq. 31).  The output stacks per capsule
[b_hat* or tau* (3), f* (3)], the target rows of the actuator allocation.

Ports
-----
Inputs: ``desired_<name>`` (9: p*, v*, heading*) per capsule; ``poses`` (6R: p, m_hat).
Output: ``targets`` (6R).
The PID states live in the context: discrete state vectors (the targets, then per capsule the
position and orientation PID states of ``models.pid.PID.get_state``), changed by a periodic
unrestricted update.
"""
from __future__ import annotations

import copy

import numpy as np
from pydrake.systems.framework import LeafSystem

from ..models.pid import PID, orientation_error


class CapsulePositionController(LeafSystem):
    def __init__(self, names, masses, buoyancies, gravity, *, kp, ki, kd, period: float,
                 max_force: float, feedforward: bool = True, orientation: str = "open_loop",
                 orientation_gains=(1e-4, 0.0, 1e-6), force_offset=(0.0, 0.0, 0.0)):
        super().__init__()
        self.names = list(names)
        R = len(self.names)
        g = np.asarray(gravity, float)
        gn = np.linalg.norm(g)
        up = -g / gn if gn > 0 else np.array([0.0, 0.0, 1.0])
        offset = np.asarray(force_offset, float)
        self._ff = [((m * gn - b) * up if feedforward else np.zeros(3)) + offset for m, b in zip(masses, buoyancies)]
        self._period = float(period)
        self._orientation = orientation
        self._desired = [self.DeclareVectorInputPort(f"desired_{n}", 9) for n in self.names]
        self._poses = self.DeclareVectorInputPort("poses", 6 * R)
        pids = [PID(kp, ki, kd, dim=3, derivative_tau=2.0 * self._period, output_limit=max_force,
                    integral_limit=max_force / max(float(np.max(ki)), 1e-12) if np.max(ki) > 0 else None)
                for _ in self.names]
        okp, oki, okd = orientation_gains
        opids = [PID(okp, oki, okd, dim=3, derivative_tau=2.0 * self._period) for _ in self.names]
        self._pids, self._opids = pids, opids  # gains and limits only: the states are in the Context
        self._targets = self.DeclareDiscreteState(np.zeros(6 * R))
        self._pid_states = [self.DeclareDiscreteState(p.get_state()) for p in pids]
        self._opid_states = [self.DeclareDiscreteState(p.get_state()) for p in opids]
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._period, 0.0, self._update)
        self.DeclareVectorOutputPort("targets", 6 * R, self._calc, prerequisites_of_calc={self.xd_ticket()})

    @staticmethod
    def _restored(template, x):
        """A PID with the gains of ``template`` and the state ``x`` (the template is not changed)."""
        pid = copy.copy(template)
        pid.set_state(x)
        return pid

    def _update(self, context, state):
        poses = self._poses.Eval(context)
        out = np.empty(6 * len(self.names))
        xd = state.get_mutable_discrete_state()
        for k in range(len(self.names)):
            d = self._desired[k].Eval(context)
            p, m_hat = poses[6 * k:6 * k + 3], poses[6 * k + 3:6 * k + 6]
            e = d[:3] - p
            pid = self._restored(self._pids[k], context.get_discrete_state(self._pid_states[k]).get_value())
            f = pid.update(e, self._period) + self._ff[k]
            xd.get_mutable_vector(self._pid_states[k]).SetFromVector(pid.get_state())
            if self._orientation == "open_loop":
                first = d[6:9]
            else:
                opid = self._restored(self._opids[k], context.get_discrete_state(self._opid_states[k]).get_value())
                first = opid.update(orientation_error(m_hat, d[6:9]), self._period)
                xd.get_mutable_vector(self._opid_states[k]).SetFromVector(opid.get_state())
            out[6 * k:6 * k + 3] = first
            out[6 * k + 3:6 * k + 6] = f
        xd.get_mutable_vector(self._targets).SetFromVector(out)

    def _calc(self, context, output):
        output.SetFromVector(context.get_discrete_state(self._targets).get_value())

"""``InsertionDrive``: the desired state of a rod's PD actuators from the insertion command."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from .ports import COMMAND_SIZE

__all__ = ["InsertionDrive"]


@dataclass
class _DriveState:
    q_prev: float
    q_next: float
    t0: float

    def __deepcopy__(self, memo):  # three immutable numbers: Drake clones this state every update
        return _DriveState(self.q_prev, self.q_next, self.t0)


class InsertionDrive(LeafSystem):
    """Desired state of a rod's PD actuators: insertion ramp from the command, rest shape elsewhere.

    At each tick t_k (period T): velocity mode q_{k+1} = clip(q_k + clip(u, +-v_max) T, q_min,
    q_max); position mode q_{k+1} = q_k + clip(clip(u, q_min, q_max) - q_k, +-v_max T).  Between
    ticks q_d(t) = q_k + (q_{k+1} - q_k)(t - t_k)/T with the velocity feed-forward
    v_d = (q_{k+1} - q_k)/T, so the PD (plant/continuum_robot.py) tracks a continuous ramp.
    Elastic joints get q_d = v_d = 0 (straight rest shape).  Output ``desired_state`` (2 n_u).
    """

    def __init__(self, plant, handle, *, period: float, offset: float, mode: str, max_speed: float,
                 q_min: float, q_max: float, q0: float):
        super().__init__()
        from ...plant.continuum_robot import desired_state

        if handle.insertion_joint is None:
            raise ValueError(f"rod '{handle.name}' has a fixed base: nothing to drive")
        if mode not in ("velocity", "position"):
            raise ValueError(f"mode must be 'velocity' or 'position', got {mode!r}")
        self._mode, self._T = mode, float(period)
        self._vmax, self._qmin, self._qmax = float(max_speed), float(q_min), float(q_max)
        base = desired_state(plant, handle)
        n = base.size // 2
        probe = desired_state(plant, handle, insertion_position=1.0, insertion_velocity=2.0)
        self._iq = int(np.flatnonzero(probe[:n] == 1.0)[0])
        self._iv = n + int(np.flatnonzero(probe[n:] == 2.0)[0])
        self._base = base
        q0 = float(np.clip(q0, self._qmin, self._qmax))
        self._state = self.DeclareAbstractState(AbstractValue.Make(_DriveState(q0, q0, 0.0)))
        self._command = self.DeclareVectorInputPort("command", COMMAND_SIZE)
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._T, offset, self._update)
        self.DeclareVectorOutputPort("desired_state", base.size, self._calc,
                                     prerequisites_of_calc={self.all_state_ticket(), self.time_ticket()})

    def ramp(self, context):
        s = context.get_abstract_state(self._state).get_value()
        w = min(max((context.get_time() - s.t0) / self._T, 0.0), 1.0)
        dq = s.q_next - s.q_prev
        return s.q_prev + w * dq, (dq / self._T if w < 1.0 else 0.0)

    def _calc(self, context, output):
        q, v = self.ramp(context)
        x = self._base.copy()
        x[self._iq], x[self._iv] = q, v
        output.SetFromVector(x)

    def _update(self, context, state):
        u = float(self._command.Eval(context)[0])
        q, _ = self.ramp(context)
        if self._mode == "velocity":
            q_next = q + float(np.clip(u, -self._vmax, self._vmax)) * self._T
        else:
            target = float(np.clip(u, self._qmin, self._qmax))
            q_next = q + float(np.clip(target - q, -self._vmax * self._T, self._vmax * self._T))
        q_next = float(np.clip(q_next, self._qmin, self._qmax))
        state.get_mutable_abstract_state(self._state).set_value(_DriveState(q, q_next, context.get_time()))

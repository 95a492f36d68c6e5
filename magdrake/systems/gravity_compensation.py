"""``ArmGravityCompensation``: feed-forward joint torques that cancel gravity on the arms.

u_ff = -tau_g(q), tau_g = ``MultibodyPlant.CalcGravityGeneralizedForces`` at the measured arm
configuration (for arms welded to the world it depends on the arm's joints and payload only).
Without it the joint PD leaves a static sag tau_g / Kp (urdf/README.md).

With ``period`` > 0 the torques are recomputed at that rate and held in between (a digital arm
controller's feed-forward, discrete state); with 0 they follow the state: one evaluation for all
arms per input change, kept in a cache entry of the Context.  The system's own plant context is
a scratch workspace (its arm positions are set before each use), not run-time state.

Ports
-----
Inputs: ``<arm>_state`` (12: q, v) per arm.  Outputs: ``<arm>_feedforward`` (6, N*m) per arm.
"""
from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem, ValueProducer


class ArmGravityCompensation(LeafSystem):
    def __init__(self, plant, arms, period: float = 0.0, initial_positions=None):
        super().__init__()
        self._plant = plant
        self._arms = list(arms)
        self._context = plant.CreateDefaultContext()
        self._inputs = [self.DeclareVectorInputPort(f"{a.name}_state", 12) for a in self._arms]
        self._held = None
        if period > 0:
            q0 = np.zeros(6 * len(self._arms)) if initial_positions is None else np.asarray(initial_positions, float)
            self._held = self.DeclareDiscreteState(self._torques(q0))
            self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
            for k, a in enumerate(self._arms):
                self.DeclareVectorOutputPort(
                    f"{a.name}_feedforward", 6,
                    lambda c, o, k=k: o.SetFromVector(c.get_discrete_state(self._held).get_value()[6 * k:6 * k + 6]),
                    prerequisites_of_calc={self.xd_ticket()})
        else:
            n = 6 * len(self._arms)
            self._cache = self.DeclareCacheEntry(
                "gravity feed-forward of all arms (6K, N*m)",
                ValueProducer(allocate=lambda: AbstractValue.Make(np.zeros(n)), calc=self._calc_all),
                prerequisites_of_calc={self.all_input_ports_ticket()})
            for k, a in enumerate(self._arms):
                self.DeclareVectorOutputPort(
                    f"{a.name}_feedforward", 6,
                    lambda c, o, k=k: o.SetFromVector(self._cache.Eval(c)[6 * k:6 * k + 6]),
                    prerequisites_of_calc={self._cache.ticket()})

    def _torques(self, q):
        for j, a in enumerate(self._arms):
            a.set_positions(self._context, q[6 * j:6 * j + 6])
        return np.concatenate([a.gravity_feedforward(self._context) for a in self._arms])

    def _update(self, context, discrete_state):
        q = np.concatenate([port.Eval(context)[:6] for port in self._inputs])
        discrete_state.get_mutable_vector(self._held).SetFromVector(self._torques(q))

    def _calc_all(self, context, value):
        q = np.concatenate([port.Eval(context)[:6] for port in self._inputs])
        value.set_value(self._torques(q))

    def set_initial_positions(self, context, q) -> None:
        """Hold the feed-forward of arm joints ``q`` (6 per arm, rad) until the first update, in
        ``context`` (this system's); with ``period`` 0 the torques follow the state and this
        does nothing."""
        if self._held is not None:
            context.get_mutable_discrete_state(self._held).SetFromVector(self._torques(np.asarray(q, float)))

"""``ElectromagnetAllocation``: coil currents that realise a capsule's targets (eqs. 9, 27, 34).

At the control rate, with B_bar(p) the per-ampere [b; g] matrix of the coils at the robot
(eq. 9) and m the robot moment, it solves the bounded least-squares problem
min |W (M(m) B_bar I - y*)|^2 s.t. |I_j| <= limit_j (``models.allocation.ElectromagnetAllocator``),
for targets y* = [b*; f*] (b* = field_magnitude x b_hat*, open-loop heading) or [tau*; f*].
Saturation, rank deficiency and infeasible targets are reported as events (Context state,
:mod:`magdrake.systems.events`, added in the update), never clipped silently.

Ports
-----
Inputs: ``targets`` (6: [b_hat* or tau*, f*]), ``poses`` (6: p, m_hat) of one robot.
Outputs: ``currents`` (n, A); ``diagnostics`` (4: rank, condition number, relative residual,
number of saturated coils).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from ..models.allocation import ElectromagnetAllocator
from .events import EventWriter, declare_event_state


@dataclass
class _State:
    currents: np.ndarray
    diagnostics: np.ndarray


class ElectromagnetAllocation(LeafSystem):
    def __init__(self, source, allocator: ElectromagnetAllocator, moment: float, *, period: float, offset: float,
                 field_magnitude: float | None = None, events: bool = True, name: str = "coils"):
        super().__init__()
        self._src = source
        self._alloc = allocator
        self._moment = float(moment)
        self._period = float(period)
        self._bmag = field_magnitude
        self._events = bool(events)
        self._name = name
        if self._events:
            declare_event_state(self)
        n = source.n_inputs
        self._targets = self.DeclareVectorInputPort("targets", 6)
        self._poses = self.DeclareVectorInputPort("poses", 6)
        self._state = self.DeclareAbstractState(AbstractValue.Make(_State(np.zeros(n), np.zeros(4))))
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._period, offset, self._update)
        self.DeclareVectorOutputPort("currents", n, lambda c, o: o.SetFromVector(
            c.get_abstract_state(self._state).get_value().currents), prerequisites_of_calc={self.all_state_ticket()})
        self.DeclareVectorOutputPort("diagnostics", 4, lambda c, o: o.SetFromVector(
            c.get_abstract_state(self._state).get_value().diagnostics), prerequisites_of_calc={self.all_state_ticket()})

    def _update(self, context, state):
        y = np.array(self._targets.Eval(context), float)
        pose = self._poses.Eval(context)
        if self._bmag is not None:  # open-loop heading: a field of the requested magnitude
            h = y[:3]
            y[:3] = self._bmag * h / np.linalg.norm(h)
        # Per-ampere [b; g] at the robot (eq. 9) from one vectorised evaluation of all coils
        # (the same matrix as ``actuation_matrix``, which evaluates the coils one by one).
        per_unit = getattr(self._src, "per_unit_actuation", None)
        B_bar = per_unit(pose[:3]) if per_unit is not None else self._src.actuation_matrix(pose[:3])
        res = self._alloc.solve(B_bar, self._moment * pose[3:], y)
        t = context.get_time()
        if self._events:
            events = EventWriter(self, context, state)
            if res.saturated_indices is not None and len(res.saturated_indices):
                names = [self._src.input_names[j] for j in res.saturated_indices]
                events.add(t, "saturation", f"{self._name}: currents at their limits for {names} "
                                 f"(unconstrained request {res.peak_current_ratio:.3g}x the limit)",
                                 once_key=f"sat:{self._name}:{int(t)}")
            if res.rank < res.n_targets:
                events.add(t, "actuation_rank", f"{self._name}: actuation matrix rank {res.rank} < "
                                 f"{res.n_targets} targets: not every target can be met", once_key=f"rank:{self._name}")
        diagnostics = np.array([res.rank, res.condition_number, res.relative_residual,
                                len(res.saturated_indices) if res.saturated_indices is not None else 0], float)
        state.get_mutable_abstract_state(self._state).set_value(_State(np.array(res.currents, float), diagnostics))

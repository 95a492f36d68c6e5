"""The navigator as an input device: :class:`NavigatorCommandSource` (rod_control.input 'navigator').

A :class:`~magdrake.systems.rod.input_devices.CommandSource` around
:class:`magdrake.models.navigation.Navigator` (the planning and retry logic, pure Python).

Ports:

* input ``tip_state`` (13, ``ports.TIP_STATE_SIZE``): tip position (m, world), heading, insertion
  coordinate (m), controlled magnet position and moment;
* input ``magnet_field`` (3 n, T, world): the station's field at every robot magnet; entry
  ``magnet_index`` is the tip magnet's (for the field-authority check);
* output ``command`` (4): insertion speed (m/s) and the field direction (unit, world).

All of its memory (plan index, phase, tries, per-target results) is in the Context; at the end
of a run the runner reads the per-target report from it (:meth:`NavigatorCommandSource.report`)
into the metrics (``rods.<robot>.navigator``).
"""
from __future__ import annotations

import numpy as np

from ...models.navigation import DEFAULT_STRATEGIES, LumenBranch, Navigator, plan_to_target
from ..events import declare_event_state
from .input_devices import CommandSource
from .ports import TIP_STATE_SIZE

__all__ = ["NavigatorCommandSource", "lumen_branches", "make_navigator"]


def lumen_branches(anatomy, X_WA) -> list:
    """The anatomy's centerline branches in world coordinates (``X_WA`` a RigidTransform)."""
    out = []
    for b in anatomy.branches:
        pts = np.asarray(b.points, float)
        world = (X_WA.multiply(pts.T)).T if len(pts) else pts
        out.append(LumenBranch(int(b.id), int(b.parent), int(b.parent_index), world,
                               np.asarray(b.radii, float)))
    return out


class NavigatorCommandSource(CommandSource):
    """Input device driven by :class:`~magdrake.models.navigation.Navigator` (field steering).

    ``targets``: (name, world position, branch id) in the order to visit; ``branches``: the
    :class:`~magdrake.models.navigation.LumenBranch` list; the other keywords go to the Navigator.
    Events (kind "navigator") for every failed try, reached target and give-up.
    """

    def __init__(self, period: float, branches, targets, axis, *, n_magnets: int, magnet_index: int | None,
                 initial_command=None, offset: float = 0.0, events: bool = True, **navigator_kw):
        plans = [plan_to_target(branches, n, p, b) for n, p, b in targets]
        self.navigator = Navigator(plans, branches, axis=axis, strategies=DEFAULT_STRATEGIES, **navigator_kw)
        self.magnet_index = magnet_index
        self.events = bool(events)
        u0 = np.concatenate([[0.0], self.navigator.axis]) if initial_command is None else initial_command
        super().__init__(period, "velocity", "field", u0, offset=offset,
                         memory=self.navigator.initial_memory())
        self._tip = self.DeclareVectorInputPort("tip_state", TIP_STATE_SIZE)
        self._field = self.DeclareVectorInputPort("magnet_field", 3 * max(int(n_magnets), 1))
        if self.events:
            declare_event_state(self)

    def _next_command(self, context, t, mem):
        x = self._tip.Eval(context)
        b = None
        if self.magnet_index is not None and self._field.HasValue(context):
            f = self._field.Eval(context)
            b = f[3 * self.magnet_index:3 * self.magnet_index + 3]
        v, d = self.navigator.step(mem, t, x[0:3], x[3:6], float(x[6]), b_tip=b)
        return np.concatenate([[v], d])

    def _after_update(self, context, state):
        self._flush_memory_events(context, state, "navigator")

    def report(self, context) -> list:
        """Per-target results held in this system's ``context``."""
        return self.navigator.report(context.get_abstract_state(self._state).get_value().memory)


def make_navigator(period, anatomy, X_WA, target_names, axis, rc, *, home: float, max_insertion: float,
                   magnet_names, magnet: str | None, initial_command=None) -> NavigatorCommandSource:
    """The navigator of ``rc`` (a RodControlConfig) for ``anatomy`` posed at ``X_WA``, visiting
    ``target_names`` in order; ``magnet_names`` the station's robot magnets (its ``magnet_field``
    order) and ``magnet`` the tip magnet's name among them."""
    if anatomy is None:
        raise ValueError("rod_control.input: 'navigator' plans on an anatomy's centerline graph; set "
                         "rod_control.anatomy (or a bundled environment.anatomy)")
    if not target_names:
        raise ValueError("rod_control.targets: the navigator needs at least one target")
    targets = [(n, X_WA.multiply(np.asarray(anatomy.targets[n].position, float)), int(anatomy.targets[n].branch_id))
               for n in target_names]
    names = list(magnet_names)
    return NavigatorCommandSource(
        period, lumen_branches(anatomy, X_WA), targets, axis, n_magnets=len(names),
        magnet_index=names.index(magnet) if magnet in names else None, initial_command=initial_command,
        speed=rc.insertion_speed, retract_speed=rc.operator_retract_speed, radius=rc.target_radius, home=home,
        max_insertion=max_insertion, field_magnitude=rc.field_magnitude, max_tries=rc.navigator_max_tries,
        stall_length=rc.navigator_stall_length, timeout=rc.operator_target_timeout, dwell=rc.operator_dwell)

"""Run-time events (saturation, singularity, tracking, operator, ...) kept in the Context.

Each event-emitting system holds its events in its own abstract state, an immutable
:class:`EventRecord` (the events so far and the de-duplication keys), declared with
:func:`declare_event_state` and changed only in its (periodic or per-step) unrestricted
updates, through an :class:`EventWriter`.  No output calc or publish adds an event, so a
Simulator whose context is reset (``SetTimeStateAndParametersFrom(CreateDefaultContext())``)
runs again with no events, and evaluating a port never adds one.

:func:`gather_events` collects the events of every such system of a diagram from a root
context, ordered by time (ties in the diagram's system order, then in emission order).

Build-time diagnostics (an infeasible initial allocation, a rank-deficient layout) are not
run-time state: the builders keep them in a plain list (``builder.EventLog``), and the runner
reports them first.
"""
from __future__ import annotations

from dataclasses import dataclass

from pydrake.common.value import AbstractValue

__all__ = ["Event", "EventRecord", "EventWriter", "declare_event_state", "system_events", "gather_events", "leaf_systems"]

#: attribute naming a system's event-state index (set by :func:`declare_event_state`)
_ATTR = "_magdrake_event_state"


@dataclass(frozen=True)
class Event:
    """One event: simulated time (s), kind (``saturation``, ``singularity``, ...) and a detail line."""

    time: float
    kind: str
    detail: str

    def as_dict(self) -> dict:
        return {"time": self.time, "kind": self.kind, "detail": self.detail}


@dataclass(frozen=True)
class EventRecord:
    """Immutable value of a system's event state: the events so far and the used ``once_key``s.

    :meth:`add` returns a new record; Drake's state clones may share a record
    (``deepcopy`` returns it), as nothing mutates one.
    """

    events: tuple = ()
    keys: frozenset = frozenset()

    def add(self, time: float, kind: str, detail: str, once_key: str | None = None) -> "EventRecord":
        """The record with one more event; unchanged if ``once_key`` was already used."""
        if once_key is not None:
            if once_key in self.keys:
                return self
            keys = self.keys | {once_key}
        else:
            keys = self.keys
        return EventRecord(self.events + (Event(float(time), kind, detail),), keys)

    def __deepcopy__(self, memo):
        return self


def declare_event_state(system):
    """Declare ``system``'s event state (an empty :class:`EventRecord`); returns its index."""
    index = system.DeclareAbstractState(AbstractValue.Make(EventRecord()))
    setattr(system, _ATTR, index)
    return index


class EventWriter:
    """Adds events to a system's event state inside one of its unrestricted updates.

    ``EventWriter(system, context, state).add(time, kind, detail, once_key=None)``: the same call
    as the former Python ``EventLog.add``; each call stores the new record in ``state``.
    """

    def __init__(self, system, context, state):
        self._index = getattr(system, _ATTR)
        self._record = context.get_abstract_state(self._index).get_value()
        self._state = state

    def add(self, time: float, kind: str, detail: str, once_key: str | None = None) -> None:
        new = self._record.add(time, kind, detail, once_key)
        if new is not self._record:
            self._record = new
            self._state.get_mutable_abstract_state(self._index).set_value(new)


def system_events(system, context) -> tuple:
    """The events of one system from its own context (() for a system without event state)."""
    index = getattr(system, _ATTR, None)
    if index is None:
        return ()
    return context.get_abstract_state(index).get_value().events


def leaf_systems(diagram):
    """The leaf systems of ``diagram``, inside its sub-diagrams too (a station), in system order."""
    for s in diagram.GetSystems():
        if hasattr(s, "GetSystems"):
            yield from leaf_systems(s)
        else:
            yield s


def gather_events(diagram, root_context) -> list:
    """Every system's events from the root context, as a list of :class:`Event` sorted by time
    (stable: ties keep the diagram's system order, then each system's emission order)."""
    out = []
    for s in leaf_systems(diagram):
        if getattr(s, _ATTR, None) is not None:
            out += system_events(s, s.GetMyContextFromRoot(root_context))
    return sorted(out, key=lambda e: e.time)

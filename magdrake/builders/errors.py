"""Errors and build-time diagnostics shared by the builders."""
from __future__ import annotations

from dataclasses import dataclass, field

from ..systems.events import Event

__all__ = ["BuildError", "EventLog"]


class BuildError(ValueError):
    """The scenario is valid YAML but cannot be built (the message names the field)."""


@dataclass
class EventLog:
    """Build-time diagnostics (an infeasible initial allocation, a rank-deficient layout, ...).

    Events raised while running (saturation, singularity, tracking, ...) are Context state of the
    systems that raise them (:mod:`magdrake.systems.events`); ``runner.run_events`` reports these
    build-time ones first, then those gathered from the run's context.
    """

    events: list = field(default_factory=list)
    _seen: set = field(default_factory=set)

    def add(self, time: float, kind: str, detail: str, once_key: str | None = None):
        if once_key is not None:
            if once_key in self._seen:
                return
            self._seen.add(once_key)
        self.events.append(Event(float(time), kind, detail))

    def count(self, kind: str) -> int:
        return sum(1 for e in self.events if e.kind == kind)

"""``CommandRecorder``: a sink that records the commands an input device produced.

It samples the device's ``command`` port at the device's own ticks (same period and offset): at
tick t_{k+1} it reads the command the device produced at t_k (the update reads the context
before the tick's updates) and records the row (t_k, u_k) if u_k differs from the last recorded
command (one row per change, and the first).  The rows are Context state (an immutable chain in
the recorder's abstract state) and are streamed to the command file (flushed per row; the first
row of a run truncates the file and writes the header), so a reset context records afresh and a
killed run keeps its rows.  :meth:`CommandRecorder.finish_run` records the command of the last
tick at the end of a run (a forced update).  The file format is the command-file format
(:mod:`magdrake.models.rod_commands`, 17 significant digits), so replaying the file reproduces
the run exactly.

Ports
-----
Input: ``command`` (4: insertion m/s or m, direction).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from ...models.rod_commands import command_file_header, command_file_row
from .ports import COMMAND_SIZE

__all__ = ["CommandRecorder"]


@dataclass(frozen=True)
class _Recorded:
    """Immutable recorder state: the last recorded row (t, u), the rows before it, the row count,
    and the time of the last tick seen (the tick whose command the next update reads)."""

    row: Optional[tuple] = None
    previous: Optional["_Recorded"] = None
    count: int = 0
    last_tick: Optional[float] = None

    def rows(self) -> list:
        out, node = [], self
        while node is not None and node.row is not None:
            out.append(node.row)
            node = node.previous
        return out[::-1]

    def __deepcopy__(self, memo):  # immutable: Drake's state clones share it
        return self


class CommandRecorder(LeafSystem):
    """Records a device's commands (module docstring); ``path`` the command file
    (``os.devnull``: keep the rows in the Context only), ``insertion_mode`` / ``direction_kind``
    name the header's columns, ``period`` and ``offset`` (s) are the device's tick times (see
    :meth:`for_device`)."""

    def __init__(self, path: str | Path, insertion_mode: str, direction_kind: str, *, period: float,
                 offset: float = 0.0):
        super().__init__()
        self.path = Path(path)
        self._header = command_file_header(insertion_mode, direction_kind)
        self._file = None
        self._restart_file()  # the file exists (with its header) from the build on
        self._command = self.DeclareVectorInputPort("command", COMMAND_SIZE)
        self._state = self.DeclareAbstractState(AbstractValue.Make(_Recorded()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(float(period), float(offset), self._tick)
        self.DeclareForcedUnrestrictedUpdateEvent(self._final)

    @classmethod
    def for_device(cls, device, path: str | Path) -> "CommandRecorder":
        """A recorder at the ticks and with the columns of ``device`` (a ``CommandSource``)."""
        return cls(path, device.insertion_mode, device.direction_kind, period=device.period, offset=device.offset)

    def _restart_file(self):
        if self._file is not None:
            self._file.close()
        self._file = open(self.path, "w", buffering=1)
        self._file.write(self._header + "\n")
        self._file.flush()

    def _record(self, context, state, s: _Recorded, new_tick: Optional[float]):
        if s.last_tick is not None:
            u = np.array(self._command.Eval(context), float)
            last = s.row[1] if s.row is not None else None
            if last is None or not np.array_equal(u, last):
                if s.count == 0:  # the first row of a run: a fresh file
                    self._restart_file()
                elif self._file is None:
                    self._file = open(self.path, "a", buffering=1)
                self._file.write(command_file_row(s.last_tick, u) + "\n")
                self._file.flush()
                u.setflags(write=False)
                s = _Recorded((s.last_tick, u), s, s.count + 1, s.last_tick)
        state.get_mutable_abstract_state(self._state).set_value(
            _Recorded(s.row, s.previous, s.count, new_tick))

    def _tick(self, context, state):
        s = context.get_abstract_state(self._state).get_value()
        self._record(context, state, s, context.get_time())

    def _final(self, context, state):
        s = context.get_abstract_state(self._state).get_value()
        self._record(context, state, s, None)  # the last tick's command; later calls add nothing

    def finish_run(self, context):
        """At the end of a run: record the last tick's command (``context``: this system's mutable one)."""
        self.ExecuteForcedEvents(context, False)

    def rows(self, context) -> tuple[np.ndarray, np.ndarray]:
        """The recorded rows of the run in ``context``: times (N,) s and commands (N, 4)."""
        rows = context.get_abstract_state(self._state).get_value().rows()
        if not rows:
            return np.zeros(0), np.zeros((0, COMMAND_SIZE))
        return np.array([t for t, _ in rows]), np.vstack([u for _, u in rows])

    def close(self):
        if self._file is not None:
            self._file.close()
            self._file = None

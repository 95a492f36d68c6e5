"""``CsvLogger``: writes named signals to ``timeseries.csv`` as the simulation runs.

Each input port is a vector signal with one column name per element; column names carry
their SI unit (``capsule.x_m``, ``capsule.field_x_T``).  A periodic unrestricted update at
``rate`` Hz takes one row (time first): the row is kept in the logger's abstract state (the
rows so far, an immutable chain: Context state, so a reset context logs afresh) and appended to
the file, which is flushed, so an interrupted, diverged or killed run keeps every row written
so far.  The first row of a run (an empty row store) truncates the file and writes the header:
a second run on a reset context writes a fresh file.  The update at time t reads the same
values as a publish at the end of the step reaching t would.  :meth:`CsvLogger.write_row`
takes one more row at the context's time (a forced update, e.g. the final row at the end time;
no row if the last one has that time).

The file handle is the only thing the system holds outside the Context (an external resource,
opened at the first row); rows, row count and the last row's time are Context state.

Ports
-----
Inputs: one vector port per signal group, named as given, of the size of its column list.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem


_FMT = "{:.10g}".format  # 10 significant digits, as f"{v:.10g}"


@dataclass(frozen=True)
class _Rows:
    """Immutable row store: the last row, the store before it, the row count and the last time."""

    row: Optional[np.ndarray] = None
    previous: Optional["_Rows"] = None
    count: int = 0
    last_time: float = -np.inf

    def append(self, row: np.ndarray) -> "_Rows":
        row = np.array(row, float)
        row.setflags(write=False)
        return _Rows(row, self, self.count + 1, float(row[0]))

    def array(self, width: int) -> np.ndarray:
        rows, node = [], self
        while node is not None and node.row is not None:
            rows.append(node.row)
            node = node.previous
        if not rows:
            return np.zeros((0, width))
        return np.vstack(rows[::-1])

    def __deepcopy__(self, memo):  # immutable: Drake's state clones share it
        return self


class CsvLogger(LeafSystem):
    def __init__(self, path: Path, groups: Sequence[tuple[str, Sequence[str]]], rate: float):
        super().__init__()
        self._groups = [(name, list(cols)) for name, cols in groups]
        self._ports = [self.DeclareVectorInputPort(name, len(cols)) for name, cols in self._groups]
        self.columns = ["time_s"] + [c for _, cols in self._groups for c in cols]
        if len(set(self.columns)) != len(self.columns):
            dup = sorted({c for c in self.columns if self.columns.count(c) > 1})
            raise ValueError(f"CsvLogger: duplicate column names {dup}")
        self._path = Path(path)
        self._file = None
        self._write_header()  # the file exists (with its header) from the build on, as before
        self._rows = self.DeclareAbstractState(AbstractValue.Make(_Rows()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(1.0 / rate, 0.0, self._update)
        self.DeclareForcedUnrestrictedUpdateEvent(self._update)

    @property
    def path(self) -> Path:
        return self._path

    def _write_header(self):
        """(Re)start the file: truncate it and write the header."""
        if self._file is not None:
            self._file.close()
        self._file = open(self._path, "w", buffering=1)
        self._file.write(",".join(self.columns) + "\n")
        self._file.flush()

    def _update(self, context, state):
        rows = context.get_abstract_state(self._rows).get_value()
        t = context.get_time()
        if t <= rows.last_time:  # no duplicate rows (e.g. a forced final row)
            return
        values = [np.atleast_1d(p.Eval(context)) for p in self._ports]
        row = np.concatenate([[t], *values]) if values else np.array([t])
        if rows.count == 0:  # the first row of a run: a fresh file
            self._write_header()
        elif self._file is None:  # closed, then run on (e.g. a continued simulation)
            self._file = open(self._path, "a", buffering=1)
        self._file.write(",".join(map(_FMT, row.tolist())) + "\n")
        self._file.flush()
        state.get_mutable_abstract_state(self._rows).set_value(rows.append(row))

    def write_row(self, context):
        """Take a row at the context's time now (``context``: this system's mutable context)."""
        self.ExecuteForcedEvents(context, False)

    def num_rows(self, context) -> int:
        return context.get_abstract_state(self._rows).get_value().count

    def data(self, context) -> np.ndarray:
        """The rows of the run in ``context`` (this system's context) as an array (rows x columns)."""
        return context.get_abstract_state(self._rows).get_value().array(len(self.columns))

    def close(self):
        if self._file is not None:
            self._file.flush()
            self._file.close()
            self._file = None

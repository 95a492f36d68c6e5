"""``PlotBuffer``: the rows of the live plots, shared between the simulation and the HTTP server.

A run declares its charts once (:meth:`PlotBuffer.start`), then pushes one row per publish
(:meth:`PlotBuffer.push`: time in s and one value per series, in the charts' display units).
Readers ask for the rows after the ``n`` they have (:meth:`PlotBuffer.since`).  A new run (or a
simulator reset: a time earlier than the last row) starts a new ``run`` number, so a page starts
over.  Past ``max_rows`` every other row is dropped (the page reloads the thinned rows).  All
methods are thread-safe (one lock).
"""
from __future__ import annotations

import math
import threading
from typing import Sequence

__all__ = ["PlotBuffer"]


class PlotBuffer:
    def __init__(self, max_rows: int = 20000):
        if int(max_rows) < 2:
            raise ValueError(f"PlotBuffer.max_rows: expected >= 2, got {max_rows}")
        self.max_rows = int(max_rows)
        self._lock = threading.Lock()
        self._charts: list = []
        self._width = 0
        self._rows: list = []
        self._run = 0
        self._title = ""

    def start(self, charts: Sequence[dict], title: str = "") -> None:
        """A new run with ``charts``: dicts ``{"title", "unit", "series": [labels]}`` (the row's values
        follow the charts' series in order)."""
        charts = [{"title": str(c["title"]), "unit": str(c.get("unit", "")),
                   "series": [str(s) for s in c["series"]]} for c in charts]
        with self._lock:
            self._charts = charts
            self._width = sum(len(c["series"]) for c in charts)
            self._rows = []
            self._run += 1
            self._title = str(title)

    def push(self, t: float, values: Sequence[float]) -> None:
        """One row at time ``t`` (s); non-finite values are sent as gaps (null)."""
        row = [float(t)] + [float(v) if math.isfinite(float(v)) else None for v in values]
        with self._lock:
            if len(row) != self._width + 1:
                raise ValueError(f"PlotBuffer.push: expected {self._width} values (the charts' series), "
                                 f"got {len(row) - 1}")
            if self._rows and row[0] < self._rows[-1][0]:  # a reset simulator: a new run
                self._rows = []
                self._run += 1
            elif self._rows and row[0] == self._rows[-1][0]:
                self._rows[-1] = row
                return
            self._rows.append(row)
            if len(self._rows) > self.max_rows:
                self._rows = self._rows[::2]
                self._run += 1  # readers reload the thinned rows

    def layout(self) -> dict:
        """``{"run", "title", "charts"}``."""
        with self._lock:
            return {"run": self._run, "title": self._title, "charts": list(self._charts)}

    def since(self, n: int) -> dict:
        """``{"run", "total", "rows"}``: the rows after the first ``n`` of the current run."""
        with self._lock:
            n = max(0, int(n))
            return {"run": self._run, "total": len(self._rows), "rows": self._rows[n:]}

    def __len__(self) -> int:
        with self._lock:
            return len(self._rows)

"""``LivePlotFeed``: rows for the live plot page, from the same signals as the CSV log.

:func:`live_plot_charts` chooses, from the logged column names (SI units in the names), the
charts of the page and how each series is computed (display units, labelled):

* position error [mm]: |p - p*| per robot with a desired pose (``R.x_m`` and ``R.desired_x_m``);
* field magnitude [mT]: |B| at every magnet (``M.field_x_T``...), a rod tip's ``R.tip_field_T``;
* magnetic force [mN]: |f| on every magnet (``M.force_x_N``...);
* contact force [mN]: normal and friction force per robot (``R.contact_normal_N``, with an anatomy);
* coil currents [A]: every applied current (``C.<input>_A``), the coils' commands after clipping;
* arm joints [deg]: the joints of magnet-holding arms (``A.q1_rad``...);
* rod insertion [mm]: a continuum robot's insertion (``R.insertion_m``).

:class:`LivePlotFeed` has the logger's input ports (same names and sizes, connected to the same
outputs by :func:`add_live_feed`) and a periodic publish that computes one row and pushes it to a
sink (``start_run(charts, title)`` at initialisation, then ``push(t, values)``): a
:class:`magdrake.live_plots.LivePlotServer`, an external I/O resource like a file.  The system
keeps no state of its own.
"""
from __future__ import annotations

import math
import re
from typing import Sequence

import numpy as np
from pydrake.systems.framework import EventStatus, LeafSystem

__all__ = ["LivePlotFeed", "live_plot_charts", "add_live_feed", "MAX_SERIES"]

#: At most this many curves per chart (the first ones in log order).
MAX_SERIES = 10


def live_plot_charts(columns: Sequence[str]) -> list[dict]:
    """Charts for the logged ``columns`` (without ``time_s``): dicts ``{"title", "unit", "series",
    "calc"}``; ``calc`` holds, per series, ``(kind, indices, scale)`` with kind "norm" (|v[i]| *
    scale), "diff_norm" (|v[i[:3]] - v[i[3:]]| * scale) or "value" (v[i[0]] * scale).  Charts with
    no series are left out."""
    idx = {c: i for i, c in enumerate(columns)}
    charts = []

    def chart(title, unit, entries):
        entries = entries[:MAX_SERIES]
        if entries:
            charts.append({"title": title, "unit": unit, "series": [e[0] for e in entries],
                           "calc": [e[1:] for e in entries]})

    def xyz(fmt):
        names = [fmt.format(c) for c in "xyz"]
        return [idx[n] for n in names] if all(n in idx for n in names) else None

    prefixes = list(dict.fromkeys(c.rpartition(".")[0] for c in columns if "." in c))
    err = []
    for p in prefixes:
        a, b = xyz(p + ".{}_m"), xyz(p + ".desired_{}_m")
        if a and b:
            err.append((p, "diff_norm", a + b, 1e3))
    chart("position error", "mm", err)
    field = []
    for p in prefixes:
        v = xyz(p + ".field_{}_T")
        if v:
            field.append((p, "norm", v, 1e3))
        if f"{p}.tip_field_T" in idx:
            field.append((f"{p} tip", "value", [idx[f"{p}.tip_field_T"]], 1e3))
    chart("field magnitude", "mT", field)
    chart("magnetic force", "mN", [(p, "norm", xyz(p + ".force_{}_N"), 1e3) for p in prefixes
                                   if xyz(p + ".force_{}_N")])
    contact = []
    for p in prefixes:
        for what in ("normal", "friction"):
            if f"{p}.contact_{what}_N" in idx:
                contact.append((f"{p} {what}", "value", [idx[f"{p}.contact_{what}_N"]], 1e3))
    chart("contact force", "mN", contact)
    chart("coil currents", "A", [(c[:-2], "value", [i], 1.0) for c, i in idx.items() if c.endswith("_A")])
    chart("arm joints", "deg", [(c[:-4], "value", [i], 180.0 / math.pi) for c, i in idx.items()
                                if re.search(r"\.q\d+_rad$", c)])
    chart("rod insertion", "mm", [(p, "value", [idx[f"{p}.insertion_m"]], 1e3) for p in prefixes
                                  if f"{p}.insertion_m" in idx])
    return charts


def _evaluate(calc, v: np.ndarray) -> list[float]:
    out = []
    for kind, i, scale in calc:
        if kind == "norm":
            out.append(float(np.linalg.norm(v[i])) * scale)
        elif kind == "diff_norm":
            out.append(float(np.linalg.norm(v[i[:3]] - v[i[3:]])) * scale)
        else:
            out.append(float(v[i[0]]) * scale)
    return out


class LivePlotFeed(LeafSystem):
    """Pushes the live plot rows to ``sink`` every ``period`` s of simulated time.

    Inputs: one vector port per ``groups`` entry ``(name, columns)`` (the ``CsvLogger``'s ports:
    same names, sizes and column names).  No outputs.  Publishes: at initialisation
    (``sink.start_run(charts, title)``), periodic from t = 0 (a row), and forced (a row now).
    """

    def __init__(self, sink, groups: Sequence[tuple[str, Sequence[str]]], period: float, title: str = ""):
        super().__init__()
        if not (period > 0 and math.isfinite(period)):
            raise ValueError(f"LivePlotFeed.period: expected > 0 (s), got {period}")
        self.set_name("live_plot_feed")
        self._sink = sink
        self._title = str(title)
        self._ports = [self.DeclareVectorInputPort(name, len(cols)) for name, cols in groups]
        self.columns = [c for _, cols in groups for c in cols]
        self.charts = live_plot_charts(self.columns)
        self._calc = [c for ch in self.charts for c in ch["calc"]]
        self.period = float(period)
        self.DeclareInitializationPublishEvent(self._on_init)
        self.DeclarePeriodicPublishEvent(self.period, 0.0, self._on_publish)
        self.DeclareForcedPublishEvent(self._on_publish)

    def layout(self) -> list[dict]:
        """The charts as the page gets them (title, unit, series)."""
        return [{k: c[k] for k in ("title", "unit", "series")} for c in self.charts]

    def row(self, context) -> list[float]:
        """The values of one row (display units, the charts' series in order) in ``context``."""
        v = np.concatenate([np.atleast_1d(p.Eval(context)) for p in self._ports]) if self._ports else np.zeros(0)
        return _evaluate(self._calc, v)

    def _on_init(self, context):  # the periodic publish at t = 0 pushes the first row
        self._sink.start_run(self.layout(), self._title)
        return EventStatus.Succeeded()

    def _on_publish(self, context):
        self._sink.push(context.get_time(), self.row(context))
        return EventStatus.Succeeded()


def add_live_feed(builder, sink, logger, period: float, title: str = "") -> LivePlotFeed:
    """A :class:`LivePlotFeed` reading what ``logger`` (a ``CsvLogger`` already in ``builder``,
    its inputs connected) reads: each of its inputs is connected to the output feeding the
    logger's input of the same index."""
    sizes = [logger.get_input_port(i).size() for i in range(logger.num_input_ports())]
    cols, groups, k = logger.columns[1:], [], 0
    for i, n in enumerate(sizes):
        groups.append((logger.get_input_port(i).get_name(), cols[k:k + n]))
        k += n
    feed = builder.AddSystem(LivePlotFeed(sink, groups, period, title))
    cmap = builder.connection_map()
    for i in range(logger.num_input_ports()):
        src = next((v for (s, j), v in cmap.items() if int(j) == i and (s is logger or s.get_name() == logger.get_name())), None)
        if src is None:
            raise ValueError(f"live plots: the log input '{logger.get_input_port(i).get_name()}' is not connected")
        out_sys, out_idx = src
        builder.Connect(out_sys.get_output_port(int(out_idx)), feed.get_input_port(i))
    return feed

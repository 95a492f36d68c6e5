"""What every magdrake figure shares: display units, SI prefixes, legends, the figure class.

Display units: positions and position errors in mm, angles in deg, time in s; field, force,
torque and other physical signals in their SI unit with an SI prefix chosen from the data
(for example mT, mN); every axis label states its unit, and legend entries never carry an SI
unit suffix that the axis contradicts (``force_error_N`` on a mN axis is shown as
``force error``).

Figures are :class:`RunFigure`: a ``matplotlib.figure.Figure`` on the Agg canvas (no pyplot, no
GUI, no global state), so they work headless and in threads, and that renders itself as a PNG in
Jupyter (``fig`` at the end of a cell shows the image, with or without ``%matplotlib inline``).
"""
from __future__ import annotations

import functools
import io
import re

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from .run_data import AXES, RunData, as_run
from .statistics import ERROR_KINDS, error_frame

__all__ = ["RunFigure", "new_figure", "needs_rows", "si_prefix", "unit_of", "display_name", "time_axis",
           "legend", "equal_3d", "vector_panel", "error_frames", "MM", "KIND_STYLE", "AXIS_COLORS", "UNITS",
           "QUANTITY_OF_UNIT", "FIELD_ROWS", "QUANTITY"]

MM = 1e3
KIND_STYLE = {"desired": dict(ls="--", lw=1.4), "true": dict(ls="-", lw=1.8), "estimated": dict(ls=":", lw=1.8)}
AXIS_COLORS = {"x": "tab:red", "y": "tab:green", "z": "tab:blue"}
#: unit suffix of a column name -> display unit
UNITS = {"m": "m", "mps": "m/s", "T": "T", "N": "N", "Nm": "N m", "A": "A", "rad": "rad", "radps": "rad/s",
         "deg": "deg", "s": "s", "kg": "kg", "Pa": "Pa", "V": "V", "W": "W"}
_PREFIXES = [(1.0, ""), (1e3, "m"), (1e6, "µ"), (1e9, "n")]
QUANTITY_OF_UNIT = {"m/s": "velocity", "deg": "angle", "rad": "angle", "N": "force", "N m": "torque",
                    "T": "field", "A": "current", "m": "length", "rad/s": "angular velocity", "V": "voltage",
                    "W": "power", "Pa": "pressure", "kg": "mass", "s": "time"}
#: (column stem, column unit suffix, unit, symbol, title) of the vectors at a robot magnet
FIELD_ROWS = [("field_", "_T", "T", "B", "magnetic field at the magnet"),
              ("force_", "_N", "N", "F", "magnetic force on the magnet"),
              ("torque_", "_Nm", "N m", "τ", "magnetic torque on the magnet")]
QUANTITY = {"B": "field", "F": "force", "τ": "torque"}


class RunFigure(Figure):
    """A Figure that Jupyter shows as a PNG (``_repr_png_``) without pyplot's inline backend."""

    def _repr_png_(self):
        buf = io.BytesIO()
        self.savefig(buf, format="png", dpi=90)
        return buf.getvalue()


def new_figure(w: float, h: float) -> RunFigure:
    fig = RunFigure(figsize=(w, h), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def needs_rows(fn):
    """Figures of a run with no logged row are None (nothing to draw)."""

    @functools.wraps(fn)
    def wrapper(run, *args, **kwargs):
        run = as_run(run)
        return fn(run, *args, **kwargs) if len(run.timeseries) else None

    return wrapper


def si_prefix(values, unit: str) -> tuple[float, str]:
    """(factor, label) putting the largest |value| in [1, 1000) via an SI prefix (m, µ, n);
    angles, currents and unitless signals are kept as they are."""
    if unit in ("deg", "rad", "", "-", "rad/s", "s", "A"):
        return 1.0, unit
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    peak = float(np.max(np.abs(v))) if v.size else 0.0
    if peak == 0.0:
        return 1.0, unit
    for f, p in _PREFIXES:
        if peak * f >= 1.0:
            return f, p + unit
    return _PREFIXES[-1][0], _PREFIXES[-1][1] + unit


def unit_of(col: str) -> str:
    sig = col.split(".", 1)[-1]
    m = re.search(r"_([A-Za-z]+)$", sig)
    return UNITS.get(m.group(1), "") if m else ""


def display_name(col: str) -> str:
    """A column's signal name for a legend: no owner, no SI unit suffix (the axis has the unit),
    spaces for underscores: ``capsule.force_error_N`` -> ``force error``."""
    sig = col.split(".", 1)[-1]
    m = re.search(r"_([A-Za-z]+)$", sig)
    if m and m.group(1) in UNITS:
        sig = sig[:m.start()]
    return sig.replace("_", " ")


def time_axis(ax, xlabel=True):
    if xlabel:
        ax.set_xlabel("time (s)")
    ax.grid(True, alpha=0.3)


def legend(ax, outside: bool = True, **kw):
    """A legend right of the axes (never over the data) or, with ``outside=False``, inside."""
    handles, _ = ax.get_legend_handles_labels()
    if not handles:
        return
    if outside:
        kw.pop("ncol", None)
        ax.legend(loc="upper left", bbox_to_anchor=(1.005, 1.0), fontsize=8, frameon=False, **kw)
    else:
        ax.legend(loc=kw.pop("loc", "upper right"), fontsize=8, framealpha=0.8, **kw)


def equal_3d(ax, pts: np.ndarray):
    """Equal axis scales around the points, and tick labels and axis labels that do not overlap:
    at most 4 ticks per axis and the labels set off from them."""
    from matplotlib.ticker import MaxNLocator

    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if not len(pts):
        return
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    c, half = 0.5 * (lo + hi), 0.5 * max(float(np.max(hi - lo)), 1e-6) * 1.1
    ax.set_xlim(c[0] - half, c[0] + half)
    ax.set_ylim(c[1] - half, c[1] + half)
    ax.set_zlim(c[2] - half, c[2] + half)
    ax.set_box_aspect((1, 1, 1))
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_major_locator(MaxNLocator(4))
        axis.labelpad = 10
    ax.tick_params(labelsize=8, pad=2)


def vector_panel(ax, t, vals, unit, sym, title, scale=None):
    mag = np.linalg.norm(vals, axis=1)
    f, ulab = scale if scale is not None else si_prefix(np.concatenate([vals.ravel(), mag]), unit)
    for j, a in enumerate(AXES):
        ax.plot(t, vals[:, j] * f, color=AXIS_COLORS[a], lw=1.1, label=f"{sym}{a}")
    ax.plot(t, mag * f, color="k", lw=1.8, label=f"|{sym}|")
    ax.axhline(0.0, color="0.6", lw=0.6)
    ax.set_ylabel(f"{QUANTITY.get(sym, sym)} {sym} ({ulab})")
    ax.set_title(title, fontsize=10)
    legend(ax, ncol=4)
    time_axis(ax, xlabel=False)


def error_frames(run: RunData) -> dict:
    """{(robot, kind): error frame} of every robot and error kind the run has rows for."""
    out = {}
    for r in run.robots():
        for k in ERROR_KINDS:
            f = error_frame(run, r, k)
            if f is not None and len(f):
                out[(r, k)] = f
    return out

"""Matplotlib figures of one run, saved as PNG in ``<run>/plots/``.

Every function returns a Figure (a :class:`~magdrake.analysis.figure_style.RunFigure`: shown as
an image at the end of a notebook cell), or None when the run logged nothing it could show;
what a figure shows is found by column-name patterns (:mod:`magdrake.analysis.run_data`), so
signals added later (tracking ``estimated_*``, rod ``tip_*``, ``contact_force_*``) appear
without changes here, and any column no figure uses lands in the "other signals" figure.
Display units: :mod:`magdrake.analysis.figure_style`.  Overlays of several runs:
:mod:`magdrake.analysis.compare_plots` (its names are re-exported here).
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from .figure_style import (AXIS_COLORS, FIELD_ROWS, KIND_STYLE, MM, QUANTITY_OF_UNIT, display_name, equal_3d,
                           error_frames, legend, needs_rows, new_figure, si_prefix, time_axis, unit_of,
                           vector_panel)
from .run_data import AXES, TIME, RunData, as_run
from .statistics import run_settle_time, summarize_errors


# ---------------------------------------------------------------------------------------------
# Single run
# ---------------------------------------------------------------------------------------------
def _robot_colors(robots):
    return {r: f"C{i % 10}" for i, r in enumerate(robots)}


def _is_point(p: np.ndarray) -> bool:
    q = p[np.all(np.isfinite(p), axis=1)]
    return len(q) > 0 and float(np.max(np.ptp(q, axis=0))) < 1e-9


@needs_rows
def plot_trajectory(run) -> Figure | None:
    """3-D trajectory (left) and top view x-y (right), desired (dashed), true (solid) and
    estimated (dotted) per robot, in mm; start (o) and end (x) of the true path marked."""
    run = as_run(run)
    robots = run.robots()
    if not robots:
        return None
    fig = new_figure(12.5, 5.6)
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    ax2 = fig.add_subplot(1, 2, 2)
    colors = _robot_colors(robots)
    allpts = []
    for r in robots:
        for kind in ("desired", "true", "estimated"):
            p = run.position(r, kind)
            if p is None:
                continue
            p = p * MM
            allpts.append(p)
            lab = f"{r} {kind}" if len(robots) > 1 else kind
            col = "0.25" if (kind == "desired" and len(robots) == 1) else colors[r]
            if kind == "desired" and _is_point(p):  # a hold: one point, drawn as a star
                ax3.plot(p[:1, 0], p[:1, 1], p[:1, 2], "*", color=col, ms=12, label=lab + " (hold)")
                ax2.plot(p[:1, 0], p[:1, 1], "*", color=col, ms=12, label=lab + " (hold)")
                continue
            ax3.plot(p[:, 0], p[:, 1], p[:, 2], color=col, label=lab, **KIND_STYLE[kind])
            ax2.plot(p[:, 0], p[:, 1], color=col, label=lab, **KIND_STYLE[kind])
        p = run.position(r, "true") * MM
        ok = np.all(np.isfinite(p), axis=1)
        if ok.any():
            first, last = p[ok][0], p[ok][-1]
            for ax, pts in ((ax3, (first, last)), (ax2, (first[:2], last[:2]))):
                ax.plot(*[[v] for v in pts[0]], "o", color=colors[r], ms=6, mfc="white")
                ax.plot(*[[v] for v in pts[1]], "x", color=colors[r], ms=8, mew=2)
    equal_3d(ax3, np.vstack(allpts))
    ax3.set_xlabel("x (mm)")
    ax3.set_ylabel("y (mm)")
    ax3.set_zlabel("z (mm)")
    ax3.set_title("3-D trajectory")
    ax2.set_xlabel("x (mm)")
    ax2.set_ylabel("y (mm)")
    ax2.set_title("top view (x-y)")
    ax2.set_aspect("equal", adjustable="datalim")
    ax2.grid(True, alpha=0.3)
    marks = [Line2D([], [], marker="o", ls="", color="0.3", mfc="white", label="start"),
             Line2D([], [], marker="x", ls="", color="0.3", mew=2, label="end")]
    h, lab = ax2.get_legend_handles_labels()
    ax2.legend(h + marks, lab + ["start", "end"], loc="best", fontsize=8, framealpha=0.8)
    h3, l3 = ax3.get_legend_handles_labels()
    ax3.legend(h3, l3, loc="upper left", fontsize=8)
    fig.suptitle(f"{run.name}: trajectory", fontsize=12)
    return fig


@needs_rows
def plot_errors(run) -> Figure | None:
    """Position error per axis and Euclidean (mm) and orientation error (deg) over time, for
    control (eq. 2) and tracking (eq. 1) where logged; titles give RMS and max (eq. 3)."""
    run = as_run(run)
    frames = error_frames(run)
    if not frames:
        return None
    keys = list(frames)
    has_o = [("e_orientation_deg" in frames[k]) for k in keys]
    nrows = len(keys) + sum(has_o)
    fig = new_figure(11, 2.6 * nrows + 0.6)
    axes = fig.subplots(nrows, 1, sharex=True, squeeze=False)[:, 0]
    i = 0
    eq = {"control": "eq. 2: true - desired", "tracking": "eq. 1: estimated - true"}
    for (r, k), o in zip(keys, has_o):
        f = frames[(r, k)]
        t_s = run_settle_time(run, r) if k == "control" else 0.0
        s = summarize_errors(f, t_s)
        after = f" after {t_s:g} s" if t_s > 0 else ""  # max values from the settle time on, as metrics.json
        t = f[TIME].to_numpy()
        ax = axes[i]
        for a in AXES:
            ax.plot(t, f[f"e_{a}_m"] * MM, color=AXIS_COLORS[a], lw=1.0, alpha=0.85, label=f"$e_{a}$")
        ax.plot(t, f["e_norm_m"] * MM, color="k", lw=1.8, label="|e| (Euclidean)")
        ax.axhline(0.0, color="0.6", lw=0.6)
        if t_s > 0:
            ax.axvline(t_s, color="0.4", ls=":", lw=1.2, label="settle time")
        ax.set_ylabel("position error (mm)")
        ax.set_title(f"{r} {k} position error ({eq[k]}): RMS {s['position_rms_m'] * MM:.3g} mm, "
                     f"max{after} {s['position_max_m'] * MM:.3g} mm", fontsize=10)
        legend(ax, ncol=4)
        time_axis(ax, xlabel=False)
        i += 1
        if o:
            ax = axes[i]
            ax.plot(t, f["e_orientation_deg"], color="tab:purple", lw=1.6, label="orientation error")
            if t_s > 0:
                ax.axvline(t_s, color="0.4", ls=":", lw=1.2, label="settle time")
            ax.set_ylabel("orientation error (deg)")
            ax.set_ylim(bottom=0.0)
            ax.set_title(f"{r} {k} orientation error: RMS {s['orientation_rms_deg']:.3g} deg, "
                         f"max{after} {s['orientation_max_deg']:.3g} deg", fontsize=10)
            legend(ax)
            time_axis(ax, xlabel=False)
            i += 1
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(f"{run.name}: errors", fontsize=12)
    return fig


def _arm_magnet_columns(run: RunData, arm: str):
    return run.vector_columns(arm, "magnet_", "_m")


@needs_rows
def plot_actuators(run) -> Figure | None:
    """Actuator commands over time: coil currents (A) per actuator; per arm the joint angles
    (deg), the actuating-magnet position (mm, like the trajectories) and the manipulability when
    logged."""
    run = as_run(run)
    panels = []
    for a in run.actuators():
        cur = run.currents(a)
        if cur is not None:
            panels.append(("currents", a, cur))
        q = run.joint_angles(a)
        if q is not None:
            panels.append(("joints", a, q))
        mc = _arm_magnet_columns(run, a)
        if mc is not None:
            panels.append(("magnet", a, run.timeseries[mc]))
        if run.has(f"{a}.manipulability"):
            panels.append(("manip", a, run.timeseries[[f"{a}.manipulability"]]))
    if not panels:
        return None
    fig = new_figure(11, 2.5 * len(panels) + 0.6)
    axes = fig.subplots(len(panels), 1, sharex=True, squeeze=False)[:, 0]
    t = run.time
    for ax, (what, a, df) in zip(axes, panels):
        if what == "currents":
            for c in df.columns:
                ax.plot(t, df[c], lw=1.3, label=c.split(".", 1)[1].removesuffix("_A"))
            ax.set_ylabel("current (A)")
            ax.set_title(f"{a}: coil current commands", fontsize=10)
        elif what == "joints":
            for c in df.columns:
                ax.plot(t, np.degrees(df[c]), lw=1.3, label=c.split(".", 1)[1].removesuffix("_rad"))
            ax.set_ylabel("joint angle (deg)")
            ax.set_title(f"{a}: joint angles", fontsize=10)
        elif what == "magnet":
            for c, axn in zip(df.columns, AXES):
                ax.plot(t, df[c] * MM, color=AXIS_COLORS[axn], lw=1.3, label=axn)
            ax.set_ylabel("magnet position (mm)")
            ax.set_title(f"{a}: actuating magnet position", fontsize=10)
        else:
            ax.plot(t, df.iloc[:, 0], color="tab:brown", lw=1.3, label="manipulability")
            ax.set_ylabel("manipulability (-)")
            ax.set_title(f"{a}: manipulability (Yoshikawa measure)", fontsize=10)
        legend(ax, ncol=min(6, len(df.columns)))
        time_axis(ax, xlabel=False)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(f"{run.name}: actuator commands", fontsize=12)
    return fig


@needs_rows
def plot_field_force(run) -> Figure | None:
    """Field (T), force (N) and torque (N m) at each robot magnet over time, components and
    magnitude, with an SI prefix chosen from the data."""
    run = as_run(run)
    items = []
    for r in run.robots():
        for stem, unit, u, sym, title in FIELD_ROWS:
            v = run.vector(r, stem, unit)
            if v is not None:
                items.append((r, v, u, sym, title))
    if not items:
        return None
    fig = new_figure(11, 2.5 * len(items) + 0.6)
    axes = fig.subplots(len(items), 1, sharex=True, squeeze=False)[:, 0]
    for ax, (r, v, u, sym, title) in zip(axes, items):
        vector_panel(ax, run.time, v, u, sym, f"{r}: {title}")
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(f"{run.name}: field and wrench at the robot magnet", fontsize=12)
    return fig


def contact_columns(run: RunData, robot: str) -> list[str] | None:
    for stem in ("contact_force_", "contact_", "tip_contact_force_"):
        cols = run.vector_columns(robot, stem, "_N")
        if cols is not None:
            return cols
    return None


#: scalar wall-contact columns of the contact monitor (magdrake.systems.contact_monitor)
WALL_CONTACT_COLUMNS = (("contact_normal_N", "normal"), ("contact_friction_N", "friction"),
                        ("tip_contact_normal_N", "tip normal"), ("tip_contact_friction_N", "tip friction"))


def wall_contact_columns(run: RunData, robot: str) -> list[str] | None:
    """The robot's contact-monitor force columns: normal and friction, and the tip's for a robot
    with a tip (a capsule has none); None without the first two."""
    cols = [f"{robot}.{c}" for c, _ in WALL_CONTACT_COLUMNS if run.has(f"{robot}.{c}")]
    return cols if run.has(f"{robot}.contact_normal_N", f"{robot}.contact_friction_N") else None


@needs_rows
def plot_contact(run) -> Figure | None:
    """Contact force on each robot over time, when logged: the wall monitor's normal and friction
    magnitudes (``<r>.contact_normal_N`` ..), or a contact force vector (``<r>.contact_force_x_N`` ..)."""
    run = as_run(run)
    items = []
    for r in run.robots():
        if (c := wall_contact_columns(run, r)):
            items.append((r, "wall", run.timeseries[c].to_numpy(float)))
        elif (c := contact_columns(run, r)):
            items.append((r, "vector", run.timeseries[c].to_numpy(float)))
    if not items:
        return None
    fig = new_figure(11, 2.6 * len(items) + 0.6)
    axes = fig.subplots(len(items), 1, sharex=True, squeeze=False)[:, 0]
    for ax, (r, kind, v) in zip(axes, items):
        if kind == "vector":
            vector_panel(ax, run.time, v, "N", "F", f"{r}: contact force")
            continue
        f, unit = si_prefix(v, "N")
        labels = dict(WALL_CONTACT_COLUMNS)
        for k, col in enumerate(wall_contact_columns(run, r)):
            ax.plot(run.time, v[:, k] * f, lw=1.0, ls="-" if k < 2 else "--", label=labels[col.split(".", 1)[1]])
        ax.set_ylabel(f"force ({unit})")
        ax.set_title(f"{r}: wall contact force", fontsize=10)
        time_axis(ax, xlabel=False)
        legend(ax)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(f"{run.name}: contact force", fontsize=12)
    return fig


TISSUE_COLUMNS = {"tissue.max_displacement_m": "largest displacement |u|",
                  "tissue.indentation_m": "indentation (along the wall normal)",
                  "tissue.max_strain": "largest principal strain", "tissue.elements": "elements"}


def plot_tissue(run) -> Figure | None:
    """The FEM tissue's displacement and strain over time (``environment.model: deformable``: the
    tissue monitor's ``tissue.*`` columns): the largest vertex displacement and the indentation
    along the wall normal, and the largest principal strain; the element count in the title."""
    run = as_run(run)
    cols = ("tissue.max_displacement_m", "tissue.indentation_m", "tissue.max_strain")
    if not run.has(*cols):
        return None
    fig = new_figure(11, 5.4)
    ax_u, ax_e = fig.subplots(2, 1, sharex=True)
    u = run.timeseries[list(cols[:2])].to_numpy(float)
    f, unit = si_prefix(u, "m")
    for k, c in enumerate(cols[:2]):
        ax_u.plot(run.time, u[:, k] * f, lw=1.3, ls="-" if k == 0 else "--", label=TISSUE_COLUMNS[c])
    ax_u.set_ylabel(f"displacement ({unit})")
    ax_u.set_title("tissue displacement from the reference mesh", fontsize=10)
    legend(ax_u)
    time_axis(ax_u, xlabel=False)
    ax_e.plot(run.time, run.timeseries[cols[2]].to_numpy(float), lw=1.3, color="C2", label=TISSUE_COLUMNS[cols[2]])
    ax_e.set_ylabel("strain (-)")
    legend(ax_e)
    time_axis(ax_e, xlabel=False)
    ax_e.set_xlabel("time (s)")
    n = int(run.timeseries["tissue.elements"].iloc[-1]) if run.has("tissue.elements") else None
    fig.suptitle(f"{run.name}: FEM tissue" + (f" ({n} tets)" if n else ""), fontsize=12)
    return fig


def _used_columns(run: RunData) -> set[str]:
    used = {TIME} | set(TISSUE_COLUMNS)
    for r in run.robots():
        for kind in ("true", "desired", "estimated"):
            used.update(run.position_columns(r, kind) or [])
            used.update(run.direction_columns(r, kind) or [])
        used.update(run.vector_columns(r, "axis_") or [])
        for stem, unit, *_ in FIELD_ROWS:
            used.update(run.vector_columns(r, stem, unit) or [])
        used.update(contact_columns(run, r) or [])
        used.update(wall_contact_columns(run, r) or [])
        if run.has(*(f"{r}.mean_v{c}_mps" for c in AXES)):  # the mean velocity is shown, not the rocking
            used.update(f"{r}.v{c}_mps" for c in AXES)     # instantaneous one (magdrake.systems.signals)
    for a in run.actuators():
        for df in (run.currents(a), run.joint_angles(a)):
            if df is not None:
                used.update(df.columns)
        used.update(_arm_magnet_columns(run, a) or [])
        used.add(f"{a}.manipulability")
    return used


@needs_rows
def plot_other_signals(run, max_panels: int = 8) -> Figure | None:
    """Every logged column no other figure shows (velocities: the mean over each log interval
    where logged, controller diagnostics, rod signals..), one panel per (owner, unit), at most
    ``max_panels``; legend entries are the signal names without their SI suffix."""
    run = as_run(run)
    used = _used_columns(run)
    groups: dict[tuple[str, str], list[str]] = {}
    for c in run.columns:
        if c in used or "." not in c:
            continue
        groups.setdefault((c.split(".", 1)[0], unit_of(c)), []).append(c)
    if not groups:
        return None
    items = list(groups.items())[:max_panels]
    fig = new_figure(11, 2.4 * len(items) + 0.6)
    axes = fig.subplots(len(items), 1, sharex=True, squeeze=False)[:, 0]
    t = run.time
    for ax, ((owner, unit), cols) in zip(axes, items):
        vals = run.timeseries[cols].to_numpy(float)
        f, ulab = si_prefix(vals, unit)
        for c in cols:
            ax.plot(t, run.timeseries[c].to_numpy(float) * f, lw=1.3, label=display_name(c))
        ax.set_ylabel(f"{QUANTITY_OF_UNIT.get(unit, 'value')} ({ulab or '-'})")
        ax.set_title(f"{owner}: signals in {ulab or 'no unit'}", fontsize=10)
        legend(ax, ncol=min(4, len(cols)))
        time_axis(ax, xlabel=False)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(f"{run.name}: other signals", fontsize=12)
    return fig


#: figure name -> function, in report order
FIGURES = {"trajectory": plot_trajectory, "errors": plot_errors, "actuators": plot_actuators,
           "field_force": plot_field_force, "contact": plot_contact, "tissue": plot_tissue,
           "other_signals": plot_other_signals}


def make_figures(run, names: Sequence[str] | None = None) -> dict[str, Figure]:
    """The figures of :data:`FIGURES` (or ``names``) that the run has data for."""
    run = as_run(run)
    out = {}
    for n in names or FIGURES:
        if n not in FIGURES:
            raise ValueError(f"names: unknown figure '{n}', expected one of {list(FIGURES)}")
        fig = FIGURES[n](run)
        if fig is not None:
            out[n] = fig
    return out


def save_figures(figures: dict[str, Figure], out_dir, dpi: int = 100) -> dict[str, Path]:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {}
    for n, fig in figures.items():
        paths[n] = out_dir / f"{n}.png"
        fig.savefig(paths[n], dpi=dpi)
    return paths


def save_plots(run, out_dir=None, names: Sequence[str] | None = None, dpi: int = 100) -> dict[str, Path]:
    """Write the run's figures as ``<out_dir>/<name>.png`` (default ``<run>/plots/``); returns
    ``{name: path}`` of the files written (figures without data are skipped)."""
    run = as_run(run)
    if out_dir is None:
        if run.path is None:
            raise ValueError("out_dir: required for a run that has no folder")
        out_dir = run.path / "plots"
    return save_figures(make_figures(run, names), out_dir, dpi)


from .compare_plots import (COMPARISON_FIGURES, compare_errors, compare_field_force, compare_metrics,  # noqa: E402
                            compare_trajectory, make_comparison_figures)

__all__ = ["plot_trajectory", "plot_errors", "plot_actuators", "plot_field_force", "plot_contact",
           "plot_tissue", "plot_other_signals", "make_figures", "save_figures", "save_plots", "FIGURES",
           "compare_trajectory", "compare_errors", "compare_metrics", "compare_field_force",
           "make_comparison_figures", "COMPARISON_FIGURES", "contact_columns"]

"""Matplotlib figures of several runs overlaid (the comparison report's figures).

Each function takes runs (folders or :class:`~magdrake.analysis.run_data.RunData`) and optional
labels, and returns a Figure or None when the runs have nothing in common to show; display
units as in :mod:`magdrake.analysis.figure_style`.
"""
from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from .figure_style import (FIELD_ROWS, KIND_STYLE, MM, equal_3d, error_frames, legend, new_figure, si_prefix,
                           time_axis)
from .run_data import TIME, as_run
from .statistics import ERROR_KINDS, unique_labels

__all__ = ["compare_trajectory", "compare_errors", "compare_metrics", "compare_field_force",
           "make_comparison_figures", "COMPARISON_FIGURES"]


def _runs_and_labels(runs, labels):
    """Runs and labels, leaving out runs with no logged row."""
    runs = [as_run(r) for r in runs]
    labels = list(labels) if labels is not None else unique_labels(runs)
    if len(labels) != len(runs):
        raise ValueError(f"labels: expected {len(runs)} labels, got {len(labels)}")
    keep = [i for i, r in enumerate(runs) if len(r.timeseries)]
    return [runs[i] for i in keep], [labels[i] for i in keep]


def _common_robots(runs):
    first = runs[0].robots()
    return [r for r in first if all(r in x.robots() for x in runs[1:])] or first


def compare_trajectory(runs, labels=None) -> Figure | None:
    """True paths of several runs overlaid (solid, one colour per run) with their desired
    paths (dashed; drawn once in black when all runs share it), 3-D and top view, in mm."""
    runs, labels = _runs_and_labels(runs, labels)
    robots = _common_robots(runs) if runs else []
    if not robots:
        return None
    fig = new_figure(12.5, 5.6)
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    ax2 = fig.add_subplot(1, 2, 2)
    allpts = []
    for r in robots:
        des = [x.position(r, "desired") for x in runs if r in x.robots()]
        shared = all(d is not None for d in des) and all(d.shape == des[0].shape and np.allclose(d, des[0], equal_nan=True)
                                                         for d in des)
        suffix = f" {r}" if len(robots) > 1 else ""
        if shared and des and des[0] is not None:
            d = des[0] * MM
            allpts.append(d)
            ax3.plot(d[:, 0], d[:, 1], d[:, 2], color="k", label="desired" + suffix, **KIND_STYLE["desired"])
            ax2.plot(d[:, 0], d[:, 1], color="k", label="desired" + suffix, **KIND_STYLE["desired"])
        for i, (x, lab) in enumerate(zip(runs, labels)):
            if r not in x.robots():
                continue
            col = f"C{i % 10}"
            for kind in (("true", "estimated") if shared else ("desired", "true", "estimated")):
                p = x.position(r, kind)
                if p is None:
                    continue
                p = p * MM
                allpts.append(p)
                name = f"{lab}{suffix}" + ("" if kind == "true" else f" ({kind})")
                st = dict(KIND_STYLE[kind])
                if kind == "desired":
                    st["alpha"] = 0.6
                ax3.plot(p[:, 0], p[:, 1], p[:, 2], color=col, label=name, **st)
                ax2.plot(p[:, 0], p[:, 1], color=col, label=name, **st)
    equal_3d(ax3, np.vstack(allpts))
    for ax in (ax3, ax2):
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")
    ax3.set_zlabel("z (mm)")
    ax3.set_title("3-D trajectory")
    ax2.set_title("top view (x-y)")
    ax2.set_aspect("equal", adjustable="datalim")
    ax2.grid(True, alpha=0.3)
    legend(ax2)
    ax3.legend(loc="upper left", fontsize=7)
    fig.suptitle("comparison: trajectories", fontsize=12)
    return fig


def compare_errors(runs, labels=None) -> Figure | None:
    """Euclidean position error (mm) and orientation error (deg) over time of several runs
    overlaid: control solid, tracking dashed, one colour per run."""
    runs, labels = _runs_and_labels(runs, labels)
    frames = [error_frames(x) for x in runs]
    keys = []
    for fr in frames:
        keys += [k for k in fr if k not in keys]
    robots = list(dict.fromkeys(r for r, _ in keys))
    if not robots:
        return None
    fig = new_figure(11, 2.8 * 2 * len(robots) + 0.6)
    axes = fig.subplots(2 * len(robots), 1, sharex=True, squeeze=False)[:, 0]
    for j, r in enumerate(robots):
        axp, axo = axes[2 * j], axes[2 * j + 1]
        for i, (fr, lab) in enumerate(zip(frames, labels)):
            for k in ERROR_KINDS:
                f = fr.get((r, k))
                if f is None:
                    continue
                ls = "-" if k == "control" else "--"
                name = lab if k == "control" else f"{lab} (tracking)"
                axp.plot(f[TIME], f["e_norm_m"] * MM, color=f"C{i % 10}", ls=ls, lw=1.5, label=name)
                if "e_orientation_deg" in f:
                    axo.plot(f[TIME], f["e_orientation_deg"], color=f"C{i % 10}", ls=ls, lw=1.5, label=name)
        axp.set_ylabel("|position error| (mm)")
        axp.set_title(f"{r}: Euclidean position error", fontsize=10)
        axo.set_ylabel("orientation error (deg)")
        axo.set_title(f"{r}: orientation error", fontsize=10)
        for ax in (axp, axo):
            legend(ax)
            time_axis(ax, xlabel=False)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle("comparison: errors over time (solid: control, dashed: tracking)", fontsize=12)
    return fig


def compare_metrics(runs, labels=None) -> Figure | None:
    """Bar charts of RMS and max position error (mm) and orientation error (deg) per run,
    for each robot and error kind (eq. 3)."""
    from .statistics import error_summary

    runs, labels = _runs_and_labels(runs, labels)
    sums = [error_summary(x) for x in runs]
    keys = []
    for s in sums:
        keys += [k for k in s.index if k not in keys]
    if not keys:
        return None
    fig = new_figure(11, 4.6)
    axp, axo = fig.subplots(1, 2)
    n = len(runs)
    width = 0.8 / (2 * n)
    x = np.arange(len(keys))
    for i, (s, lab) in enumerate(zip(sums, labels)):
        for m, (metric_p, metric_o, hatch) in enumerate((("position_rms_m", "orientation_rms_deg", ""),
                                                         ("position_max_m", "orientation_max_deg", "//"))):
            vp = [s.loc[k, metric_p] * MM if k in s.index else np.nan for k in keys]
            vo = [s.loc[k, metric_o] if k in s.index else np.nan for k in keys]
            off = (2 * i + m - n + 0.5) * width
            kw = dict(color=f"C{i % 10}", hatch=hatch, edgecolor="k", lw=0.5,
                      label=f"{lab} {'RMS' if m == 0 else 'max'}")
            for ax, v, fmt in ((axp, vp, "{:.3g}"), (axo, vo, "{:.3g}")):
                bars = ax.bar(x + off, v, width, **kw)
                ax.bar_label(bars, labels=["" if not np.isfinite(b) else fmt.format(b) for b in v],
                             fontsize=7, padding=1)
    ticks = [f"{r}\n{k}" for r, k in keys]
    for ax, yl, t in ((axp, "position error (mm)", "position error (eq. 3)"),
                      (axo, "orientation error (deg)", "orientation error (eq. 3)")):
        vals = np.array([b.get_height() for b in ax.patches], float)
        vals = vals[np.isfinite(vals) & (vals > 0)]
        if vals.size and vals.max() / vals.min() > 100.0:  # designs that differ by decades
            ax.set_yscale("log")
            yl += ", log scale"
        ax.set_xticks(x, ticks)
        ax.set_ylabel(yl)
        ax.set_title(t, fontsize=10)
        ax.grid(True, axis="y", alpha=0.3)
        lo, hi = ax.get_ylim()
        ax.set_ylim(lo, hi * (3.0 if ax.get_yscale() == "log" else 1.12))  # room for the value labels
    handles, names = axp.get_legend_handles_labels()
    fig.legend(handles, names, loc="outside lower center", ncol=min(len(names), 6), fontsize=8, frameon=False)
    fig.suptitle("comparison: RMS (plain) and max (hatched) errors", fontsize=12)
    return fig


def compare_field_force(runs, labels=None) -> Figure | None:
    """|B| and |F| at each common robot's magnet of several runs overlaid (SI prefix from data)."""
    runs, labels = _runs_and_labels(runs, labels)
    robots = _common_robots(runs) if runs else []
    rows = []
    for r in robots:
        for stem, unit, u, sym, title in FIELD_ROWS[:2]:
            vals = [(x.time, np.linalg.norm(v, axis=1)) for x in runs
                    if (v := x.vector(r, stem, unit)) is not None]
            if vals:
                rows.append((r, stem, unit, u, sym, title))
    if not rows:
        return None
    fig = new_figure(11, 2.8 * len(rows) + 0.6)
    axes = fig.subplots(len(rows), 1, sharex=True, squeeze=False)[:, 0]
    for ax, (r, stem, unit, u, sym, title) in zip(axes, rows):
        series = [(i, lab, x.time, np.linalg.norm(v, axis=1)) for i, (x, lab) in enumerate(zip(runs, labels))
                  if (v := x.vector(r, stem, unit)) is not None]
        f, ulab = si_prefix(np.concatenate([s[3] for s in series]), u)
        for i, lab, t, mag in series:
            ax.plot(t, mag * f, color=f"C{i % 10}", lw=1.5, label=lab)
        ax.set_ylabel(f"|{sym}| ({ulab})")
        ax.set_title(f"{r}: {title} (magnitude)", fontsize=10)
        legend(ax)
        time_axis(ax, xlabel=False)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle("comparison: field and force at the robot magnet", fontsize=12)
    return fig


COMPARISON_FIGURES = {"compare_metrics": compare_metrics, "compare_trajectory": compare_trajectory,
                      "compare_errors": compare_errors, "compare_field_force": compare_field_force}


def make_comparison_figures(runs, labels=None) -> dict[str, Figure]:
    """The overlay figures of :data:`COMPARISON_FIGURES` that the runs have data for."""
    runs, labels = _runs_and_labels(runs, labels)
    out = {}
    for n, fn in COMPARISON_FIGURES.items():
        fig = fn(runs, labels)
        if fig is not None:
            out[n] = fig
    return out

"""Plots of sweep results: a metric against one parameter, a 2-D map over two parameters, and
the Pareto front of two metrics.

The input is the results table of :func:`magdrake.sweep.run_sweep` (``results.parquet``, read
with :func:`magdrake.sweep.load_results`): parameter columns ``param:<path>``, metric columns
``metric:<path>``; names may be given with or without the prefix.  Axis labels carry the SI
unit of the scenario field (its schema metadata) or of the metric name (``*_m``, ``*_deg``,
``*_s``); :func:`study_units` collects them for a study.  The functions draw on a given
Matplotlib ``ax`` or on a new ``Figure`` (no pyplot state) and return the axes.

Pareto dominance (minimisation after a sign flip per objective): row i is dominated when some
row j is no worse in both metrics and strictly better in one; the front is the non-dominated
set (Deb, Multi-Objective Optimization Using Evolutionary Algorithms, 2001, ch. 2).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

NOT_OK_STYLE = dict(marker="x", color="tab:red", linestyle="none")


def resolve_column(df, name: str) -> str:
    """The column of ``name``: exact, or with a ``param:`` / ``metric:`` prefix."""
    for c in (name, f"param:{name}", f"metric:{name}"):
        if c in df.columns:
            return c
    raise ValueError(f"'{name}' is not a column of the results; columns are "
                     + ", ".join(c for c in df.columns if ":" in c))


def _bare(col: str) -> str:
    return col.split(":", 1)[1] if col.startswith(("param:", "metric:")) else col


def axis_label(col: str, units: dict | None = None) -> str:
    """``path [unit]`` with the unit from ``units`` (by column or bare name) or the metric name."""
    from ..study import metric_unit

    units = units or {}
    unit = units.get(col, units.get(_bare(col)))
    if unit is None and col.startswith("metric:"):
        try:
            unit = metric_unit(_bare(col))
        except ValueError:
            unit = ""
    label = units.get(f"label:{col}") or _bare(col)
    return f"{label} [{unit}]" if unit else label


def study_units(study) -> dict:
    """Column -> unit (and ``label:<column>`` -> custom label) for a study's results."""
    import yaml

    from ..scenario_io.overrides import apply_override
    from ..scenario_io.yaml_text import ScenarioLoader
    from ..study import base_source, metric_unit, parameter_unit

    text, _ = base_source(study)
    tree = yaml.load(text, Loader=ScenarioLoader) or {}
    for a in study.overrides:
        apply_override(tree, a)
    out = {}
    for p in study.parameters:
        out[f"param:{p.path}"] = parameter_unit(tree, p.path)
        if p.label:
            out[f"label:param:{p.path}"] = p.label
    for m in study.metrics:
        out[f"metric:{m}"] = metric_unit(m)
    return out


def _new_ax(ax, figsize=(6.0, 4.2)):
    if ax is not None:
        return ax
    from matplotlib.figure import Figure

    return Figure(figsize=figsize, layout="constrained").add_subplot()


def _numeric(series) -> np.ndarray:
    import pandas as pd

    return pd.to_numeric(series, errors="coerce").to_numpy(float)


def plot_metric_vs_parameter(df, parameter: str, metric: str, *, group_by: str | None = None,
                             ax=None, units: dict | None = None, logx: bool = False):
    """``metric`` against ``parameter`` over the ``ok`` rows, one line per ``group_by`` value;
    rows with another status are marked with red crosses on the bottom edge."""
    from matplotlib.transforms import blended_transform_factory

    ax = _new_ax(ax)
    px, my = resolve_column(df, parameter), resolve_column(df, metric)
    ok = df[df["status"] == "ok"]
    groups = [(None, ok)] if group_by is None else list(ok.groupby(resolve_column(df, group_by), sort=True))
    for key, sub in groups:
        x, y = _numeric(sub[px]), _numeric(sub[my])
        order = np.argsort(x, kind="stable")
        label = None if key is None else f"{_bare(resolve_column(df, group_by))} = {key:.4g}" \
            if isinstance(key, (int, float)) else f"{key}"
        ax.plot(x[order], y[order], marker="o", label=label)
    bad = df[df["status"] != "ok"]
    if len(bad):
        trans = blended_transform_factory(ax.transData, ax.transAxes)
        ax.plot(_numeric(bad[px]), np.full(len(bad), 0.02), transform=trans, clip_on=False,
                label=f"not ok ({', '.join(sorted(set(bad['status'])))})", **NOT_OK_STYLE)
    ax.set_xlabel(axis_label(px, units))
    ax.set_ylabel(axis_label(my, units))
    if logx:
        ax.set_xscale("log")
    if group_by is not None or len(bad):
        ax.legend(fontsize="small")
    ax.grid(True, alpha=0.3)
    return ax


def plot_metric_map(df, param_x: str, param_y: str, metric: str, *, ax=None, units: dict | None = None,
                    cmap: str = "viridis"):
    """A 2-D map of ``metric`` over two parameters: cells of the grid when the ``ok`` rows form
    one (mean over repeated cells), coloured points otherwise; not-ok rows as red crosses."""
    ax = _new_ax(ax)
    cx, cy, cm = resolve_column(df, param_x), resolve_column(df, param_y), resolve_column(df, metric)
    x, y, z = _numeric(df[cx]), _numeric(df[cy]), _numeric(df[cm])
    ok = (df["status"] == "ok").to_numpy() & np.isfinite(z)
    xs, ys = np.unique(x[np.isfinite(x)]), np.unique(y[np.isfinite(y)])
    if xs.size * ys.size and xs.size * ys.size <= 4 * max(1, len(df)):
        grid = np.full((ys.size, xs.size), np.nan)
        total = np.zeros_like(grid)
        count = np.zeros_like(grid)
        ix, iy = np.searchsorted(xs, x[ok]), np.searchsorted(ys, y[ok])
        np.add.at(total, (iy, ix), z[ok])
        np.add.at(count, (iy, ix), 1)
        grid[count > 0] = total[count > 0] / count[count > 0]
        mesh = ax.pcolormesh(xs, ys, grid, shading="nearest", cmap=cmap)
    else:
        mesh = ax.scatter(x[ok], y[ok], c=z[ok], cmap=cmap)
    ax.figure.colorbar(mesh, ax=ax, label=axis_label(cm, units))
    if (~ok).any():
        ax.plot(x[~ok], y[~ok], label="not ok / no value", **NOT_OK_STYLE)
        ax.legend(fontsize="small")
    ax.set_xlabel(axis_label(cx, units))
    ax.set_ylabel(axis_label(cy, units))
    return ax


def pareto_mask(values, senses=("min", "min")) -> np.ndarray:
    """Boolean mask of the non-dominated rows of ``values`` (N, k); rows with NaN are never on
    the front.  ``senses``: 'min' or 'max' per column."""
    v = np.asarray(values, float)
    if v.ndim != 2 or v.shape[1] != len(senses):
        raise ValueError(f"values: expected an (N, {len(senses)}) array, got shape {v.shape}")
    sign = np.array([1.0 if s.startswith("min") else -1.0 for s in senses])
    finite = np.isfinite(v).all(axis=1)
    w = v[finite] * sign
    no_worse = (w[None, :, :] <= w[:, None, :]).all(axis=2)   # [i, j]: j no worse than i
    better = (w[None, :, :] < w[:, None, :]).any(axis=2)      # [i, j]: j better somewhere
    dominated = (no_worse & better).any(axis=1)
    mask = np.zeros(len(v), bool)
    mask[np.flatnonzero(finite)[~dominated]] = True
    return mask


def pareto_front(df, metric_a: str, metric_b: str, senses=("min", "min")):
    """The ``ok`` rows on the Pareto front of two metrics, sorted by the first."""
    ca, cb = resolve_column(df, metric_a), resolve_column(df, metric_b)
    ok = df[df["status"] == "ok"]
    mask = pareto_mask(np.column_stack([_numeric(ok[ca]), _numeric(ok[cb])]), senses)
    return ok[mask].sort_values(ca)


def plot_pareto_front(df, metric_a: str, metric_b: str, senses=("min", "min"), *, ax=None,
                      units: dict | None = None, annotate: str | None = None):
    """All ``ok`` rows in two metrics, the Pareto front highlighted and joined by a staircase;
    ``annotate``: a parameter whose value labels each front point."""
    ax = _new_ax(ax)
    ca, cb = resolve_column(df, metric_a), resolve_column(df, metric_b)
    ok = df[df["status"] == "ok"]
    ax.plot(_numeric(ok[ca]), _numeric(ok[cb]), "o", color="0.7", label="variants")
    front = pareto_front(df, metric_a, metric_b, senses)
    fa, fb = _numeric(front[ca]), _numeric(front[cb])
    ax.plot(fa, fb, "o-", color="tab:orange", drawstyle="steps-post", label="Pareto front")
    if annotate is not None:
        cp = resolve_column(df, annotate)
        for a, b, p in zip(fa, fb, front[cp]):
            ax.annotate(f"{p:.3g}" if isinstance(p, (int, float)) else str(p), (a, b), fontsize="x-small",
                        textcoords="offset points", xytext=(4, 4))
    ax.set_xlabel(axis_label(ca, units) + f" ({senses[0]})")
    ax.set_ylabel(axis_label(cb, units) + f" ({senses[1]})")
    ax.legend(fontsize="small")
    ax.grid(True, alpha=0.3)
    return ax


def _is_numeric_column(df, col: str) -> bool:
    return bool(np.isfinite(_numeric(df[col])).any())


def write_sweep_plots(df, study, folder) -> list:
    """The default plots of a finished study into ``folder`` (PNG); returns the file paths.

    Each metric against each of the first two numeric parameters (grouped by the other one when
    there are two), a map of each of the first two metrics over the first two parameters, the
    Pareto front of the first two metrics (senses from the objective where it names them), and
    for an optimisation the energy per evaluation.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    units = study_units(study)
    params = [f"param:{p.path}" for p in study.parameters if _is_numeric_column(df, f"param:{p.path}")][:2]
    metrics = [f"metric:{m}" for m in study.metrics if _is_numeric_column(df, f"metric:{m}")][:4]
    files = []

    def save(ax, name):
        path = folder / name
        ax.figure.savefig(path, dpi=110)
        files.append(path)

    def slug(col):
        return "".join(ch if ch.isalnum() else "_" for ch in _bare(col)).strip("_")

    for m in metrics:
        for i, p in enumerate(params):
            other = params[1 - i] if len(params) == 2 else None
            group = other if other is not None and df[other].nunique() <= 6 else None
            save(plot_metric_vs_parameter(df, p, m, group_by=group, units=units), f"{slug(m)}__vs__{slug(p)}.png")
    if len(params) == 2:
        for m in metrics[:2]:
            save(plot_metric_map(df, params[0], params[1], m, units=units),
                 f"{slug(m)}__map__{slug(params[0])}__{slug(params[1])}.png")
    if len(metrics) >= 2:
        senses = []
        for m in metrics[:2]:
            sense = "min"
            if study.objective is not None and f"metric:{study.objective.metric}" == m:
                sense = "min" if study.objective.sign > 0 else "max"
            senses.append(sense)
        save(plot_pareto_front(df, metrics[0], metrics[1], tuple(senses), units=units,
                               annotate=params[0] if params else None),
             f"pareto__{slug(metrics[0])}__{slug(metrics[1])}.png")
    if study.objective is not None and "energy" in df and len(df):
        ax = _new_ax(None)
        opt = df[df["source"] == "optimizer"]
        e = _numeric(opt["energy"])
        ax.plot(np.arange(len(e)), e, "o", ms=3, label="evaluation")
        ax.plot(np.arange(len(e)), np.minimum.accumulate(np.where(np.isfinite(e), e, np.inf)), "-",
                label="best so far")
        ax.set_xlabel("evaluation")
        ax.set_ylabel(f"energy (sign x {study.objective.metric}; penalised)")
        ax.set_yscale("symlog", linthresh=1e-6)
        ax.legend(fontsize="small")
        save(ax, "optimisation_energy.png")
    return files

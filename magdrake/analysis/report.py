"""``report.html``: a self-contained page per run, or a side-by-side comparison of several runs.

Single run (``write_report(run_dir)`` -> ``<run>/report.html``): the scenario summary, the
error statistics of eqs. 1-3 (:func:`magdrake.analysis.statistics.error_summary`) and the
per-robot entries of metrics.json, the events, the figures of
:mod:`magdrake.analysis.plots` (also saved as ``<run>/plots/*.png``), the replay
(``replay.html`` linked and embedded in an iframe when present) and the raw scenario.yaml and
metrics.json.  Several runs (``write_report([a, b, ...])``): a table of the runs, their metrics
side by side with the best value of each row marked, the scenario fields that differ, overlaid
figures, and per-run links.  Images are embedded as base64 PNG by default, so the page is one
file that can be mailed or archived; ``embed_images=False`` links the PNG files instead.
A figure that fails to draw shows its error in the page instead of aborting the report.
"""
from __future__ import annotations

import argparse
import base64
import datetime as _dt
import html
import io
import json
import math
import os
import sys
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from . import plots
from .run_data import RunData, as_run
from .statistics import SUMMARY_COLUMNS, error_summary, unique_labels

#: summary column -> (heading, display factor, unit)
METRIC_LABELS = {
    "samples": ("samples", 1.0, ""),
    "position_rms_m": ("position RMS", 1e3, "mm"), "position_max_m": ("position max", 1e3, "mm"),
    "rms_x_m": ("RMS x", 1e3, "mm"), "rms_y_m": ("RMS y", 1e3, "mm"), "rms_z_m": ("RMS z", 1e3, "mm"),
    "max_x_m": ("max |x|", 1e3, "mm"), "max_y_m": ("max |y|", 1e3, "mm"), "max_z_m": ("max |z|", 1e3, "mm"),
    "orientation_rms_deg": ("orientation RMS", 1.0, "deg"), "orientation_max_deg": ("orientation max", 1.0, "deg"),
}
_SUMMARY_ORDER = ["position_rms_m", "position_max_m", "rms_x_m", "rms_y_m", "rms_z_m", "max_x_m", "max_y_m",
                  "max_z_m", "orientation_rms_deg", "orientation_max_deg", "samples"]
_STATUS_CLASS = {"ok": "ok", "diverged": "warn", "failed": "bad"}

CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:24px auto;max-width:1180px;
color:#222;line-height:1.4;padding:0 16px}
h1{font-size:1.6em;margin-bottom:0}h2{border-bottom:2px solid #ddd;padding-bottom:4px;margin-top:32px}
.sub{color:#666;margin-top:2px}
table{border-collapse:collapse;margin:8px 0 16px 0;font-size:0.92em}
th,td{border:1px solid #ccc;padding:4px 8px;text-align:left;vertical-align:top}
th{background:#f3f3f3}td.num{text-align:right;font-variant-numeric:tabular-nums}
td.best{background:#e3f6e3;font-weight:600}
.badge{display:inline-block;padding:1px 10px;border-radius:10px;font-weight:600;color:white}
.ok{background:#2e8b3e}.warn{background:#d98200}.bad{background:#c0392b}.unknown{background:#888}
figure{margin:16px 0}figure img{max-width:100%;border:1px solid #ddd}
figcaption{color:#555;font-size:0.9em}
pre{background:#f7f7f7;padding:8px;overflow:auto;max-height:480px;font-size:0.85em}
.err{color:#c0392b}iframe{width:100%;height:640px;border:1px solid #ccc}
nav a{margin-right:14px}
"""

_CAPTIONS = {
    "trajectory": "Desired (dashed), true (solid) and estimated (dotted) paths; o start, x end.",
    "errors": "Control error (eq. 2) and, when tracked, tracking error (eq. 1) over time; RMS and max "
              "(eq. 3) in the titles.",
    "actuators": "Actuator commands: coil currents, arm joint angles, actuating-magnet position.",
    "field_force": "Magnetic field, force and torque at the robot magnet.",
    "contact": "Contact force on the robot.",
    "tissue": "FEM tissue (environment.model: deformable): largest displacement, indentation along the wall "
              "normal and largest principal strain.",
    "other_signals": "Logged signals not shown in the other figures.",
    "compare_metrics": "RMS and max errors (eq. 3) per run.",
    "compare_trajectory": "True paths of the runs overlaid on the desired path(s).",
    "compare_errors": "Error over time of each run.",
    "compare_field_force": "Field and force magnitude at the robot magnet of each run.",
}


# ---------------------------------------------------------------------------------------------
# Small HTML helpers
# ---------------------------------------------------------------------------------------------
def _e(x) -> str:
    return html.escape(str(x))


def fmt_value(v, factor: float = 1.0) -> str:
    """A number as shown in the report: 4 significant digits after scaling; '-' for None/NaN."""
    if v is None:
        return "-"
    if isinstance(v, bool) or isinstance(v, np.bool_):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)) and factor == 1.0:
        return str(int(v))
    if isinstance(v, (float, np.floating, int, np.integer)):
        x = float(v) * factor
        return "-" if not math.isfinite(x) else f"{x:.4g}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(fmt_value(u, factor) for u in v) + "]"
    return str(v)


def _metric_display(key: str):
    """(label, factor, unit) for a metrics.json / summary key, from the SI unit in its name."""
    if key in METRIC_LABELS:
        return METRIC_LABELS[key]
    for suf, f, u in (("_m", 1e3, "mm"), ("_deg", 1.0, "deg"), ("_s", 1.0, "s"), ("_N", 1.0, "N"),
                      ("_T", 1e3, "mT"), ("_A", 1.0, "A")):
        if key.endswith(suf):
            return key[: -len(suf)].replace("_", " "), f, u
    return key.replace("_", " "), 1.0, ""


def _table(header: Sequence[str], rows: Sequence[Sequence[str]], raw: bool = False) -> str:
    """An HTML table; cells are escaped unless ``raw`` (then each cell is ``(html, css_class)``)."""
    out = ["<table><thead><tr>" + "".join(f"<th>{_e(h)}</th>" for h in header) + "</tr></thead><tbody>"]
    for r in rows:
        if raw:
            out.append("<tr>" + "".join(f'<td class="{c}">{v}</td>' if c else f"<td>{v}</td>" for v, c in r)
                       + "</tr>")
        else:
            out.append("<tr>" + "".join(f"<td>{_e(v)}</td>" for v in r) + "</tr>")
    out.append("</tbody></table>")
    return "\n".join(out)


def _badge(status: str) -> str:
    return f'<span class="badge {_STATUS_CLASS.get(status, "unknown")}">{_e(status)}</span>'


def _png_data_uri(fig_or_path) -> str:
    if isinstance(fig_or_path, (str, Path)):
        data = Path(fig_or_path).read_bytes()
    else:
        buf = io.BytesIO()
        fig_or_path.savefig(buf, format="png", dpi=100)
        data = buf.getvalue()
    return "data:image/png;base64," + base64.b64encode(data).decode("ascii")


def _figure_html(name: str, src: str) -> str:
    cap = _CAPTIONS.get(name, name)
    return (f'<figure id="fig-{_e(name)}"><img alt="{_e(name)}" src="{src}">'
            f"<figcaption><b>{_e(name.replace('_', ' '))}</b>: {_e(cap)}</figcaption></figure>")


def _rel(target: Path, start_dir: Path) -> str:
    return Path(os.path.relpath(Path(target).resolve(), Path(start_dir).resolve())).as_posix()


# ---------------------------------------------------------------------------------------------
# Sections
# ---------------------------------------------------------------------------------------------
def _entries(run: RunData, key: str) -> list:
    v = run.scenario.get(key)
    return v if isinstance(v, list) else []


_DETAIL_KEYS = [("mass", 1.0, "kg"), ("magnet_moment", 1.0, "A m^2"), ("moment", 1.0, "A m^2"),
                ("diameter", 1e3, "mm"), ("length", 1e3, "mm"), ("current_limit", 1.0, "A"),
                ("magnet_moment_magnitude", 1.0, "A m^2")]


def _describe_entry(d) -> str:
    tag = getattr(d, "tag", "") or d.get("kind", "")
    parts = [f"{k} {fmt_value(d[k], f)} {u}" for k, f, u in _DETAIL_KEYS
             if k in d and isinstance(d[k], (int, float)) and not isinstance(d[k], bool)]
    if "coils" in d and isinstance(d["coils"], list):
        parts.append(f"{len(d['coils'])} coils")
    return f"{d.get('name', '?')} ({tag})" + (": " + ", ".join(parts) if parts else "")


def summary_rows(run: RunData) -> list[tuple[str, str]]:
    """(field, value) rows of the scenario/run summary table."""
    m, s = run.metrics, run.scenario
    sim = s.get("simulation", {}) if isinstance(s.get("simulation"), dict) else {}
    plant = s.get("plant_config") if isinstance(s.get("plant_config"), dict) else sim  # older runs: simulation.time_step
    rows = [("scenario", run.name), ("description", s.get("description", "")),
            ("status", run.status), ("message", m.get("message", "") or "-"),
            ("simulated time", f"{fmt_value(m.get('sim_time_s'))} s"
             + (f" of {fmt_value(sim.get('duration'))} s" if "duration" in sim else "")),
            ("wall time", f"{fmt_value(m.get('wall_time_s'))} s"),
            ("real-time factor", fmt_value(m.get("realtime_factor"))),
            ("time step / control / log rate",
             f"{fmt_value(plant.get('time_step'))} s / {fmt_value(sim.get('control_rate'))} Hz / "
             f"{fmt_value(sim.get('log_rate'))} Hz"),
            ("logged samples", f"{len(run.timeseries)} rows x {len(run.columns)} columns")]
    env = s.get("environment")
    if isinstance(env, dict):
        rows.append(("environment", f"{env.get('anatomy', '?')} ({env.get('model', '?')}), "
                                    f"friction {fmt_value(env.get('friction'))}"))
    rows.append(("robots", "; ".join(_describe_entry(r) for r in _entries(run, "robots")) or
                 ", ".join(run.robots()) or "-"))
    rows.append(("actuators", "; ".join(_describe_entry(a) for a in _entries(run, "actuators")) or
                 ", ".join(run.actuators()) or "-"))
    if _entries(run, "sensors"):
        rows.append(("sensors", "; ".join(_describe_entry(x) for x in _entries(run, "sensors"))))
    trajs = _entries(run, "trajectories")
    if trajs:
        rows.append(("trajectories", "; ".join(f"{t.get('robot') or '(first robot)'}: {t.get('kind', '?')}"
                                               for t in trajs)))
    ctrl = s.get("controller")
    if isinstance(ctrl, dict):
        rows.append(("controller", f"{ctrl.get('kind', '?')}"
                     + (f", orientation {ctrl['orientation']}" if "orientation" in ctrl else "")))
    est = s.get("estimator")
    if isinstance(est, dict):
        rows.append(("estimator", str(est.get("kind", "?"))))
    return rows


def _summary_section(run: RunData) -> str:
    rows = [((_e(k), ""), (_badge(v) if k == "status" else _e(v), "")) for k, v in summary_rows(run)]
    return "<h2 id=\"summary\">Scenario and run</h2>" + _table(["field", "value"], rows, raw=True)


def _error_table(summary: pd.DataFrame) -> str:
    if not len(summary):
        return "<p>No error statistics: the run logged no desired or estimated pose.</p>"
    header = ["robot", "error"] + [f"{METRIC_LABELS[c][0]}" + (f" ({METRIC_LABELS[c][2]})" if METRIC_LABELS[c][2]
                                                              else "") for c in _SUMMARY_ORDER]
    rows = []
    for (robot, kind), r in summary.iterrows():
        cells = [(_e(robot), ""), (_e(kind + (" (eq. 2)" if kind == "control" else " (eq. 1)")), "")]
        for c in _SUMMARY_ORDER:
            v = r[c]
            cells.append((fmt_value(int(v)) if c == "samples" else fmt_value(v, METRIC_LABELS[c][1]), "num"))
        rows.append(cells)
    return _table(header, rows, raw=True)


def _robot_metrics_table(run: RunData) -> str:
    robots = run.metrics.get("robots") or {}
    if not robots:
        return ""
    rows = []
    for name, entry in robots.items():
        for k, v in (entry or {}).items():
            label, f, u = _metric_display(k)
            rows.append(((_e(name), ""), (_e(label), ""), (_e(fmt_value(v, f)), "num"), (_e(u), "")))
    return ("<h3>metrics.json, per robot</h3>" + _table(["robot", "metric", "value", "unit"], rows, raw=True))


def _events_section(run: RunData) -> str:
    ev = run.events()
    if not len(ev):
        return '<h2 id="events">Events</h2><p>No events.</p>'
    rows = [(fmt_value(r["time"]), r["kind"], r["detail"]) for _, r in ev.iterrows()]
    return '<h2 id="events">Events</h2>' + _table(["time (s)", "kind", "detail"], rows)


def _figures_section(figs: dict, title: str, anchor: str) -> str:
    if not figs:
        return f'<h2 id="{anchor}">{_e(title)}</h2><p>No figures: nothing plottable was logged.</p>'
    return f'<h2 id="{anchor}">{_e(title)}</h2>' + "\n".join(figs.values())


def _render_figures(makers: dict, *, save_dir: Path | None, link_dir: Path | None, embed: bool) -> dict[str, str]:
    """name -> <figure> html.  Each maker is called on its own; a failure is reported inline."""
    out = {}
    for name, make in makers.items():
        try:
            fig = make()
            if fig is None:
                continue
            if save_dir is not None:
                save_dir.mkdir(parents=True, exist_ok=True)
                path = save_dir / f"{name}.png"
                fig.savefig(path, dpi=100)
                src = _png_data_uri(path) if embed else _rel(path, link_dir)
            else:
                src = _png_data_uri(fig)
            out[name] = _figure_html(name, src)
        except Exception as exc:  # keep the report; show what failed
            out[name] = f'<p class="err">figure {_e(name)} failed: {_e(type(exc).__name__)}: {_e(exc)}</p>'
    return out


def _replay_section(run: RunData, out_dir: Path, embed_replay: bool = True) -> str:
    if run.path is None or not (run.path / "replay.html").exists():
        return ""
    rel = _rel(run.path / "replay.html", out_dir)
    frame = f'<iframe src="{_e(rel)}" loading="lazy" title="replay"></iframe>' if embed_replay else ""
    return (f'<h2 id="replay">Replay</h2><p><a href="{_e(rel)}">open replay.html</a> (Meshcat recording; '
            f"play, pause and scrub with its animation controls)</p>{frame}")


def _raw_section(run: RunData) -> str:
    parts = []
    if run.scenario_text:
        parts.append(f"<details><summary>scenario.yaml</summary><pre>{_e(run.scenario_text)}</pre></details>")
    if run.metrics:
        parts.append(f"<details><summary>metrics.json</summary><pre>{_e(json.dumps(run.metrics, indent=2))}</pre>"
                     "</details>")
    return ('<h2 id="files">Files</h2>' + "\n".join(parts)) if parts else ""


def _page(title: str, body: str) -> str:
    stamp = _dt.datetime.now().strftime("%Y-%m-%d %H:%M:%S")
    return (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
            f'<meta name="viewport" content="width=device-width, initial-scale=1">'
            f"<title>{_e(title)}</title><style>{CSS}</style></head><body>\n{body}\n"
            f'<p class="sub">generated by magdrake.analysis.report on {stamp}</p></body></html>\n')


# ---------------------------------------------------------------------------------------------
# Single run
# ---------------------------------------------------------------------------------------------
def single_report_html(run, out_dir: Path, *, embed_images: bool = True, save_plots: bool = True,
                       embed_replay: bool = True) -> str:
    """The HTML text of a one-run report to be written in ``out_dir`` (links are relative to it)."""
    run = as_run(run)
    out_dir = Path(out_dir)
    save_dir = (run.path / "plots") if (save_plots and run.path is not None) else None
    if not embed_images and save_dir is None:
        raise ValueError("embed_images=False needs a run folder to save the PNG files into (save_plots=True)")
    makers = {n: (lambda f=f: f(run)) for n, f in plots.FIGURES.items()}
    figs = _render_figures(makers, save_dir=save_dir, link_dir=out_dir, embed=embed_images)
    summ = error_summary(run)
    nav = ('<nav><a href="#summary">summary</a><a href="#metrics">metrics</a><a href="#events">events</a>'
           '<a href="#plots">plots</a>' + ('<a href="#replay">replay</a>' if run.path is not None and
                                            (run.path / "replay.html").exists() else "")
           + '<a href="#files">files</a></nav>')
    body = [f"<h1>magdrake report: {_e(run.name)}</h1>",
            f'<p class="sub">{_badge(run.status)} run folder <code>{_e(run.path or "(in memory)")}</code></p>',
            nav, _summary_section(run),
            '<h2 id="metrics">Error statistics (eqs. 1-3)</h2>',
            "<p>Control error e<sub>A</sub> = true - desired (eq. 2), tracking error e<sub>L</sub> = estimated - "
            "true (eq. 1); RMS = sqrt(mean e<sub>k</sub><sup>2</sup>), max = max |e<sub>k</sub>| (eq. 3). "
            + ("Orientation (rolling capsule): angle between the long axis and the commanded rotation axis "
               "up x heading*, as lines." if run.scenario_value("controller.kind") == "rolling" else
               "Orientation: angle between the magnet moment directions.") + "</p>",
            _error_table(summ), _robot_metrics_table(run), _events_section(run),
            _figures_section(figs, "Plots", "plots"), _replay_section(run, out_dir, embed_replay), _raw_section(run)]
    return _page(f"magdrake report: {run.name}", "\n".join(b for b in body if b))


# ---------------------------------------------------------------------------------------------
# Comparison
# ---------------------------------------------------------------------------------------------
def _flatten(node, prefix: str = "") -> dict:
    """Dotted-path leaves of a parsed scenario; list items with a ``name`` use it: robots[capsule].mass."""
    out = {}
    if isinstance(node, dict):
        for k, v in node.items():
            out.update(_flatten(v, f"{prefix}.{k}" if prefix else str(k)))
        tag = getattr(node, "tag", None)
        if tag:
            out[f"{prefix}.type" if prefix else "type"] = tag
    elif isinstance(node, list) and node and all(isinstance(v, dict) for v in node):
        names = [v.get("name") for v in node]
        use_names = all(isinstance(n, str) and n for n in names) and len(set(names)) == len(names)
        for i, v in enumerate(node):
            key = f"{prefix}[{names[i] if use_names else i}]"
            out[key] = getattr(v, "tag", None) or "present"  # the entry itself (see scenario_differences)
            sub = _flatten(v, key)
            if use_names:
                sub.pop(f"{key}.name", None)
            sub.pop(f"{key}.type", None)
            out.update(sub)
    else:
        out[prefix] = node
    return out


def scenario_differences(runs: Sequence[RunData], labels: Sequence[str] | None = None) -> pd.DataFrame:
    """Scenario fields whose values differ between runs: index dotted path, one column per run
    (``-`` where a run lacks the field).  ``simulation.duration`` and ``name`` included."""
    labels = list(labels) if labels is not None else unique_labels(list(runs))
    flats = [_flatten(r.scenario) for r in runs]
    keys = list(dict.fromkeys(k for f in flats for k in f))
    rows = {}
    for k in keys:
        # A field of a list entry (robots[capsule]) that only some runs have: shown only when it
        # differs between the runs that have the entry (the entry's own row shows its absence).
        entry = k[: k.rfind("]") + 1] if "]" in k else ""
        vals = [f.get(k, "-") for f in flats]
        have = [v for f, v in zip(flats, vals) if not entry or entry == k or entry in f]
        dumped = [json.dumps(v, sort_keys=True, default=str) for v in have]
        if len(set(dumped)) > 1:
            rows[k] = [fmt_value(v) if not isinstance(v, str) else v for v in vals]
    return pd.DataFrame.from_dict(rows, orient="index", columns=labels)


def comparison_table(runs: Sequence[RunData], labels: Sequence[str] | None = None) -> pd.DataFrame:
    """Metrics side by side (SI): rows ``status``, ``sim_time_s``, ``wall_time_s``,
    ``realtime_factor`` then ``<robot> <kind> <metric>`` of :func:`error_summary`; columns runs."""
    labels = list(labels) if labels is not None else unique_labels(list(runs))
    data: dict[str, dict] = {}
    for lab, r in zip(labels, runs):
        col = {"status": r.status, "sim_time_s": r.metrics.get("sim_time_s"),
               "wall_time_s": r.metrics.get("wall_time_s"), "realtime_factor": r.metrics.get("realtime_factor")}
        s = error_summary(r)
        for (robot, kind), row in s.iterrows():
            for c in _SUMMARY_ORDER:
                col[f"{robot} {kind} {c}"] = row[c]
        # Every other scalar a robot reports in metrics.json (e.g. a rod's max_bending_deg,
        # n_targets_reached), so designs compare on their own figures of merit too.
        for robot, entry in (r.metrics.get("robots") or {}).items():
            for key, value in entry.items():
                if isinstance(value, bool):  # yes / no, as in the single-run report (not 1 / 0)
                    col[f"{robot} {key.replace('_', ' ')}"] = fmt_value(value)
                    continue
                if isinstance(value, (int, float)) and key not in _SUMMARY_ORDER and not key.startswith("position_") \
                        and not key.startswith("orientation_"):
                    col[f"{robot} {key}"] = value
                elif key == "targets_reached" and isinstance(value, list):
                    col[f"{robot} targets_reached"] = ", ".join(value) if value else "none"
        data[lab] = col
    order = list(dict.fromkeys(k for col in data.values() for k in col))
    return pd.DataFrame(data, index=order)


def _comparison_metrics_html(table: pd.DataFrame) -> str:
    header = ["metric", "unit"] + list(table.columns)
    rows = []
    for key, vals in table.iterrows():
        metric = key.rsplit(" ", 1)[-1]
        if key == "status":
            cells = [(_e("status"), ""), ("", "")] + [(_badge(v) if isinstance(v, str) else "-", "") for v in vals]
            rows.append(cells)
            continue
        if metric in METRIC_LABELS:
            lab, f, u = METRIC_LABELS[metric]
            name = key[: -len(metric)].strip() + " " + lab
        else:
            lab, f, u = _metric_display(key)
            name = lab
        if any(isinstance(v, str) for v in vals):  # text rows (e.g. the targets reached)
            rows.append([(_e(key), ""), ("", "")] + [(_e(str(v)) if v is not None else "-", "") for v in vals])
            continue
        nums = np.array([float(v) if v is not None and not isinstance(v, str) else np.nan for v in vals])
        lower_better = metric in METRIC_LABELS and metric != "samples"
        best = np.nanmin(nums) if lower_better and np.sum(np.isfinite(nums)) >= 2 else None
        cells = [(_e(name), ""), (_e(u), "")]
        for v in nums:
            cls = "num best" if best is not None and np.isfinite(v) and v == best else "num"
            cells.append((_e(fmt_value(int(v)) if metric == "samples" and np.isfinite(v) else fmt_value(v, f)), cls))
        rows.append(cells)
    return _table(header, rows, raw=True)


def comparison_report_html(runs, out_dir: Path, labels: Sequence[str] | None = None, *,
                           embed_images: bool = True, plots_dir: Path | None = None) -> str:
    """The HTML text of a comparison report of several runs, to be written in ``out_dir``."""
    runs = [as_run(r) for r in runs]
    if len(runs) < 2:
        raise ValueError(f"runs: a comparison needs at least 2 runs, got {len(runs)}")
    labels = list(labels) if labels is not None else unique_labels(runs)
    out_dir = Path(out_dir)
    if not embed_images and plots_dir is None:
        raise ValueError("embed_images=False needs plots_dir, the folder to save the comparison PNGs into")
    makers = {n: (lambda f=f: f(runs, labels)) for n, f in plots.COMPARISON_FIGURES.items()}
    figs = _render_figures(makers, save_dir=plots_dir, link_dir=out_dir, embed=embed_images)

    run_rows = []
    for lab, r in zip(labels, runs):
        links = []
        if r.path is not None:
            for f in ("report.html", "replay.html"):
                if (r.path / f).exists():
                    links.append(f'<a href="{_e(_rel(r.path / f, out_dir))}">{f}</a>')
        desc = r.scenario.get("description", "") if isinstance(r.scenario, dict) else ""
        run_rows.append([(f"<b>{_e(lab)}</b>", ""), (_e(r.name), ""), (_e(desc), ""), (_badge(r.status), ""),
                         (f"<code>{_e(r.path or '(in memory)')}</code>", ""), (" ".join(links) or "-", "")])
    diffs = scenario_differences(runs, labels)
    diff_html = ("<p>The scenarios are identical.</p>" if not len(diffs) else
                 _table(["field"] + labels, [[k] + list(v) for k, v in diffs.iterrows()]))
    events = []
    for lab, r in zip(labels, runs):
        for _, e in r.events().iterrows():
            events.append([lab, fmt_value(e["time"]), e["kind"], e["detail"]])
    ev_html = _table(["run", "time (s)", "kind", "detail"], events) if events else "<p>No events.</p>"
    body = [f"<h1>magdrake comparison: {len(runs)} runs</h1>",
            f'<p class="sub">{_e(", ".join(labels))}</p>',
            '<nav><a href="#runs">runs</a><a href="#metrics">metrics</a><a href="#differences">differences</a>'
            '<a href="#events">events</a><a href="#plots">plots</a></nav>',
            '<h2 id="runs">Runs</h2>',
            _table(["run", "scenario", "description", "status", "folder", "links"], run_rows, raw=True),
            '<h2 id="metrics">Metrics side by side</h2>',
            "<p>Errors of eqs. 1-3 (control = true - desired, tracking = estimated - true; RMS and max over "
            "the run). The lowest error of each row is marked.</p>",
            _comparison_metrics_html(comparison_table(runs, labels)),
            '<h2 id="differences">Scenario differences</h2>', diff_html,
            '<h2 id="events">Events</h2>', ev_html,
            _figures_section(figs, "Overlaid plots", "plots")]
    return _page(f"magdrake comparison: {', '.join(labels)}", "\n".join(body))


# ---------------------------------------------------------------------------------------------
# Entry points
# ---------------------------------------------------------------------------------------------
def default_comparison_path(run_dirs: Sequence[Path]) -> Path:
    """``<common parent of the runs>/comparison_<name1>_vs_<name2>...html`` (names shortened)."""
    paths = [Path(p).resolve() for p in run_dirs]
    parent = Path(os.path.commonpath([str(p.parent) for p in paths]))
    stem = "_vs_".join(p.name for p in paths)
    if len(stem) > 80:
        stem = f"{paths[0].name}_and_{len(paths) - 1}_more"
    return parent / f"comparison_{stem}.html"


def write_report(run_dirs, out=None, *, labels: Sequence[str] | None = None, embed_images: bool = True,
                 embed_replay: bool = True) -> Path:
    """Write ``report.html`` and return its path.

    ``run_dirs``: one run (folder path or :class:`RunData`) or a sequence of them.  One run:
    ``out`` defaults to ``<run>/report.html`` and the figures are also saved in
    ``<run>/plots/``.  Two or more: a comparison; ``out`` defaults to
    :func:`default_comparison_path`.  ``embed_images`` False links PNG files instead of embedding
    them (comparison PNGs then go to ``<out stem>_plots/``).
    """
    if isinstance(run_dirs, (str, Path, RunData)):
        run_dirs = [run_dirs]
    runs = [as_run(r) for r in run_dirs]
    if not runs:
        raise ValueError("run_dirs: expected at least one run folder")
    if len(runs) == 1:
        run = runs[0]
        if out is None:
            if run.path is None:
                raise ValueError("out: required for a run that has no folder")
            out = run.path / "report.html"
        out = Path(out)
        out.parent.mkdir(parents=True, exist_ok=True)
        text = single_report_html(run, out.parent, embed_images=embed_images, embed_replay=embed_replay)
    else:
        if out is None:
            if any(r.path is None for r in runs):
                raise ValueError("out: required when a run has no folder")
            out = default_comparison_path([r.path for r in runs])
        out = Path(out)
        out.parent.mkdir(parents=True, exist_ok=True)
        plots_dir = None if embed_images else out.parent / f"{out.stem}_plots"
        text = comparison_report_html(runs, out.parent, labels, embed_images=embed_images, plots_dir=plots_dir)
    tmp = out.with_suffix(out.suffix + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(out)
    return out


def add_report_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    p.add_argument("run_dirs", nargs="+", metavar="RUN_DIR", help="results folder(s); two or more: a comparison")
    p.add_argument("--out", help="HTML file to write (default RUN_DIR/report.html, or "
                                 "comparison_<a>_vs_<b>.html beside the runs)")
    p.add_argument("--link-images", action="store_true", help="link the PNG files instead of embedding them")
    return p


def run_report(args) -> int:
    """Body of ``magdrake report`` for parsed ``args`` (see :func:`add_report_arguments`)."""
    path = write_report(args.run_dirs, args.out, embed_images=not args.link_images)
    print(f"report: {path}")
    return 0


def report_main(argv: Sequence[str] | None = None) -> int:
    """``magdrake report RUN_DIR [RUN_DIR ...] [--out FILE] [--link-images]``; 0 on success,
    2 on a user error (missing folder, bad arguments)."""
    p = add_report_arguments(argparse.ArgumentParser(prog="magdrake report",
                                                     description="Write report.html for one run or a "
                                                                 "comparison of several."))
    args = p.parse_args(list(argv) if argv is not None else None)
    try:
        return run_report(args)
    except (ValueError, FileNotFoundError) as exc:
        print(f"magdrake report: error: {exc}", file=sys.stderr)
        return 2


__all__ = ["write_report", "report_main", "add_report_arguments", "run_report", "single_report_html",
           "comparison_report_html", "comparison_table", "scenario_differences", "summary_rows",
           "default_comparison_path", "fmt_value", "METRIC_LABELS", "SUMMARY_COLUMNS"]

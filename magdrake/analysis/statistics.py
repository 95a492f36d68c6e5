"""Error statistics of the paper's eqs. 1-3 as pandas tables.

Per time step k, for each robot:

* control (actuation) error, eq. 2:  e_A(k) = p_true(k) - p_desired(k) per axis, |e_A| (Euclidean),
  e_A,o(k) = angle(true direction, desired direction);
* tracking (localisation) error, eq. 1: e_L(k) = p_estimated(k) - p_true(k), |e_L|,
  e_L,o(k) = angle(estimated direction, true direction) (only when ``<r>.estimated_*`` columns exist);
* summaries, eq. 3: e_max = max_k |e_k| and e_avg = sqrt(mean_k e_k^2) (RMS), per axis, for the
  Euclidean norm and for the orientation angle.

Directions are the magnet moment (``heading``), as in the paper.  For a rolling capsule
(``controller.kind: rolling``) the orientation is the long axis against the commanded rotation
axis up x heading*, compared as lines (sign-free), as in :func:`magdrake.runner.compute_metrics`,
so these numbers equal metrics.json's.  The RMS/max arithmetic is
:func:`magdrake.analysis.metrics.pose_error_stats`; rows with a non-finite value in a used column
(an estimator not started yet, a diverged tail) are left out.
"""
from __future__ import annotations

from typing import Iterable, Sequence

import numpy as np
import pandas as pd

from .metrics import angle_between_deg, pose_error_stats, rms
from .run_data import TIME, RunData, as_run

ERROR_KINDS = ("control", "tracking")
#: columns of :func:`error_summary`, in order (SI: m, deg)
SUMMARY_COLUMNS = ["samples", "rms_x_m", "rms_y_m", "rms_z_m", "max_x_m", "max_y_m", "max_z_m",
                   "position_rms_m", "position_max_m", "orientation_rms_deg", "orientation_max_deg"]


def _up(run: RunData) -> np.ndarray:
    g = np.asarray(run.scenario_value("simulation.gravity", [0.0, 0.0, -9.81]), float)
    n = np.linalg.norm(g)
    return -g / n if n > 0 else np.array([0.0, 0.0, 1.0])


def _directions(run: RunData, robot: str, kind: str):
    """(measured, reference) direction tracks for the orientation error of ``kind``, or (None, None)."""
    if kind == "control":
        ref = run.direction(robot, "desired")
        if ref is None:
            return None, None
        if run.scenario_value("controller.kind") == "rolling" and run.vector(robot, "axis_") is not None:
            axis = run.vector(robot, "axis_")
            ref = np.cross(_up(run), ref)
            sign = np.sign(np.einsum("ij,ij->i", axis, ref))
            sign[sign == 0] = 1.0
            return axis * sign[:, None], ref
        return run.direction(robot, "true"), ref
    return run.direction(robot, "estimated"), run.direction(robot, "true")


def _tracks(run: RunData, robot: str, kind: str):
    """(p, p_ref, d, d_ref) for ``kind``: control = true vs desired, tracking = estimated vs true."""
    if kind not in ERROR_KINDS:
        raise ValueError(f"kind: expected one of {ERROR_KINDS}, got '{kind}'")
    if kind == "control":
        p, p_ref = run.position(robot, "true"), run.position(robot, "desired")
    else:
        p, p_ref = run.position(robot, "estimated"), run.position(robot, "true")
    d, d_ref = _directions(run, robot, kind)
    return p, p_ref, d, d_ref


def _window(t: np.ndarray, time_range) -> np.ndarray:
    if time_range is None:
        return np.ones(len(t), bool)
    t0, t1 = time_range
    t0 = -np.inf if t0 is None else t0
    t1 = np.inf if t1 is None else t1
    if t1 < t0:
        raise ValueError(f"time_range: expected (start, end) with start <= end, got {time_range}")
    return (t >= t0) & (t <= t1)


def error_frame(run, robot: str, kind: str = "control", time_range=None) -> pd.DataFrame | None:
    """The per-step errors of ``kind`` ("control": eq. 2, "tracking": eq. 1) for ``robot``.

    Columns: ``time_s``, ``e_x_m``, ``e_y_m``, ``e_z_m`` (signed, measured - reference),
    ``e_norm_m`` (Euclidean) and, when both directions are logged, ``e_orientation_deg``.
    None when the scenario logs no reference (no trajectory / no estimator) for this robot.
    ``time_range=(t0, t1)`` keeps t0 <= t <= t1 (either may be None).
    """
    run = as_run(run)
    p, p_ref, d, d_ref = _tracks(run, robot, kind)
    if p is None or p_ref is None:
        return None
    t = run.time
    e = p - p_ref
    out = {TIME: t, "e_x_m": e[:, 0], "e_y_m": e[:, 1], "e_z_m": e[:, 2], "e_norm_m": np.linalg.norm(e, axis=1)}
    ok = np.all(np.isfinite(e), axis=1)
    if d is not None and d_ref is not None:
        with np.errstate(invalid="ignore"):
            out["e_orientation_deg"] = angle_between_deg(d, d_ref)
        ok &= np.all(np.isfinite(d), axis=1) & np.all(np.isfinite(d_ref), axis=1)
    ok &= _window(t, time_range)
    return pd.DataFrame(out)[ok].reset_index(drop=True)


def control_errors(run, robot: str, time_range=None) -> pd.DataFrame | None:
    """Eq. 2 errors (true - desired) over time; see :func:`error_frame`."""
    return error_frame(run, robot, "control", time_range)


def tracking_errors(run, robot: str, time_range=None) -> pd.DataFrame | None:
    """Eq. 1 errors (estimated - true) over time; see :func:`error_frame`."""
    return error_frame(run, robot, "tracking", time_range)


def summarize_errors(frame: pd.DataFrame, settle_time_s: float = 0.0) -> dict:
    """Eq. 3 over an :func:`error_frame`: per-axis RMS and max |e|, Euclidean RMS and max,
    orientation RMS and max (NaN when the frame has no orientation column or no rows).  The max
    values are over the rows at or after ``settle_time_s`` (as metrics.json's), the RMS over all."""
    n = len(frame)
    e = frame[["e_x_m", "e_y_m", "e_z_m"]].to_numpy(float)
    out = dict.fromkeys(SUMMARY_COLUMNS, float("nan"))
    out["samples"] = n
    if n == 0:
        return out
    t = frame[TIME].to_numpy(float)
    after = t >= settle_time_s
    stats = pose_error_stats(e, np.zeros_like(e), time=t, settle_time_s=settle_time_s)  # eq. 3 on e = p - p_ref
    out.update({f"rms_{a}_m": v for a, v in zip("xyz", stats["position_rms_xyz_m"])})
    if after.any():
        out.update({f"max_{a}_m": float(v) for a, v in zip("xyz", np.max(np.abs(e[after]), axis=0))})
    out["position_rms_m"], out["position_max_m"] = stats["position_rms_m"], stats["position_max_m"]
    if "e_orientation_deg" in frame:
        ang = frame["e_orientation_deg"].to_numpy(float)
        out["orientation_rms_deg"] = rms(ang)  # eq. 3 on the angles already computed
        out["orientation_max_deg"] = float(np.max(np.abs(ang[after]))) if after.any() else float("nan")
    return out


def run_settle_time(run, robot: str) -> float:
    """The settle time metrics.json states for ``robot`` (``settle_time_s``), 0 without one."""
    v = ((run.metrics or {}).get("robots") or {}).get(robot, {}).get("settle_time_s")
    return float(v) if isinstance(v, (int, float)) else 0.0


def error_summary(run, robots: Sequence[str] | None = None, kinds: Iterable[str] = ERROR_KINDS,
                  time_range=None) -> pd.DataFrame:
    """Eqs. 1-3 summary: one row per (robot, kind) that has a reference and at least one valid
    sample, columns
    :data:`SUMMARY_COLUMNS` (m, deg); control max values from the run's settle time on
    (:func:`run_settle_time`), so they equal metrics.json's.  Index: MultiIndex ``(robot, kind)``; empty frame (same
    columns) when nothing is comparable (an open-loop run without trajectory)."""
    run = as_run(run)
    rows, index = [], []
    for r in (robots if robots is not None else run.robots()):
        for k in kinds:
            f = error_frame(run, r, k, time_range)
            if f is None or not len(f):
                continue
            rows.append(summarize_errors(f, run_settle_time(run, r) if k == "control" else 0.0))
            index.append((r, k))
    mi = pd.MultiIndex.from_tuples(index, names=["robot", "kind"])
    return pd.DataFrame(rows, index=mi, columns=SUMMARY_COLUMNS)


def compare_summaries(runs, labels: Sequence[str] | None = None, time_range=None) -> pd.DataFrame:
    """The :func:`error_summary` of several runs side by side: index ``(robot, kind, metric)``,
    one column per run (``labels`` or each run's :attr:`RunData.label`, made unique)."""
    runs = [as_run(r) for r in runs]
    labels = list(labels) if labels is not None else unique_labels(runs)
    if len(labels) != len(runs):
        raise ValueError(f"labels: expected {len(runs)} labels, got {len(labels)}")
    cols = {}
    for lab, r in zip(labels, runs):
        s = error_summary(r, time_range=time_range)
        cols[lab] = s.stack() if len(s) else pd.Series(dtype=float)
    out = pd.DataFrame(cols)
    if len(out):
        out.index.names = ["robot", "kind", "metric"]
    return out


def unique_labels(runs: Sequence[RunData]) -> list[str]:
    """Run labels, suffixed ``#2``, ``#3``.. where two runs share a folder name."""
    out, seen = [], {}
    for r in runs:
        lab = r.label
        seen[lab] = seen.get(lab, 0) + 1
        out.append(lab if seen[lab] == 1 else f"{lab}#{seen[lab]}")
    return out


__all__ = ["error_frame", "control_errors", "tracking_errors", "summarize_errors", "error_summary",
           "compare_summaries", "unique_labels", "run_settle_time", "SUMMARY_COLUMNS", "ERROR_KINDS"]

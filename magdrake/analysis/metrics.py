"""Error statistics of the paper's eqs. 1-3.

Position error e_p(k) = p_true(k) - p_ref(k) per axis and Euclidean |e_p|; orientation error
e_o(k) = angle between the true and the reference moment directions.  For each,
e_max = max_k |e_k| and e_avg = sqrt(mean_k e_k^2) (RMS, eq. 3).

Settling window: a run starts from wherever the robot was put (the demo's capsule lies 40 deg off
its field), so the max values are taken over the rows at or after a settle time t_s
(``metrics.settle_time_s``; auto: the trajectory's start_time, i.e. the end of the hold at the
first waypoint), while the RMS values cover the whole run; ``metrics.json`` states t_s per robot
(``settle_time_s``).
"""
from __future__ import annotations

import numpy as np


def angle_between_deg(a, b) -> np.ndarray:
    """Angle in degrees between row vectors of ``a`` and ``b`` (K, 3); robust near 0 and 180."""
    a = np.atleast_2d(np.asarray(a, float))
    b = np.atleast_2d(np.asarray(b, float))
    cross = np.linalg.norm(np.cross(a, b), axis=1)
    dot = np.einsum("ij,ij->i", a, b)
    return np.degrees(np.arctan2(cross, dot))


def rms(x) -> float:
    x = np.asarray(x, float)
    return float(np.sqrt(np.mean(x**2))) if x.size else float("nan")


def settle_time(setting: float, trajectory_start: float = 0.0) -> float:
    """The settle time t_s, s: ``setting`` (``metrics.settle_time_s``) when >= 0, else (-1: auto)
    the trajectory's start time (0 without a trajectory)."""
    return float(setting) if setting >= 0 else max(float(trajectory_start), 0.0)


def _max_after(x: np.ndarray, mask) -> float:
    x = x if mask is None else x[mask]
    return float(np.max(x)) if x.size else float("nan")


def pose_error_stats(p_true, p_ref, d_true=None, d_ref=None, *, time=None, settle_time_s: float = 0.0) -> dict:
    """Eqs. 1-3 for a position track (K, 3) and optionally a direction track (K, 3).

    Returns ``position_rms_m``, ``position_max_m`` (Euclidean), per-axis RMS
    ``position_rms_xyz_m`` and, with directions, ``orientation_rms_deg``, ``orientation_max_deg``.
    With ``time`` (K,) the max values are over the rows with ``time >= settle_time_s`` only (NaN
    when there is none); the RMS values always cover every row.
    """
    p_true = np.atleast_2d(np.asarray(p_true, float))
    p_ref = np.atleast_2d(np.asarray(p_ref, float))
    e = p_true - p_ref
    d = np.linalg.norm(e, axis=1)
    after = None if time is None else np.asarray(time, float) >= float(settle_time_s)
    out = {
        "position_rms_m": rms(d),
        "position_max_m": _max_after(d, after),
        "position_rms_xyz_m": [rms(e[:, i]) for i in range(3)],
    }
    if d_true is not None and d_ref is not None:
        ang = angle_between_deg(d_true, d_ref)
        out["orientation_rms_deg"] = rms(ang)
        out["orientation_max_deg"] = _max_after(ang, after)
    return out


_TRACKING_KEYS = ("position_rms_m", "position_max_m", "orientation_rms_deg", "orientation_max_deg")


def tracking_block(est_p, est_d, true_p, true_d, sampled_p=None, sampled_d=None) -> dict:
    """The ``tracking`` metrics of an estimate (the paper's eq. 1 applied to estimate vs truth).

    With the true pose at each estimate's sample instant (``sampled_*``, held like the estimate)
    the main figures are the localisation error against it, and ``at_log_time`` holds the error
    against the truth at the log time, which adds the hold latency between samples (what a
    controller reading the estimate sees).  Without it, the latter are the main figures.
    Rows with a non-finite value (before the first sample) are skipped.
    """
    est_p, est_d, true_p, true_d = (np.asarray(a, float) for a in (est_p, est_d, true_p, true_d))
    ok = np.all(np.isfinite(np.hstack([est_p, est_d, true_p, true_d])), axis=1)
    live = pose_error_stats(est_p[ok], true_p[ok], est_d[ok], true_d[ok]) if np.any(ok) else None
    if sampled_p is None:
        return {} if live is None else {k: live[k] for k in _TRACKING_KEYS}
    sp, sd = np.asarray(sampled_p, float), np.asarray(sampled_d, float)
    ok_s = ok & np.all(np.isfinite(np.hstack([sp, sd])), axis=1)
    out = {}
    if np.any(ok_s):
        st = pose_error_stats(est_p[ok_s], sp[ok_s], est_d[ok_s], sd[ok_s])
        out = {k: st[k] for k in _TRACKING_KEYS}
        out["reference"] = "true pose at the sample instant"
    if live is not None:
        out["at_log_time"] = {k: live[k] for k in _TRACKING_KEYS}
    return out

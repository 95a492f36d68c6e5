"""benchmarks/paper_cases.py's table logic on tiny inputs (the runs themselves are the benchmark).

* validation II's trajectory-against-trajectory measure on a synthetic run whose answer is known
  in closed form (a capsule 1 mm beside a straight path, its long axis 10 deg off the
  path's cross direction, lagging the desired point by 2 mm);
* the goal checks and the per-target text from navigator reports;
* the document written with every row and its explanation.
"""
from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def pc():
    spec = importlib.util.spec_from_file_location("paper_cases", ROOT / "benchmarks" / "paper_cases.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up while the module runs
    try:
        spec.loader.exec_module(mod)
        yield mod
    finally:
        sys.modules.pop(spec.name, None)


def _synthetic_validation2(folder: Path, offset=1e-3, lag=2e-3, yaw_deg=10.0):
    t = np.linspace(0.0, 10.0, 401)
    qx = 0.005 + 0.004 * t                # desired point along +x, 4 mm/s
    px = qx - lag                           # the capsule 2 mm behind it, 1 mm to the side
    a = math.radians(yaw_deg)
    axis = np.column_stack([-math.sin(a) + 0 * t, math.cos(a) + 0 * t, 0.3 + 0 * t])  # tilt out of plane: ignored
    d = pd.DataFrame({
        "time_s": t, "capsule.x_m": px, "capsule.y_m": offset + 0 * t,
        "capsule.axis_x": axis[:, 0], "capsule.axis_y": axis[:, 1], "capsule.axis_z": axis[:, 2],
        "capsule.desired_x_m": qx, "capsule.desired_y_m": 0 * t,
        "capsule.desired_heading_x": 1 + 0 * t, "capsule.desired_heading_y": 0 * t, "capsule.desired_heading_z": 0 * t,
    })
    folder.mkdir(parents=True, exist_ok=True)
    d.to_csv(folder / "timeseries.csv", index=False)
    return px, qx


def test_validation2_measure_closed_form(pc, tmp_path):
    px, qx = _synthetic_validation2(tmp_path / "v2")
    v = pc.validation2_measure(tmp_path / "v2")
    # every capsule sample with px >= qx[0] is exactly 1 mm from the path; the first ones (behind
    # the path's start) are sqrt(gap^2 + 1 mm^2) from its first point
    gap = np.clip(qx[0] - px, 0.0, None)
    dist = np.sqrt(gap**2 + 1e-6)
    assert v["position_rms_m"] == pytest.approx(np.sqrt(np.mean(dist**2)), rel=1e-3)
    assert v["position_max_m"] == pytest.approx(dist.max(), rel=1e-3)
    assert v["orientation_rms_deg"] == pytest.approx(10.0, abs=1e-6)
    assert v["orientation_max_deg"] == pytest.approx(10.0, abs=1e-6)
    assert v["orientation_settled_rms_deg"] == pytest.approx(10.0, abs=1e-6)  # no corner: settled from 3 s
    # against the moving desired point instead: sqrt(lag^2 + offset^2) at every sample
    assert v["time_matched_position_rms_m"] == pytest.approx(math.hypot(2e-3, 1e-3), rel=1e-9)


def test_validation2_orientation_settled_after_corners(pc, tmp_path):
    """One 90 deg corner at 5 s: the capsule's axis takes 2 s to follow (error 90 deg, then 0);
    from 3 s after the corner on (and from 3 s after the start) the error is 0."""
    t = np.linspace(0.0, 10.0, 1001)
    turned = t >= 5.0
    head = np.where(turned[:, None], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0])
    axis = np.where((t >= 7.0)[:, None], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])  # across the heading, 2 s late
    qx = np.where(turned, 0.02, 0.004 * t)
    qy = np.where(turned, 0.004 * (t - 5.0), 0.0)
    d = pd.DataFrame({"time_s": t, "capsule.x_m": qx, "capsule.y_m": qy, "capsule.axis_x": axis[:, 0],
                      "capsule.axis_y": axis[:, 1], "capsule.axis_z": 0 * t, "capsule.desired_x_m": qx,
                      "capsule.desired_y_m": qy, "capsule.desired_heading_x": head[:, 0],
                      "capsule.desired_heading_y": head[:, 1], "capsule.desired_heading_z": 0 * t})
    (tmp_path / "v2").mkdir()
    d.to_csv(tmp_path / "v2" / "timeseries.csv", index=False)
    v = pc.validation2_measure(tmp_path / "v2")
    lagging = (t >= 5.0) & (t < 7.0)
    assert v["orientation_rms_deg"] == pytest.approx(90.0 * np.sqrt(lagging.mean()), rel=1e-6)
    assert v["orientation_settled_rms_deg"] == pytest.approx(0.0, abs=1e-6)


def _nav(reached, limits=None):
    out = []
    for i, ok in enumerate(reached, 1):
        out.append({"target": f"target_{i}", "reached": ok, "tries": 1 if ok else 3, "time_s": 5.0,
                    "closest_approach_m": 0.002 if ok else 0.012, "max_bending_deg": 40.0,
                    "limit": None if ok else (limits or {}).get(i, "bending bound")})
    return {"status": "ok", "sim_time_s": 60.0,
            "robots": {"scope": {"max_bending_deg": 41.5, "targets": {}, "navigator": out,
                                 "max_contact_force_N": 0.0, "collision_count": 0}}}


def _case(pc, key):
    return next(c for c in pc.CASES if c.key == key)


def test_goals_from_navigator_reports(pc):
    basic, d1, d2 = (_case(pc, f"case1_{n}/reference") for n in ("basic", "design1", "design2"))
    assert pc.goal_met(basic, _nav([True, False, False, False])) == "yes"
    assert pc.goal_met(basic, _nav([False, True, True, True])) == "no"
    assert pc.goal_met(d1, _nav([True, True, True, False])) == "yes"
    assert pc.goal_met(d1, _nav([True, False, True, False])).startswith("no")
    assert pc.goal_met(d2, _nav([True, True, True, True])) == "yes"
    assert pc.goal_met(d2, _nav([True, True, True, False])) == "no (3 of 4)"
    v1 = _case(pc, "validation1/reference")
    assert pc.goal_met(v1, _nav([True, True, False])) == "no (2 of 3)"
    assert pc.goal_met(v1, None) == "not run"
    c2 = _case(pc, "case2_eight/reference")
    ok = {"status": "ok", "robots": {"c": {"max_bending_deg": 10.0, "lateral_error_rms_m": 2.0e-3,
                                           "collision_count": 0}}}
    assert pc.goal_met(c2, ok) == "yes"
    ok["robots"]["c"]["collision_count"] = 3
    assert pc.goal_met(c2, ok) == "no (2.00 mm RMS, 3 wall contacts)"
    ok["robots"]["c"].update(collision_count=0, lateral_error_rms_m=2.3e-3)
    assert pc.goal_met(c2, ok) == "no (2.30 mm RMS)"
    assert pc.goal_met(_case(pc, "case3_dual/true"), ok) == "-"


def test_target_text_names_the_limit(pc, tmp_path):
    m = _nav([True, False], {2: "field authority"})
    text = pc.figures(_case(pc, "case1_design1/true"), m, tmp_path)
    assert "T1 reached (1 tr., 5 s, 40 deg)" in text
    assert "T2 not reached (3 tr.; closest 12 mm; limit: field authority)" in text
    assert "1 reached" in text and "max bending 41.5 deg" in text and "no wall contact" in text
    # a run stopped by SIGINT once the navigator had finished is labelled so, not as a failure
    m["status"] = "interrupted"
    assert pc.figures(_case(pc, "case1_design1/true"), m, tmp_path).startswith("(stopped at 60 s, the navigator done)")


def test_write_doc_has_every_row_and_explanation(pc, tmp_path):
    rows = [(c, "figures", "not run", pc.goal_met(c, None)) for c in pc.CASES]
    out = tmp_path / "paper_comparison.md"
    pc.write_doc(rows, out, "test machine")
    text = out.read_text()
    table = [ln for ln in text.splitlines() if ln.startswith("| ") and "`" in ln and "(not run)" in ln]
    assert len(table) == len(pc.CASES)
    for key in pc.EXPLAIN:
        assert f"**{key}**" in text
    assert "Machine: test machine." in text
    goals = [c for c in pc.CASES if c.goal]
    assert sum(ln.endswith("**not run**") for ln in text.splitlines()) == len(goals)

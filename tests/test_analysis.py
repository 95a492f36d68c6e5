"""Post-processing: run loading, eqs. 1-3 statistics, export, plots and HTML reports.

Statistics are checked against hand-computed values on synthetic frames (plain arithmetic in
the test) and against the raw CSV of real runs; plots and reports on small real runs of the
bundled demo scenario (0.2 s) plus synthetic frames with tracking, rod-tip and contact columns.
"""
import base64
import json
import math
import re

import numpy as np
import pandas as pd
import pytest

from magdrake.analysis import plots as P
from magdrake.analysis.report import report_main, write_report
from magdrake.analysis.export import export_main, export_run
from magdrake.analysis.run_data import RunData, load_run
from magdrake.analysis.statistics import (compare_summaries, control_errors, error_summary, tracking_errors)

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


# ---------------------------------------------------------------------------------------------
# Synthetic frames
# ---------------------------------------------------------------------------------------------
def _synthetic(with_tracking=True) -> pd.DataFrame:
    """Three rows; desired at the origin heading +x; true positions (mm) (3,4,0), (0,0,0), (1,2,2)
    and headings at 0, 90, 45 deg from +x; estimates offset from the truth by (1,0,0), (0,-2,0)
    mm, with the first row not yet estimated (NaN) and estimated headings 0 and 60 deg off."""
    mm = 1e-3
    s = 1 / math.sqrt(2)
    d = {
        "time_s": [0.0, 0.1, 0.2],
        "cap.x_m": [3 * mm, 0.0, 1 * mm], "cap.y_m": [4 * mm, 0.0, 2 * mm], "cap.z_m": [0.0, 0.0, 2 * mm],
        "cap.heading_x": [1.0, 0.0, s], "cap.heading_y": [0.0, 1.0, s], "cap.heading_z": [0.0, 0.0, 0.0],
        "cap.desired_x_m": [0.0] * 3, "cap.desired_y_m": [0.0] * 3, "cap.desired_z_m": [0.0] * 3,
        "cap.desired_heading_x": [1.0] * 3, "cap.desired_heading_y": [0.0] * 3, "cap.desired_heading_z": [0.0] * 3,
        "cap.field_x_T": [1e-3, 2e-3, 3e-3], "cap.field_y_T": [0.0] * 3, "cap.field_z_T": [0.0] * 3,
        "coils.c1_A": [1.0, 2.0, 3.0], "coils.c2_A": [0.0, -1.0, 0.5],
    }
    if with_tracking:
        c, h = math.cos(math.radians(60)), math.sin(math.radians(60))
        # row 1 true heading +y; estimate rotated 60 deg towards +z: (0, cos60, sin60)
        d.update({"cap.estimated_x_m": [np.nan, 1 * mm, 1 * mm], "cap.estimated_y_m": [np.nan, 0.0, 0.0],
                  "cap.estimated_z_m": [np.nan, 0.0, 2 * mm],
                  "cap.estimated_heading_x": [np.nan, 0.0, s], "cap.estimated_heading_y": [np.nan, c, s],
                  "cap.estimated_heading_z": [np.nan, h, 0.0]})
    return pd.DataFrame(d)


def test_control_statistics_match_hand_computed_values():
    run = RunData.from_frame(_synthetic())
    s = error_summary(run).loc[("cap", "control")]
    mm = 1e-3
    # Euclidean |e| = 5, 0, 3 mm; per-axis e_x = 3, 0, 1; e_y = 4, 0, 2; e_z = 0, 0, 2 mm
    assert s["position_rms_m"] == pytest.approx(math.sqrt((25 + 0 + 9) / 3) * mm, rel=1e-12)
    assert s["position_max_m"] == pytest.approx(5 * mm, rel=1e-12)
    assert s["rms_x_m"] == pytest.approx(math.sqrt((9 + 0 + 1) / 3) * mm, rel=1e-12)
    assert s["rms_y_m"] == pytest.approx(math.sqrt((16 + 0 + 4) / 3) * mm, rel=1e-12)
    assert s["rms_z_m"] == pytest.approx(math.sqrt(4 / 3) * mm, rel=1e-12)
    assert (s["max_x_m"], s["max_y_m"], s["max_z_m"]) == pytest.approx((3 * mm, 4 * mm, 2 * mm), rel=1e-12)
    assert s["orientation_rms_deg"] == pytest.approx(math.sqrt((0 + 90**2 + 45**2) / 3), rel=1e-9)
    assert s["orientation_max_deg"] == pytest.approx(90.0, rel=1e-9)
    assert s["samples"] == 3
    e = control_errors(run, "cap")
    assert list(e["e_x_m"]) == pytest.approx([3 * mm, 0.0, 1 * mm])  # sign: true - desired (eq. 2)


def test_tracking_statistics_skip_unestimated_rows():
    run = RunData.from_frame(_synthetic())
    e = tracking_errors(run, "cap")
    assert len(e) == 2 and list(e["time_s"]) == [0.1, 0.2]
    mm = 1e-3
    assert list(e["e_x_m"]) == pytest.approx([1 * mm, 0.0])  # sign: estimated - true (eq. 1)
    assert list(e["e_y_m"]) == pytest.approx([0.0, -2 * mm])
    s = error_summary(run).loc[("cap", "tracking")]
    assert s["position_rms_m"] == pytest.approx(math.sqrt((1 + 4) / 2) * mm, rel=1e-12)
    assert s["position_max_m"] == pytest.approx(2 * mm, rel=1e-12)
    assert s["orientation_rms_deg"] == pytest.approx(math.sqrt((60**2 + 0) / 2), rel=1e-9)
    assert s["orientation_max_deg"] == pytest.approx(60.0, rel=1e-9)
    # without estimates there is no tracking row
    assert ("cap", "tracking") not in error_summary(RunData.from_frame(_synthetic(False))).index


def test_time_range_and_rolling_orientation_reference():
    run = RunData.from_frame(_synthetic())
    s = error_summary(run, time_range=(0.05, None)).loc[("cap", "control")]
    assert s["samples"] == 2 and s["position_max_m"] == pytest.approx(3e-3)
    # Rolling capsule: reference axis = up x heading* = z x x = +y, compared as lines.
    c30, s30 = math.cos(math.radians(30)), math.sin(math.radians(30))
    f = pd.DataFrame({"time_s": [0.0, 1.0, 2.0], "cap.x_m": [0.0] * 3, "cap.y_m": [0.0] * 3, "cap.z_m": [0.0] * 3,
                      "cap.heading_x": [0.0, 0.0, 0.0], "cap.heading_y": [0.0, 0.0, 0.0],
                      "cap.heading_z": [1.0, 1.0, 1.0],
                      "cap.axis_x": [0.0, 1.0, 0.0], "cap.axis_y": [-1.0, 0.0, c30], "cap.axis_z": [0.0, 0.0, s30],
                      "cap.desired_x_m": [0.0] * 3, "cap.desired_y_m": [0.0] * 3, "cap.desired_z_m": [0.0] * 3,
                      "cap.desired_heading_x": [1.0] * 3, "cap.desired_heading_y": [0.0] * 3,
                      "cap.desired_heading_z": [0.0] * 3})
    roll = RunData.from_frame(f, scenario={"controller": {"kind": "rolling"},
                                           "simulation": {"gravity": [0.0, 0.0, -9.81]}})
    assert list(control_errors(roll, "cap")["e_orientation_deg"]) == pytest.approx([0.0, 90.0, 30.0], abs=1e-9)


def test_settle_window_takes_max_values_after_it_and_rms_over_all_rows():
    from magdrake.analysis.metrics import pose_error_stats, settle_time

    mm = 1e-3
    f = _synthetic()
    p = f[["cap.x_m", "cap.y_m", "cap.z_m"]].to_numpy()
    d = f[["cap.heading_x", "cap.heading_y", "cap.heading_z"]].to_numpy()
    ref_p, ref_d = np.zeros((3, 3)), np.tile([1.0, 0.0, 0.0], (3, 1))
    s = pose_error_stats(p, ref_p, d, ref_d, time=f["time_s"], settle_time_s=0.15)
    # |e| = 5, 0, 3 mm and 0, 90, 45 deg: only the row at t = 0.2 s counts for the max values
    assert s["position_max_m"] == pytest.approx(3 * mm, rel=1e-12)
    assert s["orientation_max_deg"] == pytest.approx(45.0, rel=1e-9)
    assert s["position_rms_m"] == pytest.approx(math.sqrt(34 / 3) * mm, rel=1e-12)
    assert s["orientation_rms_deg"] == pytest.approx(math.sqrt((90**2 + 45**2) / 3), rel=1e-9)
    assert math.isnan(pose_error_stats(p, ref_p, time=f["time_s"], settle_time_s=1.0)["position_max_m"])
    assert settle_time(-1.0, 1.0) == 1.0 and settle_time(-1.0) == 0.0 and settle_time(0.3, 1.0) == 0.3


def test_metrics_json_states_the_settle_time_and_its_max_values(tmp_path):
    from magdrake.runner import run_scenario
    from magdrake.scenario_io import load_scenario

    m = run_scenario(load_scenario("demo_capsule_helmholtz", ["simulation.duration=0.1",
                                                              "metrics.settle_time_s=0.05"]), tmp_path)
    r = m["robots"]["capsule"]
    assert r["settle_time_s"] == 0.05
    df = pd.read_csv(tmp_path / "timeseries.csv")
    h = df[["capsule.heading_x", "capsule.heading_y", "capsule.heading_z"]].to_numpy()
    ang = np.degrees(np.arccos(np.clip(h[:, 0] / np.linalg.norm(h, axis=1), -1, 1)))  # desired: +x
    late = df["time_s"].to_numpy() >= 0.05
    assert r["orientation_max_deg"] == pytest.approx(ang[late].max(), abs=1e-6)
    assert ang[0] == pytest.approx(40.0) and r["orientation_max_deg"] < 39.0  # the start is left out
    assert r["orientation_rms_deg"] == pytest.approx(np.sqrt(np.mean(ang**2)), abs=1e-6)


def test_pattern_discovery_of_robots_actuators_and_rod_tips():
    f = _synthetic()
    f["rod.tip_x_m"], f["rod.tip_y_m"], f["rod.tip_z_m"] = 0.01, 0.02, 0.03
    f["rod.desired_tip_x_m"], f["rod.desired_tip_y_m"], f["rod.desired_tip_z_m"] = 0.01, 0.02, 0.0
    f["arm.q1_rad"], f["arm.q2_rad"] = 0.1, 0.2
    run = RunData.from_frame(f)
    assert run.robots() == ["cap", "rod"]
    assert run.actuators() == ["coils", "arm"] and run.arms() == ["arm"] and run.coil_actuators() == ["coils"]
    s = error_summary(run).loc[("rod", "control")]
    assert s["position_rms_m"] == pytest.approx(0.03) and math.isnan(s["orientation_rms_deg"])


# ---------------------------------------------------------------------------------------------
# Real runs
# ---------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    from magdrake.runner import run_scenario
    from magdrake.scenario_io import load_scenario

    base = tmp_path_factory.mktemp("runs")
    a = base / "demo_rpy40"
    b = base / "demo_rpy20"
    run_scenario(load_scenario("demo_capsule_helmholtz", ["simulation.duration=0.2"]), a)
    run_scenario(load_scenario("demo_capsule_helmholtz", ["simulation.duration=0.2",
                                                          "robots[0].initial_pose.rpy_deg=[0, 0, 20]"]), b)
    return a, b


def test_load_run_and_statistics_agree_with_raw_csv(runs):
    run = load_run(runs[0])
    assert run.status == "ok" and run.name == "demo_capsule_helmholtz"
    assert run.robots() == ["capsule"] and run.actuators() == ["hm_coils"]
    assert run.scenario["simulation"]["duration"] == pytest.approx(0.2)
    assert run.scenario["robots"][0].tag == "CapsuleRobot"
    raw = np.genfromtxt(runs[0] / "timeseries.csv", delimiter=",", names=True, deletechars="")
    p = np.column_stack([raw[f"capsule.{c}_m"] for c in "xyz"])
    q = np.column_stack([raw[f"capsule.desired_{c}_m"] for c in "xyz"])
    e2 = np.sum((p - q) ** 2, axis=1)
    s = error_summary(run).loc[("capsule", "control")]
    assert s["position_rms_m"] == pytest.approx(math.sqrt(e2.mean()), rel=1e-9)
    assert s["position_max_m"] == pytest.approx(math.sqrt(e2.max()), rel=1e-9)
    assert s["orientation_max_deg"] == pytest.approx(40.0, abs=1e-6)  # starts 40 deg from the field
    m = run.metrics["robots"]["capsule"]
    assert s["position_rms_m"] == pytest.approx(m["position_rms_m"], rel=1e-9)
    assert s["orientation_rms_deg"] == pytest.approx(m["orientation_rms_deg"], rel=1e-9)


def test_mean_velocity_is_the_logged_positions_finite_difference(runs):
    # mean_v*(t_k) = (p(t_k) - p(t_k-1)) / (t_k - t_k-1) from the CSV's own positions; the first
    # row (no earlier instant) holds the instantaneous velocity.
    df = pd.read_csv(runs[0] / "timeseries.csv")
    t = df["time_s"].to_numpy()
    for c in "xyz":
        p, mean_v = df[f"capsule.{c}_m"].to_numpy(), df[f"capsule.mean_v{c}_mps"].to_numpy()
        np.testing.assert_allclose(mean_v[1:], np.diff(p) / np.diff(t), rtol=1e-6, atol=1e-10)
        assert mean_v[0] == df[f"capsule.v{c}_mps"].iloc[0]


def test_load_run_errors_and_partial_files(tmp_path, runs):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_run(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="timeseries.csv"):
        load_run(tmp_path / "empty")
    cut = tmp_path / "cut"
    cut.mkdir()
    text = (runs[0] / "timeseries.csv").read_text()
    (cut / "timeseries.csv").write_text(text + "0.21,1.5,2")  # a run killed mid-row
    r = load_run(cut)
    assert len(r.timeseries) == len(text.splitlines()) - 1 and r.metrics == {} and r.status == "unknown"


@pytest.mark.parametrize("fmt", ["parquet", "csv"])
def test_export_round_trip(tmp_path, runs, fmt):
    run = load_run(runs[0])
    written = export_run(runs[0], fmt, tmp_path / "out")
    assert set(written) == {"timeseries", "errors", "events"} and all(p.stat().st_size > 0 for p in written.values())
    back = pd.read_parquet(written["timeseries"]) if fmt == "parquet" else pd.read_csv(written["timeseries"])
    pd.testing.assert_frame_equal(back, run.timeseries, check_exact=True)
    err = pd.read_parquet(written["errors"]) if fmt == "parquet" else pd.read_csv(written["errors"])
    assert err.loc[0, "position_rms_m"] == pytest.approx(error_summary(run).iloc[0]["position_rms_m"], rel=1e-12)
    if fmt == "parquet":  # the parquet file alone restores the run
        again = load_run(written["timeseries"])
        pd.testing.assert_frame_equal(again.timeseries, run.timeseries, check_exact=True)
        assert again.metrics == run.metrics and again.scenario_text == run.scenario_text
    single = export_run(runs[0], fmt, tmp_path / f"single.{fmt}")
    assert list(single) == ["timeseries"] and single["timeseries"].exists()


def test_export_main_exit_codes(tmp_path, runs, capsys):
    assert export_main([str(runs[0]), "--format", "csv", "--out", str(tmp_path / "e")]) == 0
    assert (tmp_path / "e" / "timeseries.csv").exists()
    assert export_main([str(tmp_path / "missing")]) == 2
    assert "does not exist" in capsys.readouterr().err
    with pytest.raises(ValueError, match="format"):
        export_run(runs[0], "xlsx")


# ---------------------------------------------------------------------------------------------
# Plots
# ---------------------------------------------------------------------------------------------
UNIT_IN_LABEL = re.compile(r"\((mm|deg|s|A|m|-|[µmn]?T|[µmn]?N|[µmn]?N m|[µmn]?m/s)\)")


def _check_labelled(fig):
    """Every axes with lines has a title or suptitle, unit-carrying y and x labels, a legend."""
    assert fig._suptitle is not None and fig._suptitle.get_text()
    for ax in fig.axes:
        if not ax.lines and not ax.patches:
            continue
        assert UNIT_IN_LABEL.search(ax.get_ylabel()), ax.get_ylabel()
        assert ax.get_title()
        assert ax.get_legend() is not None or fig.legends, ax.get_title()
    bottom = [ax for ax in fig.axes if ax.get_xlabel()]
    assert all(UNIT_IN_LABEL.search(ax.get_xlabel()) for ax in bottom)
    assert bottom or all(not ax.lines for ax in fig.axes)  # only bar charts have categorical x


def test_figures_of_a_real_run_have_units_titles_and_legends(runs, tmp_path):
    run = load_run(runs[0])
    figs = P.make_figures(run)
    assert {"trajectory", "errors", "actuators", "field_force"} <= set(figs)
    assert "contact" not in figs  # not logged by this scenario
    for fig in figs.values():
        _check_labelled(fig)
    t = figs["trajectory"]
    ax3 = [a for a in t.axes if a.name == "3d"][0]
    assert (ax3.get_xlabel(), ax3.get_ylabel(), ax3.get_zlabel()) == ("x (mm)", "y (mm)", "z (mm)")
    labels = [ax.get_ylabel() for ax in figs["errors"].axes]
    assert labels == ["position error (mm)", "orientation error (deg)"]
    assert figs["errors"].axes[-1].get_xlabel() == "time (s)"
    assert [ax.get_ylabel() for ax in figs["actuators"].axes] == ["current (A)"]
    assert figs["field_force"].axes[0].get_ylabel() == "field B (mT)"  # |B| of a few mT
    # the plotted |B| is the logged field, in mT
    B = np.linalg.norm(run.vector("capsule", "field_", "_T"), axis=1)
    line = [ln for ln in figs["field_force"].axes[0].lines if ln.get_label() == "|B|"][0]
    assert np.allclose(line.get_ydata(), B * 1e3)
    paths = P.save_plots(run)
    assert set(paths) == set(figs)
    for p in paths.values():
        assert p.parent == runs[0] / "plots" and p.read_bytes()[:8] == PNG_MAGIC and p.stat().st_size > 10_000


def test_figures_pick_up_tracking_contact_and_new_columns():
    f = _synthetic()
    for c, v in zip("xyz", (0.0, 0.0, -0.05)):
        f[f"cap.contact_force_{c}_N"] = v
    f["cap.speed_mps"] = [0.0, 0.01, 0.02]
    run = RunData.from_frame(f)
    figs = P.make_figures(run)
    assert {"trajectory", "errors", "actuators", "field_force", "contact", "other_signals"} <= set(figs)
    names = [ln.get_label() for ln in figs["trajectory"].axes[1].lines]
    assert {"desired (hold)", "true", "estimated"} <= set(names)
    assert len(figs["errors"].axes) == 4  # control and tracking, position and orientation
    assert "tracking" in figs["errors"].axes[2].get_title()
    assert figs["contact"].axes[0].get_ylabel() == "force F (mN)"
    other = [ln.get_label() for ax in figs["other_signals"].axes for ln in ax.lines]
    assert other == ["speed"]  # the axis says m/s (or mm/s): no SI suffix in the legend
    for fig in figs.values():
        _check_labelled(fig)


def test_comparison_figures(runs):
    a, b = load_run(runs[0]), load_run(runs[1])
    figs = P.make_comparison_figures([a, b])
    assert set(figs) == {"compare_metrics", "compare_trajectory", "compare_errors", "compare_field_force"}
    for fig in figs.values():
        _check_labelled(fig)
    labels = {ln.get_label() for ln in figs["compare_errors"].axes[0].lines}
    assert labels == {"demo_rpy40", "demo_rpy20"}


# ---------------------------------------------------------------------------------------------
# Reports
# ---------------------------------------------------------------------------------------------
def _images(text):
    return re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', text)


def test_single_run_report(runs):
    (runs[0] / "replay.html").write_text("<html>replay</html>")
    try:
        out = write_report(runs[0])
    finally:
        (runs[0] / "replay.html").unlink()
    assert out == runs[0] / "report.html"
    text = out.read_text()
    m = json.loads((runs[0] / "metrics.json").read_text())["robots"]["capsule"]
    assert f"{m['position_rms_m'] * 1e3:.4g}" in text and f"{m['orientation_rms_deg']:.4g}" in text
    assert "demo_capsule_helmholtz" in text and "Events" in text and 'href="replay.html"' in text
    imgs = _images(text)
    assert len(imgs) == len(list((runs[0] / "plots").glob("*.png"))) >= 4
    assert all(base64.b64decode(i)[:8] == PNG_MAGIC for i in imgs)


def test_comparison_report_shows_both_runs_side_by_side(runs, tmp_path):
    out = tmp_path / "cmp.html"
    assert report_main([str(runs[0]), str(runs[1]), "--out", str(out)]) == 0
    text = out.read_text()
    ma = json.loads((runs[0] / "metrics.json").read_text())["robots"]["capsule"]
    mb = json.loads((runs[1] / "metrics.json").read_text())["robots"]["capsule"]
    row = re.search(r"<tr><td>capsule control orientation RMS</td>.*?</tr>", text).group(0)
    cells = re.findall(r'<td class="num[^"]*">([^<]*)</td>', row)
    assert cells == [f"{ma['orientation_rms_deg']:.4g}", f"{mb['orientation_rms_deg']:.4g}"]
    assert "<th>demo_rpy40</th><th>demo_rpy20</th>" in text
    assert "robots[capsule].initial_pose.rpy_deg" in text  # the design difference
    row = re.search(r"<tr><td>capsule trajectory completed</td>.*?</tr>", text).group(0)
    assert re.findall(r"<td[^>]*>([^<]*)</td>", row)[1:] == ["", "yes", "yes"]  # as in the single-run report
    assert len(_images(text)) == 4
    assert report_main([str(tmp_path / "missing")]) == 2


def test_comparison_lists_each_robots_own_figures_of_merit():
    # Design comparisons (e.g. the paper's bronchoscopy designs) need the rods' own metrics.
    from magdrake.analysis.report import comparison_table

    df = pd.DataFrame({"time_s": [0.0, 1.0], "rod.tip_x_m": [0.0, 0.01]})
    runs = [RunData.from_frame(df, metrics={"status": "ok", "robots": {"rod": {
        "max_bending_deg": b, "n_targets_reached": n, "targets_reached": t}}}) for b, n, t in
        [(8.4, 0, []), (25.4, 2, ["target_2", "target_3"])]]
    table = comparison_table(runs, labels=["basic", "design2"])
    assert list(table.loc["rod max_bending_deg"]) == [8.4, 25.4]
    assert list(table.loc["rod n_targets_reached"]) == [0, 2]
    assert list(table.loc["rod targets_reached"]) == ["none", "target_2, target_3"]

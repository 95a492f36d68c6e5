"""The bundled capsule scenarios reproduce the paper's use case III findings (issue 3).

These run the bundled scenario files unchanged (full duration) and check the figures that
metrics.json reports against the paper's: they are regression tests of the whole loop
(trajectory, PID, allocation, arms, wrench, contact).
"""
import json

import numpy as np
import pandas as pd
import pytest

from magdrake.runner import run_scenario
from magdrake.scenario_io import load_scenario


def _run(name, tmp_path, overrides=()):
    out = tmp_path / name
    metrics = run_scenario(load_scenario(name, list(overrides)), out)
    assert json.loads((out / "metrics.json").read_text())["status"] == metrics["status"]
    return metrics, pd.read_csv(out / "timeseries.csv")


def _planar_error(df, robot):
    return np.hypot(df[f"{robot}.x_m"] - df[f"{robot}.desired_x_m"], df[f"{robot}.y_m"] - df[f"{robot}.desired_y_m"])


@pytest.mark.slow
def test_single_arm_hits_a_singularity_and_its_error_grows(tmp_path):
    m, df = _run("case3_single_arm", tmp_path)
    assert m["status"] == "ok"
    sing = [e for e in m["events"] if e["kind"] == "singularity"]
    assert sing, "the single arm should report a singular configuration"
    t_sing = sing[0]["time"]
    e = _planar_error(df, "capsule")
    before = e[(df["time_s"] > 1.0) & (df["time_s"] < t_sing)].max()
    after = e[df["time_s"] >= t_sing].max()
    assert after > 3.0 * before, (before, after)
    assert m["robots"]["capsule"]["position_max_m"] == pytest.approx(float(np.sqrt(
        ((df[["capsule.x_m", "capsule.y_m", "capsule.z_m"]].values
          - df[["capsule.desired_x_m", "capsule.desired_y_m", "capsule.desired_z_m"]].values) ** 2).sum(1)).max()))


@pytest.mark.slow
def test_dual_arm_follows_the_whole_square_within_the_paper_error(tmp_path):
    m, df = _run("case3_dual_arm", tmp_path)
    r = m["robots"]["capsule"]
    assert m["status"] == "ok" and r["trajectory_completed"]
    assert r["position_rms_m"] <= 1.42e-3  # the paper's figure for the dual-magnet actuator
    assert not [e for e in m["events"] if e["kind"] in ("singularity", "workspace")]
    # The capsule visited all four sides of the 100 mm square.
    assert df["capsule.x_m"].max() - df["capsule.x_m"].min() > 0.09
    assert df["capsule.y_m"].max() - df["capsule.y_m"].min() > 0.09


@pytest.mark.slow
def test_two_capsules_are_controlled_independently(tmp_path):
    m, df = _run("case3_dual_arm_two_capsules", tmp_path)
    assert m["status"] == "ok"
    for name in ("capsule_a", "capsule_b"):
        r = m["robots"][name]
        assert r["trajectory_completed"]
        assert r["position_rms_m"] <= 0.5e-3  # paper: 0.35 and 0.48 mm


def test_current_saturation_is_an_event(tmp_path):
    # A rotating field of 50 mT needs ~56 A in the 8.9 G/A Helmholtz pair: limit 10 A.
    m, _ = _run("validation2_capsule_hm_coils", tmp_path,
                ["simulation.duration=0.3", "controller.field_magnitude=0.05", "actuators[0].ideal_pairs=true"])
    sat = [e for e in m["events"] if e["kind"] == "saturation"]
    assert sat and "limits" in sat[0]["detail"]


def test_unreachable_magnet_pose_is_an_event(tmp_path):
    # A capsule 0.6 m below the arm's base cannot be reached by its magnet.
    m, _ = _run("case3_single_arm", tmp_path, ["simulation.duration=0.1",
                                                "robots[0].initial_pose.position=[-0.05, -0.05, -0.6]",
                                                "trajectories[0].center=[0, 0, -0.6]",
                                                "simulation.workspace_radius=2.0"])
    kinds = {e["kind"] for e in m["events"]}
    assert "allocation" in kinds, m["events"]


def test_leaving_the_workspace_is_an_event(tmp_path):
    m, _ = _run("case3_single_arm", tmp_path, ["simulation.duration=0.2", "simulation.workspace_radius=0.05"])
    ws = [e for e in m["events"] if e["kind"] == "workspace"]
    assert ws and "left the workspace" in ws[0]["detail"]


def _axis_sequence(df, robot, threshold=0.9, min_samples=25):
    """The capsule long axis as a sequence of dominant world axes ('x' / 'y'), debounced."""
    ax = df[[f"{robot}.axis_x", f"{robot}.axis_y"]].abs().values
    labels = np.where(ax[:, 0] > threshold, "x", np.where(ax[:, 1] > threshold, "y", ""))
    seq, run, cur = [], 0, ""
    for lab in labels:
        if lab == cur:
            run += 1
        else:
            cur, run = lab, 1
        if cur and run == min_samples and (not seq or seq[-1] != cur):
            seq.append(cur)
    return seq


@pytest.mark.slow
def test_validation2_rolls_around_the_square_wave_turning_at_each_vertex(tmp_path):
    m, df = _run("validation2_capsule_hm_coils", tmp_path)
    r = m["robots"]["capsule"]
    assert m["status"] == "ok" and r["trajectory_completed"]
    # Square wave of 20 mm sides: +y, +x, -y, +x, from (0, 0) to (0.04, 0).
    end = np.array(r["final_position_m"][:2])
    assert np.linalg.norm(end - [0.04, 0.0]) < 5e-3, end
    assert df["capsule.y_m"].max() > 0.018 and df["capsule.x_m"].max() > 0.038
    # Rolling about its long axis, the capsule moves perpendicular to it: the axis lies along x
    # on the +-y sides and along y on the +x sides, so it turns by 90 deg at every vertex.
    assert _axis_sequence(df, "capsule") == ["x", "y", "x", "y"]
    # The capsule rolls (stays on the tissue) rather than being dragged or lifted.
    assert df["capsule.z_m"].between(0.005, 0.008).all()


def test_open_loop_currents_beyond_the_limit_are_clipped_and_reported(tmp_path):
    m, df = _run("demo_capsule_helmholtz", tmp_path, ["simulation.duration=0.1",
                                                      "actuators[0].currents=[30, 0, 0, 0, 0, 0]"])
    sat = [e for e in m["events"] if e["kind"] == "saturation"]
    assert sat and "clipped" in sat[0]["detail"]
    assert df["hm_coils.hx_A"].max() == pytest.approx(10.0)  # the scenario's current_limit


def test_electromagnet_levitation_reports_allocation_diagnostics(tmp_path):
    m, df = _run("capsule_em_hover", tmp_path)
    r = m["robots"]["capsule"]
    assert m["status"] == "ok" and r["position_max_m"] < 2e-3
    assert (df["coils.allocation_rank"].iloc[1:] == 6).all()  # 8 coils: full [b; f] control
    assert (df["coils.saturated_coils"] == 0).all()
    assert df[[f"coils.coil{j}_A" for j in range(8)]].abs().max().max() <= 20.0 + 1e-9

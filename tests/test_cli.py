"""The command line: list, check, run, errors without tracebacks, divergence handling."""
import json
import re
import subprocess
import sys
import textwrap

import pandas as pd
import pytest


def magdrake(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "magdrake.cli", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=600)


SCENARIO = textwrap.dedent("""
    name: cli_test
    description: a capsule near a fixed magnet
    simulation: {duration: 0.3, gravity: [0, 0, 0]}
    plant_config: {time_step: 0.001}
    robots:
    - !CapsuleRobot {name: cap, initial_pose: {rpy_deg: [0, 0, 20]}}
    actuators:
    - !FixedPermanentMagnet {name: pm, position: [0.2, 0, 0], moment: [5, 0, 0]}
    trajectories: [{kind: hold, headings: [[1, 0, 0]]}]
""")


@pytest.fixture
def scenario_file(tmp_path):
    p = tmp_path / "s.yaml"
    p.write_text(SCENARIO)
    return p


def test_list_shows_bundled_with_descriptions():
    r = magdrake("list")
    assert r.returncode == 0, r.stderr
    assert "demo_capsule_helmholtz" in r.stdout and "(default)" in r.stdout
    # every bundled scenario has its measured typical wall time (magdrake/scenarios/wall_times.csv,
    # benchmarks/scenario_wall_times.py --write): a new scenario needs a row
    lines = [l for l in r.stdout.splitlines()[1:] if l.strip()]
    assert lines and all(re.search(r"\s~\d+ (s|min)\s", l) for l in lines), [l for l in lines if "~" not in l]


def test_check_ok_and_errors_without_traceback(scenario_file, tmp_path):
    r = magdrake("check", str(scenario_file))
    assert r.returncode == 0 and "ok" in r.stdout
    r = magdrake("check", str(scenario_file), "--set", "robots[0].mass=-3")
    assert r.returncode == 2
    assert "robots[0].mass" in r.stderr and str(scenario_file) in r.stderr
    assert "Traceback" not in r.stderr
    bad = tmp_path / "bad.yaml"
    bad.write_text("simulation: {duraton: 1}\n")
    r = magdrake("check", str(bad))
    assert r.returncode == 2 and "simulation.duraton" in r.stderr and "Traceback" not in r.stderr
    r = magdrake("run", "no_such_thing")
    assert r.returncode == 2 and "unknown scenario" in r.stderr and "Traceback" not in r.stderr


def test_run_writes_results(scenario_file, tmp_path):
    out = tmp_path / "run"
    r = magdrake("run", str(scenario_file), "--out", str(out), "--duration", "0.2")
    assert r.returncode == 0, r.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "ok" and m["sim_time_s"] == pytest.approx(0.2)
    for key in ("wall_time_s", "realtime_factor", "events"):
        assert key in m
    cap = m["robots"]["cap"]
    for key in ("position_rms_m", "position_max_m", "orientation_rms_deg", "orientation_max_deg"):
        assert key in cap
    # The capsule started 20 deg off the desired heading: the maximum error is that angle.
    assert cap["orientation_max_deg"] == pytest.approx(20.0, abs=1e-6)
    df = pd.read_csv(out / "timeseries.csv")
    assert df["time_s"].iloc[-1] == pytest.approx(0.2)
    assert {"cap.x_m", "cap.field_x_T", "cap.torque_z_Nm"} <= set(df.columns)
    resolved = (out / "scenario.yaml").read_text()
    assert "duration: 0.2" in resolved and "!CapsuleRobot" in resolved


def test_a_flung_capsule_stops_cleanly_and_keeps_data(scenario_file, tmp_path):
    """A 1e5 A m^2 magnet 2 cm away flings the capsule out of the workspace: exit 1, data kept."""
    out = tmp_path / "fling"
    r = magdrake("run", str(scenario_file), "--out", str(out), "--set", "actuators[0].moment=[1e5, 0, 0]",
                 "--set", "actuators[0].position=[0.02, 0, 0]")
    assert r.returncode == 1
    assert "Traceback" not in r.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "left_workspace" and "robot 'cap'" in m["message"]
    assert m["sim_time_s"] < 0.3
    df = pd.read_csv(out / "timeseries.csv")
    assert len(df) >= 1 and df["time_s"].iloc[0] == 0.0


def test_diverging_run_stops_cleanly_and_keeps_data(scenario_file, tmp_path):
    """A moment of 1e30 A m^2 (refused by the loader, set here through the Python API) makes the
    state non-finite: status "diverged", the time series kept."""
    from magdrake.runner import run_scenario
    from magdrake.scenario_io import load_scenario

    s = load_scenario(str(scenario_file))
    s.actuators[0].moment = [1e30, 0.0, 0.0]
    s.simulation.workspace_radius = 1e300  # else it ends as "left_workspace" first
    out = tmp_path / "div"
    m = run_scenario(s, out)
    assert m["status"] == "diverged" and m["message"]
    assert m["sim_time_s"] < 0.3
    assert json.loads((out / "metrics.json").read_text())["status"] == "diverged"
    df = pd.read_csv(out / "timeseries.csv")
    assert len(df) >= 1 and df["time_s"].iloc[0] == 0.0

"""Bundled continuum-robot scenarios: paper validation I and use case I (bronchoscopy).

The full runs (slow) check the paper's design ranking: a stronger field (design 1) or a stronger
tip magnet (design 2) bends the bronchoscope further and reaches at least as many targets.  The
default tests check exact replay on shortened runs: the same command file twice gives the same
time series, and a scripted operator's run is reproduced bit for bit by replaying its record.
These are free-space runs (no lumen contact yet; see the scenario files).
"""
import filecmp
import json

import numpy as np
import pandas as pd
import pytest

from magdrake.runner import run_scenario
from magdrake.scenario_io import load_scenario

DESIGNS = ("case1_bronchoscopy_basic", "case1_bronchoscopy_design1", "case1_bronchoscopy_design2")


def _run(name, out, overrides=()):
    m = run_scenario(load_scenario(name, list(overrides)), out)
    assert json.loads((out / "metrics.json").read_text())["status"] == m["status"]
    return m


def test_bundled_replay_gives_the_same_run_twice(tmp_path):
    over = ["simulation.duration=2.5"]
    a = _run("case1_bronchoscopy_basic", tmp_path / "a", over)
    b = _run("case1_bronchoscopy_basic", tmp_path / "b", over)
    assert a["status"] == b["status"] == "ok"
    assert filecmp.cmp(tmp_path / "a" / "timeseries.csv", tmp_path / "b" / "timeseries.csv", shallow=False)
    assert filecmp.cmp(tmp_path / "a" / "commands.csv", tmp_path / "b" / "commands.csv", shallow=False)


def test_operator_run_is_reproduced_by_replaying_its_record(tmp_path):
    over = ["simulation.duration=3.0"]
    op = _run("validation1_phantom", tmp_path / "op", over + ["rod_control.input=operator"])
    rec = tmp_path / "op" / "commands.csv"
    rp = _run("validation1_phantom", tmp_path / "rp", over + [f"rod_control.replay_file={rec}"])
    assert op["status"] == rp["status"] == "ok"
    assert filecmp.cmp(tmp_path / "op" / "timeseries.csv", tmp_path / "rp" / "timeseries.csv", shallow=False)


@pytest.mark.slow
def test_bronchoscopy_designs_rank_as_in_the_paper(tmp_path):
    r = {}
    for name in DESIGNS:
        m = _run(name, tmp_path / name)
        assert m["status"] == "ok", m["message"]
        r[name] = m["robots"]["bronchoscope"]
    basic, d1, d2 = (r[n] for n in DESIGNS)
    # Stronger field (design 1), then stronger tip magnet (design 2): larger maximum bending ...
    assert basic["max_bending_deg"] < d1["max_bending_deg"] < d2["max_bending_deg"]
    # ... and at least as many targets reached (design 2 reaches some).
    assert basic["n_targets_reached"] <= d1["n_targets_reached"] <= d2["n_targets_reached"]
    assert d2["n_targets_reached"] >= 1
    # The operator pushes the field to the deviation of maximum torque (90 deg), as in Fig. 8d.
    for e in r.values():
        assert 85.0 < e["max_deviation_deg"] < 100.0
        assert set(e["targets"]) == {"target_1", "target_2", "target_3", "target_4"}
    # Torque-limited bending: the free-space end-moment bound m B L_free / EI (rad) at the
    # deepest insertion, E I of the true tube (OD 2.0, ID 1.5 mm, E 100 MPa).
    EI = 100e6 * np.pi / 64 * ((2.0e-3) ** 4 - (1.5e-3) ** 4)
    for name, mB in zip(DESIGNS, (0.03 * 1.2e-3, 0.03 * 2.4e-3, 0.05 * 2.4e-3)):
        bound = np.degrees(mB * r[name]["max_insertion_m"] / EI)
        assert 0.7 * bound < r[name]["max_bending_deg"] < 1.6 * bound, (name, bound)


@pytest.mark.slow
def test_validation1_phantom_open_loop_field(tmp_path):
    m = _run("validation1_phantom", tmp_path / "v1")
    assert m["status"] == "ok", m["message"]
    c = m["robots"]["catheter"]
    df = pd.read_csv(tmp_path / "v1" / "timeseries.csv")
    B = df["catheter.tip_field_T"].values
    assert np.median(B) == pytest.approx(2.9e-3, rel=0.1)  # the 29 G field, held by the arm
    assert c["allocation_mode"] == "field_force"
    assert c["n_targets_reached"] >= 1
    assert not [e for e in m["events"] if e["kind"] in ("workspace",)]


def test_a_rod_that_blows_up_is_reported_as_diverged_with_time_and_cause(tmp_path):
    import json

    from magdrake.runner import run_scenario
    from magdrake.scenario_io import load_scenario

    s = load_scenario("validation1_phantom", ["simulation.duration=1.0", "robots[0].tip_magnet_moment=1.0e25"])
    m = run_scenario(s, tmp_path / "run")
    assert m["status"] == "diverged", m["message"]
    assert " at t = " in m["message"] and m["sim_time_s"] < 1.0
    assert json.loads((tmp_path / "run" / "metrics.json").read_text())["status"] == "diverged"

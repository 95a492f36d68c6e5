"""Magnetic tracking closing the capsule control loop (issue 6, 'Closing the loop')."""
import numpy as np
import pandas as pd

from magdrake.runner import run_scenario
from magdrake.scenario_io import load_scenario


def _run(tmp_path, overrides):
    out = tmp_path / "run"
    m = run_scenario(load_scenario("case3_dual_arm_tracking", ["simulation.duration=3"] + overrides), out)
    return m, pd.read_csv(out / "timeseries.csv")


def test_estimate_feeds_the_controller_and_tracking_errors_are_reported(tmp_path):
    m, df = _run(tmp_path, [])
    r = m["robots"]["capsule"]
    assert m["status"] == "ok"
    tr = r["tracking"]
    # Independent check of the reported figure from the logged true and estimated positions
    # (after the first sample, which still holds the 2.4 mm-off prior).
    late = df["time_s"] > 0.5
    e = np.linalg.norm(df.loc[late, ["capsule.estimated_x_m", "capsule.estimated_y_m", "capsule.estimated_z_m"]].values
                       - df.loc[late, ["capsule.x_m", "capsule.y_m", "capsule.z_m"]].values, axis=1)
    assert np.sqrt(np.mean(e**2)) < 0.5e-3  # 13 nT on 25 sensors: sub-millimetre tracking
    assert tr["position_rms_m"] < 1e-3 and tr["orientation_rms_deg"] < 1.0
    assert r["position_rms_m"] < 2e-3  # the loop closed through the estimate still tracks


def test_unsubtracted_actuator_fields_bias_the_estimate_and_raise_events(tmp_path):
    m, df = _run(tmp_path, ["estimator.subtract_actuators=false", "estimator.close_loop=false"])
    assert any(e["kind"] == "tracking" for e in m["events"]), m["events"][:3]
    assert m["robots"]["capsule"]["tracking"]["position_rms_m"] > 5e-3

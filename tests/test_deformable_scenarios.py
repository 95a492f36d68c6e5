"""``environment.model: deformable`` scenarios (issue 18): force balance on FEM tissue, case III
on a deformable stomach wall, tissue metrics, bad input."""
import json

import numpy as np
import pandas as pd
import pytest

from magdrake.cli import main as cli_main
from magdrake.runner import run_scenario
from magdrake.scenario_io import load_scenario


def _run(name, tmp_path, overrides=()):
    out = tmp_path / name
    metrics = run_scenario(load_scenario(name, list(overrides)), out)
    assert json.loads((out / "metrics.json").read_text())["status"] == metrics["status"]
    return metrics, pd.read_csv(out / "timeseries.csv")


def test_capsule_resting_on_fem_tissue_balances_weight_minus_buoyancy(tmp_path):
    """The wall force (normal and friction parts, orthogonal) equals m g - B: its mean over the
    last 0.2 s within 1 %, every logged step within 2 % (the capsule keeps rocking about its axis
    by ~0.3 mm on the faceted contact, docs/deformable.md).  Weight and buoyancy come from the
    scenario, not from the simulation."""
    m, df = _run("capsule_rest_deformable", tmp_path)
    s = load_scenario("capsule_rest_deformable")
    cap = s.robots[0]
    expected = cap.mass * float(np.linalg.norm(s.simulation.gravity)) - cap.buoyancy
    rest = df["time_s"] > 0.4
    F = np.hypot(df.loc[rest, "capsule.contact_normal_N"], df.loc[rest, "capsule.contact_friction_N"])
    assert F.mean() == pytest.approx(expected, rel=0.01), (F.mean(), expected)
    assert np.allclose(F, expected, rtol=0.02), (F.min(), F.max(), expected)
    assert np.abs(df.loc[rest, ["capsule.vx_mps", "capsule.vz_mps"]].values).max() < 2e-3
    assert np.abs(df.loc[rest, "capsule.y_m"]).max() < 2e-3
    t = m["tissue"]
    # the element count is reported, near the target; the tissue gives way by micrometres
    assert abs(t["elements"] - 600) < 0.2 * 600
    assert 1e-6 < t["max_indentation_m"] < 1e-3 and 0 < t["max_strain"] < 0.1
    assert (df.loc[rest, "tissue.indentation_m"] > 1e-6).all()
    assert m["status"] == "ok" and m["robots"]["capsule"]["collision_count"] >= 1


def test_case3_on_a_deformable_stomach_wall_indents_it(tmp_path):
    """Case III on the FEM patch of the anterior wall: the magnets pull the capsule up into the
    wall, which gives way (the indentation is measured along the wall normal, +z), and the capsule
    stays in contact over the patch."""
    m, df = _run("case3_dual_arm_deformable", tmp_path, ["simulation.duration=0.6"])
    assert m["status"] == "ok", m["message"]
    late = df["time_s"] > 0.3
    assert (df.loc[late, "capsule.contact_count"] > 0).all()
    assert (df.loc[late, "capsule.contact_normal_N"] > 0.01).all()
    t = m["tissue"]
    assert t["elements"] > 300 and 1e-6 < t["max_indentation_m"] < 2e-3
    s = load_scenario("case3_dual_arm_deformable")
    a, b = s.environment.deformable.half_size
    assert (np.abs(df["capsule.x_m"]) < a).all() and (np.abs(df["capsule.y_m"]) < b).all()


@pytest.mark.parametrize("setting, message", [
    ("environment.anatomy=none", "needs an anatomy"),
    ("environment.contact_method=wall_boxes", "does not apply to model 'deformable'"),
    ("environment.deformable.material_model=rubber", "material_model"),
    ("environment.deformable.target_elements=5", "target_elements"),
])
def test_bad_deformable_settings_are_refused(setting, message, capsys):
    assert cli_main(["check", "capsule_rest_deformable", "--set", setting]) == 2
    assert message in capsys.readouterr().err


def test_check_reports_the_element_count(capsys):
    assert cli_main(["check", "case3_dual_arm_deformable"]) == 0
    out = capsys.readouterr().out
    assert "deformable FEM tissue:" in out and "tets" in out

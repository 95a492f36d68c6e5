"""Anatomies in scenarios: load-time checks, contact wiring, contact monitor, free anatomies, sheath.

Independent references: static equilibrium (a resting capsule's wall force balances m g), the
lumen geometry of the exact centerline (the capsule stays inside), counts of joints geometrically
behind the entry plane, and the file contents written by the test itself.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from magdrake.scenario_io import ScenarioError, parse_scenario_text

G = 9.81
CAPSULE = """
- !CapsuleRobot
  name: capsule
  mass: 0.0086
  inertia_diag: [0.6e-6, 0.6e-6, 0.6e-6]
  diameter: 0.012
  length: 0.025
  magnet_moment: 0.13
  initial_pose: {{position: {pos}, rpy_deg: [0, 0, 0]}}
"""


def _third_party() -> Path | None:
    env = os.environ.get("MAGDRAKE_SHARED")
    cands = ([Path(env) / "anatomies" / "third_party"] if env else [])
    cands.append(Path(__file__).resolve().parents[1].parent / "shared" / "anatomies" / "third_party")
    return next((c for c in cands if (c / "stomach.msh").is_file()), None)


TP = _third_party()
needs_shared = pytest.mark.skipif(TP is None, reason="third-party meshes not found: expected "
                                  "../shared/anatomies/third_party next to the repository")


def _scenario(env: str, robots: str = "", duration: float = 0.5, extra: str = ""):
    text = (f"name: env_test\nsimulation: {{duration: {duration}, workspace_radius: 1.0, "
            f"log_rate: 50.0}}\nplant_config: {{time_step: 0.002}}\nenvironment:\n" + "".join(f"  {line}\n" for line in env.strip().splitlines())
            + ("robots:" + robots if robots else "") + extra)
    return parse_scenario_text(text, "test.yaml")


def _errors(env: str) -> str:
    with pytest.raises(ScenarioError) as exc:
        _scenario(env)
    return str(exc.value)


# ---------------------------------------------------------------------------------------------
# load-time errors
# ---------------------------------------------------------------------------------------------
def test_unknown_anatomy_name_is_named_with_suggestion():
    msg = _errors("anatomy: stomac")
    assert "environment.anatomy" in msg and "did you mean 'stomach'" in msg


def test_missing_mesh_file(tmp_path):
    msg = _errors(f"anatomy: {tmp_path / 'nowhere.stl'}")
    assert "environment.anatomy" in msg and "not found" in msg


def test_empty_surface_mesh(tmp_path):
    p = tmp_path / "empty.obj"
    p.write_text("# nothing\n")
    msg = _errors(f"anatomy: {p}")
    assert "environment.anatomy" in msg and "empty.obj" in msg


def test_non_triangular_surface_mesh(tmp_path):
    p = tmp_path / "quads.obj"
    p.write_text("v 0 0 0\nv 0.01 0 0\nv 0.01 0.01 0\nv 0 0.01 0\nf 1 2 3 4\n")
    msg = _errors(f"anatomy: {p}")
    assert "environment.anatomy" in msg and "quads.obj" in msg and "triang" in msg.lower()


def test_wrong_units_give_a_clear_size_error(tmp_path):
    # A 10 cm tube written in mm and loaded as metres: a 100 m "aorta" (10 km with scale 100).
    import trimesh

    tube = trimesh.creation.annulus(r_min=10.0, r_max=12.0, height=100.0)
    p = tmp_path / "aorta_mm.stl"
    tube.export(p)
    msg = _errors(f"anatomy: {p}\nscale: 100.0")
    assert "environment.anatomy" in msg and "bounding-box diagonal" in msg and "unit" in msg
    s = _scenario(f"anatomy: {p}\nunit: mm")  # the right unit loads
    assert s.environment.unit == "mm"


def test_soft_model_needs_a_volume(tmp_path):
    import trimesh

    p = tmp_path / "tube.stl"
    trimesh.creation.annulus(r_min=0.01, r_max=0.012, height=0.1).export(p)
    msg = _errors(f"anatomy: {p}\nmodel: soft")
    assert "environment.model" in msg and "volume" in msg


@needs_shared
def test_soft_volume_without_interior_vertices_is_rejected_and_refine_fixes_it():
    msg = _errors(f"anatomy: {TP / 'stomach.msh'}\nmodel: soft\nscale: 0.022")
    assert "environment.anatomy" in msg and "no interior vertices" in msg and "refine_volume" in msg
    s = _scenario(f"anatomy: {TP / 'stomach.msh'}\nmodel: soft\nscale: 0.022\nrefine_volume: true")
    from magdrake.builders.anatomy import load_environment_anatomy
    from magdrake.models.anatomy.tet_mesh import interior_vertex_mask

    a = load_environment_anatomy(s.environment)
    assert interior_vertex_mask(len(a.tet_vertices), a.tets).sum() > 0


def test_method_and_model_must_agree():
    assert "environment.contact_method" in _errors("anatomy: stomach\nmodel: soft\ncontact_method: wall_boxes")
    assert "environment.contact_method" in _errors("anatomy: aortic_arch\nmodel: rigid\nfixed: false\n"
                                                   "contact_method: wall_boxes")
    assert "environment.entry" in _errors("anatomy: aortic_arch\nentry: femoral")


# ---------------------------------------------------------------------------------------------
# physics through the runner
# ---------------------------------------------------------------------------------------------
def _run(s, tmp_path):
    from magdrake.runner import run_scenario

    m = run_scenario(s, tmp_path)
    assert m["status"] == "ok", m["message"]
    return m


def test_capsule_resting_in_soft_stomach_balances_its_weight(tmp_path):
    """A capsule dropped into the antrum comes to rest; the wall force (normal + friction) = m g."""
    import pandas as pd

    from magdrake.models.anatomy.anatomy_files import load_bundled_anatomy

    anat = load_bundled_anatomy("stomach")
    p0 = np.asarray(anat.targets["antrum"].position)
    s = _scenario("anatomy: stomach\nmodel: soft\nyoungs_modulus: 1.0e5\npoisson_ratio: 0.3\nfriction: 0.3",
                  CAPSULE.format(pos=list(map(float, p0))), duration=1.5)
    m = _run(s, tmp_path)
    c = m["robots"]["capsule"]
    assert c["first_contact_time_s"] is not None and c["collision_count"] >= 1
    df = pd.read_csv(tmp_path / "timeseries.csv")
    last = df[df["time_s"] > 1.2]
    total = np.hypot(last["capsule.contact_normal_N"], last["capsule.contact_friction_N"])
    np.testing.assert_allclose(total, 0.0086 * G, rtol=0.01)
    # inside the lumen all along: on the lumen side of the nearest lumen-surface triangle (found
    # by its centroid; normals point into the lumen), about a capsule radius away
    from scipy.spatial import cKDTree

    lumen = anat.lumen_mesh()
    pos = df[["capsule.x_m", "capsule.y_m", "capsule.z_m"]].to_numpy()
    _, tri = cKDTree(lumen.triangles_center).query(pos)
    side = np.einsum("ij,ij->i", pos - lumen.triangles_center[tri], lumen.face_normals[tri])
    assert np.all(side > 0.006 - 0.003), "the capsule centre left the lumen"
    assert float(np.max(np.abs(np.diff(pos[-10:], axis=0)))) < 1e-5
    assert 0.0 < c["max_penetration_m"] < 0.004   # less than the wall thickness


def test_free_anatomy_rests_on_its_table(tmp_path):
    """fixed: false: a 0.5 kg phantom (a free body) settles < 1 mm onto its table and stays at rest."""
    from magdrake.builders import build_simulation, set_initial_conditions
    from pydrake.systems.analysis import Simulator

    s = _scenario("anatomy: vascular_phantom\nmodel: soft\nyoungs_modulus: 1.0e6\nfixed: false\nmass: 0.5\n"
                  "pose: {position: [0, 0, 0.1], rpy_deg: [0, 0, 0]}",
                  CAPSULE.format(pos=[0.05, 0.0, 0.1]).replace("0.012", "0.004").replace("0.025", "0.008"),
                  duration=0.5)
    sim = build_simulation(s, tmp_path)
    env = sim.handles["environment"]
    simulator = Simulator(sim.diagram)
    root = simulator.get_mutable_context()
    set_initial_conditions(sim, root)
    pc = sim.plant.GetMyContextFromRoot(root)
    z0 = sim.plant.EvalBodyPoseInWorld(pc, env.body).translation()[2]
    simulator.AdvanceTo(0.5)
    X = sim.plant.EvalBodyPoseInWorld(pc, env.body)
    v = sim.plant.EvalBodySpatialVelocityInWorld(pc, env.body).translational()
    assert abs(X.translation()[2] - z0) < 1e-3
    assert np.linalg.norm(v) < 1e-2
    sim.logger.close()


def test_sheath_locks_exactly_the_joints_behind_the_entry(tmp_path):
    from magdrake.builders import build_simulation, set_initial_conditions
    from magdrake.models.anatomy.anatomy_files import load_bundled_anatomy
    from pydrake.systems.analysis import Simulator

    anat = load_bundled_anatomy("aortic_arch")
    e = anat.entry_points["descending_aorta"]
    d = np.asarray(e.direction) / np.linalg.norm(e.direction)
    L = 0.3
    start = np.asarray(e.position) - L * d
    # rod x axis along d: yaw/pitch from the direction
    yaw = np.degrees(np.arctan2(d[1], d[0]))
    pitch = np.degrees(-np.arcsin(d[2]))
    rod = f"""
- !ContinuumRobot
  name: catheter
  length: {L}
  n_segments: 20
  tip_magnet_moment: 0.0
  entry_pose: {{position: {start.tolist()}, rpy_deg: [0, {pitch}, {yaw}]}}
  initial_insertion: 0.05
"""
    s = _scenario("anatomy: aortic_arch\nmodel: soft\nyoungs_modulus: 5.0e5\npoisson_ratio: 0.2", rod, duration=0.2)
    sim = build_simulation(s, tmp_path)
    env = sim.handles["environment"]
    assert len(env.sheaths) == 1
    sh = env.sheaths[0]
    np.testing.assert_allclose(sh.point, e.position, atol=1e-12)
    simulator = Simulator(sim.diagram)
    root = simulator.get_mutable_context()
    set_initial_conditions(sim, root)
    pc = sim.plant.GetMyContextFromRoot(root)
    # independent count: joint k sits at arc length s_k = k L / n from the proximal end, which is at
    # insertion 0.05 m beyond `start`; it is behind the plane when its depth < -margin.
    h = sh.robot
    depth = [(j.frame_on_parent().CalcPoseInWorld(pc).translation() - e.position) @ d for j in h.bend_y_joints]
    expected = sum(1 for x in depth if x < -sh.margin)
    assert expected > 5
    locked = sh.locked(pc)  # read from the joints
    assert int(locked.sum()) == expected
    assert all(h.bend_y_joints[k].is_locked(pc) for k in np.nonzero(locked)[0])
    sim.logger.close()


def test_metrics_json_carries_contact_metrics(tmp_path):
    from magdrake.models.anatomy.anatomy_files import load_bundled_anatomy

    p0 = np.asarray(load_bundled_anatomy("stomach").targets["antrum"].position)
    s = _scenario("anatomy: stomach\nmodel: soft", CAPSULE.format(pos=list(map(float, p0))), duration=0.3)
    _run(s, tmp_path)
    m = json.loads((tmp_path / "metrics.json").read_text())["robots"]["capsule"]
    for k in ("max_contact_force_N", "mean_contact_force_N", "collision_count", "first_contact_time_s",
              "max_penetration_m", "contact_time_s"):
        assert k in m
    assert m["max_contact_force_N"] >= m["mean_contact_force_N"] > 0


def test_cli_check_describes_the_anatomy(tmp_path, capsys):
    from magdrake.cli import main

    p = tmp_path / "s.yaml"
    p.write_text("name: s\nenvironment:\n  anatomy: stomach\n  model: soft\n  youngs_modulus: 1.0e5\n")
    assert main(["check", str(p)]) == 0
    out = capsys.readouterr().out
    assert "anatomy stomach: soft, contact hydroelastic_tissue, fixed" in out
    assert "hydroelastic modulus 5e+04 Pa" in out     # E / 2 for a wall meshed through its thickness
    p.write_text("name: s\nenvironment:\n  anatomy: stomach_tissue.vtk\n  model: soft\n")
    assert main(["check", str(p)]) == 0                # a relative path found in anatomies/
    assert "anatomy stomach_tissue.vtk" in capsys.readouterr().out


def test_contact_approximation_reaches_the_plant(tmp_path):
    from pydrake.multibody.plant import DiscreteContactApproximation

    from magdrake.builders import build_simulation

    s = _scenario("anatomy: floor", CAPSULE.format(pos=[0, 0, 0.01]), duration=0.1,
                  extra="")
    s.plant_config.discrete_contact_approximation = "lagged"
    sim = build_simulation(s, tmp_path)
    assert sim.plant.get_discrete_contact_approximation() == DiscreteContactApproximation.kLagged
    sim.logger.close()
    with pytest.raises(ScenarioError, match="plant_config.discrete_contact_approximation: must be one of"):
        parse_scenario_text("name: x\nplant_config: {discrete_contact_approximation: tamsi}\n", "x.yaml")

"""The bundled capsule scenarios reproduce the paper's use case III findings (issues 3 and 5).

These run the bundled scenario files unchanged (full duration) and check the figures that
metrics.json reports against the paper's: they are regression tests of the whole loop
(trajectory, PID, allocation, arms, wrench, soft stomach contact).

The case III capsules work against the anterior wall of the soft procedural stomach from inside.
Independently of the contact code, every logged capsule pose is checked against the posed lumen
mesh: the capsule axis (centre and both hemisphere centres) lies inside the lumen (generalized
winding number of the capped lumen surface, Jacobson et al. 2013; solid angles of Van Oosterom &
Strackee 1983), and the desired path lies on the wall offset by the capsule radius (exact
point-triangle distance, Ericson, *Real-Time Collision Detection*, 5.1.5).
"""
import json

import numpy as np
import pandas as pd
import pytest
from pydrake.math import RigidTransform, RollPitchYaw

from magdrake.models.anatomy.anatomy_files import load_bundled_anatomy
from magdrake.runner import run_scenario
from magdrake.scenario_io import load_scenario

TRACKING_RMS = 0.1e-3  # m; 13 nT on 25 sensors 9 cm below the capsule (docs/capsules.md: 0.06-0.07 mm)
CASE3 = ("case3_single_arm", "case3_dual_arm", "case3_dual_arm_two_capsules", "case3_dual_arm_tracking")


def _run(name, tmp_path, overrides=()):
    out = tmp_path / name
    metrics = run_scenario(load_scenario(name, list(overrides)), out)
    assert json.loads((out / "metrics.json").read_text())["status"] == metrics["status"]
    return metrics, pd.read_csv(out / "timeseries.csv")


def _planar_error(df, robot):
    return np.hypot(df[f"{robot}.x_m"] - df[f"{robot}.desired_x_m"], df[f"{robot}.y_m"] - df[f"{robot}.desired_y_m"])


# ----------------------------------------------------------------------------- lumen geometry
def _posed_lumen(scenario):
    """The stomach's lumen surface in world (scenario pose), capped at its openings, outward normals."""
    env = scenario.environment
    a = load_bundled_anatomy(env.anatomy)
    X = RigidTransform(RollPitchYaw(np.radians(env.pose.rpy_deg)), np.asarray(env.pose.position, float))
    V = a.lumen_vertices * env.scale @ X.rotation().matrix().T + X.translation()
    F = a.lumen_faces[:, ::-1]  # lumen normals point into the lumen: flip
    e = np.vstack([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    key = np.sort(e, axis=1)
    _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    boundary = e[cnt[inv.ravel()] == 1]  # directed boundary edges
    # caps: one fan per opening (a boundary loop), around its centroid
    import trimesh

    Vs, Fs, n = [V], [F], len(V)
    for loop in trimesh.graph.connected_components(boundary, nodes=np.unique(boundary)):
        ls = set(int(i) for i in loop)
        edges = np.array([b for b in boundary if b[0] in ls])
        Vs.append(V[list(ls)].mean(axis=0)[None])
        Fs.append(np.column_stack([edges[:, 1], edges[:, 0], np.full(len(edges), n)]))
        n += 1
    return np.vstack(Vs), np.vstack(Fs), (V, F)


def _winding_number(points, V, F, chunk=100):
    """Generalized winding number (1 inside, 0 outside) of the closed mesh (V, F) at points (N, 3)."""
    tri = V[F]
    out = np.empty(len(points))
    for s in range(0, len(points), chunk):
        r = tri[None] - points[s:s + chunk, None, None, :]
        a, b, c = r[:, :, 0], r[:, :, 1], r[:, :, 2]
        la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
        num = np.einsum("nmi,nmi->nm", a, np.cross(b, c))
        den = (la * lb * lc + np.einsum("nmi,nmi->nm", a, b) * lc + np.einsum("nmi,nmi->nm", b, c) * la
               + np.einsum("nmi,nmi->nm", c, a) * lb)
        out[s:s + chunk] = (2 * np.arctan2(num, den)).sum(axis=1) / (4 * np.pi)
    return out


def _closest_on_triangles(p, a, b, c):
    """Closest points on triangles (a, b, c) (M, 3) to the point p (3,) (Ericson 5.1.5)."""
    ab, ac, ap, bp, cp = b - a, c - a, p - a, p - b, p - c
    d1, d2 = np.einsum("ij,ij->i", ab, ap), np.einsum("ij,ij->i", ac, ap)
    d3, d4 = np.einsum("ij,ij->i", ab, bp), np.einsum("ij,ij->i", ac, bp)
    d5, d6 = np.einsum("ij,ij->i", ab, cp), np.einsum("ij,ij->i", ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        den = va + vb + vc
        q = a + ab * (vb / den)[:, None] + ac * (vc / den)[:, None]
        m = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
        q = np.where(m[:, None], a + (d1 / (d1 - d3))[:, None] * ab, q)
        m = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
        q = np.where(m[:, None], a + (d2 / (d2 - d6))[:, None] * ac, q)
        m = (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0)
        q = np.where(m[:, None], b + ((d4 - d3) / ((d4 - d3) + (d5 - d6)))[:, None] * (c - b), q)
    q = np.where(((d1 <= 0) & (d2 <= 0))[:, None], a, q)
    q = np.where(((d3 >= 0) & (d4 <= d3))[:, None], b, q)
    return np.where(((d6 >= 0) & (d5 <= d6))[:, None], c, q)


def _surface_distance(points, V, F):
    """Exact distance from points (N, 3) to the triangle mesh (V, F): the nearest vertex bounds the
    distance, so only triangles whose centroid lies within that bound plus the longest edge count."""
    from scipy.spatial import cKDTree

    tri = V[F]
    emax = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max()
    dv, _ = cKDTree(V).query(points)
    ctree = cKDTree(tri.mean(axis=1))
    out = np.empty(len(points))
    for i, (p, r) in enumerate(zip(points, dv)):
        t = tri[np.array(ctree.query_ball_point(p, r + emax), dtype=np.int64)]
        out[i] = np.linalg.norm(_closest_on_triangles(p, t[:, 0], t[:, 1], t[:, 2]) - p, axis=1).min()
    return out


def _assert_inside_lumen(scenario, df, robot, step=5):
    """Centre and both hemisphere centres of every step-th logged capsule pose are in the lumen."""
    Vc, Fc, _ = _posed_lumen(scenario)
    cfg = next(r for r in scenario.robots if r.name == robot)
    half = 0.5 * (cfg.length - cfg.diameter)
    c = df[[f"{robot}.x_m", f"{robot}.y_m", f"{robot}.z_m"]].values[::step]
    ax = df[[f"{robot}.axis_x", f"{robot}.axis_y", f"{robot}.axis_z"]].values[::step]
    assert np.all(np.isfinite(c)), "non-finite capsule positions"
    pts = np.vstack([c, c + half * ax, c - half * ax])
    w = _winding_number(pts, Vc, Fc)
    outside = np.flatnonzero(w < 0.5)
    assert len(outside) == 0, (robot, pts[outside[:3]], w[outside[:3]])


def _assert_contact_metrics(m, robot, duration):
    r = m["robots"][robot]
    for k in ("max_contact_force_N", "mean_contact_force_N", "contact_time_s",
              "collision_count", "first_contact_time_s", "max_penetration_m"):
        assert k in r, (robot, k)
    assert "max_tip_contact_force_N" not in r  # a capsule is one body: no rod-style tip metric
    # held against the wall all along: one contact episode from the start, sub-mm indentation
    assert r["collision_count"] == 1 and r["first_contact_time_s"] < 0.05
    assert r["contact_time_s"] > 0.99 * duration
    assert 0 < r["max_penetration_m"] < 1e-3


@pytest.mark.parametrize("name", CASE3)
def test_case3_desired_paths_lie_on_the_stomach_wall(name):
    # Each waypoint is the highest centre of the capsule (axis along the heading x, pitched by up
    # to 18 deg, 3 deg grid) that touches the wall: over those pitches, the closest the capsule's
    # axis segment comes to the lumen surface is its radius.
    s = load_scenario(name)
    Vc, Fc, (V, F) = _posed_lumen(s)
    assert s.environment.anatomy == "stomach" and s.environment.model == "soft"
    th = np.radians(np.arange(-18.0, 18.1, 3.0))
    axes = np.stack([np.cos(th), np.zeros_like(th), np.sin(th)], axis=1)
    for tr in s.trajectories:
        cap = next(c for c in s.robots if c.name == (tr.robot or s.robots[0].name))
        r, half = 0.5 * cap.diameter, 0.5 * (cap.length - cap.diameter)
        W = np.asarray(tr.waypoints, float)
        assert tr.kind == "waypoints" and len(W) > 20 and np.allclose(W[0], W[-1])  # a closed loop
        assert np.all(_winding_number(W, Vc, Fc) > 0.5)
        Wk = W[::3]
        seg = np.linspace(-half, half, 5)
        P = Wk[:, None, None, :] + seg[None, None, :, None] * axes[None, :, None, :]
        d = _surface_distance(P.reshape(-1, 3), V, F).reshape(len(Wk), len(th), len(seg))
        touch = d.min(axis=2).max(axis=1)
        expected = r - _indentation_offset(s, cap)
        assert np.all(np.abs(touch - expected) < 0.05e-3), (name, tr.robot, touch.min(), touch.max(), expected)


def _indentation_offset(s, cap) -> float:
    """How far the two-capsule scenario raises its path into the undeformed wall: the resting
    indentation of a capsule on its two end caps (spheres of radius R) in a Winkler layer of
    thickness h and modulus E (p = E d / h, the hydroelastic tissue model): F / 2 = pi R E d^2 / h,
    d = sqrt(F h / (2 pi E R)), F the controller's preload. The other scenarios use d = 0."""
    if s.name != "case3_dual_arm_two_capsules":
        return 0.0
    from magdrake.builders.anatomy import load_environment_anatomy

    h = float(load_environment_anatomy(s.environment).params["wall_thickness"])
    F = float(s.controller.force_offset[2])
    return float(np.sqrt(F * h / (2 * np.pi * s.environment.youngs_modulus * 0.5 * cap.diameter)))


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
    # It loses accuracy, not the capsule: still in the stomach, against its wall.
    s = load_scenario("case3_single_arm")
    _assert_inside_lumen(s, df, "capsule")
    _assert_contact_metrics(m, "capsule", s.simulation.duration)


@pytest.mark.slow
def test_dual_arm_follows_the_whole_square_within_the_paper_error(tmp_path):
    m, df = _run("case3_dual_arm", tmp_path)
    r = m["robots"]["capsule"]
    assert m["status"] == "ok" and r["trajectory_completed"]
    assert r["position_rms_m"] <= 1.42e-3  # the paper's figure for the dual-magnet actuator
    assert not [e for e in m["events"] if e["kind"] in ("singularity", "workspace")]
    # The capsule visited all four sides of the 30 mm square.
    s = load_scenario("case3_dual_arm")
    W = np.asarray(s.trajectories[0].waypoints)
    side = W[:, 0].max() - W[:, 0].min()
    assert side == pytest.approx(0.03) and W[:, 1].max() - W[:, 1].min() == pytest.approx(0.03)
    assert df["capsule.x_m"].max() - df["capsule.x_m"].min() > 0.9 * side
    assert df["capsule.y_m"].max() - df["capsule.y_m"].min() > 0.9 * side
    _assert_inside_lumen(s, df, "capsule")
    _assert_contact_metrics(m, "capsule", s.simulation.duration)


@pytest.mark.slow
def test_two_capsules_are_controlled_independently(tmp_path):
    m, df = _run("case3_dual_arm_two_capsules", tmp_path)
    assert m["status"] == "ok"
    s = load_scenario("case3_dual_arm_two_capsules")
    for name in ("capsule_a", "capsule_b"):
        r = m["robots"][name]
        assert r["trajectory_completed"]
        _assert_inside_lumen(s, df, name)
        assert r["contact_time_s"] > 0.95 * s.simulation.duration  # held against the wall
    for name in ("capsule_a", "capsule_b"):
        assert m["robots"][name]["position_rms_m"] <= 0.5e-3, name  # paper 0.35 / 0.48 mm
        _assert_contact_metrics(m, name, s.simulation.duration)


@pytest.mark.slow
def test_tracking_closes_the_loop_over_the_whole_square(tmp_path):
    m, df = _run("case3_dual_arm_tracking", tmp_path)
    r = m["robots"]["capsule"]
    assert m["status"] == "ok" and r["trajectory_completed"]
    tr = r["tracking"]
    assert tr["position_rms_m"] < TRACKING_RMS and tr["orientation_rms_deg"] < 0.5
    assert r["position_rms_m"] <= 1.42e-3  # the loop closed through the estimate still tracks
    s = load_scenario("case3_dual_arm_tracking")
    _assert_inside_lumen(s, df, "capsule")
    _assert_contact_metrics(m, "capsule", s.simulation.duration)


def test_capsule_dropped_in_the_stomach_rests_on_its_wall(tmp_path):
    # Resting on the greater curvature, the wall force (normal and friction parts are orthogonal)
    # balances weight minus buoyancy, and the capsule lies at the lumen's lowest point.
    m, df = _run("stomach_capsule_drop", tmp_path, ["simulation.duration=0.6"])
    s = load_scenario("stomach_capsule_drop")
    cap = s.robots[0]
    g = float(np.linalg.norm(s.simulation.gravity))
    rest = df["time_s"] > 0.45
    F = np.hypot(df.loc[rest, "capsule.contact_normal_N"], df.loc[rest, "capsule.contact_friction_N"])
    assert np.allclose(F, cap.mass * g - cap.buoyancy, rtol=0.01), (F.min(), F.max(), cap.mass * g - cap.buoyancy)
    assert np.abs(df.loc[rest, ["capsule.vx_mps", "capsule.vy_mps", "capsule.vz_mps"]].values).max() < 1e-4
    r = m["robots"]["capsule"]
    assert m["status"] == "ok" and r["collision_count"] >= 1 and 0 < r["max_penetration_m"] < 2e-3
    _, _, (V, F_) = _posed_lumen(s)
    z_floor = V[:, 2].min()  # lowest point of the lumen (the greater curvature)
    assert df.loc[rest, "capsule.z_m"].values[-1] == pytest.approx(z_floor + 0.5 * cap.diameter, abs=0.5e-3)
    _assert_inside_lumen(s, df, "capsule", step=1)


def test_current_saturation_is_an_event(tmp_path):
    # A rotating field of 50 mT needs ~56 A in the 8.9 G/A Helmholtz pair: limit 10 A.
    m, _ = _run("validation2_capsule_hm_coils", tmp_path,
                ["simulation.duration=0.3", "controller.field_magnitude=0.05", "actuators[0].ideal_pairs=true"])
    sat = [e for e in m["events"] if e["kind"] == "saturation"]
    assert sat and "limits" in sat[0]["detail"]


def test_unreachable_magnet_pose_is_an_event(tmp_path):
    # A capsule 0.6 m below the arm's base (and below the stomach) cannot be reached by its magnet.
    m, _ = _run("case3_single_arm", tmp_path, ["simulation.duration=0.1",
                                                "robots[0].initial_pose.position=[-0.015, 0, -0.6]",
                                                "simulation.workspace_radius=2.0"])
    kinds = {e["kind"] for e in m["events"]}
    assert "allocation" in kinds, m["events"]


def test_leaving_the_workspace_is_an_event(tmp_path):
    # The capsule starts 15 mm from the origin.
    m, _ = _run("case3_single_arm", tmp_path, ["simulation.duration=0.2", "simulation.workspace_radius=0.01"])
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

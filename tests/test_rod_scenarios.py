"""Bundled continuum-robot scenarios in their anatomies: paper validation I and use case I.

The bronchoscope runs in the bundled bronchial tree (rigid hydroelastic wall) and the validation
catheter in the vascular phantom (a rigid plate, point contact with wall tiles), both
``environment.model: rigid``.  Independently of the
contact code, every logged tip position is checked against the anatomy's lumen, rebuilt here
from the generator's exact centerline (``anatomy.branches``: polylines with radii): the
bronchi are tubes of the branch radius, the phantom's channels are w x h rectangles around an
in-plane centerline.  The default tests check exact replay and the lumen on shortened runs; the
full runs (slow) check the design comparison, the targets and that nothing diverges.
"""
import filecmp
import json

import numpy as np
import pandas as pd
import pytest

from magdrake.models.anatomy.anatomy_files import load_bundled_anatomy
from magdrake.runner import run_scenario
from magdrake.scenario_io import load_scenario

DESIGNS = ("case1_bronchoscopy_basic", "case1_bronchoscopy_design1", "case1_bronchoscopy_design2")


# ---------------------------------------------------------------------------------------------
# The lumen, from the anatomy's centerline (not from magdrake.systems.lumen_contact)
# ---------------------------------------------------------------------------------------------
def _closest_on_polyline(P, A, B):
    """Closest points of the segments A[j]->B[j] to each point P[i]: (dist (n, m), t (n, m), C (n, m, 3))."""
    AB = B - A
    L2 = np.maximum(np.einsum("ij,ij->i", AB, AB), 1e-30)
    t = np.clip(np.einsum("nmk,mk->nm", P[:, None, :] - A[None], AB) / L2[None], 0.0, 1.0)
    C = A[None] + t[..., None] * AB[None]
    return np.linalg.norm(P[:, None, :] - C, axis=-1), t, C


def tube_distances(anatomy, P):
    """Signed distance (m) of each point P (n, 3; anatomy frame) to every branch tube (n, n_branches):
    |p - c(p)| - r(p), c the closest centerline point, r the radius there (linear between stations)."""
    out = []
    for b in anatomy.branches:
        d, t, _ = _closest_on_polyline(P, b.points[:-1], b.points[1:])
        r = b.radii[:-1][None] + t * (b.radii[1:] - b.radii[:-1])[None]
        out.append((d - r).min(axis=1))
    return np.stack(out, axis=1)


def tube_excess(anatomy, P):
    """Distance (m) of each point beyond the union of the branch tubes (min of :func:`tube_distances`);
    negative = inside."""
    return tube_distances(anatomy, P).min(axis=1)


def fillet_allowance(anatomy, P):
    """How far (m) the generator's lumen may reach beyond the tube union at each point.

    The lumen's distance field is the tubes' distances folded with the polynomial smooth minimum
    min(a, b) - h^2 k / 4, h = max(k - |a - b|, 0) / k (Quilez; k = ``blend``), so each fold lowers
    it by at most k / 4, and only where another tube's distance is within k of the nearest one's:
    the allowance is k / 4 times the number of such other tubes (0 away from junctions)."""
    k = float(anatomy.params.get("blend", 0.0))
    d = tube_distances(anatomy, P)
    d.sort(axis=1)
    return 0.25 * k * (d[:, 1:] - d[:, :1] < k).sum(axis=1)


def channel_excess(anatomy, P):
    """Distance (m) of each point P (n, 3; anatomy frame) beyond the nearest rectangular channel of
    the planar phantom (centerline in the z = 0 plane, width w across it in-plane, depth h in z):
    max(d_xy - w/2, |z| - h/2), minimised over branches (the exact box distance's sign and, inside
    or along a face, its value).  Negative = inside."""
    w, h = anatomy.params["channel_width"], anatomy.params["channel_depth"]
    Pxy = P * np.array([1.0, 1.0, 0.0])
    best = np.full(len(P), np.inf)
    for b in anatomy.branches:
        assert np.allclose(b.points[:, 2], 0.0)
        d, _, _ = _closest_on_polyline(Pxy, b.points[:-1], b.points[1:])
        best = np.minimum(best, np.maximum(d.min(axis=1) - 0.5 * w, np.abs(P[:, 2]) - 0.5 * h))
    return best


def _tip_cap_centres(out, robot, rod_radius):
    """Logged tip positions (the apex of the rod's hemispherical end cap, on the rod's axis) moved
    back by a rod radius along the logged tip heading: the centres of the tip caps."""
    df = pd.read_csv(out / "timeseries.csv")
    P = df[[f"{robot}.tip_{c}_m" for c in "xyz"]].to_numpy()
    h = df[[f"{robot}.tip_heading_{c}" for c in "xyz"]].to_numpy()
    return df, P - rod_radius * h / np.linalg.norm(h, axis=1, keepdims=True)


def _geometry_anatomy(s):
    """The bundled anatomy whose lumen the scenario's robot is in, and its pose X_WA: the targets'
    anatomy (``rod_control.anatomy`` at ``anatomy_position``), else ``environment.anatomy``."""
    from magdrake.plant.capsule import pose_to_transform
    from magdrake.scenario import Pose

    rc = s.rod_control
    if rc.anatomy:
        return rc.anatomy, pose_to_transform(Pose(position=list(rc.anatomy_position), rpy_deg=list(rc.anatomy_rpy_deg)))
    return s.environment.anatomy, pose_to_transform(s.environment.pose)


def _to_anatomy_frame(X_WA, P):
    X_AW = X_WA.inverse()
    return (X_AW.rotation().matrix() @ P.T).T + X_AW.translation()


def test_tube_excess_against_closed_form():
    a = load_bundled_anatomy("bronchial_tree")
    tr = a.branches[0]  # the trachea: straight from (0, 0, 0) to (0, 0, -0.11), r = 9 mm
    assert tr.name == "trachea" and np.allclose(tr.radii, 0.009)
    P = np.array([[0.0, 0.0, -0.05], [0.005, 0.0, -0.05], [0.0, 0.010, -0.03], [0.006, 0.008, -0.02]])
    np.testing.assert_allclose(tube_excess(a, P), [-0.009, -0.004, 0.001, 0.001], atol=1e-12)
    # beyond the open trachea entry (z > 0): the distance to the end disc's rim region grows
    assert tube_excess(a, np.array([[0.0, 0.0, 0.02]]))[0] == pytest.approx(0.02 - 0.009)


def test_channel_excess_against_closed_form():
    a = load_bundled_anatomy("vascular_phantom")  # trunk along +x from the inlet, 4 x 4 mm
    P = np.array([[0.010, 0.0, 0.0], [0.010, 0.0019, -0.0019], [0.010, 0.0021, 0.0], [0.010, 0.0, 0.0025],
                  [0.010, 0.0012, 0.0015]])
    np.testing.assert_allclose(channel_excess(a, P), [-0.002, -0.0001, 0.0001, 0.0005, -0.0005], atol=1e-12)


def _run(name, out, overrides=()):
    s = load_scenario(name, list(overrides))
    m = run_scenario(s, out)
    assert json.loads((out / "metrics.json").read_text())["status"] == m["status"]
    return s, m


def _wall_tile_ridge(s, anatomy):
    """Height (m) of the ridges of point-contact wall tiles on the inside of a bend, (s/2)^2 / (2 R_in)
    (docs/contact.md, ``wall_boxes``; tile spacing s = 4 mm, R_in the inner wall radius of the
    tightest bend: the phantom's bend radius less half the channel width); 0 for other methods."""
    if s.environment.contact_method != "wall_boxes":
        return 0.0
    r_in = anatomy.params["bend_radius"] - 0.5 * anatomy.params["channel_width"]
    return (0.5 * 0.004) ** 2 / (2.0 * r_in)


def _check_in_lumen(s, out, robot, *, rod_radius, tol=2e-4):
    """At every logged time the rod's tip cap (a sphere of the rod radius) is inside the lumen: its
    centre at least ``rod_radius`` - ``tol`` from the nearest wall, and never beyond it.  ``tol``:
    the contact compliance (measured penetrations of a hydroelastic contact are <= 0.1 mm) plus,
    for wall tiles, their ridge height (:func:`_wall_tile_ridge`); at junctions of the bronchi the
    fillet allowance (:func:`fillet_allowance`; the phantom's channels have none)."""
    name, X_WA = _geometry_anatomy(s)
    a = load_bundled_anatomy(name)
    df, P = _tip_cap_centres(out, robot, rod_radius)
    PA = _to_anatomy_frame(X_WA, P)
    square = name == "vascular_phantom"
    e = channel_excess(a, PA) if square else tube_excess(a, PA)
    fillet = 0.0 if square else fillet_allowance(a, PA)
    assert np.all(e < fillet), f"{robot}'s tip cap centre leaves the lumen (by {1e3 * np.max(e - fillet):.2f} mm)"
    tol = tol + _wall_tile_ridge(s, a)
    allowed = -rod_radius + tol + fillet
    i = int(np.argmax(e - allowed))
    assert np.all(e <= allowed), (f"{robot} tip leaves the lumen at t = {df.time_s[i]:.3f} s, "
                                  f"{1e3 * e[i]:.2f} mm beyond the nearest {'channel' if square else 'tube'} "
                                  f"(allowed {1e3 * np.broadcast_to(allowed, e.shape)[i]:.2f} mm), at {PA[i]}")
    return e


def test_lumen_check_rejects_a_tip_through_the_wall(tmp_path):
    # a tip sliding down the trachea axis, then out sideways through the wall (r = 9 mm)
    s = load_scenario("case1_bronchoscopy_basic")
    z = np.linspace(-0.02, -0.08, 50)
    x = np.r_[np.zeros(40), np.linspace(0.0, 0.012, 10)]
    cols = {"time_s": np.arange(50) * 0.03, "bronchoscope.tip_x_m": x, "bronchoscope.tip_y_m": 0 * x,
            "bronchoscope.tip_z_m": z, "bronchoscope.tip_heading_x": 0 * x, "bronchoscope.tip_heading_y": 0 * x,
            "bronchoscope.tip_heading_z": -np.ones(50)}
    pd.DataFrame(cols).iloc[:45].to_csv(tmp_path / "timeseries.csv", index=False)  # up to x = 5.3 mm
    _check_in_lumen(s, tmp_path, "bronchoscope", rod_radius=1.0e-3)
    pd.DataFrame(cols).iloc[:48].to_csv(tmp_path / "timeseries.csv", index=False)  # x = 9.3 mm: beyond the wall
    with pytest.raises(AssertionError, match="leaves the lumen"):
        _check_in_lumen(s, tmp_path, "bronchoscope", rod_radius=1.0e-3)


def test_bundled_replay_in_the_bronchi_gives_the_same_run_twice_inside_the_lumen(tmp_path):
    over = ["simulation.duration=2.5"]
    s, a = _run("case1_bronchoscopy_basic", tmp_path / "a", over)
    _, b = _run("case1_bronchoscopy_basic", tmp_path / "b", over)
    assert a["status"] == b["status"] == "ok"
    assert filecmp.cmp(tmp_path / "a" / "timeseries.csv", tmp_path / "b" / "timeseries.csv", shallow=False)
    assert filecmp.cmp(tmp_path / "a" / "commands.csv", tmp_path / "b" / "commands.csv", shallow=False)
    assert s.environment.anatomy == "bronchial_tree" and s.environment.model == "rigid"
    r = a["robots"]["bronchoscope"]
    # the scope is in contact with the airway wall (the tip passes the carina at about 2 s)
    assert r["collision_count"] >= 1 and r["max_contact_force_N"] > 0
    _check_in_lumen(s, tmp_path / "a", "bronchoscope", rod_radius=1.0e-3)


def test_operator_run_in_the_phantom_is_reproduced_by_replaying_its_record(tmp_path):
    over = ["simulation.duration=3.0"]
    s, op = _run("validation1_phantom", tmp_path / "op", over + ["rod_control.input=operator"])
    rec = tmp_path / "op" / "commands.csv"
    _, rp = _run("validation1_phantom", tmp_path / "rp", over + [f"rod_control.replay_file={rec}"])
    assert op["status"] == rp["status"] == "ok"
    assert filecmp.cmp(tmp_path / "op" / "timeseries.csv", tmp_path / "rp" / "timeseries.csv", shallow=False)
    _check_in_lumen(s, tmp_path / "op", "catheter", rod_radius=0.75e-3)


@pytest.mark.slow
def test_bronchoscopy_designs_in_the_bronchi(tmp_path):
    r = {}
    for name in DESIGNS:
        s, m = _run(name, tmp_path / name)
        assert m["status"] == "ok", m["message"]
        r[name] = m["robots"]["bronchoscope"]
        _check_in_lumen(s, tmp_path / name, "bronchoscope", rod_radius=1.0e-3)
        # bounded wall forces: the scope is pushed at 23 mm/s, not jammed
        assert 0.0 < r[name]["max_contact_force_N"] < 0.5
    basic, d1, d2 = (r[n] for n in DESIGNS)
    # Stronger field (design 1), then stronger tip magnet (design 2): at least as many targets.
    assert basic["n_targets_reached"] <= d1["n_targets_reached"] <= d2["n_targets_reached"]
    for e in r.values():
        assert set(e["targets"]) == {"target_1", "target_2", "target_3", "target_4"}
        # the airway walls bend the scope far beyond the free-space torque bound (< 22 deg)
        assert e["max_bending_deg"] > 30.0


@pytest.mark.slow
def test_validation1_in_the_phantom_stays_in_the_channels_and_reaches_an_outlet(tmp_path):
    s, m = _run("validation1_phantom", tmp_path / "v1")
    assert m["status"] == "ok", m["message"]
    c = m["robots"]["catheter"]
    df = pd.read_csv(tmp_path / "v1" / "timeseries.csv")
    B = df["catheter.tip_field_T"].values
    assert np.median(B) == pytest.approx(2.9e-3, rel=0.1)  # the 29 G field, held by the arm
    assert c["allocation_mode"] == "field_force"
    assert c["n_targets_reached"] >= 1
    # pushed through four 8 mm bends: the walls carry the bending, about E I / (R l) = 0.4 N per bend
    assert 0.1 < c["mean_contact_force_N"] < 2.0
    _check_in_lumen(s, tmp_path / "v1", "catheter", rod_radius=0.75e-3)
    assert not [e for e in m["events"] if e["kind"] in ("workspace",)]


def test_a_rod_that_blows_up_is_reported_as_diverged_with_time_and_cause(tmp_path):
    # 1e25 A m^2 is refused by the loader's plausibility check; set through the Python API, it
    # makes the rod blow up, and the runner must report that as a divergence.
    s = load_scenario("validation1_phantom", ["simulation.duration=1.0"])
    s.robots[0].tip_magnet_moment = 1.0e25
    s.simulation.workspace_radius = 1e300  # else it may end as "left_workspace" first
    m = run_scenario(s, tmp_path / "run")
    assert m["status"] == "diverged", m["message"]
    assert " at t = " in m["message"] and m["sim_time_s"] < 1.0
    assert json.loads((tmp_path / "run" / "metrics.json").read_text())["status"] == "diverged"

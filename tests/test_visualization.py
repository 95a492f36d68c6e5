"""Meshcat visualisation: geometry helpers, the overlay wiring, replay.html, a real headless Chromium,
and the Meshcat server listening on loopback only.

Independent references: circle/torus geometry and the textbook Helmholtz (separation R) and Maxwell
(separation sqrt(3) R) spacings; the MagneticWrench output evaluated in the same context (the arrow
must point along it); the recorded replay decoded from its own HTML (base64 msgpack commands); pixel
statistics of a Chromium screenshot compared with an empty Meshcat page rendered the same way; the
process's listening TCP sockets as the kernel lists them (psutil, and /proc/net/tcp{,6}).
"""
from __future__ import annotations

import base64
import ipaddress
import os
import re
import time
from pathlib import Path

import numpy as np
import pytest
from pydrake.geometry import Box
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.systems.framework import DiagramBuilder

from magdrake.models.coil_pairs import HelmholtzPair, MaxwellPair
from magdrake.models.electromagnet import Electromagnet
from magdrake.scenario_io import load_scenario
from magdrake.systems import visualization as viz
from magdrake.systems.visualization import (
    FieldGrid,
    VisualizationOptions,
    arrow_length,
    coil_loops,
    find_chromium,
    grid_points,
    is_loopback_host,
    meshcat_drawn,
    open_meshcat,
    sample_trajectory,
    torus_mesh,
)


@pytest.fixture(scope="module")
def meshcat():
    return open_meshcat()  # loopback only


# ---------------------------------------------------------------------------------------------
# Pure helpers
# ---------------------------------------------------------------------------------------------
def test_torus_mesh_lies_on_the_torus():
    c, n, R, a = np.array([0.1, -0.2, 0.3]), np.array([1.0, 2.0, 2.0]) / 3.0, 0.25, 0.01
    V, F = torus_mesh(c, n, R, a, n_major=36, n_minor=8)
    assert V.shape == (3, 36 * 8) and F.shape == (3, 2 * 36 * 8) and F.dtype == np.int32
    assert F.min() == 0 and F.max() == V.shape[1] - 1
    d = V.T - c
    axial = d @ n
    radial = np.linalg.norm(d - np.outer(axial, n), axis=1)
    # Distance to the core circle (radius R in the plane normal to n) is the tube radius.
    np.testing.assert_allclose(np.hypot(radial - R, axial), a, rtol=1e-12)
    # An axial half-length stretches the section along n only.
    V2, _ = torus_mesh(c, n, R, a, axial_half_length=0.04, n_minor=8)  # phi = 90 deg is sampled
    d2 = V2.T - c
    ax2 = d2 @ n
    rad2 = np.linalg.norm(d2 - np.outer(ax2, n), axis=1)
    np.testing.assert_allclose(((rad2 - R) / a) ** 2 + (ax2 / 0.04) ** 2, 1.0, rtol=1e-12)  # elliptic section
    assert ax2.max() == pytest.approx(0.04, rel=1e-12) and ax2.min() == pytest.approx(-0.04, rel=1e-12)


def test_torus_mesh_rejects_bad_arguments():
    with pytest.raises(ValueError, match="axis"):
        torus_mesh([0, 0, 0], [0, 0, 0], 0.1, 0.01)
    with pytest.raises(ValueError, match="radius"):
        torus_mesh([0, 0, 0], [0, 0, 1], -0.1, 0.01)


def test_coil_loops_at_helmholtz_and_maxwell_spacings():
    from magdrake.builders.field_sources import CoilSetSource

    c = np.array([0.0, 0.0, 0.05])
    R = 0.2
    h = HelmholtzPair(c, [0, 0, 1], radius=R, turns=10)
    m = MaxwellPair(c, [1, 0, 0], radius=R, turns=10)
    e = Electromagnet(center=np.array([0.3, 0.0, 0.0]), axis=np.array([-1.0, 0.0, 0.0]), radius=0.03,
                      turns=100, length=0.05)
    ideal = HelmholtzPair.from_field_constant(c, [0, 1, 0], 1e-3, None)
    src = CoilSetSource("c", [h, m, e, ideal], [1, 1, 1, 1], ["h", "m", "e", "ideal"])
    loops = {lp["name"]: lp for lp in coil_loops(src)}
    assert set(loops) == {"h_0", "h_1", "m_0", "m_1", "e"}  # the ideal pair has no geometry
    # Helmholtz: loops R apart; Maxwell: sqrt(3) R apart (textbook spacings).
    np.testing.assert_allclose(loops["h_0"]["center"] - loops["h_1"]["center"], [0, 0, R], atol=1e-15)
    np.testing.assert_allclose(loops["m_0"]["center"] - loops["m_1"]["center"], [np.sqrt(3) * R, 0, 0], atol=1e-15)
    np.testing.assert_allclose(0.5 * (loops["m_0"]["center"] + loops["m_1"]["center"]), c, atol=1e-15)
    assert loops["e"]["radius"] == 0.03 and loops["e"]["length"] == 0.05
    np.testing.assert_allclose(loops["e"]["axis"], [-1, 0, 0])


def test_arrow_length_is_linear_then_clipped():
    L = arrow_length([0.0, 0.01, 0.1, 10.0, np.nan, np.inf], scale=2.0, max_length=0.1)
    np.testing.assert_allclose(L, [0.0, 0.02, 0.1, 0.1, 0.0, 0.1])


def test_grid_points_fill_the_box():
    P = grid_points([0.0, 1.0, 2.0], [0.2, 0.4, 0.0], [3, 5, 1])
    assert P.shape == (15, 3)
    np.testing.assert_allclose(P.min(axis=0), [-0.1, 0.8, 2.0])
    np.testing.assert_allclose(P.max(axis=0), [0.1, 1.2, 2.0])
    assert len(np.unique(P[:, 1])) == 5


def test_field_grid_validation():
    with pytest.raises(ValueError, match="counts"):
        FieldGrid(counts=(0, 2, 2))
    with pytest.raises(ValueError, match="period"):
        FieldGrid(period=0.0)
    with pytest.raises(ValueError, match="camera"):
        VisualizationOptions(camera="top")
    with pytest.raises(ValueError, match="publish_period"):
        VisualizationOptions(publish_period=0.0)


def test_sample_trajectory_stays_on_the_square():
    from magdrake.models import trajectory as tr

    side = 0.1
    model = tr.square(np.zeros(3), side, heading_mode="segment").trajectory(0.01, 1.0, 1)
    P = sample_trajectory(model)
    assert len(P) > 100
    # Every sample is on the perimeter of the square |x|, |y| <= side / 2 (Chebyshev radius side / 2).
    np.testing.assert_allclose(np.max(np.abs(P[:, :2]), axis=1), side / 2, atol=1e-9)
    assert np.ptp(P[:, 0]) == pytest.approx(side) and np.ptp(P[:, 1]) == pytest.approx(side)


# ---------------------------------------------------------------------------------------------
# Diagram wiring
# ---------------------------------------------------------------------------------------------
def test_anatomy_made_translucent_with_minimal_arguments(meshcat):
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(MultibodyPlantConfig(time_step=1e-3), builder)
    gid = plant.RegisterVisualGeometry(plant.world_body(), RigidTransform(), Box(0.1, 0.1, 0.01), "tissue",
                                       np.array([0.8, 0.5, 0.5, 1.0]))
    plant.Finalize()
    v = viz.add_visualization(builder, plant, scene_graph, meshcat, options=VisualizationOptions(anatomy_alpha=0.2))
    rgba = scene_graph.model_inspector().GetIllustrationProperties(gid).GetProperty("phong", "diffuse")
    assert rgba.a() == pytest.approx(0.2) and rgba.r() == pytest.approx(0.8)
    assert not v.recording and v.overlay is not None
    builder.Build()
    with pytest.raises(ValueError, match="replay"):
        v.save_replay(Path("unused.html"))


def test_camera_pose_closed_form():
    from magdrake.systems.visualization.scene import CAMERA_DIRECTION, MESHCAT_FOV_DEG

    position, target = viz.camera_pose([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]])
    np.testing.assert_allclose(target, [0.05, 0.0, 0.0])
    d = position - target
    # r = 0.05 m: a point 0.8 r from the target, in the plane through it normal to the view, is at
    # the edge of Meshcat's 75 deg field of view.
    assert np.linalg.norm(d) == pytest.approx(0.8 * 0.05 / np.tan(np.radians(MESHCAT_FOV_DEG / 2)))
    np.testing.assert_allclose(d / np.linalg.norm(d), CAMERA_DIRECTION)
    far, _ = viz.camera_pose([[0.0, 0.0, 0.0]], min_radius=0.2)  # one point: the minimum radius
    assert np.linalg.norm(far) == pytest.approx(4 * np.linalg.norm(d))


def test_camera_frames_the_small_demo_capsule(meshcat, monkeypatch):
    """issue 19: the demo's 25 mm capsule was hard to find in its 1 m coils; the camera now frames
    the robot: target at the capsule, which spans about a fifth of the view's height."""
    from magdrake.builders import build_simulation
    from magdrake.systems.visualization import scene

    calls = []
    original = scene.camera_pose
    monkeypatch.setattr(scene, "camera_pose", lambda *a, **k: calls.append(original(*a, **k)) or calls[-1])
    s = load_scenario("demo_capsule_helmholtz", ["simulation.duration=0.1"])
    build_simulation(s, None, meshcat=meshcat)
    position, target = calls[-1]
    np.testing.assert_allclose(target, s.robots[0].initial_pose.position, atol=1e-12)
    view_height = 2 * np.linalg.norm(position - target) * np.tan(np.radians(75.0 / 2))  # at the target
    assert 0.15 < s.robots[0].length / view_height < 0.3
    # The coils (0.17 to 0.56 m radius) are no longer what is framed.
    assert view_height < 0.2


class _RecordingMeshcat:
    """Wraps a Meshcat and keeps the last transform / property set on every path."""

    def __init__(self, meshcat):
        self._m = meshcat
        self.transforms, self.properties = {}, {}

    def SetTransform(self, path, X, time_in_recording=None):
        self.transforms[path] = X
        self._m.SetTransform(path, X, time_in_recording)

    def SetProperty(self, path, prop, value, time_in_recording=None):
        self.properties[(path, prop)] = value
        self._m.SetProperty(path, prop, value, time_in_recording)

    def __getattr__(self, name):
        return getattr(self._m, name)


def test_force_and_torque_arrows_follow_the_wrench(tmp_path, meshcat):
    from pydrake.systems.analysis import Simulator

    from magdrake.builders import build_simulation, set_initial_conditions

    s = load_scenario("case3_dual_arm", ["simulation.duration=0.3"])
    sim = build_simulation(s, tmp_path, meshcat=meshcat)
    overlay = sim.handles["viz"].overlay
    rec = overlay._meshcat = _RecordingMeshcat(meshcat)  # the arrows are created at initialisation
    simulator = Simulator(sim.diagram)
    set_initial_conditions(sim, simulator.get_mutable_context())
    simulator.Initialize()
    simulator.AdvanceTo(0.26)  # last periodic publish 0.2333 s; read-outs due from 0.25 s (period 0.25 s)
    ctx = overlay.GetMyContextFromRoot(simulator.get_context())
    overlay.ForcedPublish(ctx)
    wctx = sim.wrench.GetMyContextFromRoot(simulator.get_context())
    f = sim.wrench.GetOutputPort("magnet_force").Eval(wctx)[:3]
    tau = sim.wrench.GetOutputPort("magnet_torque").Eval(wctx)[:3]
    p = sim.plant.EvalBodyPoseInWorld(sim.plant.GetMyContextFromRoot(simulator.get_context()),
                                      sim.robots["capsule"].body).translation()
    for kind, v, scale in (("force", f, overlay.force_scale), ("torque", tau, overlay.torque_scale)):
        X = rec.transforms[f"/magdrake/{kind}/capsule"]
        np.testing.assert_allclose(X.translation(), p, atol=1e-12)
        np.testing.assert_allclose(X.rotation().matrix()[:, 2], v / np.linalg.norm(v), atol=1e-9)
        shaft = rec.properties[(f"/magdrake/{kind}/capsule/shaft", "scale")][2]
        head = rec.transforms[f"/magdrake/{kind}/capsule/head"].translation()[2]
        assert head == pytest.approx(min(np.linalg.norm(v) * scale, overlay.max_length), rel=1e-9)
        assert 0 < shaft < head and (shaft > 1e-6 or head < 4 * overlay._arrow_radius)
    # The desired marker is where the trajectory says, the path and a trail exist.
    pd = sim.trajectories["capsule"].evaluate(simulator.get_context().get_time())[0]
    np.testing.assert_allclose(rec.transforms["/magdrake/desired/capsule/point"].translation(), pd)
    assert meshcat.HasPath("/magdrake/path/capsule") and meshcat.HasPath("/magdrake/trail/capsule/00000")
    assert meshcat.GetSliderValue("capsule |f| [mN]") == pytest.approx(1e3 * np.linalg.norm(f), abs=2e-3)


def test_coils_and_field_grid_drawn(tmp_path, meshcat, monkeypatch):
    """validation II: 3 Helmholtz + 3 Maxwell pairs = 12 loops; a field grid fed by the coil currents."""
    from pydrake.systems.analysis import Simulator

    from magdrake.builders import build_simulation, set_initial_conditions

    grid = FieldGrid(center=(0, 0, 0), size=(0.04, 0.04, 0.0), counts=(2, 2, 1), period=0.05)
    original = viz.add_visualization
    monkeypatch.setattr(viz, "add_visualization",
                        lambda *a, **k: original(*a, **{**k, "options": VisualizationOptions(field_grid=grid)}))
    s = load_scenario("validation2_capsule_hm_coils", ["simulation.duration=0.1"])
    sim = build_simulation(s, tmp_path, meshcat=meshcat)
    simulator = Simulator(sim.diagram)
    set_initial_conditions(sim, simulator.get_mutable_context())
    simulator.Initialize()
    simulator.AdvanceTo(0.06)
    name = s.actuators[0].name
    for axis in "xyz":
        for kind in "hm":
            for k in (0, 1):
                assert meshcat.HasPath(f"/magdrake/coils/{name}/{kind}{axis}_{k}")
    fg = sim.handles["viz"].field_grid
    B = fg.field(fg.GetMyContextFromRoot(simulator.get_context()))
    # Independent: the same coil model evaluated directly with the logged command currents.
    src = sim.wrench.sources[0].source
    u = sim.wrench.get_command_input_port(name).Eval(sim.wrench.GetMyContextFromRoot(simulator.get_context()))
    np.testing.assert_allclose(B, src.evaluate(fg.points, u)[0], rtol=1e-12, atol=1e-15)
    assert np.linalg.norm(B) > 0
    assert meshcat.HasPath("/magdrake/field/0003/shaft/body")


# ---------------------------------------------------------------------------------------------
# Replay
# ---------------------------------------------------------------------------------------------
def _commands(html: str) -> list[bytes]:
    """The Meshcat commands embedded in a StaticHtml page (base64 msgpack blobs)."""
    return [base64.b64decode(b) for b in re.findall(r'base64,([A-Za-z0-9+/=]+)"', html)]


@pytest.fixture(scope="module")
def replay_run(tmp_path_factory):
    from magdrake.cli import main

    out = tmp_path_factory.mktemp("replay") / "run"
    rc = main(["run", "case3_dual_arm", "--duration", "1.5", "--replay", "--quiet", "--out", str(out)])
    assert rc == 0
    return out


def test_replay_html_is_self_contained_and_animated(replay_run):
    path = replay_run / "replay.html"
    assert path.is_file()
    size = path.stat().st_size
    assert size < 10e6
    html = path.read_text()
    assert not re.search(r'<(script|link|img)[^>]+(src|href)="https?://', html)  # nothing fetched online
    cmds = _commands(html)
    anim = [c for c in cmds if b"set_animation" in c[:40]]
    assert len(anim) == 1
    a = anim[0]
    for path_ in (b"/drake/illustration/capsule", b"/magdrake/force/capsule", b"/magdrake/desired/capsule/point",
                  b"/magdrake/trail/capsule/00000"):
        assert path_ in a, path_
    # The trail chunks exist as line objects in the scene.
    assert any(b"set_object" in c[:40] and b"/magdrake/trail/capsule/00000" in c for c in cmds)


def test_cli_realtime_paces_the_run(tmp_path):
    import json

    from magdrake.cli import main

    rc = main(["run", "demo_capsule_helmholtz", "--duration", "0.5", "--realtime", "1", "--quiet",
               "--out", str(tmp_path)])
    assert rc == 0
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["simulate_wall_time_s"] >= 0.45  # real time: 0.5 s simulated takes >= 0.5 s of wall clock
    assert m["realtime_factor"] <= 1.05
    assert not (tmp_path / "replay.html").exists()


# ---------------------------------------------------------------------------------------------
# A real headless browser
# ---------------------------------------------------------------------------------------------
def _load_rgb(png: Path) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(png).convert("RGB"), float) / 255.0


def _scene_stats(img: np.ndarray) -> dict:
    """Pixel statistics of the central region (where the scene is framed)."""
    h, w, _ = img.shape
    c = img[h // 6: 5 * h // 6, w // 6: 5 * w // 6]
    sat = c.max(axis=2) - c.min(axis=2)
    return {"std": float(c.mean(axis=2).std()), "saturated": float(np.mean(sat > 0.25))}


# A browser run waits for a condition, never for a fixed time: this limit only stops a browser that
# hangs, so it is generous (a loaded 2-core machine may take minutes to start Chromium, parse the
# 3 MB page and draw it with software WebGL).
BROWSER_TIMEOUT = 600.0
needs_chromium = pytest.mark.skipif(find_chromium() is None,
                                    reason="Chromium not installed (/usr/bin/chromium absent): apt-get install -y chromium")
# What the case III replay must show before its screenshot is taken: the capsule, both arms, the
# desired path and the force arrow (geometry loaded in the viewer's scene tree), and the animation.
REPLAY_PATHS = ("/drake/illustration/capsule", "/drake/illustration/arm_left", "/drake/illustration/arm_right",
                "/magdrake/path/capsule", "/magdrake/force/capsule")


@pytest.fixture(scope="module")
def empty_page(tmp_path_factory):
    """An empty Meshcat page (background, grid and axes only) as StaticHtml writes it."""
    path = tmp_path_factory.mktemp("empty") / "empty.html"
    path.write_text(open_meshcat().StaticHtml())
    return path


@needs_chromium
def test_replay_renders_in_headless_chromium(replay_run, empty_page, tmp_path):
    t0 = time.monotonic()
    png = viz.screenshot_html((replay_run / "replay.html").resolve().as_uri(), tmp_path / "replay.png",
                              wait_for=meshcat_drawn(REPLAY_PATHS, animation=True), timeout=BROWSER_TIMEOUT)
    t1 = time.monotonic()
    # Control: the empty Meshcat page rendered the same way.
    png0 = viz.screenshot_html(empty_page.as_uri(), tmp_path / "empty.png", wait_for=meshcat_drawn(),
                               timeout=BROWSER_TIMEOUT)
    print(f"screenshot: {png} ({t1 - t0:.1f} s), empty page ({time.monotonic() - t1:.1f} s)")
    img, img0 = _load_rgb(png), _load_rgb(png0)
    assert img.shape == (800, 1280, 3) and img0.shape == img.shape
    s, s0 = _scene_stats(img), _scene_stats(img0)
    # The robots, arms and magnets are coloured; the empty page is grey apart from thin axis lines.
    assert s["saturated"] > 0.02 > 5 * s0["saturated"], (s, s0)
    assert np.mean(np.abs(img - img0).max(axis=2) > 0.1) > 0.03


@needs_chromium
def test_screenshot_html_names_the_condition_not_met(empty_page, tmp_path):
    # The page loads under the generous overall limit; the condition, which cannot hold, is given 2 s.
    with pytest.raises(RuntimeError, match=r"wait_for condition was not met.*last answer: no geometry in the "
                                           r"Meshcat scene tree at /magdrake/not_there"):
        viz.screenshot_html(empty_page.as_uri(), tmp_path / "never.png", wait_for=meshcat_drawn(["/magdrake/not_there"]),
                            timeout=BROWSER_TIMEOUT, wait_timeout=2.0)
    assert not (tmp_path / "never.png").exists()


# ---------------------------------------------------------------------------------------------
# Meshcat listens on loopback
# ---------------------------------------------------------------------------------------------
def _proc_listening(port: int) -> set[str]:
    """Addresses this process listens on at TCP ``port``, from /proc/net/tcp{,6} and its socket inodes."""
    inodes = set()
    for fd in os.listdir("/proc/self/fd"):
        try:
            link = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            continue
        if link.startswith("socket:["):
            inodes.add(link[8:-1])
    out = set()
    for table, size in (("/proc/net/tcp", 4), ("/proc/net/tcp6", 16)):
        if not os.path.exists(table):
            continue
        for line in open(table).read().splitlines()[1:]:
            f = line.split()
            addr, hexport = f[1].split(":")
            if f[3] != "0A" or int(hexport, 16) != port or f[9] not in inodes:  # 0A: LISTEN
                continue
            raw = bytes.fromhex(addr)  # 32-bit words in host (little-endian) order
            raw = b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4))
            out.add(str(ipaddress.ip_address(raw)))
    return out


def _listening(port: int) -> set[str]:
    """Addresses this process listens on at TCP ``port`` (psutil; /proc must agree where it exists)."""
    import psutil

    found = {c.laddr.ip for c in psutil.Process().net_connections(kind="tcp")
             if c.status == psutil.CONN_LISTEN and c.laddr.port == port}
    if os.path.exists("/proc/net/tcp"):
        assert _proc_listening(port) == found
    return found


def test_is_loopback_host():
    for h in ("127.0.0.1", "127.1.2.3", "::1", "[::1]", "localhost", "LOCALHOST"):
        assert is_loopback_host(h), h
    for h in ("0.0.0.0", "*", "", "::", "192.168.1.10", "example.org", "10.0.0.1"):
        assert not is_loopback_host(h), h


def test_open_meshcat_listens_on_loopback_only(capsys):
    m = open_meshcat()
    addrs = _listening(m.port())
    assert addrs and all(ipaddress.ip_address(a).is_loopback for a in addrs), addrs
    assert "127.0.0.1" in m.web_url()
    assert "warning" not in capsys.readouterr().err
    # Inverse check: on every interface the same test sees it (and a warning is printed).
    wide = open_meshcat("0.0.0.0", port=0)
    try:
        addrs = _listening(wide.port())
        assert addrs == {"0.0.0.0"}
        assert not all(ipaddress.ip_address(a).is_loopback for a in addrs)
        err = capsys.readouterr().err
        assert "warning" in err and "reachable from the network" in err and str(wide.port()) in err
    finally:
        del wide  # closes the server

"""The deformed FEM tissue in Meshcat and in replay.html (issue 18, visualisation).

Independent references: the colour map's closed form; the recorded replay decoded from its own
HTML (base64 msgpack commands); two headless Chromium screenshots of the same replay, paused at
t = 0 (the reference mesh: the tissue starts undeformed) and at its end, compared pixel by pixel
around the capsule's image (its world position projected by the page's own camera).
"""
from __future__ import annotations

import base64
import json
import re

import numpy as np
import pytest

from magdrake.systems.visualization import find_chromium, meshcat_at_time, screenshot_sequence
from magdrake.systems.visualization.tissue_view import TISSUE_FULL_RGB, TISSUE_RGB, displacement_colors


def test_displacement_colours_are_linear_then_clipped():
    u = np.array([[0, 0, 0], [3e-5, 4e-5, 0], [0, 0, 1e-4], [0, 0, -25e-6]])  # |u| = 0, 50, 100, 25 um
    c = displacement_colors(u, 5e-5)
    assert np.allclose(c[0], TISSUE_RGB) and np.allclose(c[1], TISSUE_FULL_RGB) and np.allclose(c[2], TISSUE_FULL_RGB)
    assert np.allclose(c[3], 0.5 * (TISSUE_RGB + TISSUE_FULL_RGB))


@pytest.fixture(scope="module")
def deformable_replay(tmp_path_factory):
    from magdrake.cli import main

    out = tmp_path_factory.mktemp("fem_replay") / "run"
    # 0.4 s: the wall takes its load within 0.1 s (the report's tissue figure of a longer run)
    assert main(["run", "case3_dual_arm_deformable", "--duration", "0.4", "--replay", "--quiet",
                 "--out", str(out)]) == 0
    return out


def _commands(html: str) -> list[bytes]:
    return [base64.b64decode(b) for b in re.findall(r'base64,([A-Za-z0-9+/=]+)"', html)]


def test_replay_holds_tissue_snapshots_revealed_in_turn(deformable_replay):
    html = (deformable_replay / "replay.html").read_text()
    cmds = _commands(html)
    snaps = sorted({m.group() for c in cmds if b"set_object" in c[:40]
                    for m in re.finditer(rb"/magdrake/tissue/\d{5}", c)})
    # one snapshot every 0.1 s (VisualizationOptions.tissue_period) from t = 0, and the last state at
    # the end of the run (0.4 s: the runner's forced publish, or the periodic one at that time)
    assert len(snaps) == 5, snaps
    anim = [c for c in cmds if b"set_animation" in c[:40]]
    assert len(anim) == 1 and all(s in anim[0] for s in snaps)
    # Drake's own (static in a replay) drawing of the tissue is replaced, not doubled
    assert not any(b"tissue_fem" in c for c in cmds if b"set_object" in c[:40])


def _rgb(png):
    from PIL import Image

    return np.asarray(Image.open(png).convert("RGB"), float) / 255.0


# The capsule's centre projected by the viewer's camera, in CSS pixels of the canvas.
_CAPSULE_PX = """(() => {
  let n = viewer.scene_tree;
  for (const k of ["drake", "illustration", "capsule"]) n = n.children[k];
  let m = null;
  n.object.traverse((o) => { if (!m && o.isMesh) m = o; });
  const v = m.position.clone();
  m.getWorldPosition(v);
  v.project(viewer.camera);
  const c = viewer.renderer.domElement;
  return [(v.x + 1) / 2 * c.clientWidth, (1 - v.y) / 2 * c.clientHeight];
})()"""


@pytest.mark.skipif(find_chromium() is None, reason="Chromium not installed (/usr/bin/chromium absent)")
def test_replay_shows_the_wall_deformed_where_the_capsule_presses(deformable_replay, tmp_path):
    """Acceptance (issue 18): the deformed wall in the replay differs from the undeformed frame
    where the capsule presses.  The displacement colour map turns the wall blue where it moved
    (full blue at 50 um; metrics.json gives the run's largest displacement)."""
    url = (deformable_replay / "replay.html").resolve().as_uri()
    paths = ["/drake/illustration/capsule", "/magdrake/tissue"]
    (p0, p1), xy = screenshot_sequence(url, [(meshcat_at_time(0.0, paths), tmp_path / "undeformed.png"),
                                             (meshcat_at_time(1e9, paths), tmp_path / "deformed.png")],
                                       evaluate=_CAPSULE_PX, timeout=600.0)
    u_max = json.loads((deformable_replay / "metrics.json").read_text())["tissue"]["max_displacement_m"]
    assert u_max > 5e-5, u_max  # the colour saturates somewhere
    a, b = _rgb(p0), _rgb(p1)
    assert a.shape == b.shape == (800, 1280, 3)
    # how much bluer each pixel became (blue minus red; tissue pink -> blue)
    blue = (b[..., 2] - b[..., 0]) - (a[..., 2] - a[..., 0])
    x, y = float(xy[0]), float(xy[1])
    assert 0 <= x < 1280 and 0 <= y < 800, xy
    yy, xx = np.mgrid[0:800, 0:1280]
    r = np.hypot(xx - x, yy - y)
    near, far = r < 120, r > 360
    changed = blue > 0.2
    print(f"capsule at ({x:.0f}, {y:.0f}) px; bluer pixels: {changed[near].mean():.3f} within 120 px, "
          f"{changed[far].mean():.4f} beyond 360 px")
    assert changed[near].mean() > 0.3
    assert changed[far].mean() < 0.1 * changed[near].mean()


def test_report_gets_the_tissue_displacement_plot(deformable_replay):
    """The run's report has the tissue figure, drawn from the tissue monitor's logged columns
    (the plotted curves are the CSV's, in um)."""
    import pandas as pd

    from magdrake.analysis.plots import plot_tissue

    assert (deformable_replay / "plots" / "tissue.png").is_file()
    assert "FEM tissue (environment.model: deformable)" in (deformable_replay / "report.html").read_text()
    df = pd.read_csv(deformable_replay / "timeseries.csv")
    fig = plot_tissue(deformable_replay)
    ax_u, ax_e = fig.axes[:2]
    assert "um" in ax_u.get_ylabel() or "µm" in ax_u.get_ylabel(), ax_u.get_ylabel()
    assert np.allclose(ax_u.lines[0].get_ydata(), 1e6 * df["tissue.max_displacement_m"])
    assert np.allclose(ax_u.lines[1].get_ydata(), 1e6 * df["tissue.indentation_m"])
    assert np.allclose(ax_e.lines[0].get_ydata(), df["tissue.max_strain"])
    assert df["tissue.max_displacement_m"].max() > 0


class _MeshRecorder:
    """Wraps a Meshcat: records SetTriangleColorMesh calls, forwards everything."""

    def __init__(self, meshcat):
        self._m, self.meshes = meshcat, {}

    def SetTriangleColorMesh(self, path, V, F, C, *a, **k):
        self.meshes[path] = (np.array(V), np.array(F), np.array(C))
        return self._m.SetTriangleColorMesh(path, V, F, C, *a, **k)

    def __getattr__(self, name):
        return getattr(self._m, name)


def test_live_view_draws_the_tissue_where_the_plant_has_it(tmp_path):
    """Live (no recording): one mesh at /magdrake/tissue/live, its vertices the plant's deformable
    positions (DeformableModel.GetPositions) of the tissue's surface, coloured by displacement;
    Drake's own drawing of the tissue is not there (its illustration role removed)."""
    from pydrake.systems.analysis import Simulator

    from magdrake.builders import build_simulation, set_initial_conditions
    from magdrake.models.fem_mesh import surface_faces
    from magdrake.plant.deformable_tissue import tissue_positions
    from magdrake.scenario_io import load_scenario
    from magdrake.systems.visualization import open_meshcat

    meshcat = open_meshcat()
    sim = build_simulation(load_scenario("capsule_rest_deformable", ["simulation.duration=0.2"]), tmp_path,
                           meshcat=meshcat)
    view = sim.handles["viz"].tissue
    assert view is not None and not view.recording
    rec = view._meshcat = _MeshRecorder(meshcat)
    simulator = Simulator(sim.diagram)
    set_initial_conditions(sim, simulator.get_mutable_context())
    simulator.Initialize()
    simulator.AdvanceTo(0.2)
    view.ForcedPublish(view.GetMyContextFromRoot(simulator.get_context()))
    assert list(rec.meshes) == ["/magdrake/tissue/live"] and meshcat.HasPath("/magdrake/tissue/live")
    tissue = sim.handles["environment"].tissue
    q = tissue_positions(sim.plant, sim.plant.GetMyContextFromRoot(simulator.get_context()), tissue)
    used = np.unique(surface_faces(tissue.tets))
    V, F, C = rec.meshes["/magdrake/tissue/live"]
    np.testing.assert_allclose(V.T, q[used], atol=1e-12)
    np.testing.assert_allclose(C.T, displacement_colors(q[used] - tissue.vertices[used], 5e-5), atol=1e-12)
    assert F.max() == len(used) - 1 and np.abs(q - tissue.vertices).max() > 1e-6   # it has deformed
    assert not meshcat.HasPath("/drake/illustration/DefaultModelInstance/tissue_fem")

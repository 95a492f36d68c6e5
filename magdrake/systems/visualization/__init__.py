"""Meshcat visualisation of a magdrake diagram: live view, live read-outs and a self-contained replay.

:func:`add_visualization` adds to a ``DiagramBuilder`` (before ``Build``), on Drake's built-in
``pydrake.geometry.Meshcat`` server:

* the plant's illustration geometry (``MeshcatVisualizer``; the proximity geometry too, hidden,
  when asked) and Drake's ``ContactVisualizer`` (contact force arrows); the anatomy (visual
  geometry of the world body) is made translucent;
* the coils drawn to their real size (a torus per winding loop: both loops of every
  Helmholtz/Maxwell pair, every electromagnet with its axial length), fixed permanent magnets and
  sensors;
* the desired path of every robot (sampled trajectory), a marker at the desired pose p*(t) with
  the desired heading, and the travelled trail (grown at ``trail_period``);
* the magnetic force f_k (eq. 12) and torque tau_k (eq. 14) on every robot magnet as arrows,
  length L = L_ref * min(|v| / v_ref, clip) (linear, clipped), ``MagdrakeOverlay``;
* optionally the field B on a grid of points in a box (paper Fig. 3), arrows scaled and clipped to
  the grid spacing, ``FieldGridArrows`` (off by default);
* read-outs of key signals as Meshcat sliders (sim time, position and heading error per robot,
  |B|, |f|, |tau| per magnet, warning count), updated at ``readout_period``.

With ``replay`` the Meshcat recording is started at build time (``StartRecording`` at
``replay_fps``); :meth:`MeshcatVisualization.save_replay` stops it, publishes it and writes
``meshcat.StaticHtml()`` (one self-contained HTML file: three.js, the scene and the animation).
Everything animated goes through ``SetTransform``/``SetProperty`` with ``time_in_recording``, so
the arrows, markers and the trail (line chunks revealed at the time they were completed) replay.

Paths in the Meshcat tree: ``/drake/illustration`` (plant), ``/drake/contact_forces``,
``/magdrake/{coils,magnets,sensors,path,desired,trail,force,torque,field,tissue}``.

:func:`open_meshcat` starts the Meshcat server on loopback (Drake's default is every interface).
:func:`screenshot_html` renders a page (a replay) in headless Chromium driven by Playwright and
captures it once a JavaScript condition holds (:func:`meshcat_drawn`: the scene is loaded and drawn).

Modules: :mod:`.options` (what is drawn), :mod:`.shapes` (geometry, arrows), :mod:`.overlay`
(the animated LeafSystems), :mod:`.scene` (:func:`add_visualization`, the camera, the replay),
:mod:`.live_feed` (rows for the live plot page), :mod:`.tissue_view` (a FEM tissue with its
displacement colour map, snapshots in the replay), :mod:`.server` (Meshcat on loopback) and
:mod:`.browser` (headless Chromium; :func:`screenshot_sequence` for several states of one page).
"""
from .browser import (CHROMIUM_ARGS, find_chromium, meshcat_at_time, meshcat_drawn, screenshot_html,
                      screenshot_sequence)
from .live_feed import LivePlotFeed, add_live_feed, live_plot_charts
from .options import ROOT, FieldGrid, VisualizationOptions
from .overlay import FieldGridArrows, MagdrakeOverlay, TrackedPoint
from .scene import (LIVE_PLOTS_LINK, MeshcatVisualization, VisualizationPorts, add_visualization, camera_pose,
                    link_live_plots)
from .server import is_loopback_host, open_meshcat
from .shapes import MeshcatArrow, arrow_length, coil_loops, grid_points, sample_trajectory, torus_mesh

__all__ = [
    "FieldGrid",
    "VisualizationOptions",
    "VisualizationPorts",
    "MeshcatVisualization",
    "MagdrakeOverlay",
    "FieldGridArrows",
    "MeshcatArrow",
    "TrackedPoint",
    "add_visualization",
    "arrow_length",
    "coil_loops",
    "torus_mesh",
    "grid_points",
    "sample_trajectory",
    "is_loopback_host",
    "open_meshcat",
    "find_chromium",
    "meshcat_drawn",
    "meshcat_at_time",
    "screenshot_html",
    "screenshot_sequence",
    "CHROMIUM_ARGS",
    "ROOT",
    "LivePlotFeed",
    "live_plot_charts",
    "add_live_feed",
    "link_live_plots",
    "camera_pose",
    "LIVE_PLOTS_LINK",
]

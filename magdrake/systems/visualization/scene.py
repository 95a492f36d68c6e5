"""The Meshcat view of a diagram: :func:`add_visualization` (the static scene, the camera, Drake's
visualisers and the overlay systems) and :class:`MeshcatVisualization` (what it added, the replay)."""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np
from pydrake.geometry import (Box, IllustrationProperties, MeshcatVisualizer, MeshcatVisualizerParams, Rgba, Role,
                              RoleAssign, Sphere)
from pydrake.math import RigidTransform, RotationMatrix

from .options import COIL_RGBA, CONTACT_RGBA, PATH_RGBA, ROOT, SENSOR_RGBA, FieldGrid, VisualizationOptions
from .live_feed import add_live_feed
from .overlay import FieldGridArrows, MagdrakeOverlay, TrackedPoint
from .shapes import MeshcatArrow, coil_loops, sample_trajectory, torus_mesh
from .tissue_view import TissueView

def _make_anatomy_translucent(plant, scene_graph, alpha: float) -> int:
    """Set the diffuse alpha of the world body's visual geometry (the anatomy) to <= alpha; returns the count."""
    inspector = scene_graph.model_inspector()
    count = 0
    for gid in plant.GetVisualGeometriesForBody(plant.world_body()):
        props = inspector.GetIllustrationProperties(gid)
        if props is None:
            continue
        rgba = props.GetProperty("phong", "diffuse") if props.HasProperty("phong", "diffuse") else Rgba(0.9, 0.6, 0.6, 1.0)
        if rgba.a() <= alpha:
            continue
        new = IllustrationProperties(props)
        new.UpdateProperty("phong", "diffuse", Rgba(rgba.r(), rgba.g(), rgba.b(), alpha))
        scene_graph.AssignRole(plant.get_source_id(), gid, new, RoleAssign.kReplace)
        count += 1
    return count


def _draw_sources(meshcat, bindings) -> list:
    """Coils (tori at their real size) and fixed permanent magnets; returns points that bound them."""
    from ...models.field_sources import DipoleSource

    extent = []
    for sb in bindings or ():
        src = sb.source
        for loop in coil_loops(src):
            R, l = loop["radius"], loop["length"]
            tube = float(np.clip(0.04 * R, 0.002, 0.01))
            V, F = torus_mesh(loop["center"], loop["axis"], R, tube, 0.5 * l if l > 0 else None)
            meshcat.SetTriangleMesh(f"{ROOT}/coils/{src.name}/{loop['name']}", V, F, COIL_RGBA)
            extent += [loop["center"] - R, loop["center"] + R]
        if isinstance(src, DipoleSource) and sb.body_index is None:
            m, p = src.world_moment_and_position()
            path = f"{ROOT}/magnets/{src.name}"
            meshcat.SetObject(f"{path}/body", Sphere(0.01), Rgba(0.8, 0.2, 0.2, 1.0))
            meshcat.SetTransform(f"{path}/body", RigidTransform(p))
            arrow = MeshcatArrow(meshcat, f"{path}/moment", 0.002, Rgba(0.8, 0.2, 0.2, 1.0))
            arrow.update(p, m, 0.04, 0.0)
            extent.append(p)
    return extent


def _draw_sensors(meshcat, sensors) -> list:
    if sensors is None:
        return []
    arr = getattr(sensors, "sensors", sensors)  # a MagneticSensorArray system or a SensorArray
    P = np.atleast_2d(np.asarray(getattr(arr, "positions", arr), float))
    Rs = getattr(arr, "orientations", None)
    for i, p in enumerate(P):
        R = RotationMatrix() if Rs is None else RotationMatrix(np.asarray(Rs[i]).T)  # world -> sensor, inverted
        meshcat.SetObject(f"{ROOT}/sensors/{i:03d}", Box(0.004, 0.004, 0.0015), SENSOR_RGBA)
        meshcat.SetTransform(f"{ROOT}/sensors/{i:03d}", RigidTransform(R, p))
    return list(P)


def _continuum_points(scenario) -> list:
    """Entry points of continuum robots and the points one robot length beyond them (entry x axis)."""
    from ...plant.capsule import pose_to_transform

    pts = []
    for r in getattr(scenario, "robots", ()) or ():
        entry = getattr(r, "entry_pose", None)
        if entry is None:
            continue
        X = pose_to_transform(entry)
        pts += [X.translation(), X.translation() + float(getattr(r, "length", 0.0)) * X.rotation().matrix()[:, 0]]
    return pts


#: Direction from the target to the camera (from the front right, above): x to the right, z up.
CAMERA_DIRECTION = np.array([0.55, -0.85, 0.55]) / np.linalg.norm([0.55, -0.85, 0.55])
#: Meshcat's default vertical field of view (deg).
MESHCAT_FOV_DEG = 75.0


def camera_pose(focus, frame=None, min_radius: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """``(camera position, target)`` (m, world) framing the points ``frame`` (default ``focus``)
    around the centroid of ``focus``: the sphere of radius r = max(farthest point, ``min_radius``,
    1 mm) about the target spans 1.6 r of the view's height (Meshcat's 75 deg field of view)."""
    focus = np.atleast_2d(np.asarray(focus, float))
    pts = focus if frame is None else np.atleast_2d(np.asarray(frame, float))
    target = focus.mean(axis=0)
    r = max(float(np.max(np.linalg.norm(pts - target, axis=1))), float(min_radius), 1e-3)
    dist = 0.8 * r / math.tan(math.radians(MESHCAT_FOV_DEG) / 2)
    return target + dist * CAMERA_DIRECTION, target


def _set_camera(meshcat, focus: np.ndarray, frame: np.ndarray, min_radius: float):
    position, target = camera_pose(focus, frame, min_radius)
    meshcat.SetCameraPose(position, target)


# ---------------------------------------------------------------------------------------------
# Entry point
# ---------------------------------------------------------------------------------------------
@dataclass
class MeshcatVisualization:
    """What :func:`add_visualization` added; :meth:`save_replay` writes the replay."""

    meshcat: object
    options: VisualizationOptions
    overlay: Optional[MagdrakeOverlay] = None
    field_grid: Optional[FieldGridArrows] = None
    illustration: object = None
    proximity: object = None
    contact: object = None
    recording: bool = False
    readouts: list = field(default_factory=list)
    live_feed: object = None
    tissue: object = None

    def save_replay(self, path) -> Path:
        """Stop the recording and write ``meshcat.StaticHtml()`` (self-contained HTML) to ``path``."""
        if not self.recording:
            raise ValueError("save_replay: the visualisation was built without replay=True (nothing recorded)")
        if self.overlay is not None:
            self.overlay.finish()
        self.meshcat.StopRecording()
        self.meshcat.PublishRecording()
        self.recording = False
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(self.meshcat.StaticHtml(), encoding="utf-8")
        return path


def _readout_specs(magnets, trajectories, robot_bodies, events, duration, f_ref, tau_ref, estimates=()) -> list:
    specs = [("sim time [s]", 0.0, max(float(duration), 1e-3), 1e-3)]
    if events is not None:
        specs.append(("warnings", 0.0, 1000.0, 1.0))
    for name in trajectories:
        if name in robot_bodies:
            specs += [(f"{name} err [mm]", 0.0, 100.0, 1e-3), (f"{name} head [deg]", 0.0, 180.0, 1e-2)]
    specs += [(f"{name} est err [mm]", 0.0, 100.0, 1e-3) for name in estimates if name in robot_bodies]
    for k in magnets:
        specs += [(f"{k.name} |B| [mT]", 0.0, 200.0, 1e-3), (f"{k.name} |f| [mN]", 0.0, 1e3 * 20 * f_ref, 1e-3),
                  (f"{k.name} |tau| [uNm]", 0.0, 1e6 * 20 * tau_ref, 1e-2)]
    return specs[:16]


@dataclass
class VisualizationPorts:
    """Where the view reads its signals: output ports in the diagram being built.

    ``body_poses`` (the plant's), ``query_object`` (the scene graph's), ``contact_results`` (the
    plant's), ``magnet`` (``magnet_force``/``magnet_torque``/``magnet_field`` -> port, 3 per
    magnet) and ``commands`` (current-driven source name -> its applied currents, A).  A station
    exports all of them (``builders.station``); :meth:`of_plant` finds them in a flat diagram."""

    body_poses: object
    query_object: object
    contact_results: object
    magnet: dict = field(default_factory=dict)
    commands: dict = field(default_factory=dict)

    @classmethod
    def of_plant(cls, plant, scene_graph, wrench=None) -> "VisualizationPorts":
        magnet = ({g: wrench.GetOutputPort(g) for g in ("magnet_force", "magnet_torque", "magnet_field")}
                  if wrench is not None else {})
        return cls(plant.get_body_poses_output_port(), scene_graph.get_query_output_port(),
                   plant.get_contact_results_output_port(), magnet)


def add_visualization(builder, plant, scene_graph, meshcat, *, scenario=None, wrench=None, bindings=None,
                      trajectories=None, robots=None, out_dir=None, events=None, sensors=None, estimates=None,
                      options: VisualizationOptions | None = None,
                      ports: VisualizationPorts | None = None, live_plots=None,
                      logger=None, tissue=None) -> MeshcatVisualization:
    """Add the Meshcat view of a magdrake diagram to ``builder`` (after all other connections).

    ``plant`` and ``scene_graph`` may sit inside a sub-diagram (a station): ``ports`` then says
    where their outputs are exported; without it they are read from the plant, the scene graph
    and the wrench in ``builder`` itself.  ``magnets`` and ``bindings`` are read from ``wrench``
    (the system object; its ports are not used when ``ports`` is given).

    ``wrench``: the ``MagneticWrench`` system (force/torque/field arrows and read-outs);
    ``bindings``: its ``SourceBinding`` list (coils drawn, field grid); ``trajectories``: robot name
    -> trajectory model; ``robots``: robot name -> ``CapsuleHandle``; ``events``: the run's
    ``EventLog`` (warning count read-out); ``sensors``: a ``SensorArray`` / ``MagneticSensorArray``
    / (n, 3) positions; ``estimates``: robot name -> an estimator's ``poses`` output port (6: p,
    m_hat), drawn in cyan with an ``est err`` read-out. ``out_dir`` is accepted for symmetry with
    the builder (the replay path is chosen by the caller of :meth:`MeshcatVisualization.save_replay`).
    ``tissue``: ``(DeformableTissue, configuration output port)`` of a FEM tissue: drawn by a
    :class:`~.tissue_view.TissueView` (displacement colour map, snapshots in the replay) instead
    of Drake's visualiser (its illustration role is removed).
    ``live_plots``: a :class:`magdrake.live_plots.LivePlotServer` (anything with ``url``,
    ``start_run`` and ``push``) fed by a :class:`~.live_feed.LivePlotFeed` reading what ``logger``
    (the ``CsvLogger``, its inputs connected) reads; the page is linked from the Meshcat controls.
    """
    config = getattr(scenario, "visualization", None)
    if options is not None:
        opt = dataclasses.replace(options)
    else:
        opt = VisualizationOptions.from_config(config) if config is not None else VisualizationOptions()
    outputs = getattr(scenario, "outputs", None)
    if opt.replay is None:
        opt.replay = bool(getattr(outputs, "replay", False))
    if opt.field_grid is None:
        opt.field_grid = _field_grid_from_config(getattr(outputs, "field_grid", None))
    trajectories = dict(trajectories or {})
    robots = dict(robots or {})
    bindings = list(bindings if bindings is not None else (wrench.sources if wrench is not None else ()))
    magnets = list(wrench.magnets) if wrench is not None else []

    meshcat.Delete(ROOT)
    if opt.replay:
        meshcat.DeleteRecording()
        meshcat.StartRecording(opt.replay_fps, True)

    viz = MeshcatVisualization(meshcat, opt, recording=bool(opt.replay))
    _make_anatomy_translucent(plant, scene_graph, opt.anatomy_alpha)
    if tissue is not None:
        viz.tissue = _add_tissue_view(builder, plant, scene_graph, meshcat, tissue, opt)
    flat = ports is None
    if flat:
        ports = VisualizationPorts.of_plant(plant, scene_graph, wrench)
    if opt.illustration:
        viz.illustration = MeshcatVisualizer.AddToBuilder(builder, ports.query_object, meshcat, MeshcatVisualizerParams(
            publish_period=opt.publish_period, role=Role.kIllustration, prefix="illustration",
            default_color=opt.illustration_color, enable_alpha_slider=opt.alpha_sliders,
            delete_on_initialization_event=opt.delete_on_initialization_event))
    if opt.proximity:
        viz.proximity = MeshcatVisualizer.AddToBuilder(builder, ports.query_object, meshcat, MeshcatVisualizerParams(
            publish_period=opt.publish_period, role=Role.kProximity, prefix="proximity",
            visible_by_default=False, default_color=opt.proximity_color, enable_alpha_slider=opt.alpha_sliders,
            initial_alpha_slider_value=opt.proximity_alpha,
            delete_on_initialization_event=opt.delete_on_initialization_event))

    # Scales: L_ref = 3 capsule lengths; f_ref = the heaviest capsule's weight; tau_ref = |m| B_ref.
    g = np.asarray(getattr(getattr(scenario, "simulation", None), "gravity", [0, 0, -9.81]), float)
    caps = [h.config for h in robots.values() if hasattr(h, "config")]
    L_ref = max([3.0 * c.length for c in caps if hasattr(c, "length")] + [0.03])
    f_ref = max([c.mass * np.linalg.norm(g) for c in caps if hasattr(c, "mass")] + [1e-3])
    B_ref = float(getattr(getattr(scenario, "controller", None), "field_magnitude", 5e-3) or 5e-3)
    tau_ref = max([np.linalg.norm(m.moment_B) * B_ref for m in magnets] + [1e-7])
    force_scale = opt.force_scale or L_ref / f_ref
    torque_scale = opt.torque_scale or L_ref / tau_ref
    max_length = opt.arrow_clip * L_ref
    arrow_radius = max(0.02 * L_ref, 5e-4)
    marker = max(0.05 * L_ref, 1e-3)

    if opt.contact_forces:
        from pydrake.multibody.meshcat import ContactVisualizer, ContactVisualizerParams

        viz.contact = ContactVisualizer.AddToBuilder(builder, ports.contact_results, ports.query_object, meshcat,
                                                     ContactVisualizerParams(
            publish_period=opt.publish_period, prefix="contact_forces", color=CONTACT_RGBA,
            newtons_per_meter=1.0 / force_scale,
            newton_meters_per_meter=1.0 / torque_scale, force_threshold=1e-3 * f_ref,
            moment_threshold=1e-3 * tau_ref, radius=arrow_radius))

    # Static scene: coils, fixed magnets, sensors, desired paths.
    extent = _draw_sources(meshcat, bindings)
    extent += _draw_sensors(meshcat, sensors)
    focus = []
    for name, model in trajectories.items():
        pts = sample_trajectory(model)
        focus += list(pts)
        if len(pts) >= 2:
            meshcat.SetLine(f"{ROOT}/path/{name}", np.ascontiguousarray(pts.T), 2.0, PATH_RGBA)
    for h in robots.values():
        cfg = getattr(h, "config", None)
        if cfg is not None and hasattr(cfg, "initial_pose"):
            focus.append(np.asarray(cfg.initial_pose.position, float))
    focus += _continuum_points(scenario)
    if not focus:  # nothing robot-specific: frame the anatomy
        inspector = scene_graph.model_inspector()
        focus = [inspector.GetPoseInFrame(g).translation() for g in plant.GetVisualGeometriesForBody(plant.world_body())]
    scene = list(focus) + extent
    for a in getattr(scenario, "actuators", ()) or ():
        bp = getattr(a, "base_pose", None)
        if bp is not None:
            scene += [np.asarray(bp.position, float), np.asarray(bp.position, float) + [0, 0, 0.5]]
    if opt.camera is not None and (focus or scene):
        focus_arr = np.array(focus if focus else scene)
        # "robots": a sphere of >= 3 capsule lengths about the target (a lone capsule spans a fifth of the view)
        sizes = [float(c.length) for c in caps if hasattr(c, "length")]
        min_r = {"robots": max([3.0 * x for x in sizes] + [0.02]), "scene": 0.05}.get(opt.camera, 0.0)
        _set_camera(meshcat, focus_arr, np.array(scene if opt.camera == "scene" and scene else focus_arr), min_r)

    # Dynamic overlay: arrows, desired markers, trails, read-outs.
    robot_bodies = {n: (int(h.body.index()), np.asarray(h.moment_B, float)) for n, h in robots.items()}
    trails = [TrackedPoint(n, int(h.body.index())) for n, h in robots.items()]
    cap_bodies = {b for b, _ in robot_bodies.values()}
    trails += [TrackedPoint(m.name, int(m.body_index), np.asarray(m.p_BM, float)) for m in magnets
               if int(m.body_index) not in cap_bodies]
    duration = getattr(getattr(scenario, "simulation", None), "duration", 10.0)
    estimates = dict(estimates or {})
    specs = (_readout_specs(magnets, trajectories, robot_bodies, events, duration, f_ref, tau_ref, estimates)
             if opt.readouts else [])
    existing = set(meshcat.GetSliderNames())
    for label, lo, hi, step in specs:
        if label in existing:  # a previous diagram on the same Meshcat
            meshcat.DeleteSlider(label)
        meshcat.AddSlider(label, lo, hi, step, lo)
    viz.readouts = [s[0] for s in specs]
    overlay = builder.AddSystem(MagdrakeOverlay(
        meshcat, magnets, trails, trajectories, robot_bodies, opt, force_scale, torque_scale, max_length,
        arrow_radius, marker, events=events, readouts=specs, estimates=list(estimates)))
    builder.Connect(ports.body_poses, overlay.GetInputPort("body_poses"))
    for name, port in estimates.items():
        builder.Connect(port, overlay.GetInputPort(f"estimate_{name}"))
    if magnets:
        for g_name in ("magnet_force", "magnet_torque", "magnet_field"):
            builder.Connect(ports.magnet[g_name], overlay.GetInputPort(g_name))
    viz.overlay = overlay

    grid = opt.field_grid
    if grid is not None and bindings:
        fg = builder.AddSystem(FieldGridArrows(meshcat, bindings, grid, radius=0.5 * arrow_radius))
        builder.Connect(ports.body_poses, fg.GetInputPort("body_poses"))
        if flat:
            _connect_commands(builder, wrench, fg, bindings)
        else:
            for sb in bindings:
                if sb.source.n_inputs:
                    builder.Connect(ports.commands[sb.source.name], fg.get_command_input_port(sb.source.name))
        viz.field_grid = fg
    if live_plots is not None and logger is not None:
        sim_cfg = getattr(scenario, "simulation", None)
        period = max(1.0 / float(getattr(sim_cfg, "log_rate", 100.0)), float(duration) / 2000.0)
        viz.live_feed = add_live_feed(builder, live_plots, logger, period, getattr(scenario, "name", ""))
        link_live_plots(meshcat, live_plots.url)
    return viz


def _add_tissue_view(builder, plant, scene_graph, meshcat, tissue, opt):
    body, port = tissue
    if scene_graph.model_inspector().GetIllustrationProperties(body.geometry_id) is not None:
        scene_graph.RemoveRole(plant.get_source_id(), body.geometry_id, Role.kIllustration)
    view = builder.AddSystem(TissueView(meshcat, body, period=max(opt.tissue_period, opt.publish_period),
                                        color_scale=opt.tissue_color_scale, recording=bool(opt.replay)))
    builder.Connect(port, view.GetInputPort("configuration"))
    return view


#: The Meshcat control that links the live plot page (its name is the link's HTML: the controls
#: panel shows a control's name as HTML).
LIVE_PLOTS_LINK = '<a href="{url}" target="_blank" rel="noopener">Live plots (new tab)</a>'


def link_live_plots(meshcat, url: str) -> str:
    """Add a button to the Meshcat controls whose label is a link to ``url`` (the live plot
    page); an earlier link (another run on the same Meshcat) is replaced.  Returns its name."""
    for name in meshcat.GetButtonNames():
        if name.startswith('<a href="') and "Live plots" in name:
            meshcat.DeleteButton(name)
    name = LIVE_PLOTS_LINK.format(url=url)
    meshcat.AddButton(name)
    return name


def _field_grid_from_config(cfg) -> Optional[FieldGrid]:
    """A FieldGrid from a scenario-level config object (center, size, counts[, period], enabled), if any."""
    if cfg is None or isinstance(cfg, FieldGrid):
        return cfg
    if not getattr(cfg, "enabled", True):
        return None
    kw = {k: getattr(cfg, k) for k in ("center", "size", "counts", "period", "scale", "max_length")
          if getattr(cfg, k, None) is not None}
    return FieldGrid(**kw)


def _connect_commands(builder, wrench, fg: FieldGridArrows, bindings):
    """Feed the field grid the same commands as the wrench (found in the builder's connection map)."""
    cmap = builder.connection_map()
    for sb in bindings:
        if sb.source.n_inputs == 0:
            continue
        name = sb.source.name
        if wrench is None:
            raise ValueError(f"field_grid: source '{name}' is current-driven; pass wrench= to find its command")
        idx = wrench.get_command_input_port(name).get_index()
        src = next((v for (sys, i), v in cmap.items() if int(i) == int(idx) and
                    (sys is wrench or sys.get_name() == wrench.get_name())), None)
        if src is None:
            raise ValueError(f"field_grid: the command input of source '{name}' is not connected yet "
                             "(call add_visualization after the commands are wired)")
        out_sys, out_idx = src
        builder.Connect(out_sys.get_output_port(int(out_idx)), fg.get_command_input_port(name))


# ---------------------------------------------------------------------------------------------
# Meshcat server on loopback

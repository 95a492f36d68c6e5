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
``/magdrake/{coils,magnets,sensors,path,desired,trail,force,torque,field}``.

:func:`open_meshcat` starts the Meshcat server on loopback (Drake's default is every interface).
:func:`screenshot_html` renders a page (a replay) in headless Chromium driven by Playwright and
captures it once a JavaScript condition holds (:func:`meshcat_drawn`: the scene is loaded and drawn).
"""
from __future__ import annotations

import asyncio
import concurrent.futures
import dataclasses
import ipaddress
import json
import math
import shutil
import sys
import time
import urllib.parse
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Sequence

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    Box,
    Cylinder,
    IllustrationProperties,
    MeshcatCone,
    MeshcatVisualizer,
    MeshcatVisualizerParams,
    Rgba,
    Role,
    RoleAssign,
    Sphere,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import EventStatus, LeafSystem

__all__ = [
    "FieldGrid",
    "VisualizationOptions",
    "MeshcatVisualization",
    "MagdrakeOverlay",
    "FieldGridArrows",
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
    "screenshot_html",
]

ROOT = "/magdrake"
# Overlay colours are opaque: a translucent object behind the translucent anatomy would fail three.js's
# depth test (transparent materials write depth and are sorted by object origin) and vanish.
COIL_RGBA = Rgba(0.72, 0.45, 0.20, 1.0)
PATH_RGBA = Rgba(0.1, 0.7, 0.2, 1.0)
TRAIL_RGBA = Rgba(0.85, 0.1, 0.1, 1.0)
FORCE_RGBA = Rgba(0.9, 0.15, 0.1, 1.0)
TORQUE_RGBA = Rgba(0.15, 0.3, 0.95, 1.0)
DESIRED_RGBA = Rgba(0.1, 0.75, 0.2, 1.0)
FIELD_RGBA = Rgba(0.55, 0.2, 0.75, 1.0)
CONTACT_RGBA = Rgba(0.95, 0.75, 0.0, 1.0)
SENSOR_RGBA = Rgba(0.1, 0.5, 0.9, 1.0)
ESTIMATE_RGBA = Rgba(0.0, 0.8, 0.9, 1.0)


# ---------------------------------------------------------------------------------------------
# Options
# ---------------------------------------------------------------------------------------------
@dataclass
class FieldGrid:
    """Field arrows on a ``counts`` grid filling a box of ``size`` (m) centred at ``center`` (m, world).

    Arrow length = min(|B| * scale, max_length); ``scale`` in m/T (None: 0.8 * spacing / median
    |B| of the first evaluation), ``max_length`` in m (None: 0.9 * smallest grid spacing).
    ``period``: update period (s); the field changes only as fast as the actuators move.
    """

    center: Sequence[float] = (0.0, 0.0, 0.0)
    size: Sequence[float] = (0.2, 0.2, 0.1)
    counts: Sequence[int] = (5, 5, 3)
    period: float = 0.2
    scale: Optional[float] = None
    max_length: Optional[float] = None

    def __post_init__(self):
        self.center = np.asarray(self.center, float).reshape(3)
        self.size = np.asarray(self.size, float).reshape(3)
        self.counts = np.asarray(self.counts, int).reshape(3)
        if np.any(self.size < 0) or not np.all(np.isfinite(self.size)):
            raise ValueError(f"FieldGrid.size: expected three lengths >= 0 (m), got {self.size.tolist()}")
        if np.any(self.counts < 1) or int(np.prod(self.counts)) > 2000:
            raise ValueError(f"FieldGrid.counts: expected three counts >= 1 with a product <= 2000, "
                             f"got {self.counts.tolist()}")
        if not self.period > 0:
            raise ValueError(f"FieldGrid.period: expected > 0 (s), got {self.period}")


@dataclass
class VisualizationOptions:
    """What :func:`add_visualization` draws and records (SI units).

    publish_period: s between geometry/arrow updates (also the replay keyframe period).
    contact_forces / proximity: Drake's ContactVisualizer / hidden proximity geometry.
    anatomy_alpha: opacity given to the anatomy (world-body visual geometry) when it is more opaque.
    force_scale, torque_scale: arrow metres per N / per N*m (None: L_ref / f_ref and L_ref / tau_ref
      with L_ref = 3 capsule lengths, f_ref = the heaviest capsule's weight, tau_ref = |m| B_ref).
    arrow_clip: longest arrow as a multiple of L_ref.
    trail_period: s between trail points; trail_chunk: points per replayed trail segment.
    readouts / readout_period: slider read-outs and their update period (s); live only.
    field_grid: a :class:`FieldGrid` or None (off).
    replay: record for :meth:`MeshcatVisualization.save_replay` (None: scenario.outputs.replay).
    replay_fps: recording frame rate.  camera: "scene" (frame actuators and path), "workspace"
      (frame the path) or None (Meshcat's default view).
    illustration / illustration_color, proximity_color / proximity_alpha, alpha_sliders,
      delete_on_initialization_event: the ``MeshcatVisualizerParams`` of the geometry.
    :meth:`from_config` maps the scenario's ``visualization`` (Drake's ``VisualizationConfig``).
    """

    publish_period: float = 1.0 / 30.0
    contact_forces: bool = True
    proximity: bool = False
    anatomy_alpha: float = 0.3
    force_scale: Optional[float] = None
    torque_scale: Optional[float] = None
    arrow_clip: float = 3.0
    trail_period: float = 0.05
    trail_chunk: int = 10
    readouts: bool = True
    readout_period: float = 0.25
    field_grid: Optional[FieldGrid] = None
    replay: Optional[bool] = None
    replay_fps: float = 30.0
    camera: Optional[str] = "scene"
    illustration: bool = True
    illustration_color: Rgba = field(default_factory=lambda: Rgba(0.9, 0.9, 0.9, 1.0))
    proximity_color: Rgba = field(default_factory=lambda: Rgba(0.8, 0.5, 0.2, 0.4))
    proximity_alpha: float = 0.5
    alpha_sliders: bool = False
    delete_on_initialization_event: bool = True

    @classmethod
    def from_config(cls, config, **overrides) -> "VisualizationOptions":
        """Options from Drake's ``VisualizationConfig`` (the scenario's ``visualization``), mapped as
        Drake's ``ApplyVisualizationConfig`` maps it onto ``MeshcatVisualizerParams``: publish_period,
        publish_illustration / default_illustration_color, publish_proximity / default_proximity_color
        / initial_proximity_alpha, publish_contacts, enable_alpha_sliders,
        delete_on_initialization_event.  (``ApplyVisualizationConfig`` itself is not used: it also
        adds LCM publishers, and its contact arrows have Drake's 1 N per metre scale, too small for
        gram-scale robots.)  ``lcm_bus``, ``publish_inertia`` and ``enable_meshcat_creation`` are
        not used."""
        values = dict(publish_period=float(config.publish_period), illustration=bool(config.publish_illustration),
                      illustration_color=config.default_illustration_color,
                      proximity=bool(config.publish_proximity), proximity_color=config.default_proximity_color,
                      proximity_alpha=float(config.initial_proximity_alpha),
                      contact_forces=bool(config.publish_contacts), alpha_sliders=bool(config.enable_alpha_sliders),
                      delete_on_initialization_event=bool(config.delete_on_initialization_event))
        values.update(overrides)
        return cls(**values)

    def __post_init__(self):
        for name in ("publish_period", "trail_period", "readout_period", "replay_fps", "arrow_clip"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"VisualizationOptions.{name}: expected a positive number, got {v!r}")
        if not 0.0 <= self.anatomy_alpha <= 1.0:
            raise ValueError(f"VisualizationOptions.anatomy_alpha: expected 0..1, got {self.anatomy_alpha}")
        if int(self.trail_chunk) < 2:
            raise ValueError(f"VisualizationOptions.trail_chunk: expected >= 2 points, got {self.trail_chunk}")
        if self.camera not in (None, "scene", "workspace"):
            raise ValueError(f"VisualizationOptions.camera: expected 'scene', 'workspace' or None, got {self.camera!r}")
        for name in ("force_scale", "torque_scale"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v > 0):
                raise ValueError(f"VisualizationOptions.{name}: expected None or > 0, got {v!r}")


# ---------------------------------------------------------------------------------------------
# Pure helpers
# ---------------------------------------------------------------------------------------------
def arrow_length(magnitude, scale: float, max_length: float) -> np.ndarray:
    """Linear, clipped arrow length: L = min(|v| * scale, max_length) (m); non-finite -> 0."""
    m = np.asarray(magnitude, float)
    out = np.clip(m * scale, 0.0, max_length)
    return np.where(np.isfinite(out), out, 0.0)


def torus_mesh(center, axis, radius: float, tube_radius: float, axial_half_length: float | None = None,
               n_major: int = 48, n_minor: int = 10):
    """Triangle mesh of a torus around ``axis`` through ``center`` (a coil winding of mean ``radius``).

    Vertex (theta, phi) = c + (R + a cos phi) e_r(theta) + h sin phi n, with a = tube_radius
    (radial half-thickness) and h = axial_half_length (default a: a circular tube; a winding of
    axial length l has h = l / 2). Returns vertices (3, n_major * n_minor) and int32 faces (3, 2 n).
    """
    c = np.asarray(center, float).reshape(3)
    n = np.asarray(axis, float).reshape(3)
    if not np.linalg.norm(n) > 0:
        raise ValueError(f"torus_mesh axis: must be non-zero, got {n.tolist()}")
    if not (radius > 0 and tube_radius > 0):
        raise ValueError(f"torus_mesh: radius and tube_radius must be > 0 (m), got {radius}, {tube_radius}")
    n = n / np.linalg.norm(n)
    h = tube_radius if axial_half_length is None else max(float(axial_half_length), tube_radius)
    R = RotationMatrix.MakeFromOneVector(n, 2).matrix()
    u, v = R[:, 0], R[:, 1]
    th = np.linspace(0.0, 2 * np.pi, n_major, endpoint=False)
    ph = np.linspace(0.0, 2 * np.pi, n_minor, endpoint=False)
    T, P = np.meshgrid(th, ph, indexing="ij")
    er = np.cos(T)[..., None] * u + np.sin(T)[..., None] * v
    pts = c + (radius + tube_radius * np.cos(P))[..., None] * er + (h * np.sin(P))[..., None] * n
    i, j = np.meshgrid(np.arange(n_major), np.arange(n_minor), indexing="ij")
    a = i * n_minor + j
    b = ((i + 1) % n_major) * n_minor + j
    cc = ((i + 1) % n_major) * n_minor + (j + 1) % n_minor
    d = i * n_minor + (j + 1) % n_minor
    faces = np.concatenate([np.stack([a, b, cc], -1).reshape(-1, 3), np.stack([a, cc, d], -1).reshape(-1, 3)])
    return np.ascontiguousarray(pts.reshape(-1, 3).T), np.ascontiguousarray(faces.T.astype(np.int32))


def coil_loops(source) -> list:
    """Winding loops of a current source: a list of dicts (name, center, axis, radius, length) in m.

    Electromagnets give one loop (``length`` = axial winding length); a Helmholtz/Maxwell pair gives
    its two loops at center +- (separation / 2) axis. Ideal pairs (no radius) have no geometry and
    are skipped.
    """
    out = []
    names = list(getattr(source, "input_names", ()) or [])
    for j, coil in enumerate(getattr(source, "coils", ())):
        name = names[j] if j < len(names) else f"coil{j}"
        radius = getattr(coil, "radius", None)
        if radius is None:
            continue
        c = np.asarray(coil.center, float)
        n = np.asarray(coil.axis, float)
        n = n / np.linalg.norm(n)
        sep = getattr(coil, "separation", None)
        if sep is not None:  # a coil pair
            for k, s in enumerate((0.5, -0.5)):
                out.append(dict(name=f"{name}_{k}", center=c + s * sep * n, axis=n, radius=float(radius), length=0.0))
        else:
            out.append(dict(name=name, center=c, axis=n, radius=float(radius),
                            length=float(getattr(coil, "length", 0.0) or 0.0)))
    return out


def grid_points(center, size, counts) -> np.ndarray:
    """(N, 3) points of a regular grid of ``counts`` filling the box ``center +- size / 2`` (m)."""
    c = np.asarray(center, float).reshape(3)
    s = np.asarray(size, float).reshape(3)
    n = np.asarray(counts, int).reshape(3)
    axes = [c[i] + (np.linspace(-0.5, 0.5, n[i]) * s[i] if n[i] > 1 else np.zeros(1)) for i in range(3)]
    X, Y, Z = np.meshgrid(*axes, indexing="ij")
    return np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)


def sample_trajectory(model, max_points: int = 2000, spacing: float = 5e-4) -> np.ndarray:
    """Desired positions (N, 3) of a trajectory model (``evaluate(t) -> (p, v, heading)``).

    Sampled uniformly in time over [0, end_time] with N <= max_points and about ``spacing`` (m)
    between points at the path speed; a held pose gives one point.
    """
    end = float(getattr(model, "end_time", 0.0) or 0.0)
    if end <= 0:
        return np.asarray(model.evaluate(0.0)[0], float).reshape(1, 3)
    speed = float(getattr(model, "speed", 0.0) or 0.0)
    n = int(np.clip(end * speed / spacing if speed > 0 else max_points, 2, max_points))
    return np.array([np.asarray(model.evaluate(t)[0], float) for t in np.linspace(0.0, end, n)])


def _rotation_z_to(v) -> RotationMatrix:
    v = np.asarray(v, float)
    n = np.linalg.norm(v)
    if not (n > 1e-300 and np.isfinite(n)):
        return RotationMatrix()
    return RotationMatrix.MakeFromOneVector(v / n, 2)  # Drake rejects |v| < 1e-10: a tiny force is still a direction


# ---------------------------------------------------------------------------------------------
# Arrows (shaft + head) animated with time_in_recording
# ---------------------------------------------------------------------------------------------
_FLIP = RotationMatrix.MakeXRotation(np.pi)


class _Arrow:
    """An arrow at ``path``: base at p, along v, length L.

    Nodes (a node's transform and scale are kept apart: SetTransform resets the scale):
    path (pose, visible), path/shaft (scale z), path/shaft/body (fixed z offset, cylinder of length 1),
    path/head (tip offset), path/head/tip (scale, cone pointing -z from its apex).
    """

    def __init__(self, meshcat, path: str, radius: float, rgba: Rgba):
        self.meshcat, self.path, self.radius = meshcat, path, radius
        self.head_length = 4.0 * radius
        meshcat.SetObject(f"{path}/shaft/body", Cylinder(radius, 1.0), rgba)
        meshcat.SetTransform(f"{path}/shaft/body", RigidTransform([0.0, 0.0, 0.5]))
        meshcat.SetObject(f"{path}/head/tip", MeshcatCone(self.head_length, 2.0 * radius, 2.0 * radius), rgba)
        self._visible = None

    def update(self, p, direction, length: float, t: float):
        m = self.meshcat
        show = bool(length > 1e-9 and np.all(np.isfinite(p)))
        if show != self._visible:
            m.SetProperty(self.path, "visible", show, t)
            self._visible = show
        if not show:
            return
        head = min(1.0, length / self.head_length)  # short arrows: shrink the head with them
        shaft = length - head * self.head_length
        m.SetTransform(self.path, RigidTransform(_rotation_z_to(direction), np.asarray(p, float)), t)
        m.SetProperty(f"{self.path}/shaft", "scale", [1.0, 1.0, max(shaft, 1e-9)], t)
        m.SetTransform(f"{self.path}/head", RigidTransform(_FLIP, [0.0, 0.0, length]), t)
        m.SetProperty(f"{self.path}/head/tip", "scale", [head, head, head], t)


# ---------------------------------------------------------------------------------------------
# LeafSystems
# ---------------------------------------------------------------------------------------------
@dataclass
class _Tracked:
    name: str
    body_index: int
    p_BM: np.ndarray = field(default_factory=lambda: np.zeros(3))
    moment_B: Optional[np.ndarray] = None


class MagdrakeOverlay(LeafSystem):
    """Arrows of the magnetic force and torque on each robot magnet, desired-pose markers, trails, read-outs.

    Inputs: ``body_poses`` (plant body poses), ``magnet_force``, ``magnet_torque``, ``magnet_field``
    (3M each, world frame; the ``MagneticWrench`` outputs, absent when M = 0), and
    ``estimate_<robot>`` (6: [p (m), m_hat], an estimator's ``poses`` output) per tracked robot,
    drawn as a cyan marker and heading. Desired poses come
    from the trajectory models directly (``evaluate(t)``). No outputs; a periodic publish every
    ``options.publish_period``, an initialisation publish (t = 0 frame) and a forced publish.
    """

    def __init__(self, meshcat, magnets: Sequence, trails: Sequence[_Tracked], trajectories: dict,
                 robot_bodies: dict, options: VisualizationOptions, force_scale: float, torque_scale: float,
                 max_length: float, arrow_radius: float, marker_radius: float, events=None,
                 readouts: Sequence[tuple] = (), estimates: Sequence[str] = ()):
        super().__init__()
        self.set_name("meshcat_overlay")
        self._meshcat = meshcat
        self._magnets = [_Tracked(m.name, int(m.body_index), np.asarray(m.p_BM, float), np.asarray(m.moment_B, float))
                         for m in magnets]
        self._trails = list(trails)
        self._trajectories = dict(trajectories)
        self._robot_bodies = dict(robot_bodies)  # robot name -> (body index, moment_B)
        self._opt = options
        self.force_scale, self.torque_scale, self.max_length = force_scale, torque_scale, max_length
        self._arrow_radius, self._marker_radius = arrow_radius, marker_radius
        self._events = events
        self._readouts = list(readouts)
        M = len(self._magnets)
        self._poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self._estimates = {n: self.DeclareVectorInputPort(f"estimate_{n}", 6) for n in estimates}
        self._ports = {}
        if M:
            for g in ("magnet_force", "magnet_torque", "magnet_field"):
                self._ports[g] = self.DeclareVectorInputPort(g, 3 * M)
        self.DeclareInitializationPublishEvent(self._on_init)
        self.DeclarePeriodicPublishEvent(options.publish_period, 0.0, self._on_publish)
        self.DeclareForcedPublishEvent(self._on_publish)
        self.last_time = 0.0
        self._reset()

    # -- state kept outside the context (one simulation at a time, reset at initialisation) --
    def _reset(self):
        self._trail_pts = {tr.name: [] for tr in self._trails}
        self._trail_chunk = {tr.name: 0 for tr in self._trails}
        self._next_trail = 0.0
        self._next_readout = 0.0
        self._finished = False

    def _on_init(self, context):
        m = self._meshcat
        for sub in ("force", "torque", "desired", "trail", "estimate"):
            m.Delete(f"{ROOT}/{sub}")
        r = self._arrow_radius
        self._force = {k.name: _Arrow(m, f"{ROOT}/force/{k.name}", r, FORCE_RGBA) for k in self._magnets}
        self._torque = {k.name: _Arrow(m, f"{ROOT}/torque/{k.name}", r, TORQUE_RGBA) for k in self._magnets}
        self._heading = {}
        for name in self._trajectories:
            m.SetObject(f"{ROOT}/desired/{name}/point", Sphere(self._marker_radius), DESIRED_RGBA)
            self._heading[name] = _Arrow(m, f"{ROOT}/desired/{name}/heading", 0.5 * r, DESIRED_RGBA)
        self._est_heading = {}
        for name in self._estimates:
            m.SetObject(f"{ROOT}/estimate/{name}/point", Sphere(self._marker_radius), ESTIMATE_RGBA)
            self._est_heading[name] = _Arrow(m, f"{ROOT}/estimate/{name}/heading", 0.5 * r, ESTIMATE_RGBA)
        self._reset()
        return self._on_publish(context)

    def _on_publish(self, context):
        t = context.get_time()
        self.last_time = t
        poses = self._poses.Eval(context)
        p = {}
        for k in self._magnets:
            X = poses[k.body_index]
            p[k.name] = X.translation() + X.rotation().matrix() @ k.p_BM
        if self._magnets:
            f = np.asarray(self._ports["magnet_force"].Eval(context)).reshape(-1, 3)
            tau = np.asarray(self._ports["magnet_torque"].Eval(context)).reshape(-1, 3)
            for i, k in enumerate(self._magnets):
                nf, nt = np.linalg.norm(f[i]), np.linalg.norm(tau[i])
                self._force[k.name].update(p[k.name], f[i], float(arrow_length(nf, self.force_scale, self.max_length)), t)
                self._torque[k.name].update(p[k.name], tau[i], float(arrow_length(nt, self.torque_scale, self.max_length)), t)
        desired = {}
        for name, model in self._trajectories.items():
            pd, _, hd = model.evaluate(t)
            desired[name] = (np.asarray(pd, float), np.asarray(hd, float))
            self._meshcat.SetTransform(f"{ROOT}/desired/{name}/point", RigidTransform(desired[name][0]), t)
            self._heading[name].update(desired[name][0], desired[name][1], 0.5 * self.max_length / self._opt.arrow_clip, t)
        estimated = {}
        for name, port in self._estimates.items():
            x = np.asarray(port.Eval(context), float)
            estimated[name] = x
            if np.all(np.isfinite(x[:3])):
                self._meshcat.SetTransform(f"{ROOT}/estimate/{name}/point", RigidTransform(x[:3]), t)
            self._est_heading[name].update(x[:3], x[3:], 0.5 * self.max_length / self._opt.arrow_clip, t)
        if t >= self._next_trail - 1e-9:
            self._next_trail = t + self._opt.trail_period
            for tr in self._trails:
                X = poses[tr.body_index]
                self._grow_trail(tr.name, X.translation() + X.rotation().matrix() @ tr.p_BM, t)
        if self._opt.readouts and self._readouts and t >= self._next_readout - 1e-9:
            self._next_readout = t + self._opt.readout_period
            self._update_readouts(context, t, poses, desired, estimated)
        return EventStatus.Succeeded()

    # -- trail: the head chunk is redrawn live; full chunks are frozen and revealed in the replay --
    def _chunk_path(self, name, k):
        return f"{ROOT}/trail/{name}/{k:05d}"

    def _grow_trail(self, name, point, t):
        if not np.all(np.isfinite(point)):
            return
        pts = self._trail_pts[name]
        pts.append(np.asarray(point, float))
        k = self._trail_chunk[name]
        if len(pts) >= 2:
            self._meshcat.SetLine(self._chunk_path(name, k), np.array(pts).T, 2.0, TRAIL_RGBA)
        if len(pts) >= self._opt.trail_chunk:
            self._freeze_chunk(name, t)
            self._trail_pts[name] = [pts[-1]]
            self._trail_chunk[name] = k + 1

    def _freeze_chunk(self, name, t):
        path = self._chunk_path(name, self._trail_chunk[name])
        self._meshcat.SetProperty(path, "visible", False, 0.0)
        self._meshcat.SetProperty(path, "visible", True, t)

    def finish(self, t: float | None = None):
        """Reveal the unfinished trail chunks at ``t`` (default: the last publish time) in the replay."""
        if self._finished:
            return
        t = self.last_time if t is None else t
        for tr in self._trails:
            if len(self._trail_pts[tr.name]) >= 2:
                self._freeze_chunk(tr.name, t)
        self._finished = True

    def _update_readouts(self, context, t, poses, desired, estimated):
        values = {"sim time [s]": t}
        if self._events is not None:
            values["warnings"] = float(len(getattr(self._events, "events", ())))
        for name, (pd, hd) in desired.items():
            if name not in self._robot_bodies:
                continue
            idx, mB = self._robot_bodies[name]
            X = poses[idx]
            values[f"{name} err [mm]"] = 1e3 * float(np.linalg.norm(X.translation() - pd))
            h = X.rotation().matrix() @ mB
            c = float(np.dot(h, hd) / max(np.linalg.norm(h) * np.linalg.norm(hd), 1e-300))
            values[f"{name} head [deg]"] = math.degrees(math.acos(min(1.0, max(-1.0, c))))
        for name, x in estimated.items():
            if name in self._robot_bodies:
                values[f"{name} est err [mm]"] = 1e3 * float(np.linalg.norm(poses[self._robot_bodies[name][0]].translation() - x[:3]))
        if self._magnets:
            B = np.asarray(self._ports["magnet_field"].Eval(context)).reshape(-1, 3)
            f = np.asarray(self._ports["magnet_force"].Eval(context)).reshape(-1, 3)
            tau = np.asarray(self._ports["magnet_torque"].Eval(context)).reshape(-1, 3)
            for i, k in enumerate(self._magnets):
                values[f"{k.name} |B| [mT]"] = 1e3 * np.linalg.norm(B[i])
                values[f"{k.name} |f| [mN]"] = 1e3 * np.linalg.norm(f[i])
                values[f"{k.name} |tau| [uNm]"] = 1e6 * np.linalg.norm(tau[i])
        for label, *_ in self._readouts:
            v = values.get(label)
            if v is not None and math.isfinite(v):
                self._meshcat.SetSliderValue(label, float(v))


class FieldGridArrows(LeafSystem):
    """The field B = sum_s B_s(p) of all sources on a fixed grid of points, drawn as clipped arrows.

    Inputs: ``body_poses`` (poses of moving sources) and ``<source>_command`` for every
    current-driven source (the same signals as the ``MagneticWrench`` command inputs).
    """

    def __init__(self, meshcat, bindings: Sequence, grid: FieldGrid, radius: float):
        super().__init__()
        self.set_name("meshcat_field_grid")
        self._meshcat, self._bindings, self._grid = meshcat, list(bindings), grid
        self.points = grid_points(grid.center, grid.size, grid.counts)
        spacing = [grid.size[i] / (grid.counts[i] - 1) for i in range(3) if grid.counts[i] > 1]
        self.spacing = min(spacing) if spacing else 0.05
        self.max_length = grid.max_length if grid.max_length is not None else 0.9 * self.spacing
        self.scale = grid.scale
        self._radius = radius
        self._poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self._cmd = {}
        for sb in self._bindings:
            if sb.source.n_inputs > 0:
                self._cmd[sb.source.name] = self.DeclareVectorInputPort(f"{sb.source.name}_command", sb.source.n_inputs)
        self.DeclareInitializationPublishEvent(self._on_init)
        self.DeclarePeriodicPublishEvent(grid.period, 0.0, self._on_publish)
        self.DeclareForcedPublishEvent(self._on_publish)

    def get_command_input_port(self, name):
        return self._cmd[name]

    def field(self, context) -> np.ndarray:
        """B (N, 3) in T at :attr:`points`."""
        poses = self._poses.Eval(context)
        B = np.zeros_like(self.points)
        for sb in self._bindings:
            u = self._cmd[sb.source.name].Eval(context) if sb.source.n_inputs > 0 else None
            R_WS = p_WS = None
            if sb.body_index is not None:
                X = poses[int(sb.body_index)] @ sb.X_BS
                R_WS, p_WS = X.rotation().matrix(), X.translation()
            B += sb.source.evaluate(self.points, u, R_WS, p_WS)[0]
        return B

    def _on_init(self, context):
        self._meshcat.Delete(f"{ROOT}/field")
        self._arrows = [_Arrow(self._meshcat, f"{ROOT}/field/{i:04d}", self._radius, FIELD_RGBA)
                        for i in range(len(self.points))]
        return self._on_publish(context)

    def _on_publish(self, context):
        t = context.get_time()
        B = self.field(context)
        mag = np.linalg.norm(B, axis=1)
        if self.scale is None:
            ref = np.median(mag[np.isfinite(mag) & (mag > 0)]) if np.any(mag > 0) else 1.0
            self.scale = 0.8 * self.spacing / ref
        L = arrow_length(mag, self.scale, self.max_length)
        for a, p, b, l in zip(self._arrows, self.points, B, L):
            a.update(p, b, float(l), t)
        return EventStatus.Succeeded()


# ---------------------------------------------------------------------------------------------
# Static scene pieces
# ---------------------------------------------------------------------------------------------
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
    from ..models.field_sources import DipoleSource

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
            arrow = _Arrow(meshcat, f"{path}/moment", 0.002, Rgba(0.8, 0.2, 0.2, 1.0))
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
    from ..plant.capsule import pose_to_transform

    pts = []
    for r in getattr(scenario, "robots", ()) or ():
        entry = getattr(r, "entry_pose", None)
        if entry is None:
            continue
        X = pose_to_transform(entry)
        pts += [X.translation(), X.translation() + float(getattr(r, "length", 0.0)) * X.rotation().matrix()[:, 0]]
    return pts


def _set_camera(meshcat, focus: np.ndarray, scene: np.ndarray):
    target = focus.mean(axis=0)
    r = max(float(np.max(np.linalg.norm(scene - target, axis=1))), 0.05)
    d = np.array([0.55, -0.85, 0.55])
    d /= np.linalg.norm(d)
    dist = 0.8 * r / math.tan(math.radians(75.0) / 2)  # meshcat's default vertical field of view: 75 deg
    meshcat.SetCameraPose(target + dist * d, target)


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
                      ports: VisualizationPorts | None = None) -> MeshcatVisualization:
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
        _set_camera(meshcat, focus_arr, np.array(scene if opt.camera == "scene" and scene else focus_arr))

    # Dynamic overlay: arrows, desired markers, trails, read-outs.
    robot_bodies = {n: (int(h.body.index()), np.asarray(h.moment_B, float)) for n, h in robots.items()}
    trails = [_Tracked(n, int(h.body.index())) for n, h in robots.items()]
    cap_bodies = {b for b, _ in robot_bodies.values()}
    trails += [_Tracked(m.name, int(m.body_index), np.asarray(m.p_BM, float)) for m in magnets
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
    return viz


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
# ---------------------------------------------------------------------------------------------
_LOOPBACK_NAMES = frozenset({"localhost"})  # RFC 6761: always loopback


def is_loopback_host(host: str) -> bool:
    """True for a loopback address (127.0.0.0/8, ::1) or a name that always means one ("localhost").

    Other names are not resolved (no DNS at run time) and count as not loopback, and so do Drake's
    "*" and "" (every interface).
    """
    h = str(host).strip()
    if h.startswith("[") and h.endswith("]"):
        h = h[1:-1]
    if h.lower() in _LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(h).is_loopback
    except ValueError:
        return False


def open_meshcat(host: str = "127.0.0.1", port: int | None = None):
    """A ``pydrake.geometry.Meshcat`` server listening on ``host`` (loopback by default) and ``port``.

    Drake's own default (``Meshcat()``) listens on every interface; this one does only when asked:
    a ``host`` that is not a loopback address (e.g. "0.0.0.0", "*", a LAN address) prints a warning
    to stderr, since anyone who reaches the machine can then open the viewer and use its controls.
    ``port``: None takes the first free port from 7000, 0 an ephemeral one (Drake's rules).
    """
    from pydrake.geometry import Meshcat, MeshcatParams

    params = MeshcatParams()
    params.host = str(host)
    params.port = None if port is None else int(port)
    meshcat = Meshcat(params)
    if not is_loopback_host(host):
        print(f"warning: Meshcat listens on host {host!r} (port {meshcat.port()}), not on loopback: the viewer "
              f"is reachable from the network by anyone who can reach this machine (use host 127.0.0.1 "
              f"and an SSH tunnel to view it from elsewhere)", file=sys.stderr, flush=True)
    return meshcat


# ---------------------------------------------------------------------------------------------
# Headless browser screenshot (tests, thumbnails)
# ---------------------------------------------------------------------------------------------
def find_chromium() -> Optional[str]:
    """Path of a Chromium executable (Debian's /usr/bin/chromium first), or None."""
    for p in ("/usr/bin/chromium", "/usr/bin/chromium-browser"):
        if Path(p).is_file():
            return p
    return shutil.which("chromium") or shutil.which("chromium-browser")


CHROMIUM_ARGS = ("--no-sandbox", "--disable-gpu", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                 "--disable-quic", "--no-first-run", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--disable-dev-shm-usage", "--hide-scrollbars")
"""Flags of the headless Chromium (besides Playwright's own --headless, --remote-debugging-pipe and a
fresh --user-data-dir): software WebGL (SwiftShader), no GPU, no background network traffic."""

# Runs before the page's own scripts: counts the page's fetch() calls and body reads still in flight.
# Meshcat's StaticHtml loads every command as fetch("data:...").then(arrayBuffer).then(handle): between
# two tasks (when a condition is evaluated) pending == 0 means every command has been handled.
_FETCH_TRACKER = """
(() => {
  if (window.__magdrake) return;
  const s = window.__magdrake = {pending: 0, started: 0};
  const track = (p) => { s.pending++; s.started++; return p.finally(() => { s.pending--; }); };
  const f = window.fetch;
  window.fetch = function(...a) { return track(f.apply(this, a)); };
  for (const m of ["arrayBuffer", "blob", "json", "text", "formData"]) {
    const g = Response.prototype[m];
    if (g) Response.prototype[m] = function(...a) { return track(g.apply(this, a)); };
  }
})();
"""

_MESHCAT_DRAWN = """
(() => {
  const paths = %(paths)s, animation = %(animation)s, minPixels = %(min_pixels)d;
  const w = window.__magdrake;
  if (w && w.pending > 0) return `${w.pending} of the page's ${w.started} fetch() calls still in flight`;
  if (typeof viewer === "undefined" || !viewer || !viewer.scene_tree || !viewer.renderer)
    return "no Meshcat viewer on the page (global 'viewer')";
  const missing = [];
  for (const p of paths) {
    let node = viewer.scene_tree;
    for (const name of p.split("/").filter(Boolean)) node = node && node.children[name];
    let n = 0;
    if (node) node.object.traverse((o) => {
      const pos = o.geometry && o.geometry.attributes && o.geometry.attributes.position;
      if ((o.isMesh || o.isLine || o.isPoints) && pos && pos.count > 0) n++;
    });
    if (!n) missing.push(p);
  }
  if (missing.length) return "no geometry in the Meshcat scene tree at " + missing.join(", ");
  if (animation && !(viewer.animator && viewer.animator.duration > 0)) return "no Meshcat animation loaded";
  const r = viewer.renderer;
  if (!(r.info.render.frame > 0)) return "the viewer has not drawn a frame yet";
  const gl = r.getContext(), W = gl.drawingBufferWidth, H = gl.drawingBufferHeight;
  if (!(W > 0 && H > 0)) return "the WebGL canvas has no size";
  const read = () => {
    const b = new Uint8Array(W * H * 4);
    gl.readPixels(0, 0, W, H, gl.RGBA, gl.UNSIGNED_BYTE, b);
    return b;
  };
  // The background alone (every other top-level node hidden), then the whole scene; read back in
  // this task, before the canvas is composited (preserveDrawingBuffer is false).
  const hidden = [];
  for (const [name, node] of Object.entries(viewer.scene_tree.children))
    if (name !== "Background" && node.object.visible) { node.object.visible = false; hidden.push(node.object); }
  let bg;
  try { r.render(viewer.scene, viewer.camera); bg = read(); }
  finally { for (const o of hidden) o.visible = true; }
  r.render(viewer.scene, viewer.camera);
  const px = read();
  viewer.set_dirty();
  let differ = 0;
  for (let i = 0; i < px.length; i += 4)
    if (Math.abs(px[i] - bg[i]) + Math.abs(px[i + 1] - bg[i + 1]) + Math.abs(px[i + 2] - bg[i + 2]) > 24) differ++;
  if (differ < minPixels)
    return `the WebGL canvas differs from the bare background in ${differ} pixels (< ${minPixels})`;
  return true;
})()
"""


def meshcat_drawn(paths: Sequence[str] = (), *, animation: bool = False, min_pixels: int = 200) -> str:
    """A JavaScript condition (for :func:`screenshot_html`) that a Meshcat page has drawn its scene.

    True once: no fetch() of the page is in flight (StaticHtml's embedded commands are all
    handled); the global ``viewer`` exists; every path in ``paths`` (e.g.
    "/drake/illustration/capsule") holds geometry with vertices in the viewer's scene tree (meshes
    parsed); with ``animation``, an animation is loaded; the viewer has drawn a frame; and the WebGL
    canvas, drawn now, differs from the bare background (every top-level node but "Background"
    hidden) in at least ``min_pixels`` pixels (the grid and axes of an empty scene do). Otherwise
    it evaluates to a sentence saying what is missing.
    """
    return _MESHCAT_DRAWN % {"paths": json.dumps([str(p) for p in paths]),
                             "animation": "true" if animation else "false", "min_pixels": int(min_pixels)}


def screenshot_html(url: str, png, *, wait_for: str | None = None, window=(1280, 800), timeout: float = 180.0,
                    wait_timeout: float | None = None, poll: float = 0.25, chromium: str | None = None) -> Path:
    """Render ``url`` (``file://...`` or ``http://127.0.0.1...``) in headless Chromium and save a PNG.

    Chromium (Debian's, or ``chromium``) is driven by Playwright over a pipe (no debugging port),
    with :data:`CHROMIUM_ARGS` (software WebGL) and a fresh profile; requests to any host but
    loopback are aborted. After the page's load event, the JavaScript expression ``wait_for`` (or
    a function's source) is evaluated in the page every ``poll`` s until it is ``true`` (any other value, e.g. a sentence saying what is
    missing, means "not yet"), then the ``window`` (width, height) viewport is captured. ``wait_for``
    defaults to :func:`meshcat_drawn` () (a Meshcat page with its scene drawn); pass "true" for any
    other page. The wait is for a condition, not a time, so a slow (loaded) machine only takes longer.

    ``timeout`` (s) bounds the whole run (start, load, wait, capture); ``wait_timeout`` (s) bounds
    the wait for the condition alone (default: what is left of ``timeout``). Raises FileNotFoundError without Chromium, ImportError
    without Playwright, RuntimeError naming the step that did not finish in time (for the
    condition: its last answer and the page's errors). Callable from a running asyncio loop
    (e.g. a notebook): the browser is then driven from a worker thread.
    """
    exe = chromium or find_chromium()
    if exe is None:
        raise FileNotFoundError("screenshot_html: Chromium not found (apt-get install chromium)")
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError as e:
        raise ImportError("screenshot_html needs Playwright for Python (pip install playwright; it uses "
                          "the system Chromium and downloads no browser)") from e
    png = Path(png).resolve()
    png.parent.mkdir(parents=True, exist_ok=True)
    if png.exists():
        png.unlink()
    args = (url, png, meshcat_drawn() if wait_for is None else str(wait_for), (int(window[0]), int(window[1])),
            float(timeout), None if wait_timeout is None else float(wait_timeout), float(poll), exe)
    try:
        asyncio.get_running_loop()
    except RuntimeError:
        return _screenshot(*args)
    with concurrent.futures.ThreadPoolExecutor(1) as pool:  # Playwright's sync API refuses a running loop
        return pool.submit(_screenshot, *args).result()


def _allow_loopback_only(route):
    host = (urllib.parse.urlsplit(route.request.url).hostname or "")
    if is_loopback_host(host):
        route.continue_()
    else:
        route.abort("blockedbyclient")


def _condition_recording_answer(wait_for: str, answer: bool = False) -> str:
    """A page function evaluating the expression ``wait_for`` (called, if it is a function): true when
    that is ``true`` or, with ``answer``, the answer as a (never empty) string."""
    ret = "'answer: ' + String(a)" if answer else "a === true"
    return ("() => { let a; try { a = (%s); if (typeof a === 'function') a = a(); } "
            "catch (e) { a = 'the condition threw: ' + e; } return %s; }" % (wait_for, ret))


def _screenshot(url, png, wait_for, window, timeout, wait_timeout, poll, exe) -> Path:
    from playwright.sync_api import Error as PlaywrightError
    from playwright.sync_api import TimeoutError as PlaywrightTimeoutError
    from playwright.sync_api import sync_playwright

    t0 = time.monotonic()
    deadline = t0 + timeout

    def left_ms() -> float:
        return max(1.0, 1e3 * (deadline - time.monotonic()))

    def fail(step: str, detail: str = ""):
        return RuntimeError(f"screenshot_html: {step} within {time.monotonic() - t0:.1f} s "
                            f"(timeout={timeout} s) for {url}" + (f": {detail}" if detail else ""))

    errors: list[str] = []
    with sync_playwright() as pw:
        try:
            browser = pw.chromium.launch(executable_path=exe, headless=True, args=list(CHROMIUM_ARGS),
                                         timeout=left_ms(), handle_sigint=False, handle_sigterm=False,
                                         handle_sighup=False)
        except PlaywrightError as e:
            raise fail("Chromium did not start", str(e).splitlines()[0]) from None
        try:
            context = browser.new_context(viewport={"width": window[0], "height": window[1]}, device_scale_factor=1)
            context.add_init_script(_FETCH_TRACKER)
            context.route(lambda u: u.startswith(("http:", "https:")), _allow_loopback_only)
            page = context.new_page()
            page.on("pageerror", lambda e: errors.append(f"page error: {e}"))
            page.on("console", lambda m: errors.append(f"console.{m.type}: {m.text}") if m.type == "error" else None)
            try:
                page.goto(url, wait_until="load", timeout=left_ms())
            except PlaywrightError as e:
                raise fail("the page did not load", str(e).splitlines()[0]) from None
            wait_ms = left_ms() if wait_timeout is None else min(left_ms(), max(1.0, 1e3 * wait_timeout))
            try:  # polled in the page; the time limit is kept by Playwright's driver even if the page hangs
                page.wait_for_function(_condition_recording_answer(wait_for), polling=max(1.0, 1e3 * poll),
                                       timeout=wait_ms)
            except PlaywrightError as e:
                try:  # the condition's answer now (once more, so there is one even if no poll had finished)
                    answer = page.wait_for_function(_condition_recording_answer(wait_for, answer=True),
                                                    timeout=max(30_000.0, left_ms())).json_value()
                except PlaywrightError:
                    answer = "(the page did not answer)"
                detail = f"last {answer}"
                if not isinstance(e, PlaywrightTimeoutError):
                    detail += f"; {str(e).splitlines()[0]}"
                if errors:
                    detail += "; " + "; ".join(errors[-5:])
                raise fail("the wait_for condition was not met", detail) from None
            try:
                page.screenshot(path=str(png), type="png", timeout=left_ms())
            except PlaywrightError as e:
                raise fail("the screenshot was not taken", str(e).splitlines()[0]) from None
        finally:
            browser.close()
    if not png.is_file():
        raise RuntimeError(f"screenshot_html: no screenshot written to {png}")
    return png

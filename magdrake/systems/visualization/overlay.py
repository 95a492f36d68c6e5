"""The animated overlay LeafSystems: :class:`MagdrakeOverlay` (force and torque arrows, desired
markers, trails, slider read-outs) and :class:`FieldGridArrows` (the field on a grid)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import Sphere
from pydrake.math import RigidTransform
from pydrake.systems.framework import EventStatus, LeafSystem

from .options import (DESIRED_RGBA, ESTIMATE_RGBA, FIELD_RGBA, FORCE_RGBA, ROOT, TORQUE_RGBA, TRAIL_RGBA, FieldGrid,
                      VisualizationOptions)
from .shapes import MeshcatArrow, arrow_length, grid_points

@dataclass
class TrackedPoint:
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

    def __init__(self, meshcat, magnets: Sequence, trails: Sequence[TrackedPoint], trajectories: dict,
                 robot_bodies: dict, options: VisualizationOptions, force_scale: float, torque_scale: float,
                 max_length: float, arrow_radius: float, marker_radius: float, events=None,
                 readouts: Sequence[tuple] = (), estimates: Sequence[str] = ()):
        super().__init__()
        self.set_name("meshcat_overlay")
        self._meshcat = meshcat
        self._magnets = [TrackedPoint(m.name, int(m.body_index), np.asarray(m.p_BM, float), np.asarray(m.moment_B, float))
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
        self._force = {k.name: MeshcatArrow(m, f"{ROOT}/force/{k.name}", r, FORCE_RGBA) for k in self._magnets}
        self._torque = {k.name: MeshcatArrow(m, f"{ROOT}/torque/{k.name}", r, TORQUE_RGBA) for k in self._magnets}
        self._heading = {}
        for name in self._trajectories:
            m.SetObject(f"{ROOT}/desired/{name}/point", Sphere(self._marker_radius), DESIRED_RGBA)
            self._heading[name] = MeshcatArrow(m, f"{ROOT}/desired/{name}/heading", 0.5 * r, DESIRED_RGBA)
        self._est_heading = {}
        for name in self._estimates:
            m.SetObject(f"{ROOT}/estimate/{name}/point", Sphere(self._marker_radius), ESTIMATE_RGBA)
            self._est_heading[name] = MeshcatArrow(m, f"{ROOT}/estimate/{name}/heading", 0.5 * r, ESTIMATE_RGBA)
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
        self._arrows = [MeshcatArrow(self._meshcat, f"{ROOT}/field/{i:04d}", self._radius, FIELD_RGBA)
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

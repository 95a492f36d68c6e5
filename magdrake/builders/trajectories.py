"""Desired poses of the capsules: ``add_trajectories``.

Each capsule with an entry in ``scenario.trajectories`` gets a ``DesiredPoseSource`` (name
``trajectory_<robot>``) whose output ``desired`` (9: p* (m), v* (m/s), unit heading*, world
frame) is what a controller's ``desired_<robot>`` input reads.  A plug-in trajectory (``!PythonSystem``) must have
that output port.
"""
from __future__ import annotations

import numpy as np

from .. import scenario as sc
from ..models.vectors import unit_vector
from ..plant.capsule import CapsuleHandle, pose_to_transform
from ..systems.trajectory_source import ConstantPose, DesiredPoseSource
from .errors import BuildError

__all__ = ["trajectory_model", "add_trajectories"]


def trajectory_model(i: int, t: sc.TrajectoryConfig, h: CapsuleHandle):
    """The trajectory model (``models.trajectory``) of ``trajectories[i]`` for capsule ``h``."""
    from ..models import trajectory as tr

    X0 = pose_to_transform(h.config.initial_pose)
    heading0 = X0.rotation().matrix() @ unit_vector(h.moment_B, f"robots.{h.name}.magnet_axis", error=BuildError)
    path = f"trajectories[{i}]"
    try:
        if t.kind == "hold":
            p = np.asarray(t.waypoints[0], float) if t.waypoints else X0.translation()
            d = unit_vector(t.headings[0], f"{path}.headings[0]", error=BuildError) if t.headings else heading0
            return ConstantPose(p, d)
        headings = None
        mode = t.heading_mode
        if t.headings:
            headings = np.asarray(t.headings[0] if len(t.headings) == 1 else t.headings, float)
        elif mode == "interpolate":
            headings = heading0
        if t.kind == "waypoints":
            if mode == "path_tangent":
                headings = None
            return tr.PathTrajectory(np.asarray(t.waypoints, float), headings, t.speed, t.start_time,
                                     t.degree, mode)
        if t.kind == "square":
            spec = tr.square(np.asarray(t.center, float), t.side, heading_mode="segment",
                             heading=None if mode == "segment" else headings)
        elif t.kind == "square_wave":
            spec = tr.square_wave(np.asarray(t.center, float), t.side, t.periods, heading_mode="segment",
                                  heading=None if mode == "segment" else headings)
        elif t.kind == "raster":
            spec = tr.raster(np.asarray(t.center, float), t.side, t.height, t.lines, heading_mode="segment",
                             heading=None if mode == "segment" else headings)
        else:
            raise BuildError(f"{path}.kind: unknown trajectory kind '{t.kind}'")
        return spec.trajectory(t.speed, t.start_time, t.degree)
    except ValueError as exc:
        if isinstance(exc, BuildError):
            raise
        raise BuildError(f"{path}: {exc}") from None


def add_trajectories(builder, station, scenario: sc.Scenario) -> tuple[dict, dict]:
    """A trajectory source per ``scenario.trajectories`` entry (a ``!PythonSystem`` plug-in must
    have an output ``desired`` of size 9: p* (m), v* (m/s), unit heading).  Returns ``(models, ports)``: robot name -> trajectory
    model (None for a plug-in) and robot name -> its ``desired`` port."""
    from .plugins import connect_plugin_inputs, make_plugin, plugin_output

    models, ports = {}, {}
    for i, t in enumerate(scenario.trajectories):
        name = t.robot or scenario.robots[0].name
        if name not in station.robots:
            raise BuildError(f"trajectories[{i}].robot: '{name}' is not a capsule; capsules are {list(station.robots)}")
        if isinstance(t, sc.PythonSystem):
            path = f"trajectories[{i}]"
            src = make_plugin(builder, station, scenario, t, path, f"trajectory_{name}")
            connect_plugin_inputs(builder, station, src, path, {})
            models[name] = None
            ports[name] = plugin_output(src, "desired", 9, path)
            continue
        model = trajectory_model(i, t, station.robots[name])
        src = builder.AddSystem(DesiredPoseSource(model))
        src.set_name(f"trajectory_{name}")
        models[name] = model
        ports[name] = src.get_output_port()
    return models, ports

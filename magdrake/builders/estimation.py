"""Magnetic tracking on top of a station: ``add_estimator``.

The estimator reads one sensor array of the station (``<array>.readings`` (3 per sensor, T),
``<array>.valid`` (1 per sensor) and, with ``estimator.subtract_actuators``,
``<array>.actuator_field`` as ``background``) and outputs ``poses`` (6: p (m), unit magnet
direction, world frame) and ``nis`` (2: normalised innovation squared and its degrees of
freedom).  A stationary array gives a dipole EKF or LM of the tracked magnet (paper section IV);
a sensor carried by a capsule gives a sensor-pose EKF or LM against the beacon coils.
"""
from __future__ import annotations

import numpy as np

from .. import scenario as sc
from ..models.vectors import unit_vector
from ..plant.capsule import pose_to_transform
from .errors import BuildError
from .station import Station, estimator_array

__all__ = ["add_estimator"]


def add_estimator(builder, station: Station, scenario: sc.Scenario) -> dict | None:
    """The scenario's pose estimator (None when ``estimator.kind`` is ``none``).

    Returns ``{"robot", "sensors" (the sensor system), "estimator", "array" (the SensorArray
    model or None), "onboard"}``.  For a continuum robot the estimate's port is handed to the
    rod wiring (``station.rods``) so that the rod controller can close the loop on it.  A
    ``!PythonSystem`` estimator closes the loop always (``estimator.close_loop`` is the built-in's)."""
    s, e = scenario, scenario.estimator
    if isinstance(e, sc.PythonSystem):
        return _add_plugin_estimator(builder, station, s, e)
    if e.kind == "none":
        return None
    if not s.sensors:
        raise BuildError("estimator: a pose estimator needs at least one entry in 'sensors'")
    names = [c.name for c in s.sensors]
    cfg = estimator_array(s)
    if cfg is None:
        raise BuildError(f"estimator.sensors: '{e.sensors}' is not a sensor array name; arrays are {names}")
    idx = names.index(cfg.name)
    if cfg.layout == "on_robot":
        return _add_onboard_estimator(builder, station, s, cfg, idx)
    robot = e.robot or s.robots[0].name
    rods = dict(station.rods.handles) if station.rods is not None else {}
    if robot not in station.robots and robot not in rods:
        raise BuildError(f"estimator.robot: '{robot}' is not a capsule or continuum robot; robots are "
                         f"{list(station.robots) + list(rods)}")
    if cfg.noise_std <= 0:
        raise BuildError(f"sensors[{idx}].noise_std: estimation needs a positive noise level")
    from ..models.tracking.ekf import dipole_prior
    from ..systems.estimators import DipoleEkfEstimator, DipoleLmEstimator

    sensors = station.sensors[cfg.name]
    if robot in station.robots:
        h = station.robots[robot]
        X0 = pose_to_transform(h.config.initial_pose)
        p_init = X0.translation()
        d_init = X0.rotation().matrix() @ unit_vector(h.moment_B, f"robots.{robot}.magnet_axis", error=BuildError)
        m = float(np.linalg.norm(h.moment_B))
    else:
        from .rods import tracked_magnet

        try:
            _, p_init, d_init, m = tracked_magnet(station.plant, rods[robot])
        except ValueError as exc:
            raise BuildError(f"estimator.robot: {exc}") from None
    p0 = np.asarray(e.prior_position, float) if e.prior_position else p_init
    d0 = unit_vector(e.prior_direction, "estimator.prior_direction", error=BuildError) if e.prior_direction else d_init
    if e.kind == "ekf":
        x0, P0 = dipole_prior(p0, d0, position_std=e.prior_position_std, velocity_std=0.01,
                              direction_std=np.radians(e.prior_direction_std_deg))
        est = DipoleEkfEstimator(sensors, m, x0, P0, sigma_a=e.sigma_a, sigma_omega=e.sigma_omega,
                                 name=f"ekf_{robot}")
    else:
        est = DipoleLmEstimator(sensors, m, initial_position=p0, initial_direction=d0,
                                name=f"lm_{robot}", seed=s.simulation.random_seed)
    est = builder.AddSystem(est)
    est.set_name(f"estimator_{robot}")
    builder.Connect(station.output_port(f"{cfg.name}.readings"), est.GetInputPort("readings"))
    builder.Connect(station.output_port(f"{cfg.name}.valid"), est.GetInputPort("valid"))
    if e.subtract_actuators:
        builder.Connect(station.output_port(f"{cfg.name}.actuator_field"), est.GetInputPort("background"))
    if robot in rods:
        station.rods.tracked, station.rods.estimate_port = robot, est.GetOutputPort("poses")
        station.rods.close_loop = bool(e.close_loop)
    return {"robot": robot, "sensors": sensors, "estimator": est, "array": sensors.sensors, "onboard": False,
            "array_name": cfg.name}


def _add_onboard_estimator(builder, station: Station, s: sc.Scenario, cfg, idx: int) -> dict:
    from ..models.tracking.ekf import sensor_pose_prior
    from ..models.tracking.measurement import rotation_to_quaternion
    from ..systems.onboard_tracking import SensorPoseEkfEstimator, SensorPoseLmEstimator

    e = s.estimator
    robot = e.robot or s.robots[0].name
    if cfg.noise_std <= 0:
        raise BuildError(f"sensors[{idx}].noise_std: estimation needs a positive noise level")
    sensor = station.sensors[cfg.name]
    h = station.robots[robot]
    mounting = station.tracked["mounting"]
    # Prior of the sensor pose from the capsule's initial pose (or estimator.prior_position).
    X0 = pose_to_transform(h.config.initial_pose)
    if e.prior_position:
        from pydrake.math import RigidTransform

        X0 = RigidTransform(X0.rotation(), np.asarray(e.prior_position, float))
    p_S, R_S = mounting.sensor_pose(X0)
    q_S = rotation_to_quaternion(R_S)
    if e.kind == "ekf":
        x0, P0 = sensor_pose_prior(p_S, q_S, position_std=e.prior_position_std, velocity_std=0.01,
                                   angle_std=np.radians(e.prior_direction_std_deg))
        est = SensorPoseEkfEstimator(sensor, x0, P0, sigma_a=e.sigma_a, sigma_omega=e.sigma_omega,
                                     name=f"ekf_{robot}")
    else:
        est = SensorPoseLmEstimator(sensor, initial_position=p_S, initial_quaternion=q_S,
                                    name=f"lm_{robot}", seed=s.simulation.random_seed)
    est = builder.AddSystem(est)
    est.set_name(f"estimator_{robot}")
    builder.Connect(station.output_port(f"{cfg.name}.readings"), est.GetInputPort("readings"))
    builder.Connect(station.output_port(f"{cfg.name}.valid"), est.GetInputPort("valid"))
    return {"robot": robot, "sensors": sensor, "estimator": est, "array": None, "onboard": True,
            "array_name": cfg.name}


def _add_plugin_estimator(builder, station: Station, s: sc.Scenario, part: sc.PythonSystem) -> dict:
    """A ``!PythonSystem`` estimator: inputs named like station outputs (``<array>.readings``, ...),
    output ``poses`` (6) and optionally ``nis`` (2, logged)."""
    from .plugins import connect_plugin_inputs, make_plugin, plugin_output

    robot = part.robot or s.robots[0].name
    rods = dict(station.rods.handles) if station.rods is not None else {}
    if robot not in station.robots and robot not in rods:
        raise BuildError(f"estimator.robot: '{robot}' is not a capsule or continuum robot; robots are "
                         f"{list(station.robots) + list(rods)}")
    est = make_plugin(builder, station, s, part, "estimator", f"estimator_{robot}")
    connect_plugin_inputs(builder, station, est, "estimator", {})
    poses = plugin_output(est, "poses", 6, "estimator")
    plugin_output(est, "nis", 2, "estimator", required=False)
    if robot in rods:
        station.rods.tracked, station.rods.estimate_port = robot, poses
        station.rods.close_loop = True
    return {"robot": robot, "sensors": None, "estimator": est, "array": None, "onboard": False, "array_name": None}

"""Build the Drake diagram of a scenario: plant, field sources, wrench, control, logging.

``build_simulation(scenario, out_dir)`` returns a :class:`Simulation` holding the diagram and
named handles (plant, robots, arms, the ``MagneticWrench`` system, controller and allocation
systems, the logger and the run's event list), in the style of Drake's examples: a builder
function takes a scenario and returns the diagram plus handles.

Signal flow (capsule_pid with arm-held magnets)::

    TrajectorySource -> CapsulePositionController -> PermanentMagnetAllocation -> arm PD (plant)
    plant body poses -> RobotPoses (pose port) --^            plant body poses -> MagneticWrench
    MagneticWrench.spatial_forces -> plant applied_spatial_force

``out_dir`` None builds without a results folder (the logs go to ``os.devnull``);
:func:`check_build` (``magdrake check``) builds that way, sets the initial conditions and
evaluates the initial state once, so a scenario that passes ``check`` also builds in ``run``.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pydrake.geometry import Box
from pydrake.math import RigidTransform
from pydrake.multibody.plant import (
    AddMultibodyPlant,
    ExternallyAppliedSpatialForceMultiplexer,
    MultibodyPlantConfig,
)
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from . import scenario as sc
from .models.field_sources import DipoleSource
from .models.vectors import unit_vector
from .plant.capsule import CapsuleHandle, CapsuleSpec, add_capsule, capsule_buoyancy, contact_properties, pose_to_transform
from .systems.csv_logger import CsvLogger
from .systems.events import Event
from .systems.magnetic_wrench import MagneticWrench, RobotMagnet, SourceBinding
from .systems.robot_pose import RobotPoses
from .systems.signals import CapsuleStateSignals, FluidForces
from .systems.trajectory_source import ConstantPose, TrajectorySource


class BuildError(ValueError):
    """The scenario is valid YAML but cannot be built (names the field)."""


@dataclass
class EventLog:
    """Build-time diagnostics (an infeasible initial allocation, a rank-deficient layout, ...).

    Events raised while running (saturation, singularity, tracking, ...) are Context state of the
    systems that raise them (:mod:`magdrake.systems.events`); ``runner.run_events`` reports these
    build-time ones first, then those gathered from the run's context.
    """

    events: list = field(default_factory=list)
    _seen: set = field(default_factory=set)

    def add(self, time: float, kind: str, detail: str, once_key: str | None = None):
        if once_key is not None:
            if once_key in self._seen:
                return
            self._seen.add(once_key)
        self.events.append(Event(float(time), kind, detail))

    def count(self, kind: str) -> int:
        return sum(1 for e in self.events if e.kind == kind)


@dataclass
class Simulation:
    scenario: sc.Scenario
    diagram: Any
    plant: Any
    scene_graph: Any
    robots: dict
    wrench: MagneticWrench
    logger: CsvLogger
    events: EventLog
    trajectories: dict = field(default_factory=dict)  # robot name -> trajectory model
    arms: dict = field(default_factory=dict)          # actuator name -> UR5Handle
    arm_q0: dict = field(default_factory=dict)        # actuator name -> initial joints (rad)
    handles: dict = field(default_factory=dict)


def _add_environment(plant, env: sc.EnvironmentConfig) -> list:
    """Add the anatomy; returns its collision geometry ids."""
    if env.anatomy == "none":
        return []
    if env.anatomy == "floor":
        # A 0.4 m x 0.4 m x 5 mm tissue plate whose top face is the z = 0 plane of environment.pose.
        X = pose_to_transform(env.pose) @ RigidTransform([0.0, 0.0, -0.0025])
        props = contact_properties(env.contact_stiffness, env.hunt_crossley_dissipation, env.friction)
        slab = Box(0.4, 0.4, 0.005)
        ids = [plant.RegisterCollisionGeometry(plant.world_body(), X, slab, "floor", props)]
        plant.RegisterVisualGeometry(plant.world_body(), X, slab, "floor_visual", np.array([0.8, 0.6, 0.6, 0.3]))
        return ids
    return []  # an anatomy: added by _add_anatomy once the robots exist


def _add_anatomy(plant, scene_graph, s: sc.Scenario, robots: dict, rod_setup):
    """The scenario's anatomy with its contact model (magdrake.environment); None for none/floor."""
    if s.environment.anatomy in ("none", "floor"):
        return None
    from .environment import add_environment_anatomy

    rods = dict(rod_setup.handles) if rod_setup is not None else {}
    rc = s.rod_control
    speed = max(rc.max_insertion_speed, rc.insertion_speed) if rods else None
    # A sheath delivered through the introducer: the rod is clamped at the introducer's exit.
    clamps = ({n: (h.X_WEntry @ np.array([float(h.params.length), 0.0, 0.0]), h.X_WEntry.rotation().matrix()[:, 0])
               for n, h in rods.items()} if rc.introducer_length > 0 else None)
    try:
        return add_environment_anatomy(plant, scene_graph, s.environment, rods=rods, capsules=robots,
                                       rod_insertion_speed=speed, rod_clamps=clamps)
    except (ValueError, FileNotFoundError) as exc:
        raise BuildError(f"environment: {exc}") from None


def _add_contact_monitor(builder, plant, setup, robots: dict, rod_setup, time_step: float):
    """A ContactMonitor of every robot against the anatomy's geometries."""
    from .systems.contact_monitor import ContactMonitor, MonitoredRobot

    mon = []
    for n, h in robots.items():
        g = list(plant.GetCollisionGeometriesForBody(h.body))
        mon.append(MonitoredRobot(n, g, g))
    if rod_setup is not None:
        for n, h in rod_setup.handles.items():
            tip = list(plant.GetCollisionGeometriesForBody(h.bodies[-1]))
            mon.append(MonitoredRobot(n, h.collision_geometries, tip))
    sys_ = builder.AddSystem(ContactMonitor(mon, setup.geometry_ids, time_step))
    sys_.set_name("contact_monitor")
    builder.Connect(plant.get_contact_results_output_port(), sys_.GetInputPort("contact_results"))
    return sys_


def _trajectory_model(i: int, t: sc.TrajectoryConfig, h: CapsuleHandle):
    from .models import trajectory as tr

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


def _connect_forces(builder, plant, ports):
    if len(ports) == 1:
        builder.Connect(ports[0], plant.get_applied_spatial_force_input_port())
        return
    mux = builder.AddSystem(ExternallyAppliedSpatialForceMultiplexer(len(ports)))
    for k, port in enumerate(ports):
        builder.Connect(port, mux.get_input_port(k))
    builder.Connect(mux.get_output_port(), plant.get_applied_spatial_force_input_port())


def _add_tracking(builder, plant, s: sc.Scenario, robots, magnets, bindings, events, rod_setup=None) -> dict:
    """A stationary sensor array measuring every magnet and actuator, and a pose estimator of
    one robot's magnet (paper section IV).  Command inputs of the sensor array are connected by
    the caller once the actuator commands exist.

    ``estimator.robot`` names a capsule (its magnet) or a continuum robot (its controlled, tip
    magnet; prior from that magnet's initial pose).  For a rod the estimate's port is handed to
    ``rod_setup`` so that ``rod_builder.connect_rods`` can close the loop (``TipStateOverride``)."""
    from .models.tracking.ekf import dipole_prior
    from .models.tracking.sensors import SensorArray
    from .systems.estimators import DipoleEkfEstimator, DipoleLmEstimator
    from .systems.sensor_array import MagneticSensorArray

    e = s.estimator
    if not s.sensors:
        raise BuildError("estimator: a pose estimator needs at least one entry in 'sensors'")
    names = [c.name for c in s.sensors]
    cfg = next((c for c in s.sensors if c.name == e.sensors), None) if e.sensors else s.sensors[0]
    if cfg is None:
        raise BuildError(f"estimator.sensors: '{e.sensors}' is not a sensor array name; arrays are {names}")
    robot = e.robot or s.robots[0].name
    rods = dict(rod_setup.handles) if rod_setup is not None else {}
    if robot not in robots and robot not in rods:
        raise BuildError(f"estimator.robot: '{robot}' is not a capsule or continuum robot; robots are "
                         f"{list(robots) + list(rods)}")
    kw = dict(noise_std=cfg.noise_std, bias=cfg.bias, sample_rate=cfg.sample_rate,
              saturation=cfg.saturation or None, dead_sensors=tuple(cfg.dead_sensors), seed=s.simulation.random_seed)
    try:
        if cfg.layout == "grid":
            arr = SensorArray.planar_grid(cfg.nx, cfg.ny, cfg.spacing, cfg.center[2], tuple(cfg.center[:2]), **kw)
        else:
            arr = SensorArray(positions=np.asarray(cfg.positions, float), **kw)
    except ValueError as exc:
        raise BuildError(f"sensors[{names.index(cfg.name)}]: {exc}") from None
    if cfg.noise_std <= 0:
        raise BuildError(f"sensors[{names.index(cfg.name)}].noise_std: estimation needs a positive noise level")
    if robot in robots:
        tracked_name = robot
    else:
        from .rod_builder import tracked_magnet as _tm

        try:
            tracked_name = f"{robot}.{_tm(plant, rods[robot])[0].name}"
        except ValueError as exc:
            raise BuildError(f"estimator.robot: {exc}") from None
    mnames = [mg.name for mg in magnets]
    sensors = builder.AddSystem(MagneticSensorArray(arr, magnets=magnets, sources=bindings, name=cfg.name,
                                                    tracked_magnet=mnames.index(tracked_name)))
    sensors.set_name(f"sensor_array_{cfg.name}")
    if robot in robots:
        h = robots[robot]
        X0 = pose_to_transform(h.config.initial_pose)
        p_init = X0.translation()
        d_init = X0.rotation().matrix() @ unit_vector(h.moment_B, f"robots.{robot}.magnet_axis", error=BuildError)
        m = float(np.linalg.norm(h.moment_B))
    else:
        from .rod_builder import tracked_magnet

        try:
            _, p_init, d_init, m = tracked_magnet(plant, rods[robot])
        except ValueError as exc:
            raise BuildError(f"estimator.robot: {exc}") from None
    p0 = np.asarray(e.prior_position, float) if e.prior_position else p_init
    d0 = unit_vector(e.prior_direction, "estimator.prior_direction", error=BuildError) if e.prior_direction else d_init
    if e.kind == "ekf":
        x0, P0 = dipole_prior(p0, d0, position_std=e.prior_position_std, velocity_std=0.01,
                              direction_std=np.radians(e.prior_direction_std_deg))
        est = DipoleEkfEstimator(sensors, m, x0, P0, sigma_a=e.sigma_a, sigma_omega=e.sigma_omega,
                                 events=events, name=f"ekf_{robot}")
    else:
        est = DipoleLmEstimator(sensors, m, initial_position=p0, initial_direction=d0, events=events,
                                name=f"lm_{robot}", seed=s.simulation.random_seed)
    est = builder.AddSystem(est)
    est.set_name(f"estimator_{robot}")
    builder.Connect(sensors.GetOutputPort("readings"), est.GetInputPort("readings"))
    builder.Connect(sensors.GetOutputPort("valid"), est.GetInputPort("valid"))
    if e.subtract_actuators:
        builder.Connect(sensors.GetOutputPort("actuator_field"), est.GetInputPort("background"))
    if robot in rods:
        rod_setup.tracked, rod_setup.estimate_port = robot, est.GetOutputPort("poses")
        rod_setup.close_loop = bool(e.close_loop)
    return {"robot": robot, "sensors": sensors, "estimator": est, "array": arr}


def build_simulation(scenario: sc.Scenario, out_dir: Path | None, meshcat=None) -> Simulation:
    """The diagram of ``scenario``; files (timeseries.csv, commands.csv) go into ``out_dir``
    (None: nowhere).  BuildError names the field of a setting that cannot be built."""
    from .actuators import make_current_source

    s = scenario
    events = EventLog()
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(
        MultibodyPlantConfig(time_step=s.simulation.time_step,
                             discrete_contact_approximation=s.simulation.contact_approximation),
        builder)
    gravity = np.asarray(s.simulation.gravity, float)
    plant.mutable_gravity_field().set_gravity_vector(gravity)
    env_geometries = _add_environment(plant, s.environment)

    robots: dict[str, CapsuleHandle] = {}
    for r in s.robots:
        if isinstance(r, sc.CapsuleRobot):
            spec = CapsuleSpec(name=r.name, mass=r.mass, inertia_diag=tuple(r.inertia_diag), diameter=r.diameter,
                               length=r.length, magnet_moment=r.magnet_moment, magnet_axis=tuple(r.magnet_axis),
                               buoyancy=r.buoyancy)
            robots[r.name] = add_capsule(plant, spec, friction=s.environment.friction,
                                         stiffness=s.environment.contact_stiffness,
                                         dissipation=s.environment.hunt_crossley_dissipation)
            robots[r.name].config = r
    rod_setup = None
    if any(isinstance(r, sc.ContinuumRobot) for r in s.robots):
        from . import rod_builder  # continuum robots: plant, control and logging hooks

        try:
            rod_setup = rod_builder.add_rods(plant, scene_graph, s)
        except ValueError as exc:
            raise BuildError(str(exc)) from None
    env_setup = _add_anatomy(plant, scene_graph, s, robots, rod_setup)
    if env_setup is not None:
        env_geometries = list(env_setup.geometry_ids)
    arms = {}
    for i, a in enumerate(s.actuators):
        if isinstance(a, sc.RobotArmMagnet):
            from .plant.arm import MagnetMount, add_ur5
            try:
                mount = MagnetMount(offset=a.magnet_offset, tool_axis=tuple(a.tool_axis),
                                    moment_axis=tuple(a.moment_axis) if a.moment_axis else None,
                                    diameter=a.magnet_diameter, length=a.magnet_length, name=f"{a.name}_magnet")
                arms[a.name] = add_ur5(plant, name=a.name, X_WBase=pose_to_transform(a.base_pose), magnet=mount)
            except ValueError as exc:
                raise BuildError(f"actuators[{i}]: {exc}") from None
    plant.Finalize()
    if arms and env_geometries:
        # The arms work outside the body: they never touch the anatomy.
        from pydrake.geometry import CollisionFilterDeclaration, GeometrySet

        arm_geoms = [g for a in arms.values() for b in plant.GetBodyIndices(a.model_instance)
                     for g in plant.GetCollisionGeometriesForBody(plant.get_body(b))]
        scene_graph.collision_filter_manager().Apply(
            CollisionFilterDeclaration().ExcludeBetween(GeometrySet(arm_geoms), GeometrySet(env_geometries)))

    # Field sources.
    bindings: list[SourceBinding] = []
    current_sources = {}
    open_loop = {}
    for i, a in enumerate(s.actuators):
        if isinstance(a, sc.FixedPermanentMagnet):
            bindings.append(SourceBinding(DipoleSource(name=a.name, moment_S=np.asarray(a.moment, float),
                                                       position=np.asarray(a.position, float))))
        elif isinstance(a, sc.RobotArmMagnet):
            body = arms[a.name].magnet_body
            bindings.append(SourceBinding(DipoleSource(name=a.name, moment_S=np.array([0.0, 0.0, a.magnet_moment]),
                                                       moving=True), body_index=body.index()))
        else:
            try:
                src = make_current_source(a, f"actuators[{i}]")
            except ValueError as exc:
                raise BuildError(str(exc)) from None
            bindings.append(SourceBinding(src))
            current_sources[a.name] = src
            open_loop[a.name] = np.asarray(a.currents, float) if a.currents else np.zeros(src.n_inputs)

    magnets = [RobotMagnet(name, h.body.index(), h.moment_B) for name, h in robots.items()]
    if rod_setup is not None:
        magnets += list(rod_setup.magnets)
    wrench = builder.AddSystem(MagneticWrench(magnets, bindings))
    wrench.set_name("magnetic_wrench")
    builder.Connect(plant.get_body_poses_output_port(), wrench.get_input_port(0))

    force_ports = [wrench.GetOutputPort("spatial_forces")]
    caps = list(robots.values())
    fluid = None
    if any(h.config.drag_linear or h.config.drag_quadratic or h.config.angular_drag or h.config.buoyancy
           for h in caps):
        fluid = builder.AddSystem(FluidForces(caps, gravity=gravity, fluid_density=s.environment.fluid_density))
        builder.Connect(plant.get_body_poses_output_port(), fluid.GetInputPort("body_poses"))
        builder.Connect(plant.get_body_spatial_velocities_output_port(), fluid.GetInputPort("body_velocities"))
        force_ports.append(fluid.GetOutputPort("spatial_forces"))
    _connect_forces(builder, plant, force_ports)

    # Pose port (true pose for now) and trajectories.
    pose_sys = builder.AddSystem(RobotPoses(caps))
    pose_sys.set_name("robot_poses")
    builder.Connect(plant.get_body_poses_output_port(), pose_sys.get_input_port(0))
    trajectories, desired_ports = {}, {}
    for i, t in enumerate(s.trajectories):
        name = t.robot or s.robots[0].name
        if name not in robots:
            raise BuildError(f"trajectories[{i}].robot: '{name}' is not a capsule; capsules are {list(robots)}")
        model = _trajectory_model(i, t, robots[name])
        src = builder.AddSystem(TrajectorySource(model))
        src.set_name(f"trajectory_{name}")
        trajectories[name] = model
        desired_ports[name] = src.get_output_port()

    from .tracking_builder import add_onboard_tracking, uses_onboard_sensor

    if s.estimator.kind != "none" and uses_onboard_sensor(s):  # a sensor in the capsule, beacon coils
        tracking = add_onboard_tracking(builder, plant, s, robots, events, BuildError)
    else:
        tracking = (_add_tracking(builder, plant, s, robots, magnets, bindings, events, rod_setup)
                    if s.estimator.kind != "none" else None)

    def control_poses(names, true_port):
        """The pose port the controllers read: the estimate replaces the tracked robot's pose."""
        if tracking is None or not s.estimator.close_loop or tracking["robot"] not in names:
            return true_port
        from .systems.robot_pose import PoseOverride

        ov = builder.AddSystem(PoseOverride(len(names), names.index(tracking["robot"])))
        ov.set_name("estimated_pose_override")
        builder.Connect(true_port, ov.GetInputPort("poses"))
        builder.Connect(tracking["estimator"].GetOutputPort("poses"), ov.GetInputPort("estimate"))
        return ov.GetOutputPort("poses")

    # Control and allocation.
    command_ports = {}
    arm_q0 = {name: np.radians(next(a for a in s.actuators if a.name == name).initial_joints_deg) for name in arms}
    arm_cmd_ports = {}
    handles: dict = {"fluid": fluid, "poses": pose_sys}
    c = s.controller
    period = 1.0 / s.simulation.control_rate
    if c.kind == "capsule_pid":
        controlled = [n for n in robots if n in desired_ports]
        if not controlled:
            raise BuildError("controller.kind: 'capsule_pid' needs a trajectory for at least one robot")
        from .systems.capsule_controller import CapsulePositionController
        from .systems.robot_pose import RobotPoses as _RP

        ctrl_caps = [robots[n] for n in controlled]
        buoy = [capsule_buoyancy(h.spec, s.environment.fluid_density, np.linalg.norm(gravity)) for h in ctrl_caps]
        ctrl = builder.AddSystem(CapsulePositionController(
            controlled, [h.config.mass for h in ctrl_caps], buoy, gravity, kp=np.asarray(c.kp), ki=np.asarray(c.ki),
            kd=np.asarray(c.kd), period=period, max_force=c.max_force, feedforward=c.gravity_feedforward,
            orientation=c.orientation, force_offset=c.force_offset))
        ctrl.set_name("capsule_controller")
        ctrl_poses = builder.AddSystem(_RP(ctrl_caps))
        ctrl_poses.set_name("controlled_robot_poses")
        builder.Connect(plant.get_body_poses_output_port(), ctrl_poses.get_input_port(0))
        ctrl_pose_port = control_poses(controlled, ctrl_poses.get_output_port())
        builder.Connect(ctrl_pose_port, ctrl.GetInputPort("poses"))
        for n in controlled:
            builder.Connect(desired_ports[n], ctrl.GetInputPort(f"desired_{n}"))
        handles["controller"] = ctrl
        first_rows = "bhat" if c.orientation == "open_loop" else "torque"
        if arms:
            from .models.allocation import PermanentMagnetAllocator
            from .models.ur5_kinematics import UR5_POSITION_LOWER, UR5_POSITION_UPPER
            from .systems.magnet_allocation import ArmMagnetKinematics, PermanentMagnetAllocation

            arm_list = list(arms.values())
            moments = [next(a for a in s.actuators if a.name == n).magnet_moment for n in arms]
            kin = ArmMagnetKinematics(plant, arm_list, moments)
            K = len(arm_list)
            field_mode = first_rows == "bhat" and c.heading_target == "field"
            allocator = PermanentMagnetAllocator(
                mode="field_force" if field_mode else f"{first_rows}_force", field_ref=c.field_magnitude, joint_lower=np.tile(UR5_POSITION_LOWER, K),
                joint_upper=np.tile(UR5_POSITION_UPPER, K), max_joint_speed=c.max_joint_speed,
                damping_max=c.damping, manipulability_threshold=c.manipulability_threshold,
                force_ref=max(c.max_force * 0.1, 1e-6),
                arm_joints=[list(range(6 * k, 6 * k + 6)) for k in range(K)],
                posture=np.concatenate([arm_q0[n] for n in arms]), posture_gain=c.posture_gain,
                min_magnet_distance=c.min_magnet_distance)
            # Initial allocation: the arms start where the initial targets are met (bounded solve).
            q_init = np.concatenate([arm_q0[n] for n in arms])
            p0 = np.array([pose_to_transform(h.config.initial_pose).translation() for h in ctrl_caps])
            m0 = np.array([pose_to_transform(h.config.initial_pose).rotation().matrix() @ h.moment_B for h in ctrl_caps])
            t0 = []
            for n, h, b in zip(controlled, ctrl_caps, buoy):
                _, _, hd = trajectories[n].evaluate(0.0)
                up = -gravity / np.linalg.norm(gravity) if np.linalg.norm(gravity) > 0 else np.array([0, 0, 1.0])
                ff = ((h.config.mass * np.linalg.norm(gravity) - b) * up if c.gravity_feedforward
                      else np.zeros(3)) + np.asarray(c.force_offset, float)
                first = hd * (c.field_magnitude if field_mode else 1.0) if first_rows == "bhat" else np.zeros(3)
                t0.append(np.concatenate([first, ff]))
            sol = allocator.solve(q_init, kin, p0, m0, np.array(t0), dt=1.0, max_iterations=200)
            if not sol.converged:
                events.add(0.0, "allocation", "initial arm allocation did not meet the initial targets: "
                           + "; ".join(sol.events[-3:]))
            q_init = sol.q_new
            for k, n in enumerate(arms):
                arm_q0[n] = q_init[6 * k:6 * k + 6]
            alloc = builder.AddSystem(PermanentMagnetAllocation(
                kin, allocator, [np.linalg.norm(h.moment_B) for h in ctrl_caps], q_init, period=period,
                offset=s.simulation.time_step, events=events,
                field_magnitude=c.field_magnitude if field_mode else None))
            alloc.set_name("magnet_allocation")
            builder.Connect(ctrl.GetOutputPort("targets"), alloc.GetInputPort("targets"))
            builder.Connect(ctrl_pose_port, alloc.GetInputPort("poses"))
            for n in arms:
                arm_cmd_ports[n] = alloc.GetOutputPort(f"{n}_desired_state")
            handles["allocation"] = alloc
        elif current_sources:
            if len(controlled) != 1 or len(current_sources) != 1:
                raise BuildError("controller: current allocation supports one controlled robot and one coil "
                                 f"actuator, got robots {controlled} and actuators {list(current_sources)}")
            from .models.allocation import ElectromagnetAllocator
            from .systems.current_allocation import ElectromagnetAllocation

            (aname, src), = current_sources.items()
            mode = "field_force" if first_rows == "bhat" else "torque_force"
            allocator = ElectromagnetAllocator(src.limits, mode=mode, field_ref=c.field_magnitude,
                                               force_ref=max(c.max_force * 0.1, 1e-6))
            alloc = builder.AddSystem(ElectromagnetAllocation(
                src, allocator, np.linalg.norm(ctrl_caps[0].moment_B), period=period, offset=s.simulation.time_step,
                field_magnitude=c.field_magnitude if first_rows == "bhat" else None, events=events, name=aname))
            alloc.set_name("current_allocation")
            builder.Connect(ctrl.GetOutputPort("targets"), alloc.GetInputPort("targets"))
            builder.Connect(ctrl_pose_port, alloc.GetInputPort("poses"))
            command_ports[aname] = alloc.GetOutputPort("currents")
            handles["allocation"] = alloc
            handles["current_allocation"] = (aname, alloc)
        else:
            raise BuildError("controller.kind: 'capsule_pid' needs an arm-held magnet or a coil actuator")
    elif c.kind == "rolling":
        hm = [a for a in s.actuators if isinstance(a, (sc.HelmholtzMaxwellCoils, sc.ElectromagnetArray))]
        if len(hm) != 1 or len(s.robots) != 1 or s.robots[0].name not in desired_ports:
            raise BuildError("controller.kind: 'rolling' needs exactly one coil actuator, one robot and its trajectory")
        from .systems.rolling_field import RollingFieldController

        h = caps[0]
        X0 = pose_to_transform(h.config.initial_pose)
        up = -gravity / np.linalg.norm(gravity) if np.linalg.norm(gravity) > 0 else np.array([0, 0, 1.0])
        roll = builder.AddSystem(RollingFieldController(
            current_sources[hm[0].name], field_magnitude=c.field_magnitude, capsule_radius=0.5 * h.config.diameter,
            period=period, surface_normal=up, initial_axis=X0.rotation().matrix()[:, 0], events=events,
            name=hm[0].name))
        roll.set_name("rolling_controller")
        builder.Connect(desired_ports[h.name], roll.GetInputPort("desired"))
        builder.Connect(control_poses([h.name], pose_sys.get_output_port()), roll.GetInputPort("poses"))
        command_ports[hm[0].name] = roll.GetOutputPort("currents")
        handles["controller"] = roll

    rod_wiring = None
    if rod_setup is not None:
        try:
            rod_wiring = rod_builder.connect_rods(builder, plant, s, rod_setup, wrench=wrench,
                                                  current_sources=current_sources, arms=arms, events=events,
                                                  out_dir=None if out_dir is None else Path(out_dir),
                                                  meshcat=meshcat)
        except ValueError as exc:
            if isinstance(exc, BuildError):
                raise
            raise BuildError(str(exc)) from None
        for name, port in rod_wiring.command_ports.items():
            if name in command_ports:
                raise BuildError(f"actuators: '{name}' is driven by both the capsule and the rod controller")
            command_ports[name] = port
        arm_cmd_ports.update(rod_wiring.arm_command_ports)
        handles["rods"] = rod_wiring

    # Each coil actuator is a source system between its command and the field models: the
    # currents it outputs (clipped to the coil limits, clipping reported) drive the wrench, the
    # sensors and the log.
    from pydrake.systems.primitives import Demultiplexer

    from .systems.field_sources import ElectromagnetArray, HelmholtzMaxwellCoils
    for name, u in open_loop.items():
        if name not in command_ports:
            src = builder.AddSystem(ConstantVectorSource(u))
            src.set_name(f"{name}_open_loop_command")
            command_ports[name] = src.get_output_port()
        cfg = next(a for a in s.actuators if a.name == name)
        if isinstance(cfg, sc.HelmholtzMaxwellCoils):
            coil_sys = builder.AddSystem(HelmholtzMaxwellCoils(current_sources[name], events))
            demux = builder.AddSystem(Demultiplexer([3, 3]))
            builder.Connect(command_ports[name], demux.get_input_port())
            builder.Connect(demux.get_output_port(0), coil_sys.GetInputPort("helmholtz_currents"))
            builder.Connect(demux.get_output_port(1), coil_sys.GetInputPort("maxwell_currents"))
        else:
            coil_sys = builder.AddSystem(ElectromagnetArray(current_sources[name], events))
            builder.Connect(command_ports[name], coil_sys.GetInputPort("currents"))
        coil_sys.set_name(name)
        command_ports[name] = coil_sys.GetOutputPort("currents")
        builder.Connect(command_ports[name], wrench.get_command_input_port(name))

    if tracking is not None and not tracking.get("onboard"):
        sens = tracking["sensors"]
        builder.Connect(plant.get_body_poses_output_port(), sens.GetInputPort("body_poses"))
        for name, port in command_ports.items():
            builder.Connect(port, sens.get_command_input_port(name))

    # Arms: PD desired state (allocation or held) and gravity feed-forward.
    if arms:
        from .systems.gravity_compensation import ArmGravityCompensation

        grav = builder.AddSystem(ArmGravityCompensation(plant, list(arms.values()), period=period,
                                                        initial_positions=np.concatenate(list(arm_q0.values()))))
        grav.set_name("arm_gravity_compensation")
        for n, a in arms.items():
            builder.Connect(a.state_output_port(), grav.GetInputPort(f"{n}_state"))
            builder.Connect(grav.GetOutputPort(f"{n}_feedforward"), a.actuation_input_port())
            if n not in arm_cmd_ports:
                hold = builder.AddSystem(ConstantVectorSource(np.concatenate([arm_q0[n], np.zeros(6)])))
                hold.set_name(f"{n}_hold")
                arm_cmd_ports[n] = hold.get_output_port()
            builder.Connect(arm_cmd_ports[n], a.desired_state_input_port())

    # Signals and logging.
    signals = builder.AddSystem(CapsuleStateSignals(caps, with_desired=list(desired_ports)))
    builder.Connect(plant.get_body_poses_output_port(), signals.GetInputPort("body_poses"))
    builder.Connect(plant.get_body_spatial_velocities_output_port(), signals.GetInputPort("body_velocities"))
    for n, port in desired_ports.items():
        builder.Connect(port, signals.GetInputPort(f"desired_{n}"))
    groups = [("robot_state", signals.columns)]
    mnames = [m.name for m in magnets]
    groups.append(("magnet_field", [f"{n}.field_{c}_T" for n in mnames for c in "xyz"]))
    groups.append(("magnet_force", [f"{n}.force_{c}_N" for n in mnames for c in "xyz"]))
    groups.append(("magnet_torque", [f"{n}.torque_{c}_Nm" for n in mnames for c in "xyz"]))
    extra = []
    if rod_wiring is not None:
        extra += list(rod_wiring.log_groups)
    if tracking is not None:
        n, est = tracking["robot"], tracking["estimator"]
        extra.append((f"estimate_{n}", [f"{n}.estimated_{c}_m" for c in "xyz"]
                      + [f"{n}.estimated_heading_{c}" for c in "xyz"], est.GetOutputPort("poses")))
        extra.append((f"nis_{n}", [f"{n}.nis", f"{n}.nis_dof"], est.GetOutputPort("nis")))
        extra.append((f"sampled_{n}", [f"{n}.sampled_{c}_m" for c in "xyz"] + [f"{n}.sampled_heading_{c}" for c in "xyz"],
                      tracking["sensors"].GetOutputPort("sampled_pose")))
    for name, port in command_ports.items():
        src = current_sources[name]
        extra.append((f"cmd_{name}", [f"{name}.{n}_A" for n in src.input_names], port))
    for n, a in arms.items():
        extra.append((f"arm_{n}", [f"{n}.q{j + 1}_rad" for j in range(6)] + [f"{n}.magnet_{c}_m" for c in "xyz"], None))
    if "current_allocation" in handles:
        aname, alloc_sys = handles["current_allocation"]
        extra.append(("current_allocation", [f"{aname}.allocation_rank", f"{aname}.condition_number",
                                             f"{aname}.relative_residual", f"{aname}.saturated_coils"],
                      alloc_sys.GetOutputPort("diagnostics")))
    if "allocation" in handles and arms:
        K, R = len(arms), len([n for n in robots if n in desired_ports])
        cols = [f"{n}.manipulability" for n in arms]
        ctrl_names = handles["controller"].names
        cols += [f"{n}.heading_error_deg" for n in ctrl_names] + [f"{n}.force_error_N" for n in ctrl_names]
        cols += [f"{n}.field_magnitude_T" for n in ctrl_names]
        extra.append(("allocation", cols, handles["allocation"].GetOutputPort("diagnostics")))
    if env_setup is not None:
        env_setup.contact.connect(builder)
        monitor = _add_contact_monitor(builder, plant, env_setup, robots, rod_setup, s.simulation.time_step)
        handles["environment"], handles["contact_monitor"] = env_setup, monitor
        extra.append(("contact", monitor.columns, monitor.GetOutputPort("contact")))
    logger = builder.AddSystem(CsvLogger(os.devnull if out_dir is None else Path(out_dir) / "timeseries.csv",
                                         groups + [(g, cols) for g, cols, _ in extra], s.simulation.log_rate))
    logger.set_name("csv_logger")
    builder.Connect(signals.GetOutputPort("signals"), logger.GetInputPort("robot_state"))
    for g in ("magnet_field", "magnet_force", "magnet_torque"):
        builder.Connect(wrench.GetOutputPort(g), logger.GetInputPort(g))
    if arms:
        from .systems.signals import ArmSignals

        arm_sig = builder.AddSystem(ArmSignals(plant, list(arms.values())))
        builder.Connect(plant.get_body_poses_output_port(), arm_sig.GetInputPort("body_poses"))
        for n, a in arms.items():
            builder.Connect(a.state_output_port(), arm_sig.GetInputPort(f"{n}_state"))
    for g, cols, port in extra:
        if port is None:
            port = arm_sig.GetOutputPort(g.replace("arm_", "", 1))
        builder.Connect(port, logger.GetInputPort(g))

    if meshcat is not None:
        from .systems.visualization import add_visualization
        handles["viz"] = add_visualization(builder, plant, scene_graph, meshcat, scenario=s, wrench=wrench,
                                           bindings=bindings, trajectories=trajectories, robots=robots,
                                           out_dir=out_dir, events=events,
                                           sensors=tracking["array"] if tracking is not None else None,
                                           estimates={tracking["robot"]: tracking["estimator"].GetOutputPort("poses")}
                                           if tracking is not None else None)

    diagram = builder.Build()
    diagram.set_name(s.name)
    handles["signals"] = signals
    return Simulation(s, diagram, plant, scene_graph, robots, wrench, logger, events, trajectories, arms, arm_q0,
                      handles)


def set_initial_conditions(sim: Simulation, root_context) -> None:
    plant_context = sim.plant.GetMyMutableContextFromRoot(root_context)
    for h in sim.robots.values():
        sim.plant.SetFreeBodyPose(plant_context, h.body, pose_to_transform(h.config.initial_pose))
    for n, a in sim.arms.items():
        a.set_positions(plant_context, sim.arm_q0[n])
    if "rods" in sim.handles:
        from . import rod_builder

        rod_builder.set_rod_initial_conditions(sim, plant_context)
    env = sim.handles.get("environment")
    if env is not None:
        env.lock_sheaths(plant_context)


def _describe_failure(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    text = text if len(text) <= 400 else text[:400] + "..."
    return f"{type(exc).__name__}: {text}" if not isinstance(exc, ValueError) else text


def check_build(scenario: sc.Scenario, meshcat=None) -> dict:
    """Build ``scenario`` without a results folder, set its initial conditions and evaluate its
    initial state once (the simulator's initialisation: every logged signal at t = 0, the
    magnetic wrench, the sensors and estimators), without simulating.

    Raises BuildError naming the field where the builder knows it; a failure of the initial
    evaluation (e.g. a singular field) is a BuildError too.  Returns a summary: ``systems``,
    ``positions`` and ``velocities`` of the plant, ``build_time_s``.
    """
    import time

    from pydrake.systems.analysis import Simulator

    t0 = time.perf_counter()
    sim = None
    try:
        try:
            sim = build_simulation(scenario, None, meshcat=meshcat)
        except BuildError:
            raise
        except (ValueError, RuntimeError, ArithmeticError, OSError) as exc:
            raise BuildError(f"cannot build the diagram: {_describe_failure(exc)}") from None
        try:
            simulator = Simulator(sim.diagram)
            root = simulator.get_mutable_context()
            set_initial_conditions(sim, root)
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                simulator.Initialize()
                sim.logger.write_row(sim.logger.GetMyMutableContextFromRoot(root))  # the row at t = 0
        except (ValueError, RuntimeError, ArithmeticError) as exc:
            raise BuildError(f"the initial state cannot be evaluated: {_describe_failure(exc)}") from None
        data = sim.logger.data(sim.logger.GetMyContextFromRoot(root))
        cols = sim.logger.columns
        physical = [k for k, c in enumerate(cols) if c.endswith(("_T", "_N", "_Nm")) or c.endswith(("x_m", "y_m", "z_m"))
                    and ".estimated_" not in c and ".sampled_" not in c and ".desired_" not in c]
        if len(data):
            bad = [cols[k] for k in physical if not np.isfinite(data[-1, k])]
            if bad:
                raise BuildError(f"the initial state evaluates to non-finite values ({', '.join(bad[:6])}"
                                 f"{', ...' if len(bad) > 6 else ''}): a source or sensor at a magnet's position?")
        return {"systems": len(sim.diagram.GetSystems()), "positions": sim.plant.num_positions(),
                "velocities": sim.plant.num_velocities(), "build_time_s": time.perf_counter() - t0}
    finally:
        if sim is not None:
            sim.logger.close()
            rods = sim.handles.get("rods")
            recorder = getattr(rods, "recorder", None)
            if recorder is not None:
                recorder.close()

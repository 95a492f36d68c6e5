"""Capsule control on top of a station: ``add_capsule_controller`` and ``add_allocation``.

Port contract (what a replacement LeafSystem must offer, matched by name):

controller (``capsule_pid``: ``CapsulePositionController``)
    inputs ``poses`` (6 per controlled robot: p (m), unit heading; world frame) and
    ``desired_<robot>`` (9: the trajectory's ``desired``); output ``targets`` (6 per robot: the
    heading or torque target (3) and the force target (N, 3)), read by the allocation.
allocation (``PermanentMagnetAllocation`` or ``ElectromagnetAllocation``)
    inputs ``targets`` and ``poses``; outputs ``<arm>_desired_state`` (12 per arm) or
    ``currents`` (A, one per coil input), connected to the station's ``<arm>.desired_state`` /
    ``<coil>.currents``.
rolling controller (``rolling``: ``RollingFieldController``)
    inputs ``desired`` and ``poses``; output ``currents``.

The pose a controller reads is the station's true ``robot_poses`` unless an estimator closes the
loop (``estimator.close_loop``): then a ``PoseOverride`` puts the estimate in its place.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import scenario as sc
from ..plant.capsule import capsule_buoyancy, pose_to_transform
from .errors import BuildError
from .station import Station

__all__ = ["CapsuleLoop", "add_capsule_controller", "control_pose_port"]


@dataclass
class CapsuleLoop:
    """What the capsule loop wired: command ports for the station and the systems."""

    command_ports: dict = field(default_factory=dict)      # coil actuator name -> currents port
    arm_command_ports: dict = field(default_factory=dict)  # arm name -> desired-state port (12)
    controller: object = None
    allocation: object = None
    current_allocation: tuple | None = None                # (actuator name, ElectromagnetAllocation)
    controlled: list = field(default_factory=list)         # controlled robot names
    station_inputs: dict = field(default_factory=dict)     # station input name -> port (plug-ins' outputs)
    plugin_allocation: object = None                       # a !PythonSystem allocation


def control_pose_port(builder, scenario, tracking, names, true_port):
    """The pose port the controllers read: the estimate replaces the tracked robot's pose."""
    close = getattr(scenario.estimator, "close_loop", True)  # a plug-in estimator always closes the loop
    if tracking is None or not close or tracking["robot"] not in names:
        return true_port
    from ..systems.robot_pose import PoseOverride

    ov = builder.AddSystem(PoseOverride(len(names), names.index(tracking["robot"])))
    ov.set_name("estimated_pose_override")
    builder.Connect(true_port, ov.GetInputPort("poses"))
    builder.Connect(tracking["estimator"].GetOutputPort("poses"), ov.GetInputPort("estimate"))
    return ov.GetOutputPort("poses")


def add_capsule_controller(builder, station: Station, scenario: sc.Scenario, *, trajectories: dict,
                           desired_ports: dict, tracking=None, system=None, allocation=None) -> CapsuleLoop:
    """The ``controller`` of the scenario with its allocation (``capsule_pid``, ``rolling``,
    ``none`` or a ``!PythonSystem`` plug-in).  ``trajectories``/``desired_ports``: from
    ``add_trajectories``; ``tracking``: from ``add_estimator``.

    ``system``: your own LeafSystem in place of the scenario's controller, and ``allocation``
    your own in place of the allocation; both are connected by port name (the contract of
    :mod:`magdrake.builders.plugins`)."""
    s, c = scenario, scenario.controller
    loop = CapsuleLoop()
    if system is not None or isinstance(c, sc.PythonSystem):
        _add_plugin_controller(builder, station, s, trajectories, desired_ports, tracking, loop, system=system,
                               allocation=allocation)
    elif allocation is not None:
        raise BuildError("add_capsule_controller: allocation= replaces the allocation of a controller system "
                         "given as system= (or a !PythonSystem controller)")
    elif c.kind == "capsule_pid":
        _add_pid(builder, station, s, trajectories, desired_ports, tracking, loop)
    elif c.kind == "rolling":
        _add_rolling(builder, station, s, desired_ports, tracking, loop)
    return loop


def _add_pid(builder, st: Station, s, trajectories, desired_ports, tracking, loop: CapsuleLoop) -> None:
    from ..systems.capsule_controller import CapsulePositionController
    from ..systems.robot_pose import RobotPoses

    c = s.controller
    robots, gravity = st.robots, np.asarray(s.simulation.gravity, float)
    period = 1.0 / s.simulation.control_rate
    controlled = [n for n in robots if n in desired_ports]
    if not controlled:
        raise BuildError("controller.kind: 'capsule_pid' needs a trajectory for at least one robot")
    ctrl_caps = [robots[n] for n in controlled]
    buoy = [capsule_buoyancy(h.spec, s.environment.fluid_density, np.linalg.norm(gravity)) for h in ctrl_caps]
    ctrl = builder.AddSystem(CapsulePositionController(
        controlled, [h.config.mass for h in ctrl_caps], buoy, gravity, kp=np.asarray(c.kp), ki=np.asarray(c.ki),
        kd=np.asarray(c.kd), period=period, max_force=c.max_force, feedforward=c.gravity_feedforward,
        orientation=c.orientation, force_offset=c.force_offset))
    ctrl.set_name("capsule_controller")
    ctrl_poses = builder.AddSystem(RobotPoses(ctrl_caps))
    ctrl_poses.set_name("controlled_robot_poses")
    builder.Connect(st.output_port("body_poses"), ctrl_poses.get_input_port(0))
    pose_port = control_pose_port(builder, s, tracking, controlled, ctrl_poses.get_output_port())
    builder.Connect(pose_port, ctrl.GetInputPort("poses"))
    for n in controlled:
        builder.Connect(desired_ports[n], ctrl.GetInputPort(f"desired_{n}"))
    loop.controller, loop.controlled = ctrl, controlled
    first_rows = "bhat" if c.orientation == "open_loop" else "torque"
    if s.allocation is not None:
        _add_plugin_allocation(builder, st, s, pose_port, loop)
    elif st.arms:
        _add_magnet_allocation(builder, st, s, ctrl_caps, controlled, buoy, trajectories, first_rows, pose_port,
                               period, loop)
    elif st.current_sources:
        _add_current_allocation(builder, st, s, ctrl_caps, controlled, first_rows, pose_port, period, loop)
    else:
        raise BuildError("controller.kind: 'capsule_pid' needs an arm-held magnet or a coil actuator")


def _add_magnet_allocation(builder, st: Station, s, ctrl_caps, controlled, buoy, trajectories, first_rows,
                           pose_port, period, loop: CapsuleLoop, targets=None) -> None:
    """Arm-held magnets: joint targets of every arm from the controller's targets; the initial
    allocation moves the arms' start (``station.arm_q0``) to where the initial targets are met."""
    from ..models.allocation import PermanentMagnetAllocator
    from ..models.ur5_kinematics import UR5_POSITION_LOWER, UR5_POSITION_UPPER
    from ..systems.magnet_allocation import ArmMagnetKinematics, PermanentMagnetAllocation

    c, arms, arm_q0 = s.controller, st.arms, st.arm_q0
    gravity = np.asarray(s.simulation.gravity, float)
    arm_list = list(arms.values())
    moments = [next(a for a in s.actuators if a.name == n).magnet_moment for n in arms]
    kin = ArmMagnetKinematics(st.plant, arm_list, moments)
    K = len(arm_list)
    field_mode = first_rows == "bhat" and c.heading_target == "field"
    allocator = PermanentMagnetAllocator(
        mode="field_force" if field_mode else f"{first_rows}_force", field_ref=c.field_magnitude,
        joint_lower=np.tile(UR5_POSITION_LOWER, K), joint_upper=np.tile(UR5_POSITION_UPPER, K),
        max_joint_speed=c.max_joint_speed, damping_max=c.damping, manipulability_threshold=c.manipulability_threshold,
        force_ref=max(c.max_force * 0.1, 1e-6), arm_joints=[list(range(6 * k, 6 * k + 6)) for k in range(K)],
        posture=np.concatenate([arm_q0[n] for n in arms]), posture_gain=c.posture_gain,
        min_magnet_distance=c.min_magnet_distance)
    # Initial allocation: the arms start where the initial targets are met (bounded solve).
    q_init = np.concatenate([arm_q0[n] for n in arms])
    p0 = np.array([pose_to_transform(h.config.initial_pose).translation() for h in ctrl_caps])
    m0 = np.array([pose_to_transform(h.config.initial_pose).rotation().matrix() @ h.moment_B for h in ctrl_caps])
    t0 = []
    for n, h, b in zip(controlled, ctrl_caps, buoy):
        if trajectories.get(n) is not None:
            _, _, hd = trajectories[n].evaluate(0.0)
        else:  # a plug-in trajectory: aim the initial allocation at the capsule's initial heading
            hd = m0[controlled.index(n)] / np.linalg.norm(m0[controlled.index(n)])
        up = -gravity / np.linalg.norm(gravity) if np.linalg.norm(gravity) > 0 else np.array([0, 0, 1.0])
        ff = ((h.config.mass * np.linalg.norm(gravity) - b) * up if c.gravity_feedforward
              else np.zeros(3)) + np.asarray(c.force_offset, float)
        first = hd * (c.field_magnitude if field_mode else 1.0) if first_rows == "bhat" else np.zeros(3)
        t0.append(np.concatenate([first, ff]))
    sol = allocator.solve(q_init, kin, p0, m0, np.array(t0), dt=1.0, max_iterations=200)
    if not sol.converged:
        st.events.add(0.0, "allocation", "initial arm allocation did not meet the initial targets: "
                      + "; ".join(sol.events[-3:]))
    q_init = sol.q_new
    for k, n in enumerate(arms):
        arm_q0[n] = q_init[6 * k:6 * k + 6]
    alloc = builder.AddSystem(PermanentMagnetAllocation(
        kin, allocator, [np.linalg.norm(h.moment_B) for h in ctrl_caps], q_init, period=period,
        offset=s.plant_config.time_step,
        field_magnitude=c.field_magnitude if field_mode else None))
    alloc.set_name("magnet_allocation")
    builder.Connect(targets if targets is not None else loop.controller.GetOutputPort("targets"),
                    alloc.GetInputPort("targets"))
    builder.Connect(pose_port, alloc.GetInputPort("poses"))
    for n in arms:
        loop.arm_command_ports[n] = alloc.GetOutputPort(f"{n}_desired_state")
    loop.allocation = alloc


def _add_current_allocation(builder, st: Station, s, ctrl_caps, controlled, first_rows, pose_port, period,
                            loop: CapsuleLoop, targets=None) -> None:
    from ..models.allocation import ElectromagnetAllocator
    from ..systems.current_allocation import ElectromagnetAllocation

    c = s.controller
    if len(controlled) != 1 or len(st.current_sources) != 1:
        raise BuildError("controller: current allocation supports one controlled robot and one coil "
                         f"actuator, got robots {controlled} and actuators {list(st.current_sources)}")
    (aname, src), = st.current_sources.items()
    mode = "field_force" if first_rows == "bhat" else "torque_force"
    allocator = ElectromagnetAllocator(src.limits, mode=mode, field_ref=c.field_magnitude,
                                       force_ref=max(c.max_force * 0.1, 1e-6))
    alloc = builder.AddSystem(ElectromagnetAllocation(
        src, allocator, np.linalg.norm(ctrl_caps[0].moment_B), period=period, offset=s.plant_config.time_step,
        field_magnitude=c.field_magnitude if first_rows == "bhat" else None, name=aname))
    alloc.set_name("current_allocation")
    builder.Connect(targets if targets is not None else loop.controller.GetOutputPort("targets"),
                    alloc.GetInputPort("targets"))
    builder.Connect(pose_port, alloc.GetInputPort("poses"))
    loop.command_ports[aname] = alloc.GetOutputPort("currents")
    loop.allocation = alloc
    loop.current_allocation = (aname, alloc)


def _add_rolling(builder, st: Station, s, desired_ports, tracking, loop: CapsuleLoop) -> None:
    from ..systems.rolling_field import RollingFieldController

    c = s.controller
    gravity = np.asarray(s.simulation.gravity, float)
    hm = [a for a in s.actuators if isinstance(a, (sc.HelmholtzMaxwellCoils, sc.ElectromagnetArray))]
    if len(hm) != 1 or len(s.robots) != 1 or s.robots[0].name not in desired_ports:
        raise BuildError("controller.kind: 'rolling' needs exactly one coil actuator, one robot and its trajectory")
    h = next(iter(st.robots.values()))
    X0 = pose_to_transform(h.config.initial_pose)
    up = -gravity / np.linalg.norm(gravity) if np.linalg.norm(gravity) > 0 else np.array([0, 0, 1.0])
    roll = builder.AddSystem(RollingFieldController(
        st.current_sources[hm[0].name], field_magnitude=c.field_magnitude, capsule_radius=0.5 * h.config.diameter,
        period=1.0 / s.simulation.control_rate, surface_normal=up, initial_axis=X0.rotation().matrix()[:, 0],
        name=hm[0].name))
    roll.set_name("rolling_controller")
    builder.Connect(desired_ports[h.name], roll.GetInputPort("desired"))
    builder.Connect(control_pose_port(builder, s, tracking, [h.name], st.output_port("robot_poses")),
                    roll.GetInputPort("poses"))
    loop.command_ports[hm[0].name] = roll.GetOutputPort("currents")
    loop.controller, loop.controlled = roll, [h.name]


def _controlled_pose_port(builder, st: Station, s, tracking, controlled):
    from ..systems.robot_pose import RobotPoses

    poses = builder.AddSystem(RobotPoses([st.robots[n] for n in controlled]))
    poses.set_name("controlled_robot_poses")
    builder.Connect(st.output_port("body_poses"), poses.get_input_port(0))
    return control_pose_port(builder, s, tracking, controlled, poses.get_output_port())


def _add_plugin_controller(builder, st: Station, s, trajectories, desired_ports, tracking, loop: CapsuleLoop,
                           system=None, allocation=None) -> None:
    """A plug-in controller: ``system`` or the scenario's ``!PythonSystem`` (port contract:
    ``builders.plugins``)."""
    from pydrake.systems.framework import LeafSystem

    from .plugins import add_given_system, connect_plugin_inputs, drive_station_inputs, make_plugin, plugin_output

    controlled = [n for n in st.robots if n in desired_ports]
    if system is not None:
        ctrl = add_given_system(builder, system, LeafSystem, "controller", "capsule_controller")
    else:
        ctrl = make_plugin(builder, st, s, s.controller, "controller", "capsule_controller")
    signals = {f"desired_{n}": desired_ports[n] for n in controlled}
    pose_port = None
    has_allocation = allocation is not None or s.allocation is not None
    if ctrl.HasInputPort("poses") or has_allocation or ctrl.HasOutputPort("targets"):
        if not controlled:
            raise BuildError("controller: the plug-in reads 'poses' (or makes 'targets') of the controlled robots, "
                             "but no capsule has a trajectory")
        pose_port = _controlled_pose_port(builder, st, s, tracking, controlled)
        signals["poses"] = pose_port
    connect_plugin_inputs(builder, st, ctrl, "controller", signals)
    loop.controller, loop.controlled = ctrl, controlled
    loop.station_inputs.update(drive_station_inputs(st, ctrl, "controller"))
    targets = plugin_output(ctrl, "targets", 6 * len(controlled), "controller", required=False)
    if targets is None:
        if not loop.station_inputs:
            raise BuildError("controller: the plug-in has neither a 'targets' output nor an output named like a "
                             "station input (" + ", ".join(_station_inputs(st)) + ")")
        return
    if has_allocation:
        _add_plugin_allocation(builder, st, s, pose_port, loop, system=allocation)
        return
    # The built-in allocation of capsule_pid.  Its settings are ControllerConfig fields, taken from
    # the plug-in system's ``allocation_settings`` dict if it has one (e.g. orientation "pid" when
    # the first target rows are torques (N*m) instead of headings; field_magnitude, max_force).
    try:
        c = sc.ControllerConfig(kind="capsule_pid", **dict(getattr(ctrl, "allocation_settings", {}) or {}))
    except TypeError as exc:
        raise BuildError(f"controller: allocation_settings of the plug-in: {exc}") from None
    ctrl_caps = [st.robots[n] for n in controlled]
    gravity = np.asarray(s.simulation.gravity, float)
    buoy = [capsule_buoyancy(h.spec, s.environment.fluid_density, np.linalg.norm(gravity)) for h in ctrl_caps]
    period = 1.0 / s.simulation.control_rate
    s_builtin = _with_controller(s, c)
    first_rows = "bhat" if c.orientation == "open_loop" else "torque"
    if st.arms:
        _add_magnet_allocation(builder, st, s_builtin, ctrl_caps, controlled, buoy, trajectories, first_rows,
                               pose_port, period, loop, targets=targets)
    elif st.current_sources:
        _add_current_allocation(builder, st, s_builtin, ctrl_caps, controlled, first_rows, pose_port, period, loop,
                                targets=targets)
    else:
        raise BuildError("controller: the plug-in's 'targets' need an arm-held magnet or a coil actuator")


def _with_controller(s, c):
    import dataclasses

    return dataclasses.replace(s, controller=c)


def _station_inputs(st: Station) -> list:
    return [st.diagram.get_input_port(k).get_name() for k in range(st.diagram.num_input_ports())]


def _add_plugin_allocation(builder, st: Station, s, pose_port, loop: CapsuleLoop, system=None) -> None:
    """A plug-in allocation (``system`` or the scenario's ``!PythonSystem``): inputs ``targets``
    and ``poses``, outputs named like station inputs."""
    from pydrake.systems.framework import LeafSystem

    from .plugins import add_given_system, connect_plugin_inputs, drive_station_inputs, make_plugin

    if system is not None:
        alloc = add_given_system(builder, system, LeafSystem, "allocation", "allocation")
    else:
        alloc = make_plugin(builder, st, s, s.allocation, "allocation", "allocation")
    connect_plugin_inputs(builder, st, alloc, "allocation",
                          {"targets": loop.controller.GetOutputPort("targets"), "poses": pose_port})
    driven = drive_station_inputs(st, alloc, "allocation")
    if not driven:
        raise BuildError("allocation: the plug-in has no output named like a station input ("
                         + ", ".join(_station_inputs(st)) + ")")
    loop.station_inputs.update(driven)
    loop.plugin_allocation = alloc

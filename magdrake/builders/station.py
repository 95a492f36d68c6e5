"""The station: the hardware of a magnetic navigation system as one Drake ``Diagram``.

After the MIT manipulation course's ``MakeHardwareStation``: :func:`make_station` returns a
Diagram holding the ``MultibodyPlant`` (capsules, continuum robots, UR5 arms with their joint PD
and gravity feed-forward, the anatomy and its contact model), the field sources with the
``MagneticWrench`` (and fluid forces), and the sensors.  Everything a closed loop needs is an
exported port; the loop itself (trajectory, controller, estimator, allocation, logging,
visualisation) is added on top by the ``add_*`` functions of :mod:`magdrake.builders`, or by
your own systems connected to the same port names.

Exported input ports (connect every one; ``add_open_loop_commands`` and ``add_arm_holds``
connect what your loop leaves open):

``<coil>.currents``
    commanded currents (A) of a coil actuator (``ElectromagnetArray``: one per coil;
    ``HelmholtzMaxwellCoils``: 6, [Helmholtz x, y, z, Maxwell x, y, z]).  Clipped to the coil
    limits inside the station (clipping raises a ``saturation`` event).
``<arm>.desired_state``
    12: desired joint positions (rad) and velocities (rad/s) of a UR5's joint PD.
``<rod>.desired_state``
    the continuum robot's PD desired state (``2 * plant.num_actuators(model instance)``: the
    insertion joint and the locked joints; ``plant.continuum_robot.desired_state`` builds it).

Exported output ports:

``body_poses``, ``body_spatial_velocities``, ``state``, ``contact_results``, ``query_object``
    the plant's and scene graph's (world frame, SI).
``robot_poses``
    6 per capsule: [p (m), m_hat (unit magnet direction)], world frame.
``magnet_field``, ``magnet_force``, ``magnet_torque``
    3 per robot magnet (T, N, N*m), world frame, in the order of ``Station.magnets``.
``<coil>.applied_currents``
    the currents after clipping (A), as the field models see them.
``<arm>.state``
    12: UR5 joint positions (rad) and velocities (rad/s).
``<array>.readings``, ``<array>.valid``, ``<array>.actuator_field``, ``<array>.true_field``, ``<array>.sampled_pose``
    a sensor array's sampled readings (3 per sensor, T, sensor frame), validity flags (1 per
    sensor), the actuators' field at the sensors (3 per sensor, T), the noise-free field and the
    tracked magnet's pose at the last sample (6: p, m_hat).

``build_station`` returns a :class:`Station` record with the Diagram and the handles the
``add_*`` functions use (plant, robots, magnets, sources); ``make_station`` returns only the
Diagram.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Optional

import numpy as np
from pydrake.multibody.plant import AddMultibodyPlant, ExternallyAppliedSpatialForceMultiplexer
from pydrake.systems.framework import DiagramBuilder

from .. import scenario as sc
from ..models.field_sources import DipoleSource
from ..systems.magnetic_wrench import MagneticWrench, RobotMagnet, SourceBinding
from ..systems.robot_pose import RobotPoses
from ..systems.signals import FluidForces
from . import plant_content as pc
from .anatomy_contact import connect_anatomy_contact
from .errors import BuildError, EventLog
from .stages import mark_stage

__all__ = ["Station", "build_station", "make_station", "SENSOR_OUTPUTS"]

#: Output ports exported for every sensor array, as ``<array>.<port>``.
SENSOR_OUTPUTS = ("readings", "valid", "actuator_field", "true_field", "sampled_pose")


@dataclass
class Station:
    """The station Diagram and the handles a closed loop is built from."""

    scenario: sc.Scenario
    diagram: Any                     # the station (a Diagram); add it with builder.AddSystem(station.diagram)
    plant: Any
    scene_graph: Any
    robots: dict                     # capsule name -> CapsuleHandle
    rods: Any                        # builders.rods.RodSetup or None
    arms: dict                       # arm actuator name -> UR5Handle
    arm_q0: dict                     # arm actuator name -> initial joints (rad); updated by the allocation
    magnets: list                    # RobotMagnet of every robot magnet (the wrench's order)
    bindings: list                   # SourceBinding of every field source (the wrench's order)
    current_sources: dict            # coil actuator name -> CoilSetSource (field model)
    default_currents: dict           # coil actuator name -> the scenario's open-loop currents (A)
    wrench: MagneticWrench
    events: EventLog                 # build-time diagnostics
    env_setup: Any = None            # environment.EnvironmentSetup (an anatomy) or None
    fluid: Any = None                # FluidForces or None
    gravity_compensation: Any = None  # ArmGravityCompensation or None
    sensors: dict = field(default_factory=dict)  # array name -> sensor system
    tracked: dict = field(default_factory=dict)  # the estimator's array: {"array", "robot", "magnet"}
    robot_order: list = field(default_factory=list)  # capsule names in the order of robot_poses

    def input_port(self, name: str):
        """An exported input port of the station Diagram (after it was added to a builder)."""
        return self.diagram.GetInputPort(name)

    def output_port(self, name: str):
        """An exported output port of the station Diagram."""
        return self.diagram.GetOutputPort(name)

    def has_port(self, name: str) -> bool:
        return self.diagram.HasOutputPort(name) or self.diagram.HasInputPort(name)


def make_station(scenario: sc.Scenario, meshcat=None, *, prebuild_callback: Optional[Callable] = None):
    """The station Diagram of ``scenario`` (see the module docstring for its ports).

    ``meshcat``: accepted for symmetry with ``MakeHardwareStation``; the view is added on top by
    ``add_visualization`` (it draws the loop's signals too).  ``prebuild_callback(builder)`` is
    called with the station's own DiagramBuilder before it is built, to add or export more."""
    return build_station(scenario, meshcat, prebuild_callback=prebuild_callback).diagram


def build_station(scenario: sc.Scenario, meshcat=None, *, prebuild_callback: Optional[Callable] = None) -> Station:
    """:func:`make_station` with the handles (a :class:`Station`).  BuildError names the field."""
    from .field_sources import make_current_source

    s = scenario
    events = EventLog()
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(s.plant_config, builder)
    gravity = np.asarray(s.simulation.gravity, float)
    plant.mutable_gravity_field().set_gravity_vector(gravity)
    env_geometries = pc.add_floor(plant, s.environment)
    robots = pc.add_capsules(plant, s)
    rod_setup = pc.add_rods(plant, scene_graph, s)
    env_setup = pc.add_anatomy(plant, scene_graph, s, robots, rod_setup)
    if env_setup is not None:
        env_geometries = list(env_setup.geometry_ids)
        mark_stage("anatomy (mesh, contact geometry)")
    arms = pc.add_arms(plant, s)
    plant.Finalize()
    pc.keep_arms_off_the_anatomy(plant, scene_graph, arms, env_geometries)
    if rod_setup is not None:
        from . import rods

        rods.keep_arms_off_the_rods(rod_setup, plant, arms)
    mark_stage("plant (robots, arms, finalize)")

    # Field sources.
    bindings: list[SourceBinding] = []
    current_sources, default_currents = {}, {}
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
            default_currents[a.name] = np.asarray(a.currents, float) if a.currents else np.zeros(src.n_inputs)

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
    if env_setup is not None:
        connect_anatomy_contact(builder, env_setup.contact)

    station = Station(s, None, plant, scene_graph, robots, rod_setup, arms,
                      {n: np.radians(next(a for a in s.actuators if a.name == n).initial_joints_deg) for n in arms},
                      magnets, bindings, current_sources, default_currents, wrench, events, env_setup, fluid,
                      robot_order=list(robots))
    sensor_command_ports = _add_sensors(builder, station)
    _add_coils(builder, station, sensor_command_ports)
    _add_arm_drives(builder, station)
    _export_plant_ports(builder, station)
    if prebuild_callback is not None:
        prebuild_callback(builder)
    station.diagram = builder.Build()
    station.diagram.set_name("station")
    mark_stage("station (field sources, sensors, drives)")
    return station


def _connect_forces(builder, plant, ports):
    if len(ports) == 1:
        builder.Connect(ports[0], plant.get_applied_spatial_force_input_port())
        return
    mux = builder.AddSystem(ExternallyAppliedSpatialForceMultiplexer(len(ports)))
    mux.set_name("applied_force_multiplexer")
    for k, port in enumerate(ports):
        builder.Connect(port, mux.get_input_port(k))
    builder.Connect(mux.get_output_port(), plant.get_applied_spatial_force_input_port())


def _add_coils(builder, st: Station, sensor_command_ports: list) -> None:
    """Each coil actuator is a source system between its command and the field models: the
    currents it outputs (clipped to the coil limits, clipping reported) drive the wrench, the
    sensors and the log."""
    from ..systems.field_sources import ElectromagnetDrive, HelmholtzMaxwellDrive

    for name, src in st.current_sources.items():
        cfg = next(a for a in st.scenario.actuators if a.name == name)
        drive = HelmholtzMaxwellDrive if isinstance(cfg, sc.HelmholtzMaxwellCoils) else ElectromagnetDrive
        coil_sys = builder.AddSystem(drive(src))
        builder.ExportInput(coil_sys.GetInputPort("currents"), f"{name}.currents")
        coil_sys.set_name(name)
        applied = coil_sys.GetOutputPort("currents")
        builder.Connect(applied, st.wrench.get_command_input_port(name))
        for sensor in sensor_command_ports:
            builder.Connect(applied, sensor.get_command_input_port(name))
        builder.ExportOutput(applied, f"{name}.applied_currents")


def _add_arm_drives(builder, st: Station) -> None:
    """The UR5s' joint PD (in the plant) gets its desired state from ``<arm>.desired_state``, and a
    gravity feed-forward at the control rate (the arm controller's)."""
    if not st.arms:
        return
    from ..systems.gravity_compensation import ArmGravityCompensation

    period = 1.0 / st.scenario.simulation.control_rate
    grav = builder.AddSystem(ArmGravityCompensation(st.plant, list(st.arms.values()), period=period,
                                                    initial_positions=np.concatenate(list(st.arm_q0.values()))))
    grav.set_name("arm_gravity_compensation")
    st.gravity_compensation = grav
    for n, a in st.arms.items():
        builder.Connect(a.state_output_port(), grav.GetInputPort(f"{n}_state"))
        builder.Connect(grav.GetOutputPort(f"{n}_feedforward"), a.actuation_input_port())
        builder.ExportInput(a.desired_state_input_port(), f"{n}.desired_state")
        builder.ExportOutput(a.state_output_port(), f"{n}.state")


def _export_plant_ports(builder, st: Station) -> None:
    plant, sg = st.plant, st.scene_graph
    builder.ExportOutput(plant.get_body_poses_output_port(), "body_poses")
    builder.ExportOutput(plant.get_body_spatial_velocities_output_port(), "body_spatial_velocities")
    builder.ExportOutput(plant.get_state_output_port(), "state")
    builder.ExportOutput(plant.get_contact_results_output_port(), "contact_results")
    builder.ExportOutput(sg.get_query_output_port(), "query_object")
    if plant.deformable_model().num_bodies():  # FEM tissue (environment.model: deformable)
        builder.ExportOutput(plant.get_deformable_body_configuration_output_port(), "deformable_body_configuration")
    poses = builder.AddSystem(RobotPoses(list(st.robots.values())))
    poses.set_name("robot_poses")
    builder.Connect(plant.get_body_poses_output_port(), poses.get_input_port(0))
    builder.ExportOutput(poses.get_output_port(), "robot_poses")
    for g in ("magnet_field", "magnet_force", "magnet_torque"):
        builder.ExportOutput(st.wrench.GetOutputPort(g), g)
    if st.rods is not None:
        for n, h in st.rods.handles.items():
            builder.ExportInput(plant.get_desired_state_input_port(h.model_instance), f"{n}.desired_state")


# ---------------------------------------------------------------------------------------------
# Sensors
# ---------------------------------------------------------------------------------------------
def estimator_array(s: sc.Scenario):
    """The sensor array config the estimator reads (``estimator.sensors`` or the first), or None."""
    e = s.estimator
    if not s.sensors or isinstance(e, sc.PythonSystem):
        return None
    return next((c for c in s.sensors if c.name == e.sensors), None) if e.sensors else s.sensors[0]


def _tracked_magnet_name(s: sc.Scenario, st: Station) -> Optional[str]:
    """The wrench name of the magnet the estimator follows, or None (no estimator, or names that
    ``add_estimator`` reports)."""
    if isinstance(s.estimator, sc.PythonSystem) or s.estimator.kind == "none":
        return None
    robot = s.estimator.robot or s.robots[0].name
    if robot in st.robots:
        return robot
    rods = st.rods.handles if st.rods is not None else {}
    if robot not in rods:
        return None
    from .rods import tracked_magnet

    try:
        return f"{robot}.{tracked_magnet(st.plant, rods[robot])[0].name}"
    except ValueError as exc:
        raise BuildError(f"estimator.robot: {exc}") from None


def _add_sensors(builder, st: Station) -> list:
    """Every stationary sensor array, and the estimator's sensor carried by a capsule; returns
    the systems with actuator command inputs (connected by ``_add_coils``)."""
    from ..models.tracking.sensors import SensorArray
    from ..systems.sensor_array import MagneticSensorArray

    s = st.scenario
    names = [c.name for c in s.sensors]
    est_cfg = estimator_array(s) if getattr(s.estimator, "kind", "none") != "none" else None
    tracked = _tracked_magnet_name(s, st)
    mnames = [mg.name for mg in st.magnets]
    with_commands = []
    for i, cfg in enumerate(s.sensors):
        if cfg.layout == "on_robot":
            if cfg is est_cfg:
                _add_onboard_sensor(builder, st, i, cfg)
            continue
        kw = dict(noise_std=cfg.noise_std, bias=cfg.bias, sample_rate=cfg.sample_rate,
                  saturation=cfg.saturation or None, dead_sensors=tuple(cfg.dead_sensors),
                  seed=s.simulation.random_seed)
        try:
            if cfg.layout == "grid":
                arr = SensorArray.planar_grid(cfg.nx, cfg.ny, cfg.spacing, cfg.center[2], tuple(cfg.center[:2]), **kw)
            else:
                arr = SensorArray(positions=np.asarray(cfg.positions, float), **kw)
        except ValueError as exc:
            raise BuildError(f"sensors[{names.index(cfg.name)}]: {exc}") from None
        index = mnames.index(tracked) if (cfg is est_cfg and tracked in mnames) else None
        sensor = builder.AddSystem(MagneticSensorArray(arr, magnets=st.magnets, sources=st.bindings, name=cfg.name,
                                                       tracked_magnet=index))
        sensor.set_name(f"sensor_array_{cfg.name}")
        builder.Connect(st.plant.get_body_poses_output_port(), sensor.GetInputPort("body_poses"))
        _export_sensor(builder, sensor, cfg.name)
        st.sensors[cfg.name] = sensor
        with_commands.append(sensor)
        if index is not None:
            st.tracked = {"array": cfg.name, "magnet": tracked}
    return with_commands


def _add_onboard_sensor(builder, st: Station, i: int, cfg) -> None:
    """A tri-axis sensor in the tracked capsule reading stationary beacon coils excited one after
    another (``systems.onboard_tracking.OnboardMagneticSensor``)."""
    from pydrake.math import RollPitchYaw

    from ..systems.onboard_tracking import Mounting, OnboardMagneticSensor

    s = st.scenario
    robot = s.estimator.robot or s.robots[0].name
    if robot not in st.robots:
        raise BuildError(f"estimator.robot: an on_robot sensor is carried by a capsule; '{robot}' is not one of "
                         f"{list(st.robots)}")
    h = st.robots[robot]
    axes = np.asarray(cfg.beacon_axes, float)
    moments = cfg.beacon_moment * axes / np.linalg.norm(axes, axis=1, keepdims=True)
    heading_B = np.asarray(h.moment_B, float)
    heading_B = heading_B if np.linalg.norm(heading_B) > 0 else np.array([1.0, 0.0, 0.0])
    try:
        mounting = Mounting.make(cfg.mount_offset, RollPitchYaw(np.radians(cfg.mount_rpy_deg)).ToRotationMatrix().matrix(),
                                 heading_B)
        sensor = OnboardMagneticSensor(h.body.index(), np.asarray(cfg.beacon_positions, float), moments,
                                       mounting=mounting, noise_std=cfg.noise_std, bias=cfg.bias or None,
                                       sample_rate=cfg.sample_rate, saturation=cfg.saturation or None,
                                       dead_channels=tuple(cfg.dead_sensors), seed=s.simulation.random_seed,
                                       name=f"onboard_sensor_{cfg.name}")
    except ValueError as exc:
        raise BuildError(f"sensors[{i}]: {exc}") from None
    sensor = builder.AddSystem(sensor)
    builder.Connect(st.plant.get_body_poses_output_port(), sensor.GetInputPort("body_poses"))
    _export_sensor(builder, sensor, cfg.name)
    st.sensors[cfg.name] = sensor
    st.tracked = {"array": cfg.name, "magnet": robot, "onboard": True, "mounting": mounting}


def _export_sensor(builder, sensor, name: str) -> None:
    for port in SENSOR_OUTPUTS:
        builder.ExportOutput(sensor.GetOutputPort(port), f"{name}.{port}")

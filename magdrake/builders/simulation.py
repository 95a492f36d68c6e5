"""A scenario's whole diagram: the station with its closed loop, logging and view.

``build_simulation(scenario, out_dir, meshcat)`` composes the ``add_*`` functions of this package
on one ``DiagramBuilder``::

    station = build_station(scenario)                     # plant, sources, wrench, sensors
    builder.AddSystem(station.diagram)
    add_trajectories -> add_estimator -> add_capsule_controller (+ allocation) -> add_rod_control
    add_open_loop_commands, add_arm_holds                 # what the loop leaves unconnected
    add_contact_monitor, add_logging, add_visualization

Signal flow (capsule_pid with arm-held magnets)::

    DesiredPoseSource -> CapsulePositionController -> PermanentMagnetAllocation -> station <arm>.desired_state
    station body_poses -> RobotPoses (poses) --------^       station magnet_* -> CsvLogger

Write your own composition the same way to replace any part (examples/custom_controller.py).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from .. import scenario as sc
from ..plant.capsule import pose_to_transform
from ..systems.csv_logger import CsvLogger
from ..systems.events import leaf_systems
from ..systems.magnetic_wrench import MagneticWrench
from .capsule_control import add_capsule_controller
from .errors import BuildError, EventLog
from .estimation import add_estimator
from .logging import add_contact_monitor, add_logging
from .stages import mark_stage
from .station import Station, build_station
from .trajectories import add_trajectories

__all__ = ["Simulation", "build_simulation", "set_initial_conditions", "check_build", "add_open_loop_commands",
           "add_arm_holds", "add_rod_control", "count_leaf_systems"]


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
    station: Station | None = None


def add_open_loop_commands(builder, station: Station, command_ports: dict) -> dict:
    """Connect every coil actuator's ``<coil>.currents`` input: to ``command_ports[name]`` when
    the loop drives it, else to a constant source of the scenario's ``currents`` (open loop).
    Returns name -> the port that feeds it."""
    fed = {}
    for name, u in station.default_currents.items():
        port = command_ports.get(name)
        if port is None:
            src = builder.AddSystem(ConstantVectorSource(u))
            src.set_name(f"{name}_open_loop_command")
            port = src.get_output_port()
        builder.Connect(port, station.input_port(f"{name}.currents"))
        fed[name] = port
    return fed


def add_arm_holds(builder, station: Station, arm_command_ports: dict) -> None:
    """Connect every arm's ``<arm>.desired_state``: to the loop's port, else hold the arm at its
    initial joints (``station.arm_q0``, after the initial allocation)."""
    for n in station.arms:
        port = arm_command_ports.get(n)
        if port is None:
            hold = builder.AddSystem(ConstantVectorSource(np.concatenate([station.arm_q0[n], np.zeros(6)])))
            hold.set_name(f"{n}_hold")
            port = hold.get_output_port()
        builder.Connect(port, station.input_port(f"{n}.desired_state"))


def add_rod_control(builder, station: Station, scenario: sc.Scenario, *, out_dir=None, meshcat=None):
    """The continuum robots' input device or path follower, insertion drive, steering controller
    and allocation, and their logged signals (``builders.rods.connect_rods``); None without rods."""
    if station.rods is None:
        return None
    from . import rods

    try:
        return rods.connect_rods(builder, station, scenario, out_dir=None if out_dir is None else Path(out_dir),
                                        meshcat=meshcat)
    except ValueError as exc:
        if isinstance(exc, BuildError):
            raise
        raise BuildError(str(exc)) from None


def build_simulation(scenario: sc.Scenario, out_dir: Path | None, meshcat=None, live_plots=None) -> Simulation:
    """The diagram of ``scenario``; files (timeseries.csv, commands.csv) go into ``out_dir``
    (None: nowhere).  BuildError names the field of a setting that cannot be built.  With a
    ``meshcat``, ``live_plots`` (a ``magdrake.live_plots.LivePlotServer``) gets the live plot rows."""
    s = scenario
    station = build_station(s, meshcat)
    builder = DiagramBuilder()
    builder.AddSystem(station.diagram)
    trajectories, desired_ports = add_trajectories(builder, station, s)
    tracking = add_estimator(builder, station, s)
    loop = add_capsule_controller(builder, station, s, trajectories=trajectories, desired_ports=desired_ports,
                                  tracking=tracking)
    rod_wiring = add_rod_control(builder, station, s, out_dir=out_dir, meshcat=meshcat)
    mark_stage("control loop (trajectories, estimator, controller" + (", rod statics tables)" if rod_wiring else ")"))
    command_ports = dict(loop.command_ports)
    arm_command_ports = dict(loop.arm_command_ports)
    for name, port in loop.station_inputs.items():  # plug-ins' outputs named like station inputs
        target, _, what = name.rpartition(".")
        if what == "currents":
            command_ports[target] = port
        elif target in station.arms:
            arm_command_ports[target] = port
        else:
            raise BuildError(f"controller: output '{name}' would drive a continuum robot, which rod_control drives")
    if rod_wiring is not None:
        for name, port in rod_wiring.command_ports.items():
            if name in command_ports:
                raise BuildError(f"actuators: '{name}' is driven by both the capsule and the rod controller")
            command_ports[name] = port
        arm_command_ports.update(rod_wiring.arm_command_ports)
    add_open_loop_commands(builder, station, command_ports)
    add_arm_holds(builder, station, arm_command_ports)
    monitor = add_contact_monitor(builder, station)
    logger, signals = add_logging(builder, station, out_dir=out_dir, desired_ports=desired_ports, tracking=tracking,
                                  loop=loop, rod_wiring=rod_wiring, contact_monitor=monitor)
    handles: dict = {"fluid": station.fluid, "signals": signals, "station": station}
    for key, value in (("controller", loop.controller), ("allocation", loop.allocation),
                       ("current_allocation", loop.current_allocation), ("rods", rod_wiring),
                       ("environment", station.env_setup), ("contact_monitor", monitor)):
        if value is not None:
            handles[key] = value
    if meshcat is not None:
        handles["viz"] = _add_view(builder, station, s, meshcat, trajectories, tracking, out_dir,
                                   live_plots=live_plots, logger=logger)
    diagram = builder.Build()
    diagram.set_name(s.name)
    mark_stage("diagram (logging, view, build)")
    return Simulation(s, diagram, station.plant, station.scene_graph, station.robots, station.wrench, logger,
                      station.events, trajectories, station.arms, station.arm_q0, handles, station)


def _add_view(builder, station: Station, s, meshcat, trajectories, tracking, out_dir, live_plots=None, logger=None):
    from ..systems.visualization import VisualizationPorts, add_visualization

    tissue = getattr(station.env_setup, "tissue", None)  # FEM tissue (environment.model: deformable)
    ports = VisualizationPorts(
        station.output_port("body_poses"), station.output_port("query_object"), station.output_port("contact_results"),
        {g: station.output_port(g) for g in ("magnet_force", "magnet_torque", "magnet_field")},
        {n: station.output_port(f"{n}.applied_currents") for n in station.current_sources})
    return add_visualization(builder, station.plant, station.scene_graph, meshcat, scenario=s, wrench=station.wrench,
                             bindings=station.bindings, trajectories=trajectories, robots=station.robots,
                             out_dir=out_dir, events=station.events,
                             sensors=tracking["array"] if tracking is not None else None,
                             estimates={tracking["robot"]: tracking["estimator"].GetOutputPort("poses")}
                             if tracking is not None else None, ports=ports, live_plots=live_plots, logger=logger,
                             tissue=(tissue, station.output_port("deformable_body_configuration"))
                             if tissue is not None else None)


def set_initial_conditions(sim: Simulation, root_context) -> None:
    """Capsule poses, arm joints (the initial allocation), rods and sheath locks in ``root_context``."""
    plant_context = sim.plant.GetMyMutableContextFromRoot(root_context)
    for h in sim.robots.values():
        sim.plant.SetFreeBodyPose(plant_context, h.body, pose_to_transform(h.config.initial_pose))
    for n, a in sim.arms.items():
        a.set_positions(plant_context, sim.arm_q0[n])
    grav = sim.station.gravity_compensation if sim.station is not None else None
    if grav is not None:  # the feed-forward held until its first update: at the arms' start
        grav.set_initial_positions(grav.GetMyMutableContextFromRoot(root_context),
                                   np.concatenate([sim.arm_q0[n] for n in sim.arms]))
    if "rods" in sim.handles:
        from . import rods

        rods.set_rod_initial_conditions(sim, plant_context)
    env = sim.handles.get("environment")
    if env is not None:
        env.lock_sheaths(plant_context)


def count_leaf_systems(diagram) -> int:
    """Leaf systems of ``diagram``, counting inside its sub-diagrams (the station)."""
    return sum(1 for _ in leaf_systems(diagram))


def _describe_failure(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    text = text if len(text) <= 400 else text[:400] + "..."
    return f"{type(exc).__name__}: {text}" if not isinstance(exc, ValueError) else text


def check_build(scenario: sc.Scenario, meshcat=None) -> dict:
    """Build ``scenario`` without a results folder, set its initial conditions and evaluate its
    initial state once (the simulator's initialisation: every logged signal at t = 0, the
    magnetic wrench, the sensors and estimators), without simulating.

    Raises BuildError naming the field where the builder knows it; a failure of the initial
    evaluation (e.g. a singular field) is a BuildError too.  Returns a summary: ``systems``
    (leaf systems), ``positions`` and ``velocities`` of the plant, ``build_time_s``.
    """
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
        # (an allocation's errors are NaN before its first step: no target yet)
        physical = [k for k, c in enumerate(cols) if (c.endswith(("_T", "_N", "_Nm")) and not c.endswith("_error_N"))
                    or c.endswith(("x_m", "y_m", "z_m"))
                    and ".estimated_" not in c and ".sampled_" not in c and ".desired_" not in c]
        if len(data):
            bad = [cols[k] for k in physical if not np.isfinite(data[-1, k])]
            if bad:
                raise BuildError(f"the initial state evaluates to non-finite values ({', '.join(bad[:6])}"
                                 f"{', ...' if len(bad) > 6 else ''}): a source or sensor at a magnet's position?")
        return {"systems": count_leaf_systems(sim.diagram), "positions": sim.plant.num_positions(),
                "velocities": sim.plant.num_velocities(), "build_time_s": time.perf_counter() - t0}
    finally:
        if sim is not None:
            sim.logger.close()
            rods = sim.handles.get("rods")
            recorder = getattr(rods, "recorder", None)
            if recorder is not None and hasattr(recorder, "close"):
                recorder.close()

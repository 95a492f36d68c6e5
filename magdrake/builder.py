"""Build the Drake diagram of a scenario: plant, field sources, wrench, commands, logging.

``build_simulation(scenario, out_dir)`` returns a :class:`Simulation` holding the diagram and
named handles (plant, robots, the ``MagneticWrench`` system, the logger and the run's event
list), in the style of Drake's examples: a builder function takes a scenario and returns the
diagram plus handles.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pydrake.geometry import HalfSpace
from pydrake.math import RigidTransform
from pydrake.multibody.plant import (
    AddMultibodyPlant,
    CoulombFriction,
    ExternallyAppliedSpatialForceMultiplexer,
    MultibodyPlantConfig,
)
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from . import scenario as sc
from .models.field_sources import DipoleSource
from .plant.capsule import CapsuleHandle, add_capsule, contact_properties, pose_to_transform
from .systems.csv_logger import CsvLogger
from .systems.magnetic_wrench import MagneticWrench, RobotMagnet, SourceBinding
from .systems.signals import CapsuleStateSignals, FluidForces


class BuildError(ValueError):
    """The scenario is valid YAML but cannot be built (names the field)."""


@dataclass
class Event:
    time: float
    kind: str
    detail: str

    def as_dict(self):
        return {"time": self.time, "kind": self.kind, "detail": self.detail}


@dataclass
class EventLog:
    """Warnings raised while running (saturation, singularity, workspace exit, ...)."""

    events: list = field(default_factory=list)
    _seen: set = field(default_factory=set)

    def add(self, time: float, kind: str, detail: str, once_key: str | None = None):
        if once_key is not None:
            if once_key in self._seen:
                return
            self._seen.add(once_key)
        self.events.append(Event(float(time), kind, detail))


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
    desired: dict = field(default_factory=dict)   # robot name -> (p_des, heading_des) or None
    handles: dict = field(default_factory=dict)


def _unit(v, what: str) -> np.ndarray:
    v = np.asarray(v, float)
    n = np.linalg.norm(v)
    if not n > 0:
        raise BuildError(f"{what}: must be a non-zero vector, got {v.tolist()}")
    return v / n


def _add_environment(plant, env: sc.EnvironmentConfig):
    if env.anatomy == "none":
        return
    if env.anatomy == "floor":
        X = pose_to_transform(env.pose)
        props = contact_properties(env.contact_stiffness, env.hunt_crossley_dissipation, env.friction)
        plant.RegisterCollisionGeometry(plant.world_body(), X, HalfSpace(), "floor", props)
        plant.RegisterVisualGeometry(plant.world_body(), X, HalfSpace(), "floor_visual",
                                     np.array([0.8, 0.6, 0.6, 0.3]))
        return
    raise BuildError(f"environment.anatomy: '{env.anatomy}' is not available yet "
                     "(supported: 'none', 'floor')")


def _make_source(i: int, a) -> tuple[list[SourceBinding], np.ndarray | None]:
    """Field source(s) of actuator config ``a`` and its open-loop command (or None)."""
    if isinstance(a, sc.FixedPermanentMagnet):
        return [SourceBinding(DipoleSource(name=a.name, moment_S=np.asarray(a.moment, float),
                                           position=np.asarray(a.position, float)))], None
    from .models.actuators import make_current_source  # coil models (electromagnets, pairs)

    src = make_current_source(a, f"actuators[{i}]")
    u = np.asarray(a.currents, float) if a.currents else np.zeros(src.n_inputs)
    return [SourceBinding(src)], u


def build_simulation(scenario: sc.Scenario, out_dir: Path, meshcat=None) -> Simulation:
    s = scenario
    events = EventLog()
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(
        MultibodyPlantConfig(time_step=s.simulation.time_step, discrete_contact_approximation="sap"),
        builder)
    plant.mutable_gravity_field().set_gravity_vector(np.asarray(s.simulation.gravity, float))
    _add_environment(plant, s.environment)

    robots: dict[str, CapsuleHandle] = {}
    for r in s.robots:
        if isinstance(r, sc.CapsuleRobot):
            robots[r.name] = add_capsule(plant, r, friction=s.environment.friction,
                                         stiffness=s.environment.contact_stiffness,
                                         dissipation=s.environment.hunt_crossley_dissipation)
    plant.Finalize()

    bindings: list[SourceBinding] = []
    commands: dict[str, np.ndarray] = {}
    for i, a in enumerate(s.actuators):
        b, u = _make_source(i, a)
        bindings += b
        if u is not None:
            commands[b[0].source.name] = u
    magnets = [RobotMagnet(name, h.body.index(), h.moment_B) for name, h in robots.items()]
    wrench = builder.AddSystem(MagneticWrench(magnets, bindings))
    wrench.set_name("magnetic_wrench")
    builder.Connect(plant.get_body_poses_output_port(), wrench.get_input_port(0))
    command_ports = {}
    for name, u in commands.items():
        src = builder.AddSystem(ConstantVectorSource(u))
        src.set_name(f"{name}_open_loop_command")
        command_ports[name] = src.get_output_port()
        builder.Connect(command_ports[name], wrench.get_command_input_port(name))

    force_inputs = [wrench.GetOutputPort("spatial_forces")]
    fluid = None
    capsules = [h for h in robots.values()]
    if any(h.config.drag_linear or h.config.drag_quadratic or h.config.angular_drag or h.config.buoyancy
           for h in capsules):
        fluid = builder.AddSystem(FluidForces(capsules, gravity=np.asarray(s.simulation.gravity, float),
                                              fluid_density=s.environment.fluid_density))
        builder.Connect(plant.get_body_poses_output_port(), fluid.GetInputPort("body_poses"))
        builder.Connect(plant.get_body_spatial_velocities_output_port(), fluid.GetInputPort("body_velocities"))
        force_inputs.append(fluid.GetOutputPort("spatial_forces"))
    if len(force_inputs) == 1:
        builder.Connect(force_inputs[0], plant.get_applied_spatial_force_input_port())
    else:
        mux = builder.AddSystem(ExternallyAppliedSpatialForceMultiplexer(len(force_inputs)))
        for k, port in enumerate(force_inputs):
            builder.Connect(port, mux.get_input_port(k))
        builder.Connect(mux.get_output_port(), plant.get_applied_spatial_force_input_port())

    # Desired poses (trajectory).  "hold": the first waypoint (or the initial position) and the
    # first heading (or the initial magnet direction).
    desired: dict = {name: None for name in robots}
    for i, t in enumerate(s.trajectories):
        name = t.robot or s.robots[0].name
        h = robots[name]
        if t.kind != "hold":
            raise BuildError(f"trajectories[{i}].kind: '{t.kind}' is not available yet (supported: 'hold')")
        X0 = pose_to_transform(h.config.initial_pose)
        p_des = np.asarray(t.waypoints[0], float) if t.waypoints else X0.translation()
        d_des = (_unit(t.headings[0], f"trajectories[{i}].headings[0]") if t.headings
                 else X0.rotation().matrix() @ _unit(h.moment_B, f"robots.{name}.magnet_axis"))
        desired[name] = (p_des, d_des)

    # Signals and logging.
    signals = builder.AddSystem(CapsuleStateSignals(list(robots.values()), desired))
    builder.Connect(plant.get_body_poses_output_port(), signals.GetInputPort("body_poses"))
    builder.Connect(plant.get_body_spatial_velocities_output_port(), signals.GetInputPort("body_velocities"))
    groups = [("robot_state", signals.columns)]
    mnames = [m.name for m in magnets]
    groups.append(("magnet_field", [f"{n}.field_{c}_T" for n in mnames for c in "xyz"]))
    groups.append(("magnet_force", [f"{n}.force_{c}_N" for n in mnames for c in "xyz"]))
    groups.append(("magnet_torque", [f"{n}.torque_{c}_Nm" for n in mnames for c in "xyz"]))
    cmd_groups = []
    for name, u in commands.items():
        src = next(b.source for b in bindings if b.source.name == name)
        names = list(getattr(src, "input_names", ())) or [f"u{j}" for j in range(src.n_inputs)]
        cmd_groups.append((name, [f"{name}.{n}_A" for n in names]))
    logger = builder.AddSystem(CsvLogger(Path(out_dir) / "timeseries.csv", groups + cmd_groups,
                                         s.simulation.log_rate))
    logger.set_name("csv_logger")
    builder.Connect(signals.GetOutputPort("signals"), logger.GetInputPort("robot_state"))
    for g in ("magnet_field", "magnet_force", "magnet_torque"):
        builder.Connect(wrench.GetOutputPort(g), logger.GetInputPort(g))
    for name, _ in cmd_groups:
        builder.Connect(command_ports[name], logger.GetInputPort(name))

    if meshcat is not None:
        from pydrake.visualization import AddDefaultVisualization
        AddDefaultVisualization(builder, meshcat=meshcat)

    diagram = builder.Build()
    diagram.set_name(s.name)
    return Simulation(s, diagram, plant, scene_graph, robots, wrench, logger, events, desired,
                      handles={"signals": signals, "fluid": fluid})


def set_initial_conditions(sim: Simulation, root_context) -> None:
    plant_context = sim.plant.GetMyMutableContextFromRoot(root_context)
    for h in sim.robots.values():
        sim.plant.SetFreeBodyPose(plant_context, h.body, pose_to_transform(h.config.initial_pose))

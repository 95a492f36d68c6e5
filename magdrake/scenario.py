"""Scenario files: a typed dataclass tree loaded with Drake's ``yaml_load_typed``.

A scenario describes one simulation: ``simulation`` (duration, rates, seed, gravity), Drake's
own ``simulator_config`` (``SimulatorConfig``: real-time pace), ``plant_config``
(``MultibodyPlantConfig``: time step, contact approximation) and ``visualization``
(``VisualizationConfig``: the Meshcat view), ``environment`` (anatomy, rigid or soft, material, friction), ``robots`` (a list of tagged
variants), ``actuators`` (a list of tagged variants), ``sensors``, ``trajectory``,
``controller``, ``estimator`` and ``outputs``.  Every number is SI unless the field name says
otherwise (``*_deg`` fields are degrees, the only user-interface unit we accept).

Fields carry ``metadata`` with ``unit``, ``min``/``max`` (inclusive) or ``gt``/``lt``
(exclusive), ``why`` (the reason of the range), ``choices``, ``max_items`` and ``text`` (see
:mod:`magdrake.config_fields`); :func:`magdrake.scenario_io.load_scenario` checks them and
reports errors by dotted path (``robots[0].mass``) and file.  Every number has a lower and an
upper bound: the ranges are generous for research use and exclude only values that cannot be
meant (a 1e-9 s time step, a 1e-12 kg capsule, 2^80 turns).

The sections live in their own modules (:mod:`magdrake.environment_config`,
:mod:`magdrake.robot_config`, :mod:`magdrake.actuator_config`, :mod:`magdrake.tracking_config`,
:mod:`magdrake.rod_config`, :mod:`magdrake.drake_config`) and are re-exported here.

Later capabilities extend the tree by adding fields with defaults or new tagged variants to
the ``Union`` lists, so existing scenario files keep loading.
"""


import dataclasses as dc
from dataclasses import dataclass, field
from typing import List, Optional, Union

from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.analysis import SimulatorConfig
from pydrake.visualization import VisualizationConfig

from .config_fields import DIRECTION, POSITION
from .config_fields import config_field as _f
from .rod_config import RodControlConfig
from .pose_config import Pose
from .environment_config import DeformableConfig, EnvironmentConfig
from .robot_config import CapsuleRobot, RodMagnet, ContinuumRobot, RobotConfig
from .actuator_config import (ActuatorConfig, CoilConfig, ElectromagnetArray, FixedPermanentMagnet,
                              HelmholtzMaxwellCoils, RobotArmMagnet)
from .tracking_config import SensorArrayConfig, EstimatorConfig
from .drake_config import (DRAKE_CONFIG_FIELDS, MOVED_FIELDS, SAP_APPROXIMATIONS, default_plant_config,
                           default_simulator_config, default_visualization_config)

#: The config tree: the sections in their own modules, re-exported here.
__all__ = ['Pose', 'DeformableConfig', 'EnvironmentConfig', 'CapsuleRobot', 'RodMagnet', 'ContinuumRobot',
           'RobotConfig', 'CoilConfig', 'ElectromagnetArray', 'HelmholtzMaxwellCoils', 'FixedPermanentMagnet',
           'RobotArmMagnet', 'ActuatorConfig', 'SensorArrayConfig', 'EstimatorConfig', 'DRAKE_CONFIG_FIELDS',
           'MOVED_FIELDS', 'SAP_APPROXIMATIONS', 'default_plant_config', 'default_simulator_config',
           'default_visualization_config', 'SimulationConfig', 'TrajectoryConfig', 'PythonSystem',
           'ControllerConfig', 'OutputsConfig', 'MetricsConfig', 'Scenario', 'field_metadata']


@dataclass
class SimulationConfig:
    """The run: duration, rates, seed, gravity, workspace.  The plant step, the contact
    approximation and the real-time pace are Drake's own configs at the top level of the scenario
    (``plant_config``, ``simulator_config``: see :data:`DRAKE_CONFIG_FIELDS`)."""

    duration: float = _f(5.0, "s", "simulated time (at most 10 million time steps, 2 million log rows)", gt=0.0, max=1e4,
                         why="up to 2.8 h of simulated time, longer than any procedure")
    control_rate: float = _f(50.0, "Hz", "controller and allocation update rate (at most 1 / plant_config.time_step)",
                             gt=0.0, min=0.01, max=1e5, why="no faster than the plant step")
    log_rate: float = _f(100.0, "Hz", "rate of rows written to timeseries.csv", gt=0.0, min=0.01, max=1e4,
                         why="10 kHz logging already writes a row every 0.1 ms")
    random_seed: int = _f(0, "", "seed for every random generator of the run", min=0, max=2**32 - 1,
                          why="a 32-bit unsigned seed")
    gravity: List[float] = _f([0.0, 0.0, -9.81], "m/s^2", "gravity vector in world", length=3, min=-100.0,
                              max=100.0, why="within 10 g")
    workspace_radius: float = _f(2.0, "m", "a robot farther than this from the world origin is reported as leaving the workspace",
                                 gt=0.0, min=1e-3, max=100.0, why="1 mm to 100 m")


@dataclass
class TrajectoryConfig:
    """Desired pose of one robot over time (paper section II.B.1)."""

    robot: str = _f("", "", "robot that follows it ('' = the first robot)", max_len=64)
    kind: str = _f("hold", "", "desired-pose generator",
                   choices=["hold", "waypoints", "square", "square_wave", "raster"])
    waypoints: list[list[float]] = _f([], "m", "waypoint positions (waypoints kind; hold: the first)",
                                      max_items=100_000, **POSITION)
    headings: list[list[float]] = _f([], "", "desired heading per waypoint, or one for all", max_items=100_000,
                                     **DIRECTION)
    heading_mode: str = _f("interpolate", "", "how headings vary along the path",
                           choices=["interpolate", "segment", "path_tangent"])
    degree: int = _f(1, "", "B-spline degree through the waypoints (1 keeps corners)", min=1, max=5,
                     why="the B-spline degrees implemented")
    center: List[float] = _f([0.0, 0.0, 0.0], "m", "centre of a square or raster preset", length=3, **POSITION)
    side: float = _f(0.02, "m", "square side / raster width", gt=0.0, min=1e-6, max=10.0,
                     why="from 1 um to the 10 m room")
    height: float = _f(0.02, "m", "raster height", gt=0.0, min=1e-6, max=10.0, why="as side")
    lines: int = _f(4, "", "raster line count", min=2, max=10_000, why="a raster of at most 10 000 lines")
    periods: int = _f(2, "", "square-wave periods", min=1, max=10_000, why="at most 10 000 periods")
    speed: float = _f(0.005, "m/s", "constant path speed", gt=0.0, min=1e-7, max=10.0,
                      why="from 0.1 um/s to 10 m/s")
    start_time: float = _f(0.0, "s", "time the motion starts", min=0.0, max=1e4, why="within the duration range")


@dataclass
class PythonSystem:
    """Your own LeafSystem in place of a built-in part (a plug-in).

    ``factory`` names a function, ``"package.module:function"`` or ``"path/to/file.py:function"``
    (relative to the current folder), called as ``factory(station, scenario, **params)`` that
    returns a LeafSystem with the port contract of the part it replaces (``controller``,
    ``estimator``, a ``trajectories`` entry or ``allocation``; see docs/architecture.md).  Its
    input ports are connected by name; ``magdrake check`` reports a missing port or a wrong size.
    """

    factory: str = _f("", "", "'package.module:function' or 'file.py:function' returning a LeafSystem",
                      max_len=512)
    robot: str = _f("", "", "the robot it serves ('' = the first): a trajectory's or an estimator's robot",
                    max_len=64)
    params: str = _f("{}", "", "keyword arguments of the factory: a mapping of numbers, strings, booleans and "
                     "lists of them", yaml_mapping=True, max_len=100_000)


@dataclass
class ControllerConfig:
    """Motion control and actuator allocation (paper section III.C)."""

    kind: str = _f("none", "", "controller", choices=["none", "capsule_pid", "rolling"])
    kp: List[float] = _f([0.4, 0.4, 0.4], "N/m", "position PID proportional gain per axis", length=3, min=0.0,
                         max=1e6, why="gram-scale capsules use ~0.1-10 N/m")
    ki: List[float] = _f([0.0, 0.0, 0.0], "N/(m*s)", "position PID integral gain per axis", length=3, min=0.0,
                         max=1e6, why="as kp")
    kd: List[float] = _f([0.05, 0.05, 0.05], "N*s/m", "position PID derivative gain per axis", length=3, min=0.0,
                         max=1e6, why="as kp")
    max_force: float = _f(0.5, "N", "clamp of the desired force norm", gt=0.0, max=1e3,
                          why="magnetic forces on capsules are below 1 N")
    gravity_feedforward: bool = _f(True, "", "add weight minus buoyancy to the desired force")
    force_offset: List[float] = _f([0.0, 0.0, 0.0], "N",
                                   "constant force added to the desired force (e.g. a preload holding a capsule against a wall)",
                                   length=3, min=-1e3, max=1e3, why="as max_force")
    orientation: str = _f("open_loop", "", "heading control", choices=["open_loop", "pid"])
    field_magnitude: float = _f(0.005, "T", "field magnitude requested from electromagnets (open-loop heading)", gt=0.0,
                                max=10.0, why="navigation systems give 1-100 mT; 10 T is beyond any magnet")
    heading_target: str = _f("direction", "", "arm-magnet allocation of the open-loop heading: the field direction "
                             "only (eq. 27) or a field vector of field_magnitude", choices=["direction", "field"])
    damping: float = _f(0.05, "", "maximum damping of the damped least-squares arm allocation", min=0.0, max=100.0,
                        why="a regularisation weight, typically 0.01-1")
    max_joint_speed: float = _f(1.0, "rad/s", "joint increment limit of the allocation per second", gt=0.0,
                                max=100.0, why="the UR5's joints turn at most ~3 rad/s")
    manipulability_threshold: float = _f(1e-3, "m^3", "arm manipulability below which a singularity event is raised",
                                         min=0.0, max=1.0, why="the UR5's manipulability is below 0.1 m^3")
    posture_gain: float = _f(0.0, "", "per-step pull of the arms towards their initial joints in the task null space",
                             min=0.0, max=1.0, why="a fraction per step")
    min_magnet_distance: float = _f(0.0, "m", "arm-held magnets closer than this are pushed apart by the allocation "
                                    "(keeps the arms' wrists from colliding; 0: off)", min=0.0, max=5.0,
                                    why="within the arms' reach")
    allocation_iterations: int = _f(1, "", "allocation iterations per control step", min=1, max=50,
                                    why="each iteration is a solve per control step")
    rolling_frequency: float = _f(1.0, "Hz", "rotating-field frequency (rolling kind)", gt=0.0, min=1e-3, max=1e3,
                                  why="rolling capsules turn at ~0.1-10 Hz")


@dataclass
class OutputsConfig:
    meshcat: bool = _f(False, "", "serve a live Meshcat view")
    replay: bool = _f(False, "", "save replay.html (needs visualisation)")
    plots: bool = _f(False, "", "write PNG plots into plots/")


@dataclass
class MetricsConfig:
    """How ``metrics.json`` scores the run (``magdrake.analysis.metrics.settle_window``)."""

    settle_time_s: float = _f(-1.0, "s", "max errors (position_max_m, orientation_max_deg) are taken from this time "
                              "on (a start-up transient is not a tracking error); -1: auto = the trajectory's "
                              "start_time (the hold at its first waypoint) or, with none, 0",
                              min=-1.0, max=1e4, why="-1 (auto) or a time within the duration range")


@dataclass
class Scenario:
    name: str = _f("unnamed", "", "scenario name, also the default results folder name: letters, digits, "
                   "'_', '-', '+', '.'", text="folder", max_len=100)
    description: str = _f("", "", "one line shown by 'magdrake list'", max_len=1000)
    simulation: SimulationConfig = field(default_factory=SimulationConfig)
    simulator_config: SimulatorConfig = field(default_factory=default_simulator_config, metadata=dict(
        doc="Drake's SimulatorConfig, applied with ApplySimulatorConfig (target_realtime_rate paces the run)"))
    plant_config: MultibodyPlantConfig = field(default_factory=default_plant_config, metadata=dict(
        doc="Drake's MultibodyPlantConfig of the plant (time_step, discrete_contact_approximation, ...)"))
    visualization: VisualizationConfig = field(default_factory=default_visualization_config, metadata=dict(
        doc="Drake's VisualizationConfig of the Meshcat view (publish_period, publish_proximity, ...)"))
    environment: EnvironmentConfig = field(default_factory=EnvironmentConfig)
    robots: List[RobotConfig] = _f([], "", "the robots (at least one, unless an anatomy is simulated alone)",
                                   max_items=32)
    actuators: List[ActuatorConfig] = _f([], "", "the magnetic actuators", max_items=32)
    sensors: List[SensorArrayConfig] = _f([], "", "magnetometer arrays", max_items=32)
    trajectories: List[Union[TrajectoryConfig, PythonSystem]] = _f(
        [], "", "desired poses, one per robot at most (or !PythonSystem plug-ins)", max_items=32)
    controller: Union[ControllerConfig, PythonSystem] = field(default_factory=ControllerConfig, metadata=dict(
        doc="the capsule controller and its allocation, or a !PythonSystem plug-in"))
    allocation: Optional[PythonSystem] = field(default=None, metadata=dict(
        doc="a !PythonSystem plug-in in place of the controller's built-in allocation (none: built in)"))
    rod_control: RodControlConfig = field(default_factory=RodControlConfig)
    estimator: Union[EstimatorConfig, PythonSystem] = field(default_factory=EstimatorConfig, metadata=dict(
        doc="the pose estimator, or a !PythonSystem plug-in"))
    outputs: OutputsConfig = field(default_factory=OutputsConfig)
    metrics: MetricsConfig = field(default_factory=MetricsConfig)


def field_metadata(cls, name: str) -> dict:
    """The validation metadata of field ``name`` of ``cls`` (a dataclass or one of Drake's config
    classes of :data:`DRAKE_CONFIG_FIELDS`)."""
    if cls in DRAKE_CONFIG_FIELDS:
        return dict(DRAKE_CONFIG_FIELDS[cls][name])
    for f in dc.fields(cls):
        if f.name == name:
            return dict(f.metadata)
    raise KeyError(name)

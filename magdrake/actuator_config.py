"""The scenario's ``actuators``: coils, electromagnet arrays, fixed and arm-held permanent magnets
(tagged variants of :data:`ActuatorConfig`; config layer)."""

from dataclasses import dataclass, field
from typing import List, Union

from .config_fields import DIRECTION, NAME, POSITION
from .config_fields import config_field as _f
from .pose_config import Pose

__all__ = ['CoilConfig', 'ElectromagnetArray', 'HelmholtzMaxwellCoils', 'FixedPermanentMagnet', 'RobotArmMagnet', 'ActuatorConfig']

@dataclass
class CoilConfig:
    """One electromagnet: a coil of ``turns`` loops of ``radius``, optionally a stack of ``length``."""

    name: str = _f("coil", "", "coil name", **NAME)
    center: List[float] = _f([0.0, 0.0, 0.0], "m", "coil centre in world", length=3, **POSITION)
    axis: List[float] = _f([0.0, 0.0, 1.0], "", "coil axis (right-hand rule with positive current)", length=3,
                           **DIRECTION)
    radius: float = _f(0.05, "m", "mean winding radius", gt=0.0, min=1e-4, max=5.0,
                       why="from a 0.1 mm micro-coil to a 5 m room-sized coil")
    turns: int = _f(100, "", "number of turns", min=1, max=100_000,
                    why="100 000 turns is already kilometres of wire per coil")
    length: float = _f(0.0, "m", "axial winding length (0: a single flat loop)", min=0.0, max=5.0,
                       why="as the radius")
    core: str = _f("air", "", "core type", choices=["air", "ferrous"])
    core_gain: float = _f(1.0, "", "field multiplication of the core (1 for air); or give core_radius", min=1.0,
                          max=1e4, why="bounded by the core's relative permeability")
    saturation_current: float = _f(0.0, "A", "current scale of core saturation (0: linear)", min=0.0, max=1e5,
                                   why="as current_limit")
    core_radius: float = _f(0.0, "m", "soft-iron core radius: derives core_gain and saturation_current "
                            "(models/coil_core.py; 0: use core_gain)", min=0.0, max=5.0, why="as the radius")
    core_length: float = _f(0.0, "m", "core length (0: the winding length)", min=0.0, max=5.0, why="as the length")
    core_polarization: float = _f(2.0, "T", "core saturation polarisation mu0 M_s (soft iron ~2.0)", gt=0.0,
                                  min=0.01, max=3.0, why="FeCo, the highest, saturates at 2.4 T")
    core_permeability: float = _f(1000.0, "", "core relative permeability", gt=1.0, max=1e6,
                                  why="mu-metal reaches ~1e5")
    outer_radius: float = _f(0.0, "m", "winding outer radius, for the clearance check (0: 2 radius - core_radius "
                             "with a core, else radius)", min=0.0, max=10.0, why="as the radius")
    current_limit: float = _f(35.0, "A", "largest allowed |current|", gt=0.0, min=1e-6, max=1e5,
                              why="from 1 uA to superconducting and pulsed coils")
    model: str = _f("loop", "", "field model", choices=["loop", "dipole"])


@dataclass
class ElectromagnetArray:
    name: str = _f("coils", "", "actuator name", **NAME)
    coils: List[CoilConfig] = _f([], "", "the electromagnets (at least one)", max_items=100)
    currents: List[float] = _f([], "A", "open-loop currents when no controller drives this actuator",
                               max_items=100, min=-1e5, max=1e5, why="as current_limit")


@dataclass
class HelmholtzMaxwellCoils:
    """Three orthogonal Helmholtz pairs and three Maxwell pairs (x, y, z) about ``center``.

    Without constants the pairs are exact circular loops of the given radii and turns. With
    ``helmholtz_constants`` / ``maxwell_constants`` (per-ampere centre values, as in the paper's
    Table III) each pair reproduces that constant at the centre: as exact loops of the given radii
    whose turn count matches it (default), or, with ``ideal_pairs: true``, as the ideal uniform
    field / ideal linear gradient everywhere.
    """

    name: str = _f("hm_coils", "", "actuator name", **NAME)
    center: List[float] = _f([0.0, 0.0, 0.0], "m", "common centre of the pairs", length=3, **POSITION)
    helmholtz_radii: List[float] = _f([0.375, 0.265, 0.170], "m", "x, y, z Helmholtz pair radii", length=3, gt=0.0,
                                      min=1e-3, max=5.0, why="from a 1 mm bench coil to a 5 m room coil")
    maxwell_radii: List[float] = _f([0.560, 0.385, 0.280], "m", "x, y, z Maxwell pair radii", length=3, gt=0.0,
                                    min=1e-3, max=5.0, why="as helmholtz_radii")
    helmholtz_turns: List[int] = _f([100, 100, 100], "", "turns per coil", length=3, min=1, max=100_000,
                                    why="100 000 turns is already kilometres of wire per coil")
    maxwell_turns: List[int] = _f([100, 100, 100], "", "turns per coil", length=3, min=1, max=100_000,
                                  why="as helmholtz_turns")
    helmholtz_constants: List[float] = _f([], "T/A", "per-ampere centre field of each pair (overrides geometry)",
                                          max_items=3, gt=0.0, max=1.0,
                                          why="real pairs give ~1e-4-1e-2 T per ampere")
    maxwell_constants: List[float] = _f([], "T/m/A", "per-ampere centre gradient of each pair (overrides geometry)",
                                        max_items=3, gt=0.0, max=100.0,
                                        why="real pairs give ~1e-3-0.1 T/m per ampere")
    ideal_pairs: bool = _f(False, "", "with constants: ideal uniform field / gradient instead of exact loops")
    current_limit: float = _f(20.0, "A", "largest allowed |current| per pair", gt=0.0, min=1e-6, max=1e5,
                              why="from 1 uA to superconducting and pulsed coils")
    currents: List[float] = _f([], "A", "open-loop currents [hx, hy, hz, mx, my, mz]", max_items=6,
                               min=-1e5, max=1e5, why="as current_limit")


@dataclass
class FixedPermanentMagnet:
    """A permanent magnet fixed in the world (a point dipole)."""

    name: str = _f("magnet", "", "actuator name", **NAME)
    position: List[float] = _f([0.0, 0.0, 0.1], "m", "magnet centre (not inside a robot)", length=3, **POSITION)
    moment: List[float] = _f([0.0, 0.0, 1.0], "A*m^2", "dipole moment vector in world", length=3, min=-1e5,
                             max=1e5, why="a 10 cm NdFeB cube is ~1000 A m^2, a 40 cm one ~7e4")


@dataclass
class RobotArmMagnet:
    """A UR5 arm (urdf/ur5.urdf) holding an actuating permanent magnet on its tool flange."""

    name: str = _f("arm", "", "actuator name (also the arm's model instance name)", **NAME)
    base_pose: Pose = field(default_factory=Pose)
    initial_joints_deg: List[float] = _f([0.0, -90.0, 90.0, -90.0, -90.0, 0.0], "deg",
                                         "initial joint angles (before the initial allocation)", length=6,
                                         min=-360.0, max=360.0, why="the UR5 joint range")
    magnet_moment: float = _f(20.0, "A*m^2", "dipole moment magnitude of the actuating magnet", gt=0.0, min=1e-4,
                              max=1e5, why="a 10 cm NdFeB cube is ~1000 A m^2")
    magnet_offset: float = _f(0.08089, "m", "magnet centre distance beyond the flange along tool_axis", min=0.0,
                              max=1.0, why="a tool within 1 m of the flange")
    tool_axis: List[float] = _f([1.0, 0.0, 0.0], "", "direction of the offset in the tool0 frame", length=3,
                                **DIRECTION)
    moment_axis: List[float] = _f([], "", "moment direction in the tool0 frame (default: tool_axis)",
                                  max_items=3, **DIRECTION)
    magnet_diameter: float = _f(0.05, "m", "magnet cylinder diameter (visual and mass)", gt=0.0, min=1e-3,
                                max=0.5, why="a magnet a UR5 can hold")
    magnet_length: float = _f(0.05, "m", "magnet cylinder length (visual and mass)", gt=0.0, min=1e-3, max=0.5,
                              why="a magnet a UR5 can hold")


ActuatorConfig = Union[HelmholtzMaxwellCoils, ElectromagnetArray, FixedPermanentMagnet, RobotArmMagnet]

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

Later capabilities extend the tree by adding fields with defaults or new tagged variants to
the ``Union`` lists, so existing scenario files keep loading.
"""

import dataclasses as dc
from dataclasses import dataclass, field
from typing import List, Optional, Union

from pydrake.geometry import Rgba
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.analysis import SimulatorConfig
from pydrake.visualization import VisualizationConfig

from .config_fields import ANGLE_DEG, DIRECTION, NAME, OFFSET, POSITION
from .config_fields import config_field as _f
from .rod_config import RodControlConfig




# ---------------------------------------------------------------------------------------------
# Common pieces
# ---------------------------------------------------------------------------------------------
@dataclass
class Pose:
    """A rigid pose: position in metres and roll-pitch-yaw (extrinsic XYZ) in degrees."""

    position: List[float] = _f([0.0, 0.0, 0.0], "m", "position of the frame origin", length=3, **POSITION)
    rpy_deg: List[float] = _f([0.0, 0.0, 0.0], "deg", "roll, pitch, yaw (extrinsic X-Y-Z)", length=3, **ANGLE_DEG)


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
class DeformableConfig:
    """FEM tissue of ``environment.model: deformable`` (Drake DeformableModel; docs/deformable.md).

    The tissue's Young's modulus, Poisson ratio and friction are ``environment``'s own fields."""

    density: float = _f(1040.0, "kg/m^3", "tissue mass density", gt=0.0, min=1.0, max=2e4,
                        why="from foam to beyond bone")
    mass_damping: float = _f(5.0, "1/s", "Rayleigh mass damping coefficient alpha", min=0.0, max=1e4,
                             why="a relaxation time of at least 0.1 ms")
    stiffness_damping: float = _f(0.01, "s", "Rayleigh stiffness damping coefficient beta", min=0.0, max=10.0,
                                  why="at most 10 s of viscous relaxation")
    material_model: str = _f("linear_corotated", "", "FEM constitutive model",
                             choices=["linear_corotated", "corotated", "neo_hookean", "linear"])
    target_elements: int = _f(600, "", "tets of the FEM patch (the mesh is resampled to about this count)",
                              min=12, max=200000, why="Drake's FEM runs ~1000 tets in real time / 5 on one core")
    center: List[float] = _f([0.0, 0.0, 0.0], "m", "world point the patch is centred on (floor: its top face "
                             "centre is the pose origin instead)", length=3, **POSITION)
    normal: List[float] = _f([0.0, 0.0, 1.0], "", "world direction from the lumen into the wall at the centre",
                             length=3, **DIRECTION)
    axis: List[float] = _f([1.0, 0.0, 0.0], "", "world direction of the patch's first side", length=3, **DIRECTION)
    half_size: List[float] = _f([0.03, 0.025], "m", "half lengths of the patch sides", length=2, gt=0.0, max=0.5,
                                why="a patch of at most 1 m")
    thickness: float = _f(0.0, "m", "wall thickness through the patch (0: the anatomy's, floor: 5 mm)", min=0.0,
                          max=0.1, why="tissue walls are under 10 cm")
    layers: int = _f(2, "", "element layers through the thickness", min=1, max=20, why="1 to 20 layers")
    hold: str = _f("outer_surface", "", "what is held fixed: outer_surface (the outer face and the rim: fixed "
                   "constraints to the world; for floor: a wall boundary condition under it) or rim (the four "
                   "sides only: wall boundary conditions, cheaper)", choices=["outer_surface", "rim"])
    robot_modulus: float = _f(1e7, "Pa", "robots' compliant-hydroelastic modulus (Drake's FEM contact stiffness "
                              "is the rigid side's pressure gradient; 1e8 and up chatter at a 2 ms step)", min=1e5,
                              max=1e12, why="at least ten times soft tissue")


@dataclass
class EnvironmentConfig:
    anatomy: str = _f("none", "", "'none', 'floor' (a plane: the z = 0 plane of pose, solid below; "
                      "roll 180 deg makes a ceiling), a bundled anatomy name or a mesh file path")
    model: str = _f("rigid", "", "contact model of the anatomy (deformable: a FEM tissue patch, see deformable)",
                    choices=["rigid", "soft", "deformable"])
    pose: Pose = field(default_factory=Pose)
    scale: float = _f(1.0, "", "multiplies mesh coordinates (after unit conversion)", gt=0.0, min=1e-3, max=1e3,
                      why="unit mix-ups are the unit field's job; scale resizes by at most 1000x")
    unit: str = _f("m", "", "length unit of the mesh file", choices=["m", "cm", "mm"])
    youngs_modulus: float = _f(1e5, "Pa", "tissue Young's modulus (soft model)", gt=0.0, min=1.0, max=1e12,
                               why="from the softest gel (~100 Pa) to beyond steel (200 GPa)")
    poisson_ratio: float = _f(0.3, "", "tissue Poisson ratio (soft model)", gt=-1.0, lt=0.5,
                              why="the range of a stable isotropic material")
    friction: float = _f(0.1, "", "Coulomb friction coefficient robot-tissue", min=0.0, max=5.0,
                         why="wet tissue is ~0.01-0.5, rubber on rubber ~1-2")
    contact_stiffness: float = _f(2e3, "N/m", "point-contact stiffness for gram-scale bodies", gt=0.0, min=1e-3,
                                  max=1e10, why="from foam to steel point contact")
    hunt_crossley_dissipation: float = _f(5.0, "s/m", "contact dissipation", min=0.0, max=1e4,
                                          why="typical values are 0-50 s/m")
    contact_distance: float = _f(1e-3, "m", "collision detection margin (as in the paper)", min=0.0, max=0.1,
                                 why="a margin of at most 10 cm")
    fixed: bool = _f(True, "", "welded to the world (True) or a free rigid body (False)")
    mass: float = _f(1.0, "kg", "mass when not fixed", gt=0.0, min=1e-3, max=1e3,
                     why="a phantom or organ of 1 g to 1 t")
    fluid_density: float = _f(0.0, "kg/m^3", "density of a fluid filling the workspace (0: none)", min=0.0,
                              max=2e4, why="up to mercury (13.5e3 kg/m^3)")
    contact_method: str = _f("auto", "", "robot-anatomy contact: auto = hydroelastic_tissue for 'soft', "
                             "hydroelastic_wall for 'rigid'; wall_boxes = point contact with convex wall tiles "
                             "(bundled tubular anatomies, continuum robots; see docs/contact.md)",
                             choices=["auto", "hydroelastic_tissue", "hydroelastic_wall", "wall_boxes"])
    volume: str = _f("", "", "tetrahedral tissue volume (.msh, .vtk) for a soft anatomy given as a surface file")
    wall_thickness: float = _f(0.0, "m", "tissue wall thickness for the contact moduli (0: the anatomy's, "
                               "else 2 mm)", min=0.0, max=0.1, why="tissue walls are under 10 cm")
    robot_hydroelastic_modulus: float = _f(0.0, "Pa", "robots' compliant modulus against a rigid wall "
                                           "(0: a rod's Young's modulus, 50 MPa for capsules)", min=0.0,
                                           max=1e12, why="up to beyond steel (200 GPa)")
    sheath: bool = _f(True, "", "keep each catheter straight behind the anatomy's entry point (introducer "
                      "sheath: its joints there are locked)")
    entry: str = _f("", "", "anatomy entry point of the catheters ('' = the one nearest each rod's axis)",
                    max_len=256)
    refine_volume: bool = _f(False, "", "split an imported tissue volume's tets to create the interior vertices "
                             "a soft (compliant) volume needs")
    deformable: DeformableConfig = field(default_factory=DeformableConfig)

    def validate(self):
        from .environment_anatomy import check_environment

        return check_environment(self)


# ---------------------------------------------------------------------------------------------
# Robots
# ---------------------------------------------------------------------------------------------
@dataclass
class CapsuleRobot:
    """A rigid capsule with an embedded permanent magnet (body x axis = capsule axis)."""

    name: str = _f("capsule", "", "unique robot name, used in signal and metric names", **NAME)
    mass: float = _f(5.16e-3, "kg", "total mass", gt=0.0, min=1e-9, max=10.0,
                     why="from a 1 ug magnetic bead to a 10 kg body")
    inertia_diag: List[float] = _f([0.08e-6, 0.2e-6, 0.2e-6], "kg*m^2",
                                   "principal moments of inertia about the centre of mass (body x, y, z)",
                                   length=3, gt=0.0, min=1e-20, max=10.0,
                                   why="from a 1 ug bead of 0.1 mm to a 10 kg body")
    diameter: float = _f(0.013, "m", "capsule diameter", gt=0.0, min=1e-4, max=0.5,
                         why="from a 0.1 mm microrobot to a 50 cm body")
    length: float = _f(0.025, "m", "overall capsule length (including the hemispherical caps)", gt=0.0,
                       min=1e-4, max=1.0, why="from a 0.1 mm microrobot to a 1 m body")
    magnet_moment: float = _f(0.253, "A*m^2", "magnitude of the embedded magnet's dipole moment", min=0.0,
                              max=1e3, why="a 10 cm NdFeB cube is ~1000 A m^2")
    magnet_axis: List[float] = _f([1.0, 0.0, 0.0], "", "moment direction in the capsule frame", length=3,
                                  **DIRECTION)
    initial_pose: Pose = field(default_factory=Pose)
    buoyancy: float = _f(0.0, "N", "upward buoyancy force (or computed from environment.fluid_density if negative); "
                         "at most 10 times the weight", min=-1e3, max=1e3,
                         why="buoyancy is the weight of the displaced fluid: a few times the weight at most")
    drag_linear: float = _f(0.0, "N*s/m", "linear viscous drag coefficient: F = -c1 v", min=0.0, max=1e3,
                            why="a capsule in gastric fluid is ~0.01-0.1 N s/m")
    drag_quadratic: float = _f(0.0, "N*s^2/m^2", "quadratic drag coefficient: F = -c2 |v| v", min=0.0, max=1e3,
                               why="0.5 rho C_d A is well below 1 N s^2/m^2 for capsules")
    angular_drag: float = _f(0.0, "N*m*s", "rotational viscous drag: T = -c w", min=0.0, max=1.0,
                             why="a capsule in fluid is ~1e-6 N m s")


@dataclass
class RodMagnet:
    """A magnetised segment of a continuum robot at arc length s from the proximal end."""

    arc_length: float = _f(0.3, "m", "position along the rod from its proximal end (at most its length)",
                           min=0.0, max=10.0, why="within the rod")
    moment: float = _f(0.025, "A*m^2", "dipole moment magnitude, along the rod axis", min=0.0, max=100.0,
                       why="catheter magnets are ~0.01-0.1 A m^2")
    name: str = _f("", "", "magnet name ('' = automatic)", **NAME)


@dataclass
class ContinuumRobot:
    """A magnetic continuum robot (catheter, bronchoscope): a tube discretised into segments.

    Physics in ``models.rod`` / ``plant.continuum_robot``; control and scenario wiring in
    ``magdrake.builders.rods``.
    """

    name: str = _f("catheter", "", "unique robot name", **NAME)
    length: float = _f(0.3, "m", "total length", gt=0.0, min=1e-3, max=10.0,
                       why="from a 1 mm microcatheter tip to a 10 m guidewire")
    outer_diameter: float = _f(1.5e-3, "m", "tube outer diameter", gt=0.0, min=1e-5, max=0.1,
                               why="from a 10 um wire to a 10 cm tube")
    inner_diameter: float = _f(1.0e-3, "m", "tube inner diameter (0: solid)", min=0.0, max=0.1,
                               why="below the outer diameter")
    youngs_modulus: float = _f(120e6, "Pa", "Young's modulus", gt=0.0, min=1e3, max=1e12,
                               why="from soft silicone (~1 MPa) to beyond steel (200 GPa)")
    poisson_ratio: float = _f(0.45, "", "Poisson ratio (torsion stiffness)", gt=-1.0, lt=0.5,
                              why="the range of a stable isotropic material")
    density: float = _f(1100.0, "kg/m^3", "material density", gt=0.0, min=10.0, max=3e4,
                        why="from foam to tungsten (19.3e3 kg/m^3)")
    n_segments: int = _f(20, "", "number of elastic joints (0: from segment_length)", min=0, max=1000,
                         why="each segment is a body and a joint; 1000 already make a run very slow")
    segment_length: float = _f(0.0, "m", "target segment length when n_segments is 0 (at most 1000 segments)",
                               min=0.0, max=10.0, why="within the rod")
    torsion: bool = _f(False, "", "add a torsion degree of freedom per joint")
    damping_ratio: float = _f(0.5, "", "damping ratio of the first bending mode", min=0.0, max=100.0,
                              why="1 is critical damping; 100 is already a creeping tube")
    tip_magnet_moment: float = _f(0.025, "A*m^2", "tip magnet moment along the rod axis (0: none)", min=0.0,
                                  max=100.0, why="catheter tip magnets are ~0.01-0.1 A m^2")
    magnets: List[RodMagnet] = _f([], "", "magnets along the rod besides the tip magnet", max_items=100)
    entry_pose: Pose = field(default_factory=Pose)
    initial_insertion: float = _f(0.0, "m", "initial advance of the proximal end beyond the entry", min=0.0,
                                  max=10.0, why="within the rod's length range")

    def validate(self):
        out = []
        if self.inner_diameter >= self.outer_diameter:
            out.append(f"inner_diameter: must be < outer_diameter ({self.outer_diameter} m), got {self.inner_diameter}")
        if self.n_segments == 1:
            out.append("n_segments: must be >= 2 (or 0 to use segment_length), got 1")
        if self.n_segments == 0 and self.segment_length <= 0:
            out.append("segment_length: must be > 0 when n_segments is 0")
        elif self.n_segments == 0 and self.length / self.segment_length > 1000:
            out.append(f"segment_length: {self.segment_length} m makes {self.length / self.segment_length:.3g} "
                       f"segments of the {self.length} m rod; accepted at most 1000 (n_segments' range)")
        for j, m in enumerate(self.magnets):
            if m.arc_length > self.length:
                out.append(f"magnets[{j}].arc_length: must be <= the rod's length ({self.length} m), got {m.arc_length}")
        if self.initial_insertion > self.length:
            out.append(f"initial_insertion: must be <= the rod's length ({self.length} m), got {self.initial_insertion}")
        return out


RobotConfig = Union[CapsuleRobot, ContinuumRobot]


# ---------------------------------------------------------------------------------------------
# Magnetic actuators
# ---------------------------------------------------------------------------------------------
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


# ---------------------------------------------------------------------------------------------
# Trajectory, control, estimation, outputs
# ---------------------------------------------------------------------------------------------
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
class SensorArrayConfig:
    """Tri-axis magnetometers: stationary (a planar grid, or explicit positions) measuring the
    robot's magnet, or one sensor on the robot (``on_robot``) measuring stationary beacon coils
    excited one after another (paper eqs. 37-40)."""

    name: str = _f("sensors", "", "sensor array name", **NAME)
    layout: str = _f("grid", "", "sensor placement", choices=["grid", "points", "on_robot"])
    nx: int = _f(4, "", "grid sensors along x (nx ny at most 1000)", min=1, max=1000,
                 why="at most 1000 sensors in an array")
    ny: int = _f(4, "", "grid sensors along y", min=1, max=1000, why="at most 1000 sensors in an array")
    spacing: float = _f(0.03, "m", "grid pitch", gt=0.0, min=1e-4, max=1.0, why="from 0.1 mm to 1 m")
    center: List[float] = _f([0.0, 0.0, -0.07], "m", "grid centre (the grid lies in a horizontal plane)", length=3,
                             **POSITION)
    positions: list[list[float]] = _f([], "m", "sensor positions (layout 'points')", max_items=1000, **POSITION)
    noise_std: float = _f(13e-9, "T", "per-axis Gaussian noise standard deviation", min=0.0, max=0.01,
                          why="magnetometers have nT-uT noise")
    bias: float = _f(0.0, "T", "constant per-axis bias", min=0.0, max=0.01, why="Earth's field is 50 uT")
    sample_rate: float = _f(200.0, "Hz", "sampling rate (at most 1 / plant_config.time_step)", gt=0.0, min=0.01, max=1e5,
                            why="no faster than the plant step")
    saturation: float = _f(0.0, "T", "per-axis measurement range (0: none)", min=0.0, max=100.0,
                           why="magnetometer ranges are mT to a few T")
    dead_sensors: List[int] = _f([], "", "indices of sensors (on_robot: beacon channels) that read NaN; "
                                 "at least one must read", max_items=1000, min=0, max=999,
                                 why="indices into the array (at most 1000 sensors)")
    # layout 'on_robot'
    mount_offset: List[float] = _f([0.0, 0.0, 0.0], "m", "sensor position in the robot body frame (on_robot)",
                                   length=3, **OFFSET)
    mount_rpy_deg: List[float] = _f([0.0, 0.0, 0.0], "deg", "sensor orientation in the robot body (on_robot)",
                                    length=3, **ANGLE_DEG)
    beacon_positions: list[list[float]] = _f([], "m", "stationary beacon coil centres in world (on_robot)",
                                             max_items=1000, **POSITION)
    beacon_axes: list[list[float]] = _f([], "", "beacon coil axes in world, one per beacon (on_robot)",
                                        max_items=1000, **DIRECTION)
    beacon_moment: float = _f(1.0, "A*m^2", "beacon dipole moment while excited: N I pi r^2 (on_robot)", gt=0.0,
                              min=1e-6, max=1e4, why="small beacon coils give ~0.01-10 A m^2")

    def validate(self):
        out = []
        if self.layout == "points" and not self.positions:
            out.append("positions: layout 'points' needs at least one sensor position")
        if self.layout != "on_robot":
            return out
        if len(self.beacon_positions) < 2:
            out.append(f"beacon_positions: layout 'on_robot' needs at least 2 beacons (6-DoF pose from 3 per "
                       f"beacon), got {len(self.beacon_positions)}")
        if len(self.beacon_axes) != len(self.beacon_positions):
            out.append(f"beacon_axes: expected one axis per beacon ({len(self.beacon_positions)}), "
                       f"got {len(self.beacon_axes)}")
        for j, v in enumerate(self.beacon_positions):
            if len(v) != 3:
                out.append(f"beacon_positions[{j}]: expected 3 values (m), got {len(v)}")
        for j, v in enumerate(self.beacon_axes):
            if len(v) != 3 or not sum(x * x for x in v) > 0:
                out.append(f"beacon_axes[{j}]: expected a non-zero 3-vector, got {v}")
        return out


@dataclass
class EstimatorConfig:
    """Magnetic pose estimation of one robot's magnet (paper section IV)."""

    kind: str = _f("none", "", "pose estimator", choices=["none", "ekf", "lm"])
    robot: str = _f("", "", "tracked robot ('' = the first robot)", max_len=64)
    sensors: str = _f("", "", "sensor array name ('' = the first)", max_len=64)
    subtract_actuators: bool = _f(True, "", "subtract the known actuator fields before estimation")
    close_loop: bool = _f(True, "", "feed the estimate to the controller instead of the true pose")
    sigma_a: float = _f(0.5, "m/s^2", "EKF process noise: unmodelled acceleration", gt=0.0, min=1e-9, max=1e4,
                        why="a process noise, typically 0.1-10 m/s^2")
    sigma_omega: float = _f(2.0, "rad/s", "EKF process noise: unmodelled angular rate", gt=0.0, min=1e-9, max=1e4,
                            why="a process noise, typically 1-20 rad/s")
    prior_position: List[float] = _f([], "m", "prior position (default: the robot's initial position)",
                                     max_items=3, **POSITION)
    prior_direction: List[float] = _f([], "", "prior moment direction (default: from the initial pose)",
                                      max_items=3, **DIRECTION)
    prior_position_std: float = _f(0.002, "m", "prior position standard deviation", gt=0.0, min=1e-9, max=10.0,
                                   why="from 1 nm to the 10 m room")
    prior_direction_std_deg: float = _f(5.0, "deg", "prior direction standard deviation", gt=0.0, min=1e-6,
                                        max=360.0, why="at most one turn")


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


# ---------------------------------------------------------------------------------------------
# Drake's config types embedded in the scenario (as in the MIT manipulation course's station)
# ---------------------------------------------------------------------------------------------
#: The SAP-based discrete contact approximations magdrake supports.
SAP_APPROXIMATIONS = ["sap", "lagged", "similar"]

#: Validation metadata (the keys of :mod:`magdrake.config_fields`) of the fields of Drake's config
#: classes, which are not dataclasses and so carry none of their own.  Every field of each class
#: is listed; ``magdrake.scenario_io`` checks the raw YAML against Drake's field names and types,
#: then these ranges and choices, by dotted path (``plant_config.time_step``).
DRAKE_CONFIG_FIELDS = {
    MultibodyPlantConfig: {
        "time_step": dict(unit="s", doc="MultibodyPlant discrete time step", gt=0.0, min=1e-5, max=0.05,
                          why="below 10 us a run takes hours of wall time; above 50 ms contact and control "
                              "are unstable (magdrake needs a discrete plant)"),
        "use_sampled_output_ports": dict(doc="Drake: output ports sampled at the plant step (true) or "
                                             "computed live from the state (false)"),
        "penetration_allowance": dict(unit="m", doc="Drake: penetration used to estimate point-contact "
                                      "stiffness where none is given (magdrake gives its own)", gt=0.0,
                                      max=1.0, why="a penetration of at most 1 m"),
        "stiction_tolerance": dict(unit="m/s", doc="Drake: slip speed of the regularised friction model",
                                   gt=0.0, max=1.0, why="a slip speed of at most 1 m/s"),
        "contact_model": dict(doc="Drake's contact model; magdrake's hydroelastic anatomy contact needs "
                                  "'hydroelastic_with_fallback' (docs/contact.md)",
                              choices=["point", "hydroelastic", "hydroelastic_with_fallback"]),
        "discrete_contact_approximation": dict(
            doc="Drake's discrete contact approximation (all use the SAP solver, which the implicit rod "
                "stiffness needs); 'lagged' suits point contact with wall_boxes (docs/contact.md)",
            choices=SAP_APPROXIMATIONS,
            why="Drake also accepts 'tamsi', but the continuum robot's implicit joint stiffness needs a "
                "SAP-based approximation"),
        "sap_near_rigid_threshold": dict(doc="Drake: SAP near-rigid regime threshold (0 switches it off)",
                                         min=0.0, max=1e3, why="Drake's default is 1; 0 disables it"),
        "contact_surface_representation": dict(doc="Drake: hydroelastic contact surface mesh",
                                               choices=["triangle", "polygon"]),
        "adjacent_bodies_collision_filters": dict(doc="Drake: filter collisions between bodies joined by "
                                                      "a joint"),
    },
    SimulatorConfig: {
        "integration_scheme": dict(doc="Drake: integrator of continuous states (magdrake's plant is "
                                       "discrete)",
                                   choices=["bogacki_shampine3", "cenic", "explicit_euler", "implicit_euler",
                                            "radau1", "radau3", "runge_kutta2", "runge_kutta3",
                                            "runge_kutta5", "semi_explicit_euler", "velocity_implicit_euler"]),
        "max_step_size": dict(unit="s", doc="Drake: largest integrator step", gt=0.0, max=1e4,
                              why="at most the longest duration"),
        "accuracy": dict(doc="Drake: integrator accuracy with error control", gt=0.0, max=1.0,
                         why="a relative accuracy"),
        "use_error_control": dict(doc="Drake: integrator error control"),
        "start_time": dict(unit="s", doc="Drake: initial time; magdrake runs start at 0", min=0.0, max=0.0,
                           why="duration, trajectories, logs and metrics count from t = 0"),
        "target_realtime_rate": dict(doc="pace to wall clock (1 = real time, 0 = as fast as possible)",
                                     min=0.0, max=1e3, why="a pace target, 0 (none) to 1000x real time"),
        "publish_every_time_step": dict(doc="Drake: publish after every step (magdrake's publishers are "
                                            "periodic)"),
    },
    VisualizationConfig: {
        "lcm_bus": dict(doc="Drake's LCM bus; not used: magdrake draws to Meshcat only", choices=["default"],
                        why="magdrake publishes no LCM"),
        "publish_period": dict(unit="s", doc="Meshcat update period of the geometry, contact and magdrake "
                               "arrows (also the replay keyframe period)", gt=0.0, min=1e-3, max=10.0,
                               why="from 1000 to 0.1 updates per second"),
        "publish_illustration": dict(doc="draw the illustration geometry"),
        "default_illustration_color": dict(doc="colour of illustration geometry that has none"),
        "publish_proximity": dict(doc="draw the collision (proximity) geometry, hidden until shown"),
        "default_proximity_color": dict(doc="colour of proximity geometry that has none"),
        "initial_proximity_alpha": dict(doc="opacity of the proximity geometry", min=0.0, max=1.0,
                                        why="an opacity"),
        "publish_contacts": dict(doc="draw contact force arrows (Drake's ContactVisualizer, scaled by magdrake)"),
        "publish_inertia": dict(doc="not used by magdrake (no inertia geometry is drawn)"),
        "enable_meshcat_creation": dict(doc="not used: magdrake opens a Meshcat only with --meshcat, "
                                            "outputs.meshcat or outputs.replay"),
        "delete_on_initialization_event": dict(doc="clear the drawn geometry when a simulation initialises"),
        "enable_alpha_sliders": dict(doc="Meshcat opacity sliders for the geometry"),
    },
    Rgba: {
        "rgba": dict(doc="red, green, blue, alpha", length=4, min=0.0, max=1.0, why="colour components"),
    },
}

#: Scenario fields that moved into Drake's configs: (class name, old field) -> new dotted path.
MOVED_FIELDS = {
    ("SimulationConfig", "time_step"): "plant_config.time_step",
    ("SimulationConfig", "contact_approximation"): "plant_config.discrete_contact_approximation",
    ("SimulationConfig", "realtime_rate"): "simulator_config.target_realtime_rate",
}


def default_plant_config() -> MultibodyPlantConfig:
    """magdrake's plant defaults: a 1 ms discrete step and the SAP solver (Drake's default
    approximation is 'lagged')."""
    return MultibodyPlantConfig(time_step=1e-3, discrete_contact_approximation="sap")


def default_simulator_config() -> SimulatorConfig:
    """Drake's defaults: as fast as possible (target_realtime_rate 0)."""
    return SimulatorConfig(target_realtime_rate=0.0, publish_every_time_step=False)


def default_visualization_config() -> VisualizationConfig:
    """magdrake's Meshcat defaults: 30 updates per second, proximity geometry (translucent orange
    when shown) and inertia off."""
    return VisualizationConfig(publish_period=1.0 / 30.0, publish_proximity=False, publish_inertia=False,
                               default_proximity_color=Rgba(0.8, 0.5, 0.2, 0.4))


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

"""The scenario's ``robots``: capsules and continuum robots (tagged variants of :data:`RobotConfig`; config layer)."""

from dataclasses import dataclass, field
from typing import List, Union

from .config_fields import DIRECTION, NAME
from .config_fields import config_field as _f
from .pose_config import Pose

__all__ = ['CapsuleRobot', 'RodMagnet', 'ContinuumRobot', 'RobotConfig']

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

"""The scenario's ``environment``: the anatomy, rigid, soft or deformable, its material, friction and pose (config layer;
loading and checks in :mod:`magdrake.environment_anatomy`)."""

from dataclasses import dataclass, field
from typing import List

from .config_fields import DIRECTION, POSITION
from .config_fields import config_field as _f
from .pose_config import Pose

__all__ = ['DeformableConfig', 'EnvironmentConfig']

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
    compliance: str = _f("tissue", "", "where a soft anatomy's compliance sits: 'tissue' (its tet volume is "
                         "compliant hydroelastic, the robots rigid) or 'robot' (the rigid wall surface against "
                         "robots made compliant with the tissue's pressure slope E/h: the same contact force law "
                         "to first order in penetration / robot radius, a faster step and no volume field to "
                         "build; docs/contact.md)", choices=["tissue", "robot"])
    sheath: bool = _f(True, "", "keep each catheter straight behind the anatomy's entry point (introducer "
                      "sheath: its joints there are locked)")
    entry: str = _f("", "", "anatomy entry point of the catheters ('' = the one nearest each rod's axis)",
                    max_len=256)
    refine_volume: bool = _f(False, "", "split an imported tissue volume's tets to create the interior vertices "
                             "a soft (compliant) volume needs")
    deformable: DeformableConfig = field(default_factory=DeformableConfig)

    def validate(self):
        from .environment_anatomy import check_environment

        out = check_environment(self)
        if self.compliance == "robot" and (self.model != "soft" or self.contact_method not in ("auto", "hydroelastic_tissue")):
            out.append(f"compliance: 'robot' moves a soft tissue's compliance to the robots; it needs model 'soft' "
                       f"with contact_method 'auto' or 'hydroelastic_tissue' (got model '{self.model}', "
                       f"contact_method '{self.contact_method}')")
        return out

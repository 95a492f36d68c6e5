"""Parameters of the procedural anatomies: one dataclass per anatomy, with representative adult
dimensions (sources in each docstring and in docs/anatomies.md), SI units."""
from __future__ import annotations

from dataclasses import dataclass

__all__ = ["ANATOMY_NAMES", "AorticArchParams", "BronchialTreeParams", "StomachParams", "VascularPhantomParams",
           "PARAM_TYPES", "default_params", "check_anatomy_name"]

ANATOMY_NAMES = ("aortic_arch", "bronchial_tree", "stomach", "vascular_phantom")


@dataclass(frozen=True)
class AorticArchParams:
    """Aortic arch (m).  Frame: origin at the distal end of the descending aorta
    (catheter entry from the femoral side), +z cranial along the descending
    aorta, arch in the x-z plane with the ascending aorta at x = -2 R
    (-x = patient right, +x = patient left; the real arch's antero-posterior
    sweep is flattened into this plane).

    Defaults: ascending diameter 30 mm, arch 27 mm, proximal descending 24 mm
    (normal adult CT values, Hager et al., J Thorac Cardiovasc Surg 123:1060,
    2002); arch centerline radius of curvature 35 mm (arch height ~35 mm,
    width ~70 mm; Redheuil et al., J Am Coll Cardiol 58:1262, 2011);
    brachiocephalic 12 mm, left common carotid 8 mm, left subclavian 10 mm
    (typical adult CT diameters, e.g. Gray's Anatomy 41st ed.); wall 2 mm
    (aortic wall thickness ~1.5-2.5 mm).  ``*_angle_deg`` locate the branch
    origins on the arch by the polar angle about the arch centre (0 = the
    descending side, 180 = the ascending side).
    """

    ascending_diameter: float = 0.030
    arch_diameter: float = 0.027
    descending_diameter: float = 0.024
    arch_radius: float = 0.035
    ascending_length: float = 0.050
    descending_length: float = 0.100
    brachiocephalic_diameter: float = 0.012
    left_carotid_diameter: float = 0.008
    left_subclavian_diameter: float = 0.010
    branch_length: float = 0.045
    brachiocephalic_angle_deg: float = 125.0
    left_carotid_angle_deg: float = 97.0
    left_subclavian_angle_deg: float = 70.0
    branch_vertical_bias: float = 0.5
    wall_thickness: float = 0.002
    blend: float = 0.004
    grid_spacing: float = 0.0005
    edge_length: float = 0.0023
    wall_layers: int = 2


@dataclass(frozen=True)
class BronchialTreeParams:
    """Bronchial tree (m).  Frame: origin at the upper end of the trachea (entry),
    trachea axis (insertion direction) -z; +x patient left, +y anterior, +z cranial.

    Diameters by generation (0 = trachea): 18, 12.2, 8.3, 5.6, 4.5 mm, the
    measured means of Weibel's model A (Weibel, *Morphometry of the Human
    Lung*, 1963; cf. Horsfield & Cumming, J Appl Physiol 24:373, 1968).
    Trachea 110 mm long; right main bronchus 25 mm at 25 deg, left main 45 mm
    at 45 deg from the tracheal axis (Gray's Anatomy).  Lobar and segmental
    lengths 12-22 mm.  Target branches (their direction's deflection from the
    trachea axis): target_1 right middle lobe (55 deg), target_2 right B6
    superior segment (80 deg), target_3 left B6 (80 deg), target_4 right B1
    apical segment (110 deg) - the deflections the MagRobot paper (use case I,
    Fig. 8e) requires for its four targets.  Airway wall 1.5 mm.
    """

    generation_diameters: tuple[float, ...] = (0.018, 0.0122, 0.0083, 0.0056, 0.0045)
    trachea_length: float = 0.110
    right_main_length: float = 0.025
    left_main_length: float = 0.045
    right_main_angle_deg: float = 25.0
    left_main_angle_deg: float = 45.0
    lobar_length: float = 0.015
    segmental_length: float = 0.017
    target_deflections_deg: tuple[float, float, float, float] = (55.0, 80.0, 80.0, 110.0)
    target_offset_from_end: float = 0.004
    wall_thickness: float = 0.0015
    blend: float = 0.003
    grid_spacing: float = 0.0005
    edge_length: float = 0.0016
    wall_layers: int = 2


@dataclass(frozen=True)
class StomachParams:
    """Stomach (m).  Frame: origin at the upper end of the oesophageal stub (cardia
    entry), +z cranial, the J in the x-z plane with the pylorus towards -x
    (patient right), +y anterior.

    The sac is a canal surface through ``sac_control_points`` (x, z, radius),
    from the fundus dome down the body and up through the antrum to the
    pylorus (J shape).  Defaults give ~1 L (a distended stomach; magnetically
    controlled capsule endoscopy fills it with ~1 L of water), greater
    curvature ~0.3 m; oesophagus 20 mm and pylorus 16 mm diameter, wall 4 mm
    (distended gastric wall 2-5 mm).  A 13 x 25 mm capsule (MagRobot paper,
    Table I) passes the cardia and moves freely inside.
    """

    sac_control_points: tuple[tuple[float, float, float], ...] = (
        (0.012, 0.065, 0.028),
        (0.018, 0.035, 0.039),
        (0.014, -0.010, 0.043),
        (-0.005, -0.055, 0.041),
        (-0.045, -0.080, 0.0335),
        (-0.085, -0.065, 0.0225),
        (-0.102, -0.038, 0.0105),
        (-0.106, -0.020, 0.008),
    )
    esophagus_diameter: float = 0.020
    esophagus_top: tuple[float, float] = (-0.030, 0.110)
    esophagus_bottom: tuple[float, float] = (-0.008, 0.050)
    wall_thickness: float = 0.004
    blend: float = 0.012
    grid_spacing: float = 0.001
    edge_length: float = 0.0040
    wall_layers: int = 2


@dataclass(frozen=True)
class VascularPhantomParams:
    """Planar channel maze milled in a plate (m).  Frame: origin at the inlet,
    centre of the channel at mid-depth; +x into the plate, plate in
    ``[0, plate_length] x [-plate_width/2, plate_width/2]``, +z towards the lid.

    Square channels ``channel_width`` x ``channel_depth`` = 4 x 4 mm (typical
    2-D catheter validation phantoms mill 3-6 mm channels in acrylic), bends of
    radius ``bend_radius`` and two bifurcations; a 3 mm floor and an optional
    3 mm lid (``lid = False`` leaves the channels open at the top).
    ``paths`` lists the channel centre-line polylines (x, y) before filleting:
    trunk, upper branch, lower branch, lower-straight, lower-down.
    """

    plate_length: float = 0.100
    plate_width: float = 0.060
    channel_width: float = 0.004
    channel_depth: float = 0.004
    floor_thickness: float = 0.003
    lid_thickness: float = 0.003
    lid: bool = True
    bend_radius: float = 0.008
    paths: tuple[tuple[tuple[float, float], ...], ...] = (
        ((0.0, 0.0), (0.022, 0.0), (0.034, 0.010), (0.046, 0.010)),
        ((0.046, 0.010), (0.060, 0.022), (0.100, 0.022)),
        ((0.046, 0.010), (0.062, 0.0), (0.072, 0.0)),
        ((0.072, 0.0), (0.100, 0.0)),
        ((0.072, 0.0), (0.082, -0.010), (0.082, -0.030)),
    )
    parents: tuple[int, ...] = (-1, 0, 0, 2, 2)
    names: tuple[str, ...] = ("trunk", "upper", "lower", "lower_straight", "lower_down")
    lattice_spacing: float = 0.003
    boundary_spacing: float = 0.0008
    channel_layers: int = 2


PARAM_TYPES = {
    "aortic_arch": AorticArchParams,
    "bronchial_tree": BronchialTreeParams,
    "stomach": StomachParams,
    "vascular_phantom": VascularPhantomParams,
}


def default_params(name: str):
    """Default parameter dataclass of anatomy ``name``."""
    return PARAM_TYPES[check_anatomy_name(name)]()


def check_anatomy_name(name: str) -> str:
    if name not in PARAM_TYPES:
        raise ValueError(f"name must be one of {ANATOMY_NAMES}, got {name!r}")
    return name

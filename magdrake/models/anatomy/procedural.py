"""Procedural, deterministic anatomies (SI units) for magdrake scenarios.

Four anatomies are generated from parameter dataclasses whose defaults are
representative adult dimensions (sources in each docstring and in
docs/anatomies.md):

* ``aortic_arch``     - ascending aorta, arch, descending aorta + brachiocephalic,
  left common carotid and left subclavian arteries;
* ``bronchial_tree``  - trachea, main, lobar and segmental bronchi (Weibel
  generation diameters) with four targets of increasing tip deflection;
* ``stomach``         - J-shaped sac with cardia (oesophagus) and pylorus openings;
* ``vascular_phantom`` - planar channel maze milled in a plate (optional lid).

Every anatomy (:class:`Anatomy`) has an open inner lumen surface (normals into
the lumen), a closed watertight wall surface (boundary of the tissue solid,
outward normals), a tetrahedral tissue volume with interior vertices (for
Drake compliant hydroelastic contact), the exact centerline graph (radius per
point) and named targets / entry points.  Frames are local, origin at the
primary entry point; scenarios pose the anatomy.

Command line: ``python -m magdrake.models.anatomy.procedural --all --out anatomies``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .meshing import boundary_faces, extrude_shell, lumen_surface, tet_volumes
from .sdf import Opening, TubeBranch, TubeNetwork
from ..vectors import unit_vector

__all__ = [
    "ANATOMY_NAMES",
    "AorticArchParams",
    "BronchialTreeParams",
    "StomachParams",
    "VascularPhantomParams",
    "Branch",
    "Target",
    "EntryPoint",
    "Anatomy",
    "default_params",
    "generate",
    "write_anatomy",
    "read_anatomy",
    "load_bundled_anatomy",
    "generate_and_write",
    "bundled_anatomy_dir",
    "main",
]

ANATOMY_NAMES = ("aortic_arch", "bronchial_tree", "stomach", "vascular_phantom")
_MM = 1e-3


# ----------------------------------------------------------------------------- parameters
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


_PARAM_TYPES = {
    "aortic_arch": AorticArchParams,
    "bronchial_tree": BronchialTreeParams,
    "stomach": StomachParams,
    "vascular_phantom": VascularPhantomParams,
}


def default_params(name: str):
    """Default parameter dataclass of anatomy ``name``."""
    return _PARAM_TYPES[_check_name(name)]()


def _check_name(name: str) -> str:
    if name not in _PARAM_TYPES:
        raise ValueError(f"name must be one of {ANATOMY_NAMES}, got {name!r}")
    return name


# ----------------------------------------------------------------------------- data model
@dataclass
class Branch:
    """Centerline branch: ``points`` (N,3) m, ``radii`` (N,) m; ``parent`` id (-1 root),
    ``parent_index`` = index of the parent point where it starts, ``children`` ids."""

    id: int
    name: str
    parent: int
    parent_index: int
    generation: int
    points: np.ndarray
    radii: np.ndarray
    children: tuple[int, ...] = ()


@dataclass
class Target:
    """Named target inside the lumen: position (3,) m on branch ``branch_id``.
    ``deflection_deg``: angle between the branch direction and the main entry axis
    (bronchial tree), else None."""

    name: str
    position: np.ndarray
    branch_id: int
    deflection_deg: float | None = None


@dataclass
class EntryPoint:
    """Insertion pose: position (3,) m at an opening and unit inward ``direction``."""

    name: str
    position: np.ndarray
    direction: np.ndarray
    branch_id: int


@dataclass
class Anatomy:
    """A generated anatomy (all lengths m, local frame documented per params class).

    wall_*   closed watertight boundary of the tissue solid (outward normals);
    lumen_*  inner lumen surface with openings (normals into the lumen);
    tet_*    tetrahedral tissue volume (positive det[v1-v0, v2-v0, v3-v0]).
    """

    name: str
    params: dict
    wall_vertices: np.ndarray
    wall_faces: np.ndarray
    lumen_vertices: np.ndarray
    lumen_faces: np.ndarray
    tet_vertices: np.ndarray
    tets: np.ndarray
    branches: list[Branch]
    targets: dict[str, Target]
    entry_points: dict[str, EntryPoint]
    info: dict = field(default_factory=dict)

    def centerline_table(self) -> np.ndarray:
        """(N,5) array x, y, z, radius (m), branch_id."""
        rows = [np.column_stack([b.points, b.radii, np.full(len(b.radii), b.id)]) for b in self.branches]
        return np.vstack(rows)

    def wall_mesh(self):
        """Wall surface as a trimesh.Trimesh."""
        import trimesh

        return trimesh.Trimesh(self.wall_vertices, self.wall_faces, process=False)

    def lumen_mesh(self):
        """Lumen surface as a trimesh.Trimesh (open, normals into the lumen)."""
        import trimesh

        return trimesh.Trimesh(self.lumen_vertices, self.lumen_faces, process=False)


# ----------------------------------------------------------------------------- curve helpers
def _resample(points: np.ndarray, radii: np.ndarray, ds: float) -> tuple[np.ndarray, np.ndarray]:
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    n = max(2, int(np.ceil(s[-1] / ds)) + 1)
    t = np.linspace(0.0, s[-1], n)
    pts = np.stack([np.interp(t, s, points[:, k]) for k in range(3)], axis=1)
    return pts, np.interp(t, s, radii)


def _line(a, b, ra, rb, ds=0.002):
    a, b = np.asarray(a, float), np.asarray(b, float)
    n = max(1, int(np.ceil(np.linalg.norm(b - a) / ds)))
    t = np.linspace(0, 1, n + 1)
    return a + t[:, None] * (b - a), ra + t * (rb - ra)


def _catmull_rom(ctrl: np.ndarray, samples_per_span: int = 24) -> np.ndarray:
    """Centripetal-free uniform Catmull-Rom spline through ``ctrl`` (K,D), end points repeated."""
    P = np.vstack([2 * ctrl[0] - ctrl[1], ctrl, 2 * ctrl[-1] - ctrl[-2]])
    out = []
    for i in range(1, len(P) - 2):
        t = np.linspace(0, 1, samples_per_span, endpoint=False)[:, None]
        p0, p1, p2, p3 = P[i - 1], P[i], P[i + 1], P[i + 2]
        out.append(0.5 * ((2 * p1) + (-p0 + p2) * t + (2 * p0 - 5 * p1 + 4 * p2 - p3) * t**2 + (-p0 + 3 * p1 - 3 * p2 + p3) * t**3))
    out.append(ctrl[-1:])
    return np.vstack(out)


def _extension(p_end: np.ndarray, direction: np.ndarray, r: float) -> np.ndarray:
    """Straight continuation beyond an opening, rows (x, y, z, r), length 1.5 r."""
    return np.array([[*(p_end + 1.5 * r * direction), r]])


# ----------------------------------------------------------------------------- tubular pipeline
@dataclass
class _Spec:
    branches: list[TubeBranch]
    openings: list[Opening]
    opening_branch: list[int]
    targets: dict[str, tuple[np.ndarray, int, float | None]]
    entries: dict[str, tuple[np.ndarray, np.ndarray, int]]


def _build_tubular(name: str, p, spec: _Spec) -> Anatomy:
    t0 = time.perf_counter()
    net = TubeNetwork(spec.branches, spec.openings)
    verts, faces, info = lumen_surface(net, p.grid_spacing, p.edge_length)
    tv, tets = extrude_shell(net, verts, faces, info["opening_of_vertex"], p.wall_thickness, p.wall_layers)
    wall = boundary_faces(tets)
    used = np.unique(wall)
    remap = np.full(len(tv), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    branches = _branches_from_tubes(spec.branches)
    ainfo = {
        "lumen_volume_m3": float(info["closed_volume_m3"]),
        "grid_shape": list(info["grid_shape"]),
        "marching_cubes_faces": int(info["marching_cubes_faces"]),
        "wall_thickness_m": float(p.wall_thickness),
        "min_tet_volume_m3": float(tet_volumes(tv, tets).min()),
        "generation_time_s": time.perf_counter() - t0,
        "lumen_normals": "into the lumen",
        "wall_normals": "outward from the tissue solid",
        "openings": [
            {"name": o.name, "center": o.center, "outward_normal": o.normal, "radius": o.radius, "branch_id": bi}
            for o, bi in zip(spec.openings, spec.opening_branch)
        ],
    }
    return Anatomy(
        name=name,
        params=_params_dict(p),
        wall_vertices=tv[used],
        wall_faces=remap[wall],
        lumen_vertices=verts,
        lumen_faces=faces,
        tet_vertices=tv,
        tets=tets,
        branches=branches,
        targets={k: Target(k, np.asarray(v[0], float), int(v[1]), v[2]) for k, v in spec.targets.items()},
        entry_points={k: EntryPoint(k, np.asarray(v[0], float), unit_vector(v[1]), int(v[2])) for k, v in spec.entries.items()},
        info=ainfo,
    )


def _params_dict(p) -> dict:
    return json.loads(json.dumps(dataclasses.asdict(p)))


def _branches_from_tubes(tubes: list[TubeBranch]) -> list[Branch]:
    out = []
    for i, t in enumerate(tubes):
        out.append(Branch(i, t.name, t.parent, t.parent_index, t.generation, t.points, t.radii))
    for b in out:
        b.children = tuple(c.id for c in out if c.parent == b.id)
    return out


# ----------------------------------------------------------------------------- aortic arch
def _aortic_arch_spec(p: AorticArchParams) -> _Spec:
    R = p.arch_radius
    ra, rr, rd = p.ascending_diameter / 2, p.arch_diameter / 2, p.descending_diameter / 2
    zc = p.descending_length
    ds = 0.001
    desc_p, desc_r = _line([0, 0, 0], [0, 0, zc], rd, rd, ds)
    phi = np.linspace(0.0, np.pi, int(np.ceil(np.pi * R / ds)) + 1)
    arc = np.stack([-R + R * np.cos(phi), np.zeros_like(phi), zc + R * np.sin(phi)], axis=1)
    arc_r = np.interp(phi, [0, np.pi / 2, np.pi], [rd, rr, ra])
    asc_p, asc_r = _line([-2 * R, 0, zc], [-2 * R, 0, zc - p.ascending_length], ra, ra, ds)
    pts = np.vstack([desc_p, arc[1:], asc_p[1:]])
    rad = np.concatenate([desc_r, arc_r[1:], asc_r[1:]])
    down = np.array([0.0, 0.0, -1.0])
    main = TubeBranch(
        "aorta", pts, rad, -1, 0, 0, 0.0,
        extension_start=_extension(pts[0], down, rd),
        extension_end=_extension(pts[-1], down, ra),
    )
    tubes = [main]
    openings = [
        Opening("descending_aorta", pts[0].copy(), down, rd),
        Opening("aortic_root", pts[-1].copy(), down, ra),
    ]
    obranch = [0, 0]
    targets = {"arch_apex": (arc[len(arc) // 2], 0, None)}
    # aortic root target 10 mm above the valve plane
    targets["aortic_root"] = (pts[-1] + np.array([0, 0, 0.010]), 0, None)
    entries = {
        "descending_aorta": (pts[0], -down, 0),
        "aortic_root": (pts[-1], -down, 0),
    }
    n_desc = len(desc_p)
    for bname, dia, ang in (
        ("brachiocephalic", p.brachiocephalic_diameter, p.brachiocephalic_angle_deg),
        ("left_common_carotid", p.left_carotid_diameter, p.left_carotid_angle_deg),
        ("left_subclavian", p.left_subclavian_diameter, p.left_subclavian_angle_deg),
    ):
        a = np.radians(ang)
        k = int(np.argmin(np.abs(phi - a)))
        origin = arc[k]
        radial = np.array([np.cos(phi[k]), 0.0, np.sin(phi[k])])
        d = unit_vector(radial + p.branch_vertical_bias * np.array([0, 0, 1.0]))
        r = dia / 2
        bp, br = _line(origin, origin + p.branch_length * d, r, r, ds)
        tubes.append(TubeBranch(bname, bp, br, 0, n_desc - 1 + k, 1, p.blend, extension_end=_extension(bp[-1], d, r)))
        bi = len(tubes) - 1
        openings.append(Opening(bname, bp[-1].copy(), d, r))
        obranch.append(bi)
        targets[bname] = (origin + (rr + 0.012) * d, bi, None)
        entries[bname] = (bp[-1], -d, bi)
    return _Spec(tubes, openings, obranch, targets, entries)


# ----------------------------------------------------------------------------- bronchial tree
def _dir(theta_deg: float, psi_deg: float) -> np.ndarray:
    th, ps = np.radians(theta_deg), np.radians(psi_deg)
    return np.array([np.sin(th) * np.cos(ps), np.sin(th) * np.sin(ps), -np.cos(th)])


def _bronchial_tree_spec(p: BronchialTreeParams) -> _Spec:
    d = p.generation_diameters
    if len(d) < 5:
        raise ValueError(f"generation_diameters needs 5 entries (generations 0-4), got {len(d)}")
    t1, t2, t3, t4 = p.target_deflections_deg
    L, S = p.lobar_length, p.segmental_length
    # name, parent, generation, deflection (deg), azimuth (deg), length, target
    table = [
        ("trachea", None, 0, 0.0, 0.0, p.trachea_length, None),
        ("right_main", "trachea", 1, p.right_main_angle_deg, 180.0, p.right_main_length, None),
        ("left_main", "trachea", 1, p.left_main_angle_deg, 0.0, p.left_main_length, None),
        ("right_upper_lobe", "right_main", 2, 90.0, 180.0, L, None),
        ("bronchus_intermedius", "right_main", 2, 20.0, 180.0, 1.4 * L, None),
        ("right_B1_apical", "right_upper_lobe", 3, t4, 180.0, S, "target_4"),
        ("right_B2_posterior", "right_upper_lobe", 3, 95.0, -135.0, S, None),
        ("right_B3_anterior", "right_upper_lobe", 3, 85.0, 135.0, S, None),
        ("right_middle_lobe", "bronchus_intermedius", 3, t1, 135.0, S, "target_1"),
        ("right_lower_lobe", "bronchus_intermedius", 3, 15.0, 180.0, L, None),
        ("right_B6_superior", "right_lower_lobe", 4, t2, -90.0, S, "target_2"),
        ("right_basal", "right_lower_lobe", 4, 20.0, 180.0, S, None),
        ("left_upper_lobe", "left_main", 2, 80.0, 20.0, 0.8 * L, None),
        ("left_B1_2_apicoposterior", "left_upper_lobe", 3, 120.0, 0.0, S, None),
        ("lingula", "left_upper_lobe", 3, 60.0, 60.0, S, None),
        ("left_lower_lobe", "left_main", 2, 30.0, 0.0, L, None),
        ("left_B6_superior", "left_lower_lobe", 3, t3, -90.0, S, "target_3"),
        ("left_basal", "left_lower_lobe", 3, 20.0, 0.0, S, None),
    ]
    ids = {}
    tubes: list[TubeBranch] = []
    openings, obranch = [], []
    targets, entries = {}, {}
    has_child = {row[1] for row in table}
    axis = np.array([0.0, 0.0, -1.0])
    for name, parent, gen, th, ps, length, tgt in table:
        r = d[gen] / 2
        if parent is None:
            start = np.zeros(3)
            pidx, pid = 0, -1
        else:
            pid = ids[parent]
            start = tubes[pid].points[-1]
            pidx = len(tubes[pid].points) - 1
        direction = _dir(th, ps)
        pts, rad = _line(start, start + length * direction, r, r, 0.001)
        ext_start = _extension(pts[0], -direction, r) if parent is None else None
        terminal = name not in has_child
        ext_end = _extension(pts[-1], direction, r) if terminal else None
        tubes.append(TubeBranch(name, pts, rad, pid, pidx, gen, 0.0 if parent is None else p.blend, ext_start, ext_end))
        bi = len(tubes) - 1
        ids[name] = bi
        if parent is None:
            openings.append(Opening("trachea", pts[0].copy(), -direction, r))
            obranch.append(bi)
            entries["trachea"] = (pts[0], direction, bi)
        if terminal:
            openings.append(Opening(name, pts[-1].copy(), direction, r))
            obranch.append(bi)
        if tgt is not None:
            pos = pts[-1] - p.target_offset_from_end * direction
            v = pts[-1] - pts[0]
            defl = float(np.degrees(np.arccos(np.clip(unit_vector(v) @ axis, -1, 1))))
            targets[tgt] = (pos, bi, defl)
    return _Spec(tubes, openings, obranch, dict(sorted(targets.items())), entries)


# ----------------------------------------------------------------------------- stomach
def _stomach_spec(p: StomachParams) -> _Spec:
    ctrl = np.array(p.sac_control_points, float)
    if ctrl.ndim != 2 or ctrl.shape[1] != 3 or len(ctrl) < 3:
        raise ValueError("sac_control_points must be >= 3 rows of (x, z, radius)")
    c3 = np.column_stack([ctrl[:, 0], np.zeros(len(ctrl)), ctrl[:, 1], ctrl[:, 2]])
    curve = _catmull_rom(c3, 40)
    pts, rad = _resample(curve[:, :3], curve[:, 3], 0.002)
    dr = np.abs(np.diff(rad)) / np.linalg.norm(np.diff(pts, axis=0), axis=1)
    if dr.max() >= 0.9:
        raise ValueError(f"sac_control_points: radius changes too fast along the centerline (|dr/ds| = {dr.max():.2f} >= 0.9)")
    e_top = np.array([p.esophagus_top[0], 0.0, p.esophagus_top[1]])
    e_bot = np.array([p.esophagus_bottom[0], 0.0, p.esophagus_bottom[1]])
    shift = -e_top  # origin at the cardia entry
    pts = pts + shift
    e_top, e_bot = e_top + shift, e_bot + shift
    t_end = unit_vector(pts[-1] - pts[-4])
    sac = TubeBranch("sac", pts, rad, -1, 0, 0, 0.0, extension_end=_extension(pts[-1], t_end, rad[-1]))
    re = p.esophagus_diameter / 2
    ed = unit_vector(e_bot - e_top)
    ep, er = _line(e_top, e_bot, re, re, 0.001)
    # the oesophagus joins the sac at the centerline point nearest its lower end
    k = int(np.argmin(np.linalg.norm(pts - e_bot, axis=1)))
    ep = np.vstack([ep, pts[k]])
    er = np.append(er, re)
    eso = TubeBranch("esophagus", ep[::-1], er[::-1], 0, k, 1, p.blend, extension_end=_extension(e_top, -ed, re))
    openings = [Opening("cardia", e_top.copy(), -ed, re), Opening("pylorus", pts[-1].copy(), t_end, float(rad[-1]))]
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])

    def at(frac):
        return pts[int(np.argmin(np.abs(s - frac * s[-1])))]

    targets = {
        "fundus": (at(0.08), 0, None),
        "body": (at(0.35), 0, None),
        "antrum": (at(0.70), 0, None),
        "pylorus": (pts[-1] - 0.010 * t_end, 0, None),
    }
    entries = {"cardia": (e_top, ed, 1), "pylorus": (pts[-1], -t_end, 0)}
    return _Spec([sac, eso], openings, [1, 0], targets, entries)


# ----------------------------------------------------------------------------- phantom
def _fillet(path: np.ndarray, radius: float, ds: float) -> np.ndarray:
    """Replace interior corners of a 2-D polyline by tangent circular arcs of ``radius``."""
    out = [path[0]]
    for i in range(1, len(path) - 1):
        a, b, c = path[i - 1], path[i], path[i + 1]
        u, v = unit_vector(b - a, dim=2), unit_vector(c - b, dim=2)
        turn = np.arccos(np.clip(u @ v, -1, 1))
        if turn < 1e-6:
            out.append(b)
            continue
        t = radius * np.tan(turn / 2)
        lim = 0.5 * min(np.linalg.norm(b - a), np.linalg.norm(c - b))
        rr = radius if t <= lim else lim / np.tan(turn / 2)
        t = rr * np.tan(turn / 2)
        p0, p1 = b - u * t, b + v * t
        sgn = np.sign(u[0] * v[1] - u[1] * v[0])
        nrm = sgn * np.array([-u[1], u[0]])
        cen = p0 + nrm * rr
        a0 = np.arctan2(*(p0 - cen)[::-1])
        n = max(2, int(np.ceil(rr * turn / ds)))
        ang = a0 + sgn * np.linspace(0, turn, n + 1)
        out.extend(list(cen + rr * np.stack([np.cos(ang), np.sin(ang)], axis=1)))
    out.append(path[-1])
    return np.array(out)


def _build_phantom(p: VascularPhantomParams) -> Anatomy:
    from .phantom import mesh_channel_plate

    t0 = time.perf_counter()
    if not (len(p.paths) == len(p.parents) == len(p.names)):
        raise ValueError("paths, parents and names must have the same length")
    hw = 0.5 * p.channel_width
    L, W = p.plate_length, p.plate_width
    paths2d = [_fillet(np.array(pp, float), p.bend_radius, 0.0005) for pp in p.paths]
    ext_paths = []
    exits = []
    for i, pp in enumerate(paths2d):
        q = pp.copy()
        for end in (0, -1):
            e = q[end]
            on_edge = abs(e[0]) < 1e-12 or abs(e[0] - L) < 1e-12 or abs(e[1] + W / 2) < 1e-12 or abs(e[1] - W / 2) < 1e-12
            if on_edge:
                nb = q[1] if end == 0 else q[-2]
                out = unit_vector(e - nb, dim=2)
                exits.append((i, end, e.copy(), out))
                q = np.vstack([e + out * 2 * p.channel_width, q]) if end == 0 else np.vstack([q, e + out * 2 * p.channel_width])
        ext_paths.append(q)
    mesh = mesh_channel_plate(
        ext_paths, L, W, p.channel_width, p.channel_depth, p.floor_thickness,
        p.lid_thickness if p.lid else 0.0, p.lattice_spacing, p.boundary_spacing, p.channel_layers,
    )
    V, tets = mesh["vertices"], mesh["tets"]
    origin = np.array([paths2d[0][0][0], paths2d[0][0][1], 0.0])
    V = V - origin
    r = 0.5 * min(p.channel_width, p.channel_depth)
    branches = []
    for i, pp in enumerate(paths2d):
        pts3 = np.column_stack([pp, np.zeros(len(pp))]) - origin
        pts3, rad = _resample(pts3, np.full(len(pts3), r), 0.0005)
        parent = p.parents[i]
        pidx = 0 if parent < 0 else len(branches[parent].points) - 1
        if parent >= 0 and np.linalg.norm(branches[parent].points[pidx] - pts3[0]) > 1e-9:
            raise ValueError(f"paths[{i}] must start at the end of paths[{parent}]")
        branches.append(Branch(i, p.names[i], parent, pidx, 0 if parent < 0 else branches[parent].generation + 1, pts3, rad))
    for b in branches:
        b.children = tuple(c.id for c in branches if c.parent == b.id)
    entries, targets, openings = {}, {}, []
    for i, end, e, out in exits:
        pos = np.array([e[0], e[1], 0.0]) - origin
        nm = "inlet" if (i == 0 and end == 0) else f"outlet_{p.names[i]}"
        entries[nm] = EntryPoint(nm, pos, -np.array([out[0], out[1], 0.0]), i)
        openings.append({"name": nm, "center": pos, "outward_normal": np.array([out[0], out[1], 0.0]), "radius": r, "branch_id": i})
        if nm != "inlet":
            targets[nm] = Target(nm, pos - 0.005 * np.array([out[0], out[1], 0.0]), i)
    for b in branches:
        if b.children:
            targets[f"bifurcation_{b.name}"] = Target(f"bifurcation_{b.name}", b.points[-1].copy(), b.id)
    wall = mesh["wall_faces"]
    used = np.unique(wall)
    remap = np.full(len(V), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    lf = mesh["lumen_faces"]
    lu = np.unique(lf)
    lremap = np.full(len(V), -1, dtype=np.int64)
    lremap[lu] = np.arange(len(lu))
    info = {
        "wall_thickness_m": float(p.floor_thickness),
        "min_tet_volume_m3": float(tet_volumes(V, tets).min()),
        "conforming_fraction_2d": mesh["conforming_fraction"],
        "generation_time_s": time.perf_counter() - t0,
        "lumen_normals": "into the lumen",
        "wall_normals": "outward from the tissue solid",
        "openings": openings,
        "plate_bounds_m": [[-origin[0], -W / 2 - origin[1], float(mesh["z_levels"][0])],
                           [L - origin[0], W / 2 - origin[1], float(mesh["z_levels"][-1])]],
    }
    return Anatomy(
        name="vascular_phantom",
        params=_params_dict(p),
        wall_vertices=V[used],
        wall_faces=remap[wall],
        lumen_vertices=V[lu],
        lumen_faces=lremap[lf],
        tet_vertices=V,
        tets=tets,
        branches=branches,
        targets=targets,
        entry_points=entries,
        info=info,
    )


# ----------------------------------------------------------------------------- public API
def generate(name: str, params=None) -> Anatomy:
    """Generate anatomy ``name`` (one of ANATOMY_NAMES) from ``params`` (its dataclass; None = defaults).

    Deterministic: the same parameters give bit-identical arrays.
    """
    _check_name(name)
    p = default_params(name) if params is None else params
    if not isinstance(p, _PARAM_TYPES[name]):
        raise ValueError(f"params must be a {_PARAM_TYPES[name].__name__} for {name!r}, got {type(p).__name__}")
    if name == "vascular_phantom":
        return _build_phantom(p)
    spec = {"aortic_arch": _aortic_arch_spec, "bronchial_tree": _bronchial_tree_spec, "stomach": _stomach_spec}[name](p)
    return _build_tubular(name, p, spec)


# ----------------------------------------------------------------------------- files
_FMT = "%.7f"


def _write_obj(path: Path, v: np.ndarray, f: np.ndarray, comment: str) -> None:
    with open(path, "w", newline="\n") as fh:
        fh.write(f"# {comment}\n# units: m\n")
        np.savetxt(fh, v, fmt="v " + " ".join([_FMT] * 3))
        np.savetxt(fh, f + 1, fmt="f %d %d %d")


def _write_stl(path: Path, v: np.ndarray, f: np.ndarray, comment: str) -> None:
    tri = v[f].astype(np.float64)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    rec = np.zeros(len(f), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    rec["n"] = n
    rec["v"] = tri
    header = comment.encode("ascii")[:80].ljust(80, b" ")
    with open(path, "wb") as fh:
        fh.write(header)
        fh.write(struct.pack("<I", len(f)))
        fh.write(rec.tobytes())


def _write_vtk(path: Path, v: np.ndarray, t: np.ndarray, comment: str) -> None:
    with open(path, "w", newline="\n") as fh:
        fh.write(f"# vtk DataFile Version 3.0\n{comment}\nASCII\nDATASET UNSTRUCTURED_GRID\n")
        fh.write(f"POINTS {len(v)} double\n")
        np.savetxt(fh, v, fmt=" ".join([_FMT] * 3))
        fh.write(f"CELLS {len(t)} {5 * len(t)}\n")
        np.savetxt(fh, np.column_stack([np.full(len(t), 4), t]), fmt="%d")
        fh.write(f"CELL_TYPES {len(t)}\n")
        np.savetxt(fh, np.full((len(t), 1), 10), fmt="%d")


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        return float(f"{float(x):.9g}")
    if isinstance(x, (np.integer,)):
        return int(x)
    return x



def write_anatomy(anatomy: Anatomy, out_dir) -> dict[str, Path]:
    """Write ``<name>_wall.stl``, ``_wall.obj``, ``_lumen.obj``, ``_tissue.vtk``,
    ``_centerline.csv`` and ``_meta.json`` into ``out_dir``; returns {kind: path}.

    Coordinates are written in metres with 7 decimals (0.1 um); the outputs are
    byte-identical for identical anatomies (no time stamps; generation time is
    not written).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    a = anatomy
    n = a.name
    paths = {
        "wall_stl": out / f"{n}_wall.stl",
        "wall_obj": out / f"{n}_wall.obj",
        "lumen_obj": out / f"{n}_lumen.obj",
        "tissue_vtk": out / f"{n}_tissue.vtk",
        "centerline_csv": out / f"{n}_centerline.csv",
        "meta_json": out / f"{n}_meta.json",
    }
    _write_stl(paths["wall_stl"], a.wall_vertices, a.wall_faces, f"magdrake {n} wall (closed, outward normals), units m")
    _write_obj(paths["wall_obj"], a.wall_vertices, a.wall_faces, f"magdrake {n} wall surface: closed, watertight, outward normals")
    _write_obj(paths["lumen_obj"], a.lumen_vertices, a.lumen_faces, f"magdrake {n} lumen surface: open at the openings, normals into the lumen")
    _write_vtk(paths["tissue_vtk"], a.tet_vertices, a.tets, f"magdrake {n} tissue tetrahedra, units m")
    with open(paths["centerline_csv"], "w", newline="\n") as fh:
        fh.write("x_m,y_m,z_m,radius_m,branch_id\n")
        np.savetxt(fh, a.centerline_table(), fmt=[_FMT] * 4 + ["%d"], delimiter=",")
    info = {k: v for k, v in a.info.items() if k != "generation_time_s"}
    meta = {
        "name": n,
        "units": "m",
        "frame": "local; origin at the primary entry point (see the params class docstring)",
        "files": {k: p.name for k, p in paths.items()},
        "parameters": a.params,
        "branches": [
            {"id": b.id, "name": b.name, "parent": b.parent, "parent_index": b.parent_index,
             "generation": b.generation, "children": list(b.children), "n_points": len(b.radii)}
            for b in a.branches
        ],
        "targets": {k: {"position": t.position, "branch_id": t.branch_id, "deflection_deg": t.deflection_deg}
                    for k, t in a.targets.items()},
        "entry_points": {k: {"position": e.position, "direction": e.direction, "branch_id": e.branch_id}
                         for k, e in a.entry_points.items()},
        "info": info,
    }
    with open(paths["meta_json"], "w", newline="\n") as fh:
        json.dump(_jsonable(meta), fh, indent=1, sort_keys=False)
        fh.write("\n")
    return paths


def _read_obj(path: Path) -> tuple[np.ndarray, np.ndarray]:
    v, f = [], []
    with open(path) as fh:
        for line in fh:
            if line.startswith("v "):
                v.append([float(x) for x in line.split()[1:4]])
            elif line.startswith("f "):
                f.append([int(x.split("/")[0]) - 1 for x in line.split()[1:4]])
    return np.array(v, float).reshape(-1, 3), np.array(f, np.int64).reshape(-1, 3)


def _read_vtk(path: Path) -> tuple[np.ndarray, np.ndarray]:
    with open(path) as fh:
        lines = fh.read().split("\n")
    i = next(k for k, s in enumerate(lines) if s.startswith("POINTS"))
    npts = int(lines[i].split()[1])
    pts = np.loadtxt(lines[i + 1: i + 1 + npts]).reshape(-1, 3)
    j = next(k for k, s in enumerate(lines) if s.startswith("CELLS"))
    ncell = int(lines[j].split()[1])
    cells = np.loadtxt(lines[j + 1: j + 1 + ncell], dtype=np.int64).reshape(-1, 5)
    if np.any(cells[:, 0] != 4):
        raise ValueError(f"{path}: only tetrahedral cells are supported")
    return pts, cells[:, 1:]


def anatomy_mesh_files(directory, name: str) -> list[Path]:
    """The text files :func:`read_anatomy_meshes` parses (for a cache key)."""
    d = Path(directory)
    _check_name(name)
    return [d / f"{name}_wall.obj", d / f"{name}_lumen.obj", d / f"{name}_tissue.vtk", d / f"{name}_centerline.csv"]


def read_anatomy_meshes(directory, name: str) -> dict:
    """The arrays of an anatomy written by :func:`write_anatomy` (the slow part of reading it:
    text meshes): wall_v, wall_f, lumen_v, lumen_f, tet_v, tets, centerline."""
    wall, lumen, tissue, centerline = anatomy_mesh_files(directory, name)
    wv, wf = _read_obj(wall)
    lv, lf = _read_obj(lumen)
    tv, tt = _read_vtk(tissue)
    table = np.loadtxt(centerline, delimiter=",", skiprows=1).reshape(-1, 5)
    return dict(wall_v=wv, wall_f=wf, lumen_v=lv, lumen_f=lf, tet_v=tv, tets=tt, centerline=table)


def read_anatomy(directory, name: str, meshes: dict | None = None) -> Anatomy:
    """Read an anatomy written by :func:`write_anatomy` from ``directory`` (``meshes``: the
    arrays of :func:`read_anatomy_meshes` when the caller has them already, e.g. cached)."""
    d = Path(directory)
    _check_name(name)
    with open(d / f"{name}_meta.json") as fh:
        meta = json.load(fh)
    a = read_anatomy_meshes(d, name) if meshes is None else meshes
    wv, wf, lv, lf = a["wall_v"], a["wall_f"], a["lumen_v"], a["lumen_f"]
    tv, tt, table = a["tet_v"], a["tets"], a["centerline"]
    branches = []
    for b in meta["branches"]:
        rows = table[table[:, 4].astype(int) == b["id"]]
        branches.append(Branch(b["id"], b["name"], b["parent"], b["parent_index"], b["generation"],
                               rows[:, :3].copy(), rows[:, 3].copy(), tuple(b["children"])))
    targets = {k: Target(k, np.array(t["position"]), t["branch_id"], t["deflection_deg"]) for k, t in meta["targets"].items()}
    entries = {k: EntryPoint(k, np.array(e["position"]), np.array(e["direction"]), e["branch_id"])
               for k, e in meta["entry_points"].items()}
    return Anatomy(name, meta["parameters"], wv, wf, lv, lf, tv, tt, branches, targets, entries, meta["info"])


def bundled_anatomy_dir() -> Path:
    """The repository's committed ``anatomies/`` directory."""
    return Path(__file__).resolve().parents[3] / "anatomies"


def load_bundled_anatomy(name: str) -> Anatomy:
    """Read the committed files of anatomy ``name`` from the repository's ``anatomies/``."""
    return read_anatomy(bundled_anatomy_dir(), _check_name(name))


def generate_and_write(name: str, out_dir, params=None) -> dict[str, Path]:
    """Generate anatomy ``name`` and write its files into ``out_dir``; returns {kind: path}."""
    return write_anatomy(generate(name, params), out_dir)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m magdrake.models.anatomy.procedural", description=__doc__.split("\n")[0])
    ap.add_argument("names", nargs="*", help=f"anatomies to generate: {', '.join(ANATOMY_NAMES)}")
    ap.add_argument("--all", action="store_true", help="generate all anatomies")
    ap.add_argument("--out", default="anatomies", help="output directory (default: anatomies)")
    args = ap.parse_args(argv)
    names = list(ANATOMY_NAMES) if args.all else args.names
    if not names:
        ap.error("give anatomy names or --all")
    for nm in names:
        t0 = time.perf_counter()
        paths = generate_and_write(nm, args.out)
        dt = time.perf_counter() - t0
        sizes = ", ".join(f"{p.name} {p.stat().st_size / 1e6:.2f} MB" for p in paths.values())
        print(f"{nm}: {dt:.1f} s; {sizes}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

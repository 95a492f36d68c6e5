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

Parameters: :mod:`.params`; the data model: :mod:`.data_model`; files: :mod:`.anatomy_files`.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..vectors import unit_vector
from .anatomy_files import write_anatomy
from .data_model import Anatomy, Branch, EntryPoint, Target
from .meshing import boundary_faces, extrude_shell, lumen_surface, tet_volumes
from .params import (ANATOMY_NAMES, PARAM_TYPES, AorticArchParams, BronchialTreeParams, StomachParams,
                     VascularPhantomParams, check_anatomy_name, default_params)
from .sdf import Opening, TubeBranch, TubeNetwork

__all__ = ["generate", "generate_and_write", "main"]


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
    check_anatomy_name(name)
    p = default_params(name) if params is None else params
    if not isinstance(p, PARAM_TYPES[name]):
        raise ValueError(f"params must be a {PARAM_TYPES[name].__name__} for {name!r}, got {type(p).__name__}")
    if name == "vascular_phantom":
        return _build_phantom(p)
    spec = {"aortic_arch": _aortic_arch_spec, "bronchial_tree": _bronchial_tree_spec, "stomach": _stomach_spec}[name](p)
    return _build_tubular(name, p, spec)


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

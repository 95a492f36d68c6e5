"""Inspection and conservative repair of anatomy meshes (surfaces and tetrahedral volumes).

Topology facts used (standard, e.g. Botsch et al., *Polygon Mesh Processing*, 2010, ch. 1):
for an orientable 2-manifold with C components, B boundary loops and Euler characteristic
chi = V - E + F, the total genus is g = (2 C - B - chi) / 2. A closed thick vessel wall that is a
sphere with k tube ends (inner and outer surface joined by an annular rim at each end) has
genus k - 1, so a closed wall of genus g is consistent with g + 1 openings.

Tet quality is the normalised radius ratio q = 3 r_in / R_circ in [0, 1] (1 for the regular
tetrahedron, 0 for a degenerate one), with r_in = 3 V / S (S = total face area) and
R_circ = sqrt((aA + bB + cC)(aA + bB - cC)(aA - bB + cC)(-aA + bB + cC)) / (24 V), where (a, A),
(b, B), (c, C) are the lengths of the three pairs of opposite edges (Crelle's formula).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .io import DEFAULT_SIZE_LIMITS_M, SURFACE_EXTENSIONS, VOLUME_EXTENSIONS, load_surface
from .tet_mesh import interior_vertex_mask, problematic_simplices, tet_boundary_faces, tet_signed_volumes
from .volume_io import load_volume
from .mesh_queries import boundary_loops, count_components, edge_face_counts, winding_consistent

__all__ = [
    "Opening",
    "MeshReport",
    "VolumeReport",
    "boundary_loops",
    "count_components",
    "edge_face_counts",
    "inspect_surface",
    "inspect_volume",
    "repair_surface",
    "report_text",
    "inspect_file",
    "tet_radius_ratio",
]

DEFAULT_SLIVER_THRESHOLD = 0.1


@dataclass
class Opening:
    """A boundary loop of an open surface (a hole: usually a vessel end)."""

    center_m: np.ndarray  # (3,)
    diameter_m: float  # 2 x mean distance of the loop vertices from their centroid
    normal: np.ndarray  # (3,) unit normal of the best-fit plane (sign arbitrary)
    n_edges: int


@dataclass
class MeshReport:
    source: str
    n_vertices: int
    n_faces: int
    bbox_min_m: np.ndarray
    bbox_size_m: np.ndarray
    bbox_diagonal_m: float
    size_plausible: bool
    area_m2: float
    watertight: bool
    winding_consistent: bool
    n_nonmanifold_edges: int
    n_boundary_edges: int
    openings: list[Opening]
    n_components: int
    euler_characteristic: int
    genus: int | None
    volume_m3: float | None
    n_duplicate_vertices: int
    n_merged_vertices_on_load: int
    n_degenerate_faces: int
    n_duplicate_faces: int
    defects: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


@dataclass
class VolumeReport:
    source: str
    n_vertices: int
    n_tets: int
    bbox_size_m: np.ndarray
    volume_m3: float
    n_inverted: int
    n_inverted_fixed_on_load: int
    n_degenerate: int
    n_interior_vertices: int
    n_boundary_vertices: int
    n_boundary_faces: int
    boundary_watertight: bool
    boundary_genus: int | None
    radius_ratio_min: float
    radius_ratio_median: float
    sliver_threshold: float
    n_slivers: int
    problematic: dict
    soft_ok: bool
    soft_reason: str
    defects: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


# ----------------------------------------------------------------------------------------------
def _opening_of(vertices: np.ndarray, loop: np.ndarray) -> Opening:
    p = vertices[loop]
    c = p.mean(axis=0)
    _, _, vt = np.linalg.svd(p - c, full_matrices=False)
    return Opening(
        center_m=c,
        diameter_m=float(2.0 * np.linalg.norm(p - c, axis=1).mean()),
        normal=vt[-1],
        n_edges=len(loop),
    )


def inspect_surface(mesh, *, size_limits=DEFAULT_SIZE_LIMITS_M) -> MeshReport:
    """Topology, geometry and defects of a triangle surface (``trimesh.Trimesh``, metres)."""
    v = np.asarray(mesh.vertices, dtype=float)
    f = np.asarray(mesh.faces, dtype=np.int64)
    source = str(getattr(mesh, "metadata", {}).get("source", "<mesh>"))
    if len(v) == 0 or len(f) == 0:
        raise ValueError(f"{source}: empty mesh ({len(v)} vertices, {len(f)} faces)")
    bmin, bmax = v.min(axis=0), v.max(axis=0)
    diag = float(np.linalg.norm(bmax - bmin))
    uniq_e, counts = edge_face_counts(f)
    n_nonmanifold = int((counts > 2).sum())
    n_boundary = int((counts == 1).sum())
    loops = boundary_loops(f) if n_boundary else []
    openings = [_opening_of(v, lp) for lp in loops]
    tri = v[f]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    areas = 0.5 * np.linalg.norm(cross, axis=1)
    repeated = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2])
    n_degenerate = int((repeated | (areas <= 1e-12 * max(diag, 1e-300) ** 2)).sum())
    n_dup_faces = int(len(f) - len(np.unique(np.sort(f, axis=1), axis=0)))
    n_dup_verts = int(len(v) - len(np.unique(np.round(v / max(diag, 1e-300) * 1e9), axis=0)))
    used = np.unique(f)
    chi = int(len(used) - len(uniq_e) + len(f))
    n_comp = count_components(len(v), f)
    winding = winding_consistent(f)
    watertight = n_boundary == 0 and n_nonmanifold == 0
    genus = None
    if n_nonmanifold == 0 and winding:
        g2 = 2 * n_comp - len(loops) - chi
        genus = g2 // 2 if g2 % 2 == 0 and g2 >= 0 else None
    volume = None
    if watertight and winding:
        volume = float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0)
    lo, hi = size_limits if size_limits is not None else (0.0, np.inf)
    plausible = bool(lo <= diag <= hi)
    merged = int(getattr(mesh, "metadata", {}).get("merged_vertices", 0))
    rep = MeshReport(
        source=source,
        n_vertices=len(v),
        n_faces=len(f),
        bbox_min_m=bmin,
        bbox_size_m=bmax - bmin,
        bbox_diagonal_m=diag,
        size_plausible=plausible,
        area_m2=float(areas.sum()),
        watertight=watertight,
        winding_consistent=winding,
        n_nonmanifold_edges=n_nonmanifold,
        n_boundary_edges=n_boundary,
        openings=openings,
        n_components=n_comp,
        euler_characteristic=chi,
        genus=genus,
        volume_m3=volume,
        n_duplicate_vertices=n_dup_verts,
        n_merged_vertices_on_load=merged,
        n_degenerate_faces=n_degenerate,
        n_duplicate_faces=n_dup_faces,
    )
    d, nt = rep.defects, rep.notes
    if not plausible:
        d.append(
            f"bounding-box diagonal {diag:.4g} m is outside the plausible anatomy range "
            f"[{lo:g}, {hi:g}] m: check the scale/unit fields"
        )
    if not watertight:
        d.append(
            f"not watertight: {n_boundary} boundary edges in {len(loops)} loop(s)"
            + (f", {n_nonmanifold} non-manifold edges" if n_nonmanifold else "")
            + " (open boundary loops are usually vessel ends; they are reported, not filled)"
        )
    elif n_nonmanifold:
        d.append(f"{n_nonmanifold} non-manifold edges (shared by more than two faces)")
    if not winding:
        d.append("face winding is inconsistent (some neighbouring faces have opposite orientation)")
    if n_degenerate:
        d.append(f"{n_degenerate} degenerate (zero-area) faces")
    if n_dup_faces:
        d.append(f"{n_dup_faces} duplicate faces")
    if n_dup_verts:
        d.append(f"{n_dup_verts} duplicate (coincident, unmerged) vertices")
    if volume is not None and abs(volume) <= 1e-9 * diag**3:
        d.append("closed surface encloses no volume (flat or zero-thickness mesh)")
    elif volume is not None and volume < 0:
        d.append("closed surface has negative signed volume: normals point inwards")
    if n_comp > 1:
        nt.append(f"{n_comp} connected components (e.g. separate inner and outer surfaces)")
    if watertight and genus is not None and n_comp == 1:
        if genus == 0:
            nt.append("closed genus-0 surface: either a capped lumen or a wall without openings")
        else:
            nt.append(
                f"closed surface of genus {genus}: consistent with a thick wall (inner and outer "
                f"surface joined at the ends) with {genus + 1} openings"
            )
    if merged:
        nt.append(f"{merged} coincident vertices were merged on load (normal for STL)")
    return rep


def tet_radius_ratio(vertices: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """Normalised radius ratio q = 3 r_in / R_circ per tet (see module docstring)."""
    v = np.asarray(vertices, dtype=float)
    t = np.asarray(tets, dtype=np.int64)
    p = [v[t[:, i]] for i in range(4)]
    vol = np.abs(tet_signed_volumes(v, t))

    def area(a, b, c):
        return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)

    s = area(p[1], p[2], p[3]) + area(p[0], p[2], p[3]) + area(p[0], p[1], p[3]) + area(p[0], p[1], p[2])
    r_in = 3.0 * vol / np.maximum(s, 1e-300)

    def ln(a, b):
        return np.linalg.norm(a - b, axis=1)

    aa = ln(p[0], p[1]) * ln(p[2], p[3])
    bb = ln(p[0], p[2]) * ln(p[1], p[3])
    cc = ln(p[0], p[3]) * ln(p[1], p[2])
    prod = (aa + bb + cc) * (aa + bb - cc) * (aa - bb + cc) * (-aa + bb + cc)
    r_circ = np.sqrt(np.maximum(prod, 0.0)) / np.maximum(24.0 * vol, 1e-300)
    q = np.where(vol > 0, 3.0 * r_in / np.maximum(r_circ, 1e-300), 0.0)
    return np.clip(q, 0.0, 1.0)


def inspect_volume(
    vertices: np.ndarray,
    tets: np.ndarray,
    *,
    sliver_threshold: float = DEFAULT_SLIVER_THRESHOLD,
    source: str = "<volume>",
    n_inverted_fixed_on_load: int = 0,
) -> VolumeReport:
    """Element counts, orientation, quality and soft-body suitability of a tet mesh (metres)."""
    v = np.asarray(vertices, dtype=float)
    t = np.asarray(tets, dtype=np.int64)
    if len(v) == 0 or len(t) == 0:
        raise ValueError(f"{source}: empty volume mesh ({len(v)} vertices, {len(t)} tets)")
    if t.ndim != 2 or t.shape[1] != 4:
        raise ValueError(f"{source}: tets must have shape (k, 4), got {t.shape}")
    vol = tet_signed_volumes(v, t)
    diag = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))
    degenerate = np.abs(vol) <= 1e-12 * diag**3
    q = tet_radius_ratio(v, t)
    bf = tet_boundary_faces(np.where((vol < 0)[:, None], t[:, [0, 1, 3, 2]], t))
    interior = interior_vertex_mask(len(v), t)
    n_int = int(interior.sum())
    n_used = int(len(np.unique(t)))
    b_edges, b_counts = edge_face_counts(bf)
    b_watertight = bool(np.all(b_counts == 2))
    b_genus = None
    if b_watertight and winding_consistent(bf):
        chi = len(np.unique(bf)) - len(b_edges) + len(bf)
        comps = count_components(len(v), bf)
        if (2 * comps - chi) % 2 == 0:
            b_genus = (2 * comps - chi) // 2
    prob = problematic_simplices(v, np.where((vol < 0)[:, None], t[:, [0, 1, 3, 2]], t))
    if n_int == 0:
        soft_ok, reason = False, (
            "no interior vertices: a compliant hydroelastic pressure field (zero on the boundary, "
            "linear per tet) would vanish everywhere; fix: environment.refine_volume: true in the scenario "
            "(--set environment.refine_volume=true; Python: refine_volume_for_soft()) or a remesh with interior nodes"
        )
    elif degenerate.any():
        soft_ok, reason = False, f"{int(degenerate.sum())} degenerate tets"
    else:
        soft_ok, reason = True, f"{n_int} interior vertices"
        if prob["tets"] or prob["faces"] or prob["edges"]:
            reason += (
                f"; {prob['tets']} tets, {prob['faces']} interior faces and {prob['edges']} "
                "interior edges have all vertices on the boundary (zero pressure there; "
                "environment.refine_volume: true, or refine_volume_for_soft(), removes them)"
            )
    rep = VolumeReport(
        source=source,
        n_vertices=n_used,
        n_tets=len(t),
        bbox_size_m=v.max(axis=0) - v.min(axis=0),
        volume_m3=float(np.abs(vol).sum()),
        n_inverted=int((vol < 0).sum()),
        n_inverted_fixed_on_load=int(n_inverted_fixed_on_load),
        n_degenerate=int(degenerate.sum()),
        n_interior_vertices=n_int,
        n_boundary_vertices=int(n_used - n_int),
        n_boundary_faces=len(bf),
        boundary_watertight=b_watertight,
        boundary_genus=b_genus,
        radius_ratio_min=float(q.min()),
        radius_ratio_median=float(np.median(q)),
        sliver_threshold=float(sliver_threshold),
        n_slivers=int((q < sliver_threshold).sum()),
        problematic=prob,
        soft_ok=soft_ok,
        soft_reason=reason,
    )
    if rep.n_inverted:
        rep.defects.append(f"{rep.n_inverted} inverted tets (negative signed volume)")
    if n_inverted_fixed_on_load:
        rep.notes.append(f"{n_inverted_fixed_on_load} inverted tets were fixed on load")
    if rep.n_degenerate:
        rep.defects.append(f"{rep.n_degenerate} degenerate (zero-volume) tets")
    if n_int == 0:
        rep.defects.append("no interior vertices: cannot be used as a soft (compliant hydroelastic) body")
    if rep.n_slivers:
        rep.defects.append(
            f"{rep.n_slivers} slivers (radius ratio < {sliver_threshold:g}) of {len(t)} tets"
        )
    if not b_watertight:
        rep.defects.append("boundary surface is not watertight (the tet mesh is not conforming)")
    return rep


def repair_surface(mesh):
    """Conservative repair -> ``(repaired copy, list of actions taken or refused)``.

    Merges coincident vertices, removes degenerate and duplicate faces and unreferenced
    vertices, makes the winding consistent and (for closed surfaces) the normals outward
    (trimesh.repair.fix_winding / fix_inversion). Openings are NOT filled (they are usually real
    vessel ends); non-manifold edges are counted, not removed.
    """
    import trimesh

    m = mesh.copy()
    actions: list[str] = []
    n = len(m.vertices)
    m.merge_vertices()
    if len(m.vertices) != n:
        actions.append(f"merged {n - len(m.vertices)} coincident vertices")
    f = np.asarray(m.faces)
    tri = m.vertices[f]
    diag = float(np.linalg.norm(m.bounds[1] - m.bounds[0]))
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    repeated = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2])
    good = ~(repeated | (area <= 1e-12 * diag**2))
    if not good.all():
        m.update_faces(good)
        actions.append(f"removed {int((~good).sum())} degenerate faces")
    _, first = np.unique(np.sort(m.faces, axis=1), axis=0, return_index=True)
    if len(first) != len(m.faces):
        keep = np.zeros(len(m.faces), dtype=bool)
        keep[first] = True
        actions.append(f"removed {int(len(m.faces) - len(first))} duplicate faces")
        m.update_faces(keep)
    n = len(m.vertices)
    m.remove_unreferenced_vertices()
    if len(m.vertices) != n:
        actions.append(f"removed {n - len(m.vertices)} unreferenced vertices")
    if not winding_consistent(np.asarray(m.faces)):
        trimesh.repair.fix_winding(m)
        if winding_consistent(np.asarray(m.faces)):
            actions.append("made face winding consistent")
        else:
            actions.append("could not make the winding consistent (non-orientable or non-manifold)")
    rep = inspect_surface(m, size_limits=None)
    if rep.watertight and rep.volume_m3 is not None and rep.volume_m3 < 0:
        m.invert()
        actions.append("inverted all faces so that normals point outwards (volume was negative)")
    m._cache.clear()
    if rep.n_nonmanifold_edges:
        actions.append(f"NOT repaired: {rep.n_nonmanifold_edges} non-manifold edges remain")
    if rep.openings:
        actions.append(
            f"NOT filled: {len(rep.openings)} opening(s) (boundary loops) kept, since they are "
            "usually real vessel ends; cap them explicitly if the surface must be closed"
        )
    if not actions:
        actions.append("nothing to repair")
    return m, actions


# ----------------------------------------------------------------------------------------------
def _fmt_vec(x, unit="m", prec=4) -> str:
    return "(" + ", ".join(f"{float(c):.{prec}g}" for c in x) + f") {unit}"


def report_text(report) -> str:
    """Human-readable multi-line summary of a MeshReport or VolumeReport."""
    lines: list[str] = []
    if isinstance(report, MeshReport):
        r = report
        lines.append(f"surface mesh: {r.source}")
        lines.append(f"  vertices {r.n_vertices}, faces {r.n_faces}, components {r.n_components}")
        lines.append(
            f"  bounding box {_fmt_vec(r.bbox_size_m)}, diagonal {r.bbox_diagonal_m:.4g} m"
            + ("" if r.size_plausible else "  <-- IMPLAUSIBLE SIZE: check scale/unit")
        )
        lines.append(f"  area {r.area_m2:.4g} m^2"
                     + (f", enclosed volume {r.volume_m3:.4g} m^3" if r.volume_m3 is not None else ""))
        lines.append(
            f"  watertight {'yes' if r.watertight else 'no'}, winding consistent "
            f"{'yes' if r.winding_consistent else 'no'}, non-manifold edges {r.n_nonmanifold_edges}, "
            f"boundary edges {r.n_boundary_edges}"
        )
        g = "n/a (non-manifold or inconsistent winding)" if r.genus is None else str(r.genus)
        lines.append(f"  Euler characteristic {r.euler_characteristic}, genus {g}")
        lines.append(
            f"  degenerate faces {r.n_degenerate_faces}, duplicate faces {r.n_duplicate_faces}, "
            f"duplicate vertices {r.n_duplicate_vertices} (merged on load: {r.n_merged_vertices_on_load})"
        )
        lines.append(f"  openings (boundary loops): {len(r.openings)}")
        for i, o in enumerate(r.openings):
            lines.append(
                f"    [{i}] centre {_fmt_vec(o.center_m)}, diameter {o.diameter_m * 1e3:.3g} mm, "
                f"{o.n_edges} edges"
            )
    elif isinstance(report, VolumeReport):
        r = report
        lines.append(f"tetrahedral mesh: {r.source}")
        lines.append(f"  vertices {r.n_vertices} (interior {r.n_interior_vertices}, boundary "
                     f"{r.n_boundary_vertices}), tets {r.n_tets}")
        lines.append(f"  bounding box {_fmt_vec(r.bbox_size_m)}, volume {r.volume_m3:.4g} m^3")
        lines.append(f"  inverted tets {r.n_inverted} (fixed on load: {r.n_inverted_fixed_on_load}), "
                     f"degenerate {r.n_degenerate}")
        lines.append(
            f"  quality (radius ratio 3 r_in/R_circ): min {r.radius_ratio_min:.3g}, median "
            f"{r.radius_ratio_median:.3g}; slivers (< {r.sliver_threshold:g}): {r.n_slivers}"
        )
        g = "n/a" if r.boundary_genus is None else str(r.boundary_genus)
        lines.append(f"  boundary surface: {r.n_boundary_faces} triangles, watertight "
                     f"{'yes' if r.boundary_watertight else 'no'}, genus {g}")
        lines.append(f"  soft (compliant hydroelastic) use: {'OK' if r.soft_ok else 'NOT POSSIBLE'} "
                     f"- {r.soft_reason}")
    else:
        raise ValueError(f"report must be a MeshReport or VolumeReport, got {type(report).__name__}")
    if report.defects:
        lines.append("  defects:")
        lines += [f"    - {d}" for d in report.defects]
    else:
        lines.append("  defects: none found")
    if report.notes:
        lines.append("  notes:")
        lines += [f"    - {n}" for n in report.notes]
    return "\n".join(lines)


def inspect_file(path, scale: float = 1.0, unit: str | None = None) -> str:
    """Load a surface (.stl/.obj/.ply) or volume (.msh/.vtk) and return its report text.

    The size check is turned into a reported defect instead of an error, so that a wrong
    scale can be diagnosed; other load errors (missing file, empty mesh, ...) propagate.
    """
    p = Path(path)
    ext = p.suffix.lower()
    header = f"scale {scale!r}, unit {unit!r}"
    if ext in SURFACE_EXTENSIONS:
        mesh = load_surface(p, scale=scale, unit=unit, size_limits=None)
        return report_text(inspect_surface(mesh)) + f"\n  ({header})"
    if ext in VOLUME_EXTENSIONS:
        verts, tets, info = load_volume(p, scale=scale, unit=unit, size_limits=None, return_info=True)
        rep = inspect_volume(verts, tets, source=str(p), n_inverted_fixed_on_load=info.n_inverted_fixed)
        diag = float(np.linalg.norm(rep.bbox_size_m))
        lo, hi = DEFAULT_SIZE_LIMITS_M
        if not lo <= diag <= hi:
            rep.defects.insert(0, f"bounding-box diagonal {diag:.4g} m is outside the plausible "
                                  f"anatomy range [{lo:g}, {hi:g}] m: check the scale/unit fields")
        if info.n_unused_vertices_removed:
            rep.notes.append(f"{info.n_unused_vertices_removed} nodes not used by any tet were dropped")
        return report_text(rep) + f"\n  ({header})"
    raise ValueError(
        f"{p}: unsupported extension {ext!r}; expected one of "
        f"{', '.join(SURFACE_EXTENSIONS + VOLUME_EXTENSIONS)}"
    )

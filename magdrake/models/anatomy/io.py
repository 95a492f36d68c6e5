"""Import of third-party anatomy meshes (surfaces and tetrahedral volumes) in SI units.

Surfaces (STL, OBJ, PLY) are read with trimesh; volumes (Gmsh ``.msh`` v2/v4, ASCII or binary,
and legacy VTK unstructured grids) with meshio. Every loader converts to metres
(``x_m = scale * unit_factor * x_file``), then applies an optional rigid pose
(``x_world = R x_m + p``), and checks at load time that the result is plausible for an anatomy.

Drake output: :func:`write_vtk_tets` writes the legacy ASCII VTK unstructured grid (cell type 10,
linear tetrahedron) that ``pydrake.geometry.Mesh`` accepts as a compliant-hydroelastic volume.
Drake (like Gmsh) expects every tetrahedron (a, b, c, d) to have positive signed volume
``V = det[b - a, c - a, d - a] / 6``; inverted elements are repaired by swapping two vertices.

No Drake import here (``magdrake.models`` is pure numpy); the Drake round trip is tested in
``tests/test_anatomy_import.py``.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = [
    "MeshError",
    "UNIT_FACTORS",
    "SURFACE_EXTENSIONS",
    "VOLUME_EXTENSIONS",
    "DEFAULT_SIZE_LIMITS_M",
    "VolumeInfo",
    "unit_factor",
    "pose_matrix",
    "apply_pose",
    "load_surface",
    "load_volume",
    "tet_signed_volumes",
    "fix_tet_orientation",
    "tet_boundary_faces",
    "interior_vertex_mask",
    "check_soft_volume",
    "problematic_simplices",
    "refine_volume_for_soft",
    "write_vtk_tets",
    "convert_volume_to_vtk",
]

#: metres per file unit for the ``unit`` argument (None means the file is already in metres
#: after ``scale``).
UNIT_FACTORS = {None: 1.0, "m": 1.0, "cm": 1e-2, "mm": 1e-3}
SURFACE_EXTENSIONS = (".stl", ".obj", ".ply")
VOLUME_EXTENSIONS = (".msh", ".vtk")
#: plausible bounding-box diagonal of an anatomy, metres (1 mm .. 2 m).
DEFAULT_SIZE_LIMITS_M = (1e-3, 2.0)


class MeshError(ValueError):
    """A mesh file or mesh that cannot be used: the message is one line naming the file (or
    mesh) and what was expected. A ValueError, so the command line reports it with exit code 2."""


# ----------------------------------------------------------------------------------------------
# units and pose
# ----------------------------------------------------------------------------------------------
def unit_factor(unit: str | None) -> float:
    """Metres per file unit: ``None``/"m" -> 1, "cm" -> 1e-2, "mm" -> 1e-3."""
    key = unit.lower() if isinstance(unit, str) else unit
    if key not in UNIT_FACTORS:
        raise ValueError(f"unit must be one of 'm', 'cm', 'mm' or None, got {unit!r}")
    return UNIT_FACTORS[key]


def _rpy_to_matrix(rpy) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll) (Drake's RollPitchYaw convention, extrinsic x-y-z)."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def pose_matrix(pose) -> np.ndarray:
    """4x4 homogeneous transform from ``pose``.

    Accepted: None (identity); a 4x4 array; a 3x4 array [R | p]; a pair ``(xyz, rpy)`` of
    3-vectors (metres, radians, R = Rz(yaw) Ry(pitch) Rx(roll)); a dict with keys "xyz" and/or
    "rpy". The rotation must be orthonormal with det +1 (tolerance 1e-6).
    """
    if pose is None:
        return np.eye(4)
    if isinstance(pose, dict):
        unknown = set(pose) - {"xyz", "rpy"}
        if unknown:
            raise ValueError(f"pose dict accepts keys 'xyz' and 'rpy', got {sorted(unknown)}")
        pose = (pose.get("xyz", (0.0, 0.0, 0.0)), pose.get("rpy", (0.0, 0.0, 0.0)))
    if isinstance(pose, (tuple, list)) and len(pose) == 2 and np.shape(pose[0]) == (3,):
        xyz = np.asarray(pose[0], dtype=float)
        rpy = np.asarray(pose[1], dtype=float)
        if rpy.shape != (3,):
            raise ValueError(f"pose (xyz, rpy): rpy must have 3 entries, got shape {rpy.shape}")
        t = np.eye(4)
        t[:3, :3] = _rpy_to_matrix(rpy)
        t[:3, 3] = xyz
        return t
    arr = np.asarray(pose, dtype=float)
    if arr.shape == (3, 4):
        arr = np.vstack([arr, [0.0, 0.0, 0.0, 1.0]])
    if arr.shape != (4, 4):
        raise ValueError(
            "pose must be None, a 4x4 or 3x4 matrix, (xyz, rpy) or {'xyz':..., 'rpy':...}; "
            f"got an array of shape {arr.shape}"
        )
    rot = arr[:3, :3]
    if not (np.allclose(rot @ rot.T, np.eye(3), atol=1e-6) and np.linalg.det(rot) > 0):
        raise ValueError("pose rotation block must be orthonormal with determinant +1")
    if not np.allclose(arr[3], [0.0, 0.0, 0.0, 1.0]):
        raise ValueError("pose last row must be [0, 0, 0, 1]")
    return arr


def apply_pose(points: np.ndarray, pose) -> np.ndarray:
    """x_world = R x + p for each row of ``points`` (n, 3)."""
    t = pose_matrix(pose)
    pts = np.asarray(points, dtype=float)
    return pts @ t[:3, :3].T + t[:3, 3]


def _to_metres(points: np.ndarray, scale: float, unit: str | None, pose) -> np.ndarray:
    scale = float(scale)
    if not np.isfinite(scale) or scale <= 0.0:
        raise ValueError(f"scale must be a finite positive number, got {scale!r}")
    return apply_pose(np.asarray(points, dtype=float) * (scale * unit_factor(unit)), pose)


def _check_size(points: np.ndarray, path: Path, scale: float, unit, size_limits) -> None:
    """Reject absurd sizes: an anatomy's bounding-box diagonal lies within ``size_limits`` (m)."""
    if size_limits is None:
        return
    lo, hi = size_limits
    diag = float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))
    if lo <= diag <= hi:
        return
    raw = diag / (float(scale) * unit_factor(unit))
    hint = (
        f"the file's own bounding-box diagonal is {raw:.4g} file units; for example "
        f"unit='mm' gives {raw * 1e-3:.4g} m and unit='cm' gives {raw * 1e-2:.4g} m"
    )
    raise ValueError(
        f"{path}: bounding-box diagonal is {diag:.4g} m after scale={scale!r}, unit={unit!r}, "
        f"outside the plausible anatomy range [{lo:g}, {hi:g}] m. Set the 'scale' and/or 'unit' "
        f"fields so that the mesh is in metres ({hint})."
    )


def _check_path(path, extensions: tuple[str, ...], kind: str) -> Path:
    p = Path(path)
    ext = p.suffix.lower()
    if ext not in extensions:
        raise ValueError(
            f"{p}: unsupported {kind} mesh extension {ext!r}; expected one of {', '.join(extensions)}"
        )
    if not p.is_file():
        raise FileNotFoundError(f"{kind} mesh file not found: {p}")
    return p


# ----------------------------------------------------------------------------------------------
# surfaces
# ----------------------------------------------------------------------------------------------
def load_surface(
    path,
    *,
    scale: float = 1.0,
    unit: str | None = None,
    pose=None,
    size_limits=DEFAULT_SIZE_LIMITS_M,
):
    """Load an STL/OBJ/PLY triangle surface in metres -> ``trimesh.Trimesh``.

    Vertices are converted with x_m = scale * unit_factor(unit) * x_file, then posed
    (see :func:`pose_matrix`). Coincident vertices (STL stores a triangle soup) are merged; their
    count is kept in ``mesh.metadata["merged_vertices"]``. Faces are not otherwise modified (use
    :func:`magdrake.models.anatomy.inspect.repair_surface`).

    Raises ValueError (naming the file) for an unsupported extension, an empty mesh, non-triangular
    faces, several disjoint geometries in a scene file, or a bounding-box diagonal outside
    ``size_limits`` (pass None to disable the size check); FileNotFoundError if absent.
    """
    import trimesh

    _to_metres(np.zeros((1, 3)), scale, unit, pose)  # validate the arguments before reading
    p = _check_path(path, SURFACE_EXTENSIONS, "surface")
    _sniff_surface_file(p)
    if p.suffix.lower() == ".obj":
        _check_obj_triangles(p)
    try:
        loaded = trimesh.load(str(p), process=False, force=None)
    except Exception as exc:  # trimesh raises assorted exception types on corrupt files
        detail = " ".join(str(exc).split()) or type(exc).__name__
        raise MeshError(f"{p}: could not be read as a {p.suffix.lower()} surface mesh ({detail})") from exc
    if isinstance(loaded, trimesh.Scene):
        geoms = [g for g in loaded.geometry.values() if isinstance(g, trimesh.Trimesh)]
        if not geoms:
            raise ValueError(f"{p}: the file contains no triangle mesh")
        loaded = trimesh.util.concatenate(geoms) if len(geoms) > 1 else geoms[0]
    if not isinstance(loaded, trimesh.Trimesh):
        raise ValueError(f"{p}: expected a triangle surface, got {type(loaded).__name__}")
    faces = np.asarray(loaded.faces)
    verts = np.asarray(loaded.vertices, dtype=float)
    if len(verts) == 0 or len(faces) == 0:
        raise ValueError(f"{p}: empty mesh ({len(verts)} vertices, {len(faces)} faces)")
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise ValueError(f"{p}: faces must be triangles, got faces of shape {faces.shape}")
    if not np.all(np.isfinite(verts)):
        bad = int((~np.all(np.isfinite(verts), axis=1)).sum())
        raise MeshError(f"{p}: {bad} of {len(verts)} vertices have NaN or infinite coordinates; "
                        "expected finite numbers")
    if faces.min() < 0 or faces.max() >= len(verts):
        raise MeshError(f"{p}: faces reference vertex {int(faces.max()) + 1} but the file has "
                        f"{len(verts)} vertices")
    _check_not_degenerate(p, verts, faces)
    verts_m = _to_metres(verts, scale, unit, pose)
    _check_size(verts_m, p, scale, unit, size_limits)
    mesh = trimesh.Trimesh(vertices=verts_m, faces=faces, process=False, validate=False)
    n_before = len(mesh.vertices)
    mesh.merge_vertices(merge_tex=True, merge_norm=True)
    mesh.remove_unreferenced_vertices()
    mesh.metadata.update(
        {
            "source": str(p),
            "scale": float(scale),
            "unit": unit,
            "merged_vertices": int(n_before - len(mesh.vertices)),
        }
    )
    return mesh


def _sniff_surface_file(p: Path) -> None:
    """Reject files that are not what their extension says before trimesh guesses at them
    (trimesh tries to decode unknown bytes as text, which fails with unrelated messages)."""
    size = p.stat().st_size
    ext = p.suffix.lower()
    if size == 0:
        raise MeshError(f"{p}: the file is empty (0 bytes); expected a {ext} triangle surface")
    with open(p, "rb") as fh:
        head = fh.read(min(size, 4096))
    if ext == ".stl":
        n = int(np.frombuffer(head[80:84], dtype="<u4")[0]) if size >= 84 else -1
        if size >= 84 and size == 84 + 50 * n:
            return  # binary STL: 80-byte header, triangle count, 50 bytes per triangle
        if head.lstrip().lower().startswith(b"solid") and _is_text(head):
            return  # ASCII STL
        binary = (f"a binary STL (its header announces {n} triangles, so 84 + 50 x {n} = "
                  f"{84 + 50 * n} bytes)" if n >= 0 else "a binary STL (at least 84 bytes)")
        raise MeshError(f"{p}: not an STL file: its {size} bytes are neither {binary} nor an ASCII "
                        "STL (text starting with 'solid')")
    if ext == ".ply":
        if not head.startswith(b"ply"):
            raise MeshError(f"{p}: not a PLY file (expected the first line 'ply')")
        return
    if not _is_text(head):  # .obj
        raise MeshError(f"{p}: not a text OBJ file (binary data near the start); expected lines "
                        "'v x y z' and 'f i j k'")


def _is_text(data: bytes) -> bool:
    """Text in an ASCII-compatible encoding: no NUL byte, few control bytes, decodable as UTF-8
    or with at most a few undecodable bytes (Latin-1 comments)."""
    if b"\0" in data:
        return False
    ctrl = sum(1 for b in data if b < 32 and b not in (9, 10, 12, 13))
    if ctrl > 0.01 * len(data):
        return False
    bad = len(data.decode("utf-8", errors="replace").encode("utf-8")) - len(data)
    return bad <= 0.05 * len(data) + 3


def _check_not_degenerate(p: Path, verts: np.ndarray, faces: np.ndarray) -> None:
    """At least one triangle of non-zero area (relative to the mesh size)."""
    tri = verts[faces]
    diag = float(np.linalg.norm(verts.max(axis=0) - verts.min(axis=0)))
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    n_distinct = len(np.unique(verts[np.unique(faces)], axis=0))
    if n_distinct < 3 or not np.any(area > 1e-12 * diag**2):
        raise MeshError(
            f"{p}: degenerate mesh: {len(faces)} face(s) on {n_distinct} distinct vertex position(s), "
            "all of zero area; expected a surface with triangles of non-zero area"
        )


def _check_obj_triangles(p: Path) -> None:
    """trimesh silently triangulates OBJ polygons; reject them so the user knows. Also check
    that there are faces and that they reference existing vertices (1-based, or negative:
    relative to the vertices read so far)."""
    n_v, n_f, top = 0, 0, (0, 0)  # top: (largest positive vertex reference, its line)
    with open(p, "r", errors="replace") as fh:
        for lineno, line in enumerate(fh, 1):
            if line.startswith(("v ", "v\t")):
                n_v += 1
            elif line.startswith(("f ", "f\t")):
                n_f += 1
                refs = line.split()[1:]
                if len(refs) != 3:
                    raise MeshError(
                        f"{p}:{lineno}: faces must be triangles, found a face with {len(refs)} "
                        "vertices (triangulate the mesh before import)"
                    )
                for r in refs:
                    try:
                        k = int(r.split("/")[0])
                    except ValueError:
                        raise MeshError(f"{p}:{lineno}: face entry {r!r} is not a vertex number") from None
                    if k == 0 or n_v + 1 + k < 1:
                        raise MeshError(f"{p}:{lineno}: face entry {k} refers to no vertex ({n_v} read so far)")
                    top = max(top, (k, lineno))
    if top[0] > n_v:
        raise MeshError(f"{p}:{top[1]}: a face references vertex {top[0]} but the file has {n_v} "
                        "vertices ('v' lines)")
    if n_f == 0:
        what = "empty mesh: no vertices and no faces" if n_v == 0 else f"no faces ('f' lines), only {n_v} vertices"
        raise MeshError(f"{p}: {what}; expected a triangle surface")


# ----------------------------------------------------------------------------------------------
# tetrahedral volumes
# ----------------------------------------------------------------------------------------------
@dataclass
class VolumeInfo:
    """What :func:`load_volume` found and changed."""

    source: str
    n_vertices: int
    n_tets: int
    n_inverted_fixed: int
    n_unused_vertices_removed: int
    n_interior_vertices: int
    n_boundary_vertices: int
    notes: list[str] = field(default_factory=list)


def tet_signed_volumes(vertices: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """Signed volume of each tetrahedron: V = det[b - a, c - a, d - a] / 6 (Gmsh/Drake sign)."""
    v = np.asarray(vertices, dtype=float)
    t = np.asarray(tets, dtype=np.int64)
    a, b, c, d = (v[t[:, i]] for i in range(4))
    return np.einsum("ij,ij->i", b - a, np.cross(c - a, d - a)) / 6.0


def fix_tet_orientation(vertices: np.ndarray, tets: np.ndarray) -> tuple[np.ndarray, int]:
    """Swap vertices 2 and 3 of every tet with negative signed volume -> (tets, n_fixed)."""
    t = np.array(tets, dtype=np.int64, copy=True)
    neg = tet_signed_volumes(vertices, t) < 0.0
    t[neg, 2], t[neg, 3] = t[neg, 3].copy(), t[neg, 2].copy()
    return t, int(neg.sum())


def tet_boundary_faces(tets: np.ndarray) -> np.ndarray:
    """Triangles used by exactly one tet (the volume's boundary), outward-oriented for V > 0.

    For a positively oriented tet (a, b, c, d) the outward faces are (b, c, d), (a, d, c),
    (a, b, d), (a, c, b).
    """
    t = np.asarray(tets, dtype=np.int64)
    faces = np.concatenate(
        [t[:, [1, 2, 3]], t[:, [0, 3, 2]], t[:, [0, 1, 3]], t[:, [0, 2, 1]]], axis=0
    )
    n = int(t.max()) + 1 if len(t) else 1
    if n < 2**21:  # sorted triple packed in one int64: much faster than unique(axis=0)
        key = _row_keys(faces, n)
        _, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    else:
        _, inverse, counts = np.unique(
            np.sort(faces, axis=1), axis=0, return_inverse=True, return_counts=True
        )
    return faces[counts[inverse.ravel()] == 1]


def interior_vertex_mask(n_vertices: int, tets: np.ndarray) -> np.ndarray:
    """True for vertices used by a tet and not on the boundary surface."""
    used = np.zeros(n_vertices, dtype=bool)
    used[np.asarray(tets, dtype=np.int64).ravel()] = True
    on_boundary = np.zeros(n_vertices, dtype=bool)
    on_boundary[tet_boundary_faces(tets).ravel()] = True
    return used & ~on_boundary


def check_soft_volume(vertices: np.ndarray, tets: np.ndarray, *, source: str = "volume") -> int:
    """Raise unless the tet mesh can be a compliant-hydroelastic (soft) body; return the
    number of interior vertices.

    Drake's compliant hydroelastic model assigns the pressure field p = E * (signed distance to
    the boundary) / (max depth), linear on each tet, which is zero on the boundary. With no
    interior vertex the field is identically zero and the body produces no contact force.
    """
    n_interior = int(interior_vertex_mask(len(vertices), tets).sum())
    if n_interior == 0:
        raise ValueError(
            f"{source}: tetrahedral mesh has no interior vertices (all {len(np.unique(tets))} "
            "used vertices lie on the boundary surface), so it cannot be used as a soft "
            "(compliant hydroelastic) body: Drake's pressure field is zero on the boundary and "
            "linear in each tet, hence zero everywhere (Drake itself refuses it: 'max distance to "
            "boundary ... is non-positive'). Refine it (in a scenario: environment.refine_volume: true, "
            "or --set environment.refine_volume=true; in Python: refine_volume_for_soft, or refine=True "
            "when converting), remesh it with interior nodes, or use the surface as a rigid anatomy."
        )
    return n_interior


def _edges_of_faces(faces: np.ndarray) -> np.ndarray:
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]], axis=0)
    return np.unique(np.sort(e, axis=1), axis=0)


def _row_keys(rows: np.ndarray, n: int) -> np.ndarray:
    """Integer key of sorted index rows (k, m) with entries < n (for set membership tests)."""
    r = np.sort(np.asarray(rows, dtype=np.int64), axis=1)
    key = np.zeros(len(r), dtype=np.int64)
    for j in range(r.shape[1]):
        key = key * n + r[:, j]
    return key


def problematic_simplices(vertices: np.ndarray, tets: np.ndarray) -> dict:
    """Simplices on which a boundary-distance pressure field is identically zero.

    Counts (as Drake's ``RefineVolumeMesh`` defines them): tets whose four vertices are all on
    the boundary surface, interior triangles whose three vertices are on the boundary, and
    interior edges whose two vertices are on the boundary. Returns a dict with keys "tets",
    "faces", "edges".
    """
    t = np.asarray(tets, dtype=np.int64)
    n = len(vertices)
    bfaces = tet_boundary_faces(t)
    onb = np.zeros(n, dtype=bool)
    onb[bfaces.ravel()] = True
    bad_tets = int(np.all(onb[t], axis=1).sum())
    faces = np.concatenate([t[:, [1, 2, 3]], t[:, [0, 3, 2]], t[:, [0, 1, 3]], t[:, [0, 2, 1]]])
    fk, fidx, fcount = np.unique(_row_keys(faces, n), return_index=True, return_counts=True)
    interior_faces = faces[fidx[fcount == 2]]
    bad_faces = int(np.all(onb[interior_faces], axis=1).sum())
    edges = np.concatenate([t[:, [i, j]] for i, j in ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3))])
    ek = np.unique(_row_keys(edges, n))
    surf_ek = _row_keys(_edges_of_faces(bfaces), n)
    interior_ek = np.setdiff1d(ek, surf_ek)
    a, b = interior_ek // n, interior_ek % n
    bad_edges = int((onb[a] & onb[b]).sum())
    return {"tets": bad_tets, "faces": bad_faces, "edges": bad_edges}


_TET_EDGES = ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3))
_TET_FACES = ((1, 2, 3), (0, 3, 2), (0, 1, 3), (0, 2, 1))


_EDGE_KEY_BASE = 2**31


def _bad_simplex_incidence(t: np.ndarray, onb: np.ndarray, kind: str, surf_edge_keys):
    """Rows (tet index, local vertex columns, simplex key) of simplices to split."""
    n = _EDGE_KEY_BASE if kind == "edge" else len(onb)
    if kind == "tet":
        bad = np.nonzero(np.all(onb[t], axis=1))[0]
        cols = np.tile(np.arange(4), (len(bad), 1))
        return bad, cols, bad.astype(np.int64)  # keys: unique per tet
    locs = _TET_EDGES if kind == "edge" else _TET_FACES
    simp = np.concatenate([t[:, list(c)] for c in locs])
    keys = _row_keys(simp, n)
    if kind == "edge":
        is_bad = np.all(onb[simp], axis=1)
        is_bad[is_bad] = ~np.isin(keys[is_bad], surf_edge_keys)
    else:
        _, inv, cnt = np.unique(keys, return_inverse=True, return_counts=True)
        is_bad = (cnt[inv.ravel()] == 2) & np.all(onb[simp], axis=1)
    rows = np.nonzero(is_bad)[0]
    tet_of = rows % len(t)
    cols = np.asarray(locs)[rows // len(t)]
    return tet_of, cols, keys[rows]


def refine_volume_for_soft(vertices: np.ndarray, tets: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Insert interior vertices so that a compliant-hydroelastic pressure field is non-zero.

    Same goal and order as Drake's ``RefineVolumeMesh`` (geometry/proximity/
    volume_mesh_refiner.h), done in numpy: a pressure field interpolated from the vertices'
    boundary distances vanishes on any simplex whose vertices all lie on the boundary, so each
    such (1) interior edge gets its midpoint, then each such (2) interior triangle its centroid,
    then each such (3) tetrahedron its centroid; every tet containing the simplex is split by
    stellar subdivision (one sub-tet per simplex vertex, replacing that vertex by the new point,
    which keeps the orientation positive and the mesh conforming). Simplices sharing a tet are
    split in successive rounds. New points are strictly inside the volume; the boundary surface
    is unchanged. Returns ``(vertices, tets, n_added_vertices)``.
    """
    v = np.asarray(vertices, dtype=float)
    t, _ = fix_tet_orientation(v, np.asarray(tets, dtype=np.int64))
    n0 = len(v)
    onb = np.zeros(n0, dtype=bool)
    bfaces = tet_boundary_faces(t)
    onb[bfaces.ravel()] = True
    surf_edge_keys = _row_keys(_edges_of_faces(bfaces), _EDGE_KEY_BASE)  # surface never changes
    for kind in ("edge", "face", "tet"):
        for _round in range(1000):
            tet_of, cols, keys = _bad_simplex_incidence(t, onb, kind, surf_edge_keys)
            if len(tet_of) == 0:
                break
            # independent set: a simplex is split this round if it is the lowest-keyed bad
            # simplex of every tet containing it
            ukeys, sid = np.unique(keys, return_inverse=True)
            sid = sid.ravel()
            owner = np.full(len(t), np.iinfo(np.int64).max)
            np.minimum.at(owner, tet_of, sid)
            ok_row = owner[tet_of] == sid
            ok_simplex = np.ones(len(ukeys), dtype=bool)
            np.logical_and.at(ok_simplex, sid, ok_row)
            sel = ok_simplex[sid]
            tet_of, cols, sid = tet_of[sel], cols[sel], sid[sel]
            chosen, first, new_local = np.unique(sid, return_index=True, return_inverse=True)
            new_local = new_local.ravel()
            pts = v[t[tet_of[first]][np.arange(len(first))[:, None], cols[first]]].mean(axis=1)
            new_ids = len(v) + np.arange(len(chosen))
            v = np.concatenate([v, pts])
            onb = np.concatenate([onb, np.zeros(len(chosen), dtype=bool)])
            subs = []
            for j in range(cols.shape[1]):
                sub = t[tet_of].copy()
                sub[np.arange(len(sub)), cols[:, j]] = new_ids[new_local]
                subs.append(sub)
            keep = np.ones(len(t), dtype=bool)
            keep[tet_of] = False
            t = np.concatenate([t[keep]] + subs)
        else:  # pragma: no cover - the loop provably terminates (each round splits >= 1)
            raise RuntimeError(f"refine_volume_for_soft: {kind} refinement did not terminate")
    return v, t, int(len(v) - n0)


def _read_meshio(p: Path):
    import contextlib
    import io as _io

    import meshio

    if p.stat().st_size == 0:
        raise MeshError(f"{p}: the file is empty (0 bytes); expected a {p.suffix.lower()} volume mesh")
    said = _io.StringIO()
    try:  # meshio prints its own diagnostics and calls sys.exit() on some unreadable files
        with contextlib.redirect_stdout(said), contextlib.redirect_stderr(said):
            return meshio.read(str(p))
    except (Exception, SystemExit) as exc:  # ReadError, ValueError, KeyError, SystemExit...
        detail = " ".join((str(exc) if not isinstance(exc, SystemExit) else "").split())
        lines = [ln.strip() for ln in said.getvalue().splitlines()
                 if ln.strip() and not ln.startswith("Warning")]
        detail = detail or (lines[0] if lines else type(exc).__name__)
        raise MeshError(f"{p}: could not be read as a volume mesh by meshio ({detail})") from None


def load_volume(
    path,
    *,
    scale: float = 1.0,
    unit: str | None = None,
    pose=None,
    soft: bool = False,
    size_limits=DEFAULT_SIZE_LIMITS_M,
    return_info: bool = False,
):
    """Load a tetrahedral volume (Gmsh .msh v2/v4 ASCII or binary, legacy VTK) in metres.

    Returns ``(vertices (n, 3) m, tets (k, 4) int64)`` or, with ``return_info=True``,
    ``(vertices, tets, VolumeInfo)``. Only linear tetrahedra are used (quadratic ``tetra10``
    elements contribute their four corner nodes); lower-dimensional cells (points, lines,
    triangles) are ignored and unreferenced nodes are removed. Inverted tets (signed volume < 0)
    are fixed by swapping two vertices; their number is in ``VolumeInfo.n_inverted_fixed`` and a
    warning is issued. With ``soft=True`` the mesh must have interior vertices
    (:func:`check_soft_volume`).

    Raises ValueError naming the file for: unsupported extension, unreadable file, no tetrahedra,
    other volume element types (hexahedra, wedges, pyramids), degenerate (zero-volume) tets,
    absurd size (see :func:`load_surface`), no interior vertices when ``soft``.
    """
    _to_metres(np.zeros((1, 3)), scale, unit, pose)  # validate the arguments before reading
    p = _check_path(path, VOLUME_EXTENSIONS, "volume")
    m = _read_meshio(p)
    blocks = []
    other_volume = []
    for cb in m.cells:
        if cb.type == "tetra":
            blocks.append(np.asarray(cb.data, dtype=np.int64))
        elif cb.type == "tetra10":
            blocks.append(np.asarray(cb.data, dtype=np.int64)[:, :4])
        elif cb.type in ("hexahedron", "hexahedron20", "hexahedron27", "wedge", "pyramid",
                         "wedge15", "pyramid13"):
            other_volume.append(cb.type)
    if other_volume:
        raise ValueError(
            f"{p}: contains non-tetrahedral volume cells ({', '.join(sorted(set(other_volume)))}); "
            "only tetrahedral meshes are supported"
        )
    if not blocks:
        types = sorted({cb.type for cb in m.cells}) or ["none"]
        raise ValueError(f"{p}: empty volume mesh: no tetrahedra (cell types found: {', '.join(types)})")
    tets = np.concatenate(blocks, axis=0)
    points = np.asarray(m.points, dtype=float)
    if points.ndim != 2 or points.shape[1] not in (2, 3) or len(points) == 0:
        raise ValueError(f"{p}: expected 3-D node coordinates, got an array of shape {points.shape}")
    if points.shape[1] == 2:
        raise ValueError(f"{p}: 2-D node coordinates cannot hold tetrahedra")
    if tets.min() < 0 or tets.max() >= len(points):
        raise ValueError(f"{p}: tetrahedra reference nodes outside 0..{len(points) - 1}")
    if not np.all(np.isfinite(points[np.unique(tets)])):
        bad = int((~np.all(np.isfinite(points[np.unique(tets)]), axis=1)).sum())
        raise MeshError(f"{p}: {bad} tetrahedron nodes have NaN or infinite coordinates; "
                        "expected finite numbers")
    # compact: drop nodes no tet uses (Gmsh keeps geometry points etc.)
    used = np.unique(tets)
    remap = -np.ones(len(points), dtype=np.int64)
    remap[used] = np.arange(len(used))
    n_unused = len(points) - len(used)
    points = points[used]
    tets = remap[tets]
    verts = _to_metres(points, scale, unit, pose)
    _check_size(verts, p, scale, unit, size_limits)
    vol = tet_signed_volumes(verts, tets)
    scale_len = float(np.linalg.norm(verts.max(axis=0) - verts.min(axis=0)))
    degenerate = np.abs(vol) <= 1e-12 * scale_len**3
    if np.any(degenerate):
        raise ValueError(
            f"{p}: {int(degenerate.sum())} of {len(tets)} tetrahedra have zero volume (degenerate); "
            "remesh the volume"
        )
    tets, n_fixed = fix_tet_orientation(verts, tets)
    notes = []
    if n_fixed:
        msg = f"{p}: fixed {n_fixed} inverted tetrahedra (negative signed volume) by swapping two vertices"
        notes.append(msg)
        warnings.warn(msg, stacklevel=2)
    interior = interior_vertex_mask(len(verts), tets)
    n_int = int(interior.sum())
    if soft:
        check_soft_volume(verts, tets, source=str(p))
    if not return_info:
        return verts, tets
    info = VolumeInfo(
        source=str(p),
        n_vertices=len(verts),
        n_tets=len(tets),
        n_inverted_fixed=n_fixed,
        n_unused_vertices_removed=int(n_unused),
        n_interior_vertices=n_int,
        n_boundary_vertices=int(len(verts) - n_int),
        notes=notes,
    )
    return verts, tets, info


def write_vtk_tets(path, vertices: np.ndarray, tets: np.ndarray) -> Path:
    """Write a legacy ASCII VTK unstructured grid of linear tetrahedra (VTK cell type 10).

    This is the format ``pydrake.geometry.Mesh("x.vtk")`` loads as a volume mesh for compliant
    hydroelastic contact. Coordinates are written in metres with 17 significant digits. Tets with
    negative signed volume are reoriented first (Drake requires V > 0).
    """
    v = np.asarray(vertices, dtype=float)
    t = np.asarray(tets, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) == 0:
        raise ValueError(f"vertices must have shape (n, 3) with n > 0, got {v.shape}")
    if t.ndim != 2 or t.shape[1] != 4 or len(t) == 0:
        raise ValueError(f"tets must have shape (k, 4) with k > 0, got {t.shape}")
    if t.min() < 0 or t.max() >= len(v):
        raise ValueError(f"tets reference vertices outside 0..{len(v) - 1}")
    t, _ = fix_tet_orientation(v, t)
    out = Path(path)
    if out.suffix.lower() != ".vtk":
        raise ValueError(f"path must end in .vtk (Drake selects the reader by extension), got {out}")
    lines = [
        "# vtk DataFile Version 3.0",
        "magdrake tetrahedral mesh (metres)",
        "ASCII",
        "DATASET UNSTRUCTURED_GRID",
        f"POINTS {len(v)} double",
    ]
    lines += [f"{x:.17g} {y:.17g} {z:.17g}" for x, y, z in v]
    lines.append(f"CELLS {len(t)} {5 * len(t)}")
    lines += [f"4 {a} {b} {c} {d}" for a, b, c, d in t]
    lines.append(f"CELL_TYPES {len(t)}")
    lines += ["10"] * len(t)
    out.write_text("\n".join(lines) + "\n")
    return out


def convert_volume_to_vtk(
    src,
    dst,
    *,
    scale: float = 1.0,
    unit: str | None = None,
    pose=None,
    soft: bool = True,
    refine: bool = False,
) -> VolumeInfo:
    """Load ``src`` (.msh/.vtk) with :func:`load_volume` and write Drake VTK to ``dst``.

    With ``soft=True`` (default, the reason to convert) a volume without interior vertices is
    rejected before anything is written, unless ``refine=True``, which first inserts interior
    vertices with :func:`refine_volume_for_soft` (recorded in ``VolumeInfo.notes``).
    """
    verts, tets, info = load_volume(
        src, scale=scale, unit=unit, pose=pose, soft=False, return_info=True
    )
    if refine:
        verts, tets, n_added = refine_volume_for_soft(verts, tets)
        info.notes.append(
            f"refined for soft use: added {n_added} interior vertices, {len(tets)} tets"
        )
        info.n_vertices, info.n_tets = len(verts), len(tets)
        mask = interior_vertex_mask(len(verts), tets)
        info.n_interior_vertices = int(mask.sum())
        info.n_boundary_vertices = int(len(verts) - mask.sum())
    if soft:
        check_soft_volume(verts, tets, source=str(src))
    write_vtk_tets(dst, verts, tets)
    return info

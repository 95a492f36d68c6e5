"""Import of third-party anatomy meshes (surfaces and tetrahedral volumes) in SI units.

Surfaces (STL, OBJ, PLY) are read with trimesh; volumes (Gmsh ``.msh`` v2/v4, ASCII or binary,
and legacy VTK unstructured grids) with meshio. Every loader converts to metres
(``x_m = scale * unit_factor * x_file``), then applies an optional rigid pose
(``x_world = R x_m + p``), and checks at load time that the result is plausible for an anatomy.

Tetrahedral volumes are read by :mod:`magdrake.models.anatomy.volume_io` (with
:mod:`magdrake.models.anatomy.tet_mesh` for their checks and repair).  Drake output:
:func:`~magdrake.models.anatomy.volume_io.write_vtk_tets` writes the legacy ASCII VTK unstructured grid (cell type 10,
linear tetrahedron) that ``pydrake.geometry.Mesh`` accepts as a compliant-hydroelastic volume.
Drake (like Gmsh) expects every tetrahedron (a, b, c, d) to have positive signed volume
``V = det[b - a, c - a, d - a] / 6``; inverted elements are repaired by swapping two vertices.

No Drake import here (``magdrake.models`` is pure numpy); the Drake round trip is tested in
``tests/test_anatomy_import.py``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = [
    "MeshError",
    "UNIT_FACTORS",
    "SURFACE_EXTENSIONS",
    "VOLUME_EXTENSIONS",
    "DEFAULT_SIZE_LIMITS_M",
    "unit_factor",
    "pose_matrix",
    "apply_pose",
    "load_surface",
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


def to_metres(points: np.ndarray, scale: float, unit: str | None, pose) -> np.ndarray:
    scale = float(scale)
    if not np.isfinite(scale) or scale <= 0.0:
        raise ValueError(f"scale must be a finite positive number, got {scale!r}")
    return apply_pose(np.asarray(points, dtype=float) * (scale * unit_factor(unit)), pose)


def check_size(points: np.ndarray, path: Path, scale: float, unit, size_limits) -> None:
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


def check_mesh_path(path, extensions: tuple[str, ...], kind: str) -> Path:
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

    to_metres(np.zeros((1, 3)), scale, unit, pose)  # validate the arguments before reading
    p = check_mesh_path(path, SURFACE_EXTENSIONS, "surface")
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
    check_not_degenerate(p, verts, faces)
    verts_m = to_metres(verts, scale, unit, pose)
    check_size(verts_m, p, scale, unit, size_limits)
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


def check_not_degenerate(p: Path, verts: np.ndarray, faces: np.ndarray) -> None:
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

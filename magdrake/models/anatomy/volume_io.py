"""Import of third-party tetrahedral volumes (Gmsh ``.msh`` v2/v4, legacy VTK) in SI units, and the
legacy ASCII VTK that Drake reads as a compliant-hydroelastic volume (see
:mod:`magdrake.models.anatomy.io` for units, pose and load-time checks)."""
from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .io import DEFAULT_SIZE_LIMITS_M, VOLUME_EXTENSIONS, MeshError, check_mesh_path, check_size, to_metres
from .tet_mesh import (check_soft_volume, fix_tet_orientation, interior_vertex_mask, refine_volume_for_soft,
                       tet_signed_volumes)

__all__ = ["VolumeInfo", "load_volume", "write_vtk_tets", "convert_volume_to_vtk"]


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
    to_metres(np.zeros((1, 3)), scale, unit, pose)  # validate the arguments before reading
    p = check_mesh_path(path, VOLUME_EXTENSIONS, "volume")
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
    verts = to_metres(points, scale, unit, pose)
    check_size(verts, p, scale, unit, size_limits)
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

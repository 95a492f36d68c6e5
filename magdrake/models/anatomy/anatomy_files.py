"""Anatomy files: an :class:`~magdrake.models.anatomy.data_model.Anatomy` written to and read from a
folder (wall STL/OBJ, lumen OBJ, tissue VTK, centerline CSV, meta JSON; metres), and the
repository's committed ``anatomies/``."""
from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np

from .data_model import Anatomy, Branch, EntryPoint, Target
from .params import check_anatomy_name

__all__ = ["write_anatomy", "read_anatomy", "read_anatomy_meshes", "cached_anatomy_meshes", "anatomy_mesh_files",
           "bundled_anatomy_dir", "load_bundled_anatomy"]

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
    check_anatomy_name(name)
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


def cached_anatomy_meshes(directory, name: str, *, stats: dict | None = None) -> dict:
    """:func:`read_anatomy_meshes`, or its copy in the per-user start-up cache
    (:mod:`magdrake.models.cache`) keyed on the mesh files (path, size, mtime) and on this
    module's code: the same arrays without parsing the text meshes again (0.3-0.6 s each time)."""
    import sys

    from ..cache import cached_arrays, file_stamp, source_stamp

    files = anatomy_mesh_files(directory, name)
    return cached_arrays("anatomy_meshes", [name, [file_stamp(f) for f in files], source_stamp(sys.modules[__name__])],
                         lambda: read_anatomy_meshes(directory, name), stats=stats)


def read_anatomy(directory, name: str, meshes: dict | None = None) -> Anatomy:
    """Read an anatomy written by :func:`write_anatomy` from ``directory`` (``meshes``: the
    arrays of :func:`read_anatomy_meshes` when the caller has them already, e.g. cached)."""
    d = Path(directory)
    check_anatomy_name(name)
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
    """Read the committed files of anatomy ``name`` from the repository's ``anatomies/`` (the text
    meshes through the start-up cache: :func:`cached_anatomy_meshes`)."""
    d = bundled_anatomy_dir()
    return read_anatomy(d, check_anatomy_name(name), cached_anatomy_meshes(d, name))

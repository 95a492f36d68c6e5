"""The scenario's anatomy (config layer, no Drake): bundled names, mesh files, loading, load-time checks.

``environment.anatomy`` is ``none``, ``floor``, a bundled anatomy name (``magdrake list``
shows them; files in ``anatomies/``) or a mesh file: a surface (STL, OBJ, PLY) or a tetrahedral
volume (Gmsh ``.msh`` v2/v4, legacy VTK).  A relative path is looked up in the working directory,
then in the bundled ``anatomies/`` folder.  ``unit`` and ``scale`` convert the file to metres
(they also scale a bundled anatomy, e.g. 1.3 for a distended stomach).  The anatomy is put in
the plant by :func:`magdrake.builders.anatomy.add_environment_anatomy`.
"""
from __future__ import annotations

import functools
import json
import logging
import time
from pathlib import Path

import numpy as np

from .models.anatomy import io as mesh_io
from .models.anatomy import tet_mesh, volume_io
from .models.anatomy.anatomy_files import bundled_anatomy_dir, cached_anatomy_meshes, read_anatomy
from .models.anatomy.data_model import Anatomy
from .models.anatomy.params import ANATOMY_NAMES
from .models.cache import cached_arrays, file_stamp

__all__ = ["SPECIAL", "CONTACT_METHODS", "resolve_mesh_file", "load_environment_anatomy", "check_environment",
           "contact_method", "bundled_anatomy_names", "bundled_target_names", "is_mesh_name"]

SPECIAL = ("none", "floor")
CONTACT_METHODS = ("auto", "hydroelastic_tissue", "hydroelastic_wall", "wall_boxes")
_MESH_EXTENSIONS = mesh_io.SURFACE_EXTENSIONS + mesh_io.VOLUME_EXTENSIONS
#: Build-stage log lines (logging.INFO, logger "magdrake.build"): attach a handler to show them.
BUILD_LOG = logging.getLogger("magdrake.build")


def resolve_mesh_file(name: str) -> Path:
    """The mesh file ``name``: absolute, relative to the working directory, or in ``anatomies/``."""
    p = Path(name).expanduser()
    if p.is_absolute() or p.is_file():
        return p
    q = bundled_anatomy_dir() / p
    return q if q.is_file() else p


def bundled_anatomy_names() -> tuple:
    """Names of the bundled anatomies (``anatomies/<name>_meta.json``)."""
    return tuple(ANATOMY_NAMES)


@functools.lru_cache(maxsize=16)
def bundled_target_names(name: str) -> tuple:
    """Sorted target names of bundled anatomy ``name``, read from its metadata file only (cheap:
    the load-time checks of ``rod_control.targets`` / ``path_target`` need no mesh)."""
    import json

    meta = json.loads((bundled_anatomy_dir() / f"{name}_meta.json").read_text())
    return tuple(sorted(meta.get("targets", {})))


def is_mesh_name(name: str) -> bool:
    return Path(name).suffix.lower() in _MESH_EXTENSIONS


def _scaled(a: Anatomy, s: float) -> Anatomy:
    """Anatomy ``a`` with every length multiplied by ``s`` (centerline, radii, targets, wall)."""
    if s == 1.0:
        return a
    from copy import deepcopy

    b = deepcopy(a)
    for k in ("wall_vertices", "lumen_vertices", "tet_vertices"):
        setattr(b, k, getattr(a, k) * s)
    for br in b.branches:
        br.points, br.radii = br.points * s, br.radii * s
    for t in b.targets.values():
        t.position = np.asarray(t.position) * s
    for e in b.entry_points.values():
        e.position = np.asarray(e.position) * s
    params = dict(b.params)
    if params.get("wall_thickness"):
        params["wall_thickness"] = float(params["wall_thickness"]) * s
    b.params = params
    return b


@functools.lru_cache(maxsize=8)
def _load_cached(anatomy: str, volume: str, unit: str, scale: float, soft: bool, refine: bool,
                 mtimes: tuple) -> Anatomy:
    if anatomy in ANATOMY_NAMES:
        # The parsed text meshes come from the on-disk cache (magdrake.cache) when their files
        # are unchanged: the same arrays, seconds sooner.
        d = bundled_anatomy_dir()
        t0, st = time.perf_counter(), {}
        meshes = cached_anatomy_meshes(d, anatomy, stats=st)
        BUILD_LOG.info("anatomy %s: meshes %s in %.2f s", anatomy, "read from the cache" if st["hit"] else "parsed",
                       time.perf_counter() - t0)
        return _scaled(read_anatomy(d, anatomy, meshes), scale * mesh_io.unit_factor(unit))
    names = [anatomy] + ([volume] if volume else [])
    compute = functools.partial(_mesh_file_arrays, anatomy, volume, unit, scale, soft, refine)
    try:
        stamps = [file_stamp(resolve_mesh_file(n)) for n in names]
    except OSError:  # a missing file: the loaders raise the error that names it
        got = compute()
    else:
        got = cached_arrays("anatomy_file", ["mesh_file", stamps, unit, scale, soft, refine], compute)
    info = json.loads(str(got["info"]))
    return Anatomy(name=resolve_mesh_file(anatomy).stem, params={}, wall_vertices=got["wall_v"],
                   wall_faces=got["wall_f"], lumen_vertices=np.zeros((0, 3)), lumen_faces=np.zeros((0, 3), np.int64),
                   tet_vertices=got["tet_v"], tets=got["tets"], branches=[], targets={}, entry_points={}, info=info)


def _mesh_file_arrays(anatomy: str, volume: str, unit: str, scale: float, soft: bool, refine: bool) -> dict:
    """The arrays (and the info dict as JSON) of an anatomy given as mesh files."""
    path = resolve_mesh_file(anatomy)
    wall_v = wall_f = tet_v = tets = np.zeros((0, 3))
    info: dict = {"source": str(path)}
    if path.suffix.lower() in mesh_io.SURFACE_EXTENSIONS:
        mesh = mesh_io.load_surface(path, scale=scale, unit=unit)
        wall_v, wall_f = np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int64)
        info["merged_vertices"] = int(mesh.metadata.get("merged_vertices", 0))
        info["watertight"] = bool(mesh.is_watertight)
    if path.suffix.lower() in mesh_io.VOLUME_EXTENSIONS or volume:
        vpath = path if not volume else resolve_mesh_file(volume)
        tet_v, tets = volume_io.load_volume(vpath, scale=scale, unit=unit, soft=soft and not refine)
        if refine:
            tet_v, tets, n_new = tet_mesh.refine_volume_for_soft(tet_v, tets)
            info["refined_new_vertices"] = int(n_new)
            if soft:
                tet_mesh.check_soft_volume(tet_v, tets, source=str(vpath))
        if len(wall_f) == 0:  # the volume's boundary is the wall surface
            wall_f = tet_mesh.tet_boundary_faces(tets)
            used = np.unique(wall_f)
            remap = -np.ones(len(tet_v), np.int64)
            remap[used] = np.arange(len(used))
            wall_v, wall_f = tet_v[used], remap[wall_f]
    return dict(wall_v=np.asarray(wall_v, float).reshape(-1, 3), wall_f=np.asarray(wall_f, np.int64).reshape(-1, 3),
                tet_v=np.asarray(tet_v, float).reshape(-1, 3), tets=np.asarray(tets, np.int64).reshape(-1, 4),
                info=np.array(json.dumps(info)))


def load_environment_anatomy(env) -> Anatomy | None:
    """The anatomy of ``env`` (an EnvironmentConfig) in metres, in its own frame; None for none/floor.

    Raises ValueError / FileNotFoundError naming the file and what is wrong (see
    :func:`magdrake.models.anatomy.io.load_surface` and
    :func:`magdrake.models.anatomy.volume_io.load_volume`).
    """
    if env.anatomy in SPECIAL:
        return None
    soft = env.model == "soft"
    names = [env.anatomy] + ([env.volume] if env.volume else [])
    mtimes = tuple(resolve_mesh_file(n).stat().st_mtime if is_mesh_name(n) and resolve_mesh_file(n).is_file() else 0.0
                   for n in names)
    return _load_cached(env.anatomy, env.volume, env.unit, float(env.scale), soft, bool(env.refine_volume), mtimes)


def contact_method(env, anatomy: Anatomy) -> str:
    """The contact method ``env.contact_method`` resolves to (auto: by ``env.model``)."""
    if env.model == "deformable":
        return "deformable_fem"
    if env.contact_method != "auto":
        return env.contact_method
    return "hydroelastic_tissue" if env.model == "soft" else "hydroelastic_wall"


def check_environment(env) -> list[str]:
    """Load-time checks of ``environment`` (messages without the ``environment.`` prefix)."""
    try:
        return _check_environment(env)
    except OSError as exc:  # e.g. a path component longer than the file system allows
        name = env.volume if env.volume and str(exc.filename or "").endswith(str(env.volume)) else env.anatomy
        field_ = "volume" if name is env.volume and env.volume else "anatomy"
        shown = name if len(name) <= 80 else f"{name[:80]}... ({len(name)} characters)"
        return [f"{field_}: cannot read '{shown}': {exc.strerror or exc}"]


def _check_environment(env) -> list[str]:
    out = []
    a = env.anatomy
    if env.model == "deformable":
        if a == "none":
            out.append("model: 'deformable' needs an anatomy ('floor' or one with an inner wall surface)")
        if env.contact_method != "auto":
            out.append(f"contact_method: '{env.contact_method}' does not apply to model 'deformable' (FEM contact); use 'auto'")
        if not env.fixed:
            out.append("fixed: a deformable anatomy is held by its boundary; set fixed: true")
    if a in SPECIAL:
        if env.volume:
            out.append(f"volume: a tissue volume needs a mesh anatomy, but anatomy is '{a}'")
        return out
    if a not in ANATOMY_NAMES and not is_mesh_name(a):
        import difflib

        close = difflib.get_close_matches(a, list(SPECIAL) + list(ANATOMY_NAMES), n=1)
        out.append(f"anatomy: '{a}' is not 'none', 'floor', a bundled anatomy ({', '.join(ANATOMY_NAMES)}) "
                   f"or a mesh file ({', '.join(_MESH_EXTENSIONS)})" + (f"; did you mean '{close[0]}'?" if close else ""))
        return out
    if a not in ANATOMY_NAMES and not resolve_mesh_file(a).is_file():
        out.append(f"anatomy: mesh file '{a}' not found (looked in the working directory and in {bundled_anatomy_dir()})")
        return out
    if env.volume:
        if Path(env.volume).suffix.lower() not in mesh_io.VOLUME_EXTENSIONS:
            out.append(f"volume: '{env.volume}' is not a tetrahedral volume file ({', '.join(mesh_io.VOLUME_EXTENSIONS)})")
            return out
        if not resolve_mesh_file(env.volume).is_file():
            out.append(f"volume: file '{env.volume}' not found")
            return out
    try:
        anat = load_environment_anatomy(env)
    except (ValueError, FileNotFoundError) as exc:
        field_ = "volume" if env.volume and str(resolve_mesh_file(env.volume)) in str(exc) else "anatomy"
        hint = " (or set environment.refine_volume: true)" if "no interior vertices" in str(exc) else ""
        out.append(f"{field_}: {exc}{hint}")
        return out
    method = contact_method(env, anat)
    if env.model == "soft" and len(anat.tets) == 0:
        out.append(f"model: 'soft' needs a tissue volume, but '{a}' is a surface; give environment.volume "
                   f"(a {'/'.join(mesh_io.VOLUME_EXTENSIONS)} file) or use model 'rigid'")
    if method == "hydroelastic_tissue" and env.model != "soft":
        out.append("contact_method: 'hydroelastic_tissue' is the soft model; set model 'soft'")
    if method in ("hydroelastic_wall", "wall_boxes") and env.model == "soft":
        out.append(f"contact_method: '{method}' is a rigid-wall model; set model 'rigid' or contact_method 'auto'")
    if method == "wall_boxes":
        if not anat.branches:
            out.append("contact_method: 'wall_boxes' needs an exact centerline (a bundled tubular anatomy)")
        if not env.fixed:
            out.append("contact_method: 'wall_boxes' needs a fixed anatomy (fixed: true)")
    if method == "hydroelastic_wall" and len(anat.wall_faces) == 0:
        out.append(f"anatomy: '{a}' has no wall surface for the rigid model")
    if env.entry and env.entry not in anat.entry_points:
        out.append(f"entry: '{env.entry}' is not an entry point of '{a}' "
                   f"({', '.join(sorted(anat.entry_points)) or 'it has none'})")
    return out

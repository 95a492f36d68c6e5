"""Tetrahedral meshes for FEM deformable bodies (Drake-free): graded boxes, patches, sizing.

* :func:`box_tet_mesh`: a structured box of ``nx x ny x nz`` cells, each split into 6 tets
  (Kuhn subdivision along the main diagonal: conforming, every tet positively oriented), with
  optional geometric grading towards a point (finer under an indenter, coarser far away).
* :func:`wall_patch_mesh`: a patch of a tissue wall around a point, resampled from the inner wall
  surface onto a structured grid extruded through the wall thickness, with about a target
  number of tets (this coarsens a fine anatomy mesh or refines a coarse one).
* :func:`box_cells_for_count`: the cell counts that give a target element count for a box of
  given size (cells as close to cubes as the aspect ratios allow).
* :func:`select_patch`: the tets of a mesh whose centroids lie within a radius of a point, with
  the vertices renumbered (a region of an anatomy's tissue volume around the workspace).
* :func:`refine_tets`: 1 -> 8 red refinement (edge midpoints; the inner octahedron split along
  its shortest diagonal), and :func:`refine_to_count`: refine until the count reaches a target.
* :func:`boundary_vertices`, :func:`vtk_text`, :func:`tet_volumes`, :func:`surface_faces`.

Vertex order convention (Drake's VolumeElement): the fourth vertex lies on the positive side of
the plane through the first three, i.e. (v1 - v0) x (v2 - v0) . (v3 - v0) > 0.
"""
from __future__ import annotations

import numpy as np

from .anatomy.tet_mesh import vtk_text  # re-exported: the FEM tissue is given to Drake as VTK text

__all__ = ["box_tet_mesh", "structured_tets", "wall_patch_mesh", "box_cells_for_count", "graded_coordinates", "select_patch", "refine_tets",
           "refine_to_count", "tet_volumes", "orient_tets", "surface_faces", "boundary_vertices", "vtk_text",
           "max_edge_length"]

# Kuhn subdivision of the unit cube into 6 tets sharing the diagonal 0 -> 7 (corner index bits: x, y, z).
_KUHN = np.array([[0, 1, 3, 7], [0, 1, 5, 7], [0, 2, 3, 7], [0, 2, 6, 7], [0, 4, 5, 7], [0, 4, 6, 7]])


def graded_coordinates(lo: float, hi: float, n: int, *, focus: float | None = None, ratio: float = 1.0) -> np.ndarray:
    """``n + 1`` node coordinates on [lo, hi]; with ``focus`` and ``ratio`` > 1 the cells grow
    geometrically away from ``focus`` so that the largest is about ``ratio`` times the smallest."""
    if n < 1:
        raise ValueError(f"cells: need at least 1 cell, got {n}")
    if ratio <= 1.0 or focus is None:
        return np.linspace(lo, hi, n + 1)
    # Map a uniform parameter through a monotone function with slope ratio:1 between far and focus.
    s = np.linspace(0.0, 1.0, n + 1)
    f = (float(focus) - lo) / (hi - lo)
    f = min(max(f, 0.0), 1.0)
    # density w(x) = 1 + (ratio - 1) * |x - f| / max(f, 1 - f): cell size ~ w; invert the cumulative.
    xs = np.linspace(0.0, 1.0, 4001)
    w = 1.0 / (1.0 + (ratio - 1.0) * np.abs(xs - f) / max(f, 1.0 - f, 1e-12))
    c = np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(xs))])
    c /= c[-1]
    return lo + (hi - lo) * np.interp(s, c, xs)


def box_tet_mesh(size, cells, *, origin=(0.0, 0.0, 0.0), focus=None, ratio=1.0, mirror=True):
    """A box [origin, origin + size] of ``cells = (nx, ny, nz)`` cells, 6 tets each.

    ``mirror``: cells alternate as mirror images of their neighbours (the Kuhn diagonal flips
    with the parity of each cell index), which keeps the mesh conforming and makes it symmetric
    about every other grid plane; the plain Kuhn pattern (``mirror=False``) has a preferred
    diagonal, under a symmetric load it shears sideways.

    ``focus`` (3 floats, box coordinates in metres) and ``ratio`` grade the cells in each
    direction (``ratio`` = largest / smallest cell, 1 = uniform).  Returns (vertices (N, 3) m,
    tets (6 nx ny nz, 4) int).
    """
    size = np.asarray(size, float)
    if size.shape != (3,) or np.any(size <= 0):
        raise ValueError(f"size: need 3 positive lengths in metres, got {size.tolist()}")
    nx, ny, nz = (int(c) for c in cells)
    o = np.asarray(origin, float)
    axes = [graded_coordinates(o[i], o[i] + size[i], n, focus=None if focus is None else focus[i], ratio=ratio)
            for i, n in enumerate((nx, ny, nz))]
    X, Y, Z = np.meshgrid(*axes, indexing="ij")
    return structured_tets(np.stack([X, Y, Z], axis=3), mirror=mirror)


def structured_tets(nodes: np.ndarray, *, mirror: bool = True):
    """Tets of a structured hexahedral grid ``nodes`` (nx+1, ny+1, nz+1, 3): 6 per cell (Kuhn,
    mirrored by cell parity, see :func:`box_tet_mesh`).  Returns (vertices (N, 3), tets (T, 4))."""
    nodes = np.asarray(nodes, float)
    nx, ny, nz = (d - 1 for d in nodes.shape[:3])
    v = nodes.reshape(-1, 3)
    idx = np.arange(v.shape[0]).reshape(nx + 1, ny + 1, nz + 1)
    i, j, k = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij")
    i, j, k = i.ravel(), j.ravel(), k.ravel()
    fx, fy, fz = ((i & 1), (j & 1), (k & 1)) if mirror else (0 * i, 0 * j, 0 * k)
    corners = np.stack([idx[i + ((b & 1) ^ fx), j + (((b >> 1) & 1) ^ fy), k + (((b >> 2) & 1) ^ fz)]
                        for b in range(8)], axis=1)
    tets = corners[:, _KUHN].reshape(-1, 4)
    return v, orient_tets(v, tets)


def wall_patch_mesh(surface_vertices, surface_faces, center, normal, *, half_size, thickness: float,
                    target_elements: int, layers: int = 2, axis=(1.0, 0.0, 0.0)):
    """A structured FEM patch of a tissue wall, resampled to about ``target_elements`` tets.

    The inner wall surface (``surface_vertices/faces``, m, e.g. an anatomy's lumen mesh) is
    sampled on a ``nu x nv`` grid over the square ``[-a, a] x [-b, b]`` (``half_size = (a, b)``)
    of the plane through ``center`` (a point in the lumen, nearer this wall than any other) normal
    to ``normal`` (the direction from the lumen into the
    wall), with its first grid axis along ``axis`` projected on the plane: a ray along ``normal``
    finds the surface under each grid node (the hit nearest the plane).  Each inner point is
    extruded by ``thickness`` along the local surface normal in ``layers`` layers; each cell is
    split into 6 tets.  This coarsens or refines any source mesh to the requested count.

    Returns (vertices (N, 3), tets (T, 4), grid index (N, 3) of each vertex (i, j, k), k = 0 on
    the inner surface, k = layers on the outer one).  Raises ValueError (with the grid node) when
    a ray misses the surface.
    """
    n = np.asarray(normal, float)
    if not np.linalg.norm(n) > 0:
        raise ValueError("normal: need a nonzero direction")
    n = n / np.linalg.norm(n)
    e1 = np.asarray(axis, float) - (np.asarray(axis, float) @ n) * n
    if np.linalg.norm(e1) < 1e-9:
        e1 = np.cross(n, [0.0, 1.0, 0.0]) if abs(n[1]) < 0.9 else np.cross(n, [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    a, b = (float(x) for x in half_size)
    area_cells = target_elements / (6.0 * layers)
    hcell = np.sqrt(4 * a * b / max(area_cells, 1.0))
    nu, nv = max(2, int(round(2 * a / hcell))), max(2, int(round(2 * b / hcell)))
    us, vs = np.linspace(-a, a, nu + 1), np.linspace(-b, b, nv + 1)
    U, V = np.meshgrid(us, vs, indexing="ij")
    c = np.asarray(center, float)
    far = 10.0 * max(a, b, thickness)
    origins = c + U.reshape(-1, 1) * e1 + V.reshape(-1, 1) * e2 - far * n
    P = _ray_hits_nearest(np.asarray(surface_vertices, float), np.asarray(surface_faces, np.int64), origins, n,
                          far, reach=np.hypot(a, b) + thickness)
    if np.isnan(P).any():
        r = int(np.nonzero(np.isnan(P[:, 0]))[0][0])
        raise ValueError(f"patch: no wall surface along the normal under grid node (u, v) = "
                         f"({U.ravel()[r]:.4g}, {V.ravel()[r]:.4g}) m of the region; make the region smaller")
    P = P.reshape(nu + 1, nv + 1, 3)
    du = np.gradient(P, axis=0)
    dv = np.gradient(P, axis=1)
    N = np.cross(du, dv)
    N /= np.linalg.norm(N, axis=2, keepdims=True)
    N *= np.sign(np.einsum("ijk,k->ij", N, n))[..., None]
    ks = np.linspace(0.0, 1.0, layers + 1)
    nodes = P[:, :, None, :] + thickness * ks[None, None, :, None] * N[:, :, None, :]
    v, t = structured_tets(nodes)
    I, J, K = np.meshgrid(np.arange(nu + 1), np.arange(nv + 1), np.arange(layers + 1), indexing="ij")
    return v, t, np.stack([I.ravel(), J.ravel(), K.ravel()], axis=1)


def box_cells_for_count(size, target: int, *, min_cells: int = 1):
    """(nx, ny, nz) whose 6 nx ny nz tets are nearest ``target``, cells as cubic as possible."""
    size = np.asarray(size, float)
    if target < 6:
        raise ValueError(f"target element count: need at least 6 tets, got {target}")
    h = (np.prod(size) / (target / 6.0)) ** (1.0 / 3.0)
    best = None
    base = np.maximum(np.round(size / h), min_cells).astype(int)
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            for dz in (-1, 0, 1):
                c = np.maximum(base + (dx, dy, dz), min_cells)
                n = 6 * int(np.prod(c))
                cell = size / c
                score = abs(np.log(n / target)) + 0.1 * np.log(cell.max() / cell.min())
                if best is None or score < best[0]:
                    best = (score, tuple(int(x) for x in c))
    return best[1]


def tet_volumes(v: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Signed volumes (m^3) of tets ``t`` over vertices ``v``."""
    a, b, c, d = (v[t[:, i]] for i in range(4))
    return np.einsum("ij,ij->i", np.cross(b - a, c - a), d - a) / 6.0


def orient_tets(v: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Tets reordered so that every signed volume is positive (Drake's convention)."""
    t = np.array(t, np.int64, copy=True)
    neg = tet_volumes(v, t) < 0
    t[neg, 2], t[neg, 3] = t[neg, 3].copy(), t[neg, 2].copy()
    return t


def surface_faces(t: np.ndarray) -> np.ndarray:
    """Boundary triangles (faces that belong to one tet only)."""
    f = np.concatenate([t[:, [0, 1, 2]], t[:, [0, 1, 3]], t[:, [0, 2, 3]], t[:, [1, 2, 3]]])
    key = np.sort(f, axis=1)
    _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    return f[cnt[inv.ravel()] == 1]


def boundary_vertices(t: np.ndarray) -> np.ndarray:
    """Indices of the vertices on the boundary surface."""
    return np.unique(surface_faces(t))


def select_patch(v: np.ndarray, t: np.ndarray, center, radius: float):
    """Tets whose centroids lie within ``radius`` (m) of ``center``; returns (v', t', kept tet indices)."""
    c = v[t].mean(axis=1)
    keep = np.nonzero(np.linalg.norm(c - np.asarray(center, float), axis=1) <= radius)[0]
    if len(keep) == 0:
        raise ValueError(f"patch: no tissue element within {radius} m of {list(np.asarray(center, float))}")
    sub = t[keep]
    used = np.unique(sub)
    remap = -np.ones(len(v), np.int64)
    remap[used] = np.arange(len(used))
    return v[used].copy(), remap[sub], keep


def _ray_hits_nearest(sv, sf, origins, n, far, reach):
    """Per ray ``origins + s n``: the hit on triangles (sv, sf) nearest s = far (NaN: none).
    Moller-Trumbore, vectorised over the triangles within ``reach`` of the rays' plane centre."""
    centre = origins.mean(axis=0) + far * n
    tri = sv[sf]
    keep = np.linalg.norm(tri.mean(axis=1) - centre, axis=1) < reach + far
    tri = tri[keep]
    out = np.full((len(origins), 3), np.nan)
    if len(tri) == 0:
        return out
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    pvec = np.cross(n, e2)
    det = np.einsum("ij,ij->i", e1, pvec)
    ok = np.abs(det) > 1e-18
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    for r, o in enumerate(origins):
        tvec = o - tri[:, 0]
        u = np.einsum("ij,ij->i", tvec, pvec) * inv
        q = np.cross(tvec, e1)
        v = (q @ n) * inv
        s = np.einsum("ij,ij->i", e2, q) * inv
        hit = ok & (u >= -1e-12) & (v >= -1e-12) & (u + v <= 1 + 1e-12)
        if hit.any():
            k = np.argmin(np.where(hit, np.abs(s - far), np.inf))
            out[r] = o + s[k] * n
    return out


def refine_tets(v: np.ndarray, t: np.ndarray):
    """Red refinement: each tet into 8 (4 corner tets + the inner octahedron split in 4)."""
    t = np.asarray(t, np.int64)
    pairs = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)]
    e = np.concatenate([np.sort(t[:, p], axis=1) for p in pairs])
    uniq, inv = np.unique(e, axis=0, return_inverse=True)
    inv = inv.ravel()
    mid = 0.5 * (v[uniq[:, 0]] + v[uniq[:, 1]])
    vn = np.concatenate([v, mid])
    m = (inv.reshape(6, -1).T + len(v))  # (T, 6): midpoints of 01 02 03 12 13 23
    a, b, c, d = t.T
    m01, m02, m03, m12, m13, m23 = m.T
    out = [np.stack(x, axis=1) for x in (
        (a, m01, m02, m03), (m01, b, m12, m13), (m02, m12, c, m23), (m03, m13, m23, d))]
    # Octahedron m01 m02 m03 m12 m13 m23: split along its shortest diagonal.
    diags = [(m01, m23), (m02, m13), (m03, m12)]
    L = np.stack([np.linalg.norm(vn[p] - vn[q], axis=1) for p, q in diags], axis=1)
    best = np.argmin(L, axis=1)
    ring_of = {0: (m02, m12, m13, m03), 1: (m01, m12, m23, m03), 2: (m01, m13, m23, m02)}
    octa = np.zeros((len(t), 4, 4), np.int64)
    for k, (p, q) in enumerate(diags):
        r = ring_of[k]
        sel = best == k
        for i in range(4):
            octa[sel, i] = np.stack([p, q, r[i], r[(i + 1) % 4]], axis=1)[sel]
    tn = np.concatenate(out + [octa.reshape(-1, 4)])
    return vn, orient_tets(vn, tn)


def refine_to_count(v: np.ndarray, t: np.ndarray, target: int, *, max_levels: int = 3):
    """Refine (1 -> 8) while that brings the element count nearer ``target`` (log scale)."""
    for _ in range(max_levels):
        if abs(np.log(8 * len(t) / target)) < abs(np.log(len(t) / target)):
            v, t = refine_tets(v, t)
        else:
            break
    return v, t


def max_edge_length(v: np.ndarray, t: np.ndarray) -> float:
    e = np.concatenate([t[:, [i, j]] for i in range(4) for j in range(i + 1, 4)])
    return float(np.max(np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1)))

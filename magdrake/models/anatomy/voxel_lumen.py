"""Mesh queries and the voxelised lumen for centerline extraction (metres).

Used by :mod:`magdrake.models.anatomy.centerline_extraction` (steps 1 and 2 of its pipeline):

1. **Lumen.** The lumen is the open region bounded by the lumen-facing surface. Three cases:

   * ``"capped"``: an open surface (boundary loops = vessel ends). Each loop is closed with a fan
     of triangles around its centroid; the lumen is the inside of the capped surface (ray parity).
   * ``"inside"``: a closed surface that *is* the lumen boundary (e.g. a capped vessel).
   * ``"cavity"``: a closed thick wall (inner and outer surface joined by a rim at each open
     end, e.g. the shared ``arc.stl``). The wall solid W is voxelised (inside by ray parity plus
     every voxel the surface touches, so thin walls stay leak-tight). The free space F = not W
     is one connected region: the lumen joins the exterior through the openings, so a flood fill
     cannot separate them. What separates them is *enclosure*: from a lumen voxel almost every
     straight ray hits the wall (only rays leaving along the vessel axis escape), while from an
     exterior voxel a large fraction of directions reaches the grid border. For each free voxel
     the number of the 26 lattice directions that escape is counted (exact directional sweeps,
     O(26 N)); the lumen core is the largest 6-connected component of {F, escapes <= 4}, grown
     within {F, escapes <= 9} (at most about a hemisphere of directions, which holds inside a
     tube up to its end plane but not outside it). Deep exterior pockets (the concave side of
     an arch, the crotch between branches) are enclosed too, but the wall separates them from
     the lumen and they are discarded as separate components. The lumen therefore stops short
     of each opening by a fraction of its radius.

   ``lumen="auto"`` picks ``capped`` for an open surface, ``inside`` for a closed surface of
   genus 0 with one component, and ``cavity`` otherwise (genus >= 1 or nested shells). A closed
   wall of genus 0 with a single opening (a cup) needs ``lumen="cavity"`` explicitly.

2. **Resolution.** The voxel size is 1/8 of the smallest lumen diameter, estimated as the minimum
   of the opening diameters and of twice the 5th percentile of the shrinking-ball radii (largest
   empty ball touching a vertex on its lumen side; Ma, Bae & Choi 2012), limited by a voxel
   budget ``max_voxels`` (then the coarsening is reported in ``info["notes"]``). An explicit
   ``voxel_size`` must give a grid within ``MAX_GRID_FACTOR`` x ``max_voxels`` voxels (about
   ``BYTES_PER_VOXEL`` bytes each); otherwise :class:`~magdrake.models.anatomy.io.MeshError`
   names the smallest voxel size that fits.

Bad meshes (non-manifold edges, boundaries that are not simple loops, no enclosed volume) are
refused by :func:`check_tubular_surface` with a one-line MeshError naming the mesh.

Exact distances: nearest point on a triangle (Ericson 2005, *Real-Time Collision Detection*
5.1.5); exact ray casting (Moller & Trumbore 1997).
"""

from __future__ import annotations

from dataclasses import dataclass

import math
import time

import numpy as np

from .mesh_queries import boundary_loops, count_components, edge_face_counts
from .io import MeshError

__all__ = [
    "BYTES_PER_VOXEL",
    "LATTICE_DIRECTIONS_26",
    "MAX_GRID_FACTOR",
    "VoxelGrid",
    "WallDistance",
    "check_tubular_surface",
    "exact_escape_count",
    "largest_voxel_component",
    "lumen_voxels",
    "mesh_source",
    "mesh_topology",
    "point_mesh_distance",
    "smallest_voxel_size",
]

#: an explicit ``voxel_size`` may give a grid of up to MAX_GRID_FACTOR x ``max_voxels`` voxels
MAX_GRID_FACTOR = 20
#: approximate peak memory per grid voxel of the voxelisation (wall and free masks, escape
#: counts, component labels, distance transform and index arrays), for the budget message
BYTES_PER_VOXEL = 40


def mesh_source(mesh) -> str:
    """The file a mesh was loaded from (``mesh.metadata["source"]``), for error messages."""
    md = getattr(mesh, "metadata", None) or {}
    return str(md.get("source", "<mesh>"))

# ----------------------------------------------------------------------------------------------
# geometry helpers
# ----------------------------------------------------------------------------------------------
def _closest_point_on_triangles(p, a, b, c):
    """Closest points on triangles (a, b, c) to points p, all (n, 3) (Ericson 2005, 5.1.5)."""
    ab, ac, ap = b - a, c - a, p - a
    d1 = np.einsum("ij,ij->i", ab, ap)
    d2 = np.einsum("ij,ij->i", ac, ap)
    bp = p - b
    d3 = np.einsum("ij,ij->i", ab, bp)
    d4 = np.einsum("ij,ij->i", ac, bp)
    cp = p - c
    d5 = np.einsum("ij,ij->i", ab, cp)
    d6 = np.einsum("ij,ij->i", ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v = vb / denom
        w = vc / denom
        out = a + ab * v[:, None] + ac * w[:, None]  # interior (face region)
        # edge regions
        t_ab = d1 / (d1 - d3)
        t_ac = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
    m_bc = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)
    out = np.where(m_bc[:, None], b + (c - b) * t_bc[:, None], out)
    m_ac = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
    out = np.where(m_ac[:, None], a + ac * t_ac[:, None], out)
    m_ab = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
    out = np.where(m_ab[:, None], a + ab * t_ab[:, None], out)
    # vertex regions
    m_c = (d6 >= 0) & (d5 <= d6)
    out = np.where(m_c[:, None], c, out)
    m_b = (d3 >= 0) & (d4 <= d3)
    out = np.where(m_b[:, None], b, out)
    m_a = (d1 <= 0) & (d2 <= 0)
    out = np.where(m_a[:, None], a, out)
    return out


def point_mesh_distance(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Exact unsigned distance from each point to a triangle mesh (nearest point on a face).

    Candidate faces are those whose bounding sphere can lie within the distance to the nearest
    vertex, which is an upper bound; the result is exact.
    """
    from scipy.spatial import cKDTree

    pts = np.atleast_2d(np.asarray(points, dtype=float))
    v = np.asarray(vertices, dtype=float)
    f = np.asarray(faces, dtype=np.int64)
    tri = v[f]
    cen = tri.mean(axis=1)
    rad = np.linalg.norm(tri - cen[:, None, :], axis=2).max(axis=1)
    rmax = float(rad.max())
    upper, _ = cKDTree(v).query(pts)
    ctree = cKDTree(cen)
    out = np.empty(len(pts))
    chunk = 256
    for s in range(0, len(pts), chunk):
        sl = slice(s, s + chunk)
        cands = ctree.query_ball_point(pts[sl], upper[sl] + rmax + 1e-12)
        lens = np.array([len(c) for c in cands])
        idx_p = np.repeat(np.arange(s, s + len(lens)), lens)
        idx_f = np.concatenate([np.asarray(c, dtype=np.int64) for c in cands])
        q = _closest_point_on_triangles(pts[idx_p], tri[idx_f, 0], tri[idx_f, 1], tri[idx_f, 2])
        d = np.linalg.norm(pts[idx_p] - q, axis=1)
        best = np.full(len(lens), np.inf)
        np.minimum.at(best, idx_p - s, d)
        out[sl] = best
    return out


def mesh_topology(vertices, faces):
    """(is_closed, n_components, genus or None, loops)."""
    f = np.asarray(faces, dtype=np.int64)
    uniq, counts = edge_face_counts(f)
    loops = boundary_loops(f) if np.any(counts == 1) else []
    closed = not loops and not np.any(counts > 2)
    comps = count_components(len(vertices), f)
    chi = len(np.unique(f)) - len(uniq) + len(f)
    g2 = 2 * comps - len(loops) - chi
    genus = g2 // 2 if (g2 >= 0 and g2 % 2 == 0 and not np.any(counts > 2)) else None
    return closed, comps, genus, loops


def _signed_volume(vertices, faces) -> float:
    tri = np.asarray(vertices, dtype=float)[np.asarray(faces, dtype=np.int64)]
    return float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0)


def check_tubular_surface(vertices, faces, source: str = "<mesh>") -> None:
    """Refuse meshes the centerline cannot be extracted from, with a one-line MeshError.

    Expected: finite coordinates, a manifold surface (every edge used by one or two faces),
    boundary edges forming simple loops (the vessel ends), and a non-zero enclosed volume
    (openings capped): |V| > 1e-6 A d (A area, d bounding-box diagonal; a tube of radius r has
    V / A = r / 2, so this only refuses flat or zero-thickness meshes).
    """
    v = np.asarray(vertices, dtype=float)
    f = np.asarray(faces, dtype=np.int64)
    if len(v) == 0 or len(f) == 0:
        raise MeshError(f"{source}: empty mesh ({len(v)} vertices, {len(f)} faces); expected a "
                        "tubular surface")
    if not np.all(np.isfinite(v)):
        raise MeshError(f"{source}: vertex coordinates contain NaN or infinity; expected finite numbers")
    _, counts = edge_face_counts(f)
    if np.any(counts > 2):
        raise MeshError(
            f"{source}: {int((counts > 2).sum())} non-manifold edge(s) (shared by more than two "
            "faces); expected a manifold tubular surface ('magdrake anatomy inspect' lists the defects)"
        )
    if np.any(counts == 1):
        e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
        ue, ec = np.unique(np.sort(e, axis=1), axis=0, return_counts=True)
        deg = np.bincount(ue[ec == 1].ravel(), minlength=len(v))
        if np.any(deg > 2):
            raise MeshError(
                f"{source}: the boundary is not a set of simple loops ({int((deg > 2).sum())} "
                "vertices where boundary loops touch); expected each vessel end to be its own loop"
            )
    loops = boundary_loops(f) if np.any(counts == 1) else []
    cv, cf = _cap_loops(v, f, loops)
    vol = _signed_volume(cv, cf)
    tri = v[f]
    area = float(0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum())
    diag = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))
    if not abs(vol) > 1e-6 * area * diag:
        raise MeshError(
            f"{source}: the surface encloses no volume ({len(f)} face(s), area {area:.3g} m^2, "
            f"enclosed volume {abs(vol):.3g} m^3 with the openings capped): a flat or zero-thickness "
            "mesh; expected a tubular surface around a lumen"
        )


def _grid_shape(bmin, bmax, pitch) -> tuple[int, int, int]:
    return _make_grid(np.asarray(bmin, float), np.asarray(bmax, float), pitch).shape


def smallest_voxel_size(bmin, bmax, max_voxels: float) -> float:
    """Smallest voxel size (m) whose grid over the box [bmin, bmax] has at most ``max_voxels``
    voxels (bisection: the count decreases with the voxel size)."""
    ext = float(np.max(np.asarray(bmax, float) - np.asarray(bmin, float)))
    lo, hi = ext * 1e-9, ext
    for _ in range(100):
        mid = np.sqrt(lo * hi)
        if float(math.prod(_grid_shape(bmin, bmax, mid))) > max_voxels:  # exact: no int64 overflow
            lo = mid
        else:
            hi = mid
        if hi / lo < 1.0 + 1e-6:
            break
    return float(hi)


def _cap_loops(vertices, faces, loops):
    """Close each boundary loop with a fan of triangles around its centroid."""
    v = [np.asarray(vertices, dtype=float)]
    f = [np.asarray(faces, dtype=np.int64)]
    n = len(v[0])
    for lp in loops:
        c = v[0][lp].mean(axis=0)
        v.append(c[None])
        nxt = np.roll(lp, -1)
        f.append(np.column_stack([lp, nxt, np.full(len(lp), n)]))
        n += 1
    return np.concatenate(v), np.concatenate(f)



# ----------------------------------------------------------------------------------------------
# voxelisation
# ----------------------------------------------------------------------------------------------
@dataclass
class VoxelGrid:
    origin: np.ndarray  # centre of voxel (0, 0, 0)
    pitch: float
    shape: tuple[int, int, int]

    def centers(self, idx):
        return self.origin + self.pitch * np.asarray(idx, dtype=float)


def _make_grid(bmin, bmax, pitch, pad=3) -> VoxelGrid:
    # a generic sub-voxel offset keeps voxel centres off mesh vertices and edges
    origin = bmin - pitch * (pad - 0.5) + pitch * np.array([0.1123, 0.2357, 0.3613])
    shape = tuple(int(x) for x in np.ceil((bmax - origin) / pitch).astype(int) + pad)
    return VoxelGrid(origin, float(pitch), shape)


def _inside_parity(vertices, faces, grid: VoxelGrid) -> np.ndarray:
    """Voxel centres inside a closed surface: parity of crossings along +z for each column."""
    v = (np.asarray(vertices, dtype=float) - grid.origin) / grid.pitch  # grid units
    tri = v[np.asarray(faces, dtype=np.int64)]
    nx, ny, nz = grid.shape
    x, y, z = tri[:, :, 0], tri[:, :, 1], tri[:, :, 2]
    i0 = np.clip(np.ceil(x.min(1)).astype(int), 0, nx)
    i1 = np.clip(np.floor(x.max(1)).astype(int), -1, nx - 1)
    j0 = np.clip(np.ceil(y.min(1)).astype(int), 0, ny)
    j1 = np.clip(np.floor(y.max(1)).astype(int), -1, ny - 1)
    ni = np.maximum(i1 - i0 + 1, 0)
    nj = np.maximum(j1 - j0 + 1, 0)
    cnt = ni * nj
    toggles = np.zeros((nx, ny, nz + 1), dtype=np.int8)
    if cnt.sum() == 0:
        return np.zeros(grid.shape, dtype=bool)
    t_id = np.repeat(np.arange(len(tri)), cnt)
    local = np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    ci = i0[t_id] + local // np.maximum(nj[t_id], 1)
    cj = j0[t_id] + local % np.maximum(nj[t_id], 1)
    px, py = ci.astype(float), cj.astype(float)
    ax, ay, az = x[t_id, 0], y[t_id, 0], z[t_id, 0]
    bx, by, bz = x[t_id, 1], y[t_id, 1], z[t_id, 1]
    cx, cy, cz = x[t_id, 2], y[t_id, 2], z[t_id, 2]
    det = (bx - ax) * (cy - ay) - (cx - ax) * (by - ay)
    with np.errstate(divide="ignore", invalid="ignore"):
        l1 = ((px - ax) * (cy - ay) - (cx - ax) * (py - ay)) / det
        l2 = ((bx - ax) * (py - ay) - (px - ax) * (by - ay)) / det
        l0 = 1.0 - l1 - l2
        ok = (np.abs(det) > 1e-14) & (l0 >= 0) & (l1 >= 0) & (l2 >= 0)
        zc = l0 * az + l1 * bz + l2 * cz
    k = np.clip(np.ceil(zc[ok]).astype(int), 0, nz)
    np.add.at(toggles, (ci[ok], cj[ok], k), 1)
    parity = np.cumsum(toggles, axis=2, dtype=np.int32)[:, :, :nz] % 2
    return parity.astype(bool)


def _surface_voxels(vertices, faces, grid: VoxelGrid) -> np.ndarray:
    """Voxels touched by the surface: triangles sampled at <= pitch/3 spacing."""
    v = (np.asarray(vertices, dtype=float) - grid.origin) / grid.pitch
    tri = v[np.asarray(faces, dtype=np.int64)]
    edge = np.max(np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2), axis=1)
    nsub = np.maximum(1, np.ceil(edge * 3.0).astype(int))
    out = np.zeros(grid.shape, dtype=bool)
    for n in np.unique(nsub):
        sel = tri[nsub == n]
        ii, jj = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
        keep = ii + jj <= n
        w1, w2 = ii[keep] / n, jj[keep] / n
        w0 = 1.0 - w1 - w2
        pts = (sel[:, None, 0] * w0[None, :, None] + sel[:, None, 1] * w1[None, :, None]
               + sel[:, None, 2] * w2[None, :, None]).reshape(-1, 3)
        idx = np.rint(pts).astype(int)
        good = np.all((idx >= 0) & (idx < np.array(grid.shape)), axis=1)
        idx = idx[good]
        out[idx[:, 0], idx[:, 1], idx[:, 2]] = True
    return out


LATTICE_DIRECTIONS_26 = [(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1) if (i, j, k) != (0, 0, 0)]


def _escape_count(wall: np.ndarray) -> np.ndarray:
    """For each voxel, how many of the 26 lattice directions reach the grid border unblocked.

    Exact directional sweep: esc_d(x) = free(x) and esc_d(x + d), esc_d = True outside the grid.
    """
    free = ~wall
    count = np.zeros(wall.shape, dtype=np.uint8)
    for d in LATTICE_DIRECTIONS_26:
        a = next(i for i in range(3) if d[i] != 0)
        others = [i for i in range(3) if i != a]
        fa = np.moveaxis(free, a, 0)
        ca = np.moveaxis(count, a, 0)
        s1, s2 = d[others[0]], d[others[1]]
        n = fa.shape[0]
        order = range(n - 1, -1, -1) if d[a] > 0 else range(n)
        prev = np.ones(fa.shape[1:], dtype=bool)
        padded = np.ones((fa.shape[1] + 2, fa.shape[2] + 2), dtype=bool)
        for i in order:
            padded[1:-1, 1:-1] = prev
            shifted = padded[1 + s1:1 + s1 + fa.shape[1], 1 + s2:1 + s2 + fa.shape[2]]
            cur = fa[i] & shifted
            ca[i] += cur
            prev = cur
    return count


def largest_voxel_component(mask: np.ndarray, connectivity: int = 1):
    from scipy import ndimage

    struct = ndimage.generate_binary_structure(3, connectivity)
    lab, n = ndimage.label(mask, structure=struct)
    if n == 0:
        return np.zeros_like(mask), 0, lab, np.zeros(1, dtype=np.int64)
    sizes = np.bincount(lab.ravel())
    sizes[0] = 0
    return lab == int(np.argmax(sizes)), n, lab, sizes


def _choose_mode(closed, comps, genus, loops) -> str:
    if not closed:
        return "capped" if loops else "inside"
    if comps == 1 and genus == 0:
        return "inside"
    return "cavity"


def _shrinking_ball_radius(samples, normals, query_idx, r_max, min_sep, n_iter=40, k=32):
    """Radius of the largest empty ball touching each query sample on its normal side.

    Shrinking-ball medial-axis estimate (Ma, Bae & Choi 2012): start with radius r_max, then
    repeatedly shrink to the ball through p and a sample q inside it,
    r = |p - q|^2 / (2 n . (q - p)), until no sample lies inside. Samples closer to p than
    ``min_sep`` (its face size) are ignored: on a faceted surface they only measure the facet
    kinks, not the lumen.
    """
    from scipy.spatial import cKDTree

    tree = cKDTree(samples)
    k = int(min(k, len(samples)))  # fewer samples than neighbours: query pads with index n
    p = samples[query_idx]
    n = normals[query_idx]
    sep = np.asarray(min_sep, dtype=float)
    r = np.full(len(p), float(r_max))
    active = np.ones(len(p), dtype=bool)
    for _ in range(n_iter):
        if not active.any():
            break
        ai = np.nonzero(active)[0]
        c = p[ai] + r[ai, None] * n[ai]
        dist, j = tree.query(c, k=k)
        dist, j = dist.reshape(len(ai), k), j.reshape(len(ai), k)
        q = samples[j]  # (m, k, 3)
        dq = q - p[ai, None, :]
        denom = 2.0 * np.einsum("ik,ijk->ij", n[ai], dq)
        with np.errstate(divide="ignore", invalid="ignore"):
            r_new = np.einsum("ijk,ijk->ij", dq, dq) / denom
        ok = ((dist < r[ai, None] * (1 - 1e-6)) & (np.linalg.norm(dq, axis=2) > sep[ai, None])
              & (denom > 0) & (r_new < r[ai, None]))
        r_cand = np.where(ok, r_new, np.inf).min(axis=1)
        shrink = np.isfinite(r_cand)
        r[ai[shrink]] = r_cand[shrink]
        active[ai[~shrink]] = False
    return r


def _estimate_min_diameter(vertices, faces, mode, loops, rng, source="<mesh>") -> float:
    """Smallest lumen diameter (m): min of the opening diameters and of the 10th percentile of
    the lumen-side shrinking-ball diameters (a shape-diameter estimate)."""
    v = np.asarray(vertices, dtype=float)
    f = np.asarray(faces, dtype=np.int64)
    cands = []
    for lp in loops:
        pp = v[lp]
        cands.append(2.0 * np.linalg.norm(pp - pp.mean(axis=0), axis=1).mean())
    diag = float(np.linalg.norm(v.max(0) - v.min(0)))
    if mode == "capped":
        cv, cf = _cap_loops(v, f, loops)
        tri = cv[cf]
        vol = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0
        sign = -1.0 if vol > 0 else 1.0  # lumen side is opposite to the outward normal
    elif mode == "inside":
        tri = v[f]
        vol = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0
        sign = -1.0 if vol > 0 else 1.0
    else:  # cavity: outward normals of the wall solid point into the lumen on its inner sheet
        tri = v[f]
        vol = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0
        sign = 1.0 if vol > 0 else -1.0
    # shrinking balls from the vertices along their (area-weighted) vertex normals, with the
    # other vertices as samples: vertices lie on the true surface, so facet kinks do not bias it
    tv = v[f]
    fn = np.cross(tv[:, 1] - tv[:, 0], tv[:, 2] - tv[:, 0])
    vn = np.zeros_like(v)
    for k in range(3):
        np.add.at(vn, f[:, k], fn)
    ln = np.linalg.norm(vn, axis=1)
    ok = ln > 0
    vn[ok] /= ln[ok, None]
    q = np.nonzero(ok)[0]
    if len(q) > 5000:
        q = rng.choice(q, 5000, replace=False)
    # ignore near-coincident vertices (closer than half the mean incident edge length)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    el = np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1)
    esum = np.bincount(e.ravel(), weights=np.repeat(el, 2), minlength=len(v))
    ecnt = np.bincount(e.ravel(), minlength=len(v))
    sep = 0.5 * esum[q] / np.maximum(ecnt[q], 1)
    r = _shrinking_ball_radius(v, sign * vn, q, r_max=diag, min_sep=sep)
    r = r[r < 0.5 * diag]
    if len(r) >= 10:
        cands.append(float(2.0 * np.percentile(r, 5)))
    if not cands:
        raise MeshError(f"{source}: could not estimate the smallest lumen diameter (no opening and "
                        "too few usable vertices); pass an explicit voxel size (voxel_size=..., "
                        "or --voxel-size on the command line)")
    return float(min(cands))


def lumen_voxels(mesh, *, voxel_size=None, lumen="auto", max_voxels=6_000_000, seed=0,
                 progress=None):
    """Voxelised lumen -> (mask, grid, mode, info). See the module docstring, steps 1 and 2.

    ``progress(stage, seconds, detail)``, if given, is called after the voxel-size estimate
    ("voxel size") and after the voxelisation ("voxelise").
    """
    v = np.asarray(mesh.vertices, dtype=float)
    f = np.asarray(mesh.faces, dtype=np.int64)
    src = mesh_source(mesh)
    if lumen not in ("auto", "capped", "inside", "cavity"):
        raise ValueError(f"lumen must be 'auto', 'capped', 'inside' or 'cavity', got {lumen!r}")
    check_tubular_surface(v, f, src)
    t0 = time.perf_counter()
    closed, comps, genus, loops = mesh_topology(v, f)
    mode = _choose_mode(closed, comps, genus, loops) if lumen == "auto" else lumen
    if mode == "capped" and not loops:
        raise MeshError(f"{src}: lumen='capped' needs an open surface with boundary loops, but the "
                        "surface is closed")
    info: dict = {"closed": closed, "components": comps, "genus": genus,
                  "n_openings": len(loops), "notes": []}
    bmin, bmax = v.min(axis=0), v.max(axis=0)
    diag = float(np.linalg.norm(bmax - bmin))
    box = " x ".join(f"{x:.3g}" for x in bmax - bmin)
    if voxel_size is None:
        budget_pitch = smallest_voxel_size(bmin, bmax, max_voxels)
        d_min = _estimate_min_diameter(v, f, mode, loops, np.random.default_rng(seed), src)
        info["estimated_min_diameter_m"] = d_min
        pitch = max(d_min / 8.0, budget_pitch)
        if pitch > d_min / 8.0 * 1.0001:
            info["notes"].append(
                f"voxel size limited by max_voxels={max_voxels}: {pitch * 1e3:.3g} mm = smallest "
                f"lumen diameter / {d_min / pitch:.2g} (target /8)"
            )
        if progress is not None:
            progress("voxel size", time.perf_counter() - t0,
                     f"{pitch * 1e3:.3g} mm (smallest lumen diameter ~{d_min * 1e3:.3g} mm / 8)")
    else:
        try:
            pitch = float(voxel_size)
        except (TypeError, ValueError):
            pitch = float("nan")
        if not np.isfinite(pitch) or pitch <= 0:
            raise ValueError(f"voxel_size must be a positive length in metres, got {voxel_size!r}")
        if pitch > diag / 10.0:
            raise ValueError(
                f"voxel size {pitch:g} m is not small against {src} (bounding box {box} m): expected "
                f"at most a tenth of its diagonal ({diag / 10.0:.3g} m), typically 1/8 of the "
                "smallest lumen diameter"
            )
        limit = MAX_GRID_FACTOR * max_voxels
        shape = _grid_shape(bmin, bmax, pitch)
        n_vox = float(math.prod(shape))  # Python ints: np.prod would overflow int64 for tiny voxels
        if n_vox > limit:
            h_min = smallest_voxel_size(bmin, bmax, limit)
            h_sug = float(f"{h_min * 1.01:.2g}")
            h_sug = h_sug if h_sug >= h_min else float(f"{h_min * 1.1:.2g}")
            raise ValueError(
                f"voxel size {pitch:g} m gives a {' x '.join(map(str, shape))} grid over {src} "
                f"({n_vox:.3g} voxels, about {n_vox * BYTES_PER_VOXEL / 1e9:.3g} GB), more than "
                f"the limit of {limit:.3g} voxels; use a voxel size of at least {h_sug:g} m "
                f"(--voxel-size {h_sug:g})"
            )
    t1 = time.perf_counter()
    grid = _make_grid(bmin, bmax, pitch)
    if mode == "capped":
        cv, cf = _cap_loops(v, f, loops)
        mask = _inside_parity(cv, cf, grid)
    elif mode == "inside":
        mask = _inside_parity(v, f, grid)
    else:
        wall = _inside_parity(v, f, grid) | _surface_voxels(v, f, grid)
        esc = _escape_count(wall)
        free = ~wall
        core, n_core, _, sizes = largest_voxel_component(free & (esc <= 4), 1)
        if not core.any():
            raise MeshError(f"{src}: no enclosed lumen found inside the closed surface at voxel size "
                            f"{pitch:g} m; expected a thick vessel wall (or pass a smaller voxel size)")
        from scipy import ndimage

        lab, _ = ndimage.label(free & (esc <= 9), structure=ndimage.generate_binary_structure(3, 1))
        ids = np.unique(lab[core])
        mask = np.isin(lab, ids[ids > 0])
        info["discarded_enclosed_pockets"] = int(max(n_core - 1, 0))
    if not mask.any():
        raise MeshError(f"{src}: the lumen is empty at voxel size {pitch:g} m; pass a smaller voxel "
                        "size (voxel_size=..., or --voxel-size on the command line)")
    info["n_lumen_voxels"] = int(mask.sum())
    info["grid_shape"] = grid.shape
    if progress is not None:
        progress("voxelise", time.perf_counter() - t1,
                 f"{mode} lumen, {' x '.join(map(str, grid.shape))} grid of {pitch * 1e3:.3g} mm, "
                 f"{info['n_lumen_voxels']} lumen voxels")
    return mask, grid, mode, info


class WallDistance:
    """Exact distance to the mesh surface, D(p)."""

    def __init__(self, vertices, faces):
        self.v = np.asarray(vertices, dtype=float)
        self.f = np.asarray(faces, dtype=np.int64)

    def __call__(self, pts):
        return point_mesh_distance(pts, self.v, self.f)



def exact_escape_count(points, vertices, faces, chunk: int = 50_000) -> np.ndarray:
    """Number of the 26 lattice directions whose ray from each point misses every triangle
    (Moller & Trumbore 1997 ray-triangle test; faces in chunks to bound the memory)."""
    d = np.array(LATTICE_DIRECTIONS_26, dtype=float)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    tri_all = np.asarray(vertices, dtype=float)[np.asarray(faces, dtype=np.int64)]
    pts = np.atleast_2d(points)
    hit_any = np.zeros((len(pts), len(d)), dtype=bool)
    with np.errstate(divide="ignore", invalid="ignore"):
        for s in range(0, len(tri_all), chunk):
            tri = tri_all[s:s + chunk]
            a, e1, e2 = tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
            pv = np.cross(d[:, None, :], e2[None])  # (26, F, 3)
            inv = 1.0 / np.einsum("rfk,fk->rf", pv, e1)
            for i, p in enumerate(pts):
                tv = p - a
                u = np.einsum("fk,rfk->rf", tv, pv) * inv
                qv = np.cross(tv, e1)
                v = (d @ qv.T) * inv
                t = (qv * e2).sum(axis=1)[None] * inv
                hit_any[i] |= ((u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)).any(axis=1)
    return (~hit_any).sum(axis=1).astype(int)

"""Centerline extraction for tubular anatomy meshes (vessels, airways, GI tract).

Pipeline (voxel lumen -> medial tree -> graph -> exact-distance refinement):

1. **Lumen** and 2. **resolution**: the lumen (``"capped"`` open surface, ``"inside"`` closed
   lumen surface, or ``"cavity"`` of a closed thick wall) is voxelised at 1/8 of the smallest
   lumen diameter, or at an explicit ``voxel_size``, within a voxel budget: see
   :mod:`magdrake.models.anatomy.voxel_lumen`, which also holds the exact mesh distance.

3. **Medial tree.** TEASAR (Sato et al. 2000): from a root at a lumen end, paths of least cost
   (length / D^2, D = voxel distance to the wall, which keeps paths on the distance ridge for
   any vessel size) are traced to the farthest voxel not yet covered; voxels within 1.5 D + 2
   voxels of each new path are covered; repeat until all are covered. (3-D thinning with
   ``skimage.morphology.skeletonize`` was tried first and rejected: in scikit-image 0.26 it
   deletes a straight digital cylinder of even cross-section entirely.) Tree voxels of degree
   1 are ends, >= 3 junctions; terminal branches shorter than ``spur_factor`` x the junction
   radius are pruned and degree-2 nodes merged.

4. **Refinement on the exact wall distance** D(p) (nearest point on a triangle, Ericson 2005,
   *Real-Time Collision Detection* 5.1.5): end hooks towards a corner of the end section are
   trimmed; junctions are moved to where the side branches' axes (lines fitted outside the
   junction ball) meet the parent path; points are re-centred in their normal plane with the
   symmetric-probe step 0.5 sum_i [D(p + delta n_i) - D(p - delta n_i)] n_i (exact for a tube,
   where D = r - |offset|), never leaving the voxel lumen; Gaussian smoothing along each branch
   with fixed ends; ``capped`` ends are extended to the centre of their opening. The radius of
   each point is its exact D (for ``capped`` lumens the caps are not part of the wall).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .centerline_pruning import mesh_radius_floor, prune_centerline
from .io import MeshError
from .voxel_lumen import (
    LATTICE_DIRECTIONS_26,
    WallDistance,
    exact_escape_count,
    largest_voxel_component,
    lumen_voxels,
    mesh_source,
    mesh_topology,
    point_mesh_distance,
)

__all__ = [
    "CenterlineGraph",
    "extract_centerline",
    "shortest_path",
    "smooth_and_resample",
    "write_centerline_csv",
    "read_centerline_csv",
    "centerline_file",
    "point_mesh_distance",
    "lumen_voxels",
]


# ----------------------------------------------------------------------------------------------
# result type
# ----------------------------------------------------------------------------------------------
@dataclass
class CenterlineGraph:
    """Centerline as a graph of branches (polylines) between nodes (ends and junctions).

    ``branches[i]`` is an (n_i, 3) polyline in metres from node ``branch_nodes[i, 0]`` to node
    ``branch_nodes[i, 1]`` (its first and last points equal those nodes' positions);
    ``radii[i]`` the (n_i,) lumen radius (distance to the wall) at those points.
    """

    branches: list[np.ndarray]
    radii: list[np.ndarray]
    branch_nodes: np.ndarray  # (n_branches, 2) int
    nodes: np.ndarray  # (n_nodes, 3) m
    node_radius: np.ndarray  # (n_nodes,) m
    voxel_size_m: float
    lumen_mode: str
    info: dict = field(default_factory=dict)

    @property
    def n_branches(self) -> int:
        return len(self.branches)

    @property
    def node_degree(self) -> np.ndarray:
        deg = np.zeros(len(self.nodes), dtype=int)
        for a, b in self.branch_nodes:
            deg[a] += 1
            deg[b] += 1
        return deg

    @property
    def ends(self) -> np.ndarray:
        """Indices of end nodes (degree 1)."""
        return np.nonzero(self.node_degree == 1)[0]

    @property
    def junctions(self) -> np.ndarray:
        """Indices of junction nodes (degree >= 3)."""
        return np.nonzero(self.node_degree >= 3)[0]

    @property
    def adjacency(self) -> dict[int, list[tuple[int, int]]]:
        """node -> list of (neighbouring node, branch index)."""
        adj: dict[int, list[tuple[int, int]]] = {i: [] for i in range(len(self.nodes))}
        for k, (a, b) in enumerate(self.branch_nodes):
            adj[int(a)].append((int(b), k))
            adj[int(b)].append((int(a), k))
        return adj

    def branch_length(self, i: int) -> float:
        return float(np.linalg.norm(np.diff(self.branches[i], axis=0), axis=1).sum())

    @property
    def total_length_m(self) -> float:
        return float(sum(self.branch_length(i) for i in range(self.n_branches)))

    def points(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """All branch points stacked -> (points (N, 3), radii (N,), branch_id (N,))."""
        if not self.branches:
            return np.zeros((0, 3)), np.zeros(0), np.zeros(0, dtype=int)
        pts = np.concatenate(self.branches)
        rad = np.concatenate(self.radii)
        bid = np.concatenate([np.full(len(b), i) for i, b in enumerate(self.branches)])
        return pts, rad, bid

    def is_connected(self) -> bool:
        if len(self.nodes) == 0:
            return False
        seen = {0}
        stack = [0]
        adj = self.adjacency
        while stack:
            n = stack.pop()
            for m, _ in adj[n]:
                if m not in seen:
                    seen.add(m)
                    stack.append(m)
        return len(seen) == len(self.nodes)

    def summary(self) -> str:
        deg = self.node_degree
        lines = [
            f"centerline: {self.n_branches} branches, {len(self.ends)} ends, "
            f"{len(self.junctions)} junctions, total length {self.total_length_m:.4g} m, "
            f"connected {'yes' if self.is_connected() else 'no'}",
            f"  lumen mode {self.lumen_mode}, voxel size {self.voxel_size_m * 1e3:.3g} mm",
        ]
        for i in self.ends:
            lines.append(
                f"  end {i}: ({', '.join(f'{c:.4g}' for c in self.nodes[i])}) m, radius "
                f"{self.node_radius[i] * 1e3:.3g} mm"
            )
        for i in np.nonzero(deg >= 3)[0]:
            lines.append(
                f"  junction {i} (degree {deg[i]}): ({', '.join(f'{c:.4g}' for c in self.nodes[i])}) m"
            )
        for note in self.info.get("notes", []):
            lines.append(f"  note: {note}")
        return "\n".join(lines)



# ----------------------------------------------------------------------------------------------
# medial tree (TEASAR) -> graph
# ----------------------------------------------------------------------------------------------
_FWD13 = [d for d in LATTICE_DIRECTIONS_26 if d > (0, 0, 0)]


def _voxel_graph(mask: np.ndarray, pitch: float, node_cost: np.ndarray | None):
    """Sparse 26-neighbour graph of the mask voxels; edge weight = length x mean node cost."""
    from scipy.sparse import coo_matrix

    coords = np.argwhere(mask)
    index = -np.ones(mask.shape, dtype=np.int64)
    index[tuple(coords.T)] = np.arange(len(coords))
    rows, cols, w = [], [], []
    shape = np.array(mask.shape)
    for off in _FWD13:
        q = coords + np.array(off)
        ok = np.all(q < shape, axis=1) & np.all(q >= 0, axis=1)
        j = np.full(len(coords), -1, dtype=np.int64)
        j[ok] = index[tuple(q[ok].T)]
        i = np.nonzero(j >= 0)[0]
        j = j[i]
        length = pitch * float(np.sqrt(sum(c * c for c in off)))
        rows.append(i)
        cols.append(j)
        if node_cost is None:
            w.append(np.full(len(i), length))
        else:
            w.append(length * 0.5 * (node_cost[i] + node_cost[j]))
    m = len(coords)
    g = coo_matrix((np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))), shape=(m, m))
    return coords, g.tocsr()


def _teasar_tree(mask, edt, pitch, ball_scale=1.5, ball_const=2.0):
    """Medial tree of the lumen voxels (TEASAR, Sato et al. 2000, with a 1/D^2 centring cost).

    Root: the geodesically farthest voxel from the deepest voxel (an end). A shortest-path tree
    from the root is computed with edge cost length / D^2 (D = distance to the wall), which keeps
    paths on the distance ridge whatever the vessel radius. Repeatedly the farthest (geodesic,
    Euclidean) voxel not yet covered is joined to the tree along that shortest-path tree, and
    the voxels within ``ball_scale`` D + ``ball_const`` voxels of the new path are marked
    covered, until every voxel is covered. Returns (coords, parent (-1 for the root), in_tree).
    """
    from scipy.sparse.csgraph import dijkstra
    from scipy.spatial import cKDTree

    d_vox = edt[mask] / pitch
    coords, g_len = _voxel_graph(mask, pitch, None)
    start = int(np.argmax(d_vox))
    dist0 = dijkstra(g_len, directed=False, indices=start)
    reach = np.isfinite(dist0)
    root = int(np.argmax(np.where(reach, dist0, -1)))
    daf = dijkstra(g_len, directed=False, indices=root)
    cost = 1.0 / np.maximum(d_vox, 0.5) ** 2
    _, g_pen = _voxel_graph(mask, pitch, cost)
    _, pred = dijkstra(g_pen, directed=False, indices=root, return_predecessors=True)
    covered = ~np.isfinite(daf)
    in_tree = np.zeros(len(coords), dtype=bool)
    in_tree[root] = True
    tree = cKDTree(coords)
    radius = ball_scale * d_vox + ball_const
    order_daf = np.where(np.isfinite(daf), daf, -1.0)
    n_iter = 0
    while True:
        cand = np.where(covered, -1.0, order_daf)
        target = int(np.argmax(cand))
        if cand[target] < 0:
            break
        path = [target]
        while not in_tree[path[-1]]:
            nxt = int(pred[path[-1]])
            if nxt < 0:
                break
            path.append(nxt)
        path = np.array(path)
        in_tree[path] = True
        covered[path] = True
        for nb in tree.query_ball_point(coords[path], radius[path]):
            covered[nb] = True
        n_iter += 1
        if n_iter > 100_000:  # pragma: no cover - every iteration covers >= 1 voxel
            break
    parent = np.where(in_tree, pred, -1)
    parent[root] = -1
    return coords, parent, in_tree, root


def _tree_branches(parent, in_tree, root):
    """Branches of the tree (voxel index paths between ends/junctions) -> (node voxel list,
    list of (node_a, node_b, path))."""
    idx = np.nonzero(in_tree)[0]
    n_child = np.zeros(len(parent), dtype=int)
    np.add.at(n_child, parent[idx][parent[idx] >= 0], 1)
    degree = n_child + (parent >= 0)
    is_node = in_tree & (degree != 2)
    is_node[root] = True
    node_ids = np.nonzero(is_node)[0]
    node_of = {int(v): k for k, v in enumerate(node_ids)}
    branches = []
    for v in node_ids:
        if v == root:
            continue
        path = [int(v)]
        cur = int(v)
        while True:
            cur = int(parent[cur])
            path.append(cur)
            if is_node[cur]:
                break
        branches.append((node_of[int(v)], node_of[cur], path))
    return node_ids, branches


def _gaussian_smooth_polyline(p: np.ndarray, sigma_pts: float) -> np.ndarray:
    """Gaussian smoothing along a polyline by point index; the first and last points are fixed
    and the window shrinks symmetrically near them (no end bias)."""
    if len(p) < 3 or sigma_pts <= 0:
        return p.copy()
    half = int(np.ceil(3 * sigma_pts))
    k = np.arange(-half, half + 1)
    w = np.exp(-0.5 * (k / sigma_pts) ** 2)
    out = p.copy()
    n = len(p)
    for i in range(1, n - 1):
        h = min(half, i, n - 1 - i)
        kk = np.arange(-h, h + 1)
        ww = w[half - h:half + h + 1]
        out[i] = (ww[:, None] * p[i + kk]).sum(0) / ww.sum()
    return out


def _resample_polyline(p: np.ndarray, spacing: float) -> np.ndarray:
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0:
        return p[[0, -1]]
    n = max(2, int(np.round(s[-1] / spacing)) + 1)
    t = np.linspace(0.0, s[-1], n)
    return np.column_stack([np.interp(t, s, p[:, k]) for k in range(3)])


def _simplify(edges: dict, n_nodes: int, pos_of_path, node_d, spur_factor: float):
    """Prune terminal branches shorter than spur_factor x D(junction); merge degree-2 nodes."""
    next_key = [max(edges, default=-1) + 1]

    def degrees():
        deg = np.zeros(n_nodes, dtype=int)
        for a, b, _ in edges.values():
            deg[a] += 1
            deg[b] += 1
        return deg

    def merge_degree_two():
        while True:
            deg = degrees()
            done = True
            for n in np.nonzero(deg == 2)[0]:
                inc = [k for k, (a, b, _) in edges.items() if a == n or b == n]
                if len(inc) != 2:
                    continue
                a1, b1, p1 = edges.pop(inc[0])
                a2, b2, p2 = edges.pop(inc[1])
                if a1 == n:
                    a1, b1, p1 = b1, a1, p1[::-1]
                if b2 == n:
                    a2, b2, p2 = b2, a2, p2[::-1]
                edges[next_key[0]] = (a1, b2, p1 + p2[1:])
                next_key[0] += 1
                done = False
                break
            if done:
                return

    removed = 0
    while True:
        merge_degree_two()
        deg = degrees()
        spurs = []
        for k, (a, b, path) in edges.items():
            if deg[a] == 1 and deg[b] >= 3:
                junc = b
            elif deg[b] == 1 and deg[a] >= 3:
                junc = a
            else:
                continue
            length = float(np.linalg.norm(np.diff(pos_of_path(path), axis=0), axis=1).sum())
            if length < spur_factor * node_d[junc]:
                spurs.append((length, k))
        if not spurs:
            return removed
        del edges[min(spurs)[1]]
        removed += 1


def _unit_normals(t: np.ndarray):
    """Two unit vectors orthogonal to each (unit) tangent row."""
    ref = np.where(np.abs(t[:, [0]]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    n1 = np.cross(t, ref)
    n1 /= np.linalg.norm(n1, axis=1, keepdims=True)
    n2 = np.cross(t, n1)
    return n1, n2


def _tangents(p: np.ndarray) -> np.ndarray:
    t = np.gradient(p, axis=0)
    nrm = np.linalg.norm(t, axis=1, keepdims=True)
    return t / np.where(nrm > 0, nrm, 1.0)



def _recenter(p, dist: WallDistance, max_step, fixed, n_iter=3, inside=None):
    """Move points within their normal plane towards the maximum of the wall distance D.

    For a tube D = r - |rho| (rho = offset from the axis), so with probes at +-delta along a
    normal n (delta >= |rho|) D(p + delta n) - D(p - delta n) = -2 rho.n: the step
    0.5 sum_i [D(p + delta n_i) - D(p - delta n_i)] n_i removes the offset; delta = D(p) / 2.
    Steps are clamped to ``max_step``; rows with ``fixed`` are not moved.
    """
    p = p.copy()
    if len(p) < 3:
        return p
    for _ in range(n_iter):
        t = _tangents(p)
        n1, n2 = _unit_normals(t)
        d0 = dist(p)
        delta = 0.5 * d0[:, None]
        probes = np.concatenate([p + delta * n1, p - delta * n1, p + delta * n2, p - delta * n2])
        dp = dist(probes).reshape(4, len(p))
        step = 0.5 * ((dp[0] - dp[1])[:, None] * n1 + (dp[2] - dp[3])[:, None] * n2)
        norm = np.linalg.norm(step, axis=1, keepdims=True)
        step *= np.minimum(1.0, max_step / np.maximum(norm, 1e-300))
        step[fixed] = 0.0
        if inside is not None:  # never step out of the lumen (e.g. through an open end)
            step[~inside(p + step)] = 0.0
        p += step
    return p


def _nearest_on_polyline_to_line(c_pts, c0, d):
    """Index of the polyline point closest to the line c0 + t d (|d| = 1)."""
    w = c_pts - c0
    perp = w - np.outer(w @ d, d)
    return int(np.argmin(np.linalg.norm(perp, axis=1)))


def _relocate_junction(node, r_j, inc, dist: WallDistance):
    """Place a junction where the side branches' axes meet the parent vessel's path.

    ``inc`` are the incident polylines oriented away from the junction (first point = node).
    The parent is the pair of incident branches that continue each other best (most opposite
    directions at 1.5 r_j); its voxel path through the junction is reliable, unlike the merge
    point of the voxel tree, which is ill-defined where the wall distance is flat. Each other
    (side) branch's axis is the line fitted to its points at r_j .. r_j + 3 r_side from the
    node; the junction is the parent-path point nearest to that line (mean over side branches).
    Returns (new node, i1, i2, m, cut radius) where the parent path is
    C = [inc[i1] reversed, inc[i2][1:]] and C[m] is the new node; or None if not applicable.
    """
    dirs = []
    for pts in inc:
        dd = np.linalg.norm(pts - node, axis=1)
        far = np.nonzero(dd >= 1.5 * r_j)[0]
        q = pts[far[0]] if len(far) else pts[-1]
        v = q - node
        n = np.linalg.norm(v)
        dirs.append(v / n if n > 0 else np.zeros(3))
    best = None
    for i in range(len(inc)):
        for k in range(i + 1, len(inc)):
            dot = float(dirs[i] @ dirs[k])
            if best is None or dot < best[0]:
                best = (dot, i, k)
    _, i1, i2 = best
    c_pts = np.vstack([inc[i1][::-1], inc[i2][1:]])
    c_node = len(inc[i1]) - 1
    picks = []
    for s_i, pts in enumerate(inc):
        if s_i in (i1, i2):
            continue
        dd = np.linalg.norm(pts - node, axis=1)
        beyond = pts[dd >= r_j]
        if len(beyond) < 3:
            continue
        r_side = float(np.median(dist(beyond[: max(3, len(beyond) // 4)])))
        sel = pts[(dd >= r_j) & (dd <= r_j + 3.0 * r_side)]
        if len(sel) < 3:
            continue
        c0 = sel.mean(axis=0)
        _, _, vt = np.linalg.svd(sel - c0, full_matrices=False)
        m = _nearest_on_polyline_to_line(c_pts, c0, vt[0])
        if np.linalg.norm(c_pts[m] - node) <= 3.0 * r_j:
            picks.append(m)
    m = int(round(np.mean(picks))) if picks else c_node
    moved = float(np.linalg.norm(c_pts[m] - node))
    r_new = float(dist(c_pts[m][None])[0])
    return c_pts[m], i1, i2, m, c_pts, r_new + moved



def _trim_open_end(pts: np.ndarray, vertices, faces, max_escape: int = 9) -> int:
    """Leading points (from an end of a cavity lumen) that are no longer enclosed by the wall:
    more than ``max_escape`` of 26 rays escape (beyond the end plane a point sees out through
    more than a hemisphere). Only the first third of the branch is examined."""
    m = max(1, len(pts) // 3)
    k = 0
    while k < m - 1 and exact_escape_count(pts[k:k + 1], vertices, faces)[0] > max_escape:
        k += 1
    return k


def _trim_tail(d: np.ndarray, pts: np.ndarray, h: float, factor: float = 0.7,
               max_len: float = 3.0) -> int:
    """Number of leading points (from an end) to drop.

    The farthest-voxel targets of the medial tree usually lie in a corner of the end section,
    so a terminal path ends with a hook from the wall to the axis, along which the wall distance
    D rises from ~0 to the end radius and then levels off. The end radius r_ref is D at the
    first point where D grows by less than 15 % over the next two radii (at least three voxels
    ``h``) of length; the points
    before the first one with D >= ``factor`` r_ref are dropped. Nothing is dropped if no such
    plateau is found within ``max_len`` r_ref of the end.
    """
    n = len(pts)
    if n < 4:
        return 0
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    for k in range(n - 2):
        ahead = (s > s[k]) & (s <= s[k] + max(2.0 * d[k], 3.0 * h))
        if not ahead.any():
            ahead = np.arange(n) == k + 1
        if d[ahead].max() <= 1.15 * d[k]:
            r_ref = d[k]
            if s[k] > max_len * r_ref:
                return 0
            return int(np.argmax(d[: k + 1] >= factor * r_ref))
    return 0


def extract_centerline(
    mesh,
    *,
    voxel_size: float | None = None,
    lumen: str = "auto",
    max_voxels: int = 6_000_000,
    spur_factor: float = 1.5,
    smoothing_voxels: float = 2.0,
    spacing: float | None = None,
    progress=None,
    final_spur_factor: float = 3.0,
    wall_fraction: float = 0.25,
    radius_floor: float | None = None,
) -> CenterlineGraph:
    """Centerline graph of a tubular surface mesh in metres (see the module docstring).

    ``voxel_size`` (m) defaults to 1/8 of the estimated smallest lumen diameter within the
    ``max_voxels`` budget; ``lumen`` is "auto", "capped", "inside" or "cavity"; terminal branches
    shorter than ``spur_factor`` x the junction radius are pruned; branches are smoothed with a
    Gaussian of ``smoothing_voxels`` voxels and resampled every ``spacing`` m (default: one
    voxel). Post-processing on the exact wall distance D: end tails that reach into a corner of
    the end section are trimmed, junctions are moved to the local maximum of D (centre of the
    largest inscribed ball), points are re-centred in their normal plane, and for ``capped``
    lumens each end is extended straight to the centre of its opening. Finally
    :func:`~magdrake.models.anatomy.centerline_pruning.prune_centerline` removes spurs shorter
    than ``final_spur_factor`` x their junction radius and points nearer the wall than
    ``wall_fraction`` x their local radius or below ``radius_floor`` (``info["pruning"]``).

    ``progress(stage, seconds, detail)``, if given, is called after each stage: "voxel size",
    "voxelise", "skeletonise", "graph", "prune" and "refine". Bad meshes raise
    :class:`~magdrake.models.anatomy.io.MeshError` (a ValueError) naming the mesh's source file.
    """
    import time

    from scipy import ndimage

    def report(stage, t_start, detail):
        if progress is not None:
            progress(stage, time.perf_counter() - t_start, detail)

    src = mesh_source(mesh)
    mask, grid, mode, info = lumen_voxels(mesh, voxel_size=voxel_size, lumen=lumen,
                                          max_voxels=max_voxels, progress=progress)
    t0 = time.perf_counter()
    h = grid.pitch
    keep, n_comp, _, _ = largest_voxel_component(mask, 3)
    if n_comp > 1:
        info["notes"].append(f"kept the largest of {n_comp} disconnected lumen pieces")
    mask = keep
    edt = ndimage.distance_transform_edt(mask) * h
    coords, parent, in_tree, root = _teasar_tree(mask, edt, h)
    report("skeletonise", t0, f"medial tree of {int(in_tree.sum())} voxels")
    t0 = time.perf_counter()
    node_vox, vbranches = _tree_branches(parent, in_tree, root)
    d_all = edt[tuple(coords.T)]
    node_d = d_all[node_vox]
    report("graph", t0, f"{len(vbranches)} branches between {len(node_vox)} nodes")

    def pos_of_path(path):
        return grid.centers(coords[path])

    t0 = time.perf_counter()
    edges = {k: (a, b, list(path)) for k, (a, b, path) in enumerate(vbranches)}
    removed = _simplify(edges, len(node_vox), pos_of_path, node_d, spur_factor)
    report("prune", t0, f"{removed} spurs removed, {len(edges)} branches left")
    if not edges:
        raise MeshError(f"{src}: no centerline branch found at voxel size {h:g} m; pass a smaller "
                        "voxel size (voxel_size=..., or --voxel-size on the command line)")
    t0 = time.perf_counter()
    used = sorted({a for a, _, _ in edges.values()} | {b for _, b, _ in edges.values()})
    renum = {n: i for i, n in enumerate(used)}
    edge_list = [(renum[a], renum[b], path) for a, b, path in edges.values()]
    n_nodes = len(used)
    deg = np.zeros(n_nodes, dtype=int)
    for a, b, _ in edge_list:
        deg[a] += 1
        deg[b] += 1
    nodes = grid.centers(coords[node_vox[used]])

    v = np.asarray(mesh.vertices, dtype=float)
    f = np.asarray(mesh.faces, dtype=np.int64)
    dist = WallDistance(v, f)

    def in_lumen(pts):
        idx = np.rint((pts - grid.origin) / h).astype(int)
        ok = np.all((idx >= 0) & (idx < np.array(mask.shape)), axis=1)
        out = np.zeros(len(pts), dtype=bool)
        out[ok] = mask[tuple(idx[ok].T)]
        return out

    # junctions: where the side branches' axes meet the parent path (see _relocate_junction)
    poly = [pos_of_path(path) for _, _, path in edge_list]
    ends_of = [(a, b) for a, b, _ in edge_list]
    node_r = dist(nodes)
    cut_r = node_r.copy()
    for j in np.nonzero(deg >= 3)[0]:
        inc_k = [(k, ab[0] == j) for k, ab in enumerate(ends_of) if j in ab]
        if len(inc_k) < 3 or any(ends_of[k][0] == ends_of[k][1] for k, _ in inc_k):
            continue
        inc = [poly[k] if first else poly[k][::-1] for k, first in inc_k]
        new_node, i1, i2, m, c_pts, cut = _relocate_junction(nodes[j], node_r[j], inc, dist)
        out = {i1: c_pts[m::-1], i2: c_pts[m:]}
        for s_i, pts in enumerate(inc):
            if s_i in out:
                continue
            far = np.nonzero(np.linalg.norm(pts - new_node, axis=1) > cut)[0]
            rest = pts[far[0]:] if len(far) else pts[-1:]
            out[s_i] = np.vstack([new_node[None], rest])
        for s_i, (k, first) in enumerate(inc_k):
            poly[k] = out[s_i] if first else out[s_i][::-1]
        nodes[j] = new_node
        node_r[j] = float(dist(new_node[None])[0])
        cut_r[j] = cut

    openings = np.zeros((0, 3))
    if mode == "capped":
        openings = np.array([v[lp].mean(axis=0) for lp in mesh_topology(v, f)[3]]).reshape(-1, 3)
    spacing = h if spacing is None else float(spacing)
    branches, bnodes = [], []
    for (a, b), pts in zip(ends_of, poly):
        d = dist(pts)
        lo, hi = 0, len(pts)
        if deg[a] == 1:
            lo = _trim_tail(d, pts, h)
        if deg[b] == 1:
            hi = len(pts) - _trim_tail(d[::-1], pts[::-1], h)
        lo = min(lo, len(pts) - 1)
        hi = max(hi, lo + 1)
        pts = pts[lo:hi]
        if deg[a] >= 3:
            pts[0] = nodes[a]
        if deg[b] >= 3:
            pts[-1] = nodes[b]
        pts = pts[np.concatenate([[True], np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-12])]
        pts = _gaussian_smooth_polyline(pts, smoothing_voxels)
        pts = _resample_polyline(pts, min(spacing, h))
        fixed = np.zeros(len(pts), dtype=bool)
        for node in (a, b):
            if deg[node] >= 3:  # the junction region has no single axis to centre on
                fixed |= np.linalg.norm(pts - nodes[node], axis=1) < node_r[node]
        pts = _recenter(pts, dist, max_step=h, fixed=fixed, inside=in_lumen)
        pts = _gaussian_smooth_polyline(pts, 1.0)
        for node, is_first in ((a, True), (b, False)):
            if deg[node] != 1 or len(openings) == 0:
                continue
            e = pts[0] if is_first else pts[-1]
            dd = np.linalg.norm(openings - e, axis=1)
            j = int(np.argmin(dd))
            r_end = float(dist(e[None])[0])
            if dd[j] <= 4.0 * max(r_end, h) + 2 * h:
                pts = np.vstack([openings[j], pts]) if is_first else np.vstack([pts, openings[j]])
        pts = _resample_polyline(pts, spacing)
        if mode == "cavity":  # the voxel lumen may overshoot an opening by a voxel or so
            if deg[a] == 1 and len(pts) > 3:
                pts = pts[_trim_open_end(pts, v, f):]
            if deg[b] == 1 and len(pts) > 3:
                k = _trim_open_end(pts[::-1], v, f)
                pts = pts[: len(pts) - k]
        for node, idx in ((a, 0), (b, -1)):
            if deg[node] == 1:
                nodes[node] = pts[idx]
            else:
                pts[idx] = nodes[node]
        branches.append(pts)
        bnodes.append((a, b))
    floor = mesh_radius_floor(v, f, h) if radius_floor is None else float(radius_floor)
    branches, radii, bnodes, nodes, node_radius, pruned = prune_centerline(  # rules: see module
        branches, bnodes, nodes, dist, radius_floor=floor, spur_factor=final_spur_factor,
        wall_fraction=wall_fraction)
    info["removed_spurs"] = removed + len(pruned.spurs)
    info["pruning"] = pruned.as_dict()
    info["notes"].append(pruned.summary())
    report("refine", t0, f"{len(branches)} branches re-centred on the exact wall distance")
    return CenterlineGraph(
        branches=branches,
        radii=radii,
        branch_nodes=bnodes,
        nodes=nodes,
        node_radius=node_radius,
        voxel_size_m=h,
        lumen_mode=mode,
        info=info,
    )


# ----------------------------------------------------------------------------------------------
# paths
# ----------------------------------------------------------------------------------------------
def shortest_path(graph: CenterlineGraph, start_point, goal_point, *, return_radii: bool = False):
    """Shortest polyline along the centerline between the centerline points nearest to
    ``start_point`` and ``goal_point`` (Dijkstra on the branch polylines) -> (K, 3) m
    (and (K,) radii with ``return_radii``)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    n_nodes = len(graph.nodes)
    pts = [graph.nodes]
    rad = [graph.node_radius]
    rows, cols, w = [], [], []
    nid = n_nodes
    for (a, b), br, rr in zip(graph.branch_nodes, graph.branches, graph.radii):
        inner = len(br) - 2
        ids = np.concatenate([[a], nid + np.arange(inner), [b]]).astype(np.int64)
        pts.append(br[1:-1])
        rad.append(rr[1:-1])
        nid += inner
        seg = np.linalg.norm(np.diff(br, axis=0), axis=1)
        rows.append(ids[:-1])
        cols.append(ids[1:])
        w.append(np.maximum(seg, 1e-15))
    allp = np.concatenate(pts)
    allr = np.concatenate(rad)
    m = coo_matrix((np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))),
                   shape=(len(allp), len(allp))).tocsr()
    s = int(np.argmin(np.linalg.norm(allp - np.asarray(start_point, float), axis=1)))
    g = int(np.argmin(np.linalg.norm(allp - np.asarray(goal_point, float), axis=1)))
    dist, pred = dijkstra(m, directed=False, indices=s, return_predecessors=True)
    if not np.isfinite(dist[g]):
        raise ValueError("start and goal points are nearest to disconnected parts of the centerline")
    seq = [g]
    while seq[-1] != s:
        seq.append(int(pred[seq[-1]]))
    seq = seq[::-1]
    return (allp[seq], allr[seq]) if return_radii else allp[seq]


def smooth_and_resample(path, spacing: float, *, tolerance: float | None = None) -> np.ndarray:
    """Smoothing cubic B-spline through a polyline, resampled at equal arc length -> (K, 3).

    ``scipy.interpolate.splprep`` with smoothing factor s = m * tolerance^2 (m points), i.e. the
    spline may deviate from the points by about ``tolerance`` (m) rms; default spacing / 4.
    """
    from scipy.interpolate import splev, splprep

    p = np.asarray(path, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) < 2:
        raise ValueError(f"path must have shape (m, 3) with m >= 2, got {p.shape}")
    spacing = float(spacing)
    if not np.isfinite(spacing) or spacing <= 0:
        raise ValueError(f"spacing must be a positive length in metres, got {spacing!r}")
    keep = np.concatenate([[True], np.linalg.norm(np.diff(p, axis=0), axis=1) > 1e-12])
    p = p[keep]
    if len(p) < 2:
        raise ValueError("path has fewer than two distinct points")
    tol = spacing / 4.0 if tolerance is None else float(tolerance)
    k = min(3, len(p) - 1)
    tck, _ = splprep(p.T, s=len(p) * tol**2, k=k)
    u = np.linspace(0.0, 1.0, max(200, 20 * len(p)))
    dense = np.array(splev(u, tck)).T
    seg = np.linalg.norm(np.diff(dense, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(2, int(np.round(s[-1] / spacing)) + 1)
    uu = np.interp(np.linspace(0.0, s[-1], n), s, u)
    return np.array(splev(uu, tck)).T


# ----------------------------------------------------------------------------------------------
# files
# ----------------------------------------------------------------------------------------------
CSV_COLUMNS = ("x_m", "y_m", "z_m", "radius_m", "branch_id")


def write_centerline_csv(path, graph: CenterlineGraph) -> Path:
    """CSV with columns x_m, y_m, z_m, radius_m, branch_id (points of each branch in order)."""
    out = Path(path)
    pts, rad, bid = graph.points()
    with open(out, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(CSV_COLUMNS)
        for (x, y, z), r, b in zip(pts, rad, bid):
            w.writerow([f"{x:.9g}", f"{y:.9g}", f"{z:.9g}", f"{r:.9g}", int(b)])
    return out


def read_centerline_csv(path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read a centerline CSV -> (points (N, 3), radius (N,) or NaN, branch_id (N,) or 0)."""
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        raise ValueError(f"{path}: no centerline rows")
    keys = rows[0].keys()
    for k in ("x_m", "y_m", "z_m"):
        if k not in keys:
            raise ValueError(f"{path}: missing column {k!r} (have {sorted(keys)})")
    pts = np.array([[float(r["x_m"]), float(r["y_m"]), float(r["z_m"])] for r in rows])
    rad = np.array([float(r["radius_m"]) if "radius_m" in keys else np.nan for r in rows])
    bid = np.array([int(float(r["branch_id"])) if "branch_id" in keys else 0 for r in rows])
    return pts, rad, bid


def centerline_file(path, out_csv, scale: float = 1.0, unit: str | None = None,
                    progress=None, **kwargs) -> CenterlineGraph:
    """Load a surface mesh (see io.load_surface), extract its centerline, write the CSV.

    Extra keyword arguments go to :func:`extract_centerline`; ``progress(stage, seconds,
    detail)`` is also called after "load" (with the face count) and "write". Returns the graph
    (``graph.summary()`` is a printable description).
    """
    import time

    from .io import load_surface

    t0 = time.perf_counter()
    mesh = load_surface(path, scale=scale, unit=unit)
    if progress is not None:
        progress("load", time.perf_counter() - t0, f"{len(mesh.faces)} faces, {len(mesh.vertices)} vertices")
    graph = extract_centerline(mesh, progress=progress, **kwargs)
    t0 = time.perf_counter()
    write_centerline_csv(out_csv, graph)
    if progress is not None:
        progress("write", time.perf_counter() - t0, str(out_csv))
    graph.info["source"] = str(path)
    return graph

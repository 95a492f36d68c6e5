"""Final clean-up of an extracted centerline: spurs, wall clearance, radius floor.

The medial tree of a real (noisy, bumpy, thin-walled) anatomy mesh grows short spurs into
bumps, corners and wall defects; after refinement some of their points lie on or next to the
wall (radii of micrometres). This module removes them, on the exact wall distance D(p), and
says what it removed. Three rules, applied to the branch graph of
:func:`magdrake.models.anatomy.centerline_extraction.extract_centerline`:

1. **Spurs.** A terminal branch (an end node joined to a junction) shorter than
   ``spur_factor`` x the junction's radius D(junction) is deleted, the shortest first; nodes
   left with two branches are merged; repeated until none is left. A terminal branch whose
   points all fall below the radius floor (rule 3) is deleted whatever its length.
2. **Wall clearance.** Every point must keep D(p) >= ``wall_fraction`` x its *local radius*,
   the largest D over the branch points within 1.5 branch radii (median D of the branch) of
   arc length, and at least the branch radius (a lumen narrowing to less than a quarter of
   its radius is therefore cut there, and reported). A point that does not is first moved
   within its normal plane to the best of a few probes (rings of D(p)/2 .. r_local/2), up
   to five times; if it still does not comply, it is removed (at a free end the branch is
   shortened back to the first point that complies).
3. **Radius floor.** No point with D(p) below ``radius_floor`` stays: by default
   max(voxel size / 2, a quarter of the median shortest edge of the mesh triangles), the
   smallest lumen the voxelisation and the surface resolution can represent.

The returned :class:`PruneReport` lists each spur (length, junction radius, smallest radius)
and per branch the points moved and removed, and the floor used.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["PruneReport", "mesh_radius_floor", "prune_centerline"]


@dataclass
class PruneReport:
    """What :func:`prune_centerline` changed (lengths and radii in metres)."""

    radius_floor_m: float
    spur_factor: float
    wall_fraction: float
    spurs: list[dict] = field(default_factory=list)  # {length_m, junction_radius_m, min_radius_m, reason}
    points_moved: int = 0
    points_removed: int = 0
    min_clearance_ratio: float = float("nan")  # min over points of D / (wall_fraction r_local)

    def as_dict(self) -> dict:
        return {
            "radius_floor_m": self.radius_floor_m,
            "spur_factor": self.spur_factor,
            "wall_fraction": self.wall_fraction,
            "spurs_removed": len(self.spurs),
            "spurs": self.spurs,
            "points_moved": self.points_moved,
            "points_removed": self.points_removed,
            "min_clearance_ratio": self.min_clearance_ratio,
        }

    def summary(self) -> str:
        lens = ", ".join(f"{s['length_m'] * 1e3:.3g} mm" for s in self.spurs[:8])
        more = "" if len(self.spurs) <= 8 else f", ... ({len(self.spurs) - 8} more)"
        return (f"pruned {len(self.spurs)} spurs ({lens}{more}) shorter than {self.spur_factor:g} x "
                f"their junction radius or below the radius floor {self.radius_floor_m * 1e3:.3g} mm; "
                f"{self.points_moved} points moved off the wall and {self.points_removed} removed "
                f"(rule: D >= {self.wall_fraction:g} x local radius)")


def mesh_radius_floor(vertices, faces, voxel_size: float) -> float:
    """Default radius floor: max(voxel size / 2, median shortest triangle edge / 4) in metres."""
    v = np.asarray(vertices, dtype=float)
    f = np.asarray(faces, dtype=np.int64)
    if len(f) == 0:
        return 0.5 * float(voxel_size)
    tri = v[f]
    e = np.stack([np.linalg.norm(tri[:, (k + 1) % 3] - tri[:, k], axis=1) for k in range(3)], 1)
    return float(max(0.5 * float(voxel_size), 0.25 * float(np.median(e.min(axis=1)))))


def _arc(p: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])


def local_radius(pts: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Largest wall distance (the radius of the largest inscribed ball) within +-1.5 branch
    radii (median D of the branch) of arc length around each point, and at least the branch
    radius (a stretch of branch that runs along the wall does not lower its own
    local radius)."""
    if len(pts) == 0:
        return d.copy()
    s = _arc(pts)
    w = 1.5 * float(np.median(d))
    lo = np.searchsorted(s, s - w, side="left")
    hi = np.searchsorted(s, s + w, side="right")
    return np.maximum(np.array([np.max(d[a:b]) for a, b in zip(lo, hi)]), w / 1.5)


def _normals(t: np.ndarray):
    ref = np.where(np.abs(t[:, [0]]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    n1 = np.cross(t, ref)
    n1 /= np.linalg.norm(n1, axis=1, keepdims=True)
    return n1, np.cross(t, n1)


def _push_off_wall(pts, idx, r_loc, dist, n_iter=5, n_dirs=12):
    """Move points ``idx`` within their normal planes towards larger D (best of ring probes)."""
    p = pts.copy()
    if len(idx) == 0 or len(p) < 2:
        return p
    t = np.gradient(p, axis=0)
    t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-300)
    n1, n2 = _normals(t[idx])
    ang = np.linspace(0, 2 * np.pi, n_dirs, endpoint=False)
    for _ in range(n_iter):
        q = p[idx]
        d0 = dist(q)
        cands = [q]
        for scale in (0.5, 1.0):
            rad = np.maximum(scale * 0.5 * r_loc[idx], 0.5 * d0)[:, None]
            for a in ang:
                cands.append(q + rad * (np.cos(a) * n1 + np.sin(a) * n2))
        cands = np.stack(cands)  # (1 + 2 n_dirs, k, 3): one distance query for all probes
        ds = np.concatenate([d0, dist(cands[1:].reshape(-1, 3))]).reshape(len(cands), len(idx))
        best = np.argmax(ds, axis=0)
        p[idx] = cands[best, np.arange(len(idx))]
    return p


def prune_centerline(branches, branch_nodes, nodes, dist, *, radius_floor: float,
                     spur_factor: float = 3.0, wall_fraction: float = 0.25):
    """Apply the three rules of the module docstring.

    ``branches``: list of (n_i, 3) polylines (m) from node ``branch_nodes[i, 0]`` to
    ``branch_nodes[i, 1]``; ``nodes`` (n, 3) m; ``dist(points) -> D`` the exact wall distance.
    Returns (branches, radii, branch_nodes, nodes, node_radius, report); nodes are renumbered
    to those still used. Raises ValueError if nothing is left.
    """
    if not (spur_factor >= 0 and 0 <= wall_fraction < 1 and radius_floor >= 0):
        raise ValueError(f"spur_factor must be >= 0 (got {spur_factor}), wall_fraction in [0, 1) "
                         f"(got {wall_fraction}), radius_floor >= 0 (got {radius_floor})")
    report = PruneReport(radius_floor_m=float(radius_floor), spur_factor=float(spur_factor),
                         wall_fraction=float(wall_fraction))
    nodes = np.array(nodes, dtype=float).reshape(-1, 3)
    edges = {k: (int(a), int(b), np.asarray(p, float)) for k, ((a, b), p)
             in enumerate(zip(np.asarray(branch_nodes).reshape(-1, 2), branches))}
    node_d = dist(nodes) if len(nodes) else np.zeros(0)
    next_key = max(edges, default=-1) + 1

    def degrees():
        deg = np.zeros(len(nodes), dtype=int)
        for a, b, _ in edges.values():
            deg[a] += 1
            deg[b] += 1
        return deg

    def merge_degree_two():
        nonlocal next_key
        changed = True
        while changed:
            changed = False
            deg = degrees()
            for n in np.nonzero(deg == 2)[0]:
                inc = [k for k, (a, b, _) in edges.items() if n in (a, b)]
                if len(inc) != 2 or inc[0] == inc[1]:
                    continue
                a1, b1, p1 = edges.pop(inc[0])
                a2, b2, p2 = edges.pop(inc[1])
                if a1 == n:
                    a1, b1, p1 = b1, a1, p1[::-1]
                if b2 == n:
                    a2, b2, p2 = b2, a2, p2[::-1]
                edges[next_key] = (a1, b2, np.vstack([p1, p2[1:]]))
                next_key += 1
                changed = True
                break

    # rule 1 (and 3 for whole branches): spurs
    dcache: dict = {}  # edge key -> D along it (edges are immutable; merges make new keys)
    while True:
        merge_degree_two()
        deg = degrees()
        spurs = []
        for k, (a, b, p) in edges.items():
            if deg[a] == 1 and deg[b] >= 3:
                junc = b
            elif deg[b] == 1 and deg[a] >= 3:
                junc = a
            else:
                continue
            length = float(_arc(p)[-1])
            d = dcache.get(k)
            if d is None:
                d = dcache[k] = dist(p)
            inner = d[1:-1] if len(d) > 2 else d
            if length < spur_factor * node_d[junc]:
                spurs.append((length, k, "shorter than spur_factor x junction radius", d, junc))
            elif np.all(inner < radius_floor):
                spurs.append((length, k, "below the radius floor", d, junc))
        if not spurs:
            break
        length, k, reason, d, junc = min(spurs, key=lambda s: s[0])
        report.spurs.append({"length_m": length, "junction_radius_m": float(node_d[junc]),
                             "min_radius_m": float(d.min()), "reason": reason,
                             "end": [float(x) for x in (edges[k][2][-1] if edges[k][1] != junc
                                                        else edges[k][2][0])]})
        del edges[k]

    if not edges:
        raise ValueError("no centerline branch is left after pruning spurs")
    deg = degrees()

    # rules 2 and 3 per point
    ratio_min = np.inf
    for k in list(edges):
        a, b, p = edges[k]
        d = dist(p)
        r_loc = local_radius(p, d)
        need = np.maximum(wall_fraction * r_loc, radius_floor)
        bad = np.nonzero(d < need)[0]
        # nodes are shared between branches: junctions stay where they are
        movable = np.array([i for i in bad if not ((i == 0 and deg[a] >= 3)
                                                  or (i == len(p) - 1 and deg[b] >= 3))], int)
        if len(movable):
            p = _push_off_wall(p, movable, r_loc, dist)
            d_new = dist(p)
            report.points_moved += int(np.sum(d_new[movable] > d[movable]))
            d = d_new
        ok = d >= need
        keep = ok.copy()
        if deg[a] >= 3:
            keep[0] = True
        if deg[b] >= 3:
            keep[-1] = True
        # free ends: shorten back to the first complying point
        if deg[a] == 1 and keep.any():
            keep[: int(np.argmax(keep))] = False
        if deg[b] == 1 and keep.any():
            last = len(keep) - 1 - int(np.argmax(keep[::-1]))
            keep[last + 1:] = False
        if keep.sum() < 2:
            keep[:] = False
            keep[[0, -1]] = True  # cannot shorten a branch to nothing; left and reported below
        report.points_removed += int((~keep).sum())
        p = p[keep]
        if deg[a] == 1:
            nodes[a] = p[0]
        if deg[b] == 1:
            nodes[b] = p[-1]
        edges[k] = (a, b, p)
        dd = dist(p)
        rl = local_radius(p, dd)
        interior = np.ones(len(p), bool)
        if deg[a] >= 3:
            interior[0] = False
        if deg[b] >= 3:
            interior[-1] = False
        if interior.any() and wall_fraction > 0:
            ratio_min = min(ratio_min, float(np.min(dd[interior] / (wall_fraction * rl[interior]))))
    report.min_clearance_ratio = float(ratio_min)

    used = sorted({a for a, _, _ in edges.values()} | {b for _, b, _ in edges.values()})
    renum = {n: i for i, n in enumerate(used)}
    out_b, out_r, out_n = [], [], []
    for a, b, p in edges.values():
        out_b.append(p)
        out_r.append(dist(p))
        out_n.append((renum[a], renum[b]))
    new_nodes = nodes[used]
    return (out_b, out_r, np.array(out_n, dtype=int).reshape(-1, 2), new_nodes, dist(new_nodes),
            report)

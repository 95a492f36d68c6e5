"""Signed distance fields of tube networks (pure numpy).

A lumen is described as a union of *canal surfaces*: a centerline polyline
``c_0 .. c_{N-1}`` with a radius ``r_i`` per point is the union of the
"round cones" (convex hulls of the sphere pairs ``(c_i, r_i)``,
``(c_{i+1}, r_{i+1})``).  The exact signed distance to one round cone is the
closed form of I. Quilez ("distance functions", iquilezles.org, *round cone*);
the union of the cones of one branch is the exact canal surface of linearly
interpolated radius, so the distance from a centerline point to the lumen wall
equals its radius wherever the branch does not overlap another one.

Branches are merged with the polynomial smooth minimum (Quilez, "smooth
minimum")::

    smin(a, b, k) = min(a, b) - h**2 * k / 4,   h = max(k - |a - b|, 0) / k

which fillets the creases at junctions (radius of curvature about 0.7 k for a
right-angled crease) and is 1-Lipschitz, like every field here, so the
coarse-to-fine evaluation in :func:`evaluate_on_grid` is exact where it matters.
Negative values are inside the lumen; all lengths in metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "TubeBranch",
    "Opening",
    "TubeNetwork",
    "round_cone_sdf",
    "smooth_min",
    "evaluate_on_grid",
    "Grid",
]


def round_cone_sdf(p: np.ndarray, a: np.ndarray, b: np.ndarray, ra: float, rb: float) -> np.ndarray:
    """Exact signed distance from points ``p`` (N,3) to the hull of spheres (a, ra), (b, rb).

    Closed form of I. Quilez ("round cone", arbitrary end points).  Requires
    ``|ra - rb| < |b - a|`` (neither sphere contains the other); otherwise the
    distance to the larger sphere is returned, which is then exact.
    """
    p = np.asarray(p, dtype=float)
    ba = b - a
    l2 = float(ba @ ba)
    rr = ra - rb
    a2 = l2 - rr * rr
    if a2 <= 1e-18 * max(l2, 1e-30):
        c, r = (a, ra) if ra >= rb else (b, rb)
        return np.linalg.norm(p - c, axis=1) - r
    il2 = 1.0 / l2
    pa = p - a
    y = pa @ ba
    z = y - l2
    w = pa * l2 - y[:, None] * ba
    x2 = np.einsum("ij,ij->i", w, w)
    y2 = y * y * l2
    z2 = z * z * l2
    k = np.sign(rr) * rr * rr * x2
    d_mid = (np.sqrt(x2 * a2 * il2) + y * rr) * il2 - ra
    d_b = np.sqrt(x2 + z2) * il2 - rb
    d_a = np.sqrt(x2 + y2) * il2 - ra
    out = np.where(np.sign(y) * a2 * y2 < k, d_a, d_mid)
    out = np.where(np.sign(z) * a2 * z2 > k, d_b, out)
    return out


def smooth_min(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    """Polynomial smooth minimum ``min(a,b) - h^2 k/4``, ``h = max(k-|a-b|,0)/k`` (Quilez)."""
    if k <= 0.0:
        return np.minimum(a, b)
    with np.errstate(invalid="ignore"):
        h = np.clip((k - np.abs(a - b)) / k, 0.0, None)
    h = np.nan_to_num(h, nan=0.0)
    return np.minimum(a, b) - h * h * (0.25 * k)


@dataclass(frozen=True)
class Opening:
    """A planar opening of the lumen: centre, outward unit normal, radius (m)."""

    name: str
    center: np.ndarray
    normal: np.ndarray
    radius: float


@dataclass
class TubeBranch:
    """One centerline branch: points (N,3) m, radii (N,) m, parent branch index.

    ``parent_index`` is the index of the parent's point where this branch
    starts (its first point equals that parent point).  ``blend`` is the
    smooth-union radius ``k`` (m) used to merge this branch into the lumen.
    ``extension`` is an optional straight continuation (points, radii) beyond an
    opening, which is part of the field but cut away by the opening plane.
    """

    name: str
    points: np.ndarray
    radii: np.ndarray
    parent: int = -1
    parent_index: int = 0
    generation: int = 0
    blend: float = 0.0
    extension_start: np.ndarray | None = None
    extension_end: np.ndarray | None = None

    def field_polyline(self) -> tuple[np.ndarray, np.ndarray]:
        """Centerline used for the field: the branch plus its extensions."""
        pts, rad = [self.points], [self.radii]
        if self.extension_start is not None:
            e = self.extension_start
            pts.insert(0, e[::-1, :3])
            rad.insert(0, e[::-1, 3])
        if self.extension_end is not None:
            e = self.extension_end
            pts.append(e[:, :3])
            rad.append(e[:, 3])
        return np.vstack(pts), np.concatenate(rad)


@dataclass
class TubeNetwork:
    """A lumen: branches (merged in order with smooth min) and planar openings."""

    branches: list[TubeBranch]
    openings: list[Opening] = field(default_factory=list)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lo = np.full(3, np.inf)
        hi = np.full(3, -np.inf)
        for b in self.branches:
            p, r = b.field_polyline()
            lo = np.minimum(lo, (p - r[:, None]).min(axis=0))
            hi = np.maximum(hi, (p + r[:, None]).max(axis=0))
        return lo, hi


@dataclass(frozen=True)
class Grid:
    """Regular grid: ``origin`` (3,) m, ``spacing`` h (m), ``shape`` (nx, ny, nz)."""

    origin: np.ndarray
    spacing: float
    shape: tuple[int, int, int]

    def points(self, idx: np.ndarray) -> np.ndarray:
        return self.origin + idx * self.spacing


def _cut_cylinder_sdf(p: np.ndarray, o: Opening, length: float, radius: float) -> np.ndarray:
    """Signed distance to the capped cylinder from the opening plane outwards."""
    q = p - o.center
    ax = q @ o.normal
    perp = np.linalg.norm(q - ax[:, None] * o.normal, axis=1)
    dx = perp - radius
    dz = np.abs(ax - 0.5 * length) - 0.5 * length
    outside = np.sqrt(np.maximum(dx, 0.0) ** 2 + np.maximum(dz, 0.0) ** 2)
    return np.minimum(np.maximum(dx, dz), 0.0) + outside


def _segment_boxes(p: np.ndarray, r: np.ndarray, margin: float) -> tuple[np.ndarray, np.ndarray]:
    a, b = p[:-1], p[1:]
    rm = np.maximum(r[:-1], r[1:])[:, None] + margin
    return np.minimum(a, b) - rm, np.maximum(a, b) + rm


class _BlockEvaluator:
    """Evaluate the network field on the points of a grid selected by a mask."""

    def __init__(self, net: TubeNetwork, grid: Grid, margin: float, cut_margin: float):
        self.net = net
        self.grid = grid
        self.margin = margin
        self.cut_margin = cut_margin

    def _index_box(self, lo: np.ndarray, hi: np.ndarray) -> tuple[slice, slice, slice] | None:
        g = self.grid
        i0 = np.floor((lo - g.origin) / g.spacing).astype(int)
        i1 = np.ceil((hi - g.origin) / g.spacing).astype(int) + 1
        i0 = np.maximum(i0, 0)
        i1 = np.minimum(i1, np.array(g.shape))
        if np.any(i1 <= i0):
            return None
        return tuple(slice(int(s), int(e)) for s, e in zip(i0, i1))

    def evaluate(self, sel: np.ndarray) -> np.ndarray:
        """Field at the grid points where ``sel`` (bool, grid shape) is True, else +inf."""
        g = self.grid
        lin = np.full(g.shape, -1, dtype=np.int64)
        nsel = int(sel.sum())
        lin[sel] = np.arange(nsel)
        flat = np.flatnonzero(sel)
        total = np.full(nsel, np.inf)
        for br in self.net.branches:
            p, r = br.field_polyline()
            f = np.full(nsel, np.inf)
            lo, hi = _segment_boxes(p, r, self.margin)
            for s in range(len(p) - 1):
                box = self._index_box(lo[s], hi[s])
                if box is None:
                    continue
                ids = lin[box]
                ids = ids[ids >= 0]
                if ids.size == 0:
                    continue
                idx3 = np.stack(np.unravel_index(flat[ids], g.shape), axis=1)
                pts = g.points(idx3)
                d = round_cone_sdf(pts, p[s], p[s + 1], float(r[s]), float(r[s + 1]))
                f[ids] = np.minimum(f[ids], d)
            total = smooth_min(total, f, br.blend) if np.isfinite(total).any() else f
        for o in self.net.openings:
            length = o.radius * 3.0 + self.cut_margin
            rad = o.radius * 1.5 + self.cut_margin
            c0 = o.center
            c1 = o.center + o.normal * length
            box = self._index_box(np.minimum(c0, c1) - rad, np.maximum(c0, c1) + rad)
            if box is None:
                continue
            ids = lin[box]
            ids = ids[ids >= 0]
            if ids.size == 0:
                continue
            idx3 = np.stack(np.unravel_index(flat[ids], g.shape), axis=1)
            pts = g.points(idx3)
            total[ids] = np.maximum(total[ids], -_cut_cylinder_sdf(pts, o, length, rad))
        return total


def evaluate_on_grid(net: TubeNetwork, grid: Grid, band: float, coarse_factor: int = 4) -> np.ndarray:
    """Closed-lumen field on every grid point (float32), exact where ``|F| <= band``.

    Coarse-to-fine: the field is first evaluated on every ``coarse_factor``-th
    point; since it is 1-Lipschitz, a fine point whose nearest coarse point q
    has ``|F(q)| > band + c h sqrt(3)/2`` has ``|F| > band`` and the sign of
    ``F(q)``, so it takes ``F(q)``.  Only the remaining fine points (a shell
    around the wall) are evaluated exactly.
    """
    c = int(coarse_factor)
    h = grid.spacing
    nfine = np.array(grid.shape)
    ncoarse = tuple(int(v) for v in (nfine - 1 + c - 1) // c + 1)
    cgrid = Grid(grid.origin, h * c, ncoarse)
    reach = band + c * h * np.sqrt(3.0)
    # a branch's field is only evaluated inside its segments' boxes; outside it
    # must exceed the current union by the blend radius k so smin is unaffected
    kmax = max([b.blend for b in net.branches] + [0.0])
    cev = _BlockEvaluator(net, cgrid, margin=reach + c * h + kmax, cut_margin=reach + c * h)
    fc = cev.evaluate(np.ones(ncoarse, dtype=bool)).reshape(ncoarse)
    fc = np.where(np.isfinite(fc), fc, 10.0 * reach)
    # nearest coarse point of every fine point, per axis
    near = [np.minimum(np.rint(np.arange(n) / c).astype(int), m - 1) for n, m in zip(nfine, ncoarse)]
    fine_from_coarse = fc[np.ix_(*near)]
    sel = np.abs(fine_from_coarse) <= band + 0.5 * c * h * np.sqrt(3.0)
    fev = _BlockEvaluator(net, grid, margin=band + 2 * h + kmax, cut_margin=reach + c * h)
    vals = fev.evaluate(sel)
    out = fine_from_coarse.astype(np.float64)
    out[sel] = np.where(np.isfinite(vals), vals, out[sel])
    return out.astype(np.float32)


def evaluate_points(net: TubeNetwork, pts: np.ndarray, cut_margin: float = 1e-3) -> np.ndarray:
    """Closed-lumen field at arbitrary points (N,3) (brute force over segments)."""
    pts = np.atleast_2d(np.asarray(pts, dtype=float))
    total = None
    for br in net.branches:
        p, r = br.field_polyline()
        f = np.full(len(pts), np.inf)
        for s in range(len(p) - 1):
            f = np.minimum(f, round_cone_sdf(pts, p[s], p[s + 1], float(r[s]), float(r[s + 1])))
        total = f if total is None else smooth_min(total, f, br.blend)
    for o in net.openings:
        length = o.radius * 3.0 + cut_margin
        rad = o.radius * 1.5 + cut_margin
        total = np.maximum(total, -_cut_cylinder_sdf(pts, o, length, rad))
    return total


def field_gradient(net: TubeNetwork, pts: np.ndarray, eps: float = 1e-5, openings: bool = False) -> np.ndarray:
    """Central-difference gradient of the (open) lumen field at points (N,3)."""
    sub = TubeNetwork(net.branches, net.openings if openings else [])
    g = np.zeros((len(pts), 3))
    for k in range(3):
        e = np.zeros(3)
        e[k] = eps
        g[:, k] = (evaluate_points(sub, pts + e) - evaluate_points(sub, pts - e)) / (2 * eps)
    return g

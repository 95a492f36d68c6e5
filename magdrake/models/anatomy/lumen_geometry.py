"""The lumen of an anatomy as a smooth union of tubes: signed distance, wall normal and convex wall pieces.

Pure numpy.  The lumen contact force (:class:`magdrake.systems.lumen_contact.LumenContactForce`) and the
anatomy contact methods ``wall_boxes`` and ``lumen_force`` (:mod:`magdrake.plant.anatomy_contact`) query it.

Geometry (:class:`LumenGeometry`)
---------------------------------
The lumen is a union of branch *tubes*: branch b is a centerline polyline c_0..c_{n-1} with a
radius r_i per point (linear in between).  For a point p and a segment [c_i, c_{i+1}] let t in
[0, 1] be the parameter of the closest segment point c(t) and r(t) the interpolated radius; the
segment's distance is |p - c(t)| - r(t) and the branch's signed distance phi_b the minimum over
its segments (exact for a constant radius, a swept sphere; with a taper r' it differs from the
true distance by O(r'^2 r / 2), 5e-3 mm for the aortic arch's 0.03 taper).  Branches are merged
in order with the polynomial smooth minimum of the procedural generator (radius k = the
anatomy's ``blend``; Quilez, "smooth minimum"), so the fillets at junctions are reproduced: the
procedural aortic arch's lumen mesh vertices lie within -0.10..+0.03 mm of phi = 0.  phi < 0
inside the lumen; the outward wall normal n is the blend-weighted radial direction
(p - c(t)) / |p - c(t)| of the minimising segments.

Openings: beyond the plane of an opening (centre c_o, outward normal n_o, radius r_o) a point
within ``opening_reach`` r_o (default 3) of the opening axis is outside the anatomy and free
(phi = -inf); open branches are extended straight by 1.5 r_o past their opening, as the generator
does, so that the wall is a cylinder right up to the plane.

Queries use a cell table (cubes of ``cell_size``, default 2 mm, listing the segments that can be
nearest anywhere in the cube; phi is 1-Lipschitz so this is exact), so a query costs O(K) per
point; ``query(points, exact=True)`` evaluates every segment.
"""
from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field

import numpy as np

from . import wall_tiles
from .wall_tiles import WallPieces, resample_polyline, unit_rows, compute_wall_pieces, tube_frames

__all__ = [
    "LumenGeometry",
    "tube_frames",
    "LumenQuery",
    "WallPieces",
    "smooth_min_weights",
]


def smooth_min_weights(a: np.ndarray, b: np.ndarray, k: float):
    """Polynomial smooth minimum and its partial derivatives (weights) (Quilez, "smooth minimum").

    smin(a, b) = min(a, b) - h^2 k / 4, h = max(k - |a - b|, 0) / k; d smin/da = 1 - h/2 and
    d smin/db = h/2 when a < b (and symmetrically), so the weights are >= 0 and sum to 1 (smin is
    1-Lipschitz like its arguments).  k = 0 is the plain minimum.  Returns (value, w_a, w_b).
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    lo = np.minimum(a, b)
    a_first = a <= b
    if k <= 0.0:
        return lo, a_first.astype(float), (~a_first).astype(float)
    with np.errstate(invalid="ignore"):
        h = np.clip((k - np.abs(a - b)) / k, 0.0, None)
    h = np.nan_to_num(h, nan=0.0)
    wa = np.where(a_first, 1.0 - 0.5 * h, 0.5 * h)
    return lo - h * h * (0.25 * k), wa, 1.0 - wa


@dataclass
class LumenQuery:
    """Result of :meth:`LumenGeometry.query` for Q points.

    phi (Q,): signed distance to the wall, m (< 0 inside; -inf beyond an opening, i.e. outside
    the anatomy; ``-band_inside`` for points deeper than that in the lumen, +inf farther than
    ``band_outside`` outside the wall when not ``exact``); normal (Q,3): outward unit wall normal
    (zero where phi is not finite or the point is deep inside); radius (Q,): radius of the nearest
    tube; branch (Q,): its index (-1 where undefined).
    """

    phi: np.ndarray
    normal: np.ndarray
    radius: np.ndarray
    branch: np.ndarray


@dataclass
class LumenGeometry:
    """Lumen as a smooth union of tubes (branch polylines with radii) with planar openings.

    ``branches``: list of (points (n,3) m, radii (n,) m), world frame; ``blends``: per branch the
    smooth-union radius k (m) with which it is merged into the union of the previous branches (the
    procedural anatomies' fillets, Quilez polynomial smooth min; 0 = plain union; the first entry
    is ignored); ``openings``: list of (centre (3,), outward unit normal (3,), radius m).

    Queries use a cell table: the bounding box is cut into cubes of ``cell_size``; for each cube
    within [-band_inside, band_outside] of the wall the table lists the segments that can be
    nearest anywhere in the cube (phi is 1-Lipschitz, so a segment whose distance at the cube
    centre exceeds the branch minimum by more than the cube diameter cannot be), which makes a
    query O(K) per point.  Build from an anatomy with :meth:`from_anatomy`.
    """

    branches: list
    blends: list | None = None
    openings: list = field(default_factory=list)
    names: list = field(default_factory=list)
    cell_size: float = 0.002
    band_inside: float = 0.005
    band_outside: float = 0.010
    opening_reach: float = 3.0

    def __post_init__(self):
        if not self.branches:
            raise ValueError("branches must hold at least one (points, radii) pair")
        nb = len(self.branches)
        self.blends = [0.0] * nb if self.blends is None else [float(k) for k in self.blends]
        if len(self.blends) != nb or any(k < 0 for k in self.blends):
            raise ValueError(f"blends must be {nb} values >= 0, got {self.blends!r}")
        self.blends[0] = 0.0
        for name, v in (("cell_size", self.cell_size), ("band_inside", self.band_inside),
                        ("band_outside", self.band_outside)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be positive and finite, got {v!r}")
        seg_a, seg_b, ra, rb, bid = [], [], [], [], []
        self.branches = [(np.asarray(p, dtype=float), np.asarray(r, dtype=float)) for p, r in self.branches]
        for b, (p, r) in enumerate(self.branches):
            if p.ndim != 2 or p.shape[1] != 3 or len(p) < 2 or r.shape != (len(p),):
                raise ValueError(
                    f"branch {b}: points must be (n>=2, 3) and radii (n,), got {p.shape} and {r.shape}")
            if np.any(r <= 0) or not np.all(np.isfinite(p)):
                raise ValueError(f"branch {b}: radii must be > 0 and points finite")
            seg_a.append(p[:-1]); seg_b.append(p[1:]); ra.append(r[:-1]); rb.append(r[1:])
            bid.append(np.full(len(p) - 1, b))
        self._a = np.vstack(seg_a)
        self._ab = np.vstack(seg_b) - self._a
        self._ab2 = np.maximum(np.einsum("ij,ij->i", self._ab, self._ab), 1e-30)
        self._ra = np.concatenate(ra)
        self._dr = np.concatenate(rb) - self._ra
        self._bid = np.concatenate(bid)
        self._seg = np.column_stack([self._a, self._ab, 1.0 / self._ab2, self._ra, self._dr])
        if self.openings:
            self._oc = np.array([np.asarray(o[0], float) for o in self.openings])
            self._on = unit_rows(np.array([np.asarray(o[1], float) for o in self.openings]))
            self._or = np.array([float(o[2]) for o in self.openings])
        else:
            self._oc = np.zeros((0, 3)); self._on = np.zeros((0, 3)); self._or = np.zeros(0)
        lo = np.min([np.min(p - r[:, None], axis=0) for p, r in self.branches], axis=0)
        hi = np.max([np.max(p + r[:, None], axis=0) for p, r in self.branches], axis=0)
        self.bounds = (lo, hi)
        self._row_of = None          # cell table, built on the first table query

    def build_cell_table(self) -> "LumenGeometry":
        """Build the cell table now (else on the first non-exact query); returns self."""
        if self._row_of is None:
            self._build_cells()
        return self

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_anatomy(cls, anatomy, X_WA=None, *, spacing: float = 0.002, **kw) -> "LumenGeometry":
        """Lumen of an :class:`~magdrake.models.anatomy.data_model.Anatomy` posed at ``X_WA``.

        Branch polylines are resampled to ``spacing`` (the chord sagitta s^2/(8 R) is 0.014 mm
        for 2 mm on the arch's 35 mm radius); open branch ends are extended straight by 1.5 r past
        their opening (as the generator does), so the wall is a cylinder up to the opening plane.
        Child branches are merged with the anatomy's ``blend`` parameter (0 if absent).
        ``X_WA``: RigidTransform or 4x4 matrix (default identity).  ``kw`` go to the constructor.
        """
        if X_WA is None:
            Tm = np.eye(4)
        elif hasattr(X_WA, "GetAsMatrix4"):
            Tm = X_WA.GetAsMatrix4()
        else:
            Tm = np.asarray(X_WA, dtype=float)
            if Tm.shape != (4, 4):
                raise ValueError(f"X_WA must be a RigidTransform or a 4x4 matrix, got shape {Tm.shape}")
        R, o = Tm[:3, :3], Tm[:3, 3]
        if not getattr(anatomy, "branches", None):
            raise ValueError("anatomy has no centerline branches; the lumen geometry needs them")
        openings = []
        for op in (anatomy.info or {}).get("openings", []):
            openings.append((np.asarray(op["center"], float), np.asarray(op["outward_normal"], float),
                             float(op["radius"]), int(op.get("branch_id", -1))))
        blend = float((anatomy.params or {}).get("blend", 0.0) or 0.0)
        branches, names, blends = [], [], []
        for b in anatomy.branches:
            p = np.asarray(b.points, float)
            r = np.asarray(b.radii, float)
            for c, n, ro, bi in openings:
                if bi != b.id:
                    continue
                n = n / np.linalg.norm(n)
                for end in (0, -1):
                    if np.linalg.norm(p[end] - c) < 0.25 * ro:
                        ext = (p[end] + 1.5 * ro * n)[None, :]
                        if end == 0:
                            p, r = np.vstack([ext, p]), np.concatenate([[r[0]], r])
                        else:
                            p, r = np.vstack([p, ext]), np.concatenate([r, [r[-1]]])
            p, r = resample_polyline(p, r, spacing)
            branches.append((p @ R.T + o, r))
            names.append(b.name)
            blends.append(0.0 if b.parent < 0 else blend)
        ops = [(c @ R.T + o, n @ R.T, ro) for c, n, ro, _ in openings]
        return cls(branches, blends, ops, names, **kw)

    def _segment_phi(self, P: np.ndarray, seg: np.ndarray):
        """phi and p - c(t) for points P (Q,3) against segments ``seg`` (Q,K) or (K,)."""
        G = self._seg[seg]                                   # (..., 9): a, ab, 1/|ab|^2, ra, dr
        if seg.ndim == 1:
            G = G[None]
        ap = P[:, None, :] - G[..., 0:3]
        ab = G[..., 3:6]
        t = np.clip((ap * ab).sum(axis=2) * G[..., 6], 0.0, 1.0)
        d = ap - t[..., None] * ab
        dist = np.sqrt((d * d).sum(axis=2))
        return dist - (G[..., 7] + t * G[..., 8]), d, dist

    def _union(self, phi: np.ndarray, d: np.ndarray, dist: np.ndarray, bids: np.ndarray):
        """Fold per-candidate values (Q,K) into the smooth union: phi, normal, radius, branch.

        Per branch the nearest candidate gives phi_b, n_b and r_b; the branches are merged in
        order with the smooth minimum (value and normal weights of :func:`smooth_min_weights`).
        """
        Q = phi.shape[0]
        B = len(self.branches)
        pb = np.where(bids[:, :, None] == np.arange(B)[None, None, :], phi[:, :, None], np.inf)   # (Q,K,B)
        j = pb.argmin(axis=1)                                                                     # (Q,B)
        qi = np.arange(Q)[:, None]
        phib = pb[qi, j, np.arange(B)[None, :]]
        db = d[qi, j]                                                                             # (Q,B,3)
        distb = dist[qi, j]
        nb = db / np.maximum(distb, 1e-15)[..., None]
        rb = distb - phib
        present = np.isfinite(phib)
        tot = phib[:, 0].copy()
        n = nb[:, 0].copy()
        r = rb[:, 0].copy()
        br = np.where(present[:, 0], 0, -1)
        for b in range(1, B):
            if not present[:, b].any():
                continue
            fb = present[:, b]
            both = fb & np.isfinite(tot)
            newer = fb & ~np.isfinite(tot)
            val, wa, wb = smooth_min_weights(np.where(both, tot, 0.0), np.where(both, phib[:, b], 0.0), self.blends[b])
            closer = both & (phib[:, b] < tot) | newer
            n = np.where(both[:, None], wa[:, None] * n + wb[:, None] * nb[:, b], np.where(newer[:, None], nb[:, b], n))
            r = np.where(closer, rb[:, b], r)
            br = np.where(closer, b, br)
            tot = np.where(both, val, np.where(newer, phib[:, b], tot))
        n = np.where(np.isfinite(tot)[:, None], n, 0.0)
        return tot, unit_rows(n), r, br

    def _build_cells(self):
        h = float(self.cell_size)
        rho = 0.5 * math.sqrt(3.0) * h
        kmax = max(self.blends)
        lo = self.bounds[0] - self.band_outside - h
        hi = self.bounds[1] + self.band_outside + h
        dims = np.maximum(np.ceil((hi - lo) / h).astype(int), 1)
        self._cell_lo, self._cell_dims = lo, dims
        ncell = int(np.prod(dims))
        ijk = np.stack(np.unravel_index(np.arange(ncell), dims), axis=1)
        centres = lo + (ijk + 0.5) * h
        row_of = np.full(ncell, -3, dtype=np.int64)         # -3: far outside, -2: deep inside
        tables = []
        nrows = 0
        allseg = np.arange(len(self._a))
        chunk = max(1, 400_000 // max(len(allseg), 1))
        for s0 in range(0, ncell, chunk):
            P = centres[s0:s0 + chunk]
            phi, d, dist = self._segment_phi(P, allseg)
            phiu = self._union(phi, d, dist, np.broadcast_to(self._bid, phi.shape))[0]
            deep = phiu + rho < -self.band_inside
            far = phiu - rho > self.band_outside
            row_of[s0:s0 + len(P)][deep] = -2
            act = np.nonzero(~deep & ~far)[0]
            if not len(act):
                continue
            ph = phi[act]
            mask = np.zeros(ph.shape, dtype=bool)
            for b in range(len(self.branches)):
                mb = self._bid == b
                pb = ph[:, mb]
                mn = pb.min(axis=1, keepdims=True)
                relevant = mn - rho <= phiu[act, None] + rho + kmax
                mask[:, mb] = (pb <= mn + 2.0 * rho) & relevant
            order = np.argsort(~mask, axis=1, kind="stable")
            count = mask.sum(axis=1)
            tables.append((order, count))
            row_of[s0 + act] = nrows + np.arange(len(act))
            nrows += len(act)
        K = max([int(c.max()) for _, c in tables] + [1])
        table = np.zeros((max(nrows, 1), K), dtype=np.int32)
        r0 = 0
        for order, count in tables:
            t = order[:, :K]
            pad = np.arange(K)[None, :] >= count[:, None]
            t = np.where(pad, t[:, :1], t)
            table[r0:r0 + len(t)] = t
            r0 += len(t)
        self._row_of, self._table = row_of, table
        self._row_count = np.concatenate([c for _, c in tables]) if tables else np.ones(1, dtype=np.int64)
        rb = self._bid[table]
        self._row_branch = np.where(np.all(rb == rb[:, :1], axis=1), rb[:, 0], -1)
        self.table_width = K
        # cells that may lie beyond an opening plane (per-point test needed there)
        if len(self._oc):
            rel = centres[:, None, :] - self._oc[None]
            ax = np.einsum("qoj,oj->qo", rel, self._on)
            lat = np.linalg.norm(rel - ax[..., None] * self._on[None], axis=2)
            self._cell_open = np.any((ax > -rho) & (lat < self.opening_reach * self._or[None] + rho), axis=1)
        else:
            self._cell_open = np.zeros(ncell, dtype=bool)
        self._strides = np.array([dims[1] * dims[2], dims[2], 1], dtype=np.int64)

    # ------------------------------------------------------------------ queries
    def query(self, points: np.ndarray, *, exact: bool = False) -> LumenQuery:
        """Signed wall distance, outward normal, local radius and branch of points (Q,3).

        ``exact``: evaluate every segment (no cell table, no bands; for metrics and tests).
        """
        P = np.atleast_2d(np.asarray(points, dtype=float))
        if P.shape[1] != 3:
            raise ValueError(f"points must be (Q, 3), got shape {P.shape}")
        Q = len(P)
        if exact:
            seg = np.arange(len(self._a))
            phi, d, dist = self._segment_phi(P, seg)
            out = self._union(phi, d, dist, np.broadcast_to(self._bid, phi.shape))
            phi_u, n_u, r_u, b_u = [np.array(x) for x in out]
            test_open = np.ones(Q, dtype=bool)
        else:
            if self._row_of is None:
                self._build_cells()
            phi_u = np.full(Q, np.inf)
            n_u = np.zeros((Q, 3))
            r_u = np.zeros(Q)
            b_u = np.full(Q, -1)
            ijk = np.floor((P - self._cell_lo) * (1.0 / self.cell_size)).astype(np.int64)
            inside = np.all((ijk >= 0) & (ijk < self._cell_dims), axis=1)
            flat = np.where(inside, ijk @ self._strides, 0)
            row = np.where(inside, self._row_of[flat], -3)
            test_open = inside & self._cell_open[flat]
            phi_u[row == -2] = -self.band_inside
            act = np.nonzero(row >= 0)[0]
            if len(act):
                rows = row[act]
                Kq = int(self._row_count[rows].max())
                seg = self._table[rows, :Kq]
                phi, d, dist = self._segment_phi(P[act], seg)
                br = self._row_branch[rows]
                single = br >= 0
                if np.any(single):
                    i1 = np.nonzero(single)[0]
                    j = np.argmin(phi[i1], axis=1)
                    ph = phi[i1, j]
                    dd = dist[i1, j]
                    q1 = act[i1]
                    phi_u[q1] = ph
                    n_u[q1] = d[i1, j] / np.maximum(dd, 1e-15)[:, None]
                    r_u[q1] = dd - ph
                    b_u[q1] = br[i1]
                if not np.all(single):
                    i2 = np.nonzero(~single)[0]
                    out = self._union(phi[i2], d[i2], dist[i2], self._bid[seg[i2]])
                    q2 = act[i2]
                    phi_u[q2], n_u[q2], r_u[q2], b_u[q2] = out
        if len(self._oc) and np.any(test_open):
            io = np.nonzero(test_open)[0]
            rel = P[io, None, :] - self._oc[None]
            ax = np.einsum("qoj,oj->qo", rel, self._on)
            lat = np.linalg.norm(rel - ax[..., None] * self._on[None], axis=2)
            gone = io[np.any((ax > 0.0) & (lat < self.opening_reach * self._or[None]), axis=1)]
            phi_u[gone] = -np.inf
            n_u[gone] = 0.0
        return LumenQuery(phi_u, n_u, r_u, b_u)

    def signed_distance(self, points: np.ndarray, *, exact: bool = True) -> np.ndarray:
        """phi (Q,): signed distance to the lumen wall (negative inside, -inf beyond an opening)."""
        return self.query(points, exact=exact).phi

    def outside_anatomy(self, points: np.ndarray) -> np.ndarray:
        """Boolean (Q,): the point lies beyond an opening plane (left the anatomy, not the wall)."""
        return np.isneginf(self.query(points).phi)

    # ------------------------------------------------------------------ wall pieces
    def wall_pieces(self, *, spacing: float = 0.004, sectors: int = 16, thickness: float = 0.003,
                    overlap: float = 0.05, width_overlap: float = 0.5, max_obliquity: float = 2.0,
                    refine: int = 3, junction_sphere_radius: float | None = 0.002) -> "WallPieces":
        """Convex wall pieces (:meth:`compute_wall_pieces`), from the on-disk start-up cache
        (:mod:`magdrake.models.cache`) when the same geometry, options and code made them before:
        the same arrays, without the ray casts (seconds to tens of seconds per anatomy)."""
        from ..cache import cached_arrays, source_stamp

        kw = dict(spacing=spacing, sectors=sectors, thickness=thickness, overlap=overlap, width_overlap=width_overlap,
                  max_obliquity=max_obliquity, refine=refine, junction_sphere_radius=junction_sphere_radius)
        geometry = [[p for p in b] for b in self.branches] + [self.blends, [[np.asarray(o[0], float),
                    np.asarray(o[1], float), float(o[2])] for o in self.openings], self.cell_size,
                    self.band_inside, self.band_outside, self.opening_reach]
        names = ("box_centres", "box_rotations", "box_sizes", "sphere_centres", "sphere_radii")

        def compute():
            w = self.compute_wall_pieces(**kw)
            return {k: getattr(w, k) for k in names}

        got = cached_arrays("wall_pieces", [source_stamp(sys.modules[__name__], wall_tiles), geometry, kw], compute)
        return WallPieces(*(got[k] for k in names))

    def compute_wall_pieces(self, *, spacing: float = 0.004, sectors: int = 16, thickness: float = 0.003,
                            overlap: float = 0.05, width_overlap: float = 0.5, max_obliquity: float = 2.0,
                            refine: int = 3, junction_sphere_radius: float | None = 0.002) -> "WallPieces":
        """Convex wall pieces (boxes, and spheres at junctions) tangent to the lumen wall, computed
        (no cache): :func:`magdrake.models.anatomy.wall_tiles.compute_wall_pieces` (the method)."""
        return compute_wall_pieces(self, spacing=spacing, sectors=sectors, thickness=thickness, overlap=overlap,
                                   width_overlap=width_overlap, max_obliquity=max_obliquity, refine=refine,
                                   junction_sphere_radius=junction_sphere_radius)

    def _cast(self, origins: np.ndarray, dirs: np.ndarray, tmax, n_march: int = 24):
        """First wall crossing along rays o + t u, t in [0, tmax] (a float, or one per ray):
        (t*, wall normal, found)."""
        tmax = np.broadcast_to(np.asarray(tmax, dtype=float), (len(dirs),))
        ts = np.linspace(0.0, tmax, n_march, axis=1)             # (rays, n_march)
        X = origins[:, None, :] + ts[:, :, None] * dirs[:, None, :]
        ph = self.query(X.reshape(-1, 3)).phi.reshape(len(dirs), n_march)
        ph = np.where(np.isneginf(ph), np.nan, ph)
        cross = (ph[:, :-1] < 0) & (ph[:, 1:] >= 0)
        ok = cross.any(axis=1) & ~np.isnan(ph).any(axis=1)
        k0 = np.argmax(cross, axis=1)
        rows = np.arange(len(dirs))
        t0, t1 = ts[rows, k0], ts[rows, k0 + 1]
        for _ in range(30):                                   # bisection, all rays at once
            tm = 0.5 * (t0 + t1)
            inside = self.query(origins + tm[:, None] * dirs, exact=True).phi < 0
            t0 = np.where(inside, tm, t0)
            t1 = np.where(inside, t1, tm)
        nrm = self.query(origins + t1[:, None] * dirs, exact=True).normal
        return t1, nrm, ok

    def _cast_batches(self, batches):
        """:meth:`_cast` of several (origins, dirs, tmax) batches in one call: their results."""
        if not batches:
            return []
        n = np.cumsum([0] + [len(o) for o, _, _ in batches])
        t, nrm, ok = self._cast(np.concatenate([o for o, _, _ in batches]), np.concatenate([u for _, u, _ in batches]),
                                np.concatenate([np.full(len(o), float(tm)) for o, _, tm in batches]))
        return [(t[a:b], nrm[a:b], ok[a:b]) for a, b in zip(n[:-1], n[1:])]

    def _branch_distance(self, P: np.ndarray, exclude: int) -> np.ndarray:
        """Signed distance to the plain union of all branches but ``exclude`` (brute force)."""
        m = np.nonzero(self._bid != exclude)[0]
        if not len(m):
            return np.full(len(P), np.inf)
        return self._segment_phi(np.atleast_2d(P), m)[0].min(axis=1)

"""Lumen-wall contact from the exact centerline: geometry (pure numpy) and a vectorised force system.

Geometry (:class:`LumenGeometry`)
---------------------------------
The lumen is the union of the branch *tubes*: branch b is a centerline polyline c_0..c_{n-1}
with a radius r_i per point (linear in between).  For a point p and a centerline segment
[c_i, c_{i+1}] let t in [0, 1] be the parameter of the closest segment point c(t) and r(t) the
interpolated radius; the segment's distance is d_i(p) = |p - c(t)| - r(t) and the branch's
signed distance is the minimum over its segments.  The lumen's signed distance is the minimum
over branches (a union; negative inside the lumen), the outward wall normal is
n = (p - c(t)) / |p - c(t)| of the minimising segment and the wall point is p - phi n.  For a
constant radius this is exact (a swept sphere); with a radius gradient r' the true distance
differs by O(r'^2 r / 2) (5e-3 mm for the aortic arch's 0.03 taper).  The procedural anatomies'
smooth-min fillets at junctions are not reproduced: the union used here is the slightly smaller
lumen without fillets (conservative, the wall is met a little earlier at a crotch).

Openings: beyond the plane of an opening (centre c_o, outward normal n_o, radius r_o) a point
within 1.5 r_o of the opening axis is outside the anatomy and free (phi = -inf); open branches
are extended straight past the opening by 1.5 r_o, as the generator does, so that the wall is a
cylinder right up to the plane.

Candidate segments are found with one KD-tree per branch over its segment midpoints (the
``k_nearest`` closest midpoints of every query point in every branch), so a query costs
O(Q k B) instead of O(Q S).

Contact force (:class:`LumenContactForce`)
------------------------------------------
Every rod body carries ``samples_per_body`` points on its axis (the body's ends and interior
points).  A point P at signed lumen distance phi with rod radius a penetrates the wall by
delta = phi + a.  The wall force on the rod at the point is

    f_n = -(k delta + c v_n)_+ n                 (penalty + damping, Hunt-Crossley-free linear
                                                  spring-dashpot; never adhesive)
    f_t = -mu f_N v_t / sqrt(|v_t|^2 + v_s^2)     (Coulomb friction, regularised below v_s)

with v_n = v_P . n, v_t = v_P - v_n n the point velocity relative to the fixed wall, f_N = |f_n|.
The forces are applied as ``ExternallyAppliedSpatialForce`` at the sample points (expressed in
world), i.e. *explicitly*: the force is a function of the state at the start of the step.  The
stability of an explicit spring of stiffness k on a mass m integrated by the plant's
semi-implicit (symplectic) Euler step requires omega dt < 2, i.e. k dt^2 / m < 4; with the
damping c the condition becomes (k dt^2 + 2 c dt) / m < 4 (Hairer, Lubich & Wanner, *Geometric
Numerical Integration*, the Stormer-Verlet stability interval), and the friction
regularisation acts like a viscous coefficient c_t = mu f_N / v_s, which must satisfy
c_t dt / m < 2.  m is the mass a sample point carries (body mass / samples); see
:func:`explicit_stability_numbers`.  The force system is the honest choice only when these
numbers are met with a stiffness that keeps delta small; docs/contact.md reports what that costs.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

__all__ = [
    "LumenGeometry",
    "tube_frames",
    "explicit_stability_numbers",
    "LumenContactForce",
]


def _unit_rows(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 0.0, n, 1.0)


def tube_frames(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rotation-minimising frames along a polyline (N,3): tangents T, normals N, binormals B.

    T_i from central differences; N is transported by projection, N_{i+1} = unit(N_i - (N_i .
    T_{i+1}) T_{i+1}) (the discrete parallel transport, first order in the turning angle, Wang
    et al., ACM TOG 27:2, 2008), B = T x N.
    """
    P = np.asarray(points, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) < 2:
        raise ValueError(f"points must be an (N>=2, 3) array, got shape {np.shape(points)}")
    T = np.empty_like(P)
    T[1:-1] = P[2:] - P[:-2]
    T[0] = P[1] - P[0]
    T[-1] = P[-1] - P[-2]
    T = _unit_rows(T)
    N = np.empty_like(P)
    a = np.array([1.0, 0.0, 0.0]) if abs(T[0, 0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    N[0] = _unit_rows(a - (a @ T[0]) * T[0])
    for i in range(1, len(P)):
        n = N[i - 1] - (N[i - 1] @ T[i]) * T[i]
        N[i] = n / np.linalg.norm(n)
    B = np.cross(T, N)
    return T, N, B


def _resample(points: np.ndarray, radii: np.ndarray, ds: float) -> tuple[np.ndarray, np.ndarray]:
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    n = max(2, int(math.ceil(s[-1] / ds - 1e-9)) + 1)
    t = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(t, s, points[:, k]) for k in range(3)], axis=1), np.interp(t, s, radii)


@dataclass
class LumenGeometry:
    """Lumen as a union of tubes (branch polylines with radii) with planar openings, world frame.

    ``branches``: list of (points (n,3) m, radii (n,) m); ``openings``: list of (centre (3,),
    outward unit normal (3,), radius); ``open_ends``: per opening, (branch index, 0 = first /
    -1 = last point) of the branch end at the opening, or None; ``names``: branch names.
    Build from an anatomy with :meth:`from_anatomy`.
    """

    branches: list
    openings: list = field(default_factory=list)
    names: list = field(default_factory=list)
    k_nearest: int = 8

    def __post_init__(self):
        if not self.branches:
            raise ValueError("branches must hold at least one (points, radii) pair")
        seg_a, seg_b, ra, rb, bid = [], [], [], [], []
        for b, (p, r) in enumerate(self.branches):
            p = np.asarray(p, dtype=float)
            r = np.asarray(r, dtype=float)
            if p.ndim != 2 or p.shape[1] != 3 or len(p) < 2 or r.shape != (len(p),):
                raise ValueError(
                    f"branch {b}: points must be (n>=2, 3) and radii (n,), got {p.shape} and {r.shape}")
            if np.any(r <= 0):
                raise ValueError(f"branch {b}: radii must be > 0")
            seg_a.append(p[:-1]); seg_b.append(p[1:]); ra.append(r[:-1]); rb.append(r[1:])
            bid.append(np.full(len(p) - 1, b))
        self._a = np.vstack(seg_a)
        self._ab = np.vstack(seg_b) - self._a
        self._ab2 = np.maximum(np.einsum("ij,ij->i", self._ab, self._ab), 1e-30)
        self._ra = np.concatenate(ra)
        self._dr = np.concatenate(rb) - self._ra
        self._bid = np.concatenate(bid)
        mid = self._a + 0.5 * self._ab
        self._trees = []
        for b in range(len(self.branches)):
            off = int(np.nonzero(self._bid == b)[0][0])
            nb = int(np.sum(self._bid == b))
            self._trees.append((cKDTree(mid[off:off + nb]), off, int(min(self.k_nearest, nb))))
        if self.openings:
            self._oc = np.array([np.asarray(o[0], float) for o in self.openings])
            self._on = _unit_rows(np.array([np.asarray(o[1], float) for o in self.openings]))
            self._or = np.array([float(o[2]) for o in self.openings])
        else:
            self._oc = np.zeros((0, 3)); self._on = np.zeros((0, 3)); self._or = np.zeros(0)
        lo = np.min([np.min(np.asarray(p) - np.asarray(r)[:, None], axis=0) for p, r in self.branches], axis=0)
        hi = np.max([np.max(np.asarray(p) + np.asarray(r)[:, None], axis=0) for p, r in self.branches], axis=0)
        self.bounds = (lo, hi)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_anatomy(cls, anatomy, X_WA=None, *, spacing: float = 0.002, k_nearest: int = 8) -> "LumenGeometry":
        """Lumen of an :class:`~magdrake.models.anatomy.procedural.Anatomy` posed at ``X_WA``.

        Branch polylines are resampled to ``spacing`` (the chord sagitta s^2/(8 R) is 0.014 mm
        for 2 mm on the arch's 35 mm radius); open branch ends are extended straight by 1.5 r past
        their opening.  ``X_WA``: RigidTransform or 4x4 matrix (default identity).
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
        openings = []
        for op in anatomy.info.get("openings", []):
            openings.append((np.asarray(op["center"], float), np.asarray(op["outward_normal"], float),
                             float(op["radius"]), int(op.get("branch_id", -1))))
        branches, names = [], []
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
            p, r = _resample(p, r, spacing)
            branches.append((p @ R.T + o, r))
            names.append(b.name)
        ops = [(c @ R.T + o, n @ R.T, ro) for c, n, ro, _ in openings]
        return cls(branches, ops, names, k_nearest)

    # ------------------------------------------------------------------ queries
    def query(self, points: np.ndarray):
        """Signed wall distance phi (Q,), outward normal n (Q,3), local radius r (Q,), branch (Q,).

        phi < 0 inside the lumen; phi = -inf (n = 0) for points outside the anatomy beyond an
        opening.  Vectorised over the Q points.
        """
        P = np.atleast_2d(np.asarray(points, dtype=float))
        idx = np.hstack([tree.query(P, k=k)[1].reshape(len(P), -1) + off for tree, off, k in self._trees])
        a = self._a[idx]                      # (Q,k,3)
        ab = self._ab[idx]
        ap = P[:, None, :] - a
        t = np.clip(np.einsum("qkj,qkj->qk", ap, ab) / self._ab2[idx], 0.0, 1.0)
        d = ap - t[..., None] * ab            # p - c(t)
        dist = np.linalg.norm(d, axis=2)
        r = self._ra[idx] + t * self._dr[idx]
        phi_all = dist - r
        j = np.argmin(phi_all, axis=1)
        q = np.arange(len(P))
        phi = phi_all[q, j]
        dmin = d[q, j]
        nrm = dmin / np.maximum(dist[q, j], 1e-12)[:, None]
        rad = r[q, j]
        br = self._bid[idx[q, j]]
        if len(self._oc):
            rel = P[:, None, :] - self._oc[None]            # (Q,O,3)
            ax = np.einsum("qoj,oj->qo", rel, self._on)
            lat = np.linalg.norm(rel - ax[..., None] * self._on[None], axis=2)
            out = np.any((ax > 0.0) & (lat < 1.5 * self._or[None]), axis=1)
            phi = np.where(out, -np.inf, phi)
            nrm[out] = 0.0
        return phi, nrm, rad, br

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """phi (Q,): signed distance to the lumen wall (negative inside, -inf beyond an opening)."""
        return self.query(points)[0]

    def outside_anatomy(self, points: np.ndarray) -> np.ndarray:
        """Boolean (Q,): the point lies beyond an opening plane (left the anatomy, not the wall)."""
        return ~np.isfinite(self.query(points)[0])

    # ------------------------------------------------------------------ wall pieces
    def wall_boxes(self, *, spacing: float = 0.004, sectors: int = 16, thickness: float = 0.003,
                   overlap: float = 0.05, clearance: float = 0.0):
        """Convex wall tiles (boxes) tangent to the lumen wall, for point contact.

        At stations every ``spacing`` along each branch and ``sectors`` angles around it, a box
        of the given ``thickness`` whose inner face is tangent to the tube (radius r +
        ``clearance``) at the sector centre.  Its width is the side of the circumscribed polygon,
        2 r tan(pi / M), and its length the local wall arc length spacing (1 + kappa r cos),
        both enlarged by ``overlap``.  Seen from the lumen the tiles form circumscribed polygons
        in every cross-section (concave corners: no edge is exposed) and, along the centerline,
        a ridge of height about (spacing/2)^2 / (2 (R - r)) on the inner side of a bend.  Tiles
        whose face centre lies inside another branch's tube (junction holes) or beyond an
        opening are dropped.  Returns (centres (K,3), rotations (K,3,3) with columns = box x
        (tangent), y (circumferential), z (outward radial), sizes (K,3)).
        """
        if sectors < 6:
            raise ValueError(f"sectors must be >= 6, got {sectors}")
        C, Rm, S = [], [], []
        ang = 2.0 * np.pi * np.arange(sectors) / sectors
        for b, (p, r) in enumerate(self.branches):
            pts, rad = _resample(np.asarray(p), np.asarray(r), spacing)
            T, N, B = tube_frames(pts)
            ds = np.linalg.norm(np.diff(pts, axis=0), axis=1).mean()
            dT = np.gradient(T, axis=0) / ds            # curvature vector kappa n_c
            for i in range(len(pts)):
                u = np.cos(ang)[:, None] * N[i] + np.sin(ang)[:, None] * B[i]       # (M,3)
                ri = rad[i] + clearance
                # u . (-kappa n_c) > 0 on the outer side of the bend: longer wall arc there
                stretch = np.maximum(1.0 - ri * (u @ dT[i]), 0.2)
                length = spacing * stretch * (1.0 + overlap)
                width = 2.0 * ri * math.tan(math.pi / sectors) * (1.0 + overlap)
                face = pts[i] + ri * u
                centre = pts[i] + (ri + 0.5 * thickness) * u
                keep = np.ones(sectors, bool)
                phi_other = self._branch_distance(face, exclude=b)
                keep &= ~(phi_other < -1e-4)
                if len(self._oc):
                    rel = face[:, None, :] - self._oc[None]
                    ax = np.einsum("qoj,oj->qo", rel, self._on)
                    lat = np.linalg.norm(rel - ax[..., None] * self._on[None], axis=2)
                    keep &= ~np.any((ax > -0.25 * spacing) & (lat < 1.5 * self._or[None]), axis=1)
                for j in np.nonzero(keep)[0]:
                    y = np.cross(u[j], T[i])
                    y /= np.linalg.norm(y)
                    x = np.cross(y, u[j])
                    C.append(centre[j]); Rm.append(np.column_stack([x, y, u[j]]))
                    S.append([length[j], width, thickness])
        return np.array(C), np.array(Rm), np.array(S)

    def _branch_distance(self, P: np.ndarray, exclude: int) -> np.ndarray:
        """Signed distance to the union of all branches but ``exclude`` (brute force)."""
        m = self._bid != exclude
        if not np.any(m):
            return np.full(len(P), np.inf)
        a, ab, ab2, ra, dr = self._a[m], self._ab[m], self._ab2[m], self._ra[m], self._dr[m]
        ap = P[:, None, :] - a[None]
        t = np.clip(np.einsum("qsj,sj->qs", ap, ab) / ab2, 0.0, 1.0)
        dist = np.linalg.norm(ap - t[..., None] * ab[None], axis=2)
        return np.min(dist - (ra + t * dr), axis=1)


def explicit_stability_numbers(*, stiffness: float, damping: float, mass: float, time_step: float,
                               friction_coefficient: float = 0.0, normal_force: float = 0.0,
                               slip_velocity: float = 1.0) -> dict:
    """Stability numbers of an explicit spring-dashpot-friction force on a point mass.

    Returns ``{"spring": k dt^2/m, "spring_damper": (k dt^2 + 2 c dt)/m, "friction": mu N dt /
    (m v_s)}``; the semi-implicit Euler step is stable for spring_damper < 4 and friction < 2
    (see the module docstring).
    """
    for name, v in (("stiffness", stiffness), ("mass", mass), ("time_step", time_step), ("slip_velocity", slip_velocity)):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be positive and finite, got {v!r}")
    h = time_step
    return {
        "spring": stiffness * h * h / mass,
        "spring_damper": (stiffness * h * h + 2.0 * damping * h) / mass,
        "friction": friction_coefficient * normal_force * h / (mass * slip_velocity),
    }

"""Convex wall pieces of a lumen (boxes tangent to the wall, spheres at junctions) and the tube
helpers they share with :mod:`magdrake.models.anatomy.lumen_geometry` (which queries the lumen
and caches the pieces: :meth:`~magdrake.models.anatomy.lumen_geometry.LumenGeometry.wall_pieces`).
Pure numpy."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["WallPieces", "compute_wall_pieces", "tube_frames", "unit_rows", "resample_polyline"]


def unit_rows(v: np.ndarray) -> np.ndarray:
    """Rows of ``v`` scaled to unit length (zero rows stay zero)."""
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
    T = unit_rows(T)
    N = np.empty_like(P)
    a = np.array([1.0, 0.0, 0.0]) if abs(T[0, 0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    N[0] = unit_rows(a - (a @ T[0]) * T[0])
    for i in range(1, len(P)):
        n = N[i - 1] - (N[i - 1] @ T[i]) * T[i]
        N[i] = n / np.linalg.norm(n)
    B = np.cross(T, N)
    return T, N, B


def resample_polyline(points: np.ndarray, radii: np.ndarray, ds: float) -> tuple[np.ndarray, np.ndarray]:
    """A polyline (N,3) with radii (N,) resampled at equal arc-length steps of at most ``ds``."""
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    n = max(2, int(math.ceil(s[-1] / ds - 1e-9)) + 1)
    t = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(t, s, points[:, k]) for k in range(3)], axis=1), np.interp(t, s, radii)


@dataclass
class WallPieces:
    """Convex wall pieces from :meth:`LumenGeometry.wall_pieces` (world frame, m).

    Boxes: ``box_centres`` (K,3), ``box_rotations`` (K,3,3) with columns = box x (along the
    centerline), y, z (outward wall normal), ``box_sizes`` (K,3) full extents; spheres:
    ``sphere_centres`` (J,3), ``sphere_radii`` (J,).
    """

    box_centres: np.ndarray
    box_rotations: np.ndarray
    box_sizes: np.ndarray
    sphere_centres: np.ndarray
    sphere_radii: np.ndarray



def compute_wall_pieces(geom, *, spacing: float = 0.004, sectors: int = 16, thickness: float = 0.003,
                        overlap: float = 0.05, width_overlap: float = 0.5, max_obliquity: float = 2.0,
                        refine: int = 3, junction_sphere_radius: float | None = 0.002) -> "WallPieces":
    """Convex wall pieces (boxes, and spheres at junctions) tangent to the lumen wall of ``geom``
    (a :class:`~magdrake.models.anatomy.lumen_geometry.LumenGeometry`: its rays are cast with its
    ``_cast_batches``).

    For stations every ``spacing`` along each branch and ``sectors`` directions u around it, a
    ray c + t u from the centerline point finds the first wall crossing t* of the smooth union
    (marching, then bisection), which is r on a plain tube and lies on the fillet near a
    junction.  A box of the given ``thickness`` is placed with its inner face tangent to the
    wall there (face normal = wall normal).  Its width is the side of the circumscribed
    polygon, 2 t* tan(pi / M), enlarged by ``width_overlap`` (the extra width lies behind the
    neighbouring tiles, so it closes the wedge-shaped gap behind each polygon vertex down to a
    depth of about width_overlap t* tan(pi / M) / tan(2 pi / M) without exposing anything),
    and its length the local wall arc length spacing (1 - kappa t* u . n_c) (n_c the
    curvature normal), enlarged by ``overlap``; both are divided by the cosine of the angle
    between the ray and the wall normal (at most ``max_obliquity``).  Seen from the lumen the
    tiles of a plain tube form circumscribed polygons in every cross-section (concave corners:
    no edge is exposed; the wall is at most r (1 / cos(pi / M) - 1) outside the true one);
    along a bend they leave a ridge of about (spacing/2)^2 / (2 (R - r)) on the inner side.  Rays that leave the anatomy through an
    opening, or that cross the wall farther than 1.25 r + 2 k (k = blend; the wall of
    another branch, covered by that branch's own tiles) give no tile, and a station whose
    centre lies inside another branch is skipped.  Rays that meet the wall away from their own
    tube (|t* - r| > 3 % r or wall normal more than 11 deg from the ray: junction fillets and
    the rims of branch holes, convex seen from the lumen) are replaced by ``refine`` x
    ``refine`` sub-rays nested in the same patch, each giving a sphere of
    ``junction_sphere_radius`` tangent to the wall from outside (centre x* + R n).  Spheres
    have no edges: box tiles there leave exposed end faces at the seams of differently
    oriented tiles, on which a catheter tip catches (measured: 26-250 mN spikes at the left
    subclavian rim of the aortic arch, versus 1-2 mN with spheres or hydroelastic contact).
    A sphere tangent from outside never reaches into a wall that is concave seen from the
    lumen, and reaches at most R - rho into a convex one of radius rho; neighbouring spheres
    d apart leave dimples of d^2 / (8 R).  ``junction_sphere_radius=None`` uses sub-boxes
    instead (not recommended), ``refine=1`` keeps the coarse boxes.
    """
    if sectors < 6:
        raise ValueError(f"sectors must be >= 6, got {sectors}")
    for name, v in (("spacing", spacing), ("thickness", thickness), ("max_obliquity", max_obliquity)):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be positive and finite, got {v!r}")
    ang = 2.0 * np.pi * np.arange(sectors) / sectors
    C, Rm, S = [], [], []
    SC, SR = [], []                       # junction spheres: centres, radii
    kmax = max(geom.blends)

    def add_tiles(origin, u, t1, nrm, tangent, kv, seg_len, half_angle):
        for m in range(len(u)):
            n = nrm[m]
            cosang = float(n @ u[m])
            if cosang < 1.0 / max_obliquity:      # grazing: another branch's wall, not this patch
                continue
            width = 2.0 * t1[m] * math.tan(half_angle) * (1.0 + width_overlap) / cosang
            length = seg_len * max(1.0 - t1[m] * float(u[m] @ kv), 0.2) * (1.0 + overlap) / cosang
            xa = tangent[m] - (tangent[m] @ n) * n
            if np.linalg.norm(xa) < 1e-6:
                xa = u[m] - (u[m] @ n) * n
            xa /= np.linalg.norm(xa)
            C.append(origin[m] + t1[m] * u[m] + 0.5 * thickness * n)
            Rm.append(np.column_stack([xa, np.cross(n, xa), n]))
            S.append([length, width, thickness])

    offs = (np.arange(refine) - 0.5 * (refine - 1)) / refine

    def sub_rays(pts, T, N, i, j):  # refine x refine sub-rays of ray j at station i
        sub_o, sub_u, sub_t = [], [], []
        for fs in offs:
            x = min(max(i + fs, 0.0), len(pts) - 1.0)
            i0 = min(int(math.floor(x)), len(pts) - 2)
            w = x - i0
            o = (1 - w) * pts[i0] + w * pts[i0 + 1]
            Tt = unit_rows((1 - w) * T[i0] + w * T[i0 + 1])
            Nn = (1 - w) * N[i0] + w * N[i0 + 1]
            Nn = unit_rows(Nn - (Nn @ Tt) * Tt)
            Bb = np.cross(Tt, Nn)
            for fa in offs:
                th = ang[j] + fa * 2.0 * math.pi / sectors
                sub_o.append(o)
                sub_u.append(math.cos(th) * Nn + math.sin(th) * Bb)
                sub_t.append(Tt)
        return np.array(sub_o), np.array(sub_u), np.array(sub_t)

    # Per branch the rays of all stations are cast in one batch, then all sub-rays in another
    # (a ray's result depends on that ray only: the same numbers, ~30x fewer query calls).
    for b, (p, r) in enumerate(geom.branches):
        pts, rad = resample_polyline(p, r, spacing)
        T, N, Bn = tube_frames(pts)
        ds = np.linalg.norm(np.diff(pts, axis=0), axis=1).mean()
        kvec = np.gradient(T, axis=0) / ds                     # curvature vector kappa n_c
        own = geom._branch_distance(pts, exclude=b)
        stations = [i for i in range(len(pts)) if not own[i] < 0.0]
        tmax = 1.25 * rad + 2.0 * kmax
        rays = {i: (np.repeat(pts[i][None], sectors, axis=0), np.cos(ang)[:, None] * N[i]
                    + np.sin(ang)[:, None] * Bn[i]) for i in stations}
        cast = dict(zip(stations, geom._cast_batches([(*rays[i], tmax[i]) for i in stations])))
        regular = {i: cast[i][2] & (np.abs(cast[i][0] - rad[i]) <= 0.03 * rad[i])
                   & (np.einsum("ij,ij->i", cast[i][1], rays[i][1]) >= 0.98) for i in stations}
        subs = [(i, sub_rays(pts, T, N, i, j)) for i in stations for j in np.nonzero(~regular[i])[0]] \
            if refine > 1 else []
        sub_cast = geom._cast_batches([(so, su, tmax[i]) for i, (so, su, _) in subs])
        for i in stations:
            (O, u), (t1, nrm, ok) = rays[i], cast[i]
            js = np.nonzero(regular[i])[0]
            add_tiles(O[js], u[js], t1[js], nrm[js], np.repeat(T[i][None], len(js), 0), kvec[i], spacing,
                      math.pi / sectors)
            if refine <= 1:
                js = np.nonzero(ok & ~regular[i])[0]
                add_tiles(O[js], u[js], t1[js], nrm[js], np.repeat(T[i][None], len(js), 0), kvec[i], spacing,
                          math.pi / sectors)
                continue
            # irregular rays (junction fillets, branch holes): refine x refine sub-tiles
            for (_, (sub_o, sub_u, sub_t)), (t1s, ns, oks) in ((sb, sc) for sb, sc in zip(subs, sub_cast)
                                                               if sb[0] == i):
                k = np.nonzero(oks)[0]
                if junction_sphere_radius:
                    k = k[np.einsum("ij,ij->i", ns[k], sub_u[k]) >= 1.0 / max_obliquity]
                    for m in k:
                        SC.append(sub_o[m] + t1s[m] * sub_u[m] + junction_sphere_radius * ns[m])
                        SR.append(junction_sphere_radius)
                    continue
                add_tiles(sub_o[k], sub_u[k], t1s[k], ns[k], sub_t[k], kvec[i], spacing / refine,
                          math.pi / (sectors * refine))
    return WallPieces(np.array(C).reshape(-1, 3), np.array(Rm).reshape(-1, 3, 3), np.array(S).reshape(-1, 3),
                      np.array(SC).reshape(-1, 3), np.array(SR, dtype=float))

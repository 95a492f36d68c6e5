"""2.5-D meshing of a milled channel plate (vascular phantom), pure numpy + scipy.

The plate is the box ``[0, Lx] x [-Ly/2, Ly/2] x [z_bottom, z_top]`` with a
channel network of width ``w`` and depth ``d`` milled into it (the lid, if
any, closes the channel).  Because the geometry is a planar region extruded
in z, the solid is meshed exactly: one 2-D triangulation of the plate
rectangle that contains the channel outline as edges (Delaunay of boundary,
graded and lattice points, scipy/Qhull), stacked into prism layers
(floor, channel layers with the channel triangles removed, lid) and split into
three tetrahedra per prism with the minimum-global-index rule (conforming).

The channel outline is the boundary of the union of "stadiums" (discs of
radius w/2 swept along the path segments), i.e. what a flat-end mill of
diameter w leaves; its 2-D signed distance is ``min_seg dist(p, seg) - w/2``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["channel_sdf_2d", "mesh_channel_plate"]


def _seg_dist(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.clip(((p - a) @ ab) / float(ab @ ab), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def channel_sdf_2d(p: np.ndarray, paths: list[np.ndarray], half_width: float) -> np.ndarray:
    """2-D signed distance (m) to the channel region (negative inside) at points (N,2)."""
    p = np.atleast_2d(p)
    d = np.full(len(p), np.inf)
    for path in paths:
        for a, b in zip(path[:-1], path[1:]):
            d = np.minimum(d, _seg_dist(p, a, b))
    return d - half_width


def _sdf_grad(p, paths, hw, eps=1e-7):
    gx = (channel_sdf_2d(p + [eps, 0], paths, hw) - channel_sdf_2d(p - [eps, 0], paths, hw)) / (2 * eps)
    gy = (channel_sdf_2d(p + [0, eps], paths, hw) - channel_sdf_2d(p - [0, eps], paths, hw)) / (2 * eps)
    return np.stack([gx, gy], axis=1)


def _resample_polyline(pts: np.ndarray, spacing: float, closed: bool) -> np.ndarray:
    """Resample a polyline at about ``spacing``, keeping corners (turn > 25 deg)."""
    if closed:
        pts = np.vstack([pts, pts[:1]])
    seg = np.diff(pts, axis=0)
    keep = np.ones(len(pts), dtype=bool)
    # corners
    t = seg / np.maximum(np.linalg.norm(seg, axis=1, keepdims=True), 1e-15)
    turn = np.zeros(len(pts), dtype=bool)
    cosang = np.einsum("ij,ij->i", t[:-1], t[1:])
    turn[1:-1] = cosang < np.cos(np.radians(25.0))
    anchors = [0] + list(np.flatnonzero(turn)) + [len(pts) - 1]
    out = []
    s_all = np.concatenate([[0.0], np.cumsum(np.linalg.norm(seg, axis=1))])
    for i0, i1 in zip(anchors[:-1], anchors[1:]):
        s0, s1 = s_all[i0], s_all[i1]
        n = max(1, int(np.ceil((s1 - s0) / spacing)))
        s = np.linspace(s0, s1, n + 1)[:-1]
        out.append(np.stack([np.interp(s, s_all, pts[:, k]) for k in range(2)], axis=1))
    out.append(pts[-1:])
    res = np.vstack(out)
    if closed:
        res = res[:-1]
    return res


def _hex_lattice(x0, x1, y0, y1, h):
    rows = []
    dy = h * np.sqrt(3.0) / 2.0
    ny = int(np.floor((y1 - y0) / dy))
    for j in range(ny + 1):
        off = 0.5 * h if j % 2 else 0.0
        xs = np.arange(x0 + off, x1 + 1e-12, h)
        rows.append(np.stack([xs, np.full_like(xs, y0 + j * dy)], axis=1))
    return np.vstack(rows)


def _prism_tets(srt: np.ndarray, n: int, k: int) -> list[np.ndarray]:
    p0, q0, r0 = (srt + k * n).T
    p1, q1, r1 = (srt + (k + 1) * n).T
    return [np.stack(t, axis=1) for t in ((p0, q0, r0, r1), (p0, q0, r1, q1), (p0, q1, r1, p1))]


def mesh_channel_plate(
    paths: list[np.ndarray],
    length: float,
    width: float,
    channel_width: float,
    channel_depth: float,
    floor_thickness: float,
    lid_thickness: float,
    lattice_spacing: float,
    boundary_spacing: float,
    channel_layers: int = 2,
) -> dict:
    """Tetrahedral mesh of the plate with the channel carved out (z = 0 at mid-depth).

    ``paths`` are 2-D polylines (m) of the channel centre lines (extended past
    the plate edges where they exit).  ``lid_thickness = 0`` leaves the channel
    open at the top.  Returns dict with ``vertices`` (N,3), ``tets`` (M,4,
    positive volumes), ``lumen_faces`` (boundary faces on the channel walls,
    normals into the channel), ``wall_faces`` (all boundary faces, outward) and
    ``conforming_fraction`` (share of 2-D triangles not straddling the outline).
    """
    from scipy.spatial import Delaunay
    from skimage.measure import find_contours

    from .meshing import boundary_faces, tet_volumes

    hw = 0.5 * channel_width
    y0, y1 = -0.5 * width, 0.5 * width
    # --- channel outline by marching squares on a fine grid, projected on sdf = 0
    hg = min(2.5e-4, boundary_spacing / 4)  # outline points are Newton-projected afterwards
    xs = np.linspace(0.0, length, int(round(length / hg)) + 1)
    ys = np.linspace(y0, y1, int(round(width / hg)) + 1)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    D = channel_sdf_2d(np.stack([X.ravel(), Y.ravel()], 1), paths, hw).reshape(X.shape)
    pts = []
    for c in find_contours(D, 0.0):
        xy = np.stack([np.interp(c[:, 0], np.arange(len(xs)), xs), np.interp(c[:, 1], np.arange(len(ys)), ys)], 1)
        closed = np.allclose(xy[0], xy[-1])
        if closed:
            xy = xy[:-1]
        r = _resample_polyline(xy, boundary_spacing, closed)
        pts.append(r)
    outline = np.vstack(pts)
    for _ in range(2):  # Newton projection onto the outline (exact distance field)
        g = _sdf_grad(outline, paths, hw)
        outline = outline - channel_sdf_2d(outline, paths, hw)[:, None] * g
    on_edge = (np.abs(outline[:, 0]) < 1e-9) | (np.abs(outline[:, 0] - length) < 1e-9) | (
        np.abs(outline[:, 1] - y0) < 1e-9) | (np.abs(outline[:, 1] - y1) < 1e-9)
    outline[:, 0] = np.clip(outline[:, 0], 0.0, length)
    outline[:, 1] = np.clip(outline[:, 1], y0, y1)
    # --- rectangle boundary points (coarse, plus near the channel exits finer)
    rect = []
    for (ax, bx) in [((0, y0), (length, y0)), ((length, y0), (length, y1)), ((length, y1), (0, y1)), ((0, y1), (0, y0))]:
        a, b = np.array(ax, float), np.array(bx, float)
        n = int(np.ceil(np.linalg.norm(b - a) / boundary_spacing))
        t = np.linspace(0, 1, n + 1)[:-1]
        rect.append(a + t[:, None] * (b - a))
    rect = np.vstack(rect)
    drect = channel_sdf_2d(rect, paths, hw)
    # keep rect points off the outline, coarsen far from the channel
    keep = np.abs(drect) > 0.4 * boundary_spacing
    far = drect > 3 * lattice_spacing
    step = max(1, int(round(lattice_spacing / boundary_spacing)))
    keep &= ~far | (np.arange(len(rect)) % step == 0)
    rect = rect[keep]
    # --- graded offsets inside the solid, centre lines inside the channel
    extra = []
    for off, sp in ((0.5 * lattice_spacing, 0.6 * lattice_spacing),):
        for c in find_contours(D, off):
            xy = np.stack([np.interp(c[:, 0], np.arange(len(xs)), xs), np.interp(c[:, 1], np.arange(len(ys)), ys)], 1)
            extra.append(_resample_polyline(xy, sp, np.allclose(xy[0], xy[-1])))
    for c in find_contours(D, -0.5 * hw):
        xy = np.stack([np.interp(c[:, 0], np.arange(len(xs)), xs), np.interp(c[:, 1], np.arange(len(ys)), ys)], 1)
        extra.append(_resample_polyline(xy, 1.2 * boundary_spacing * 2, np.allclose(xy[0], xy[-1])))
    extra = np.vstack(extra)
    dex = channel_sdf_2d(extra, paths, hw)
    inside_rect = (extra[:, 0] > 0.3 * boundary_spacing) & (extra[:, 0] < length - 0.3 * boundary_spacing) & (
        extra[:, 1] > y0 + 0.3 * boundary_spacing) & (extra[:, 1] < y1 - 0.3 * boundary_spacing)
    extra = extra[inside_rect & (np.abs(dex) > 0.3 * boundary_spacing)]
    lat = _hex_lattice(0.0, length, y0, y1, lattice_spacing)
    dl = channel_sdf_2d(lat, paths, hw)
    margin = 0.45 * lattice_spacing
    lat = lat[(dl > 0.5 * lattice_spacing + margin) & (lat[:, 0] > margin) & (lat[:, 0] < length - margin)
              & (lat[:, 1] > y0 + margin) & (lat[:, 1] < y1 - margin)]
    P = np.vstack([outline, rect, extra, lat])
    # deduplicate (deterministic)
    key = np.round(P / (1e-3 * boundary_spacing)).astype(np.int64)
    _, first = np.unique(key, axis=0, return_index=True)
    P = P[np.sort(first)]
    tri = Delaunay(P, qhull_options="Qbb Qc Qz Q12").simplices.astype(np.int64)
    a, b, c = P[tri[:, 0]], P[tri[:, 1]], P[tri[:, 2]]
    area2 = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    tri = tri[np.abs(area2) > 1e-14]
    cen = P[tri].mean(axis=1)
    dv = channel_sdf_2d(P, paths, hw)
    in_channel = channel_sdf_2d(cen, paths, hw) < 0
    tol = 1e-3 * boundary_spacing
    straddle = np.where(in_channel, (dv[tri] > tol).any(axis=1), (dv[tri] < -tol).any(axis=1))
    # --- stack layers
    lid = lid_thickness > 0
    z_floor = -0.5 * channel_depth
    zs = [z_floor - floor_thickness, z_floor]
    zs += list(z_floor + channel_depth * np.arange(1, channel_layers + 1) / channel_layers)
    if lid:
        zs.append(0.5 * channel_depth + lid_thickness)
    n = len(P)
    order = np.argsort(tri, axis=1, kind="stable")
    srt = np.take_along_axis(tri, order, axis=1)
    tets = []
    nlayers = len(zs) - 1
    for k in range(nlayers):
        channel_layer = 1 <= k <= channel_layers
        sel = srt[~in_channel] if channel_layer else srt
        tets += _prism_tets(sel, n, k)
    tets = np.vstack(tets)
    V = np.vstack([np.column_stack([P, np.full(n, z)]) for z in zs])
    vol = tet_volumes(V, tets)
    tets = np.where((vol < 0)[:, None], tets[:, [1, 0, 2, 3]], tets)
    vol = np.abs(vol)
    if np.any(vol <= 1e-18):
        raise RuntimeError("degenerate tetrahedra in the phantom plate mesh")
    used = np.unique(tets)
    remap = np.full(len(V), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    V = V[used]
    tets = remap[tets]
    wall = boundary_faces(tets)
    # lumen faces: vertical walls on the outline, floor/ceiling faces above/below channel triangles
    fv = V[wall]
    fn = np.cross(fv[:, 1] - fv[:, 0], fv[:, 2] - fv[:, 0])
    fn /= np.linalg.norm(fn, axis=1, keepdims=True)
    d2 = channel_sdf_2d(fv.reshape(-1, 3)[:, :2], paths, hw).reshape(-1, 3)
    z = fv[:, :, 2]
    zc = z.mean(axis=1)
    vertical = np.abs(fn[:, 2]) < 1e-6
    in_slab = (zc > z_floor - 1e-9) & (zc < 0.5 * channel_depth + 1e-9)
    side = vertical & (np.abs(d2) < 1e-6).all(axis=1) & in_slab
    cen2 = fv[:, :, :2].mean(axis=1)
    horiz = (np.abs(fn[:, 2]) > 1 - 1e-9) & (
        (np.abs(z - z_floor) < 1e-9).all(axis=1) | (np.abs(z - 0.5 * channel_depth) < 1e-9).all(axis=1))
    bottom_top = horiz & (channel_sdf_2d(cen2, paths, hw) < 0)
    lumen = wall[side | bottom_top]
    return {
        "vertices": V,
        "tets": tets,
        "wall_faces": wall,
        "lumen_faces": lumen,
        "conforming_fraction": float(1.0 - straddle.mean()),
        "z_levels": np.array(zs),
    }

"""Centerline extraction against tubes whose exact centerline is known.

Synthetic tubes are built here, independently of the code under test: a swept tube along a
circular arc (open, or as a closed thick wall with rims), and a Y bifurcation meshed by marching
cubes from the signed distance of a union of capsules (open at the box faces, or closed).
"Inside the lumen" is checked with an exact distance to the analytic centerline, or, for
imported walls, with an independent generalized winding number (Jacobson et al. 2013; solid
angle of Van Oosterom & Strackee 1983) and exact ray casting (Moller & Trumbore 1997).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import trimesh

from magdrake.models.anatomy.centerline_extraction import (
    CSV_COLUMNS,
    centerline_file,
    extract_centerline,
    point_mesh_distance,
    read_centerline_csv,
    shortest_path,
    smooth_and_resample,
    write_centerline_csv,
)
from magdrake.models.anatomy.io import load_surface

REPO = Path(__file__).resolve().parents[1]


def _third_party_dir() -> Path | None:
    env = os.environ.get("MAGDRAKE_SHARED")
    cands = [Path(env) / "anatomies" / "third_party"] if env else []
    cands.append(REPO.parent / "shared" / "anatomies" / "third_party")
    return next((c for c in cands if (c / "arc.stl").is_file()), None)


TP = _third_party_dir()
needs_shared = pytest.mark.skipif(
    TP is None,
    reason="third-party meshes not found: expected ../shared/anatomies/third_party next to the "
    "repository or $MAGDRAKE_SHARED/anatomies/third_party",
)


# ----------------------------------------------------------------------------------------------
# independent geometry
# ----------------------------------------------------------------------------------------------
def swept_arc_tube(rc, r, theta, n_s=120, n_phi=48, thickness=None):
    """Tube of lumen radius r swept along c(t) = rc (cos t, sin t, 0), t in [0, theta].

    Open single surface, or (``thickness``) a closed wall: inner and outer tube joined by rims.
    """
    th = np.linspace(0, theta, n_s)
    ph = np.linspace(0, 2 * np.pi, n_phi, endpoint=False)
    c = np.stack([rc * np.cos(th), rc * np.sin(th), 0 * th], 1)
    nrm = np.stack([np.cos(th), np.sin(th), 0 * th], 1)
    bin_ = np.array([0.0, 0.0, 1.0])

    def ring(rad):
        return (c[:, None, :] + rad * (np.cos(ph)[None, :, None] * nrm[:, None, :]
                                       + np.sin(ph)[None, :, None] * bin_)).reshape(-1, 3)

    def grid_faces(off):
        f = []
        for i in range(n_s - 1):
            for j in range(n_phi):
                a, b = off + i * n_phi + j, off + i * n_phi + (j + 1) % n_phi
                f += [[a, a + n_phi, b], [b, a + n_phi, b + n_phi]]
        return np.array(f)

    if thickness is None:
        return trimesh.Trimesh(ring(r), grid_faces(0), process=False)
    vin, vout = ring(r), ring(r + thickness)
    n = len(vin)
    rims = []
    for i in (0, n_s - 1):
        for j in range(n_phi):
            a, b = i * n_phi + j, i * n_phi + (j + 1) % n_phi
            rims += [[a, b, n + a], [b, n + b, n + a]]
    f = np.vstack([grid_faces(0)[:, ::-1], grid_faces(n), np.array(rims)])
    m = trimesh.Trimesh(np.vstack([vin, vout]), f, process=False)
    trimesh.repair.fix_winding(m)
    if m.volume < 0:
        m.invert()
    assert m.is_watertight and m.is_winding_consistent
    return m


def arc_distance(p, rc, theta):
    ang = np.clip(np.mod(np.arctan2(p[:, 1], p[:, 0]), 2 * np.pi), 0, theta)
    q = np.stack([rc * np.cos(ang), rc * np.sin(ang), 0 * ang], 1)
    d = np.linalg.norm(p - q, axis=1)
    for t in (0.0, theta):
        d = np.minimum(d, np.linalg.norm(p - [rc * np.cos(t), rc * np.sin(t), 0], axis=1))
    return d


def seg_distance(p, a, b):
    ab = b - a
    t = np.clip(((p - a) @ ab) / (ab @ ab), 0, 1)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def y_bifurcation(r=0.004, length=0.04, half_angle_deg=35.0, closed=False):
    """Union of three capsules of radius r from J = 0 to the ends; marching-cubes surface.

    ``closed=False``: the box cuts the three tubes (open ends); ``closed=True``: it encloses them.
    """
    from skimage.measure import marching_cubes

    a = np.radians(half_angle_deg)
    ends = [np.array([0, 0, -length]), np.array([length * np.sin(a), 0, length * np.cos(a)]),
            np.array([-length * np.sin(a), 0, length * np.cos(a)])]
    h = r / 10
    lo = np.array([-length * np.sin(a) - 2 * r, -2 * r, -length + 3 * h])
    hi = np.array([length * np.sin(a) + 2 * r, 2 * r, length * np.cos(a) - 3 * h])
    if closed:
        lo, hi = lo - [0, 0, 2 * r], hi + [0, 0, 2 * r]
    axes = [np.arange(lo[k], hi[k] + h, h) for k in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    sdf = np.min([seg_distance(grid, np.zeros(3), e) for e in ends], axis=0) - r
    verts, faces, _, _ = marching_cubes(sdf.reshape([len(x) for x in axes]), 0.0, spacing=(h, h, h))
    return trimesh.Trimesh(verts + lo, faces, process=True), ends


def winding_number(points, mesh):
    """Generalized winding number: sum of signed solid angles of the triangles / 4 pi."""
    tri = np.asarray(mesh.triangles)
    out = np.zeros(len(points))
    for s in range(0, len(points), 200):
        p = points[s:s + 200]
        a, b, c = (tri[None, :, k, :] - p[:, None, :] for k in range(3))
        la, lb, lc = (np.linalg.norm(x, axis=2) for x in (a, b, c))
        num = np.einsum("ijk,ijk->ij", a, np.cross(b, c))
        den = (la * lb * lc + np.einsum("ijk,ijk->ij", a, b) * lc
               + np.einsum("ijk,ijk->ij", b, c) * la + np.einsum("ijk,ijk->ij", c, a) * lb)
        out[s:s + 200] = 2 * np.arctan2(num, den).sum(axis=1) / (4 * np.pi)
    return out


DIRS26 = np.array([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)
                   if (i, j, k) != (0, 0, 0)], dtype=float)
DIRS26 /= np.linalg.norm(DIRS26, axis=1, keepdims=True)


def escaping_rays(points, mesh):
    """Number of the 26 lattice directions whose ray from each point hits no triangle."""
    tri = np.asarray(mesh.triangles)
    a, e1, e2 = tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    out = np.zeros(len(points), dtype=int)
    for i, p in enumerate(points):
        d = DIRS26[:, None, :]
        pv = np.cross(d, e2[None])
        det = np.einsum("rfk,fk->rf", pv, e1)
        with np.errstate(divide="ignore", invalid="ignore"):
            tv = p - a
            u = np.einsum("fk,rfk->rf", tv, pv) / det
            qv = np.cross(tv, e1)
            v = np.einsum("rk,fk->rf", DIRS26, qv) / det
            t = np.einsum("fk,fk->f", e2, qv)[None] / det
            hit = (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
        out[i] = int((~hit.any(axis=1)).sum())
    return out


def assert_inside_wall_lumen(points, wall, *, deep=None):
    """Lumen of a closed thick wall: outside the wall solid, and enclosed by it (at most 9 of 26
    rays escape, i.e. about a hemisphere at an open end; at most 3 for ``deep`` points)."""
    w = winding_number(points, wall)
    assert np.all(np.abs(w) < 0.5), f"{int((np.abs(w) >= 0.5).sum())} points inside the wall solid"
    esc = escaping_rays(points, wall)
    assert esc.max() <= 9, f"a point sees out along {esc.max()} of 26 directions"
    if deep is not None and deep.any():
        assert esc[deep].max() <= 3


# ----------------------------------------------------------------------------------------------
# synthetic tubes
# ----------------------------------------------------------------------------------------------
RC, R, THETA = 0.05, 0.008, np.pi


@pytest.mark.parametrize("thickness", [None, 0.002])
def test_bent_tube_centerline(thickness):
    tube = swept_arc_tube(RC, R, THETA, thickness=thickness)
    g = extract_centerline(tube)
    assert g.lumen_mode == ("capped" if thickness is None else "cavity")
    assert g.is_connected() and len(g.ends) == 2 and len(g.junctions) == 0
    p, rad, _ = g.points()
    dev = arc_distance(p, RC, THETA)
    assert dev.mean() <= 0.10 * R
    assert np.all(dev < R)  # every point inside the lumen
    # the exact inscribed radius of the 48-gon tube is R cos(pi/48)
    assert np.all(np.abs(rad / (R * np.cos(np.pi / 48)) - 1) <= 0.15)
    ends = g.nodes[g.ends]
    exact = np.array([[RC, 0, 0], [-RC, 0, 0]])
    gap = np.min(np.linalg.norm(ends[:, None] - exact[None], axis=2), axis=1)
    # open ends are reached exactly; the cavity lumen stops short of the rim plane
    assert np.all(gap <= (1e-9 + 0.02 * R if thickness is None else 1.5 * R))
    length = np.linalg.norm(np.diff(g.branches[0], axis=0), axis=1).sum()
    assert length == pytest.approx(RC * THETA, rel=(0.01 if thickness is None else 0.08))


@pytest.mark.parametrize("closed", [False, True])
def test_y_bifurcation_centerline(closed):
    r = 0.004
    mesh, ends = y_bifurcation(r=r, closed=closed)
    g = extract_centerline(mesh)
    assert g.lumen_mode == ("inside" if closed else "capped")
    assert g.is_connected() and len(g.ends) == 3 and len(g.junctions) == 1
    p, rad, _ = g.points()
    dev = np.min([seg_distance(p, np.zeros(3), e) for e in ends], axis=0)
    assert dev.mean() <= 0.10 * r
    assert np.all(dev < r)
    # radius: within 15 % away from the junction region (where the lumen is wider than r)
    far = np.linalg.norm(p, axis=1) > 2 * r
    if closed:  # capped ends: the cap is a wall there
        far &= np.min([np.linalg.norm(p - e, axis=1) for e in ends], axis=0) > 2 * r
    assert np.all(np.abs(rad[far] / r - 1) <= 0.15)
    assert np.linalg.norm(g.nodes[g.junctions[0]]) <= r
    # path from the trunk end to one daughter end runs along the two segments
    start, goal = ends[0], ends[1]
    path = shortest_path(g, start, goal)
    assert np.linalg.norm(path[0] - start) < 2.5 * r and np.linalg.norm(path[-1] - goal) < 2.5 * r
    steps = np.linalg.norm(np.diff(path, axis=0), axis=1)
    assert steps.max() < 0.5 * r  # continuous
    exact_len = np.linalg.norm(start) + np.linalg.norm(goal)
    assert steps.sum() == pytest.approx(exact_len, rel=0.12)
    assert np.all(np.min([seg_distance(path, np.zeros(3), e) for e in ends], axis=0) < r)


def test_point_mesh_distance_against_a_box():
    box = trimesh.creation.box(extents=(0.02, 0.04, 0.06))
    rng = np.random.default_rng(3)
    p = rng.uniform(-0.05, 0.05, (400, 3))
    half = np.array([0.01, 0.02, 0.03])
    q = np.abs(p) - half
    exact = np.where(np.all(q <= 0, axis=1), -q.max(axis=1),
                     np.linalg.norm(np.maximum(q, 0), axis=1))
    np.testing.assert_allclose(point_mesh_distance(p, box.vertices, box.faces), exact, atol=1e-12)


def test_smooth_and_resample_circle():
    rng = np.random.default_rng(0)
    t = np.linspace(0, np.pi, 200)
    rc = 0.05
    noisy = np.stack([rc * np.cos(t), rc * np.sin(t), 0 * t], 1) + rng.normal(0, 2e-4, (200, 3))
    out = smooth_and_resample(noisy, 0.002, tolerance=3e-4)
    steps = np.linalg.norm(np.diff(out, axis=0), axis=1)
    assert np.all(np.abs(steps / steps.mean() - 1) < 0.02)
    assert abs(steps.mean() - 0.002) < 0.002 / len(steps) + 1e-5
    assert np.abs(np.hypot(out[:, 0], out[:, 1]) - rc).max() < 4e-4  # denoised: < 2 sigma
    assert np.abs(out[:, 2]).max() < 4e-4
    with pytest.raises(ValueError, match="spacing"):
        smooth_and_resample(noisy, -1.0)


def test_csv_round_trip_and_centerline_file(tmp_path):
    tube = swept_arc_tube(RC, R, THETA)
    stl = tmp_path / "tube.stl"
    tube.export(stl)
    out = tmp_path / "tube_centerline.csv"
    g = centerline_file(stl, out)
    assert out.read_text().splitlines()[0] == ",".join(CSV_COLUMNS)
    pts, rad, bid = read_centerline_csv(out)
    p, r, b = g.points()
    np.testing.assert_allclose(pts, p, atol=1e-9)
    np.testing.assert_allclose(rad, r, atol=1e-9)
    np.testing.assert_array_equal(bid, b)
    assert "2 ends" in g.summary()
    write_centerline_csv(tmp_path / "again.csv", g)
    assert (tmp_path / "again.csv").read_text() == out.read_text()


# ----------------------------------------------------------------------------------------------
# imported third-party wall
# ----------------------------------------------------------------------------------------------
def _sharp_loops(mesh, angle_deg=75.0):
    """Centroids and diameters of closed chains of sharp edges (rims at the vessel ends)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    e = mesh.face_adjacency_edges[np.degrees(mesh.face_adjacency_angles) > angle_deg]
    n = len(mesh.vertices)
    g = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    _, lab = connected_components(g, directed=False)
    used = np.unique(e)
    out = []
    for c in np.unique(lab[used]):
        vid = used[lab[used] == c]
        if len(vid) >= 6:
            pts = mesh.vertices[vid]
            ctr = pts.mean(0)
            out.append((ctr, 2 * np.linalg.norm(pts - ctr, axis=1).mean()))
    return out


@needs_shared
def test_arc_wall_centerline_reaches_the_six_ends_and_stays_in_the_lumen():
    wall = load_surface(TP / "arc.stl", scale=0.013)
    g = extract_centerline(wall)
    assert g.lumen_mode == "cavity" and g.is_connected()
    assert len(g.ends) == 6 and len(g.junctions) == 4
    # ends match the six rims (pairs of inner/outer sharp loops), one end per rim
    loops = _sharp_loops(wall)
    rims = []
    for ctr, dia in sorted(loops, key=lambda x: -x[1]):
        if all(np.linalg.norm(ctr - c) > max(d, dia) for c, d in rims):
            rims.append((ctr, dia))
    assert len(rims) == 6
    matched = set()
    for e in g.nodes[g.ends]:
        k = int(np.argmin([np.linalg.norm(e - c) for c, _ in rims]))
        assert np.linalg.norm(e - rims[k][0]) < rims[k][1]
        matched.add(k)
    assert len(matched) == 6
    p, rad, _ = g.points()
    assert np.all(rad > 0)
    sub, rsub = p[::4], rad[::4]
    end_dist = np.min(np.linalg.norm(sub[:, None] - g.nodes[g.ends][None], axis=2), axis=1)
    assert_inside_wall_lumen(sub, wall, deep=end_dist > 3 * rsub)
    # a path from the descending aorta to the farthest supra-aortic end
    ends = g.nodes[g.ends]
    lo = ends[np.argmin(ends[:, 2])]
    far = ends[np.argmax(np.linalg.norm(ends - lo, axis=1))]
    path = shortest_path(g, lo, far)
    assert np.allclose(path[0], lo) and np.allclose(path[-1], far)
    assert np.linalg.norm(np.diff(path, axis=0), axis=1).max() < 3 * g.voxel_size_m
    assert_inside_wall_lumen(path[::5], wall)


# ----------------------------------------------------------------------------------------------
# procedural anatomies with exact centerlines (written by magdrake.models.anatomy.procedural)
# ----------------------------------------------------------------------------------------------
def _polyline_deviation(p, exact, exact_r, exact_b):
    """Distance from each point to the nearest exact polyline segment and the exact radius there."""
    best = np.full(len(p), np.inf)
    r_at = np.zeros(len(p))
    for b in np.unique(exact_b):
        q, rq = exact[exact_b == b], exact_r[exact_b == b]
        a, ab = q[:-1], np.diff(q, axis=0)
        ab2 = np.maximum(np.einsum("sk,sk->s", ab, ab), 1e-30)
        t = np.clip(np.einsum("psk,sk->ps", p[:, None] - a[None], ab) / ab2, 0, 1)
        d = np.linalg.norm(p[:, None] - (a[None] + t[..., None] * ab[None]), axis=2)
        k = d.argmin(1)
        dm = d[np.arange(len(p)), k]
        tk = t[np.arange(len(p)), k]
        better = dm < best
        best[better] = dm[better]
        r_at[better] = (rq[:-1][k] * (1 - tk) + rq[1:][k] * tk)[better]
    return best, r_at


PROCEDURAL = [pytest.param("aortic_arch"), pytest.param("stomach"),
              pytest.param("vascular_phantom", marks=pytest.mark.slow),
              pytest.param("bronchial_tree", marks=pytest.mark.slow)]


@pytest.mark.parametrize("name", PROCEDURAL)
def test_procedural_anatomy_centerline_matches_exact(name):
    wall_stl = REPO / "anatomies" / f"{name}_wall.stl"
    exact_csv = REPO / "anatomies" / f"{name}_centerline.csv"
    if not (wall_stl.is_file() and exact_csv.is_file()):
        pytest.skip(f"procedural anatomy files for {name} not generated")
    wall = load_surface(wall_stl)
    g = extract_centerline(wall)
    exact, exact_r, exact_b = read_centerline_csv(exact_csv)
    p, rad, bid = g.points()
    dev, r_loc = _polyline_deviation(p, exact, exact_r, exact_b)
    assert g.is_connected()
    assert (dev / r_loc).mean() <= 0.10
    # every exact centerline point is within one radius of the extracted centerline
    back, _ = _polyline_deviation(exact, p, rad, bid)
    assert np.mean(back < exact_r) >= (0.9 if name == "stomach" else 0.98)
    step = max(1, len(p) // 60)
    assert_inside_wall_lumen(p[::step], wall)

"""Spur pruning and wall clearance of extracted centerlines, on meshes made here.

The meshes are built in this file, independently of the code under test: noisy and bumpy
swept tubes (open), a thin-walled closed tube, and a bumpy Y bifurcation meshed by marching
cubes from the signed distance of a union of capsules, with blind pockets (spurs) planted in
its trunk. Distances to the wall are checked with trimesh's closest point on each triangle
(``trimesh.triangles.closest_point``, brute force over all faces), not with magdrake's own
distance, and against the known lumen radius of each mesh.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from magdrake.models.anatomy.centerline_extraction import extract_centerline
from magdrake.models.anatomy.centerline_pruning import (
    PruneReport,
    mesh_radius_floor,
    prune_centerline,
)


# ----------------------------------------------------------------------------------------------
# independent geometry
# ----------------------------------------------------------------------------------------------
def brute_distance(points, mesh, chunk=40):
    """Unsigned distance from each point to the mesh: min over all faces of trimesh's
    closest point on a triangle."""
    tri = np.asarray(mesh.triangles)
    out = np.empty(len(points))
    for s in range(0, len(points), chunk):
        p = points[s:s + chunk]
        tt = np.tile(tri, (len(p), 1, 1))
        pp = np.repeat(p, len(tri), axis=0)
        c = trimesh.triangles.closest_point(tt, pp)
        out[s:s + chunk] = np.linalg.norm(c - pp, axis=1).reshape(len(p), len(tri)).min(axis=1)
    return out


def swept_tube(length, radius_fn, n_s=50, n_phi=28, noise=0.0, seed=0, thickness=None):
    """Tube along z in [0, length] with wall radius radius_fn(z, phi) plus uniform radial noise
    of +-noise (m); open, or (``thickness``) a closed wall with rims."""
    rng = np.random.default_rng(seed)
    z = np.linspace(0, length, n_s)
    ph = np.linspace(0, 2 * np.pi, n_phi, endpoint=False)
    zz, pp = np.meshgrid(z, ph, indexing="ij")

    def ring(extra):
        r = radius_fn(zz, pp) + extra + rng.uniform(-noise, noise, zz.shape)
        return np.stack([r * np.cos(pp), r * np.sin(pp), zz], -1).reshape(-1, 3)

    def faces(off):
        f = []
        for i in range(n_s - 1):
            for j in range(n_phi):
                a, b = off + i * n_phi + j, off + i * n_phi + (j + 1) % n_phi
                f += [[a, a + n_phi, b], [b, a + n_phi, b + n_phi]]
        return np.array(f)

    if thickness is None:
        return trimesh.Trimesh(ring(0.0), faces(0), process=False)
    vin, vout = ring(0.0), ring(thickness)
    n = len(vin)
    rims = []
    for i in (0, n_s - 1):
        for j in range(n_phi):
            a, b = i * n_phi + j, i * n_phi + (j + 1) % n_phi
            rims += [[a, b, n + a], [b, n + b, n + a]]
    m = trimesh.Trimesh(np.vstack([vin, vout]),
                        np.vstack([faces(0)[:, ::-1], faces(n), np.array(rims)]), process=False)
    trimesh.repair.fix_winding(m)
    if m.volume < 0:
        m.invert()
    assert m.is_watertight
    return m


def seg_distance(p, a, b):
    ab = b - a
    t = np.clip(((p - a) @ ab) / (ab @ ab), 0, 1)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def bumpy_tree(r=0.004, length=0.036, pockets=(), bump=0.08, h_frac=0.125):
    """Y bifurcation of capsules of radius r (trunk along -z from the junction at 0) whose
    surface is r (1 + bump sin sin sin); ``pockets``: (z, direction, radius, depth) blind
    tubes from the trunk axis at height z out to ``depth`` from the axis. Open at the box."""
    from skimage.measure import marching_cubes

    a = np.radians(35.0)
    ends = [np.array([0, 0, -length]), np.array([length * np.sin(a), 0, length * np.cos(a)]),
            np.array([-length * np.sin(a), 0, length * np.cos(a)])]
    h = r * h_frac
    lo = np.array([-length * np.sin(a) - 3 * r, -3.2 * r, -length + 3 * h])
    hi = np.array([length * np.sin(a) + 3 * r, 3.2 * r, length * np.cos(a) - 3 * h])
    axes = [np.arange(lo[k], hi[k] + h, h) for k in range(3)]
    g = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    k = 2 * np.pi / (2.3 * r)
    wob = 1 + bump * np.sin(k * g[:, 0]) * np.sin(k * g[:, 1] + 1) * np.sin(k * g[:, 2] + 2)
    sdf = np.min([seg_distance(g, np.zeros(3), e) for e in ends], axis=0) - r * wob
    for z, d, rp, depth in pockets:
        c0 = np.array([0, 0, z], float)
        c1 = c0 + depth * np.asarray(d, float) / np.linalg.norm(d)
        sdf = np.minimum(sdf, seg_distance(g, c0, c1) - rp)
    verts, faces, _, _ = marching_cubes(sdf.reshape([len(x) for x in axes]), 0.0,
                                        spacing=(h, h, h))
    return trimesh.Trimesh(verts + lo, faces, process=True), ends


def check_clearance(g, mesh, r_known, floor_extra=0.0):
    """Every centerline point (junction nodes aside) at >= r_known / 4 from the wall (exact,
    brute-force distance), and every reported radius above the floor."""
    p, rad, _ = g.points()
    d = brute_distance(p, mesh)
    np.testing.assert_allclose(rad, d, rtol=1e-6, atol=1e-9)  # reported radius = wall distance
    assert d.min() >= 0.25 * r_known, f"a point is {d.min() * 1e3:.3g} mm from the wall"
    assert rad.min() >= g.info["pruning"]["radius_floor_m"] + floor_extra
    return d


# ----------------------------------------------------------------------------------------------
# the pruning step alone, on a hand-made graph in a straight tube
# ----------------------------------------------------------------------------------------------
def test_prune_centerline_removes_a_spur_and_pushes_points_off_the_wall():
    R, L = 0.003, 0.03
    tube = swept_tube(L, lambda z, p: R + 0 * z, n_s=20, n_phi=40)

    def dist(q):
        return brute_distance(np.atleast_2d(q), tube)

    zs = np.linspace(0.004, 0.014, 21)
    trunk = np.column_stack([0 * zs, 0 * zs, zs])
    cont = np.column_stack([0 * zs, 0 * zs, zs + 0.012])
    cont[0] = trunk[-1]
    cont[10, 0] = 0.95 * R  # one point next to the wall (0.05 R away)
    spur = np.array([trunk[-1], [0.5 * R, 0, 0.014], [0.93 * R, 0, 0.014]])  # into the wall
    nodes = np.array([trunk[0], trunk[-1], cont[-1], spur[-1]])
    branches, radii, bn, new_nodes, node_r, rep = prune_centerline(
        [trunk, cont, spur], np.array([[0, 1], [1, 2], [1, 3]]), nodes, dist,
        radius_floor=0.1 * R)
    assert isinstance(rep, PruneReport)
    assert len(rep.spurs) == 1
    assert rep.spurs[0]["length_m"] == pytest.approx(0.93 * R, rel=1e-9)
    assert rep.spurs[0]["junction_radius_m"] == pytest.approx(R * np.cos(np.pi / 40), rel=0.02)
    assert len(branches) == 1 and len(new_nodes) == 2  # trunk and continuation merged
    p = branches[0]
    off_axis = np.linalg.norm(p[:, :2], axis=1)
    assert R - off_axis.max() >= 0.25 * R * np.cos(np.pi / 40) * 0.99  # analytic clearance
    assert rep.points_moved + rep.points_removed >= 1
    np.testing.assert_allclose(radii[0], dist(p))
    assert np.linalg.norm(p[0] - trunk[0]) < 1e-12 and np.linalg.norm(p[-1] - cont[-1]) < 1e-12
    # a side branch longer than 3 junction radii is kept
    long_side = np.column_stack([np.linspace(0, 0.9 * R, 5), 0 * np.ones(5), 0.014 + 0 * np.ones(5)])
    long_side[:, 2] = np.linspace(0.014, 0.014 + 4 * R, 5)  # along the tube: length > 3 R
    long_side[:, 0] = 0
    nodes2 = np.array([trunk[0], trunk[-1], cont[-1], long_side[-1]])
    b2, *_, rep2 = prune_centerline([trunk, cont, long_side], np.array([[0, 1], [1, 2], [1, 3]]),
                                    nodes2, dist, radius_floor=0.1 * R)
    assert len(rep2.spurs) == 0 and len(b2) == 3


def test_prune_centerline_rejects_bad_settings():
    with pytest.raises(ValueError, match="wall_fraction"):
        prune_centerline([np.zeros((2, 3))], np.array([[0, 1]]), np.zeros((2, 3)),
                         lambda q: np.ones(len(q)), radius_floor=0.0, wall_fraction=1.5)


def test_mesh_radius_floor_follows_mesh_and_voxel_size():
    tube = swept_tube(0.03, lambda z, p: 0.003 + 0 * z, n_s=20, n_phi=40)
    edge = 2 * np.pi * 0.003 / 40  # circumferential edge (the shortest of each triangle)
    assert mesh_radius_floor(tube.vertices, tube.faces, 1e-5) == pytest.approx(edge / 4, rel=0.02)
    assert mesh_radius_floor(tube.vertices, tube.faces, 1e-3) == pytest.approx(5e-4)


# ----------------------------------------------------------------------------------------------
# extraction end to end
# ----------------------------------------------------------------------------------------------
R0 = 0.003


@pytest.mark.parametrize("kind", ["noisy", "bumpy", "thin_wall"])
def test_tube_centerlines_keep_off_the_wall(kind):
    if kind == "noisy":
        mesh = swept_tube(0.03, lambda z, p: R0 + 0 * z, noise=0.08 * R0, seed=1)
        r_min = 0.92 * R0
    elif kind == "bumpy":
        mesh = swept_tube(0.03, lambda z, p: R0 * (1 + 0.15 * np.sin(2 * np.pi * z / 0.006)
                                                   * np.cos(3 * p)), n_s=70, n_phi=36)
        r_min = 0.85 * R0
    else:  # thin closed wall (5 % of the radius) with a little noise
        mesh = swept_tube(0.03, lambda z, p: R0 + 0 * z, noise=0.02 * R0, seed=2,
                          thickness=0.05 * R0)
        r_min = 0.98 * R0
    g = extract_centerline(mesh)
    assert g.is_connected() and len(g.ends) == 2 and len(g.junctions) == 0
    d = check_clearance(g, mesh, r_min)
    p, _, _ = g.points()
    assert np.median(np.linalg.norm(p[:, :2], axis=1)) < 0.15 * R0  # on the axis
    assert "pruned" in g.summary()


def test_tree_with_planted_spurs():
    r = 0.004
    pockets = [(-0.012, (1, 0, 0), 0.35 * r, 2.4 * r), (-0.024, (0, 1, 0), 0.35 * r, 2.4 * r),
               (-0.018, (-1, 1, 0), 0.3 * r, 2.2 * r)]
    mesh, ends = bumpy_tree(r=r, pockets=pockets)
    raw = extract_centerline(mesh, final_spur_factor=0.0, wall_fraction=0.0, radius_floor=0.0)
    g = extract_centerline(mesh)
    # the planted pockets give the unpruned centerline extra ends
    assert len(raw.ends) > 3
    assert g.is_connected() and len(g.ends) == 3 and len(g.junctions) == 1
    assert g.info["pruning"]["spurs_removed"] >= len(raw.ends) - 3
    for s in g.info["pruning"]["spurs"]:
        assert s["length_m"] < 3.0 * s["junction_radius_m"] or s["reason"].startswith("below")
    check_clearance(g, mesh, 0.92 * r)
    p, _, _ = g.points()
    dev = np.min([seg_distance(p, np.zeros(3), e) for e in ends], axis=0)
    assert np.median(dev) < 0.15 * r


def test_cli_prints_and_writes_what_was_pruned(tmp_path, capsys):
    import json

    from magdrake.cli import main

    mesh = swept_tube(0.03, lambda z, p: R0 * (1 + 0.15 * np.sin(2 * np.pi * z / 0.006) * np.cos(3 * p)),
                      n_s=70, n_phi=36)
    src = tmp_path / "tube.stl"
    mesh.export(src)
    code = main(["anatomy", "centerline", str(src), "--out", str(tmp_path / "c.csv"),
                 "--report", str(tmp_path / "pruned.json")])
    out = capsys.readouterr().out
    assert code == 0
    assert "pruned" in out and "radius floor" in out
    rep = json.loads((tmp_path / "pruned.json").read_text())
    assert set(rep) >= {"spurs_removed", "spurs", "points_moved", "points_removed", "radius_floor_m"}
    assert rep["spurs_removed"] == len(rep["spurs"])
    assert rep["radius_floor_m"] > 0

"""Tests of the procedural anatomies (magdrake.models.anatomy.procedural).

Geometry is checked against independent references computed here: exact
point-to-triangle distances (Ericson, *Real-Time Collision Detection*, 5.1.5),
the generalized winding number (solid angles, Van Oosterom & Strackee 1983)
for inside/outside, signed volumes, and the anatomical parameters themselves
(radius of every centerline point, target deflection angles).
"""

from __future__ import annotations

import dataclasses
import filecmp
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from magdrake.models.anatomy import procedural as P

NAMES = P.ANATOMY_NAMES
ROOT = Path(__file__).resolve().parents[1]
ANAT_DIR = ROOT / "anatomies"


@pytest.fixture(scope="module")
def bundled():
    return {n: P.load_bundled_anatomy(n) for n in NAMES}


# ----------------------------------------------------------------------------- references
def _closest_on_triangles(p, a, b, c):
    """Closest points on triangles (a,b,c) (M,3) to points p (M,3) (Ericson 5.1.5)."""
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = np.einsum("ij,ij->i", ab, ap), np.einsum("ij,ij->i", ac, ap)
    bp = p - b
    d3, d4 = np.einsum("ij,ij->i", ab, bp), np.einsum("ij,ij->i", ac, bp)
    cp = p - c
    d5, d6 = np.einsum("ij,ij->i", ab, cp), np.einsum("ij,ij->i", ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    denom = va + vb + vc
    with np.errstate(divide="ignore", invalid="ignore"):
        v = vb / denom
        w = vc / denom
        res = a + ab * v[:, None] + ac * w[:, None]
        # edge regions
        t_ab = d1 / (d1 - d3)
        e_ab = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
        res = np.where(e_ab[:, None], a + t_ab[:, None] * ab, res)
        t_ac = d2 / (d2 - d6)
        e_ac = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
        res = np.where(e_ac[:, None], a + t_ac[:, None] * ac, res)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        e_bc = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)
        res = np.where(e_bc[:, None], b + t_bc[:, None] * (c - b), res)
    res = np.where(((d1 <= 0) & (d2 <= 0))[:, None], a, res)
    res = np.where(((d3 >= 0) & (d4 <= d3))[:, None], b, res)
    res = np.where(((d6 >= 0) & (d5 <= d6))[:, None], c, res)
    return res


def surface_distance(points, V, F):
    """Exact unsigned distance from points (N,3) to the triangle mesh (V, F)."""
    tri = V[F]
    cen = tri.mean(axis=1)
    emax = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max()
    dv, _ = cKDTree(V).query(points)
    ctree = cKDTree(cen)
    out = np.empty(len(points))
    for i, (p, r) in enumerate(zip(points, dv)):
        cand = np.array(ctree.query_ball_point(p, r + emax), dtype=np.int64)
        t = tri[cand]
        q = _closest_on_triangles(np.broadcast_to(p, (len(cand), 3)), t[:, 0], t[:, 1], t[:, 2])
        out[i] = np.linalg.norm(q - p, axis=1).min()
    return out


def winding_number(points, V, F, chunk=200):
    """Generalized winding number of a closed, outward-oriented mesh at points (N,3)."""
    tri = V[F]
    out = np.empty(len(points))
    for s in range(0, len(points), chunk):
        p = points[s: s + chunk, None, None, :]
        r = tri[None] - p  # (n, M, 3, 3)
        a, b, c = r[:, :, 0], r[:, :, 1], r[:, :, 2]
        la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
        num = np.einsum("nmi,nmi->nm", a, np.cross(b, c))
        den = la * lb * lc + np.einsum("nmi,nmi->nm", a, b) * lc + np.einsum("nmi,nmi->nm", b, c) * la \
            + np.einsum("nmi,nmi->nm", c, a) * lb
        out[s: s + chunk] = (2 * np.arctan2(num, den)).sum(axis=1) / (4 * np.pi)
    return out


def boundary_loops(F):
    e = np.sort(np.vstack([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    u, cnt = np.unique(e, axis=0, return_counts=True)
    be = u[cnt == 1]
    import trimesh

    return [np.array(c) for c in trimesh.graph.connected_components(be, nodes=np.unique(be))], be


def closed_lumen(a):
    """Lumen surface capped by a fan per opening, oriented with outward normals."""
    V, F = a.lumen_vertices, a.lumen_faces[:, ::-1]  # lumen normals point inwards: flip
    loops, be = boundary_loops(F)
    # directed boundary edges of the (flipped) mesh
    directed = np.vstack([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    key = {tuple(sorted(e)) for e in map(tuple, be)}
    bdir = [e for e in map(tuple, directed) if tuple(sorted(e)) in key]
    Vs, Fs = [V], [F]
    n = len(V)
    for loop in loops:
        ls = set(loop.tolist())
        edges = np.array([e for e in bdir if e[0] in ls])
        c = V[loop].mean(axis=0)
        Vs.append(c[None])
        # reverse the directed edge so the cap continues the orientation
        Fs.append(np.column_stack([edges[:, 1], edges[:, 0], np.full(len(edges), n)]))
        n += 1
    return np.vstack(Vs), np.vstack(Fs)


def signed_volume(V, F):
    t = V[F]
    return np.einsum("ij,ij->i", np.cross(t[:, 0], t[:, 1]), t[:, 2]).sum() / 6.0


def edge_counts(F):
    e = np.sort(np.vstack([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    return np.unique(e, axis=0, return_counts=True)[1]


def directed_edges_unique(F):
    d = np.vstack([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    return len(np.unique(d, axis=0)) == len(d)


# ----------------------------------------------------------------------------- files
def test_committed_files_exist_and_are_small():
    total = 0
    for n in NAMES:
        for suffix in ("_wall.stl", "_wall.obj", "_lumen.obj", "_tissue.vtk", "_centerline.csv", "_meta.json"):
            f = ANAT_DIR / f"{n}{suffix}"
            assert f.is_file(), f
            assert f.stat().st_size < 3.0e6, (f, f.stat().st_size)
            total += f.stat().st_size
    assert total < 15e6


def test_stl_matches_obj_wall(bundled):
    import trimesh

    for n in NAMES:
        m = trimesh.load(ANAT_DIR / f"{n}_wall.stl", force="mesh")
        a = bundled[n]
        assert len(m.faces) == len(a.wall_faces)
        assert m.is_watertight and m.is_winding_consistent
        assert m.volume == pytest.approx(signed_volume(a.wall_vertices, a.wall_faces), rel=1e-4)


# ----------------------------------------------------------------------------- surfaces and volume
@pytest.mark.parametrize("name", NAMES)
def test_wall_watertight_oriented_positive_volume(bundled, name):
    a = bundled[name]
    F = a.wall_faces
    assert np.all(edge_counts(F) == 2)  # closed 2-manifold edges
    assert directed_edges_unique(F)  # consistent orientation
    assert signed_volume(a.wall_vertices, F) > 0  # outward normals
    # Euler characteristic of a closed surface is even
    nv, nf = len(np.unique(F)), len(F)
    ne = len(edge_counts(F))
    assert (nv - ne + nf) % 2 == 0


@pytest.mark.parametrize("name", NAMES)
def test_tet_volume_positive_with_interior_vertices(bundled, name):
    a = bundled[name]
    V, T = a.tet_vertices, a.tets
    d = V[T]
    vol = np.einsum("ij,ij->i", np.cross(d[:, 1] - d[:, 0], d[:, 2] - d[:, 0]), d[:, 3] - d[:, 0]) / 6
    assert np.all(vol > 0)
    # boundary faces (used once) are exactly the wall surface
    local = np.array([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]])
    faces = np.sort(T[:, local].reshape(-1, 3), axis=1)
    u, cnt = np.unique(faces, axis=0, return_counts=True)
    assert cnt.max() == 2
    bnd = u[cnt == 1]
    assert len(bnd) == len(a.wall_faces)
    interior = np.setdiff1d(np.arange(len(V)), np.unique(bnd))
    assert len(interior) > 0.1 * len(V)
    # the tet volume equals the wall solid's volume (divergence theorem)
    assert vol.sum() == pytest.approx(signed_volume(a.wall_vertices, a.wall_faces), rel=1e-6)


@pytest.mark.parametrize("name", NAMES)
def test_lumen_normals_point_into_lumen(bundled, name):
    a = bundled[name]
    V, F = a.lumen_vertices, a.lumen_faces
    t = V[F]
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    cen = t.mean(axis=1)
    cl = a.centerline_table()[:, :3]
    _, j = cKDTree(cl).query(cen)
    towards = np.einsum("ij,ij->i", n, cl[j] - cen)
    assert np.mean(towards > 0) > 0.97
    assert directed_edges_unique(F)


# ----------------------------------------------------------------------------- centerline
def _junction_excluded(a, pts, ids, radii):
    """Points whose inscribed sphere (plus the blend radius) reaches another branch's tube.

    Away from such points the lumen near a centerline point is that branch's
    own canal surface, so the distance to the wall must equal the radius.
    """
    blend = a.params.get("blend", 0.0)
    ex = np.zeros(len(pts), dtype=bool)
    for b in a.branches:
        d = np.min(np.linalg.norm(pts[:, None, :] - b.points[None], axis=2) - b.radii[None], axis=1)
        ex |= (ids != b.id) & (d < radii + blend)
    return ex


@pytest.mark.parametrize("name", NAMES)
def test_centerline_inside_lumen_at_its_radius(bundled, name):
    """|dist(point, lumen) - r| <= tol(r) away from junctions; dist >= r - tol(r) everywhere.

    A tube of radius r approximated by a polyhedron whose vertices lie on it
    and whose edges are at most l long is inside the tube by at most the
    chord sagitta l^2 / (8 r).  The remesher splits edges longer than 4/3 of
    the target length e, so l <= 4 e / 3; marching cubes on the exact signed
    distance adds < 0.1 h (grid spacing h).  tol(r) = max(0.05 r,
    (4 e / 3)^2 / (8 r) + 0.1 h): 5 % of r for the large vessels, ~13 % for the
    4.5 mm segmental bronchi (e = 1.6 mm).
    """
    a = bundled[name]
    tab = a.centerline_table()
    pts, r = tab[::3, :3], tab[::3, 3]
    d = surface_distance(pts, a.lumen_vertices, a.lumen_faces)
    ex = _junction_excluded(a, pts, tab[::3, 4].astype(int), r)
    assert (~ex).sum() > 0.4 * len(pts)
    e = a.params.get("edge_length", a.params.get("boundary_spacing"))
    h = a.params.get("grid_spacing", 0.0)
    tol = np.maximum(0.05 * r, (4 * e / 3) ** 2 / (8 * r) + 0.1 * h)
    err = np.abs(d - r)
    assert np.all(err[~ex] <= tol[~ex]), (np.max(err[~ex] / tol[~ex]), pts[~ex][np.argmax(err[~ex] / tol[~ex])])
    assert np.all(d >= r - tol)
    Vc, Fc = closed_lumen(a)
    assert np.all(edge_counts(Fc) == 2)
    centers = np.array([o["center"] for o in a.info["openings"]])
    on_opening = cKDTree(centers).query(pts)[0] < 1e-6  # end points lie on the opening caps
    w = winding_number(pts[~on_opening], Vc, Fc)
    assert np.all(np.abs(w - 1) < 1e-3)


@pytest.mark.parametrize("name", NAMES)
def test_targets_and_entries(bundled, name):
    a = bundled[name]
    Vc, Fc = closed_lumen(a)
    tp = np.array([t.position for t in a.targets.values()])
    assert len(tp) >= 3
    w = winding_number(tp, Vc, Fc)
    assert np.all(np.abs(w - 1) < 1e-3)
    assert np.all(surface_distance(tp, a.lumen_vertices, a.lumen_faces) > 1.0e-3)
    # entry points lie on an opening and point into the lumen
    for e in a.entry_points.values():
        assert np.linalg.norm(e.direction) == pytest.approx(1.0)
        inner = e.position + 0.003 * e.direction
        outer = e.position - 0.003 * e.direction
        wi, wo = winding_number(np.array([inner, outer]), Vc, Fc)
        assert abs(wi - 1) < 1e-3 and abs(wo) < 1e-3
    first = next(iter(a.entry_points.values()))
    if name != "stomach":
        assert np.linalg.norm(first.position) < 1e-9  # local frame: origin at the entry


def test_bronchial_target_deflections(bundled):
    a = bundled["bronchial_tree"]
    tr = a.branches[0]
    axis = tr.points[-1] - tr.points[0]
    axis /= np.linalg.norm(axis)
    want = {"target_1": 55, "target_2": 80, "target_3": 80, "target_4": 110}
    for k, deg in want.items():
        t = a.targets[k]
        b = a.branches[t.branch_id]
        v = b.points[-1] - b.points[0]
        ang = np.degrees(np.arccos(v @ axis / np.linalg.norm(v)))
        assert abs(ang - deg) <= 10.0, (k, ang)
        assert t.deflection_deg == pytest.approx(ang, abs=0.1)
        # the target lies on its branch's centerline
        assert np.min(np.linalg.norm(b.points - t.position, axis=1)) < 1.5e-3
    # generation diameters decrease along every path
    for b in a.branches:
        if b.parent >= 0:
            assert b.radii[0] < a.branches[b.parent].radii[-1]


def _capsule_points(center, axis, radius=0.0065, length=0.025, n=12):
    axis = axis / np.linalg.norm(axis)
    u = np.cross(axis, [1.0, 0, 0] if abs(axis[0]) < 0.9 else [0, 1.0, 0])
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    half = 0.5 * length - radius
    th = np.linspace(0, 2 * np.pi, n, endpoint=False)
    pts = []
    for s in np.linspace(-half, half, 5):
        pts.append(center + s * axis + radius * (np.outer(np.cos(th), u) + np.outer(np.sin(th), v)))
    for sgn in (-1, 1):
        for ph in np.linspace(0, np.pi / 2, 4):
            ring = radius * np.cos(ph) * (np.outer(np.cos(th), u) + np.outer(np.sin(th), v))
            pts.append(center + sgn * (half + radius * np.sin(ph)) * axis + ring)
    return np.vstack(pts)


def test_capsule_fits_in_stomach(bundled):
    """A 13 x 25 mm capsule (MagRobot Table I) fits with >= 5 mm clearance in the sac and
    passes the cardia; the sac holds about 1 L."""
    a = bundled["stomach"]
    Vc, Fc = closed_lumen(a)
    vol = signed_volume(Vc, Fc)
    assert 0.8e-3 < vol < 1.4e-3
    sac = a.branches[0]
    tang = np.gradient(sac.points, axis=0)
    for name in ("fundus", "body", "antrum"):
        c = a.targets[name].position
        k = int(np.argmin(np.linalg.norm(sac.points - c, axis=1)))
        t = tang[k] / np.linalg.norm(tang[k])
        perp = np.cross(t, [0, 1.0, 0])
        for ax in (t, perp, np.array([0, 1.0, 0])):
            pts = _capsule_points(c, ax)
            assert np.all(np.abs(winding_number(pts, Vc, Fc) - 1) < 1e-3), name
            assert surface_distance(pts, a.lumen_vertices, a.lumen_faces).min() > 5e-3, name
    e = a.entry_points["cardia"]
    pts = _capsule_points(e.position + 0.02 * e.direction, e.direction)
    assert np.all(np.abs(winding_number(pts, Vc, Fc) - 1) < 1e-3)
    assert surface_distance(pts, a.lumen_vertices, a.lumen_faces).min() > 1e-3


# ----------------------------------------------------------------------------- Drake
def _drake_contact(mesh_path: Path, compliant_mesh: bool, center, radius=0.003):
    from pydrake.geometry import (
        AddCompliantHydroelasticProperties,
        AddRigidHydroelasticProperties,
        HydroelasticContactRepresentation,
        Mesh,
        ProximityProperties,
        Sphere,
    )
    from pydrake.math import RigidTransform
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.multibody.tree import SpatialInertia
    from pydrake.systems.framework import DiagramBuilder

    builder = DiagramBuilder()
    plant, sg = AddMultibodyPlantSceneGraph(builder, 0.0)
    props = ProximityProperties()
    if compliant_mesh:
        AddCompliantHydroelasticProperties(0.002, 1e5, props)
    else:
        AddRigidHydroelasticProperties(0.002, props)
    plant.RegisterCollisionGeometry(plant.world_body(), RigidTransform(), Mesh(str(mesh_path)), "anatomy", props)
    ball = plant.AddRigidBody("ball", SpatialInertia.SolidSphereWithMass(0.01, radius))
    bp = ProximityProperties()
    if compliant_mesh:
        AddRigidHydroelasticProperties(radius / 2, bp)
    else:
        AddCompliantHydroelasticProperties(radius / 2, 1e5, bp)
    plant.RegisterCollisionGeometry(ball, RigidTransform(), Sphere(radius), "ball", bp)
    plant.Finalize()
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    plant.SetFreeBodyPose(plant.GetMyContextFromRoot(ctx), ball, RigidTransform(np.asarray(center)))
    q = sg.get_query_output_port().Eval(sg.GetMyContextFromRoot(ctx))
    return q.ComputeContactSurfaces(HydroelasticContactRepresentation.kTriangle)


def _probe_center(a, depth):
    """A point ``depth`` beyond the lumen wall (into the tissue) at a lumen vertex near a target."""
    V, F = a.lumen_vertices, a.lumen_faces
    t = V[F]
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    cen = t.mean(axis=1)
    tgt = next(iter(a.targets.values())).position
    k = int(np.argmin(np.linalg.norm(cen - tgt, axis=1)))
    return cen[k] - depth * n[k]  # normals point into the lumen


@pytest.mark.parametrize("name", ["aortic_arch", "vascular_phantom"])
def test_drake_compliant_tissue_and_rigid_wall(bundled, name):
    a = bundled[name]
    c = _probe_center(a, 0.001)  # ball of 3 mm radius, centre 1 mm inside the tissue
    cs = _drake_contact(ANAT_DIR / f"{name}_tissue.vtk", True, c)
    assert len(cs) == 1 and cs[0].total_area() > 1e-6
    cs = _drake_contact(ANAT_DIR / f"{name}_wall.obj", False, c)
    assert len(cs) == 1 and cs[0].total_area() > 1e-6
    # far inside the lumen (on the centerline) there is no contact
    far = a.branches[0].points[len(a.branches[0].points) // 2]
    assert len(_drake_contact(ANAT_DIR / f"{name}_tissue.vtk", True, far, radius=0.001)) == 0


# ----------------------------------------------------------------------------- determinism / API
COARSE = {
    "aortic_arch": dict(grid_spacing=0.001, edge_length=0.004),
    "vascular_phantom": dict(lattice_spacing=0.005, boundary_spacing=0.0015),
}


@pytest.mark.parametrize("name", sorted(COARSE))
def test_generation_is_deterministic(tmp_path, name):
    p = dataclasses.replace(P.default_params(name), **COARSE[name])
    f1 = P.generate_and_write(name, tmp_path / "a", p)
    f2 = P.generate_and_write(name, tmp_path / "b", p)
    for k in f1:
        assert filecmp.cmp(f1[k], f2[k], shallow=False), k
    a = P.read_anatomy(tmp_path / "a", name)
    assert np.all(edge_counts(a.wall_faces) == 2)


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_committed_files_match_regeneration(tmp_path, name):
    files = P.generate_and_write(name, tmp_path)
    for k, f in files.items():
        assert filecmp.cmp(f, ANAT_DIR / f.name, shallow=False), f.name


def test_bad_arguments():
    with pytest.raises(ValueError, match="name"):
        P.generate("liver")
    with pytest.raises(ValueError, match="params"):
        P.generate("stomach", P.AorticArchParams())
    with pytest.raises(ValueError, match="thickness"):
        from magdrake.models.anatomy.meshing import extrude_shell

        extrude_shell(None, np.zeros((3, 3)), np.array([[0, 1, 2]]), np.full(3, -1), -1.0)

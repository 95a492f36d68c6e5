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
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from magdrake.models import anatomy as P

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


def _edge_key(e, n):
    """One int64 per (a, b) index pair (a, b < n): a * n + b."""
    return e[:, 0].astype(np.int64) * n + e[:, 1]


def edge_counts(F):
    e = np.sort(np.vstack([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    return np.unique(_edge_key(e, int(F.max()) + 1), return_counts=True)[1]


def directed_edges_unique(F):
    d = np.vstack([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    return len(np.unique(_edge_key(d, int(F.max()) + 1))) == len(d)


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


# ----------------------------------------------------------------------------- regeneration vs committed
# Regeneration on another CPU / numpy / BLAS build gives the same anatomy with a different
# triangulation (face order, flipped diagonals, a few remeshing decisions), so the files are
# compared geometrically, never byte for byte. ``compare_anatomy_files`` reads both sets of
# files with the small independent readers below and returns the list of discrepancies (empty
# when they describe the same anatomy) and the measured figures.
#
# Tolerances are derived from the committed mesh's mean edge length e (and the longest edge L),
# per surface file:
#
# * Hausdorff distance (sampled: all vertices plus one uniform random point per face,
#   exact point-to-triangle distance): both files interpolate the same target surface S (the
#   remesher projects its vertices onto the same marching-cubes surface; the phantom's vertices
#   are the same lattice and outline points), with edges <= L. A triangle of circumradius
#   R <= L / sqrt(3) on a surface of curvature radius rho deviates from it by at most
#   R^2 / (2 rho) <= L^2 / (6 rho), so the two meshes are within L^2 / (3 rho) of each other.
#   The smallest curvature radius of the four anatomies is about 1.4 e (bronchial segmental
#   radius 2.25 mm / e = 1.6 mm; aortic carotid 4 mm / 2.3 mm; stomach pylorus 8 mm / 4 mm;
#   phantom channel half-width 2 mm / 0.8 mm) and L <= 4/3 e (the remesher splits longer edges),
#   giving (16/9) e^2 / (3 x 1.4 e) = 0.42 e. The extruded outer wall moves with the smoothed
#   normal field, which adds a little: the tolerance is HAUSDORFF_TOL_E = 0.5 e.
# * Enclosed volume (wall: closed; lumen: each opening capped by a fan to its centroid): a
#   triangulation change moves the surface locally by at most the Hausdorff bound, but its
#   signed volume change is a sum of positive and negative chord deviations over the whole
#   surface; the systematic part (chord sagitta L^2 / (8 rho) times the area A) is the same
#   for both builds. Allowed: |dV| <= VOLUME_TOL_E x e x A, with VOLUME_TOL_E = 0.01 (1 % of
#   the edge length times the area: a uniform offset of 0.01 e).
# * Openings (boundary loops): same count; each committed loop has a regenerated one whose
#   edge-length-weighted centroid is within CENTROID_TOL_E = 0.1 e and whose mean radius
#   differs by at most RADIUS_TOL_E = 0.1 e. The loops lie in the opening planes (their vertices
#   are snapped onto them) on the same cut curve, so they differ only by where the vertices
#   fall along that curve: O(L^2 / (8 r)) radially (< 0.1 e for r >= 2 e), and the centroid
#   of a closed curve sampled every L is exact to the same order.
# * Topology: components, boundary loop count, Euler characteristic and genus equal; a closed
#   surface stays closed, manifold and consistently oriented.
# * Tets: count within TET_COUNT_REL = 2 % (the count is 3 x layers x the lumen face count,
#   which the remesher's local decisions change by a fraction of a per cent), all volumes
#   positive, total volume as for the wall (VOLUME_TOL_E x e x boundary area), and the tet
#   boundary surface compared like a wall surface.
# * Centerline CSV (computed from the parameters only; the builds differ only in where the
#   resampling points fall on the same curve): same branch ids, per branch a Hausdorff distance
#   between the polylines and a radius difference (at the nearest point) of at most
#   CENTERLINE_TOL_E = 0.05 e.
# * Meta JSON: same structure, strings, booleans and None; integers equal except counts that
#   depend on the meshing or resampling (see META_INT_BANDS); floats (computed from the
#   parameters, written with 9 significant digits) within 1e-8 relative (the last digit) plus
#   META_FLOAT_ABS_E x e = 1e-4 e absolute (a coordinate that is zero can come out as +-1e-17),
#   unless measured on the meshes (META_FLOAT_REL).
HAUSDORFF_TOL_E = 0.5
VOLUME_TOL_E = 0.01
CENTROID_TOL_E = 0.1
RADIUS_TOL_E = 0.1
TET_COUNT_REL = 0.02
CENTERLINE_TOL_E = 0.05
META_FLOAT_ABS_E = 1e-4
META_FLOAT_REL_DIGITS = 1e-8  # the 9th significant digit can round either way
# relative tolerances for meta numbers that are measured on the meshes, not computed from the
# parameters (same reasoning as the volume and tet-count bands above)
META_FLOAT_REL = {
    "lumen_volume_m3": 0.01,  # closed lumen volume before cutting: VOLUME_TOL_E-style band
    "min_tet_volume_m3": 0.5,  # smallest tet: set by one element, so only its magnitude is kept
    "conforming_fraction_2d": 0.01,
}
META_INT_BANDS = {
    "n_points": (0.0, 1),  # resampling: ceil(length / ds) can round either way
    "parent_index": (0.0, 1),  # index of the same parent point, +-1 with n_points
    "marching_cubes_faces": (0.005, 0),  # relative band: sign flips of near-zero samples
}


def read_stl(path):
    """Binary STL -> (V, F), coincident corners merged (float32 values compared exactly)."""
    import struct

    data = Path(path).read_bytes()
    (n,) = struct.unpack("<I", data[80:84])
    if len(data) != 84 + 50 * n:
        raise ValueError(f"{path}: not a binary STL of {n} triangles")
    rec = np.frombuffer(data[84:], dtype=np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]))
    corners = rec["v"].reshape(-1, 3).astype(float)
    V, inv = np.unique(corners, axis=0, return_inverse=True)
    return V, inv.reshape(-1, 3).astype(np.int64)


def read_obj(path):
    v, f = [], []
    with open(path) as fh:
        for line in fh:
            if line.startswith("v "):
                v.append(line.split()[1:4])
            elif line.startswith("f "):
                f.append([s.split("/")[0] for s in line.split()[1:4]])
    return np.array(v, float).reshape(-1, 3), np.array(f, np.int64).reshape(-1, 3) - 1


def read_vtk_tets(path):
    lines = Path(path).read_text().split("\n")
    i = next(k for k, s in enumerate(lines) if s.startswith("POINTS"))
    n = int(lines[i].split()[1])
    pts = np.array(" ".join(lines[i + 1: i + 1 + n]).split(), float).reshape(-1, 3)
    j = next(k for k, s in enumerate(lines) if s.startswith("CELLS"))
    m = int(lines[j].split()[1])
    cells = np.array(" ".join(lines[j + 1: j + 1 + m]).split(), np.int64).reshape(-1, 5)
    assert np.all(cells[:, 0] == 4), path
    return pts, cells[:, 1:]


def _tet_volumes(V, T):
    d = V[T]
    return np.einsum("ij,ij->i", np.cross(d[:, 1] - d[:, 0], d[:, 2] - d[:, 0]), d[:, 3] - d[:, 0]) / 6


def _tet_boundary(T):
    """Faces used by one tet, outward for positive tets ((1,2,3), (0,3,2), (0,1,3), (0,2,1))."""
    faces = T[:, [[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]]].reshape(-1, 3)
    srt = np.sort(faces, axis=1).astype(np.int64)
    n = int(T.max()) + 1
    _, inv, cnt = np.unique((srt[:, 0] * n + srt[:, 1]) * n + srt[:, 2], return_inverse=True, return_counts=True)
    return faces[cnt[inv] == 1]


def _loop_stats(V, F):
    """Boundary loops -> list of (length-weighted centroid, mean radius), and the cap faces that
    close each loop with a fan to its centroid (continuing the orientation)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    d = np.vstack([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    _, inv, cnt = np.unique(_edge_key(np.sort(d, axis=1), len(V)), return_inverse=True, return_counts=True)
    bd = d[cnt[inv] == 1]  # directed boundary edges
    if len(bd) == 0:
        return [], np.zeros((0, 3)), np.zeros((0, 3), np.int64)
    n = len(V)
    g = coo_matrix((np.ones(len(bd)), (bd[:, 0], bd[:, 1])), shape=(n, n))
    _, lab = connected_components(g, directed=False)
    loops, cap_v, cap_f = [], [], []
    for c in np.unique(lab[bd[:, 0]]):
        e = bd[lab[bd[:, 0]] == c]
        mid = 0.5 * (V[e[:, 0]] + V[e[:, 1]])
        ln = np.linalg.norm(V[e[:, 1]] - V[e[:, 0]], axis=1)
        ctr = (mid * ln[:, None]).sum(0) / ln.sum()
        rad = float((np.linalg.norm(mid - ctr, axis=1) * ln).sum() / ln.sum())
        loops.append((ctr, rad))
        cap_f.append(np.column_stack([e[:, 1], e[:, 0], np.full(len(e), n + len(cap_v))]))
        cap_v.append(ctr)
    return loops, np.array(cap_v), np.vstack(cap_f)


def surface_stats(V, F):
    """Topology, size and volume of a triangle surface (independent of the code under test)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    tri = V[F]
    el = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2)
    counts = edge_counts(F)
    used = np.unique(F)
    n = len(V)
    rows, cols = np.concatenate([F[:, 0], F[:, 1]]), np.concatenate([F[:, 1], F[:, 2]])
    _, lab = connected_components(coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n)), directed=False)
    comps = len(np.unique(lab[used]))
    loops, cv, cf = _loop_stats(V, F)
    chi = len(used) - len(counts) + len(F)
    g2 = 2 * comps - len(loops) - chi
    closed_v = np.vstack([V, cv]) if len(cv) else V
    closed_f = np.vstack([F, cf]) if len(cf) else F
    return {
        "mean_edge": float(el.mean()),
        "max_edge": float(el.max()),
        "area": float(0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()),
        "components": comps,
        "loops": loops,
        "euler": int(chi),
        "genus": g2 / 2,
        "manifold": bool(counts.max() <= 2),
        "oriented": directed_edges_unique(F),
        "closed": bool(np.all(counts == 2)),
        "volume": signed_volume(closed_v, closed_f),  # openings capped
    }


def _exact_point_triangle_distance(p, tri, ctree, V, rmax):
    """Exact distance from one point to the triangles ``tri``: every triangle whose centroid
    is within d_v + rmax (d_v = distance to the nearest vertex, an upper bound of the answer;
    rmax = the largest centroid-to-corner distance)."""
    dv = np.linalg.norm(V - p, axis=1).min()
    t = tri[np.asarray(ctree.query_ball_point(p, dv + rmax + 1e-12), np.int64)]
    q = _closest_on_triangles(np.broadcast_to(p, (len(t), 3)), t[:, 0], t[:, 1], t[:, 2])
    return float(np.linalg.norm(q - p, axis=1).min())


def directed_hausdorff(points, V, F, k=6):
    """max over ``points`` of the exact distance to the triangle mesh (V, F).

    The k triangles with the nearest centroids give an upper bound u(p) of each distance;
    the points are then redone exactly in decreasing order of u until the exact maximum found
    is at least the next bound (so usually only a handful are redone).
    """
    tri = V[F]
    cen = tri.mean(axis=1)
    rmax = float(np.linalg.norm(tri - cen[:, None], axis=2).max())
    ctree = cKDTree(cen)
    k = min(k, len(F))
    _, jk = ctree.query(points, k=k)
    jk = jk.reshape(len(points), k)
    ip = np.repeat(np.arange(len(points)), k)
    t = tri[jk.ravel()]
    upper = np.linalg.norm(_closest_on_triangles(points[ip], t[:, 0], t[:, 1], t[:, 2]) - points[ip],
                           axis=1).reshape(-1, k).min(axis=1)
    best = 0.0
    for i in np.argsort(-upper):
        if upper[i] <= best:
            break
        best = max(best, _exact_point_triangle_distance(points[i], tri, ctree, V, rmax))
    return best


def _surface_samples(V, F, per_face=1, seed=0):
    rng = np.random.default_rng(seed)
    tri = V[np.repeat(F, per_face, axis=0)]
    u, v = rng.random((2, len(tri)))
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    pts = tri[:, 0] + u[:, None] * (tri[:, 1] - tri[:, 0]) + v[:, None] * (tri[:, 2] - tri[:, 0])
    return np.vstack([V[np.unique(F)], pts])


def hausdorff(Va, Fa, Vb, Fb):
    """Symmetric Hausdorff distance between two triangle surfaces (sampled on both)."""
    return max(directed_hausdorff(_surface_samples(Va, Fa), Vb, Fb),
               directed_hausdorff(_surface_samples(Vb, Fb), Va, Fa))


def _compare_surfaces(label, ref, new, problems, figures):
    """Compare two surfaces (V, F) with tolerances from the reference's edge lengths."""
    Va, Fa = ref
    Vb, Fb = new
    sa, sb = surface_stats(Va, Fa), surface_stats(Vb, Fb)
    e = sa["mean_edge"]
    fig = figures.setdefault(label, {})
    fig["mean_edge_m"] = e
    for k in ("components", "euler", "genus", "closed", "manifold", "oriented"):
        if sa[k] != sb[k]:
            problems.append(f"{label}: {k} {sb[k]} != committed {sa[k]}")
    if len(sa["loops"]) != len(sb["loops"]):
        problems.append(f"{label}: {len(sb['loops'])} openings != committed {len(sa['loops'])}")
    elif sa["loops"]:
        cb = np.array([c for c, _ in sb["loops"]])
        worst_c = worst_r = 0.0
        for c, r in sa["loops"]:
            k = int(np.argmin(np.linalg.norm(cb - c, axis=1)))
            worst_c = max(worst_c, float(np.linalg.norm(cb[k] - c)))
            worst_r = max(worst_r, abs(sb["loops"][k][1] - r))
        fig["opening_centroid_max_e"] = worst_c / e
        fig["opening_radius_max_e"] = worst_r / e
        if worst_c > CENTROID_TOL_E * e:
            problems.append(f"{label}: opening centroid moved {worst_c:.3g} m > {CENTROID_TOL_E} e = {CENTROID_TOL_E * e:.3g} m")
        if worst_r > RADIUS_TOL_E * e:
            problems.append(f"{label}: opening radius changed {worst_r:.3g} m > {RADIUS_TOL_E} e = {RADIUS_TOL_E * e:.3g} m")
    dv = abs(sb["volume"] - sa["volume"])
    fig["volume_rel"] = dv / abs(sa["volume"])
    fig["volume_diff_over_eA"] = dv / (e * sa["area"])
    if dv > VOLUME_TOL_E * e * sa["area"]:
        problems.append(f"{label}: volume {sb['volume']:.6g} m^3 vs committed {sa['volume']:.6g} m^3 "
                        f"(|dV| {dv:.3g} > {VOLUME_TOL_E} e A = {VOLUME_TOL_E * e * sa['area']:.3g})")
    h = hausdorff(Va, Fa, Vb, Fb)
    fig["hausdorff_m"] = h
    fig["hausdorff_e"] = h / e
    fig["faces"] = (len(Fa), len(Fb))
    if h > HAUSDORFF_TOL_E * e:
        problems.append(f"{label}: Hausdorff distance {h:.3g} m > {HAUSDORFF_TOL_E} e = {HAUSDORFF_TOL_E * e:.3g} m")
    return e


def _polyline_distance(p, q):
    """Distance from each point of p to the polyline q, and the parameter-interpolated index."""
    a, ab = q[:-1], np.diff(q, axis=0)
    ab2 = np.maximum(np.einsum("sk,sk->s", ab, ab), 1e-30)
    t = np.clip(np.einsum("psk,sk->ps", p[:, None] - a[None], ab) / ab2, 0, 1)
    d = np.linalg.norm(p[:, None] - (a[None] + t[..., None] * ab[None]), axis=2)
    k = d.argmin(1)
    return d[np.arange(len(p)), k], k, t[np.arange(len(p)), k]


def _compare_centerlines(ref_csv, new_csv, e, problems, figures):
    A = np.loadtxt(ref_csv, delimiter=",", skiprows=1).reshape(-1, 5)
    B = np.loadtxt(new_csv, delimiter=",", skiprows=1).reshape(-1, 5)
    ids_a, ids_b = np.unique(A[:, 4]), np.unique(B[:, 4])
    if not np.array_equal(ids_a, ids_b):
        problems.append(f"centerline: branch ids {ids_b.astype(int).tolist()} != committed {ids_a.astype(int).tolist()}")
        return
    hmax = rmax = 0.0
    for b in ids_a:
        pa, pb = A[A[:, 4] == b], B[B[:, 4] == b]
        for p, q in ((pa, pb), (pb, pa)):
            d, k, t = _polyline_distance(p[:, :3], q[:, :3])
            r_q = q[k, 3] * (1 - t) + q[np.minimum(k + 1, len(q) - 1), 3] * t
            hmax = max(hmax, float(d.max()))
            rmax = max(rmax, float(np.abs(p[:, 3] - r_q).max()))
    figures["centerline"] = {"hausdorff_e": hmax / e, "radius_max_e": rmax / e, "points": (len(A), len(B))}
    if hmax > CENTERLINE_TOL_E * e:
        problems.append(f"centerline: Hausdorff distance {hmax:.3g} m > {CENTERLINE_TOL_E} e = {CENTERLINE_TOL_E * e:.3g} m")
    if rmax > CENTERLINE_TOL_E * e:
        problems.append(f"centerline: radius differs by {rmax:.3g} m > {CENTERLINE_TOL_E} e = {CENTERLINE_TOL_E * e:.3g} m")


def _compare_json(a, b, path, e, problems):
    if isinstance(a, dict) and isinstance(b, dict):
        if list(a) != list(b):
            problems.append(f"meta {path}: keys {list(b)} != committed {list(a)}")
            return
        for k in a:
            _compare_json(a[k], b[k], f"{path}.{k}", e, problems)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            problems.append(f"meta {path}: {len(b)} entries != committed {len(a)}")
            return
        for i, (x, y) in enumerate(zip(a, b)):
            _compare_json(x, y, f"{path}[{i}]", e, problems)
    elif isinstance(a, bool) or isinstance(b, bool) or a is None or b is None or isinstance(a, str):
        if a != b or type(a) is not type(b):
            problems.append(f"meta {path}: {b!r} != committed {a!r}")
    elif isinstance(a, int) and isinstance(b, int):
        key = path.rsplit(".", 1)[-1]
        rel, absolute = META_INT_BANDS.get(key, (0.0, 0))
        if abs(a - b) > rel * abs(a) + absolute:
            problems.append(f"meta {path}: {b} != committed {a} (allowed {rel:g} relative + {absolute})")
    elif isinstance(a, (int, float)) and isinstance(b, (int, float)):
        key = path.rsplit(".", 1)[-1]
        tol = META_FLOAT_REL[key] * abs(a) if key in META_FLOAT_REL else META_FLOAT_REL_DIGITS * abs(a) + META_FLOAT_ABS_E * e
        if not abs(a - b) <= tol:
            problems.append(f"meta {path}: {b!r} != committed {a!r} (tolerance {tol:.3g})")
    else:
        problems.append(f"meta {path}: {b!r} ({type(b).__name__}) != committed {a!r} ({type(a).__name__})")


def compare_anatomy_files(ref_dir, new_dir, name):
    """Compare anatomy ``name``'s files in ``new_dir`` with those in ``ref_dir`` (see above).

    Returns (problems, figures): a list of one-line discrepancies (empty: same anatomy) and the
    measured differences (per file; lengths also in units of the mean edge length e).
    """
    ref_dir, new_dir = Path(ref_dir), Path(new_dir)
    problems: list[str] = []
    figures: dict = {}
    f = lambda d, s: d / f"{name}{s}"  # noqa: E731
    e_wall = _compare_surfaces("wall_stl", read_stl(f(ref_dir, "_wall.stl")), read_stl(f(new_dir, "_wall.stl")),
                               problems, figures)
    _compare_surfaces("wall_obj", read_obj(f(ref_dir, "_wall.obj")), read_obj(f(new_dir, "_wall.obj")),
                      problems, figures)
    e_lumen = _compare_surfaces("lumen_obj", read_obj(f(ref_dir, "_lumen.obj")), read_obj(f(new_dir, "_lumen.obj")),
                                problems, figures)
    (Va, Ta), (Vb, Tb) = read_vtk_tets(f(ref_dir, "_tissue.vtk")), read_vtk_tets(f(new_dir, "_tissue.vtk"))
    vol_a, vol_b = _tet_volumes(Va, Ta), _tet_volumes(Vb, Tb)
    ba, bb = _tet_boundary(Ta), _tet_boundary(Tb)
    area_a = surface_stats(Va, ba)["area"]
    figures["tissue_vtk"] = {"tets": (len(Ta), len(Tb)), "tet_count_rel": abs(len(Tb) - len(Ta)) / len(Ta),
                             "volume_rel": abs(vol_b.sum() - vol_a.sum()) / vol_a.sum()}
    if abs(len(Tb) - len(Ta)) > TET_COUNT_REL * len(Ta):
        problems.append(f"tissue_vtk: {len(Tb)} tets vs committed {len(Ta)} (more than {TET_COUNT_REL:.0%} apart)")
    if not np.all(vol_b > 0):
        problems.append(f"tissue_vtk: {int((vol_b <= 0).sum())} tets with non-positive volume")
    if abs(vol_b.sum() - vol_a.sum()) > VOLUME_TOL_E * e_wall * area_a:
        problems.append(f"tissue_vtk: total volume {vol_b.sum():.6g} m^3 vs committed {vol_a.sum():.6g} m^3 "
                        f"(> {VOLUME_TOL_E} e A = {VOLUME_TOL_E * e_wall * area_a:.3g})")
    _compare_surfaces("tissue_boundary", (Va, ba), (Vb, bb), problems, figures)
    _compare_centerlines(f(ref_dir, "_centerline.csv"), f(new_dir, "_centerline.csv"), e_lumen, problems, figures)
    with open(f(ref_dir, "_meta.json")) as fa, open(f(new_dir, "_meta.json")) as fb:
        _compare_json(json.load(fa), json.load(fb), "", e_lumen, problems)
    return problems, figures


@pytest.mark.parametrize("name", [pytest.param(n, marks=[] if n == "vascular_phantom" else pytest.mark.slow)
                                  for n in NAMES])
def test_committed_files_match_regeneration(tmp_path, name):
    """A regeneration describes the same anatomy as the committed files (geometrically: a
    different CPU or numpy/BLAS build changes the triangulation, not the anatomy)."""
    P.generate_and_write(name, tmp_path)
    problems, figures = compare_anatomy_files(ANAT_DIR, tmp_path, name)
    assert not problems, "\n".join(problems)
    assert figures["wall_stl"]["hausdorff_e"] < HAUSDORFF_TOL_E


def test_bad_arguments():
    with pytest.raises(ValueError, match="name"):
        P.generate("liver")
    with pytest.raises(ValueError, match="params"):
        P.generate("stomach", P.AorticArchParams())
    with pytest.raises(ValueError, match="thickness"):
        from magdrake.models.anatomy.meshing import extrude_shell

        extrude_shell(None, np.zeros((3, 3)), np.array([[0, 1, 2]]), np.full(3, -1), -1.0)


# ----------------------------------------------------------------------------- the comparison itself
def _write_obj(path, V, F):
    with open(path, "w") as fh:
        fh.writelines(f"v {float(x)!r} {float(y)!r} {float(z)!r}\n" for x, y, z in V)
        fh.writelines(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in F)


def _write_stl(path, V, F):
    tri = V[F].astype("<f4")
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    rec = np.zeros(len(F), dtype=np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]))
    rec["n"], rec["v"] = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30), tri
    Path(path).write_bytes(b"\0" * 80 + np.uint32(len(F)).tobytes() + rec.tobytes())


def _retriangulate(V, F, rng, fraction=0.05, max_dihedral_deg=3.0):
    """Another triangulation of the same surface, as another CPU's build gives: vertices and
    faces renumbered and reordered, each face's corners rotated, and up to ``fraction`` of the
    interior edges between nearly coplanar faces flipped to the other diagonal."""
    F = F.copy()
    edge_faces = {}
    for k, (a, b, c) in enumerate(F):
        for u, v in ((a, b), (b, c), (c, a)):
            edge_faces.setdefault((u, v), []).append(k)
    nrm = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    cos_max = np.cos(np.radians(max_dihedral_deg))
    used, flips = np.zeros(len(F), bool), 0
    existing = {tuple(sorted(e)) for e in edge_faces}
    for (a, b), (f1,) in list(edge_faces.items()):
        if flips >= fraction * len(F) / 2 or (b, a) not in edge_faces or len(edge_faces[(b, a)]) != 1:
            continue
        f2 = edge_faces[(b, a)][0]
        if used[f1] or used[f2] or rng.random() > 0.3 or nrm[f1] @ nrm[f2] < cos_max:
            continue
        c = next(x for x in F[f1] if x not in (a, b))
        d = next(x for x in F[f2] if x not in (a, b))
        if tuple(sorted((c, d))) in existing:
            continue
        t1, t2 = np.array([a, d, c]), np.array([d, b, c])
        n1 = np.cross(V[t1[1]] - V[t1[0]], V[t1[2]] - V[t1[0]])
        n2 = np.cross(V[t2[1]] - V[t2[0]], V[t2[2]] - V[t2[0]])
        if n1 @ nrm[f1] <= 0 or n2 @ nrm[f1] <= 0:  # the quad is not convex that way
            continue
        F[f1], F[f2] = t1, t2
        used[f1] = used[f2] = True
        existing.add(tuple(sorted((c, d))))
        flips += 1
    perm_v = rng.permutation(len(V))
    inv = np.empty_like(perm_v)
    inv[perm_v] = np.arange(len(V))
    F2 = inv[F][rng.permutation(len(F))]
    F2 = np.array([np.roll(f, int(r)) for f, r in zip(F2, rng.integers(0, 3, len(F2)))])
    return V[perm_v], F2, flips


def _copy_anatomy(name, dst):
    dst.mkdir()
    for p in ANAT_DIR.glob(f"{name}_*"):
        shutil.copy(p, dst / p.name)
    return dst


def test_comparison_accepts_another_triangulation_and_catches_a_changed_anatomy(tmp_path):
    """The regeneration check must not compare bytes, and must not be blind: a renumbered,
    reordered surface with flipped diagonals (what another CPU gave: 80 of 5636 lines of the
    phantom's lumen OBJ differed) describes the same anatomy; a lumen widened by one edge
    length at one end, or a centerline shifted by 0.2 e, does not."""
    name = "vascular_phantom"
    rng = np.random.default_rng(11)
    other = _copy_anatomy(name, tmp_path / "other")
    Vw, Fw = read_obj(ANAT_DIR / f"{name}_wall.obj")
    Vw2, Fw2, flips_w = _retriangulate(Vw, Fw, rng)
    _write_obj(other / f"{name}_wall.obj", Vw2, Fw2)
    _write_stl(other / f"{name}_wall.stl", Vw2, Fw2)
    Vl, Fl = read_obj(ANAT_DIR / f"{name}_lumen.obj")
    Vl2, Fl2, flips_l = _retriangulate(Vl, Fl, rng)
    _write_obj(other / f"{name}_lumen.obj", Vl2, Fl2)
    assert flips_w > 50 and flips_l > 20, (flips_w, flips_l)
    for s in ("_wall.obj", "_wall.stl", "_lumen.obj"):
        assert not filecmp.cmp(ANAT_DIR / f"{name}{s}", other / f"{name}{s}", shallow=False)
    problems, figures = compare_anatomy_files(ANAT_DIR, other, name)
    assert not problems, problems
    assert figures["lumen_obj"]["hausdorff_e"] < 0.2

    # the lumen widened by one mean edge length near its first opening: Hausdorff and volume
    wide = _copy_anatomy(name, tmp_path / "wide")
    e = figures["lumen_obj"]["mean_edge_m"]
    Vc = Vl.copy()
    end = Vc[np.argmin(Vc[:, 0])]
    near = np.linalg.norm(Vc - end, axis=1) < 0.015
    radial = Vc[near] - Vc[near].mean(axis=0)
    radial[:, 0] = 0.0
    Vc[near] += e * radial / np.maximum(np.linalg.norm(radial, axis=1, keepdims=True), 1e-12)
    _write_obj(wide / f"{name}_lumen.obj", Vc, Fl)
    problems, _ = compare_anatomy_files(ANAT_DIR, wide, name)
    assert any(p.startswith("lumen_obj: Hausdorff distance") for p in problems), problems

    # the centerline shifted sideways by 0.2 e
    shifted = _copy_anatomy(name, tmp_path / "shifted")
    c = np.loadtxt(ANAT_DIR / f"{name}_centerline.csv", delimiter=",", skiprows=1)
    c[:, 1] += 0.2 * e
    header = (ANAT_DIR / f"{name}_centerline.csv").read_text().splitlines()[0]
    np.savetxt(shifted / f"{name}_centerline.csv", c, delimiter=",", header=header, comments="", fmt="%.9g")
    problems, _ = compare_anatomy_files(ANAT_DIR, shifted, name)
    assert any(p.startswith("centerline") for p in problems), problems

"""Third-party anatomy import: surfaces, tet volumes, inspection, repair and the Drake round trip.

References used here are independent of the code under test: a hand-written binary-STL parser,
the divergence-theorem volume of the surface, analytic tube geometry, meshio round trips, and
Drake itself (RefineVolumeMesh counts, compliant-hydroelastic loading and contact queries).
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

import numpy as np
import pytest
import trimesh

from magdrake.models.anatomy.inspect import (
    inspect_file,
    inspect_surface,
    inspect_volume,
    repair_surface,
    report_text,
    tet_radius_ratio,
)
from magdrake.models.anatomy.io import load_surface
from magdrake.models.anatomy.tet_mesh import (
    check_soft_volume,
    interior_vertex_mask,
    problematic_simplices,
    refine_volume_for_soft,
    tet_boundary_faces,
    tet_signed_volumes,
)
from magdrake.models.anatomy.volume_io import convert_volume_to_vtk, load_volume, write_vtk_tets

ARC_SCALE = 0.013
STOMACH_SCALE = 0.022


def _third_party_dir() -> Path | None:
    env = os.environ.get("MAGDRAKE_SHARED")
    cands = []
    if env:
        cands.append(Path(env) / "anatomies" / "third_party")
    cands.append(Path(__file__).resolve().parents[1].parent / "shared" / "anatomies" / "third_party")
    for c in cands:
        if (c / "arc.stl").is_file():
            return c
    return None


TP = _third_party_dir()
needs_shared = pytest.mark.skipif(
    TP is None,
    reason="third-party meshes not found: expected ../shared/anatomies/third_party next to the "
    "repository or $MAGDRAKE_SHARED/anatomies/third_party",
)


def _read_binary_stl(path: Path) -> np.ndarray:
    """(n, 3, 3) triangle corners from a binary STL (independent of trimesh)."""
    data = path.read_bytes()
    (n,) = struct.unpack("<I", data[80:84])
    rec = np.frombuffer(data[84:84 + 50 * n], dtype=np.dtype([("nv", "<f4", 12), ("attr", "<u2")]))
    return rec["nv"][:, 3:].reshape(n, 3, 3).astype(float)


def _divergence_volume(tri: np.ndarray) -> float:
    return float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0)


def _open_tube(radius=0.005, length=0.04, n_phi=64, n_z=20) -> trimesh.Trimesh:
    """Open cylinder along z from 0 to length (two boundary loops)."""
    ph = np.linspace(0, 2 * np.pi, n_phi, endpoint=False)
    z = np.linspace(0, length, n_z)
    v = np.array([[radius * np.cos(p), radius * np.sin(p), zz] for zz in z for p in ph])
    f = []
    for i in range(n_z - 1):
        for j in range(n_phi):
            a, b = i * n_phi + j, i * n_phi + (j + 1) % n_phi
            c, d = a + n_phi, b + n_phi
            f += [[a, b, c], [b, d, c]]
    return trimesh.Trimesh(v, np.array(f), process=False)


# ----------------------------------------------------------------------------------------------
# surfaces
# ----------------------------------------------------------------------------------------------
@needs_shared
def test_arc_stl_loads_in_metres_matching_raw_file():
    raw = _read_binary_stl(TP / "arc.stl")
    mesh = load_surface(TP / "arc.stl", scale=ARC_SCALE)
    size_raw = raw.reshape(-1, 3).max(0) - raw.reshape(-1, 3).min(0)
    np.testing.assert_allclose(mesh.bounds[1] - mesh.bounds[0], size_raw * ARC_SCALE, rtol=1e-6)
    assert len(mesh.faces) == len(raw)
    # 3 corners per STL triangle are merged into shared vertices
    assert mesh.metadata["merged_vertices"] == 3 * len(raw) - len(mesh.vertices)
    # same metres from scale 13 with unit "mm"
    mm = load_surface(TP / "arc.stl", scale=13.0, unit="mm")
    np.testing.assert_allclose(mm.vertices, mesh.vertices, rtol=1e-12)


@needs_shared
def test_pose_is_applied_after_scaling():
    base = load_surface(TP / "arc.stl", scale=ARC_SCALE)
    xyz, rpy = np.array([0.1, -0.2, 0.9]), np.array([0.0, 0.0, np.pi / 2])
    posed = load_surface(TP / "arc.stl", scale=ARC_SCALE, pose=(xyz, rpy))
    rz = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(posed.vertices, base.vertices @ rz.T + xyz, atol=1e-12)


@needs_shared
@pytest.mark.parametrize("scale,unit", [(1.0, None), (1e-5, None), (1.0, "m")])
def test_absurd_scale_is_rejected_with_a_hint(scale, unit):
    with pytest.raises(ValueError) as err:
        load_surface(TP / "arc.stl", scale=scale, unit=unit)
    msg = str(err.value)
    assert "arc.stl" in msg and "scale" in msg and "unit" in msg


def test_empty_and_non_triangular_and_missing_files(tmp_path):
    empty = tmp_path / "empty.obj"
    empty.write_text("# nothing\n")
    with pytest.raises(ValueError, match="empty"):
        load_surface(empty)
    quad = tmp_path / "quad.obj"
    quad.write_text("v 0 0 0\nv 0.1 0 0\nv 0.1 0.1 0\nv 0 0.1 0\nf 1 2 3 4\n")
    with pytest.raises(ValueError, match="triangles"):
        load_surface(quad)
    with pytest.raises(FileNotFoundError, match="not found"):
        load_surface(tmp_path / "absent.stl")
    with pytest.raises(ValueError, match="unsupported"):
        load_surface(tmp_path / "mesh.xyz")
    with pytest.raises(ValueError, match="unit"):
        load_surface(quad, unit="inch")
    with pytest.raises(ValueError, match="empty"):
        inspect_volume(np.zeros((0, 3)), np.zeros((0, 4), dtype=int))


@needs_shared
def test_inspect_arc_and_stomach_surfaces():
    arc = load_surface(TP / "arc.stl", scale=ARC_SCALE)
    rep = inspect_surface(arc)
    assert rep.watertight and rep.winding_consistent
    assert rep.n_nonmanifold_edges == 0 and rep.openings == []
    assert rep.n_components == 1 and rep.euler_characteristic == -8 and rep.genus == 5
    tri = _read_binary_stl(TP / "arc.stl") * ARC_SCALE
    assert rep.volume_m3 == pytest.approx(abs(_divergence_volume(tri)), rel=1e-9)
    text = report_text(rep)
    assert "genus 5" in text and "6 openings" in text and "watertight yes" in text
    st = inspect_surface(load_surface(TP / "stomach.stl", scale=STOMACH_SCALE))
    assert st.watertight and st.genus == 1
    assert "2 openings" in report_text(st)


def test_inspect_open_tube_reports_its_openings():
    r, length = 0.005, 0.04
    rep = inspect_surface(_open_tube(r, length))
    assert not rep.watertight and rep.genus == 0 and rep.volume_m3 is None
    assert len(rep.openings) == 2
    centres = sorted(o.center_m[2] for o in rep.openings)
    np.testing.assert_allclose(centres, [0.0, length], atol=1e-12)
    for o in rep.openings:
        assert o.diameter_m == pytest.approx(2 * r, rel=1e-9)
        assert abs(abs(o.normal[2]) - 1.0) < 1e-9
    assert "openings (boundary loops): 2" in report_text(rep)


def test_repair_surface_fixes_what_it_can_and_keeps_openings():
    tube = _open_tube()
    v, f = tube.vertices.copy(), tube.faces.copy()
    f[:10] = f[:10, ::-1]  # inconsistent winding
    f = np.vstack([f, f[20:23], [[0, 0, 1]]])  # 3 duplicate faces, 1 degenerate
    v = np.vstack([v, v[:5]])  # 5 coincident vertices
    f[30, 0] = len(tube.vertices)  # reference one duplicate vertex
    broken = trimesh.Trimesh(v, f, process=False)
    before = inspect_surface(broken, size_limits=None)
    assert before.n_degenerate_faces == 1 and before.n_duplicate_faces == 3
    assert not before.winding_consistent and before.n_duplicate_vertices == 5
    fixed, actions = repair_surface(broken)
    text = "\n".join(actions)
    for word in ("merged", "degenerate", "duplicate", "winding", "NOT filled"):
        assert word in text
    after = inspect_surface(fixed, size_limits=None)
    assert after.winding_consistent and after.n_degenerate_faces == 0
    assert after.n_duplicate_faces == 0 and after.n_duplicate_vertices == 0
    assert len(after.openings) == 2 and len(fixed.faces) == len(tube.faces)


# ----------------------------------------------------------------------------------------------
# volumes
# ----------------------------------------------------------------------------------------------
@needs_shared
@pytest.mark.parametrize("name,scale,n_nodes,n_tets", [("arc", ARC_SCALE, 916, 2700),
                                                       ("stomach", STOMACH_SCALE, 2246, 6728)])
def test_gmsh41_volumes_load_and_have_no_interior_vertices(name, scale, n_nodes, n_tets):
    verts, tets, info = load_volume(TP / f"{name}.msh", scale=scale, return_info=True)
    assert verts.shape == (n_nodes, 3) and tets.shape == (n_tets, 4)
    vol = tet_signed_volumes(verts, tets)
    assert np.all(vol > 0)
    # the tets fill the same solid as the surface file (independent volume)
    surf = _read_binary_stl(TP / f"{name}.stl") * scale
    assert vol.sum() == pytest.approx(abs(_divergence_volume(surf)), rel=2e-3)
    # measured: neither shared volume has a node off its boundary surface
    assert info.n_interior_vertices == 0
    rep = inspect_volume(verts, tets, source=name)
    assert rep.boundary_watertight and not rep.soft_ok
    assert rep.n_slivers > 0 and 0 < rep.radius_ratio_min < 0.1
    with pytest.raises(ValueError, match="no interior vertices") as err:
        load_volume(TP / f"{name}.msh", scale=scale, soft=True)
    assert f"{name}.msh" in str(err.value) and "pressure" in str(err.value)


@needs_shared
def test_inspect_file_texts():
    txt = inspect_file(TP / "stomach.msh", scale=STOMACH_SCALE)
    assert "interior 0" in txt and "NOT POSSIBLE" in txt and "no interior vertices" in txt
    txt = inspect_file(TP / "arc.stl", scale=1.0)  # forgot the scale: reported, not raised
    assert "IMPLAUSIBLE SIZE" in txt and "scale/unit" in txt
    txt = inspect_file(TP / "arc.stl", scale=ARC_SCALE)
    assert "genus 5" in txt and "defects: none found" in txt


@needs_shared
@pytest.mark.parametrize("fmt", ["gmsh22", "gmsh"])
@pytest.mark.parametrize("binary", [False, True])
def test_gmsh_v2_v4_ascii_binary_round_trip(tmp_path, fmt, binary):
    import meshio

    verts, tets = load_volume(TP / "arc.msh", scale=ARC_SCALE)
    out = tmp_path / "arc_copy.msh"
    meshio.write(out, meshio.Mesh(verts, [("tetra", tets)]), file_format=fmt, binary=binary)
    v2, t2 = load_volume(out)
    np.testing.assert_allclose(v2, verts, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(t2, tets)


def test_inverted_tets_are_fixed_and_counted(tmp_path):
    # a 2x2x2-cube Freudenthal-style tetrahedralisation (6 tets per cube, 8 cubes), 1 cm cubes
    g = np.stack(np.meshgrid(*[np.arange(3)] * 3, indexing="ij"), -1).reshape(-1, 3) * 0.01
    idx = lambda i, j, k: (i * 3 + j) * 3 + k  # noqa: E731
    tets = []
    for i in range(2):
        for j in range(2):
            for k in range(2):
                c = [idx(i + a, j + b, k + d) for a in (0, 1) for b in (0, 1) for d in (0, 1)]
                for p in ((1, 3, 7), (1, 5, 7), (2, 3, 7), (2, 6, 7), (4, 5, 7), (4, 6, 7)):
                    tets.append([c[0], c[p[0]], c[p[1]], c[p[2]]])
    tets = np.array(tets)
    vol = tet_signed_volumes(g, tets)
    tets[vol < 0] = tets[vol < 0][:, [0, 1, 3, 2]]
    assert np.all(tet_signed_volumes(g, tets) > 0)
    bad = tets.copy()
    bad[::5] = bad[::5][:, [1, 0, 2, 3]]
    n_flipped = len(bad[::5])
    path = tmp_path / "cube.vtk"
    # write without the writer's own fix to get an inverted file
    import meshio

    meshio.write(path, meshio.Mesh(g, [("tetra", bad)]), file_format="vtk", binary=False)
    with pytest.warns(UserWarning, match=f"fixed {n_flipped} inverted"):
        v2, t2, info = load_volume(path, return_info=True)
    assert info.n_inverted_fixed == n_flipped
    assert np.all(tet_signed_volumes(v2, t2) > 0)
    assert tet_signed_volumes(v2, t2).sum() == pytest.approx(0.02**3, rel=1e-12)
    # one interior node: the cube centre
    assert info.n_interior_vertices == 1
    assert check_soft_volume(v2, t2) == 1
    # write_vtk_tets -> load_volume round trip
    out = write_vtk_tets(tmp_path / "cube_out.vtk", v2, t2)
    v3, t3 = load_volume(out)
    np.testing.assert_allclose(v3, v2, atol=1e-15)
    np.testing.assert_array_equal(t3, t2)


def test_radius_ratio_of_regular_and_flat_tets():
    reg = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], dtype=float) * 0.01
    assert tet_radius_ratio(reg, np.array([[0, 1, 2, 3]]))[0] == pytest.approx(1.0, abs=1e-12)
    flat = np.array([[0, 0, 0], [0.01, 0, 0], [0, 0.01, 0], [0.005, 0.005, 1e-6]])
    assert tet_radius_ratio(flat, np.array([[0, 1, 2, 3]]))[0] < 1e-3


@needs_shared
def test_refinement_matches_drake_and_adds_interior_vertices():
    from pydrake.geometry import MeshSource, RefineVolumeMeshIntoVtkFileContents

    verts, tets = load_volume(TP / "arc.msh", scale=ARC_SCALE)
    before = problematic_simplices(verts, tets)
    assert before["tets"] == len(tets)  # every tet has all four vertices on the boundary
    v2, t2, n_added = refine_volume_for_soft(verts, tets)
    assert problematic_simplices(v2, t2) == {"tets": 0, "faces": 0, "edges": 0}
    assert np.all(tet_signed_volumes(v2, t2) > 0)
    assert tet_signed_volumes(v2, t2).sum() == pytest.approx(tet_signed_volumes(verts, tets).sum(), rel=1e-12)
    key = lambda f: np.unique(np.sort(f, axis=1), axis=0)  # noqa: E731
    np.testing.assert_array_equal(key(tet_boundary_faces(t2)), key(tet_boundary_faces(tets)))
    assert interior_vertex_mask(len(v2), t2).sum() == n_added > 0
    # Drake's own refiner on the same mesh gives the same vertex and tet counts
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        src = write_vtk_tets(Path(d) / "arc.vtk", verts, tets)
        text = RefineVolumeMeshIntoVtkFileContents(MeshSource(str(src)))
    n_pts = int(text.split("POINTS")[1].split()[0])
    n_cells = int(text.split("CELLS")[1].split()[0])
    assert (len(v2), len(t2)) == (n_pts, n_cells)


def _drake_contact_surfaces(vtk_path: Path, centre, radius):
    """Compliant-hydroelastic anatomy (anchored) + rigid sphere -> number of contact surfaces
    and their total area."""
    from pydrake.geometry import (
        AddCompliantHydroelasticProperties,
        AddContactMaterial,
        AddRigidHydroelasticProperties,
        HydroelasticContactRepresentation,
        Mesh,
        ProximityProperties,
        Sphere,
    )
    from pydrake.math import RigidTransform
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, CoulombFriction
    from pydrake.multibody.tree import SpatialInertia
    from pydrake.systems.framework import DiagramBuilder

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=1e-3)
    soft = ProximityProperties()
    AddContactMaterial(dissipation=1.0, point_stiffness=1e4, friction=CoulombFriction(0.3, 0.3),
                       properties=soft)
    AddCompliantHydroelasticProperties(resolution_hint=0.01, hydroelastic_modulus=5e5,
                                       properties=soft)
    plant.RegisterCollisionGeometry(plant.world_body(), RigidTransform(), Mesh(str(vtk_path)),
                                    "anatomy", soft)
    ball = plant.AddRigidBody("ball", SpatialInertia.SolidSphereWithMass(0.01, radius))
    rigid = ProximityProperties()
    AddContactMaterial(dissipation=1.0, point_stiffness=1e4, friction=CoulombFriction(0.3, 0.3),
                       properties=rigid)
    AddRigidHydroelasticProperties(resolution_hint=radius / 2, properties=rigid)
    plant.RegisterCollisionGeometry(ball, RigidTransform(), Sphere(radius), "ball", rigid)
    plant.Finalize()
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    plant.SetFreeBodyPose(plant.GetMyContextFromRoot(ctx), ball, RigidTransform(np.asarray(centre)))
    query = scene_graph.get_query_output_port().Eval(scene_graph.GetMyContextFromRoot(ctx))
    surfaces = query.ComputeContactSurfaces(HydroelasticContactRepresentation.kPolygon)
    return len(surfaces), sum(s.total_area() for s in surfaces)


@needs_shared
def test_drake_rejects_raw_shared_volume_and_loads_refined_arc(tmp_path):
    verts, tets = load_volume(TP / "arc.msh", scale=ARC_SCALE)
    raw = write_vtk_tets(tmp_path / "arc_raw.vtk", verts, tets)
    # Drake agrees with check_soft_volume: no interior vertex -> no pressure field
    with pytest.raises(RuntimeError, match="interior"):
        _drake_contact_surfaces(raw, [0, 0, 1.0], 0.003)
    with pytest.raises(ValueError, match="no interior vertices"):
        convert_volume_to_vtk(TP / "arc.msh", tmp_path / "x.vtk", scale=ARC_SCALE)
    info = convert_volume_to_vtk(TP / "arc.msh", tmp_path / "arc_soft.vtk", scale=ARC_SCALE,
                                 refine=True)
    assert info.n_interior_vertices > 0 and any("refined" in n for n in info.notes)
    head = (tmp_path / "arc_soft.vtk").read_text().splitlines()[:5]
    assert head[2] == "ASCII" and head[3] == "DATASET UNSTRUCTURED_GRID"
    # a 3 mm sphere centred on a wall vertex touches the soft wall ...
    surf = load_surface(TP / "arc.stl", scale=ARC_SCALE)
    n, area = _drake_contact_surfaces(tmp_path / "arc_soft.vtk", surf.vertices[0], 0.003)
    assert n == 1 and area > 1e-6
    # ... and one 0.5 m away does not
    n, area = _drake_contact_surfaces(tmp_path / "arc_soft.vtk", surf.vertices[0] + [0.5, 0, 0], 0.003)
    assert n == 0


@needs_shared
def test_stomach_volume_rejected_for_soft_use_with_reason(tmp_path):
    with pytest.raises(ValueError) as err:
        convert_volume_to_vtk(TP / "stomach.msh", tmp_path / "s.vtk", scale=STOMACH_SCALE)
    msg = str(err.value)
    assert "stomach.msh" in msg and "no interior vertices" in msg and "soft" in msg
    assert not (tmp_path / "s.vtk").exists()

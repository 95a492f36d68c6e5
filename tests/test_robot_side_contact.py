"""Robot-side compliance (``hydroelastic_robot_side``, ``environment.compliance: robot``).

Independent references: the Winkler-layer pressure integral in closed form for a capsule lying on
a flat wall, F = (E_c / h) [(4/3) L sqrt(2 r) delta^(3/2) + pi r delta^2] (the cylinder part of
length L and the two hemispherical ends, a sphere), against the pressure Drake integrates on its
contact surfaces, for the tissue-side model (compliant two-layer slab, rigid capsule) and the
robot-side model (rigid slab surface, compliant capsule with E_r = (E_c / h) r).  Both are exact
only to first order in delta / r (docs/contact.md); delta / r = 2.5 % here.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from pydrake.geometry import HydroelasticContactRepresentation
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.systems.framework import DiagramBuilder

from magdrake.models.anatomy import tet_mesh
from magdrake.models.anatomy.data_model import Anatomy
from magdrake.plant.anatomy_contact import (ContactMaterial, add_anatomy_contact, robot_side_hydroelastic_modulus,
                                            tissue_hydroelastic_modulus)
from magdrake.plant.capsule import CapsuleSpec, add_capsule

E, NU, H_WALL = 1.0e5, 0.3, 0.004          # the stomach's tissue
R, LENGTH = 0.006, 0.025                   # the case III capsule (radius, total length)


def slab_anatomy(half=0.03, spacing=0.0015, thickness=H_WALL) -> Anatomy:
    """A flat wall z in [-h, 0] of two tet layers (vertices at z = 0, -h/2, -h): each hex of a
    structured grid split into 6 tets; wall_* is its boundary (outward normals)."""
    xs = np.arange(-half, half + 1e-12, spacing)
    zs = np.array([-thickness, -0.5 * thickness, 0.0])
    n = len(xs)
    idx = lambda i, j, k: (k * n + j) * n + i  # noqa: E731
    v = np.array([[xs[i], xs[j], zs[k]] for k in range(3) for j in range(n) for i in range(n)])
    tets = []
    for k in range(2):
        for j in range(n - 1):
            for i in range(n - 1):
                c = [idx(i + a, j + b, k + d) for d in (0, 1) for b in (0, 1) for a in (0, 1)]
                # Kuhn split of the cube along its diagonal c0-c7
                for p in ((1, 3), (3, 2), (2, 6), (6, 4), (4, 5), (5, 1)):
                    t = [c[0], c[p[0]], c[p[1]], c[7]]
                    a0, a1, a2, a3 = v[t]
                    if np.linalg.det(np.array([a1 - a0, a2 - a0, a3 - a0])) < 0:
                        t[1], t[2] = t[2], t[1]
                    tets.append(t)
    tets = np.array(tets)
    faces = tet_mesh.tet_boundary_faces(tets)
    used = np.unique(faces)
    remap = np.full(len(v), -1)
    remap[used] = np.arange(len(used))
    return Anatomy(name="slab", params={"wall_thickness": thickness}, wall_vertices=v[used],
                   wall_faces=remap[faces], lumen_vertices=np.zeros((0, 3)), lumen_faces=np.zeros((0, 3), int),
                   tet_vertices=v, tets=tets, branches=[], targets={}, entry_points={})


def closed_form_force(delta, slope=E / H_WALL, r=R, length=LENGTH):
    """Winkler layer p = slope * depth under a capsule lying flat, pressed by delta."""
    lc = length - 2 * r
    return slope * (4.0 / 3.0 * lc * math.sqrt(2 * r) * delta ** 1.5 + math.pi * r * delta ** 2)


def surface_force(method, delta, anatomy, resolution=R / 16):
    """|integral of p n dA| over Drake's contact surfaces with the capsule pressed by delta."""
    builder = DiagramBuilder()
    plant, sg = AddMultibodyPlant(MultibodyPlantConfig(time_step=2e-3), builder)
    spec = CapsuleSpec("capsule", 0.0086, (6e-7, 6e-7, 6e-7), 2 * R, LENGTH, 0.13)
    h = add_capsule(plant, spec)
    h.config = spec  # the contact builder reads the robot's diameter from its config
    contact = add_anatomy_contact(plant, sg, anatomy, method=method, robots=[h], rod_resolution_hint=resolution,
                                  material=ContactMaterial(friction=0.1, tissue_youngs_modulus=E,
                                                           tissue_poisson_ratio=NU))
    plant.Finalize()
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    plant.SetFreeBodyPose(plant.GetMyMutableContextFromRoot(ctx), h.body, RigidTransform([0.0, 0.0, R - delta]))
    query = sg.get_query_output_port().Eval(sg.GetMyContextFromRoot(ctx))
    F = np.zeros(3)
    for s in query.ComputeContactSurfaces(HydroelasticContactRepresentation.kTriangle):
        mesh, e = s.tri_mesh_W(), s.tri_e_MN()
        for f in range(mesh.num_triangles()):
            el = mesh.element(f)
            p = np.mean([e.EvaluateAtVertex(el.vertex(i)) for i in range(3)])
            F += mesh.area(f) * p * mesh.face_normal(f)
    return float(np.linalg.norm(F)), contact


@pytest.fixture(scope="module")
def slab():
    return slab_anatomy()


def test_robot_side_modulus_closed_form():
    # E_r = (E_c / h) r; the tissue's E_h / H with H = h / 2 is the same slope E_c / h
    assert robot_side_hydroelastic_modulus(E, NU, thickness=H_WALL, robot_radius=R) == pytest.approx(1.5e5, rel=1e-12)
    Eh = tissue_hydroelastic_modulus(E, NU, thickness=H_WALL)
    assert Eh / (0.5 * H_WALL) * R == pytest.approx(1.5e5, rel=1e-12)
    Ec = E * (1 - NU) / ((1 + NU) * (1 - 2 * NU))
    assert robot_side_hydroelastic_modulus(E, NU, thickness=H_WALL, robot_radius=R, confined=True) == \
        pytest.approx(Ec / H_WALL * R, rel=1e-12)
    with pytest.raises(ValueError):
        robot_side_hydroelastic_modulus(E, NU, thickness=H_WALL, robot_radius=0.0)


@pytest.mark.parametrize("delta", [0.15e-3, 0.30e-3])
def test_both_sides_give_the_winkler_force(slab, delta):
    ref = closed_form_force(delta)
    f_tissue, _ = surface_force("hydroelastic_tissue", delta, slab)
    f_robot, c = surface_force("hydroelastic_robot_side", delta, slab)
    assert c.robot_hydroelastic_moduli == {"capsule": pytest.approx(1.5e5)}
    # first order in delta / r (2.5-5 %) and the polygonal capsule (r / 16: its flats 3 um inside r);
    # measured: tissue -2.5 % / -2.0 %, robot side -3.0 % / -3.0 %
    assert f_tissue == pytest.approx(ref, rel=0.04)
    assert f_robot == pytest.approx(ref, rel=0.04)
    assert f_robot == pytest.approx(f_tissue, rel=0.02)


@pytest.mark.parametrize("delta", [0.15e-3, 0.30e-3])
def test_both_sides_agree_at_the_scenario_tessellation(slab, delta):
    # The scenarios' capsule tessellation (r / 4, 26 sides) is far from the round capsule at these
    # depths (-35 % / -17 % against the closed form, in both models alike), but the two models see
    # the same polygon: measured 0.01 % and 1.8 % apart.
    f_tissue, _ = surface_force("hydroelastic_tissue", delta, slab, resolution=R / 4)
    f_robot, _ = surface_force("hydroelastic_robot_side", delta, slab, resolution=R / 4)
    assert f_robot == pytest.approx(f_tissue, rel=0.025)


def test_the_old_rigid_wall_model_is_not_the_tissue(slab):
    # hydroelastic_wall (a 50 MPa capsule) is a different law: the check above can fail.
    f_wall, _ = surface_force("hydroelastic_wall", 0.15e-3, slab)
    assert f_wall > 10 * closed_form_force(0.15e-3)


def test_compliance_field_validation():
    from magdrake.scenario_io import ScenarioError, load_scenario

    assert load_scenario("case3_dual_arm", []).environment.compliance == "tissue"  # the default
    assert load_scenario("case3_dual_arm", ["environment.compliance=robot"]).environment.compliance == "robot"
    with pytest.raises(ScenarioError, match="compliance"):
        load_scenario("case3_dual_arm", ["environment.compliance=robot", "environment.model=rigid"])
    with pytest.raises(ScenarioError, match="compliance"):
        load_scenario("case3_dual_arm", ["environment.compliance=wall"])


def test_builder_maps_compliance_to_the_method():
    from magdrake.builders.anatomy import contact_method
    from magdrake.environment_anatomy import load_environment_anatomy
    from magdrake.scenario_io import load_scenario

    env = load_scenario("case3_dual_arm", ["environment.compliance=robot"]).environment
    a = load_environment_anatomy(env)
    assert contact_method(env, a) == "hydroelastic_robot_side"
    env2 = load_scenario("case3_dual_arm", []).environment
    assert contact_method(env2, a) == "hydroelastic_tissue"


@pytest.mark.parametrize("method", ["hydroelastic_tissue"])
def test_scene_graph_changes_no_property_at_context_allocation(slab, method):
    # with_scene_graph_defaults fills in what SceneGraph back-fills when it allocates a Context, so
    # the allocation re-registers nothing (no second pressure-field computation) and the
    # properties the contact uses are the ones Drake would have ended with anyway.
    builder = DiagramBuilder()
    plant, sg = AddMultibodyPlant(MultibodyPlantConfig(time_step=2e-3), builder)
    spec = CapsuleSpec("capsule", 0.0086, (6e-7, 6e-7, 6e-7), 2 * R, LENGTH, 0.13)
    h = add_capsule(plant, spec)
    h.config = spec
    contact = add_anatomy_contact(plant, sg, slab, method=method, robots=[h])
    plant.Finalize()
    diagram = builder.Build()
    model = sg.model_inspector()
    ctx = diagram.CreateDefaultContext()
    inspector = sg.get_query_output_port().Eval(sg.GetMyContextFromRoot(ctx)).inspector()
    gids = list(contact.geometry_ids) + list(plant.GetCollisionGeometriesForBody(h.body))
    for g in gids:
        before, after = model.GetProximityProperties(g), inspector.GetProximityProperties(g)
        assert str(before) == str(after), g
        for group in after.GetGroupNames():
            assert set(before.GetPropertiesInGroup(group)) == set(after.GetPropertiesInGroup(group))
    # and without the fill Drake would have added the point stiffness (the test can fail)
    from pydrake.geometry import ProximityProperties
    bare = ProximityProperties()
    bare.AddProperty("material", "hunt_crossley_dissipation", 5.0)
    from magdrake.plant.anatomy_contact import with_scene_graph_defaults
    filled = with_scene_graph_defaults(ProximityProperties(bare), sg)
    assert filled.HasProperty("material", "point_contact_stiffness") and not bare.HasProperty(
        "material", "point_contact_stiffness")

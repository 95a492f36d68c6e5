"""``ContactMonitor`` (per-step contact read-out, issue 3 speed work) against a closed form.

A rigid box of mass m and footprint A rests on a compliant hydroelastic half-space of modulus E
and slab thickness h.  Drake's half-space pressure field is p = E d / h at depth d (linear in
depth), so at rest the bottom face carries the weight, E (d / h) A = m g, and

    normal force = m g,   friction force = 0,   penetration d = m g h / (E A) = p_max / |grad p|.

The monitor's per-step normal and friction parts are also recomputed here from the contact
surface with numpy (area-weighted mean normal of the same sampled faces, the pressure maximum
over the same sampled vertices), so the float arithmetic of the monitor is checked term by term.
"""
from __future__ import annotations

import numpy as np
from pydrake.geometry import (AddCompliantHydroelasticPropertiesForHalfSpace, AddContactMaterial,
                              AddRigidHydroelasticProperties, Box, HalfSpace, ProximityProperties)
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, CoulombFriction
from pydrake.multibody.tree import SpatialInertia, UnitInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from magdrake.systems.contact_monitor import COLUMNS, ContactMonitor, MonitoredRobot

MASS, SIDE, E, H, G = 0.2, 0.04, 2.0e5, 0.01, 9.81


def _setup():
    builder = DiagramBuilder()
    plant, sg = AddMultibodyPlantSceneGraph(builder, time_step=1e-3)
    body = plant.AddRigidBody("box", SpatialInertia(MASS, np.zeros(3), UnitInertia.SolidBox(SIDE, SIDE, SIDE)))
    rigid = ProximityProperties()
    AddRigidHydroelasticProperties(SIDE / 4, rigid)
    AddContactMaterial(dissipation=5.0, friction=CoulombFriction(0.5, 0.5), properties=rigid)
    g_box = plant.RegisterCollisionGeometry(body, RigidTransform(), Box(SIDE, SIDE, SIDE), "box", rigid)
    soft = ProximityProperties()
    AddCompliantHydroelasticPropertiesForHalfSpace(H, E, soft)
    AddContactMaterial(dissipation=5.0, friction=CoulombFriction(0.5, 0.5), properties=soft)
    g_floor = plant.RegisterCollisionGeometry(plant.world_body(), RigidTransform(), HalfSpace(), "floor", soft)
    plant.Finalize()
    mon = builder.AddSystem(ContactMonitor([MonitoredRobot("box", [g_box], [g_box])], [g_floor], 1e-3))
    builder.Connect(plant.get_contact_results_output_port(), mon.GetInputPort("contact_results"))
    diagram = builder.Build()
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    plant.SetFreeBodyPose(plant.GetMyMutableContextFromRoot(ctx), body, RigidTransform([0, 0, SIDE / 2 - 3e-5]))  # a vertex exactly on the plane trips Drake
    sim.Initialize()
    return sim, plant, mon


def test_resting_box_on_a_compliant_half_space():
    sim, plant, mon = _setup()
    sim.AdvanceTo(0.6)
    ctx = sim.get_context()
    mc = mon.GetMyContextFromRoot(ctx)
    out = dict(zip(COLUMNS, mon.GetOutputPort("contact").Eval(mc)))
    W = MASS * G
    d = W * H / (E * SIDE**2)
    assert out["contact_count"] == 1
    np.testing.assert_allclose(out["contact_normal_N"], W, rtol=1e-4)
    assert out["contact_friction_N"] < 0.01 * W  # the sampled faces include the thin side strips
    assert out["tip_contact_normal_N"] == out["contact_normal_N"]
    np.testing.assert_allclose(out["max_penetration_m"], d, rtol=1e-3)
    summary = mon.summary(mc, 1e-3)["box"]
    assert summary["collision_count"] == 1 and summary["first_contact_time_s"] is not None
    assert summary["max_penetration_m"] >= out["max_penetration_m"]
    # the same quantities recomputed with numpy from the contact surface of the current step
    res = plant.get_contact_results_output_port().Eval(plant.GetMyContextFromRoot(ctx))
    info = res.hydroelastic_contact_info(0)
    s = info.contact_surface()
    mesh = s.tri_mesh_W() if s.is_triangle() else s.poly_mesh_W()
    field = s.tri_e_MN() if s.is_triangle() else s.poly_e_MN()
    faces = range(0, mesh.num_faces(), max(1, mesh.num_faces() // 8))
    n = sum(mesh.area(f) * np.asarray(mesh.face_normal(f)) for f in faces)
    n /= np.linalg.norm(n)
    F = np.asarray(info.F_Ac_W().translational())
    fn_ref, ft_ref = abs(F @ n), np.linalg.norm(F - (F @ n) * n)
    verts = range(0, mesh.num_vertices(), max(1, mesh.num_vertices() // 16))
    p_max = max(field.EvaluateAtVertex(v) for v in verts)
    grad = s.EvaluateGradE_M_W(0) if s.HasGradE_M() else s.EvaluateGradE_N_W(0)
    np.testing.assert_allclose(np.linalg.norm(grad), E / H, rtol=1e-9)  # Drake's half-space field
    fn, ft, depth = mon._hydro_parts(info, s)
    np.testing.assert_allclose([fn, ft, depth], [fn_ref, ft_ref, p_max / np.linalg.norm(grad)], rtol=1e-12,
                               atol=1e-15)


def test_no_contact_leaves_zeros_and_no_episode():
    sim, plant, mon = _setup()
    body = plant.GetBodyByName("box")
    ctx = sim.get_mutable_context()
    plant.SetFreeBodyPose(plant.GetMyMutableContextFromRoot(ctx), body, RigidTransform([0, 0, 1.0]))
    sim.AdvanceTo(0.05)  # falls 12 mm from 1 m: never in contact
    mc = mon.GetMyContextFromRoot(sim.get_context())
    assert np.all(mon.GetOutputPort("contact").Eval(mc) == 0.0)
    s = mon.summary(mc, 1e-3)["box"]
    assert s["collision_count"] == 0 and s["first_contact_time_s"] is None and s["max_contact_force_N"] == 0.0


def test_a_tipless_robot_has_no_tip_columns_and_no_tip_metric():
    # a robot without a tip body (a capsule): no tip_* columns, no tip metric
    from magdrake.systems.contact_monitor import COLUMNS_NO_TIP

    tipless = ContactMonitor([MonitoredRobot("cap", [1])], [2], 1e-3)
    assert tipless.columns == [f"cap.{c}" for c in COLUMNS_NO_TIP] and not any("tip" in c for c in tipless.columns)
    assert tipless.GetOutputPort("contact").size() == len(COLUMNS_NO_TIP)
    assert "max_tip_contact_force_N" not in tipless.summary(tipless.CreateDefaultContext(), 1e-3)["cap"]

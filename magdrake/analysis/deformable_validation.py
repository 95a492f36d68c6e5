"""Validation set-ups of the FEM tissue (Drake DeformableModel), shared by tests and benchmarks.

Each function builds a small plant, runs it to rest and returns what was measured; the
references (Hertz, Euler-Bernoulli, the weight) are computed by the callers, independently:

* :func:`sphere_indentation`: a rigid sphere (radius R, frictionless, on a vertical prismatic
  joint, its weight F the only load) resting on an FEM block whose bottom face is held by a wall
  boundary condition; returns the depth of the sphere's lowest point below the undeformed top face.
* :func:`cantilever_sag`: a square FEM beam clamped at x = 0 (wall boundary condition), sagging
  under gravity; returns the deflection of the free end's centre line (mean of its end-face vertices).
* :func:`capsule_on_wall`: a free capsule (weight, buoyancy as an upward force) resting on an FEM
  wall patch held on its underside; returns the total deformable contact force.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..models.fem_mesh import box_tet_mesh
from ..plant.deformable_tissue import (DeformableTissueParams, add_deformable_tissue, deformable_contact_force,
                                       set_rigid_contact_for_deformable, tissue_displacements)

__all__ = ["Measured", "sphere_indentation", "cantilever_sag", "capsule_on_wall", "hertz_depth",
           "euler_bernoulli_cantilever_tip"]


@dataclass
class Measured:
    value: float
    num_elements: int
    cpu_s: float
    sim_time_s: float
    extra: dict


def hertz_depth(force: float, radius: float, youngs_modulus: float, poisson_ratio: float) -> float:
    """Hertz: rigid sphere on an elastic half-space, F = 4/3 E* sqrt(R) d^(3/2), E* = E / (1 - nu^2)."""
    e_star = youngs_modulus / (1.0 - poisson_ratio ** 2)
    return (3.0 * force / (4.0 * e_star * np.sqrt(radius))) ** (2.0 / 3.0)


def euler_bernoulli_cantilever_tip(density: float, g: float, length: float, width: float, height: float,
                                   youngs_modulus: float) -> float:
    """Tip deflection of a clamped beam under its own weight q = rho g A: q L^4 / (8 E I)."""
    q = density * g * width * height
    inertia = width * height ** 3 / 12.0
    return q * length ** 4 / (8.0 * youngs_modulus * inertia)


def _plant(dt: float, gravity=True):
    from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
    from pydrake.systems.framework import DiagramBuilder

    b = DiagramBuilder()
    plant, sg = AddMultibodyPlant(MultibodyPlantConfig(time_step=dt, discrete_contact_approximation="sap"), b)
    if not gravity:
        plant.mutable_gravity_field().set_gravity_vector([0.0, 0.0, 0.0])
    return b, plant, sg


def sphere_indentation(cells, *, radius=0.01, force=1.0, youngs_modulus=1e5, poisson_ratio=0.45,
                       material_model="linear_corotated", block=(0.06, 0.06, 0.03), grading=4.0,
                       dt=0.002, duration=0.25, block_density=100.0) -> Measured:
    """Sphere of weight ``force`` (N) on an FEM block of ``cells`` (nx, ny, nz) graded cells."""
    from pydrake.geometry import Sphere
    from pydrake.math import RigidTransform
    from pydrake.multibody.tree import PrismaticJoint, SpatialInertia
    from pydrake.systems.analysis import Simulator

    b, plant, sg = _plant(dt)
    L, W, H = block
    v, t = box_tet_mesh([L, W, H], cells, origin=(-L / 2, -W / 2, -H), focus=(0.0, 0.0, 0.0), ratio=grading)
    # Light block (its own weight compresses the top by rho g H^2 / 2E, 4 um here) and heavy
    # damping: only the static state matters.
    p = DeformableTissueParams(youngs_modulus=youngs_modulus, poisson_ratio=poisson_ratio, density=block_density,
                               mass_damping=5.0, stiffness_damping=0.01, material_model=material_model)
    tissue = add_deformable_tissue(plant, v, t, p, name="block", friction=0.0,
                                   walls=[((0.0, 0.0, -H + 1e-3 * H / cells[2]), (0.0, 0.0, 1.0))])
    g = 9.81
    sph = plant.AddRigidBody("sphere", SpatialInertia.SolidSphereWithMass(force / g, radius))
    # Critical-ish damping of the sphere on the Hertz stiffness ~ F / d: only the rest state matters.
    joint = plant.AddJoint(PrismaticJoint("z", plant.world_frame(), sph.body_frame(), [0, 0, 1], damping=20.0))
    gid = plant.RegisterCollisionGeometry(sph, RigidTransform(), Sphere(radius), "sphere",
                                          __import__("pydrake.geometry", fromlist=["ProximityProperties"]).ProximityProperties())
    set_rigid_contact_for_deformable(plant, sg, [gid], friction=0.0, resolution_hint=radius / 8.0, modulus=1e8,
                                     dissipation=0.0)
    plant.Finalize()
    diagram = b.Build()
    sim = Simulator(diagram)
    pc = plant.GetMyMutableContextFromRoot(sim.get_mutable_context())
    joint.set_translation(pc, radius)
    c0 = time.process_time()
    sim.AdvanceTo(duration)
    cpu = time.process_time() - c0
    depth = radius - joint.get_translation(pc)
    u = tissue_displacements(plant, pc, tissue)
    f = deformable_contact_force(plant, pc, tissue)
    return Measured(value=float(depth), num_elements=tissue.num_elements, cpu_s=cpu, sim_time_s=duration,
                    extra={"velocity": float(joint.get_translation_rate(pc)), "contact_force": f.tolist(),
                           "max_displacement": float(np.linalg.norm(u, axis=1).max())})


def cantilever_sag(cells, *, length=0.1, width=0.01, youngs_modulus=1e7, poisson_ratio=0.3, density=1000.0,
                   material_model="linear_corotated", dt=0.01, duration=0.3, mass_damping=100.0) -> Measured:
    """A ``length`` x ``width`` x ``width`` beam of ``cells`` cells clamped at x = 0, under gravity."""
    from pydrake.systems.analysis import Simulator

    b, plant, sg = _plant(dt)
    v, t = box_tet_mesh([length, width, width], cells, origin=(0.0, -width / 2, -width / 2))
    p = DeformableTissueParams(youngs_modulus=youngs_modulus, poisson_ratio=poisson_ratio, density=density,
                               mass_damping=mass_damping, stiffness_damping=0.0, material_model=material_model)
    tissue = add_deformable_tissue(plant, v, t, p, name="beam", walls=[((1e-3 * length / cells[0], 0, 0), (1, 0, 0))])
    plant.Finalize()
    diagram = b.Build()
    sim = Simulator(diagram)
    pc = plant.GetMyMutableContextFromRoot(sim.get_mutable_context())
    c0 = time.process_time()
    sim.AdvanceTo(duration)
    cpu = time.process_time() - c0
    u = tissue_displacements(plant, pc, tissue)
    end = np.abs(v[:, 0] - length) < 1e-9
    sim.AdvanceTo(duration + 5 * dt)
    u2 = tissue_displacements(plant, pc, tissue)
    return Measured(value=float(-u2[end, 2].mean()), num_elements=tissue.num_elements, cpu_s=cpu,
                    sim_time_s=duration, extra={"change_last_steps": float(np.abs(u2[end, 2] - u[end, 2]).max())})


def capsule_on_wall(cells=(12, 8, 2), *, patch=(0.06, 0.04, 0.006), mass=0.0086, buoyancy=0.0148, diameter=0.012,
                    length=0.025, youngs_modulus=1e5, poisson_ratio=0.3, friction=0.1, dt=0.002,
                    duration=0.4, material_model="linear_corotated", wall: str = "fem",
                    robot_modulus: float = 1e8) -> Measured:
    """A free capsule (axis along x) resting on an FEM patch whose underside is held; buoyancy as a
    constant upward force on the capsule.  Returns the total wall contact force (z, N); ``extra``
    has ``depth``, how far the capsule's lowest point sits below the undeformed top face (m).

    ``wall="hydroelastic"``: the same slab as a static compliant hydroelastic box instead (magdrake's
    soft-tissue model, docs/environment.md: E_h = E H / h = E / 2 with H the box's half thickness,
    the capsule rigid hydroelastic), for a like-for-like comparison.  ``robot_modulus``: the
    capsule's compliant field against the FEM (Pa; the scenarios use 1e7, 1e8 diverges at 4 ms)."""
    from pydrake.geometry import Capsule, ProximityProperties
    from pydrake.math import RigidTransform, RotationMatrix
    from pydrake.multibody.math import SpatialForce
    from pydrake.multibody.plant import ExternallyAppliedSpatialForce
    from pydrake.multibody.tree import SpatialInertia, UnitInertia
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.primitives import ConstantValueSource
    from pydrake.common.value import AbstractValue

    if wall not in ("fem", "hydroelastic"):
        raise ValueError(f"wall: expected 'fem' or 'hydroelastic', got {wall!r}")
    b, plant, sg = _plant(dt)
    L, W, H = patch
    r = 0.5 * diameter
    body = plant.AddRigidBody("capsule", SpatialInertia(mass, [0, 0, 0], UnitInertia.SolidCapsule(r, length - 2 * r,
                                                                                                  [1, 0, 0])))
    X_BG = RigidTransform(RotationMatrix.MakeYRotation(np.pi / 2))
    tissue = None
    if wall == "fem":
        v, t = box_tet_mesh([L, W, H], cells, origin=(-L / 2, -W / 2, -H))
        p = DeformableTissueParams(youngs_modulus=youngs_modulus, poisson_ratio=poisson_ratio, density=1040.0,
                                   material_model=material_model)
        tissue = add_deformable_tissue(plant, v, t, p, name="wall", friction=friction,
                                       walls=[((0.0, 0.0, -H + 1e-3 * H / cells[2]), (0.0, 0.0, 1.0))])
        gid = plant.RegisterCollisionGeometry(body, X_BG, Capsule(r, length - 2 * r), "capsule", ProximityProperties())
        set_rigid_contact_for_deformable(plant, sg, [gid], friction=friction, resolution_hint=0.25 * r,
                                         modulus=robot_modulus)
    else:
        from pydrake.geometry import AddCompliantHydroelasticProperties, AddContactMaterial, AddRigidHydroelasticProperties, Box
        from pydrake.multibody.plant import CoulombFriction

        cw = ProximityProperties()
        AddContactMaterial(dissipation=5.0, friction=CoulombFriction(friction, friction), properties=cw)
        AddCompliantHydroelasticProperties(L / cells[0], 0.5 * youngs_modulus, cw)
        plant.RegisterCollisionGeometry(plant.world_body(), RigidTransform([0.0, 0.0, -H / 2]), Box(L, W, H), "wall", cw)
        cc = ProximityProperties()
        AddContactMaterial(dissipation=5.0, friction=CoulombFriction(friction, friction), properties=cc)
        AddRigidHydroelasticProperties(0.25 * r, cc)
        plant.RegisterCollisionGeometry(body, X_BG, Capsule(r, length - 2 * r), "capsule", cc)
    plant.Finalize()
    f = ExternallyAppliedSpatialForce()
    f.body_index = body.index()
    f.p_BoBq_B = np.zeros(3)
    f.F_Bq_W = SpatialForce(np.zeros(3), np.array([0.0, 0.0, buoyancy]))
    src = b.AddSystem(ConstantValueSource(AbstractValue.Make([f])))
    b.Connect(src.get_output_port(), plant.get_applied_spatial_force_input_port())
    diagram = b.Build()
    sim = Simulator(diagram)
    pc = plant.GetMyMutableContextFromRoot(sim.get_mutable_context())
    plant.SetFreeBodyPose(pc, body, RigidTransform([0.0, 0.0, r + 2e-4]))
    c0 = time.process_time()
    sim.AdvanceTo(duration)
    cpu = time.process_time() - c0
    if tissue is not None:
        F = deformable_contact_force(plant, pc, tissue)
        u_max = float(np.linalg.norm(tissue_displacements(plant, pc, tissue), axis=1).max())
    else:
        cr = plant.get_contact_results_output_port().Eval(pc)
        F = np.zeros(3)
        for i in range(cr.num_hydroelastic_contacts()):
            info = cr.hydroelastic_contact_info(i)
            sign = 1.0 if plant.GetBodyFromFrameId(sg.model_inspector().GetFrameId(
                info.contact_surface().id_M())).index() == body.index() else -1.0
            F += sign * np.asarray(info.F_Ac_W().translational())   # on the capsule
        u_max = 0.0
    vel = plant.EvalBodySpatialVelocityInWorld(pc, body).translational()
    depth = r - float(plant.EvalBodyPoseInWorld(pc, body).translation()[2])
    return Measured(value=float(F[2]), num_elements=tissue.num_elements if tissue is not None else 0, cpu_s=cpu,
                    sim_time_s=duration, extra={"force": F.tolist(), "speed": float(np.linalg.norm(vel)),
                                                "max_displacement": u_max, "depth": depth,
                                                "rtf_cpu": duration / cpu if cpu > 0 else float("inf")})

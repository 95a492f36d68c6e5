"""The scenario's anatomy in the plant: loading, checks at load time, contact model, sheath.

``environment.anatomy`` is ``none``, ``floor``, a bundled anatomy name (``magdrake list``
shows them; files in ``anatomies/``) or a mesh file: a surface (STL, OBJ, PLY) or a tetrahedral
volume (Gmsh ``.msh`` v2/v4, legacy VTK).  A relative path is looked up in the working directory,
then in the bundled ``anatomies/`` folder.  ``unit`` and ``scale`` convert the file to metres
(they also scale a bundled anatomy, e.g. 1.3 for a distended stomach) and ``pose`` places it.

Contact models (``environment.model`` and ``environment.contact_method``, details and figures in
:mod:`magdrake.plant.anatomy_contact` and docs/contact.md):

* ``soft`` -> ``hydroelastic_tissue``: the tissue volume is compliant hydroelastic with
  E_h = E_c H / h from ``youngs_modulus`` and ``poisson_ratio``
  (:func:`~magdrake.plant.anatomy_contact.tissue_hydroelastic_modulus`); robots are rigid
  hydroelastic.  Needs a tissue volume with interior vertices (bundled anatomies have one; an
  imported surface needs ``environment.volume``).
* ``soft`` with ``compliance: robot`` -> ``hydroelastic_robot_side``: the same tissue, its compliance
  moved to the robots: the rigid wall surface against robots whose compliant modulus
  E_r = (E_c / h) r gives the tissue's pressure slope
  (:func:`~magdrake.plant.anatomy_contact.robot_side_hydroelastic_modulus`).  The same force law to
  first order in penetration / robot radius, a cheaper query and no tissue pressure field to
  build (docs/contact.md).
* ``rigid`` -> ``hydroelastic_wall``: the closed wall surface is rigid hydroelastic (non-convex is
  fine), robots compliant (rods: their Young's modulus; capsules: 50 MPa), or ``wall_boxes``:
  point contact with convex tiles built from the exact centerline (bundled tubular anatomies,
  fixed, continuum robots only).

``fixed: false`` makes the anatomy a free rigid body of ``mass`` (inertia of the tissue volume,
uniform density) resting on a rigid table (a half-space just below its lowest point, friction
``environment.friction``): a phantom that can slide.

The catheter part outside the body (behind the anatomy's entry point) is locked straight by
:class:`~magdrake.plant.anatomy_contact.SheathLock` (``environment.sheath``); the run loop calls
:meth:`EnvironmentSetup.between_chunks` every ``max_chunk`` seconds of simulated time.
"""
from __future__ import annotations

import numpy as np

from ..environment_anatomy import (CONTACT_METHODS, SPECIAL, bundled_anatomy_names, bundled_target_names,
                                  check_environment, load_environment_anatomy, resolve_mesh_file)
from ..environment_anatomy import contact_method as _configured_method
from ..models.anatomy import tet_mesh
from ..models.anatomy.data_model import Anatomy
from .environment_setup import EnvironmentSetup

# Loading and load-time checks live in magdrake.environment_anatomy (the config layer uses them);
# they are re-exported here with the plant side.
__all__ = ["SPECIAL", "CONTACT_METHODS", "EnvironmentSetup", "resolve_mesh_file", "load_environment_anatomy",
           "check_environment", "contact_method", "add_environment_anatomy", "bundled_anatomy_names",
           "bundled_target_names"]


def contact_method(env, anatomy: Anatomy) -> str:
    """The plant contact method of ``env``: ``environment.contact_method`` resolved by the model
    (:func:`magdrake.environment_anatomy.contact_method`), with ``compliance: robot`` turning the
    soft tissue into ``hydroelastic_robot_side`` (rigid wall, robots with the tissue's pressure slope)."""
    method = _configured_method(env, anatomy)
    if method == "hydroelastic_tissue" and getattr(env, "compliance", "tissue") == "robot":
        return "hydroelastic_robot_side"
    return method


def _mass_properties(anat: Anatomy, mass: float):
    """Centre of mass and inertia (about it, anatomy frame) of the tissue, uniform density."""
    import trimesh

    if len(anat.tets):
        v, t = anat.tet_vertices, anat.tets
        faces = tet_mesh.tet_boundary_faces(t)
        mesh = trimesh.Trimesh(v, faces, process=False)
    else:
        mesh = trimesh.Trimesh(anat.wall_vertices, anat.wall_faces, process=False)
    vol = abs(float(mesh.volume))
    if not (mesh.is_watertight and vol > 0):
        # not closed: a thin shell; inertia of the vertex cloud (equal masses).
        p = np.asarray(mesh.vertices)
        c = p.mean(axis=0)
        d = p - c
        I = (np.eye(3) * np.einsum("ij,ij->", d, d) - d.T @ d) * mass / len(p)
        return c, I
    c = np.asarray(mesh.center_mass)
    I = np.asarray(mesh.moment_inertia) * (mass / vol)  # trimesh: unit density, about the centre of mass
    return c, I


def _entry_for_rod(anat: Anatomy, X_WA, X_WE, name: str = ""):
    """World entry point and direction of a rod: the named one, else the nearest to its axis."""
    if not anat.entry_points:
        return None
    R, p = X_WA.rotation().matrix(), X_WA.translation()
    a0, ax = X_WE.translation(), X_WE.rotation().matrix()[:, 0]
    best = None
    for n, e in anat.entry_points.items():
        if name and n != name:
            continue
        q = R @ np.asarray(e.position, float) + p
        d = R @ np.asarray(e.direction, float)
        r = q - a0
        dist = np.linalg.norm(r - (r @ ax) * ax)
        score = dist + (0.0 if d @ ax > 0 else 1e3)
        if best is None or score < best[0]:
            best = (score, q, d / np.linalg.norm(d))
    return None if best is None else (best[1], best[2])


def add_environment_anatomy(plant, scene_graph, env, *, rods: dict, capsules: dict, rod_insertion_speed=None,
                            rod_clamps: dict | None = None):
    """Add the anatomy of ``env`` with its contact model (before Finalize); returns an EnvironmentSetup.

    ``rods``: {name: ContinuumRobotHandle}, ``capsules``: {name: CapsuleHandle}; their collision
    geometries get the contact material.  ``rod_insertion_speed``: fastest insertion speed (m/s)
    for the sheath-update chunk (one segment per chunk).  ``rod_clamps``: {name: (point, direction)}
    of a rigid guide's exit (an introducer) that the sheath runs through: with ``env.sheath`` that
    rod's joints stay locked until they pass the exit (margin 0, a clamp at the exit, updated every
    quarter segment of insertion) instead of until a segment before the anatomy's entry.
    """
    from pydrake.geometry import AddRigidHydroelasticProperties, HalfSpace, InMemoryMesh, Mesh
    from pydrake.common import MemoryFile
    from pydrake.math import RigidTransform
    from pydrake.multibody.tree import RotationalInertia, SpatialInertia

    from ..plant.anatomy_contact import ContactMaterial, SheathLock, material_proximity_properties, obj_text, add_anatomy_contact
    from ..plant.capsule import pose_to_transform

    if env.model == "deformable":  # a FEM tissue patch (magdrake.builders.deformable, docs/deformable.md)
        from .deformable import add_deformable_environment

        return add_deformable_environment(plant, scene_graph, env, rods=rods, capsules=capsules)
    anat = load_environment_anatomy(env)
    method = contact_method(env, anat)
    X_WA = pose_to_transform(env.pose)
    m = ContactMaterial(friction=env.friction, tissue_youngs_modulus=env.youngs_modulus,
                        tissue_poisson_ratio=env.poisson_ratio, wall_thickness=env.wall_thickness or None,
                        hunt_crossley_dissipation=env.hunt_crossley_dissipation,
                        rod_hydroelastic_modulus=env.robot_hydroelastic_modulus or None,
                        capsule_hydroelastic_modulus=env.robot_hydroelastic_modulus or 5.0e7,
                        robot_point_stiffness=env.contact_stiffness)
    body = None
    if not env.fixed:
        c, I = _mass_properties(anat, env.mass)
        inst = plant.AddModelInstance(f"anatomy_{anat.name}")
        M = SpatialInertia.MakeFromCentralInertia(env.mass, c, RotationalInertia(I[0, 0], I[1, 1], I[2, 2],
                                                                                I[0, 1], I[0, 2], I[1, 2]))
        body = plant.AddRigidBody(f"anatomy_{anat.name}", inst, M)
        plant.SetDefaultFloatingBaseBodyPose(body, X_WA)
    robots = list(rods.values()) + list(capsules.values())
    import logging
    import time

    log, clock = logging.getLogger("magdrake.build"), time.perf_counter()
    log.info("anatomy %s: adding its %s contact geometry (%d tets, %d wall triangles)...", anat.name, method,
             len(anat.tets), len(anat.wall_faces))
    contact = add_anatomy_contact(plant, scene_graph, anat, method=method, robots=robots, X_WA=X_WA, material=m,
                                  body=body)
    log.info("anatomy %s: contact geometry added in %.2f s", anat.name, time.perf_counter() - clock)
    setup = EnvironmentSetup(anatomy=anat, X_WA=X_WA, contact=contact, method=method, body=body,
                             geometry_ids=list(contact.geometry_ids))
    # Visual: the wall surface, translucent.
    if len(anat.wall_faces):
        mesh = Mesh(InMemoryMesh(mesh_file=MemoryFile(obj_text(anat.wall_vertices, anat.wall_faces), ".obj",
                                                      f"{anat.name}_wall_visual.obj")))
        plant.RegisterVisualGeometry(body if body is not None else plant.world_body(),
                                     RigidTransform() if body is not None else X_WA, mesh,
                                     f"{anat.name}_wall_visual", np.array([0.85, 0.45, 0.45, 0.25]))
    if body is not None:
        # A table under the free anatomy: a rigid half-space at its lowest point.
        zmin = float(np.min((np.asarray(anat.wall_vertices if len(anat.wall_vertices) else anat.tet_vertices)
                             @ X_WA.rotation().matrix().T)[:, 2]) + X_WA.translation()[2])
        props = material_proximity_properties(m, plant.time_step(), stiffness=env.contact_stiffness)
        AddRigidHydroelasticProperties(1.0, props)
        setup.geometry_ids.append(plant.RegisterCollisionGeometry(
            plant.world_body(), RigidTransform([0.0, 0.0, zmin]), HalfSpace(), "anatomy_table", props))
    if env.sheath:
        chunk_length = float("inf")
        for name, h in rods.items():
            if rod_clamps and name in rod_clamps:
                point, direction = rod_clamps[name]
                setup.sheaths.append(SheathLock(h, point, direction, margin=0.0))
                chunk_length = min(chunk_length, 0.25 * float(h.params.element_length))
                continue
            e = _entry_for_rod(anat, X_WA, h.X_WEntry, env.entry)
            if e is not None:
                setup.sheaths.append(SheathLock(h, e[0], e[1]))
                chunk_length = min(chunk_length, setup.sheaths[-1].margin)
        if setup.sheaths and rod_insertion_speed:
            setup.max_chunk = max(chunk_length / float(rod_insertion_speed), plant.time_step())
    return setup

"""``environment.model: deformable``: a FEM tissue patch around the workspace (Drake DeformableModel).

* ``anatomy: floor``: a slab of ``deformable.half_size`` x ``thickness`` (5 mm by default) whose
  top face is the z = 0 plane of ``environment.pose``, held on its underside by a wall boundary
  condition (``hold: outer_surface``) or on its four sides (``hold: rim``).
* a bundled or imported anatomy with a lumen (inner wall) surface: the wall around
  ``deformable.center`` (world), resampled from the inner wall surface onto a structured grid of
  about ``target_elements`` tets extruded through the wall thickness
  (:func:`magdrake.models.fem_mesh.wall_patch_mesh`).  ``hold: outer_surface`` fixes the outer
  face and the rim with fixed constraints to the world (the wall on its backing, as in the
  hydroelastic model); ``hold: rim`` fixes the four sides only with wall boundary conditions.
  Only the patch has collision geometry: the rest of the anatomy is drawn, not touched, so the
  robots must stay over the patch (``tests/test_deformable_scenarios.py`` checks the case III run).

Robots get a stiff compliant hydroelastic field (``deformable.robot_modulus``), which Drake's
deformable-rigid contact needs; friction is ``environment.friction``.
"""
from __future__ import annotations

import numpy as np

from ..environment_anatomy import load_environment_anatomy
from ..models.anatomy.data_model import Anatomy
from ..models.fem_mesh import box_tet_mesh, wall_patch_mesh
from .environment_setup import EnvironmentSetup

__all__ = ["DeformableContactSetup", "build_deformable_mesh", "add_deformable_environment"]


class DeformableContactSetup:
    """The ``contact`` of an EnvironmentSetup in deformable mode (nothing to wire after Finalize)."""

    method = "deformable_fem"

    def __init__(self, tissue, geometry_ids, normal):
        self.tissue = tissue
        self.normal = np.asarray(normal, float)  # world, from the lumen into the wall (indentation +)
        self.geometry_ids = list(geometry_ids)
        self.hydroelastic_modulus = None
        self.point_stiffness = None

    def connect(self, builder, connect_to_plant: bool = True):
        return None


def build_deformable_mesh(env):
    """(vertices (N, 3) world m, tets, walls [(point, normal)], fixed vertex indices, anatomy or None)."""
    from ..plant.capsule import pose_to_transform

    d = env.deformable
    X = pose_to_transform(env.pose)
    R, p = X.rotation().matrix(), X.translation()
    a, b = (float(x) for x in d.half_size)
    if env.anatomy == "floor":
        h = d.thickness or 0.005
        nz = int(d.layers)
        n_xy = int(d.target_elements) / (6.0 * nz)
        cx = max(2, int(round(np.sqrt(n_xy * a / b))))
        cells = (cx, max(2, int(round(n_xy / cx))), nz)
        v_l, t = box_tet_mesh([2 * a, 2 * b, h], cells, origin=(-a, -b, -h))
        v = v_l @ R.T + p
        eps = 1e-3 * h / cells[2]
        if d.hold == "outer_surface":
            walls = [(p + R @ [0.0, 0.0, -h + eps], R @ [0.0, 0.0, 1.0])]
        else:
            walls = _rim_walls(p, R[:, 0], R[:, 1], a, b, eps)
        return v, t, walls, np.zeros(0, np.int64), None
    anat = load_environment_anatomy(env)
    if len(anat.lumen_faces) == 0:
        raise ValueError(f"deformable: anatomy '{env.anatomy}' has no inner wall (lumen) surface to build the patch from")
    h = d.thickness or float(anat.params.get("wall_thickness") or 0.004)
    lw = anat.lumen_vertices @ R.T + p
    v, t, grid = wall_patch_mesh(lw, anat.lumen_faces, d.center, d.normal, half_size=(a, b), thickness=h,
                                 target_elements=int(d.target_elements), layers=int(d.layers), axis=d.axis)
    nu, nv, nk = grid.max(axis=0)
    rim = (grid[:, 0] == 0) | (grid[:, 0] == nu) | (grid[:, 1] == 0) | (grid[:, 1] == nv)
    if d.hold == "outer_surface":
        fixed = np.nonzero(rim | (grid[:, 2] == nk))[0]
        return v, t, [], fixed, anat
    # rim: planes through the patch's sides (normal into the patch), a tenth of a cell outside.
    n = np.asarray(d.normal, float) / np.linalg.norm(d.normal)
    e1 = np.asarray(d.axis, float) - (np.asarray(d.axis, float) @ n) * n
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    eps = 0.1 * min(2 * a / nu, 2 * b / nv)
    return v, t, _rim_walls(np.asarray(d.center, float), e1, e2, a - eps, b - eps, 0.0), np.zeros(0, np.int64), anat


def _rim_walls(c, e1, e2, a, b, eps):
    """Wall boundary conditions holding the vertices beyond the four side planes |u| >= a, |v| >= b."""
    return [(c + (a - eps) * e1, -e1), (c - (a - eps) * e1, e1), (c + (b - eps) * e2, -e2), (c - (b - eps) * e2, e2)]


def add_deformable_environment(plant, scene_graph, env, *, rods: dict, capsules: dict):
    """Add the FEM tissue patch of ``env`` (before Finalize); returns an EnvironmentSetup."""
    from pydrake.common import MemoryFile
    from pydrake.geometry import InMemoryMesh, Mesh
    from pydrake.math import RigidTransform

    from ..plant.anatomy_contact import obj_text
    from ..plant.capsule import pose_to_transform
    from ..plant.deformable_tissue import DeformableTissueParams, add_deformable_tissue, set_rigid_contact_for_deformable

    d = env.deformable
    v, t, walls, fixed, anat = build_deformable_mesh(env)
    params = DeformableTissueParams(youngs_modulus=env.youngs_modulus, poisson_ratio=env.poisson_ratio,
                                    density=d.density, mass_damping=d.mass_damping,
                                    stiffness_damping=d.stiffness_damping, material_model=d.material_model)
    tissue = add_deformable_tissue(plant, v, t, params, name="tissue_fem", friction=env.friction, walls=walls,
                                   fixed_vertices=fixed, color=(0.85, 0.45, 0.45, 1.0))
    gids = []
    for h in capsules.values():
        g = list(plant.GetCollisionGeometriesForBody(h.body))
        set_rigid_contact_for_deformable(plant, scene_graph, g, friction=env.friction,
                                         resolution_hint=0.125 * float(h.config.diameter), modulus=d.robot_modulus,
                                         dissipation=env.hunt_crossley_dissipation)
    for h in rods.values():
        set_rigid_contact_for_deformable(plant, scene_graph, list(h.collision_geometries), friction=env.friction,
                                         resolution_hint=0.5 * float(h.params.outer_diameter), modulus=d.robot_modulus,
                                         dissipation=env.hunt_crossley_dissipation)
    X_WA = pose_to_transform(env.pose)
    if anat is not None and len(anat.wall_faces):  # the rest of the anatomy, drawn only
        mesh = Mesh(InMemoryMesh(mesh_file=MemoryFile(obj_text(anat.wall_vertices, anat.wall_faces), ".obj",
                                                      f"{anat.name}_wall_visual.obj")))
        plant.RegisterVisualGeometry(plant.world_body(), X_WA, mesh, f"{anat.name}_wall_visual",
                                     np.array([0.85, 0.45, 0.45, 0.25]))
    if anat is None:
        anat = Anatomy(name="floor_fem", params={}, wall_vertices=np.zeros((0, 3)), wall_faces=np.zeros((0, 3), np.int64),
                       lumen_vertices=np.zeros((0, 3)), lumen_faces=np.zeros((0, 3), np.int64), tet_vertices=v, tets=t,
                       branches=[], targets={}, entry_points={}, info={})
    normal = -X_WA.rotation().matrix()[:, 2] if env.anatomy == "floor" else np.asarray(d.normal, float)
    contact = DeformableContactSetup(tissue, [tissue.geometry_id] + gids, normal / np.linalg.norm(normal))
    setup = EnvironmentSetup(anatomy=anat, X_WA=X_WA if env.anatomy != "floor" else RigidTransform(), contact=contact,
                             method="deformable_fem", geometry_ids=[tissue.geometry_id], tissue=tissue)
    return setup

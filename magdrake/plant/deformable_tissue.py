"""Deformable (FEM) tissue in a MultibodyPlant: Drake's DeformableModel with plain parameters.

``add_deformable_tissue(plant, vertices, tets, params, ...)`` (before ``Finalize``) registers a
tetrahedral tissue volume (metres, world frame) as one FEM deformable body (linear tets, one
quadrature point each) with :class:`DeformableTissueParams` (Young's modulus, Poisson ratio,
density, Rayleigh damping, material model) and holds it fixed:

* ``walls``: (point, outward normal) pairs, world frame: every vertex whose reference position
  lies on the *inner* side of the plane, ``n . (p - point) < 0``, gets a zero-displacement
  Dirichlet condition (``DeformableModel.SetWallBoundaryCondition``; the cheap way);
* ``fixed_vertices``: vertex indices held in place one by one via fixed constraints to the world
  body (``DeformableModel.AddFixedConstraint`` with a small box around each vertex; used where a
  plane does not fit, e.g. the outer surface of a curved patch); or ``dirichlet_vertices``, the
  same set as Dirichlet conditions through one wall plane each is impossible, hence constraints.

Drake's deformable contact needs the SAP solver (``discrete_contact_approximation`` sap, lagged
or similar) and, against rigid bodies, a *compliant* hydroelastic representation of the rigid
geometry: the contact stiffness of a deformable-rigid pair is the area times the rigid side's
pressure gradient (drake multibody/plant/deformable_driver.cc).  :func:`set_rigid_contact_for_deformable`
gives robot geometries a stiff compliant hydroelastic field (default 1e8 Pa, three orders above
soft tissue, so the robot's own penetration is negligible) with the friction of the tissue.

Outputs after ``Finalize``: :func:`tissue_positions` (N, 3), :func:`tissue_displacements`,
:func:`deformable_contact_force` (total force the tissue exerts on the rigid bodies, N, world)
and :func:`max_principal_strain` (small-strain, per tet).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..models.fem_mesh import boundary_vertices, orient_tets, tet_volumes, vtk_text

__all__ = ["MATERIAL_MODELS", "DeformableTissueParams", "DeformableTissue", "deformable_body_config",
           "add_deformable_tissue", "set_rigid_contact_for_deformable", "tissue_positions",
           "tissue_displacements", "deformable_contact_force", "max_principal_strain", "reference_edge_inverses",
           "max_abs_symmetric_eigenvalue", "wall_vertices_of"]

MATERIAL_MODELS = {"linear_corotated": "kLinearCorotated", "corotated": "kCorotated",
                   "neo_hookean": "kNeoHookean", "linear": "kLinear"}


@dataclass(frozen=True)
class DeformableTissueParams:
    """FEM tissue material (SI): E (Pa), nu, density (kg/m^3), Rayleigh damping: mass
    coefficient alpha (1/s) and stiffness coefficient beta (s), material model (one of
    :data:`MATERIAL_MODELS`: linear_corotated (default), corotated, neo_hookean, linear)."""

    youngs_modulus: float = 1.0e5
    poisson_ratio: float = 0.3
    density: float = 1040.0
    mass_damping: float = 5.0
    stiffness_damping: float = 0.01
    material_model: str = "linear_corotated"

    def __post_init__(self):
        checks = [("youngs_modulus", self.youngs_modulus > 0), ("density", self.density > 0),
                  ("mass_damping", self.mass_damping >= 0), ("stiffness_damping", self.stiffness_damping >= 0),
                  ("poisson_ratio", -1.0 < self.poisson_ratio < 0.5)]
        for name, ok in checks:
            if not (ok and np.isfinite(getattr(self, name))):
                raise ValueError(f"{name}: invalid value {getattr(self, name)!r}")
        if self.material_model not in MATERIAL_MODELS:
            raise ValueError(f"material_model: '{self.material_model}' is not one of {', '.join(MATERIAL_MODELS)}")


@dataclass
class DeformableTissue:
    """What :func:`add_deformable_tissue` registered."""

    body_id: object
    geometry_id: object
    vertices: np.ndarray
    tets: np.ndarray
    params: DeformableTissueParams
    fixed_vertices: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    name: str = "tissue"

    @property
    def num_elements(self) -> int:
        return int(len(self.tets))

    @property
    def num_vertices(self) -> int:
        return int(len(self.vertices))


def deformable_body_config(p: DeformableTissueParams):
    from pydrake.multibody.fem import DeformableBodyConfig, MaterialModel

    cfg = DeformableBodyConfig()
    cfg.set_youngs_modulus(float(p.youngs_modulus))
    cfg.set_poissons_ratio(float(p.poisson_ratio))
    cfg.set_mass_density(float(p.density))
    cfg.set_mass_damping_coefficient(float(p.mass_damping))
    cfg.set_stiffness_damping_coefficient(float(p.stiffness_damping))
    cfg.set_material_model(getattr(MaterialModel, MATERIAL_MODELS[p.material_model]))
    return cfg


def wall_vertices_of(vertices: np.ndarray, walls) -> np.ndarray:
    """Indices of the vertices that the wall planes ``walls`` [(point, outward normal)] hold."""
    held = np.zeros(len(vertices), bool)
    for q, n in walls:
        n = np.asarray(n, float) / np.linalg.norm(n)
        held |= (vertices - np.asarray(q, float)) @ n < 0
    return np.nonzero(held)[0]


def add_deformable_tissue(plant, vertices, tets, params: DeformableTissueParams | None = None, *,
                          name: str = "tissue", friction: float = 0.1, walls=(), fixed_vertices=None,
                          color=(0.85, 0.45, 0.45, 1.0), resolution_hint: float = 1.0) -> DeformableTissue:
    """Register tets (world frame, metres) as a FEM deformable body; see the module docstring.

    ``walls``: [(point, outward normal)] zero-displacement half spaces (SetWallBoundaryCondition).
    ``fixed_vertices``: vertex indices held by fixed constraints to the world.  Raises ValueError
    when nothing holds the body (it would fall), when a tet is degenerate, or on a continuous plant.
    """
    from pydrake.common import MemoryFile
    from pydrake.geometry import (AddContactMaterial, Box, GeometryInstance, InMemoryMesh,
                                  MakePhongIllustrationProperties, Mesh, ProximityProperties)
    from pydrake.math import RigidTransform
    from pydrake.multibody.plant import CoulombFriction

    if not plant.time_step() > 0:
        raise ValueError("add_deformable_tissue: Drake's FEM bodies need a discrete plant (plant_config.time_step > 0)")
    p = params or DeformableTissueParams()
    v = np.asarray(vertices, float).reshape(-1, 3)
    t = orient_tets(v, np.asarray(tets, np.int64).reshape(-1, 4))
    vol = tet_volumes(v, t)
    if len(t) == 0 or vol.min() <= 1e-18 * max(1.0, vol.max()) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name}: degenerate tet mesh ({len(t)} tets, smallest volume {vol.min() if len(t) else 0:g} m^3)")
    fixed_c = np.asarray([] if fixed_vertices is None else fixed_vertices, np.int64)
    held = np.union1d(wall_vertices_of(v, walls), fixed_c)
    if len(held) == 0:
        raise ValueError(f"{name}: no vertex is held (give walls or fixed_vertices), the tissue would fall away")
    gi = GeometryInstance(RigidTransform(), Mesh(InMemoryMesh(mesh_file=MemoryFile(vtk_text(v, t), ".vtk",
                                                                                   f"{name}.vtk"))), name)
    props = ProximityProperties()
    AddContactMaterial(friction=CoulombFriction(float(friction), float(friction)), properties=props)
    gi.set_proximity_properties(props)
    gi.set_illustration_properties(MakePhongIllustrationProperties(np.asarray(color, float)))
    dm = plant.mutable_deformable_model()
    bid = dm.RegisterDeformableBody(gi, deformable_body_config(p), float(resolution_hint))
    for q, n in walls:
        dm.SetWallBoundaryCondition(bid, np.asarray(q, float), np.asarray(n, float))
    if len(fixed_c):
        # One constraint per small box around each vertex (a box shared by many vertices works
        # too, but the boxes keep the selection exact).  Reference mesh in world = identity.
        e = _min_edge(v, t)
        box = Box(0.2 * e, 0.2 * e, 0.2 * e)
        for i in fixed_c:
            dm.AddFixedConstraint(bid, plant.world_body(), RigidTransform(), box, RigidTransform(v[i]))
    return DeformableTissue(body_id=bid, geometry_id=dm.GetGeometryId(bid), vertices=v, tets=t, params=p,
                            fixed_vertices=held, name=name)


def _min_edge(v, t) -> float:
    e = np.concatenate([t[:, [i, j]] for i in range(4) for j in range(i + 1, 4)])
    return float(np.min(np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1)))


def set_rigid_contact_for_deformable(plant, scene_graph, geometry_ids, *, friction: float, resolution_hint: float,
                                     modulus: float = 1.0e8, dissipation: float = 5.0):
    """Replace the ProximityProperties of rigid ``geometry_ids`` with a stiff compliant
    hydroelastic field (``modulus`` Pa, ``resolution_hint`` m), so that FEM tissue contacts
    them (Drake's deformable-rigid stiffness is the rigid side's pressure gradient)."""
    from pydrake.geometry import (AddCompliantHydroelasticProperties, AddContactMaterial, ProximityProperties,
                                  RoleAssign)
    from pydrake.multibody.plant import CoulombFriction

    for gid in geometry_ids:
        props = ProximityProperties()
        AddContactMaterial(dissipation=dissipation, friction=CoulombFriction(float(friction), float(friction)),
                           properties=props)
        props.AddProperty("material", "relaxation_time", plant.time_step())
        AddCompliantHydroelasticProperties(float(resolution_hint), float(modulus), props)
        scene_graph.AssignRole(plant.get_source_id(), gid, props, RoleAssign.kReplace)


def tissue_positions(plant, plant_context, tissue: DeformableTissue) -> np.ndarray:
    """Current vertex positions (N, 3), m, world."""
    return np.asarray(plant.deformable_model().GetPositions(plant_context, tissue.body_id)).T.copy()


def tissue_displacements(plant, plant_context, tissue: DeformableTissue) -> np.ndarray:
    """Vertex displacements from the reference mesh (N, 3), m."""
    return tissue_positions(plant, plant_context, tissue) - tissue.vertices


def deformable_contact_force(plant, plant_context, tissue: DeformableTissue | None = None) -> np.ndarray:
    """Total force (N, world) the deformable tissue exerts on the rigid bodies it touches
    (minus the sum of ``F_Ac_W`` over the deformable contacts of the plant's contact results)."""
    cr = plant.get_contact_results_output_port().Eval(plant_context)
    f = np.zeros(3)
    for i in range(cr.num_deformable_contacts()):
        info = cr.deformable_contact_info(i)
        if tissue is not None and info.id_A() != tissue.geometry_id:
            continue
        f -= np.asarray(info.F_Ac_W().translational())
    return f


def max_principal_strain(vertices: np.ndarray, tets: np.ndarray, u: np.ndarray, d_inv: np.ndarray | None = None) -> np.ndarray:
    """Largest absolute principal value of the small strain eps = sym(grad u), per tet.

    ``d_inv``: :func:`reference_edge_inverses` of (vertices, tets), precomputed for repeated calls.
    The eigenvalues of the symmetric 3 x 3 strains are in closed form (trigonometric solution of
    the characteristic cubic), vectorised over the tets."""
    t = np.asarray(tets, np.int64)
    if d_inv is None:
        d_inv = reference_edge_inverses(vertices, t)
    U = np.stack([u[t[:, i]] - u[t[:, 0]] for i in (1, 2, 3)], axis=2)
    G = U @ d_inv                                                             # grad u
    return max_abs_symmetric_eigenvalue(0.5 * (G + np.transpose(G, (0, 2, 1))))


def reference_edge_inverses(vertices: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """(T, 3, 3) inverses of the edge matrices [v1 - v0, v2 - v0, v3 - v0] (columns) of the tets."""
    v = np.asarray(vertices, float)
    t = np.asarray(tets, np.int64)
    return np.linalg.inv(np.stack([v[t[:, i]] - v[t[:, 0]] for i in (1, 2, 3)], axis=2))


def max_abs_symmetric_eigenvalue(A: np.ndarray) -> np.ndarray:
    """max |lambda| of each symmetric 3 x 3 matrix of ``A`` (..., 3, 3), in closed form."""
    a00, a11, a22 = A[..., 0, 0], A[..., 1, 1], A[..., 2, 2]
    a01, a02, a12 = A[..., 0, 1], A[..., 0, 2], A[..., 1, 2]
    q = (a00 + a11 + a22) / 3.0
    b00, b11, b22 = a00 - q, a11 - q, a22 - q
    p1 = a01 * a01 + a02 * a02 + a12 * a12
    p = np.sqrt((b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * p1) / 6.0)
    det = b00 * (b11 * b22 - a12 * a12) - a01 * (a01 * b22 - a12 * a02) + a02 * (a01 * a12 - b11 * a02)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(p > 0, det / (2.0 * p ** 3), 0.0)
    phi = np.arccos(np.clip(r, -1.0, 1.0)) / 3.0
    hi = q + 2.0 * p * np.cos(phi)                       # largest eigenvalue
    lo = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)   # smallest
    return np.maximum(np.abs(hi), np.abs(lo))


def surface_vertex_indices(tets: np.ndarray) -> np.ndarray:
    return boundary_vertices(tets)

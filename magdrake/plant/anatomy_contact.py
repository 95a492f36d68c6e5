"""Anatomy collision geometry and robot-wall contact in a MultibodyPlant, selectable by method.

``add_anatomy_contact(plant, scene_graph, anatomy, method=..., robots=[handle])`` (before
``Finalize``) registers the anatomy's contact model and sets the contact material on *both*
sides (the anatomy geometry and the robots' collision geometries, whose ProximityProperties are
replaced); after ``Finalize`` call
``magdrake.builders.anatomy_contact.connect_anatomy_contact(builder, contact)``, which wires the
force system of the ``"lumen_force"`` method (a no-op for the others).  Methods, with the catheter benchmark's
figures (benchmarks/catheter_contact.py, docs/contact.md):

``"hydroelastic_tissue"`` (default)
    The tissue tet volume as a *compliant* hydroelastic mesh (modulus from E and nu, below), the
    robot capsules rigid hydroelastic.  Works for any anatomy with a tissue volume (procedural
    or imported), smooth at junctions, no contact chatter with "sap" or "lagged".  Benchmark:
    2.4x real time at dt 2 ms, 5.4x at 5 ms; it is also the reference (at 0.5 ms).
``"wall_boxes"``
    Point contact against convex wall pieces tangent to the lumen wall, generated from the exact
    centerline (:meth:`~magdrake.models.anatomy.lumen_geometry.LumenGeometry.wall_pieces`): box tiles,
    and spheres where branches join.  Tubular anatomies with a centerline only.  Use the
    ``"lagged"`` discrete contact approximation: with ``"sap"`` the convex friction model lifts a
    sliding contact off by mu |v_t| dt per step (7 um at 35 mm/s and 2 ms, against a 1 um
    contact compression), so the contact is lost every few steps (measured: on 25-53 % of the
    steps; "lagged": 1-3 %).  Benchmark: 3.5x real time at 2 ms, mean wall force within 1 % of
    the reference, peaks +50 %.
``"lumen_force"``
    No anatomy geometry: a :class:`~magdrake.systems.lumen_contact.LumenContactForce` computes a
    penalty wall force from the centerline distance field and applies it as
    ExternallyAppliedSpatialForce.  Explicit, hence k dt^2 / m-limited: honest only with mass
    scaling (see that module and docs/contact.md).
``"hydroelastic_robot_side"``
    The tissue's compliance moved to the robot side: the closed wall surface as a *rigid*
    hydroelastic mesh, each robot capsule *compliant* with the modulus that gives its pressure
    field the tissue's pressure slope (:func:`robot_side_hydroelastic_modulus`, below).  The same
    contact force law as ``"hydroelastic_tissue"`` to first order in depth / robot radius, and no
    volume pressure field to build at registration (the stomach's: 2.2 s CPU) or to clip
    against each step.  Robots against each other are then compliant-compliant hydroelastic.
``"hydroelastic_wall"``
    The closed wall surface as a *rigid* hydroelastic mesh (non-convex meshes are fine for rigid
    hydroelastic), the robot capsules compliant hydroelastic (modulus = the rod's Young's modulus
    unless given).  Stiff: the benchmark's mean wall force is 91 % above the reference and its
    contact drops on 16 % of the steps.

The part of a pushed catheter outside the anatomy is handled by :class:`SheathLock`.

Hydroelastic modulus of the tissue from E and nu (:func:`tissue_hydroelastic_modulus`)
--------------------------------------------------------------------------------------
Drake's compliant pressure field is p = E_h e, with the extent e = d / H, d the depth below the
surface and H the foundation depth = the largest vertex depth of the tet mesh (Elandt et al.,
IROS 2019; Drake "Estimation of hydroelastic parameters").  We model the wall as a Winkler
elastic foundation (Johnson, *Contact Mechanics*, 1985, section 5.9) of thickness h: a column of
the wall compressed by d carries p = E_c d / h.  Equating both gives

    E_h = E_c H / h,   E_c = E                                  (unconfined, default)
                       E_c = E (1 - nu) / ((1 + nu)(1 - 2 nu))   (laterally confined)

The unconfined modulus applies when the contact width is small compared with h (a catheter
contact of 0.5-1 mm on a 2 mm wall): the column bulges sideways freely.  The confined modulus
applies to contacts much wider than h; it diverges as nu -> 0.5, which is why it is not the
default for nearly incompressible tissue.  For the procedural meshes (two tet layers) H = h / 2.

Robot-side compliance (:func:`robot_side_hydroelastic_modulus`)
---------------------------------------------------------------
In the tissue model the pressure under a rigid robot surface point at depth d below the tissue
surface is p = (E_h / H) d = (E_c / h) d (the Winkler layer above).  Drake's compliant capsule
has p = E_r d' / r, d' the depth inside the capsule and r its radius (0 on the surface, E_r on
the axis).  Where a rigid wall cuts the compliant capsule, the cut at lateral offset x lies
d' = r - sqrt(x^2 + (r - delta)^2) ~ delta - x^2 / (2 (r - delta)) inside it, while in the
tissue model the capsule surface lies d = delta - x^2 / (2 r) below the tissue surface.  So with

    E_r = (E_c / h) r

both give the same pressure over the same contact patch to first order in delta / r: a
cylinder of length L pressed by delta carries F = (4/3)(E_c / h) L sqrt(2 r) delta^(3/2), a
sphere F = pi (E_c / h) r delta^2 (tests/test_robot_side_contact.py checks both models against
these).  The stomach's capsule: E_c / h = 0.1 MPa / 4 mm, r = 6 mm: E_r = 0.15 MPa, delta about
0.17 mm (delta / r = 3 %).

Introducer sheath: simulating only the part inside the anatomy (:class:`SheathLock`)
---------------------------------------------------------------------------------
A catheter pushed from outside lies in a straight introducer sheath up to the entry point.  The
bending joints of bodies still behind the entry plane are locked (``Joint.Lock``: SAP removes
their DoFs from the solve) and each is unlocked once it comes within ``margin`` (default one
element) of the entry plane.  Call :meth:`SheathLock.lock_all` once after the context exists
(the rod must be straight there) and :meth:`SheathLock.update` between ``AdvanceTo`` chunks of at
most ``margin / insertion speed`` (the simulator cannot lock joints from inside a step).  Without
a sheath the free external part buckles: its Euler load, pi^2 EI / (4 L^2) = 0.65 mN for 0.3 m of
the validation catheter, is far below the wall friction.

Point contact stiffness from the tissue (:func:`winkler_line_contact_stiffness`)
---------------------------------------------------------------------------------
A rod segment (radius a, length l) pressed by d0 into the same foundation has a contact
half-width b = sqrt(2 a d0) and carries F = (4/3)(E_c / h) l sqrt(2 a) d0^(3/2); the point
stiffness used for the wall tiles is the secant F / d0 at a reference force (10 mN), e.g.
720 N/m for E = 1 MPa, h = 2 mm, a = 0.75 mm, l = 7.5 mm (penetration 14 um).
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np
from pydrake.common import MemoryFile
from pydrake.geometry import (
    AddCompliantHydroelasticProperties,
    AddContactMaterial,
    AddRigidHydroelasticProperties,
    Box,
    InMemoryMesh,
    Mesh,
    ProximityProperties,
    Sphere,
    RoleAssign,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import CoulombFriction, DiscreteContactApproximation

from ..models.anatomy.lumen_geometry import LumenGeometry
from ..models.anatomy.tet_mesh import obj_text, vtk_text  # obj_text: re-exported for the builders

_BUILD_LOG = logging.getLogger("magdrake.build")

__all__ = [
    "METHODS",
    "DEFAULT_METHOD",
    "ContactMaterial",
    "AnatomyContact",
    "add_anatomy_contact",
    "tissue_hydroelastic_modulus",
    "winkler_line_contact_stiffness",
    "robot_side_hydroelastic_modulus",
    "robot_body_contact_forces",
    "SheathLock",
    "material_proximity_properties",
    "with_scene_graph_defaults",
    "obj_text",
]

METHODS = ("hydroelastic_tissue", "wall_boxes", "lumen_force", "hydroelastic_wall", "hydroelastic_robot_side")
DEFAULT_METHOD = "hydroelastic_tissue"


def tissue_hydroelastic_modulus(youngs_modulus: float, poisson_ratio: float, *, thickness: float,
                                foundation_depth: float | None = None, confined: bool = False) -> float:
    """Hydroelastic modulus E_h = E_c H / h of a wall of thickness h (module docstring).

    ``foundation_depth`` H defaults to h / 2 (two-layer wall meshes).  ``confined`` uses the
    oedometric modulus E (1 - nu) / ((1 + nu)(1 - 2 nu)) instead of E.
    """
    E, nu, h = float(youngs_modulus), float(poisson_ratio), float(thickness)
    if not (math.isfinite(E) and E > 0):
        raise ValueError(f"youngs_modulus must be positive, got {youngs_modulus!r}")
    if not (-1.0 < nu < 0.5):
        raise ValueError(f"poisson_ratio must lie in (-1, 0.5), got {poisson_ratio!r}")
    if not (math.isfinite(h) and h > 0):
        raise ValueError(f"thickness must be positive, got {thickness!r}")
    H = 0.5 * h if foundation_depth is None else float(foundation_depth)
    if not (math.isfinite(H) and H > 0):
        raise ValueError(f"foundation_depth must be positive, got {foundation_depth!r}")
    Ec = E * (1.0 - nu) / ((1.0 + nu) * (1.0 - 2.0 * nu)) if confined else E
    return Ec * H / h


def robot_side_hydroelastic_modulus(youngs_modulus: float, poisson_ratio: float, *, thickness: float,
                                    robot_radius: float, confined: bool = False) -> float:
    """Compliant modulus E_r = (E_c / h) r (Pa) of a robot capsule of radius r against a rigid wall
    that gives the tissue's pressure slope E_c / h (module docstring, "Robot-side compliance")."""
    r = float(robot_radius)
    if not (math.isfinite(r) and r > 0):
        raise ValueError(f"robot_radius must be positive, got {robot_radius!r}")
    Ec = tissue_hydroelastic_modulus(youngs_modulus, poisson_ratio, thickness=thickness,
                                     foundation_depth=thickness, confined=confined)
    return Ec / float(thickness) * r


def winkler_line_contact_stiffness(youngs_modulus: float, poisson_ratio: float, *, thickness: float,
                                   rod_radius: float, contact_length: float, force: float = 0.01,
                                   confined: bool = False) -> float:
    """Secant stiffness F / d0 (N/m) of a cylinder pressed into a Winkler layer (module docstring).

    F = (4/3)(E_c / h) l sqrt(2 a) d0^(3/2)  =>  d0 = (F h / ((4/3) E_c l sqrt(2 a)))^(2/3).
    """
    for name, v in (("thickness", thickness), ("rod_radius", rod_radius),
                    ("contact_length", contact_length), ("force", force)):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be positive, got {v!r}")
    Ec = tissue_hydroelastic_modulus(youngs_modulus, poisson_ratio, thickness=thickness,
                                     foundation_depth=thickness, confined=confined)
    d0 = (force * thickness / (4.0 / 3.0 * Ec * contact_length * math.sqrt(2.0 * rod_radius))) ** (2.0 / 3.0)
    return force / d0


@dataclass(frozen=True)
class ContactMaterial:
    """Wall and robot contact material (SI units).

    friction: Coulomb coefficient mu (static = dynamic; SAP uses one coefficient).
    tissue_youngs_modulus, tissue_poisson_ratio, wall_thickness: the tissue, for the hydroelastic
        modulus and the point stiffness (wall_thickness None = the anatomy's, else 2 mm).
    point_stiffness: N/m per contact (wall_boxes; None = Winkler secant stiffness of one rod
        segment at 10 mN); for a pair both sides get 2 k so that the series value is k.
    relaxation_time: SAP dissipation time scale, s (None = the plant's time step: an inelastic wall).
    hunt_crossley_dissipation: s/m, used by the "lagged" and "similar" approximations; 20 s/m gives
        a restitution e ~ 1 - 2 d v / 3 ~ 0.5 at the 35 mm/s insertion speed (inelastic tissue).
    rod_hydroelastic_modulus: Pa (hydroelastic_wall; None = the rod's Young's modulus).
    capsule_hydroelastic_modulus: Pa, a capsule's compliant modulus against a rigid wall
        (hydroelastic_wall).  A printed or polymer shell (E ~ 1-3 GPa) would be stiffer, but at
        gram-scale loads 50 MPa already keeps the penetration below a micrometre.
    robot_point_stiffness: N/m, point stiffness of robot-robot pairs (two rigid hydroelastic
        bodies fall back to point contact; None = Drake's plant-mass default, far too soft).
    lumen_stiffness, lumen_damping: penalty k (N/m per sample point) and c (N s/m) for
        lumen_force (None = the stability-limited value, ``lumen_stability`` * m / dt^2, and
        damping ratio 0.5).
    samples_per_body, slip_velocity: lumen_force sampling and friction regularisation floor (m/s).
    """

    friction: float = 0.1
    tissue_youngs_modulus: float = 1.0e6
    tissue_poisson_ratio: float = 0.45
    wall_thickness: float | None = None
    point_stiffness: float | None = None
    relaxation_time: float | None = None
    hunt_crossley_dissipation: float = 20.0
    rod_hydroelastic_modulus: float | None = None
    capsule_hydroelastic_modulus: float = 5.0e7
    robot_point_stiffness: float | None = None
    lumen_stiffness: float | None = None
    lumen_damping: float | None = None
    lumen_stability: float = 1.0
    samples_per_body: int = 3
    slip_velocity: float = 1.0e-3

    def __post_init__(self):
        if not (math.isfinite(self.friction) and self.friction >= 0):
            raise ValueError(f"friction must be finite and >= 0, got {self.friction!r}")
        for name in ("tissue_youngs_modulus", "wall_thickness", "point_stiffness", "relaxation_time",
                     "hunt_crossley_dissipation",
                     "rod_hydroelastic_modulus", "capsule_hydroelastic_modulus", "robot_point_stiffness",
                     "lumen_stiffness", "slip_velocity", "lumen_stability"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be positive and finite (or None), got {v!r}")
        if self.lumen_damping is not None and not (math.isfinite(self.lumen_damping) and self.lumen_damping >= 0):
            raise ValueError(f"lumen_damping must be finite and >= 0, got {self.lumen_damping!r}")
        if not (-1.0 < self.tissue_poisson_ratio < 0.5):
            raise ValueError(f"tissue_poisson_ratio must lie in (-1, 0.5), got {self.tissue_poisson_ratio!r}")


@dataclass
class AnatomyContact:
    """What :func:`add_anatomy_contact` registered.

    For the ``"lumen_force"`` method, call
    :func:`magdrake.builders.anatomy_contact.connect_anatomy_contact` after ``Finalize``: it adds the
    force system (a LumenContactForce, kept in ``force_system``).
    """

    method: str
    plant: object
    geometry: LumenGeometry | None
    robots: list
    material: ContactMaterial
    geometry_ids: list = field(default_factory=list)
    X_WA: RigidTransform = field(default_factory=RigidTransform)
    point_stiffness: float | None = None
    hydroelastic_modulus: float | None = None
    robot_hydroelastic_moduli: dict = field(default_factory=dict)  # hydroelastic_robot_side: {robot name: E_r}
    force_system: object | None = None  # the LumenContactForce system, once connected
    wall_pieces: object | None = None


def material_proximity_properties(m: ContactMaterial, dt: float, *,
                                  stiffness: float | None = None) -> ProximityProperties:
    """Proximity properties of material ``m`` (friction, dissipation, relaxation time; ``dt`` if unset)."""
    props = ProximityProperties()
    AddContactMaterial(dissipation=m.hunt_crossley_dissipation, point_stiffness=stiffness,
                       friction=CoulombFriction(m.friction, m.friction), properties=props)
    props.AddProperty("material", "relaxation_time", m.relaxation_time if m.relaxation_time else dt)
    return props


def with_scene_graph_defaults(props: ProximityProperties, scene_graph) -> ProximityProperties:
    """``props`` with the proximity defaults of ``scene_graph``'s config filled in where unset.

    SceneGraph back-fills these defaults when it allocates its first Context, and any geometry
    whose properties that changes is re-registered (``RoleAssign.kReplace``), which recomputes a
    compliant volume's pressure field: 2.0 s CPU for the stomach's 53.7k tets, a second time
    after ``RegisterCollisionGeometry``.  Filling them in before registration gives the same
    final properties (so the same contact) without that second computation.
    """
    d = scene_graph.get_config().default_proximity_properties
    for group, name, value in (("hydroelastic", "hydroelastic_modulus", d.hydroelastic_modulus),
                               ("hydroelastic", "resolution_hint", d.resolution_hint),
                               ("hydroelastic", "slab_thickness", d.slab_thickness),
                               ("hydroelastic", "margin", d.margin),
                               ("material", "hunt_crossley_dissipation", d.hunt_crossley_dissipation),
                               ("material", "relaxation_time", d.relaxation_time),
                               ("material", "point_contact_stiffness", d.point_stiffness)):
        if value is not None and not props.HasProperty(group, name):
            props.AddProperty(group, name, float(value))
    if d.static_friction is not None and not props.HasProperty("material", "coulomb_friction"):
        props.AddProperty("material", "coulomb_friction", CoulombFriction(d.static_friction, d.dynamic_friction))
    return props


def add_anatomy_contact(plant, scene_graph, anatomy, *, method: str = DEFAULT_METHOD, robots=(),
                        X_WA: RigidTransform | None = None, material: ContactMaterial | None = None,
                        geometry: LumenGeometry | None = None, box_spacing: float = 0.004,
                        box_sectors: int = 16, box_thickness: float = 0.003, box_options: dict | None = None,
                        rod_resolution_hint: float | None = None, body=None) -> AnatomyContact:
    """Register the anatomy's contact model ``method`` (one of :data:`METHODS`) with the plant.

    Call before ``plant.Finalize()`` and after adding the ``robots`` (ContinuumRobotHandle or
    CapsuleHandle list), whose collision geometries get the matching contact material
    (ProximityProperties replaced).  The anatomy is welded to the world at ``X_WA`` (default
    identity), or, with ``body`` (a free RigidBody of the plant), attached to that body with its
    mesh in the body frame (``X_WA`` is then only used for the lumen geometry).  Capsules are
    supported by the hydroelastic methods only.  ``geometry``: a
    prebuilt :class:`LumenGeometry` in world coordinates (default: built from the anatomy's
    centerline; needed by wall_boxes and lumen_force).  ``box_*``: tile spacing along the
    centerline, sectors around it and thickness (wall_boxes); ``box_options``: further keywords
    of :meth:`LumenGeometry.wall_pieces`.  ``rod_resolution_hint``: capsule
    tessellation for hydroelastic methods (default the rod radius).  Returns an
    :class:`AnatomyContact`; for "lumen_force" call
    :func:`~magdrake.builders.anatomy_contact.connect_anatomy_contact` after ``Finalize``.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if plant.is_finalized():
        raise ValueError("add_anatomy_contact must be called before plant.Finalize()")
    if scene_graph is None or not plant.geometry_source_is_registered():
        raise ValueError("add_anatomy_contact needs the plant's SceneGraph (use AddMultibodyPlant)")
    robots = list(robots) if isinstance(robots, (list, tuple)) else [robots]
    m = ContactMaterial() if material is None else material
    if not isinstance(m, ContactMaterial):
        raise ValueError(f"material must be a ContactMaterial, got {type(m).__name__}")
    X = RigidTransform() if X_WA is None else RigidTransform(X_WA)
    dt = plant.time_step()
    if not dt > 0:
        raise ValueError("add_anatomy_contact needs a discrete plant (time_step > 0)")
    h_wall = m.wall_thickness or float((getattr(anatomy, "params", None) or {}).get("wall_thickness", 0.002))
    out = AnatomyContact(method=method, plant=plant, geometry=None, robots=robots, material=m, X_WA=X)
    if method in ("wall_boxes", "lumen_force"):
        out.geometry = geometry if geometry is not None else LumenGeometry.from_anatomy(anatomy, X)
    world = plant.world_body()
    source = plant.get_source_id()
    capsules = [h for h in robots if not hasattr(h, "params")]
    if capsules and method in ("wall_boxes", "lumen_force"):
        raise ValueError(f"method {method!r} is for continuum robots (it needs the rod radius and segment length); "
                         f"capsule {capsules[0].name!r} needs 'hydroelastic_tissue' or 'hydroelastic_wall'")
    attach = world if body is None else body
    X_BA = X if body is None else RigidTransform()

    def robot_geometries(h):
        gids = list(getattr(h, "collision_geometries", None) or [])
        return gids if gids else list(plant.GetCollisionGeometriesForBody(h.body))

    def robot_radius(h):
        return 0.5 * float(h.params.outer_diameter if hasattr(h, "params") else h.config.diameter)

    def resolution(h):
        """Tessellation hint of a robot's hydroelastic capsule shape: a rod segment's radius; a
        quarter radius for a capsule robot (the radius gives a 7-sided prism whose flats lie
        r (1 - cos(pi/7)) = 0.1 r inside it, so it cannot roll; r/4: 26 sides, within 0.8 % of r)."""
        if rod_resolution_hint:
            return rod_resolution_hint
        return robot_radius(h) if hasattr(h, "params") else 0.25 * robot_radius(h)

    def replace_robot_props(props_of):
        for h in robots:
            for i, gid in enumerate(robot_geometries(h)):
                props = props_of(h, i, gid)
                if m.robot_point_stiffness is not None:  # robot-robot pairs fall back to point contact
                    props.UpdateProperty("material", "point_contact_stiffness", m.robot_point_stiffness)
                scene_graph.AssignRole(source, gid, props, RoleAssign.kReplace)

    if method == "wall_boxes":
        if body is not None:
            raise ValueError("method 'wall_boxes' builds its tiles in world: it needs a fixed anatomy")
        if plant.get_discrete_contact_approximation() == DiscreteContactApproximation.kSap:
            # A note, not a warning: 'lagged' removes SAP's sliding lift-off chatter on short pushes,
            # but over the whole validation I run it was far worse (docs/contact.md).
            _BUILD_LOG.info("wall_boxes with 'sap': sliding contacts lift off by mu |v_t| dt per step "
                            "(chatter); 'lagged' avoids that but is not better everywhere (docs/contact.md)")
        if m.point_stiffness is not None:
            k = m.point_stiffness
        else:
            a = 0.5 * float(robots[0].params.outer_diameter) if robots else 0.75e-3
            l = float(robots[0].params.element_length) if robots else 7.5e-3
            k = winkler_line_contact_stiffness(m.tissue_youngs_modulus, m.tissue_poisson_ratio,
                                               thickness=h_wall, rod_radius=a, contact_length=l)
        out.point_stiffness = k
        w = out.geometry.wall_pieces(spacing=box_spacing, sectors=box_sectors, thickness=box_thickness,
                                     **(box_options or {}))
        props = material_proximity_properties(m, dt, stiffness=2.0 * k)
        for i in range(len(w.box_centres)):
            out.geometry_ids.append(plant.RegisterCollisionGeometry(
                world, RigidTransform(RotationMatrix(w.box_rotations[i]), w.box_centres[i]), Box(*w.box_sizes[i]),
                f"anatomy_wall_tile_{i}", props))
        for i in range(len(w.sphere_centres)):
            out.geometry_ids.append(plant.RegisterCollisionGeometry(
                world, RigidTransform(w.sphere_centres[i]), Sphere(float(w.sphere_radii[i])),
                f"anatomy_wall_sphere_{i}", props))
        out.wall_pieces = w
        replace_robot_props(lambda h, i, gid: material_proximity_properties(m, dt, stiffness=2.0 * k))
    elif method in ("hydroelastic_wall", "hydroelastic_robot_side"):
        if len(getattr(anatomy, "wall_faces", ())) == 0:
            raise ValueError(f"method {method!r} needs the anatomy's wall surface mesh (wall_vertices/wall_faces); "
                             f"{getattr(anatomy, 'name', 'anatomy')!r} has none")
        mesh = Mesh(InMemoryMesh(mesh_file=MemoryFile(obj_text(anatomy.wall_vertices, anatomy.wall_faces), ".obj",
                                            f"{anatomy.name}_wall.obj")))
        props = material_proximity_properties(m, dt)
        AddRigidHydroelasticProperties(1.0, props)
        out.geometry_ids.append(plant.RegisterCollisionGeometry(attach, X_BA, mesh, f"{anatomy.name}_wall", props))

        def robot_modulus(h):
            if method == "hydroelastic_robot_side":  # the tissue's pressure slope (module docstring)
                E = robot_side_hydroelastic_modulus(m.tissue_youngs_modulus, m.tissue_poisson_ratio,
                                                    thickness=h_wall, robot_radius=robot_radius(h))
                out.robot_hydroelastic_moduli[h.name] = E
                return E
            if hasattr(h, "params"):
                return m.rod_hydroelastic_modulus or float(h.params.youngs_modulus)
            return m.capsule_hydroelastic_modulus

        def rod_props(h, i, gid):
            p = material_proximity_properties(m, dt)
            AddCompliantHydroelasticProperties(resolution(h), robot_modulus(h), p)
            return p
        out.hydroelastic_modulus = m.rod_hydroelastic_modulus if method == "hydroelastic_wall" else None
        replace_robot_props(rod_props)
    elif method == "hydroelastic_tissue":
        if len(getattr(anatomy, "tets", ())) == 0:
            raise ValueError(f"method 'hydroelastic_tissue' needs the anatomy's tissue volume (tet_vertices/tets); "
                             f"{getattr(anatomy, 'name', 'anatomy')!r} has none")
        mesh = Mesh(InMemoryMesh(mesh_file=MemoryFile(vtk_text(anatomy.tet_vertices, anatomy.tets, title="magdrake tissue", digits=9), ".vtk",
                                            f"{anatomy.name}_tissue.vtk")))
        Eh = tissue_hydroelastic_modulus(m.tissue_youngs_modulus, m.tissue_poisson_ratio, thickness=h_wall)
        out.hydroelastic_modulus = Eh
        props = material_proximity_properties(m, dt)
        AddCompliantHydroelasticProperties(1.0, Eh, props)
        out.geometry_ids.append(plant.RegisterCollisionGeometry(attach, X_BA, mesh, f"{anatomy.name}_tissue",
                                                                with_scene_graph_defaults(props, scene_graph)))

        def rod_props(h, i, gid):
            p = material_proximity_properties(m, dt)
            AddRigidHydroelasticProperties(resolution(h), p)
            return with_scene_graph_defaults(p, scene_graph)
        replace_robot_props(rod_props)
    return out


def robot_body_contact_forces(plant, root_context, contact: AnatomyContact, robot) -> np.ndarray:
    """Wall contact force (N, world) on every body of ``robot``, shape (n_bodies, 3).

    ``root_context``: the diagram (root) context.  Point-pair and hydroelastic forces come from
    the plant's contact results (each pair's force on the robot body, friction included); for
    "lumen_force" from the force system.
    """
    index = {int(b.index()): i for i, b in enumerate(robot.bodies)}
    F = np.zeros((len(robot.bodies), 3))
    if contact.method == "lumen_force":
        sys_ = contact.force_system
        if sys_ is None:
            raise ValueError("the lumen force system is not connected (call connect_anatomy_contact(builder, contact))")
        Fs, _, _ = sys_._eval(sys_.GetMyContextFromRoot(root_context))
        for row, bi in enumerate(sys_._idx):
            if int(bi) in index:
                F[index[int(bi)]] += Fs[row]
        return F
    plant_context = plant.GetMyContextFromRoot(root_context)
    results = plant.get_contact_results_output_port().Eval(plant_context)
    for i in range(results.num_point_pair_contacts()):
        info = results.point_pair_contact_info(i)
        a, b = int(info.bodyA_index()), int(info.bodyB_index())
        f = info.contact_force()          # on body B, world frame
        if b in index:
            F[index[b]] += f
        if a in index:
            F[index[a]] -= f
    if results.num_hydroelastic_contacts():
        gid = {}
        for j, g in enumerate(robot.collision_geometries):
            gid[g] = j
        for i in range(results.num_hydroelastic_contacts()):
            info = results.hydroelastic_contact_info(i)
            s = info.contact_surface()
            fA = info.F_Ac_W().translational()   # on the body of geometry M
            if s.id_M() in gid:
                F[gid[s.id_M()]] += fA
            if s.id_N() in gid:
                F[gid[s.id_N()]] -= fA
    return F


class SheathLock:
    """Lock a continuum robot's bending joints behind an entry plane (module docstring).

    ``entry_point`` (3,) and ``entry_direction`` (3,, pointing into the anatomy) in world;
    ``margin`` m (default one element length).
    """

    def __init__(self, robot, entry_point, entry_direction, *, margin: float | None = None):
        self.robot = robot
        self.point = np.asarray(entry_point, dtype=float).reshape(3)
        d = np.asarray(entry_direction, dtype=float).reshape(3)
        if not np.linalg.norm(d) > 0:
            raise ValueError("entry_direction must be a non-zero 3-vector")
        self.direction = d / np.linalg.norm(d)
        self.margin = float(robot.params.element_length if margin is None else margin)
        if not (math.isfinite(self.margin) and self.margin >= 0):
            raise ValueError(f"margin must be finite and >= 0, got {margin!r}")
        self.pairs = list(zip(robot.bend_y_joints, robot.bend_z_joints, robot.twist_joints or [None] * len(robot.bend_y_joints)))

    def locked(self, plant_context) -> np.ndarray:
        """Per joint point, whether its joints are locked, read from the joints in ``plant_context``
        (the lock flags are plant Context state; the helper keeps no copy)."""
        return np.array([j.is_locked(plant_context) for j, _, _ in self.pairs], dtype=bool)

    def _depth(self, plant_context) -> np.ndarray:
        """Signed distance of every joint point past the entry plane, m."""
        return np.array([(j.frame_on_parent().CalcPoseInWorld(plant_context).translation() - self.point) @ self.direction
                         for j, _, _ in self.pairs])

    def lock_all(self, plant_context) -> int:
        """Lock the joints farther than ``margin`` behind the entry plane; returns how many."""
        behind = self._depth(plant_context) < -self.margin
        for k in np.nonzero(behind)[0]:
            for j in self.pairs[k]:
                if j is not None:
                    j.Lock(plant_context)
        return int(behind.sum())

    def update(self, plant_context) -> int:
        """Unlock the locked joints that came within ``margin`` of the entry plane; returns how many."""
        ks = np.nonzero(self.locked(plant_context))[0]
        if not ks.size:
            return 0
        depth = np.array([(self.pairs[k][0].frame_on_parent().CalcPoseInWorld(plant_context).translation() - self.point)
                          @ self.direction for k in ks])
        free = ks[depth >= -self.margin]
        for k in free:
            for j in self.pairs[k]:
                if j is not None:
                    j.Unlock(plant_context)
        return len(free)

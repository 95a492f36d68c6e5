"""Magnetic continuum robot (catheter, bronchoscope) as a chain of rigid bodies in a MultibodyPlant.

Model (numbers from :class:`magdrake.models.rod.RodParameters`)
------------------------------------------------------------------
* N elastic elements of length l = L/N; the bending of element k is lumped into an elastic
  joint at its centre s_k = (k + 1/2) l, so the N + 1 rigid bodies are a proximal half body,
  N - 1 full bodies and a distal half body (the tip body).  This midpoint rule gives the exact
  beam moment at every joint and an O(1/N^2) tip-deflection error (see docs/continuum_robot.md).
* Frames.  The entry frame E is ``X_WEntry`` (world fixed).  The rod lies along +x_E at rest,
  its proximal end at E's origin (insertion coordinate 0).  Each body frame B_i has its origin
  at the body's proximal end (arc length s_start) and is parallel to E at rest; x_B is the local
  tangent.  ``tip_frame`` sits at the distal end (s = L) of the tip body.
* Each elastic joint = revolute about y (bending in the x-z plane), then revolute about z
  (bending in x-y), both through the same point, joined by a massless intermediate body; with
  ``torsion`` a third revolute about x (twist).  Drake's UniversalJoint / BallRpyJoint are
  multi-DoF and cannot carry a JointActuator ("only single dof joints"), hence the revolute
  pairs.  The massless intermediate body is exact (both DoFs move the distal bodies, so the mass
  matrix stays positive definite) and was measured stable.
* Stiffness k_b = E I / l (k_t = G J / l) is the proportional gain of a PD-controlled
  JointActuator on every elastic joint (``PdControllerGains(p=k, d=0)``, desired state zero =
  the straight rest shape).  On a discrete SAP plant the PD force is implicit, so the very stiff,
  light segments (w ~ 1e5 rad/s) are stable at 1e-3 s, whereas RevoluteSpring / bushings are
  explicit force elements and diverge at that step.  Requires ``time_step > 0`` and
  ``discrete_contact_approximation="sap"``.
* Damping d = beta k (Kelvin-Voigt, see :mod:`magdrake.models.rod`) is the *joint damping*
  (``Joint.set_default_damping``), which SAP also treats implicitly (it enters the dynamics
  matrix A = M + dt D).  It is deliberately not the PD's derivative gain: SAP clamps PD gains in
  its "near-rigid" regime, R = 1/(dt (dt Kp + Kd)) < (0.1^2 / 4 pi^2) w with w the Delassus
  estimate (~ inverse joint inertia, hard-coded beta = 0.1, not the plant's
  ``sap_near_rigid_threshold``).  Measured with Kd = beta k: the distal joint of a 40-segment
  rod came out ~100x too soft and the tip deflection +0.14 % off (+0.31 % at N = 80), while with
  joint damping the joint angles match k q = M to 1e-6 and the deflection error is the expected
  -1/(4 N^2).  Joint damping enlarges A and keeps R above the clamp provided
  beta >= dt / 3948; beta is floored at ``MIN_DAMPING_TIME_FRACTION * time_step`` (a 40x margin).
* Insertion.  ``insertion="prismatic"``: the proximal body rides on a prismatic joint along x_E
  driven by a PD actuator (stiffness ``insertion_stiffness``, damping ``insertion_damping``
  default critical for the rod mass, optional ``insertion_force_limit``); the position command
  is q_d and the velocity feed-forward is v_d.  ``insertion="fixed"``: the proximal body is
  welded at E (a clamped cantilever).

The desired-state input port MUST be connected
---------------------------------------------
``plant.get_desired_state_input_port(handle.model_instance)`` has size 2 n_u (n_u = number of
actuators of the instance), packed [q_d, v_d] in increasing JointActuatorIndex.  If it is left
unconnected Drake *disarms* the PD controllers, i.e. the rod has no stiffness at all (measured:
the state turns NaN within a few steps).  The actuation input port may stay unconnected (zero
feed-forward).  Use :func:`desired_state` to build the vector, e.g. a constant rest shape::

    connect_constant_desired_state(builder, plant, handle)          # q_d = 0, v_d = 0

or, for a moving insertion drive, a LeafSystem whose output is::

    class InsertionCommand(LeafSystem):
        def __init__(self, plant, handle, q_of_t, v_of_t):
            super().__init__()
            n = 2 * plant.num_actuators(handle.model_instance)
            self.DeclareVectorOutputPort("desired_state", n,
                lambda ctx, out: out.SetFromVector(desired_state(
                    plant, handle, insertion_position=q_of_t(ctx.get_time()),
                    insertion_velocity=v_of_t(ctx.get_time()))))

    builder.Connect(cmd.get_output_port(), plant.get_desired_state_input_port(handle.model_instance))

Magnet wrenches are not applied here: :func:`magnet_states` returns the world position and
moment of every magnet for a system that computes tau = m x B, F = grad(m . B) and feeds
``plant.get_applied_spatial_force_input_port()``.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np
from pydrake.geometry import (
    Capsule,
    CollisionFilterDeclaration,
    Cylinder,
    GeometrySet,
    ProximityProperties,
    Sphere,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import DiscreteContactApproximation
from pydrake.multibody.tree import (
    FixedOffsetFrame,
    PdControllerGains,
    PrismaticJoint,
    RevoluteJoint,
    RotationalInertia,
    SpatialInertia,
    WeldJoint,
)
from pydrake.systems.primitives import ConstantVectorSource

from ..models.rod import Magnet, MagnetPlacement, RodParameters, place_magnets

__all__ = [
    "ContinuumRobotHandle",
    "MagnetAttachment",
    "add_continuum_robot",
    "desired_state",
    "connect_constant_desired_state",
    "tip_pose",
    "tip_direction",
    "centerline_points",
    "magnet_states",
    "insertion_position",
]

_ROD_COLOR = np.array([0.30, 0.55, 0.85, 1.0])
_MAGNET_COLOR = np.array([0.80, 0.15, 0.15, 1.0])
#: Lower bound on the Kelvin-Voigt time beta as a fraction of the plant time step (see the
#: module docstring, "near-rigid regime"); 0.01 keeps a 40x margin on Drake's clamp.
MIN_DAMPING_TIME_FRACTION = 0.01
# Capsule/cylinder shapes lie along their z axis; this rotation maps z -> x (the rod axis).
_R_Z_TO_X = RotationMatrix.MakeYRotation(np.pi / 2.0)


@dataclass
class MagnetAttachment:
    """A magnet on a rod body: position ``p_BM`` and moment ``moment_B`` in the body frame B."""

    body: object          # RigidBody
    p_BM: np.ndarray      # m
    moment_B: np.ndarray  # A m^2
    arc_length: float     # m from the proximal end
    name: str = ""


@dataclass
class ContinuumRobotHandle:
    """Everything a caller needs to drive and read a rod added by :func:`add_continuum_robot`."""

    name: str
    params: RodParameters
    model_instance: object                    # ModelInstanceIndex
    bodies: list                              # N + 1 RigidBody, proximal to distal
    tip_body: object                          # RigidBody (== bodies[-1])
    tip_frame: object                         # FixedOffsetFrame at s = L on tip_body
    entry_frame: object                       # world-fixed frame E (= X_WEntry)
    magnets: list[MagnetAttachment]
    bend_y_joints: list                       # N RevoluteJoint, axis y (bending in x-z)
    bend_z_joints: list                       # N RevoluteJoint, axis z (bending in x-y)
    twist_joints: list                        # N RevoluteJoint about x, or [] without torsion
    insertion_joint: object | None            # PrismaticJoint along x_E, or None ("fixed")
    actuators: list                           # JointActuator in increasing JointActuatorIndex
    collision_geometries: list = field(default_factory=list)  # GeometryId per body
    X_WEntry: RigidTransform = field(default_factory=RigidTransform)

    @property
    def body_arc_bounds(self) -> np.ndarray:
        return self.params.body_arc_bounds


def _body_spatial_inertia(params: RodParameters, i: int, point_masses) -> SpatialInertia:
    """Hollow-cylinder body i (frame at its proximal end, axis x) plus magnet point masses."""
    m = float(params.body_masses[i])
    length = float(params.body_lengths[i])
    Ixx, Iyy, Izz = params.body_central_inertias[i]
    c = np.array([0.5 * length, 0.0, 0.0])
    I_O = np.diag([Ixx, Iyy, Izz]) + m * (c @ c * np.eye(3) - np.outer(c, c))
    mass, first = m, m * c
    for mm, p in point_masses:
        I_O = I_O + mm * (p @ p * np.eye(3) - np.outer(p, p))
        mass += mm
        first = first + mm * p
    com = first / mass
    I_c = I_O - mass * (com @ com * np.eye(3) - np.outer(com, com))
    return SpatialInertia.MakeFromCentralInertia(
        mass, com, RotationalInertia(I_c[0, 0], I_c[1, 1], I_c[2, 2], I_c[0, 1], I_c[0, 2], I_c[1, 2])
    )


def _proximity_properties(spec, index, body) -> ProximityProperties:
    if spec is None:
        return ProximityProperties()
    if isinstance(spec, ProximityProperties):
        return ProximityProperties(spec)
    if isinstance(spec, Mapping):
        props = ProximityProperties()
        for key, value in spec.items():
            if not (isinstance(key, tuple) and len(key) == 2):
                raise ValueError(
                    "proximity_properties dict keys must be (group, property) tuples, "
                    f"got {key!r}"
                )
            props.AddProperty(key[0], key[1], value)
        return props
    if callable(spec):
        props = spec(index, body)
        if props is None:
            return ProximityProperties()
        if not isinstance(props, ProximityProperties):
            raise ValueError(
                "proximity_properties callable must return ProximityProperties or None, "
                f"got {type(props).__name__}"
            )
        return props
    raise ValueError(
        "proximity_properties must be None, ProximityProperties, a {(group, name): value} dict "
        f"or a callable(index, body), got {type(spec).__name__}"
    )


def add_continuum_robot(
    plant,
    params: RodParameters,
    *,
    name: str = "catheter",
    X_WEntry: RigidTransform | None = None,
    insertion: str = "prismatic",
    magnets: list[Magnet] | tuple = (),
    scene_graph=None,
    collision: bool = True,
    visual: bool = True,
    proximity_properties: ProximityProperties | Mapping | Callable | None = None,
    self_collision: bool = False,
    insertion_stiffness: float = 1.0e3,
    insertion_damping: float | None = None,
    insertion_force_limit: float = math.inf,
    initial_insertion: float = 0.0,
) -> ContinuumRobotHandle:
    """Add the discretised rod as a new model instance ``name``; call before ``plant.Finalize()``.

    ``magnets``: :class:`~magdrake.models.rod.Magnet` list (use
    :func:`~magdrake.models.rod.tip_magnet` for the tip magnet).  ``insertion``: "prismatic"
    (PD-driven insertion joint along x_E; gains ``insertion_stiffness`` N/m, ``insertion_damping``
    N s/m, default 2 sqrt(k M_rod), force clamp ``insertion_force_limit`` N) or "fixed" (welded
    base).  Collision geometry (capsule of diameter OD per body) is registered when ``collision``
    and the plant has a SceneGraph; ``scene_graph`` is then required to filter the rod's
    self-collisions (all pairs unless ``self_collision``, which keeps pairs more than two bodies
    apart).  ``proximity_properties``: ProximityProperties (copied), a ``{(group, name): value}``
    dict, or ``callable(body_index, body) -> ProximityProperties``; None = Drake defaults.

    Remember to connect the desired-state port (see module docstring): unconnected = no
    stiffness.
    """
    if plant.is_finalized():
        raise ValueError("add_continuum_robot must be called before plant.Finalize()")
    if not isinstance(params, RodParameters):
        raise ValueError(f"params must be a RodParameters, got {type(params).__name__}")
    if insertion not in ("prismatic", "fixed"):
        raise ValueError(f'insertion must be "prismatic" or "fixed", got {insertion!r}')
    if not plant.time_step() > 0.0:
        raise ValueError(
            "the continuum robot needs a discrete plant (time_step > 0) with SAP: its stiffness is "
            "modelled by PD-controlled joint actuators"
        )
    if plant.get_discrete_contact_approximation() == DiscreteContactApproximation.kTamsi:
        raise ValueError(
            'the continuum robot needs a SAP-based discrete_contact_approximation ("sap", '
            '"similar" or "lagged"); with "tamsi" the PD stiffness is explicit and diverges'
        )
    for fname, val in (("insertion_stiffness", insertion_stiffness),):
        if not (math.isfinite(val) and val > 0.0):
            raise ValueError(f"{fname} must be positive and finite, got {val!r}")
    if insertion_damping is not None and not (math.isfinite(insertion_damping) and insertion_damping >= 0):
        raise ValueError(f"insertion_damping must be finite and >= 0, got {insertion_damping!r}")
    if not insertion_force_limit > 0.0:
        raise ValueError(f"insertion_force_limit must be > 0 (inf = none), got {insertion_force_limit!r}")
    X_WE = RigidTransform() if X_WEntry is None else RigidTransform(X_WEntry)

    placements: list[MagnetPlacement] = place_magnets(params, list(magnets))
    instance = plant.AddModelInstance(name)
    N = params.num_elements
    lengths = params.body_lengths
    bounds = params.body_arc_bounds

    bodies = []
    for i in range(params.num_bodies):
        pm = [(p.magnet.mass, p.p_BM) for p in placements if p.body_index == i and p.magnet.mass > 0]
        bodies.append(plant.AddRigidBody(f"segment_{i}", instance, _body_spatial_inertia(params, i, pm)))

    entry_frame = plant.AddFrame(FixedOffsetFrame(f"{name}_entry", plant.world_frame(), X_WE))
    insertion_joint = None
    actuators = []
    if insertion == "prismatic":
        insertion_joint = plant.AddJoint(
            PrismaticJoint(f"{name}_insertion", entry_frame, bodies[0].body_frame(), [1.0, 0.0, 0.0])
        )
        insertion_joint.set_default_translation(float(initial_insertion))
        kd = insertion_damping
        if kd is None:
            kd = 2.0 * math.sqrt(insertion_stiffness * params.total_mass)
        act = plant.AddJointActuator(f"{name}_insertion", insertion_joint, insertion_force_limit)
        act.set_controller_gains(PdControllerGains(p=insertion_stiffness, d=kd))
        actuators.append(act)
    else:
        plant.AddJoint(WeldJoint(f"{name}_base_weld", entry_frame, bodies[0].body_frame(), RigidTransform()))

    # Joint damping d = beta k, floored at beta >= MIN_DAMPING_TIME_FRACTION * time_step so that
    # SAP never clamps the PD stiffness in its near-rigid regime (see module docstring).
    beta = max(params.damping_time_constant, MIN_DAMPING_TIME_FRACTION * plant.time_step())
    kb, db = params.bending_stiffness, beta * params.bending_stiffness
    kt, dt_ = params.torsion_stiffness, beta * params.torsion_stiffness
    bend_y, bend_z, twist = [], [], []
    for k in range(N):
        F_parent = plant.AddFrame(
            FixedOffsetFrame(f"joint_{k}_on_parent", bodies[k].body_frame(),
                             RigidTransform([float(lengths[k]), 0.0, 0.0]))
        )
        a = plant.AddRigidBody(f"joint_{k}_y", instance, SpatialInertia.Zero())
        jy = plant.AddJoint(RevoluteJoint(f"bend_y_{k}", F_parent, a.body_frame(), [0.0, 1.0, 0.0]))
        if params.torsion:
            b = plant.AddRigidBody(f"joint_{k}_z", instance, SpatialInertia.Zero())
            jz = plant.AddJoint(RevoluteJoint(f"bend_z_{k}", a.body_frame(), b.body_frame(), [0.0, 0.0, 1.0]))
            jt = plant.AddJoint(RevoluteJoint(f"twist_{k}", b.body_frame(), bodies[k + 1].body_frame(),
                                              [1.0, 0.0, 0.0]))
            twist.append(jt)
        else:
            jz = plant.AddJoint(RevoluteJoint(f"bend_z_{k}", a.body_frame(), bodies[k + 1].body_frame(),
                                              [0.0, 0.0, 1.0]))
        bend_y.append(jy)
        bend_z.append(jz)
        gains = [(jy, kb, db), (jz, kb, db)]
        if params.torsion:
            gains.append((twist[-1], kt, dt_))
        for joint, kp, kd_ in gains:
            joint.set_default_damping(kd_)
            act = plant.AddJointActuator(joint.name(), joint)
            act.set_controller_gains(PdControllerGains(p=kp, d=0.0))
            actuators.append(act)
    actuators.sort(key=lambda act: int(act.index()))

    tip_frame = plant.AddFrame(
        FixedOffsetFrame(f"{name}_tip", bodies[-1].body_frame(), RigidTransform([float(lengths[-1]), 0, 0]))
    )

    r = 0.5 * float(params.outer_diameter)
    geometry_ids = []
    has_sg = plant.geometry_source_is_registered()
    if collision and has_sg and scene_graph is None:
        raise ValueError(
            "scene_graph is required (pass the SceneGraph from AddMultibodyPlant) to filter the "
            "rod's self-collisions; or pass collision=False"
        )
    for i, body in enumerate(bodies):
        a0 = r if i == 0 else 0.0
        a1 = float(lengths[i]) - r if i == len(bodies) - 1 else float(lengths[i])
        if a1 <= a0:
            a0 = a1 = 0.5 * float(lengths[i])
        X_BG = RigidTransform(_R_Z_TO_X, [0.5 * (a0 + a1), 0.0, 0.0])
        if has_sg and visual:
            plant.RegisterVisualGeometry(body, RigidTransform(_R_Z_TO_X, [0.5 * lengths[i], 0, 0]),
                                         Cylinder(r, float(lengths[i])), f"visual_{i}", _ROD_COLOR)
        if has_sg and collision:
            shape = Capsule(r, a1 - a0) if a1 > a0 else Sphere(r)
            geometry_ids.append(plant.RegisterCollisionGeometry(
                body, X_BG, shape, f"collision_{i}", _proximity_properties(proximity_properties, i, body)))
    if has_sg and visual:
        for k, p in enumerate(placements):
            plant.RegisterVisualGeometry(bodies[p.body_index], RigidTransform(p.p_BM),
                                         Sphere(1.05 * r), f"magnet_visual_{k}", _MAGNET_COLOR)
    if has_sg and collision:
        mgr = scene_graph.collision_filter_manager()
        if not self_collision:
            mgr.Apply(CollisionFilterDeclaration().ExcludeWithin(GeometrySet(geometry_ids)))
        else:
            for i in range(len(geometry_ids)):
                near = geometry_ids[i:i + 3]
                mgr.Apply(CollisionFilterDeclaration().ExcludeWithin(GeometrySet(near)))

    magnet_handles = [
        MagnetAttachment(bodies[p.body_index], p.p_BM.copy(), p.moment_B.copy(),
                         float(p.magnet.arc_length), p.magnet.name)
        for p in placements
    ]
    return ContinuumRobotHandle(
        name=name, params=params, model_instance=instance, bodies=bodies, tip_body=bodies[-1],
        tip_frame=tip_frame, entry_frame=entry_frame, magnets=magnet_handles, bend_y_joints=bend_y,
        bend_z_joints=bend_z, twist_joints=twist, insertion_joint=insertion_joint,
        actuators=actuators, collision_geometries=geometry_ids, X_WEntry=X_WE,
    )


def desired_state(plant, handle: ContinuumRobotHandle, *, insertion_position: float = 0.0,
                  insertion_velocity: float = 0.0, joint_positions: Mapping | None = None) -> np.ndarray:
    """Desired-state vector x_d = [q_d, v_d] (size 2 n_u) for ``handle.model_instance``.

    Ordered by increasing JointActuatorIndex (Drake's convention for the port).  Elastic joints
    get q_d = 0, v_d = 0 (rest shape) unless ``joint_positions`` maps a joint name to a
    pre-curvature angle; the insertion joint gets (``insertion_position``,
    ``insertion_velocity``), the latter being the velocity feed-forward.
    """
    acts = [plant.get_joint_actuator(i) for i in plant.GetJointActuatorIndices(handle.model_instance)]
    n = len(acts)
    xd = np.zeros(2 * n)
    ins = handle.insertion_joint
    names = {}
    for a, act in enumerate(acts):
        joint = act.joint()
        names[joint.name()] = a
        if ins is not None and joint.index() == ins.index():
            xd[a] = insertion_position
            xd[n + a] = insertion_velocity
    if (insertion_position != 0.0 or insertion_velocity != 0.0) and ins is None:
        raise ValueError("insertion_position/velocity given but the rod was added with insertion='fixed'")
    for jname, q in (joint_positions or {}).items():
        if jname not in names:
            raise ValueError(f"joint_positions: no actuated joint named {jname!r} in {handle.name!r}")
        xd[names[jname]] = float(q)
    return xd


def connect_constant_desired_state(builder, plant, handle: ContinuumRobotHandle, *,
                                   insertion_position: float = 0.0) -> ConstantVectorSource:
    """Feed the rest shape (and a fixed insertion position) to the desired-state input port."""
    src = builder.AddSystem(ConstantVectorSource(
        desired_state(plant, handle, insertion_position=insertion_position)))
    src.set_name(f"{handle.name}_desired_state")
    builder.Connect(src.get_output_port(), plant.get_desired_state_input_port(handle.model_instance))
    return src


def tip_pose(plant, plant_context, handle: ContinuumRobotHandle) -> RigidTransform:
    """World pose X_WT of the tip frame (origin at s = L, x along the tip tangent)."""
    return handle.tip_frame.CalcPoseInWorld(plant_context)


def tip_direction(plant, plant_context, handle: ContinuumRobotHandle) -> np.ndarray:
    """Unit tangent of the rod at the tip, world frame."""
    return tip_pose(plant, plant_context, handle).rotation().matrix()[:, 0].copy()


def centerline_points(plant, plant_context, handle: ContinuumRobotHandle) -> np.ndarray:
    """(N + 2, 3) world points along the centreline: proximal end, the N joints, the tip."""
    pts = [plant.EvalBodyPoseInWorld(plant_context, b).translation() for b in handle.bodies]
    pts.append(tip_pose(plant, plant_context, handle).translation())
    return np.array(pts)


def magnet_states(plant, plant_context, handle: ContinuumRobotHandle):
    """World positions (K, 3) and moments (K, 3) of the rod's K magnets."""
    p = np.zeros((len(handle.magnets), 3))
    m = np.zeros((len(handle.magnets), 3))
    for k, mag in enumerate(handle.magnets):
        X = plant.EvalBodyPoseInWorld(plant_context, mag.body)
        p[k] = X @ mag.p_BM
        m[k] = X.rotation() @ mag.moment_B
    return p, m


def insertion_position(plant, plant_context, handle: ContinuumRobotHandle) -> float:
    """Current insertion coordinate (m along x_E); 0 for a fixed base."""
    if handle.insertion_joint is None:
        return 0.0
    return float(handle.insertion_joint.get_translation(plant_context))

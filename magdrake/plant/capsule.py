"""Capsule robots in a MultibodyPlant: a rigid body with an embedded magnet (paper eqs. 19-22).

The capsule frame C has its origin at the centre of mass and its x axis along the capsule's
long axis.  Drake's ``Capsule`` shape lies along its own z axis, so the geometry is rotated by
+90 deg about y.  Newton-Euler dynamics (eqs. 19-22) are integrated by the plant itself.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.geometry import AddContactMaterial, Capsule, ProximityProperties
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.plant import CoulombFriction
from pydrake.multibody.tree import RotationalInertia, SpatialInertia


def pose_to_transform(pose) -> RigidTransform:
    """A pose with ``position`` (m) and ``rpy_deg`` (roll, pitch, yaw in degrees), e.g. a scenario
    ``Pose``, as a Drake ``RigidTransform``."""
    return xyz_rpy_deg_to_transform(pose.position, pose.rpy_deg)


def xyz_rpy_deg_to_transform(position, rpy_deg) -> RigidTransform:
    """Position (m) and roll, pitch, yaw (degrees) as a Drake ``RigidTransform``."""
    return RigidTransform(RollPitchYaw(np.radians(rpy_deg)), np.asarray(position, float))


@dataclass(frozen=True)
class CapsuleSpec:
    """What the plant needs to know of a capsule (SI units; the capsule frame's x axis is its long axis).

    ``buoyancy``: upward force (N) when >= 0, else computed by :func:`capsule_buoyancy`.
    """

    name: str
    mass: float
    inertia_diag: tuple
    diameter: float
    length: float
    magnet_moment: float
    magnet_axis: tuple = (1.0, 0.0, 0.0)
    buoyancy: float = 0.0


def capsule_volume(spec: CapsuleSpec) -> float:
    """Volume (m^3) of the capsule shape: a cylinder of length L - D between two hemispheres.

    ``spec``: a :class:`CapsuleSpec` (or anything with ``diameter`` and ``length``)."""
    r = 0.5 * spec.diameter
    return float(np.pi * r**2 * max(spec.length - spec.diameter, 0.0) + 4.0 / 3.0 * np.pi * r**3)


def capsule_buoyancy(spec: CapsuleSpec, fluid_density: float, gravity_magnitude: float) -> float:
    """Upward buoyancy (N): ``spec.buoyancy`` when >= 0, else Archimedes rho g V.

    ``spec``: a :class:`CapsuleSpec` (or anything with ``buoyancy``, ``diameter`` and ``length``)."""
    return spec.buoyancy if spec.buoyancy >= 0 else fluid_density * gravity_magnitude * capsule_volume(spec)


@dataclass
class CapsuleHandle:
    name: str
    body: object            # RigidBody
    model_instance: object  # ModelInstanceIndex
    moment_B: np.ndarray    # magnet moment in the body frame, A*m^2
    spec: CapsuleSpec
    config: object = None   # the caller's description of this capsule (the builder keeps the scenario
    #                         entry here); never read by the plant


def contact_properties(stiffness: float, dissipation: float, friction: float,
                       hydroelastic_modulus: float | None = None,
                       resolution_hint: float | None = None) -> ProximityProperties:
    """Proximity properties with contact material set explicitly (gram-scale bodies need it)."""
    props = ProximityProperties()
    AddContactMaterial(dissipation=dissipation, point_stiffness=stiffness,
                       friction=CoulombFriction(friction, friction), properties=props)
    return props


def add_capsule(plant, spec: CapsuleSpec, *, friction: float = 0.1, stiffness: float = 2e3,
                dissipation: float = 5.0) -> CapsuleHandle:
    """Add a capsule robot as a free body; returns its handle (the magnet is at the CoM)."""
    instance = plant.AddModelInstance(spec.name)
    I = RotationalInertia(*spec.inertia_diag, 0.0, 0.0, 0.0)
    M = SpatialInertia.MakeFromCentralInertia(spec.mass, np.zeros(3), I)
    body = plant.AddRigidBody(spec.name, instance, M)
    radius = 0.5 * spec.diameter
    cyl = max(spec.length - spec.diameter, 1e-6)
    X_BG = RigidTransform(RotationMatrix.MakeYRotation(np.pi / 2), np.zeros(3))
    shape = Capsule(radius, cyl)
    plant.RegisterVisualGeometry(body, X_BG, shape, f"{spec.name}_visual", np.array([0.85, 0.85, 0.9, 1.0]))
    plant.RegisterCollisionGeometry(body, X_BG, shape, f"{spec.name}_collision",
                                    contact_properties(stiffness, dissipation, friction))
    axis = np.asarray(spec.magnet_axis, float)
    moment_B = spec.magnet_moment * axis / np.linalg.norm(axis)
    return CapsuleHandle(spec.name, body, instance, moment_B, spec)

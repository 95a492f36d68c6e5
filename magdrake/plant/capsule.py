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

from ..scenario import CapsuleRobot, Pose


def pose_to_transform(pose: Pose) -> RigidTransform:
    """A scenario :class:`Pose` (position m, rpy in degrees) as a Drake ``RigidTransform``."""
    return RigidTransform(RollPitchYaw(np.radians(pose.rpy_deg)), np.asarray(pose.position, float))


def capsule_volume(cfg: CapsuleRobot) -> float:
    """Volume (m^3) of the capsule shape: a cylinder of length L - D between two hemispheres."""
    r = 0.5 * cfg.diameter
    return float(np.pi * r**2 * max(cfg.length - cfg.diameter, 0.0) + 4.0 / 3.0 * np.pi * r**3)


def capsule_buoyancy(cfg: CapsuleRobot, fluid_density: float, gravity_magnitude: float) -> float:
    """Upward buoyancy (N): ``cfg.buoyancy`` when >= 0, else Archimedes rho g V."""
    return cfg.buoyancy if cfg.buoyancy >= 0 else fluid_density * gravity_magnitude * capsule_volume(cfg)


@dataclass
class CapsuleHandle:
    name: str
    body: object            # RigidBody
    model_instance: object  # ModelInstanceIndex
    moment_B: np.ndarray    # magnet moment in the body frame, A*m^2
    config: CapsuleRobot


def contact_properties(stiffness: float, dissipation: float, friction: float,
                       hydroelastic_modulus: float | None = None,
                       resolution_hint: float | None = None) -> ProximityProperties:
    """Proximity properties with contact material set explicitly (gram-scale bodies need it)."""
    props = ProximityProperties()
    AddContactMaterial(dissipation=dissipation, point_stiffness=stiffness,
                       friction=CoulombFriction(friction, friction), properties=props)
    return props


def add_capsule(plant, cfg: CapsuleRobot, *, friction: float = 0.1, stiffness: float = 2e3,
                dissipation: float = 5.0) -> CapsuleHandle:
    """Add a capsule robot as a free body; returns its handle (the magnet is at the CoM)."""
    instance = plant.AddModelInstance(cfg.name)
    I = RotationalInertia(*cfg.inertia_diag, 0.0, 0.0, 0.0)
    M = SpatialInertia.MakeFromCentralInertia(cfg.mass, np.zeros(3), I)
    body = plant.AddRigidBody(cfg.name, instance, M)
    radius = 0.5 * cfg.diameter
    cyl = max(cfg.length - cfg.diameter, 1e-6)
    X_BG = RigidTransform(RotationMatrix.MakeYRotation(np.pi / 2), np.zeros(3))
    shape = Capsule(radius, cyl)
    plant.RegisterVisualGeometry(body, X_BG, shape, f"{cfg.name}_visual", np.array([0.85, 0.85, 0.9, 1.0]))
    plant.RegisterCollisionGeometry(body, X_BG, shape, f"{cfg.name}_collision",
                                    contact_properties(stiffness, dissipation, friction))
    axis = np.asarray(cfg.magnet_axis, float)
    moment_B = cfg.magnet_moment * axis / np.linalg.norm(axis)
    return CapsuleHandle(cfg.name, body, instance, moment_B, cfg)

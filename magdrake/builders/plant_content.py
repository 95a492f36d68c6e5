"""What the station's MultibodyPlant holds: the floor or anatomy, capsules, continuum robots and
UR5 arms, mapped from the scenario onto the plant builders' own parameters (``magdrake.plant``).

Every function here runs before ``plant.Finalize()`` except :func:`keep_arms_off_the_anatomy`.
"""
from __future__ import annotations

import numpy as np
from pydrake.geometry import Box
from pydrake.math import RigidTransform

from .. import scenario as sc
from ..plant.capsule import CapsuleHandle, CapsuleSpec, add_capsule, contact_properties, pose_to_transform
from .errors import BuildError

__all__ = ["add_floor", "add_capsules", "add_rods", "add_anatomy", "add_arms", "keep_arms_off_the_anatomy"]


def add_floor(plant, env: sc.EnvironmentConfig) -> list:
    """The ``floor`` anatomy: a 0.4 m x 0.4 m x 5 mm tissue plate whose top face is the z = 0
    plane of ``environment.pose``.  Returns its collision geometry ids ([] for other anatomies,
    which :func:`add_anatomy` adds once the robots exist)."""
    if env.anatomy != "floor" or env.model == "deformable":  # deformable floor: a FEM slab (add_anatomy)
        return []
    X = pose_to_transform(env.pose) @ RigidTransform([0.0, 0.0, -0.0025])
    props = contact_properties(env.contact_stiffness, env.hunt_crossley_dissipation, env.friction)
    slab = Box(0.4, 0.4, 0.005)
    ids = [plant.RegisterCollisionGeometry(plant.world_body(), X, slab, "floor", props)]
    plant.RegisterVisualGeometry(plant.world_body(), X, slab, "floor_visual", np.array([0.8, 0.6, 0.6, 0.3]))
    return ids


def add_capsules(plant, s: sc.Scenario) -> dict:
    """Every ``CapsuleRobot`` as a free body with its magnet; name -> ``CapsuleHandle`` (its
    ``config`` is the scenario entry)."""
    robots: dict[str, CapsuleHandle] = {}
    env = s.environment
    for r in s.robots:
        if isinstance(r, sc.CapsuleRobot):
            spec = CapsuleSpec(name=r.name, mass=r.mass, inertia_diag=tuple(r.inertia_diag), diameter=r.diameter,
                               length=r.length, magnet_moment=r.magnet_moment, magnet_axis=tuple(r.magnet_axis),
                               buoyancy=r.buoyancy)
            robots[r.name] = add_capsule(plant, spec, friction=env.friction, stiffness=env.contact_stiffness,
                                         dissipation=env.hunt_crossley_dissipation)
            robots[r.name].config = r
    return robots


def add_rods(plant, scene_graph, s: sc.Scenario):
    """Every ``ContinuumRobot`` (``rods.add_rods``); None without any."""
    if not any(isinstance(r, sc.ContinuumRobot) for r in s.robots):
        return None
    from . import rods

    try:
        return rods.add_rods(plant, scene_graph, s)
    except ValueError as exc:
        raise BuildError(str(exc)) from None


def add_anatomy(plant, scene_graph, s: sc.Scenario, robots: dict, rod_setup):
    """The scenario's anatomy with its contact model (magdrake.builders.anatomy); None for none/floor."""
    if s.environment.anatomy == "none" or (s.environment.anatomy == "floor" and s.environment.model != "deformable"):
        return None
    from .anatomy import add_environment_anatomy

    rods = dict(rod_setup.handles) if rod_setup is not None else {}
    rc = s.rod_control
    speed = max(rc.max_insertion_speed, rc.insertion_speed) if rods else None
    # A sheath delivered through the introducer: the rod is clamped at the introducer's exit.
    clamps = ({n: (h.X_WEntry @ np.array([float(h.params.length), 0.0, 0.0]), h.X_WEntry.rotation().matrix()[:, 0])
               for n, h in rods.items()} if rc.introducer_length > 0 else None)
    try:
        return add_environment_anatomy(plant, scene_graph, s.environment, rods=rods, capsules=robots,
                                       rod_insertion_speed=speed, rod_clamps=clamps)
    except (ValueError, FileNotFoundError) as exc:
        raise BuildError(f"environment: {exc}") from None


def add_arms(plant, s: sc.Scenario) -> dict:
    """A UR5 for every ``RobotArmMagnet`` with its magnet mount; actuator name -> ``UR5Handle``."""
    from ..plant.arm import MagnetMount, add_ur5

    arms = {}
    for i, a in enumerate(s.actuators):
        if isinstance(a, sc.RobotArmMagnet):
            try:
                mount = MagnetMount(offset=a.magnet_offset, tool_axis=tuple(a.tool_axis),
                                    moment_axis=tuple(a.moment_axis) if a.moment_axis else None,
                                    diameter=a.magnet_diameter, length=a.magnet_length, name=f"{a.name}_magnet")
                arms[a.name] = add_ur5(plant, name=a.name, X_WBase=pose_to_transform(a.base_pose), magnet=mount)
            except ValueError as exc:
                raise BuildError(f"actuators[{i}]: {exc}") from None
    return arms


def keep_arms_off_the_anatomy(plant, scene_graph, arms: dict, env_geometries: list) -> None:
    """The arms work outside the body: no contact between them and the anatomy (after Finalize)."""
    if not (arms and env_geometries):
        return
    from pydrake.geometry import CollisionFilterDeclaration, GeometrySet

    arm_geoms = [g for a in arms.values() for b in plant.GetBodyIndices(a.model_instance)
                 for g in plant.GetCollisionGeometriesForBody(plant.get_body(b))]
    scene_graph.collision_filter_manager().Apply(
        CollisionFilterDeclaration().ExcludeBetween(GeometrySet(arm_geoms), GeometrySet(env_geometries)))

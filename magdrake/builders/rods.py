"""Continuum robots in a scenario: plant, insertion drive, control, logging and metrics.

The builders (``magdrake.builders``: the station and ``add_rod_control``) call four hooks:

* :func:`add_rods` (before ``plant.Finalize``): every ``ContinuumRobot`` as a discretised rod
  (``plant.continuum_robot.add_continuum_robot``) on a prismatic insertion drive at its
  ``entry_pose``, its magnets as ``RobotMagnet`` (superposed wrench of all sources), and the
  optional introducer (``rod_control.introducer_length``): a rigid straight guide of four wall
  boxes around the entry axis ending where the tip is at zero insertion.  With it the rod bends
  only beyond the guide's exit, so the insertion coordinate q is the free length beyond the exit
  (the delivery model of the paper's simulator: the rod is deployed through a fixed point).
* :func:`connect_rods` (after ``Finalize``): the input device or path follower
  (``systems.rod``), the insertion drive on the rod's desired-state port, the steering
  controller + allocation (coil currents or the arm-held magnet's joints), the logged signals;
  rods that are not controlled are held straight at their initial insertion.
* :func:`set_rod_initial_conditions`: the arm joints of the initial allocation.
* :func:`rod_metrics`: ``max_bending_deg``, ``max_deviation_deg``, targets reached (tip within
  ``rod_control.target_radius``) and when, path-following errors.

Anatomy.  ``rod_control.anatomy`` (or ``environment.anatomy`` when it names a bundled anatomy)
provides targets, the entry and centerlines, posed by ``environment.pose``.  Until lumen contact
is wired (``plant.anatomy_contact``), the anatomy is geometry only: the rod moves in free space
(with the introducer and, optionally, the builder's floor).  ``add_rods`` registers the rods'
collision capsules with the environment's contact material so that contact can be switched on
by adding the anatomy geometry, without changing this module's control wiring.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.geometry import Box
from pydrake.math import RigidTransform

from .. import scenario as sc
from ..plant.capsule import contact_properties, pose_to_transform
from ..systems.magnetic_wrench import RobotMagnet
from .rod_anatomy import anatomy_targets, centerline_to_target, geometry_anatomy
from .rod_feedforward import field_authority_check, statics_table
from .rod_metrics import rod_metrics

__all__ = [
    "RodSetup",
    "RodWiring",
    "add_rods",
    "connect_rods",
    "set_rod_initial_conditions",
    "rod_metrics",
    "rod_parameters",
    "tracked_magnet",
    "geometry_anatomy",
    "anatomy_targets",
    "centerline_to_target",
]

_INTRODUCER_WALL = 2e-3  # m, wall-box thickness of the introducer
_INTRODUCER_COLOR = np.array([0.6, 0.6, 0.6, 0.25])


@dataclass
class RodSetup:
    """What :func:`add_rods` added (before Finalize)."""

    handles: dict                      # robot name -> ContinuumRobotHandle
    configs: dict                      # robot name -> scenario.ContinuumRobot
    magnets: list                      # RobotMagnet for every rod magnet ("<rod>.<magnet>")
    scene_graph: object = None
    introducer_geometries: list = field(default_factory=list)
    # Magnetic tracking of a rod (set by builder._add_tracking): rod name, the estimator's
    # ``poses`` output port ([p_m, m_hat] of the rod's controlled magnet) and whether the
    # controller reads it instead of the true tip pose (estimator.close_loop).
    tracked: str | None = None
    estimate_port: object = None
    close_loop: bool = False


@dataclass
class RodWiring:
    """What :func:`connect_rods` wired (after Finalize)."""

    command_ports: dict = field(default_factory=dict)      # coil actuator name -> currents port
    arm_command_ports: dict = field(default_factory=dict)  # arm name -> desired-state port (12)
    log_groups: list = field(default_factory=list)         # (group, columns, output port)
    setup: RodSetup | None = None
    controlled: str | None = None
    source: object = None            # CommandSource
    drive: object = None             # InsertionDrive
    controller: object = None        # RodController
    tip_state: object = None         # RodTipState
    tip_override: object = None      # TipStateOverride (tracking closes the loop) or None
    recorder: object = None          # CommandRecorder (out_dir/commands.csv; os.devnull without out_dir)
    arm_q_init: dict = field(default_factory=dict)          # arm name -> initial joints (rad)
    targets: dict = field(default_factory=dict)             # target name -> (position W, deflection deg)
    target_radius: float = 0.0
    references: dict = field(default_factory=dict)          # rod name -> bending reference (unit)
    magnet_names: dict = field(default_factory=dict)        # rod name -> controlled magnet's wrench name
    path: object = None              # PathTrajectory (autonomous)
    path_q_ref: float = 0.0
    mode: str = ""                   # allocation mode actually used


# ---------------------------------------------------------------------------------------------
# Geometry helpers
# ---------------------------------------------------------------------------------------------
def rod_parameters(r: sc.ContinuumRobot):
    """``models.rod.RodParameters`` of a scenario ``ContinuumRobot``."""
    from ..models.rod import RodParameters

    return RodParameters(
        length=r.length, outer_diameter=r.outer_diameter, inner_diameter=r.inner_diameter,
        youngs_modulus=r.youngs_modulus, density=r.density, poisson_ratio=r.poisson_ratio,
        n_segments=r.n_segments if r.n_segments > 0 else None,
        segment_length=r.segment_length if r.n_segments == 0 else None,
        torsion=r.torsion, damping_ratio=r.damping_ratio)


def _rod_magnets(params, r: sc.ContinuumRobot):
    from ..models.rod import Magnet, tip_magnet

    mags = []
    if r.tip_magnet_moment > 0:
        mags.append(tip_magnet(params, r.tip_magnet_moment, name="tip_magnet"))
    for k, m in enumerate(r.magnets):
        mags.append(Magnet(arc_length=m.arc_length, moment=(m.moment, 0.0, 0.0), name=m.name or f"magnet_{k}"))
    names = [m.name for m in mags]
    if len(set(names)) != len(names):
        raise ValueError(f"robots '{r.name}'.magnets: magnet names must be unique, got {names}")
    return mags


def _add_introducer(plant, handle, length: float, clearance: float, props) -> list:
    """Four wall boxes forming a square guide channel around the entry axis, ending at the exit."""
    X = handle.X_WEntry
    R = X.rotation()
    L = float(handle.params.length)
    r = 0.5 * float(handle.params.outer_diameter)
    a = r + clearance + 0.5 * _INTRODUCER_WALL
    w = 2.0 * (r + clearance + _INTRODUCER_WALL)
    centre = L - 0.5 * length
    ids = []
    for k, (offset, size) in enumerate((([0, a, 0], (length, _INTRODUCER_WALL, w)),
                                        ([0, -a, 0], (length, _INTRODUCER_WALL, w)),
                                        ([0, 0, a], (length, w, _INTRODUCER_WALL)),
                                        ([0, 0, -a], (length, w, _INTRODUCER_WALL)))):
        X_WG = RigidTransform(R, X @ (np.array([centre, 0.0, 0.0]) + np.asarray(offset, float)))
        box = Box(*size)
        ids.append(plant.RegisterCollisionGeometry(plant.world_body(), X_WG, box,
                                                   f"{handle.name}_introducer_{k}", props))
        plant.RegisterVisualGeometry(plant.world_body(), X_WG, box, f"{handle.name}_introducer_visual_{k}",
                                     _INTRODUCER_COLOR)
    return ids


# ---------------------------------------------------------------------------------------------
# Hooks
# ---------------------------------------------------------------------------------------------
def add_rods(plant, scene_graph, scenario: sc.Scenario) -> RodSetup:
    """Add every ContinuumRobot (before Finalize); ValueError names the robot and field."""
    from ..plant.continuum_robot import add_continuum_robot

    env = scenario.environment
    props = contact_properties(env.contact_stiffness, env.hunt_crossley_dissipation, env.friction)
    setup = RodSetup({}, {}, [], scene_graph)
    rc = scenario.rod_control
    for i, r in enumerate(scenario.robots):
        if not isinstance(r, sc.ContinuumRobot):
            continue
        try:
            params = rod_parameters(r)
            handle = add_continuum_robot(
                plant, params, name=r.name, X_WEntry=pose_to_transform(r.entry_pose), insertion="prismatic",
                magnets=_rod_magnets(params, r), scene_graph=scene_graph, proximity_properties=props,
                initial_insertion=r.initial_insertion)
        except ValueError as exc:
            raise ValueError(f"robots[{i}] ('{r.name}'): {exc}") from None
        setup.handles[r.name] = handle
        setup.configs[r.name] = r
        for mag in handle.magnets:
            setup.magnets.append(RobotMagnet(f"{r.name}.{mag.name}", mag.body.index(), mag.moment_B.copy(),
                                             mag.p_BM.copy()))
        if rc.introducer_length > 0:
            if rc.introducer_length > r.length:
                raise ValueError(f"rod_control.introducer_length: {rc.introducer_length} m exceeds the length of "
                                 f"'{r.name}' ({r.length} m)")
            setup.introducer_geometries += _add_introducer(plant, handle, rc.introducer_length,
                                                           rc.introducer_clearance, props)
    return setup


def tracked_magnet(plant, handle):
    """(magnet, initial position (3,), initial unit moment direction (3,), |m|) of the magnet
    that tracking follows: the rod's controlled magnet (:func:`_controlled_magnet`), posed in
    the plant's default context (the initial insertion, straight rod)."""
    mag = _controlled_magnet(handle)
    if mag is None:
        raise ValueError(f"robot '{handle.name}' has no magnet to track (tip_magnet_moment 0, no magnets)")
    X = plant.EvalBodyPoseInWorld(plant.CreateDefaultContext(), mag.body)
    m_W = X.rotation().matrix() @ mag.moment_B
    mm = float(np.linalg.norm(m_W))
    return mag, X @ mag.p_BM, m_W / mm, mm


def _controlled_magnet(handle):
    """The magnet the controller steers: the tip magnet, else the most distal one (or None)."""
    if not handle.magnets:
        return None
    tip = [m for m in handle.magnets if m.name == "tip_magnet"]
    return tip[0] if tip else max(handle.magnets, key=lambda m: m.arc_length)


def _actuator(scenario, rc, current_sources, arms):
    names = list(current_sources) + list(arms)
    if not names:
        raise ValueError("rod_control: steering needs a coil actuator (ElectromagnetArray, HelmholtzMaxwellCoils) "
                         "or an arm-held magnet (RobotArmMagnet); the scenario has none")
    if rc.actuator:
        if rc.actuator not in names:
            raise ValueError(f"rod_control.actuator: '{rc.actuator}' is not a coil actuator or arm magnet "
                             f"(available: {names})")
        return rc.actuator
    if len(names) != 1:
        raise ValueError(f"rod_control.actuator: name the actuator to drive (available: {names})")
    return names[0]


def keep_arms_off_the_rods(setup: RodSetup, plant, arms):
    """The arms work outside the body: no contact between them and the rods or the introducer."""
    if setup.scene_graph is None or not arms:
        return
    from pydrake.geometry import CollisionFilterDeclaration, GeometrySet

    arm_geoms = [g for a in arms.values() for b in plant.GetBodyIndices(a.model_instance)
                 for g in plant.GetCollisionGeometriesForBody(plant.get_body(b))]
    rod_geoms = [g for h in setup.handles.values() for g in h.collision_geometries]
    rod_geoms += list(setup.introducer_geometries)
    if arm_geoms and rod_geoms:
        setup.scene_graph.collision_filter_manager().Apply(
            CollisionFilterDeclaration().ExcludeBetween(GeometrySet(arm_geoms), GeometrySet(rod_geoms)))


def connect_rods(builder, station, scenario: sc.Scenario, *, out_dir: Path | None, meshcat=None) -> RodWiring:
    """Wire drives, controller and logging of the rods on top of ``station``
    (``builders.station.Station``, its Diagram added to ``builder``): each rod's PD desired state
    (the station's ``<rod>.desired_state`` input) comes from its insertion drive, or is held at
    the rod's initial insertion.  ValueError on bad settings.  ``out_dir`` None: the command
    recorder writes nothing (os.devnull)."""
    from pydrake.systems.primitives import ConstantVectorSource

    from ..plant.continuum_robot import desired_state
    from ..systems import rod as rcs

    setup, plant, events = station.rods, station.plant, station.events
    current_sources, arms, magnets = station.current_sources, station.arms, station.magnets

    rc = scenario.rod_control
    s = scenario.simulation
    period, dt = 1.0 / s.control_rate, scenario.plant_config.time_step
    wiring = RodWiring(setup=setup, target_radius=rc.target_radius)
    names = list(setup.handles)
    anatomy, X_WA = geometry_anatomy(scenario)
    if anatomy is not None:
        wiring.targets = anatomy_targets(anatomy, X_WA, rc.targets)
    wrench_names = [m.name for m in magnets]
    for n, h in setup.handles.items():
        ref = rc.reference_direction or h.X_WEntry.rotation().matrix()[:, 0]
        wiring.references[n] = np.asarray(ref, float) / np.linalg.norm(ref)
        mag = _controlled_magnet(h)
        wiring.magnet_names[n] = f"{n}.{mag.name}" if mag is not None else None

    controlled = None
    if rc.kind != "none":
        controlled = rc.robot or names[0]
        if controlled not in setup.handles:
            raise ValueError(f"rod_control.robot: '{controlled}' is not a continuum robot (robots: {names})")
    wiring.controlled = controlled
    for n, h in setup.handles.items():
        if n != controlled:
            hold = builder.AddSystem(ConstantVectorSource(
                desired_state(plant, h, insertion_position=setup.configs[n].initial_insertion)))
            hold.set_name(f"{h.name}_desired_state")
            builder.Connect(hold.get_output_port(), station.input_port(f"{n}.desired_state"))

    specs = []
    for n, h in setup.handles.items():
        mname = wiring.magnet_names[n]
        specs.append(rcs.RodSignalSpec(n, h, wrench_names.index(mname) if mname else None, wiring.references[n],
                                       controlled=n == controlled,
                                       magnet=_controlled_magnet(h) if n == setup.tracked else None))
    if controlled is not None:
        specs = _connect_controller(builder, station, scenario, setup, wiring, specs,
                                    current_sources=current_sources, arms=arms, events=events,
                                    out_dir=None if out_dir is None else Path(out_dir), meshcat=meshcat,
                                    period=period, dt=dt)
    if wiring.tip_state is not None:  # the controlled rod's signals from its RodTipState (cached)
        for sp in specs:
            sp.tip_port = sp.name == controlled
    signals = builder.AddSystem(rcs.RodSignals(specs, len(magnets)))
    signals.set_name("rod_signals")
    builder.Connect(station.output_port("body_poses"), signals.GetInputPort("body_poses"))
    if wiring.tip_state is not None:
        builder.Connect(wiring.tip_state.get_output_port(), signals.GetInputPort(f"tip_state_{controlled}"))
    builder.Connect(station.output_port("magnet_field"), signals.GetInputPort("magnet_field"))
    if controlled is not None:
        builder.Connect(wiring.controller.GetOutputPort("desired_heading"),
                        signals.GetInputPort(f"desired_heading_{controlled}"))
        builder.Connect(wiring.source.get_output_port(), signals.GetInputPort(f"command_{controlled}"))
    wiring.log_groups.insert(0, ("rods", signals.columns, signals.GetOutputPort("signals")))
    return wiring


def _connect_controller(builder, station, scenario, setup, wiring, specs, *, current_sources, arms, events,
                        out_dir, meshcat, period, dt):
    from ..models.trajectory import PathTrajectory
    from ..systems import rod as rcs

    rc = scenario.rod_control
    plant = station.plant
    n = wiring.controlled
    h, cfg = setup.handles[n], setup.configs[n]
    R_WE = h.X_WEntry.rotation().matrix()
    axis, basis = R_WE[:, 0], (R_WE[:, 1], R_WE[:, 2])
    d0 = np.asarray(rc.initial_direction, float) if rc.initial_direction else axis.copy()
    d0 = d0 / np.linalg.norm(d0)
    mag = _controlled_magnet(h)
    if mag is None:
        raise ValueError(f"rod_control: robot '{n}' has no magnet to steer (tip_magnet_moment 0, no magnets)")
    tip = builder.AddSystem(rcs.RodTipState(h, mag))
    tip.set_name(f"{n}_tip_state")
    builder.Connect(station.output_port("body_poses"), tip.get_input_port(0))
    wiring.tip_state = tip
    L = float(h.params.length)
    q_ref = 0.0

    # Input device / path follower.
    if rc.kind == "autonomous":
        if rc.path == "waypoints":
            pts = np.asarray(rc.waypoints, float)
        else:
            anatomy, X_WA = geometry_anatomy(scenario)
            if anatomy is None:
                raise ValueError("rod_control.path: 'anatomy' needs rod_control.anatomy (or a bundled "
                                 "environment.anatomy)")
            pts = centerline_to_target(anatomy, rc.path_target, X_WA)
        path = PathTrajectory(pts, None, rc.insertion_speed, 0.0, rc.path_degree, "path_tangent")
        q_ref = float((pts[0] - h.X_WEntry.translation()) @ axis) - L
        wiring.path, wiring.path_q_ref = path, q_ref
        mode, kind = "velocity", "heading"
    elif rc.input == "replay":
        table = rcs.read_command_file(rcs.resolve_command_file(rc.replay_file))
        mode, kind = table.insertion_mode, table.direction_kind
        if kind != rc.steering:
            raise ValueError(f"rod_control.replay_file: {kind} directions but steering is '{rc.steering}'")
    else:
        mode, kind = "velocity", rc.steering
    q_max = rc.max_insertion if rc.max_insertion > 0 else math.inf
    u0 = np.concatenate([[0.0], d0])  # every device's command before its first tick
    if rc.kind == "autonomous":
        source = rcs.PathFollowingSource(path, q_ref, rc.insertion_speed, period, initial_direction=d0)
    elif rc.input == "replay":
        source = rcs.ReplayCommandSource(table, period, initial_command=u0)
    elif rc.input == "keyboard":
        if meshcat is None:
            raise ValueError("rod_control.input: 'keyboard' needs a Meshcat (run with --meshcat or set "
                             "outputs.meshcat: true)")
        source = rcs.KeyboardCommandSource(meshcat, period, axis, basis, speed=rc.insertion_speed,
                                           max_speed=rc.max_insertion_speed, angle_step_deg=rc.key_angle_step_deg,
                                           direction_kind=kind, initial_command=u0)
    elif rc.input == "gamepad":
        if meshcat is None:
            raise ValueError("rod_control.input: 'gamepad' needs a Meshcat (run with --meshcat or set "
                             "outputs.meshcat: true), whose page reads the gamepad")
        from ..systems.rod.gamepad import GamepadCommandSource

        source = GamepadCommandSource(meshcat, period, axis, basis, max_speed=rc.max_insertion_speed,
                                      direction_kind=kind, initial_command=u0)
    elif rc.input == "navigator":  # plans on the centerline graph and retries (models/navigation.py)
        anatomy, X_WA = geometry_anatomy(scenario)
        source = rcs.make_navigator(
            period, anatomy, X_WA, list(wiring.targets), axis, rc, max_insertion=min(q_max, L),
            home=rc.operator_home_insertion if rc.operator_home_insertion >= 0 else cfg.initial_insertion,
            magnet_names=[m.name for m in station.magnets], magnet=wiring.magnet_names[n], initial_command=u0)
    else:  # operator
        if not wiring.targets:
            raise ValueError("rod_control.input: 'operator' aims at anatomy targets; set rod_control.anatomy")
        home = rc.operator_home_insertion if rc.operator_home_insertion >= 0 else cfg.initial_insertion
        source = rcs.OperatorCommandSource(
            period, [(k, v[0]) for k, v in wiring.targets.items()], axis, speed=rc.insertion_speed,
            retract_speed=rc.operator_retract_speed, home=home, radius=rc.target_radius,
            max_insertion=min(q_max, L), timeout=rc.operator_target_timeout, dwell=rc.operator_dwell,
            initial_command=u0)
    source = builder.AddSystem(source)
    source.set_name(f"{n}_command")
    wiring.source = source
    recorder = builder.AddSystem(rcs.CommandRecorder.for_device(
        source, os.devnull if out_dir is None else out_dir / "commands.csv"))
    recorder.set_name(f"{n}_command_recorder")
    builder.Connect(source.get_output_port(), recorder.get_input_port())
    wiring.recorder = recorder
    if source.HasInputPort("tip_state"):
        builder.Connect(tip.get_output_port(), source.GetInputPort("tip_state"))
    if source.HasInputPort("magnet_field"):
        builder.Connect(station.output_port("magnet_field"), source.GetInputPort("magnet_field"))

    drive = builder.AddSystem(rcs.InsertionDrive(
        plant, h, period=period, offset=dt, mode=mode, max_speed=rc.max_insertion_speed, q_min=rc.min_insertion,
        q_max=q_max, q0=cfg.initial_insertion))
    drive.set_name(f"{n}_insertion_drive")
    wiring.drive = drive
    builder.Connect(source.get_output_port(), drive.GetInputPort("command"))
    builder.Connect(drive.get_output_port(), station.input_port(f"{n}.desired_state"))

    # Actuator backend and the allocation mode.
    aname = _actuator(scenario, rc, current_sources, arms)
    steering = "heading" if rc.kind == "autonomous" else rc.steering
    force = rc.force
    moment = float(np.linalg.norm(mag.moment_B))
    X0 = plant.EvalBodyPoseInWorld(plant.CreateDefaultContext(), mag.body)
    p0, m0 = X0 @ mag.p_BM, X0.rotation().matrix() @ mag.moment_B
    torque_as_field = steering == "heading" and ((aname in arms and rc.arm_torque == "field")
                                                 or (aname in current_sources and rc.coil_torque == "field"))
    blocks = lambda f: ("field" if steering == "field" or torque_as_field else "torque") + (
        "" if f == "none" else "_force")
    refs = dict(field_ref=rc.field_magnitude, torque_ref=moment * rc.field_magnitude, force_ref=rc.force_scale)
    if aname in current_sources:
        from ..models.allocation import ElectromagnetAllocator

        src = current_sources[aname]
        limits = src.equivalent_limits() if getattr(src, "saturating", False) else src.limits
        alloc = ElectromagnetAllocator(limits, mode=blocks(force), axial_weight=rc.axial_weight, **refs)
        if force == "lateral":
            probe = alloc.solve(src.actuation_matrix(p0), m0, np.zeros(alloc.n_targets))
            if probe.rank < probe.task_dof:
                events.add(0.0, "actuation_rank",
                           f"{aname}: lateral position control is not possible: actuation matrix rank {probe.rank} "
                           f"< {probe.task_dof} independent {blocks(force).replace('_', ' + ')} components at the tip "
                           "(a torque counts 2, a field or force 3); orientation control only",
                           once_key=f"rodlateral:{aname}")
                force = "none"
                alloc = ElectromagnetAllocator(limits, mode=blocks(force), axial_weight=rc.axial_weight, **refs)
        backend = rcs.CurrentBackend(src, alloc, aname)
        if wiring.path is not None and hasattr(src, "field_magnitude_bound"):
            field_authority_check(src, aname, wiring.path, float(h.params.bending_rigidity), moment, events)
    else:
        backend, force = _arm_backend(scenario, rc, plant, arms[aname], aname, p0, m0, d0, steering, force, blocks,
                                      refs, events, wiring)
    wiring.mode = blocks(force)
    ctrl_offset = dt
    if setup.tracked == n and setup.close_loop and setup.estimate_port is not None:
        # Closed by tracking: run just after the estimator's update, so that the controller acts
        # on the estimate of this sample rather than of the previous one (one period less delay).
        est = setup.estimate_port.get_system()
        if getattr(est, "offset", None) is not None:
            e_off = float(est.offset) % period
            ctrl_offset = e_off + 1e-4 * period if e_off + 1e-4 * period < period else dt
    ctrl = builder.AddSystem(rcs.RodController(
        backend, period=period, offset=ctrl_offset, steering=steering, force=force, field_magnitude=rc.field_magnitude,
        initial_direction=d0, gains=(rc.kp, rc.ki, rc.kd), max_torque=rc.max_torque,
        lateral_gains=(rc.lateral_kp, rc.lateral_ki, rc.lateral_kd), max_force=rc.max_force,
        axial_gain=rc.axial_kp, path_q_ref=wiring.path_q_ref,
        path=wiring.path, events=events, torque_as_field=torque_as_field,
        bending_stiffness=(h.params.bending_rigidity if rc.feedforward != "none" and wiring.path is not None
                           else 0.0), feedforward="curvature" if rc.feedforward == "none" else rc.feedforward,
        parallel_field=rc.parallel_field if torque_as_field else 0.0,
        lookahead=rc.lookahead if wiring.path is not None else 0.0,
        statics_table=(statics_table(rc, h, wiring.path, wiring.path_q_ref) if rc.feedforward == "statics"
                       else None)))
    ctrl.set_name(f"{n}_controller")
    wiring.controller = ctrl
    builder.Connect(source.get_output_port(), ctrl.GetInputPort("command"))
    if setup.tracked == n and setup.close_loop and setup.estimate_port is not None:
        # Tracking closes the loop: the controller reads the estimated tip pose (q stays the drive's).
        ov = builder.AddSystem(rcs.TipStateOverride(
            moment, tip_offset=max(float(h.params.length) - float(mag.arc_length), 0.0),
            polarity=float(np.sign(mag.moment_B[0]) or 1.0)))
        ov.set_name(f"{n}_estimated_tip_state")
        builder.Connect(tip.get_output_port(), ov.GetInputPort("tip_state"))
        builder.Connect(setup.estimate_port, ov.GetInputPort("estimate"))
        builder.Connect(ov.get_output_port(), ctrl.GetInputPort("tip_state"))
        wiring.tip_override = ov
    else:
        builder.Connect(tip.get_output_port(), ctrl.GetInputPort("tip_state"))
    if backend.kind == "coils":
        wiring.command_ports[aname] = ctrl.GetOutputPort("currents")
    else:
        wiring.arm_command_ports[aname] = ctrl.GetOutputPort(f"{aname}_desired_state")
    cols = [f"{n}.{c}" for c in rcs.RodController.DIAGNOSTICS]
    wiring.log_groups.append(("rod_control", cols, ctrl.GetOutputPort("diagnostics")))
    labels = (wiring.mode.split("_")[0], "force")
    units = ("T" if labels[0] == "field" else "Nm", "N")
    tcols = [f"{n}.target_{labels[k // 3]}_{'xyz'[k % 3]}_{units[k // 3]}" for k in range(ctrl.rows)]
    wiring.log_groups.append(("rod_targets", tcols, ctrl.GetOutputPort("targets")))
    for sp in specs:
        if sp.name == n:
            sp.insertion_mode = mode
    return specs


def _arm_backend(scenario, rc, plant, arm, aname, p0, m0, d0, steering, force, blocks, refs, events, wiring):
    from ..models.allocation import PermanentMagnetAllocator
    from ..models.ur5_kinematics import UR5_POSITION_LOWER, UR5_POSITION_UPPER
    from ..systems import rod as rcs
    from ..systems.magnet_allocation import ArmMagnetKinematics

    acfg = next(a for a in scenario.actuators if a.name == aname)
    kin = ArmMagnetKinematics(plant, [arm], [acfg.magnet_moment])
    q0 = np.radians(acfg.initial_joints_deg)

    def make(f):
        return PermanentMagnetAllocator(
            mode=blocks(f), joint_lower=UR5_POSITION_LOWER, joint_upper=UR5_POSITION_UPPER,
            max_joint_speed=rc.max_joint_speed, damping_max=rc.damping,
            manipulability_threshold=rc.manipulability_threshold, arm_joints=[list(range(6))], posture=q0,
            posture_gain=rc.posture_gain, **refs)

    alloc = make(force)
    if force == "lateral":
        p_a, m_a, J = kin(q0)
        probe = alloc.step(q0, p_a, m_a, J, p0[None], m0[None], np.zeros((1, alloc.rows_per_robot)), 1.0)
        sv = np.linalg.svd(np.asarray(probe.jacobian), compute_uv=False)
        rank = int(np.sum(sv > 1e-9 * sv[0])) if sv.size and sv[0] > 0 else 0
        if rank < probe.task_dof:
            events.add(0.0, "actuation_rank", f"{aname}: lateral position control is not possible: task Jacobian "
                       f"rank {rank} < {probe.task_dof}; orientation control only", once_key=f"rodlateral:{aname}")
            force = "none"
            alloc = make(force)
    q_init = q0
    if steering == "field" or blocks("none") == "field":
        # Initial allocation: the arm starts where the initial field is met (field rows only: a
        # zero force is generally not reachable together with a field along the tip; small
        # bounded steps from the configured joints keep the arm's posture).
        sol = make("none").solve(q0, kin, p0[None], m0[None], (rc.field_magnitude * d0)[None], dt=0.1,
                                 max_iterations=300)
        if not sol.converged:
            events.add(0.0, "allocation", f"initial arm allocation of '{aname}' did not meet the initial field "
                       f"target: " + "; ".join(sol.events[-3:]))
        q_init = sol.q_new
    wiring.arm_q_init[aname] = q_init.copy()
    return rcs.ArmBackend(kin, alloc, q_init, rc.allocation_iterations), force


def set_rod_initial_conditions(sim, plant_context) -> None:
    """Arms driven by a rod controller start at their initial allocation."""
    wiring = sim.handles.get("rods")
    if wiring is None:
        return
    for name, q in wiring.arm_q_init.items():
        sim.arms[name].set_positions(plant_context, q)
        sim.arm_q0[name] = q.copy()

"""Cross-field checks of a typed scenario (after every field is in range): time steps and log rows,
robots, actuators, trajectories, sensors, the estimator, plug-ins and rod control."""
from __future__ import annotations

import math

from .. import scenario as sc
from .errors import ScenarioError, short_text
from .schema import plugin_params

#: Most time steps of one run (simulation.duration / plant_config.time_step).
MAX_STEPS = 10_000_000
#: Most rows of timeseries.csv (duration x log_rate).
MAX_LOG_ROWS = 2_000_000
#: Most sensors of one array.
MAX_SENSORS = 1000


def _norm(v) -> float:
    return math.sqrt(sum(float(x) * float(x) for x in v))


def _dist(a, b) -> float:
    return math.sqrt(sum((float(x) - float(y)) ** 2 for x, y in zip(a, b)))


def _sensor_positions(c: sc.SensorArrayConfig) -> list:
    """World positions of a stationary array's sensors (as ``models.tracking.sensors``)."""
    if c.layout == "points":
        return [list(p) for p in c.positions]
    if c.layout != "grid":
        return []
    cx, cy, z = c.center
    xs = [cx + (i - 0.5 * (c.nx - 1)) * c.spacing for i in range(c.nx)]
    ys = [cy + (j - 0.5 * (c.ny - 1)) * c.spacing for j in range(c.ny)]
    return [[x, y, z] for y in ys for x in xs]


def _sensor_count(c: sc.SensorArrayConfig) -> int:
    if c.layout == "grid":
        return c.nx * c.ny
    return len(c.positions) if c.layout == "points" else len(c.beacon_positions)


def _check_simulation(s: sc.Scenario, errors: list[str]) -> None:
    sim = s.simulation
    dt = s.plant_config.time_step
    steps = sim.duration / dt
    if steps > MAX_STEPS:
        errors.append(f"simulation.duration: {sim.duration} s at plant_config.time_step {dt} s is {steps:.3g} steps; "
                      f"accepted at most {MAX_STEPS:.0e} (shorten the duration or raise the time step)")
    if sim.duration < dt:
        errors.append(f"simulation.duration: must be >= plant_config.time_step ({dt} s), got {sim.duration}")
    rows = sim.duration * sim.log_rate
    if rows > MAX_LOG_ROWS:
        errors.append(f"simulation.log_rate: {sim.log_rate} Hz over {sim.duration} s is {rows:.3g} rows of "
                      f"timeseries.csv; accepted at most {MAX_LOG_ROWS:.0e}")
    plant_rate = 1.0 / dt
    if sim.control_rate > plant_rate * (1 + 1e-9):
        errors.append(f"simulation.control_rate: must be <= 1 / plant_config.time_step ({plant_rate:g} Hz), the "
                      f"plant's rate, got {sim.control_rate}")
    for i, c in enumerate(s.sensors):
        if c.sample_rate > plant_rate * (1 + 1e-9):
            errors.append(f"sensors[{i}].sample_rate: must be <= 1 / plant_config.time_step ({plant_rate:g} Hz), "
                          f"got {c.sample_rate}")


def _check_robots(s: sc.Scenario, errors: list[str]) -> None:
    if not s.robots and s.environment.anatomy == "none":
        errors.append("robots: the scenario has no robot and no anatomy, so nothing to simulate; add a "
                      "!CapsuleRobot or !ContinuumRobot to robots")
    g_ref = max(_norm(s.simulation.gravity), 9.81)
    caps = [(i, r) for i, r in enumerate(s.robots) if isinstance(r, sc.CapsuleRobot)]
    for i, r in caps:
        if r.length < r.diameter:
            errors.append(f"robots[{i}].length: must be >= diameter ({r.diameter} m) for a capsule, got {r.length}")
        if _norm(r.magnet_axis) < 1e-12:
            errors.append(f"robots[{i}].magnet_axis: must be a non-zero vector")
        I = r.inertia_diag
        for k in range(3):
            if I[k] > (I[(k + 1) % 3] + I[(k + 2) % 3]) * (1 + 1e-9):
                errors.append(f"robots[{i}].inertia_diag: principal moments must satisfy the triangle inequality "
                              f"(each <= the sum of the other two), got {list(I)}")
                break
        radius = 0.5 * r.diameter
        volume = math.pi * radius**2 * max(r.length - r.diameter, 0.0) + 4.0 / 3.0 * math.pi * radius**3
        buoyancy = r.buoyancy if r.buoyancy >= 0 else s.environment.fluid_density * _norm(s.simulation.gravity) * volume
        weight = r.mass * g_ref
        if buoyancy > 10.0 * weight:
            what = "buoyancy" if r.buoyancy >= 0 else "buoyancy (from environment.fluid_density)"
            errors.append(f"robots[{i}].buoyancy: {what} {buoyancy:.4g} N is {buoyancy / weight:.3g} times the "
                          f"capsule's weight ({weight:.4g} N at {g_ref:g} m/s^2); accepted at most 10 times (the "
                          "displaced fluid's weight: fluid over mean capsule density)")
    for a_idx, (i, r) in enumerate(caps):
        for j, q in caps[a_idx + 1:]:
            d = _dist(r.initial_pose.position, q.initial_pose.position)
            if d < 0.5 * (r.diameter + q.diameter):
                errors.append(f"robots[{j}].initial_pose.position: capsule '{q.name}' overlaps capsule '{r.name}' "
                              f"(centres {d:.4g} m apart, less than the sum of their radii "
                              f"{0.5 * (r.diameter + q.diameter):.4g} m)")


def _check_actuators(s: sc.Scenario, errors: list[str]) -> None:
    caps = [r for r in s.robots if isinstance(r, sc.CapsuleRobot)]

    def inside(point, what: str, path: str):
        for r in caps:
            d = _dist(point, r.initial_pose.position)
            if d < 0.5 * r.diameter:
                errors.append(f"{path}: the {what} is inside capsule '{r.name}' at its initial position ({d:.3g} m "
                              f"from its centre, within its radius {0.5 * r.diameter:g} m): the dipole field is "
                              "singular there")
                return

    for i, a in enumerate(s.actuators):
        if isinstance(a, sc.ElectromagnetArray):
            if not a.coils:
                errors.append(f"actuators[{i}].coils: an electromagnet array needs at least one coil")
            if a.currents and len(a.currents) != len(a.coils):
                errors.append(f"actuators[{i}].currents: expected {len(a.coils)} values (one per coil), got {len(a.currents)}")
            named = [c.name for c in a.coils if c.name != "coil"]
            dup = sorted({n for n in named if named.count(n) > 1})
            if dup:
                errors.append(f"actuators[{i}].coils: coil names must be unique, repeated: {dup}")
            for j, c in enumerate(a.coils):
                if _norm(c.axis) < 1e-12:
                    errors.append(f"actuators[{i}].coils[{j}].axis: must be a non-zero vector")
                if c.model == "dipole":
                    inside(c.center, "dipole-model coil's centre", f"actuators[{i}].coils[{j}].center")
        if isinstance(a, sc.HelmholtzMaxwellCoils):
            for fname in ("helmholtz_constants", "maxwell_constants"):
                v = getattr(a, fname)
                if v and len(v) != 3:
                    errors.append(f"actuators[{i}].{fname}: expected 3 values (x, y, z) or none, got {len(v)}")
            if a.currents and len(a.currents) != 6:
                errors.append(f"actuators[{i}].currents: expected 6 values [hx, hy, hz, mx, my, mz], got {len(a.currents)}")
        if isinstance(a, sc.FixedPermanentMagnet):
            inside(a.position, "magnet", f"actuators[{i}].position")
        if isinstance(a, sc.RobotArmMagnet):
            for fname in ("tool_axis", "moment_axis"):
                v = getattr(a, fname)
                if v and (len(v) != 3 or _norm(v) < 1e-12):
                    errors.append(f"actuators[{i}].{fname}: expected a non-zero 3-vector, got {v}")


def _check_trajectories(s: sc.Scenario, errors: list[str]) -> None:
    robot_names = [r.name for r in s.robots]
    capsule_names = [r.name for r in s.robots if isinstance(r, sc.CapsuleRobot)]
    followed = []
    for i, t in enumerate(s.trajectories):
        name = t.robot or (robot_names[0] if robot_names else "")
        if isinstance(t, sc.PythonSystem):
            if name not in capsule_names:
                errors.append(f"trajectories[{i}].robot: '{name}' is not a capsule; capsules are {capsule_names}")
            elif name in followed:
                errors.append(f"trajectories[{i}].robot: robot '{name}' already has a trajectory")
            followed.append(name)
            continue
        if name not in robot_names:
            errors.append(f"trajectories[{i}].robot: '{t.robot}' is not a robot name; robots are {robot_names}")
        elif name not in capsule_names:
            errors.append(f"trajectories[{i}].robot: '{name}' is a continuum robot; trajectories drive capsules "
                          f"({capsule_names or 'none'}); continuum robots follow rod_control")
        elif name in followed:
            errors.append(f"trajectories[{i}].robot: robot '{name}' already has a trajectory")
        followed.append(name)
        if t.kind == "waypoints" and len(t.waypoints) < 2:
            errors.append(f"trajectories[{i}].waypoints: kind 'waypoints' needs at least 2 waypoints, got {len(t.waypoints)}")
        for j, w in enumerate(t.waypoints):
            if len(w) != 3:
                errors.append(f"trajectories[{i}].waypoints[{j}]: expected 3 values (x, y, z in m), got {len(w)}")
        for j, h in enumerate(t.headings):
            if len(h) != 3 or _norm(h) < 1e-12:
                errors.append(f"trajectories[{i}].headings[{j}]: expected a non-zero 3-vector, got {h}")
        if len(t.headings) not in (0, 1) and len(t.headings) != len(t.waypoints):
            errors.append(f"trajectories[{i}].headings: give one heading or one per waypoint "
                          f"({len(t.waypoints)}), got {len(t.headings)}")


def _check_sensors(s: sc.Scenario, errors: list[str]) -> None:
    names = [c.name for c in s.sensors]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        errors.append(f"sensors: sensor array names must be unique, repeated: {dup}")
    caps = [r for r in s.robots if isinstance(r, sc.CapsuleRobot)]
    magnets = [(f"actuators[{i}] ('{a.name}')", a.position) for i, a in enumerate(s.actuators)
               if isinstance(a, sc.FixedPermanentMagnet)]
    for i, c in enumerate(s.sensors):
        n = _sensor_count(c)
        what = "beacons" if c.layout == "on_robot" else "sensors"
        if n > MAX_SENSORS:
            errors.append(f"sensors[{i}]: {n} {what}; accepted at most {MAX_SENSORS} per array")
            continue
        bad = [k for k in c.dead_sensors if k >= n]
        if bad:
            errors.append(f"sensors[{i}].dead_sensors: indices must be in [0, {n}) (the array has {n} {what}), "
                          f"got {bad}")
        elif n and len(set(c.dead_sensors)) >= n:
            errors.append(f"sensors[{i}].dead_sensors: all {n} {what} are dead; at least one must read")
        for k, p in enumerate(_sensor_positions(c)):
            hit = next((r for r in caps if _dist(p, r.initial_pose.position) < 0.5 * r.diameter), None)
            if hit is not None:
                errors.append(f"sensors[{i}]: sensor {k} at {[round(float(x), 6) for x in p]} m is inside capsule "
                              f"'{hit.name}' at its initial position: the magnet's field is singular there")
                break
            near = next((m for m in magnets if _dist(p, m[1]) < 1e-3), None)
            if near is not None:
                errors.append(f"sensors[{i}]: sensor {k} at {[round(float(x), 6) for x in p]} m is within 1 mm of "
                              f"the magnet of {near[0]}: the dipole field is singular there")
                break
        if c.layout == "on_robot":
            for k, b in enumerate(c.beacon_positions):
                hit = next((r for r in caps if len(b) == 3 and _dist(b, r.initial_pose.position) < 0.5 * r.diameter),
                           None)
                if hit is not None:
                    errors.append(f"sensors[{i}].beacon_positions[{k}]: the beacon is inside capsule '{hit.name}' "
                                  "at its initial position (where the sensor is): its field is singular there")
                    break


def _check_plugins(s: sc.Scenario, errors: list[str]) -> None:
    """Each ``!PythonSystem`` names a factory as 'module:function' or 'file.py:function'."""
    parts = [("controller", s.controller), ("estimator", s.estimator), ("allocation", s.allocation)]
    parts += [(f"trajectories[{i}]", t) for i, t in enumerate(s.trajectories)]
    for path, part in parts:
        if not isinstance(part, sc.PythonSystem):
            continue
        mod, sep, fn = part.factory.rpartition(":")
        if not sep or not mod or not fn.isidentifier():
            errors.append(f"{path}.factory: expected 'package.module:function' or 'file.py:function', got "
                          f"{short_text(repr(part.factory), 80)}")
        try:
            plugin_params(part)
        except ScenarioError as exc:
            errors.append(f"{path}.{exc}")
    if s.allocation is not None and not (isinstance(s.controller, sc.PythonSystem)
                                         or s.controller.kind == "capsule_pid"):
        errors.append("allocation: a plug-in allocation turns a controller's targets into commands; "
                      "controller.kind must be 'capsule_pid' (or the controller a plug-in)")


def _check_estimator(s: sc.Scenario, errors: list[str]) -> None:
    e = s.estimator
    if isinstance(e, sc.PythonSystem):
        return
    if e.kind == "none":
        return
    if not s.sensors:
        errors.append(f"estimator.sensors: estimator '{e.kind}' needs at least one entry in 'sensors'")
        return
    names = [c.name for c in s.sensors]
    cfg = next((c for c in s.sensors if c.name == e.sensors), None) if e.sensors else s.sensors[0]
    if cfg is None:
        errors.append(f"estimator.sensors: '{e.sensors}' is not a sensor array name; arrays are {names}")
        return
    idx = names.index(cfg.name)
    robots = {r.name: r for r in s.robots}
    robot = e.robot or (s.robots[0].name if s.robots else "")
    if robot not in robots:
        errors.append(f"estimator.robot: '{robot}' is not a robot name; robots are {list(robots)}")
    elif cfg.layout == "on_robot" and not isinstance(robots[robot], sc.CapsuleRobot):
        errors.append(f"estimator.robot: an on_robot sensor is carried by a capsule; '{robot}' is a continuum robot")
    elif isinstance(robots[robot], sc.CapsuleRobot) and robots[robot].magnet_moment <= 0:
        errors.append(f"estimator.robot: capsule '{robot}' has no magnet to track (magnet_moment 0)")
    elif isinstance(robots[robot], sc.ContinuumRobot) and not (robots[robot].tip_magnet_moment > 0
                                                                or robots[robot].magnets):
        errors.append(f"estimator.robot: continuum robot '{robot}' has no magnet to track "
                      "(tip_magnet_moment 0, no magnets)")
    if cfg.noise_std <= 0:
        errors.append(f"sensors[{idx}].noise_std: estimation needs a positive noise level, got {cfg.noise_std}")
    if e.prior_position and len(e.prior_position) != 3:
        errors.append(f"estimator.prior_position: expected 3 values (x, y, z in m) or none, got {len(e.prior_position)}")
    if e.prior_direction and (len(e.prior_direction) != 3 or _norm(e.prior_direction) < 1e-12):
        errors.append(f"estimator.prior_direction: expected a non-zero 3-vector or none, got {e.prior_direction}")


def _check_rods(s: sc.Scenario, errors: list[str]) -> None:
    rc = s.rod_control
    rods = [r.name for r in s.robots if isinstance(r, sc.ContinuumRobot)]
    from ..environment_anatomy import bundled_anatomy_names, bundled_target_names

    if rc.anatomy and rc.anatomy not in bundled_anatomy_names():
        errors.append(f"rod_control.anatomy: '{short_text(rc.anatomy, 60)}' is not a bundled anatomy "
                      f"({', '.join(bundled_anatomy_names())})")
        return
    if rc.kind == "none":
        return
    if not rods:
        errors.append(f"rod_control.kind: '{rc.kind}' drives a continuum robot, but robots has none")
        return
    if rc.robot and rc.robot not in rods:
        errors.append(f"rod_control.robot: '{rc.robot}' is not a continuum robot (continuum robots: {rods})")
    coil_or_arm = [a.name for a in s.actuators if not isinstance(a, sc.FixedPermanentMagnet)]
    if rc.actuator and rc.actuator not in coil_or_arm:
        errors.append(f"rod_control.actuator: '{rc.actuator}' is not a coil actuator or arm magnet "
                      f"(available: {coil_or_arm})")
    anatomy = rc.anatomy or (s.environment.anatomy if s.environment.anatomy in bundled_anatomy_names() else "")
    if not anatomy:
        return
    targets = bundled_target_names(anatomy)
    for j, t in enumerate(rc.targets):
        if t not in targets:
            errors.append(f"rod_control.targets[{j}]: '{short_text(t, 60)}' is not a target of {anatomy} "
                          f"({', '.join(targets)})")
    if rc.kind == "autonomous" and rc.path == "anatomy" and rc.path_target and rc.path_target not in targets:
        errors.append(f"rod_control.path_target: '{short_text(rc.path_target, 60)}' is not a target of {anatomy} "
                      f"({', '.join(targets)})")


def check_cross(s: sc.Scenario, errors: list[str]) -> None:
    names = [r.name for r in s.robots] + [a.name for a in s.actuators]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        errors.append(f"robots/actuators: names must be unique, repeated: {dup}")
    _check_simulation(s, errors)
    _check_robots(s, errors)
    _check_actuators(s, errors)
    _check_trajectories(s, errors)
    _check_sensors(s, errors)
    _check_estimator(s, errors)
    _check_plugins(s, errors)
    _check_rods(s, errors)

"""Scenario settings of continuum-robot control (teleoperation, autonomous navigation).

Kept apart from ``scenario.py`` so that the rod capability can grow without touching the rest;
``Scenario.rod_control`` holds one :class:`RodControlConfig`.  The wiring is in
:mod:`magdrake.builders.rods`, the systems in :mod:`magdrake.systems.rod`.

Command vector (every input device, docs/continuum_robot.md "Control"): ``[insertion, d_x, d_y,
d_z]``; insertion is a speed (m/s) or a position (m) and d the commanded field direction
(``steering: field``) or desired tip heading (``steering: heading``).  Command files (CSV) carry
the same columns: ``time_s, insertion_m_per_s`` (or ``insertion_m``), ``field_x, field_y,
field_z`` (or ``heading_x ...``).

This module must not use ``from __future__ import annotations``: the scenario loader resolves
the field types in ``scenario.py``'s namespace.
"""
import math
from dataclasses import dataclass
from typing import List

from .config_fields import ANGLE_DEG, DIRECTION, POSITION
from .config_fields import config_field as _f




#: Controller kinds.
ROD_CONTROL_KINDS = ["none", "teleoperation", "autonomous"]
#: Teleoperation input devices: a command file, Meshcat keyboard/sliders, a gamepad through
#: Meshcat, the scripted operator that aims at the anatomy's targets (used to produce the
#: bundled replay files), or the navigator that plans on the centerline graph and retries
#: (models/navigation.py).
ROD_INPUTS = ["replay", "keyboard", "gamepad", "operator", "navigator"]


@dataclass
class RodControlConfig:
    """Control of one continuum robot (paper section III.C.2).

    ``teleoperation``: an input device commands advancement and the field direction
    (``steering: field``, open-loop field of ``field_magnitude`` at the tip: paper validation I
    and use case I) or the desired tip heading (``steering: heading``, orientation PID, eq. 31).
    ``autonomous``: constant insertion speed along a path; desired heading = path tangent at
    the tip's arc length; orientation PID -> torque (eq. 31); allocation to coil currents
    (eq. 34, bounded) or to the arm-held magnet's pose (eq. 33); ``force: lateral`` adds a
    gradient force towards the path when the actuator has enough independent components.
    """

    kind: str = _f("none", "", "continuum-robot controller", choices=ROD_CONTROL_KINDS)
    robot: str = _f("", "", "continuum robot it drives ('' = the first one); others are held", max_len=64)
    actuator: str = _f("", "", "magnetic actuator it drives ('' = the only coil set or arm magnet)", max_len=64)
    input: str = _f("replay", "", "teleoperation input device", choices=ROD_INPUTS)
    replay_file: str = _f("", "", "command CSV for input 'replay': an absolute path, a path relative to the "
                          "working directory, or a file name in magdrake/scenarios/")
    steering: str = _f("field", "", "meaning of the commanded direction: the field direction at the tip "
                       "(open loop) or the desired tip heading (orientation PID)", choices=["field", "heading"])
    force: str = _f("none", "", "force rows of the allocation: uncontrolled, driven to zero, or lateral "
                    "position control towards the path", choices=["none", "zero", "lateral"])
    field_magnitude: float = _f(2.9e-3, "T", "field magnitude at the tip in field steering", gt=0.0, max=1.0,
                                why="navigation systems give 1-100 mT at the tip")
    initial_direction: List[float] = _f([], "", "command direction before the first command ([] = entry axis)",
                                        max_items=3, **DIRECTION)
    # Insertion drive.
    max_insertion_speed: float = _f(0.05, "m/s", "speed limit of the insertion drive", gt=0.0, max=1.0,
                                    why="catheters advance at mm/s to cm/s")
    min_insertion: float = _f(0.0, "m", "retraction limit of the insertion coordinate", min=0.0, max=10.0,
                              why="within the rod's length range")
    max_insertion: float = _f(0.0, "m", "advance limit of the insertion coordinate (0: none)", min=0.0, max=10.0,
                              why="within the rod's length range")
    insertion_speed: float = _f(0.02, "m/s", "advance speed of the keyboard, the operator and autonomous mode",
                                gt=0.0, min=1e-6, max=1.0, why="catheters advance at mm/s to cm/s")
    # Keyboard (Meshcat).
    key_angle_step_deg: float = _f(5.0, "deg", "field angle change per key press (Meshcat sliders)", gt=0.0,
                                   max=90.0, why="at most a quarter turn per key press")
    # Autonomous path.
    path: str = _f("anatomy", "", "path source for autonomous mode (and the operator's target order)",
                   choices=["anatomy", "waypoints"])
    waypoints: list[list[float]] = _f([], "m", "path points in world (path 'waypoints'); the first is where the "
                                      "tip is at zero arc length", max_items=100_000, **POSITION)
    path_degree: int = _f(3, "", "B-spline degree of the waypoint path", min=1, max=5,
                          why="the B-spline degrees implemented")
    path_target: str = _f("", "", "anatomy target the autonomous path leads to (its centerline from the entry)",
                          max_len=256)
    # Orientation PID (eq. 31) and lateral position PID (eq. 26 on the lateral error).
    kp: float = _f(2e-4, "N*m/rad", "orientation PID proportional gain", min=0.0, max=10.0,
                   why="catheter tips take ~1e-4-1e-2 N m/rad")
    ki: float = _f(4e-4, "N*m/(rad*s)", "orientation PID integral gain", min=0.0, max=10.0, why="as kp")
    kd: float = _f(0.0, "N*m*s/rad", "orientation PID derivative gain", min=0.0, max=10.0, why="as kp")
    max_torque: float = _f(1e-3, "N*m", "clamp of the desired torque norm", gt=0.0, max=10.0,
                           why="tip magnets feel ~1e-4-1e-2 N m")
    arm_torque: str = _f("field", "", "how an arm-held magnet realises the desired torque: as the field of "
                         "field_magnitude with that torque on the stable side of the tip magnet, or as a pure torque "
                         "target (eq. 33, which an anti-parallel field also meets)", choices=["field", "torque"])
    coil_torque: str = _f("torque", "", "how coils realise the desired torque: as a pure torque target (eq. 34; the "
                          "field component along the tip magnet is left free, so force rows may drive it anti-parallel, "
                          "an unstable equilibrium) or as the field of field_magnitude with that torque on the stable "
                          "side of the tip magnet", choices=["torque", "field"])
    parallel_field: float = _f(0.0, "T", "coil_torque 'field': > 0 sets the field to this component along the tip "
                               "magnet plus the least perpendicular field giving the desired torque, (tau x m)/|m|^2, "
                               "instead of a field of field_magnitude", min=0.0, max=1.0,
                               why="navigation systems give 1-100 mT at the tip")
    lookahead: float = _f(0.0, "m", "autonomous mode: the heading PID aims at the path, d + e_lat / lookahead "
                          "(e_lat the tip's lateral error), instead of along the path tangent d (0: off)", min=0.0,
                          max=10.0, why="within the rod's length range")
    feedforward: str = _f("none", "", "autonomous mode: torque added to the PID's: 'curvature' E I kappa (the end "
                          "moment bending the tip to the path curvature at its closest path point), 'uniform_bending' "
                          "E I K / q (the end moment that bends the free length q beyond the introducer uniformly by the "
                          "path's turning K over the last q of arc length before the tip), 'statics' the tip force and "
                          "torque that hold the free length q beyond the introducer on the path with the tip on the path "
                          "along its tangent (a clamped Kirchhoff rod, models.rod_statics; needs introducer_length; the "
                          "force only with force 'lateral')",
                          choices=["none", "curvature", "uniform_bending", "statics"])
    lateral_kp: float = _f(0.05, "N/m", "lateral position PID proportional gain", min=0.0, max=1e4,
                           why="catheter tips take ~0.01-10 N/m")
    lateral_ki: float = _f(0.0, "N/(m*s)", "lateral position PID integral gain", min=0.0, max=1e4, why="as lateral_kp")
    lateral_kd: float = _f(0.0, "N*s/m", "lateral position PID derivative gain", min=0.0, max=1e4, why="as lateral_kp")
    statics_force_scale: float = _f(0.0, "N", "feedforward 'statics': 0 asks for the exact wrench (tip on the path "
                                    "along its tangent); > 0, for actuators that cannot supply it, trades the tip's "
                                    "heading error (over 0.2 rad) against the tip force (over this force), the tip kept "
                                    "on the path", min=0.0, max=100.0, why="tip forces are mN")
    axial_kp: float = _f(0.0, "N/m", "force 'lateral': gain of a pull along the path tangent on the tip's lag behind "
                         "its commanded path point (arc length q - q_ref): keeps a pushed rod from bowing out while its "
                         "tip stalls (0: off)", min=0.0, max=1e4, why="as lateral_kp")
    max_force: float = _f(2e-3, "N", "clamp of the desired lateral force norm", gt=0.0, max=100.0,
                          why="tip forces are mN")
    # Allocation weights and the arm allocation.
    axial_weight: float = _f(1.0, "", "coils: relative allocation weight (0, 1] of the field and force components "
                             "along the tip magnet (the stabilising parallel field, the push along the catheter); "
                             "below 1 they give way first when the current limits cannot meet the whole request",
                             gt=0.0, max=1.0, why="a relative weight")
    force_scale: float = _f(1e-4, "N", "force that weighs as much as field_magnitude (or the torque scale) in the "
                            "allocation", gt=0.0, min=1e-12, max=100.0, why="tip forces are mN")
    damping: float = _f(0.05, "", "maximum damping of the damped least-squares arm allocation", min=0.0, max=100.0,
                        why="a regularisation weight, typically 0.01-1")
    max_joint_speed: float = _f(1.0, "rad/s", "joint increment limit of the arm allocation", gt=0.0, max=100.0,
                                why="the UR5's joints turn at most ~3 rad/s")
    manipulability_threshold: float = _f(1e-3, "m^3", "arm manipulability below which a singularity event "
                                         "is raised", min=0.0, max=1.0, why="the UR5's manipulability is below 0.1 m^3")
    posture_gain: float = _f(0.05, "", "per-step pull of the arm towards its initial joints in the task "
                             "null space", min=0.0, max=1.0, why="a fraction per step")
    allocation_iterations: int = _f(1, "", "arm allocation steps per control tick", min=1, max=50,
                                    why="each iteration is a solve per control tick")
    # Geometry and metrics.
    anatomy: str = _f("", "", "bundled anatomy whose targets, entry and centerlines are used for geometry and "
                      "metrics (no contact; '' = environment.anatomy if it is a bundled anatomy)", max_len=256)
    anatomy_position: List[float] = _f([0.0, 0.0, 0.0], "m", "pose of rod_control.anatomy in world: position "
                                       "(environment.pose applies to environment.anatomy)", length=3, **POSITION)
    anatomy_rpy_deg: List[float] = _f([0.0, 0.0, 0.0], "deg", "pose of rod_control.anatomy: roll, pitch, yaw",
                                      length=3, **ANGLE_DEG)
    targets: List[str] = _f([], "", "anatomy targets, in the operator's order ([] = all, sorted)", max_items=100,
                            max_len=256)
    target_radius: float = _f(0.004, "m", "a target is reached when the tip comes within this distance",
                              gt=0.0, min=1e-6, max=1.0, why="from 1 um to 1 m")
    reference_direction: List[float] = _f([], "", "reference of the bending angle ([] = the entry axis)",
                                          max_items=3, **DIRECTION)
    introducer_length: float = _f(0.0, "m", "rigid straight guide tube ending where the tip is at zero "
                                  "insertion, so the rod bends only beyond it (0: none)", min=0.0, max=10.0,
                                  why="within the rod's length range")
    introducer_clearance: float = _f(2.5e-4, "m", "radial gap between the rod and the guide", gt=0.0, min=1e-7,
                                     max=0.1, why="from 0.1 um to 10 cm")
    # Scripted operator (input 'operator').
    operator_retract_speed: float = _f(0.04, "m/s", "operator's retraction speed between targets", gt=0.0,
                                       min=1e-6, max=1.0, why="catheters move at mm/s to cm/s")
    operator_home_insertion: float = _f(-1.0, "m", "insertion the operator retracts to between targets "
                                        "(< 0: the initial insertion)", min=-10.0, max=10.0,
                                        why="within the rod's length range")
    operator_target_timeout: float = _f(20.0, "s", "operator gives a target up after this long", gt=0.0,
                                        min=1e-3, max=1e4, why="within the duration range")
    operator_dwell: float = _f(0.5, "s", "operator's pause at a reached target and after retracting", min=0.0,
                               max=1e4, why="within the duration range")

    # Navigator (input 'navigator': plans on the centerline graph, retries; models/navigation.py);
    # it also uses operator_retract_speed, operator_home_insertion, operator_target_timeout (a try
    # without progress along the plan for this long fails)
    # and operator_dwell.
    navigator_max_tries: int = _f(4, "", "navigator's tries per target (each after a retraction behind the carina)",
                                  min=1, max=20, why="a bounded number of retries")
    navigator_stall_length: float = _f(0.01, "m", "navigator: insertion over which the tip must progress along the "
                                       "plan by a quarter of it, else it has stalled", gt=0.0, min=1e-4, max=1.0,
                                       why="from 0.1 mm to 1 m")

    def validate(self):
        """Cross-field checks at load time (the command file is parsed here too)."""
        out = []
        for name in ("initial_direction", "reference_direction"):
            v = getattr(self, name)
            if v and (len(v) != 3 or not math.sqrt(sum(x * x for x in v)) > 1e-12):
                out.append(f"{name}: expected a non-zero 3-vector or [], got {v}")
        for j, w in enumerate(self.waypoints):
            if len(w) != 3:
                out.append(f"waypoints[{j}]: expected 3 values (x, y, z in m), got {len(w)}")
        if 0.0 < self.max_insertion <= self.min_insertion:
            out.append(f"max_insertion: must be > min_insertion ({self.min_insertion} m), got {self.max_insertion}")
        if self.kind == "none":
            return out
        if self.kind == "teleoperation" and self.input == "replay":
            if not self.replay_file:
                out.append("replay_file: input 'replay' needs a command CSV file")
            else:
                from .models.rod_commands import CommandFileError, read_command_file, resolve_command_file

                try:
                    table = read_command_file(resolve_command_file(self.replay_file))
                except (CommandFileError, FileNotFoundError) as exc:
                    out.append(f"replay_file: {exc}")
                except (OSError, UnicodeDecodeError) as exc:  # a folder, a name too long, a binary file
                    shown = self.replay_file if len(self.replay_file) <= 80 else f"{self.replay_file[:80]}..."
                    out.append(f"replay_file: cannot read '{shown}': {getattr(exc, 'strerror', None) or exc}")
                else:
                    if table.direction_kind != self.steering:
                        out.append(f"replay_file: its direction columns are {table.direction_kind} directions but "
                                   f"steering is '{self.steering}'")
        if self.kind == "teleoperation" and self.input in ("operator", "navigator") and self.steering != "field":
            out.append(f"steering: the {self.input} commands field directions; use steering 'field'")
        if self.kind == "autonomous":
            if self.steering != "heading":
                out.append("steering: autonomous mode steers the tip heading; use steering 'heading'")
            if self.path == "waypoints" and len(self.waypoints) < 2:
                out.append(f"waypoints: path 'waypoints' needs at least 2 points, got {len(self.waypoints)}")
            if self.path == "anatomy" and not self.path_target:
                out.append("path_target: path 'anatomy' needs the name of an anatomy target")
        if self.force == "lateral" and self.kind != "autonomous":
            out.append("force: lateral position control needs a path (kind 'autonomous')")
        return out

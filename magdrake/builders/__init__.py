"""Diagram builders: a station and the closed loop on top of it, one ``add_*`` function each.

``make_station`` / ``build_station`` (:mod:`.station`) give the hardware as a Diagram with
exported ports; ``add_trajectories``, ``add_estimator``, ``add_capsule_controller``,
``add_rod_control``, ``add_open_loop_commands``, ``add_arm_holds``, ``add_contact_monitor`` and
``add_logging`` add the loop; ``build_simulation`` composes them for a scenario.
"""
from .capsule_control import CapsuleLoop, add_capsule_controller, control_pose_port
from .errors import BuildError, EventLog
from .estimation import add_estimator
from .logging import add_contact_monitor, add_logging
from .simulation import (Simulation, add_arm_holds, add_open_loop_commands, add_rod_control, build_simulation,
                         check_build, count_leaf_systems, set_initial_conditions)
from .station import SENSOR_OUTPUTS, Station, build_station, make_station
from .trajectories import add_trajectories, trajectory_model

__all__ = ["BuildError", "EventLog", "Station", "SENSOR_OUTPUTS", "make_station", "build_station",
           "add_trajectories", "trajectory_model", "add_estimator", "add_capsule_controller", "control_pose_port",
           "CapsuleLoop", "add_rod_control", "add_open_loop_commands", "add_arm_holds", "add_contact_monitor",
           "add_logging", "Simulation", "build_simulation", "set_initial_conditions", "check_build",
           "count_leaf_systems"]

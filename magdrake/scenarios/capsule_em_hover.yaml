# A 5 g capsule levitated against gravity at the centre of eight ferrous-cored coils (400 turns,
# 40 mm radius, core gain 20, 20 A limit) by position PID + open-loop heading, the currents solved
# each step as a bounded least-squares problem (rank, condition number, residual and saturated coils
# logged). Vertical levitation is open-loop unstable; the 50 Hz feedback holds it.
name: capsule_em_hover
description: capsule levitated at a point by eight cored electromagnets (bounded current allocation, eqs. 9, 27)
simulation: {duration: 1.0, time_step: 0.001, gravity: [0, 0, -9.81]}
robots:
- !CapsuleRobot {name: capsule, mass: 0.005, magnet_moment: 0.1, initial_pose: {position: [0, 0, 0]}, drag_linear: 0.05, angular_drag: 1.0e-6}
actuators:
- !ElectromagnetArray
  name: coils
  coils:
  - {center: [0.12, 0, 0], axis: [-1, 0, 0], radius: 0.04, turns: 400, core: ferrous, core_gain: 20, current_limit: 20}
  - {center: [-0.12, 0, 0], axis: [1, 0, 0], radius: 0.04, turns: 400, core: ferrous, core_gain: 20, current_limit: 20}
  - {center: [0, 0.12, 0], axis: [0, -1, 0], radius: 0.04, turns: 400, core: ferrous, core_gain: 20, current_limit: 20}
  - {center: [0, -0.12, 0], axis: [0, 1, 0], radius: 0.04, turns: 400, core: ferrous, core_gain: 20, current_limit: 20}
  - {center: [0, 0, 0.12], axis: [0, 0, -1], radius: 0.04, turns: 400, core: ferrous, core_gain: 20, current_limit: 20}
  - {center: [0, 0, -0.12], axis: [0, 0, 1], radius: 0.04, turns: 400, core: ferrous, core_gain: 20, current_limit: 20}
  - {center: [0.085, 0.085, 0.085], axis: [-1, -1, -1], radius: 0.04, turns: 400, core: ferrous, core_gain: 20, current_limit: 20}
  - {center: [-0.085, -0.085, 0.085], axis: [1, 1, -1], radius: 0.04, turns: 400, core: ferrous, core_gain: 20, current_limit: 20}
trajectories: [{kind: hold, headings: [[1, 0, 0]]}]
controller: {kind: capsule_pid, kp: [1, 1, 1], ki: [0.5, 0.5, 0.5], kd: [0.1, 0.1, 0.1], max_force: 0.2, field_magnitude: 0.005}

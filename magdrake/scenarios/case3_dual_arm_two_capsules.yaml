# Paper use case III (capsule endoscopy), dual-magnet actuator: two UR5 arms, each holding a
# 20 A m^2 magnet, levitate and steer a 8.60 g capsule (0.13 A m^2) along a square at a fixed
# heading; position PID (eq. 26) + open-loop heading (eq. 25), allocated jointly (eqs. 27-30).
# Two capsules 30 cm apart, each on its own 40 mm square; the two arms are allocated jointly
# (12 joints for 2 x 5 targets), each magnet ending up above its own capsule.
# The capsules float in gastric fluid (buoyancy 0.0148 N as in the reference scene, viscous drag).
name: case3_dual_arm_two_capsules
description: two capsules on their own squares, each steered by one of two arm-held magnets (paper case III)
simulation:
  duration: 42.0
  time_step: 0.002
  control_rate: 50.0
  log_rate: 50.0
  workspace_radius: 0.3
environment:
  # Until the stomach anatomy lands: the anterior stomach wall as a plane 6 mm above the capsule
  # centre (a ceiling: roll 180 deg), against which the magnets above hold the capsule.
  anatomy: floor
  pose: {position: [0, 0, 0.006], rpy_deg: [180, 0, 0]}
  friction: 0.1
  contact_stiffness: 2000.0
  hunt_crossley_dissipation: 5.0
robots:
- !CapsuleRobot
  name: capsule_a
  mass: 0.0086
  inertia_diag: [0.6e-6, 0.6e-6, 0.6e-6]
  diameter: 0.012
  length: 0.025
  magnet_moment: 0.13
  magnet_axis: [1, 0, 0]
  initial_pose: {position: [-0.17, -0.02, 0.0], rpy_deg: [0, 0, 0]}
  buoyancy: 0.0148
  drag_linear: 0.02
  angular_drag: 2.0e-6
- !CapsuleRobot
  name: capsule_b
  mass: 0.0086
  inertia_diag: [0.6e-6, 0.6e-6, 0.6e-6]
  diameter: 0.012
  length: 0.025
  magnet_moment: 0.13
  magnet_axis: [1, 0, 0]
  initial_pose: {position: [0.13, -0.02, 0.0], rpy_deg: [0, 0, 0]}
  buoyancy: 0.0148
  drag_linear: 0.02
  angular_drag: 2.0e-6
actuators:
- !RobotArmMagnet
  name: arm_left
  base_pose: {position: [-0.75, -0.109, -0.03], rpy_deg: [0, 0, 180]}
  initial_joints_deg: [-2.0, -63.0, 105.6, -132.6, -90.0, 88.0]  # magnet 6 cm above capsule_a
  magnet_moment: 20.0
  magnet_offset: 0.03
  tool_axis: [0, 0, 1]
  moment_axis: [1, 0, 0]
  magnet_diameter: 0.03
  magnet_length: 0.03
- !RobotArmMagnet
  name: arm_right
  base_pose: {position: [0.75, 0.109, -0.03], rpy_deg: [0, 0, 0]}
  initial_joints_deg: [1.8, -58.1, 97.2, -129.1, -90.0, -88.2]  # magnet 6 cm above capsule_b
  magnet_moment: 20.0
  magnet_offset: 0.03
  tool_axis: [0, 0, 1]
  moment_axis: [1, 0, 0]
  magnet_diameter: 0.03
  magnet_length: 0.03
trajectories:
- robot: capsule_a
  kind: square
  center: [-0.15, 0, 0]
  side: 0.04
  speed: 0.004
  start_time: 1.0
  headings: [[1, 0, 0]]
  heading_mode: interpolate
- robot: capsule_b
  kind: square
  center: [0.15, 0, 0]
  side: 0.04
  speed: 0.004
  start_time: 1.0
  headings: [[1, 0, 0]]
  heading_mode: interpolate
controller:
  kind: capsule_pid
  # Lateral PID only: the wall carries the vertical load; the preload keeps the capsule on it
  # against the dipole's negative vertical stiffness (Earnshaw). Friction is mu x preload, so a
  # smaller preload tracks better, but below ~0.02 N the capsules dropped off the wall in our
  # runs (and kp = 6 N/m lost them too): the margin is finite.
  kp: [5.0, 5.0, 0.0]
  ki: [6.0, 6.0, 0.0]
  kd: [0.5, 0.5, 0.0]
  force_offset: [0, 0, 0.025]
  max_force: 0.2
  orientation: open_loop
  damping: 0.05
  max_joint_speed: 1.0
  manipulability_threshold: 0.02
  min_magnet_distance: 0.15
  posture_gain: 0.05

# Paper use case III (capsule endoscopy), dual-magnet actuator: two UR5 arms, each holding a
# 20 A m^2 magnet, levitate and steer a 8.60 g capsule (0.13 A m^2) along a square at a fixed
# heading; position PID (eq. 26) + open-loop heading (eq. 25), allocated jointly (eqs. 27-30).
# arm_left stands where the single-arm case does (its elbow straightens on the far side of the
# square); arm_right stands on the other side, within easy reach of the whole square. The joint
# allocation keeps the magnets >= 15 cm apart (min_magnet_distance: the UR5 wrists would collide
# otherwise) and pulls the arms towards their initial postures in the task null space; it ends up
# carrying the capsule with arm_right while arm_left stays parked. Lifting the 8.6 g capsule needs
# a magnet within ~7 cm, so two 20 A m^2 magnets cannot share the load while 15 cm apart.
# The capsule floats in gastric fluid (buoyancy 0.0148 N as in the reference scene, viscous drag).
name: case3_dual_arm
description: capsule held on the stomach wall and steered along a square by two arm-held magnets (paper case III)
simulation:
  duration: 52.0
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
  name: capsule
  mass: 0.0086
  inertia_diag: [0.6e-6, 0.6e-6, 0.6e-6]
  diameter: 0.012
  length: 0.025
  magnet_moment: 0.13
  magnet_axis: [1, 0, 0]
  initial_pose: {position: [-0.05, -0.05, 0.0], rpy_deg: [0, 0, 0]}
  buoyancy: 0.0148
  drag_linear: 0.02
  angular_drag: 2.0e-6
actuators:
- !RobotArmMagnet
  name: arm_left
  base_pose: {position: [-0.87, -0.109, -0.03], rpy_deg: [0, 0, 180]}
  initial_joints_deg: [-4.7, -62.5, 97.3, -124.8, -90.0, 85.3]  # magnet parked 20 cm to -x of the start
  magnet_moment: 20.0
  magnet_offset: 0.03
  tool_axis: [0, 0, 1]
  moment_axis: [1, 0, 0]
  magnet_diameter: 0.03
  magnet_length: 0.03
- !RobotArmMagnet
  name: arm_right
  base_pose: {position: [0.55, 0.109, -0.03], rpy_deg: [0, 0, 0]}
  initial_joints_deg: [4.7, -59.4, 99.5, -130.1, -90.0, -85.3]  # magnet 6 cm above the start
  magnet_moment: 20.0
  magnet_offset: 0.03
  tool_axis: [0, 0, 1]
  moment_axis: [1, 0, 0]
  magnet_diameter: 0.03
  magnet_length: 0.03
trajectories:
- robot: capsule
  kind: square
  center: [0, 0, 0]
  side: 0.1
  speed: 0.008
  start_time: 1.0
  headings: [[1, 0, 0]]
  heading_mode: interpolate
controller:
  kind: capsule_pid
  # Lateral PID only: the wall carries the vertical load; the preload keeps the capsule on it
  # against the dipole's negative vertical stiffness (Earnshaw).
  kp: [2.0, 2.0, 0.0]
  ki: [1.0, 1.0, 0.0]
  kd: [0.3, 0.3, 0.0]
  force_offset: [0, 0, 0.04]
  max_force: 0.2
  orientation: open_loop
  damping: 0.05
  max_joint_speed: 1.0
  manipulability_threshold: 0.02
  min_magnet_distance: 0.15
  posture_gain: 0.05

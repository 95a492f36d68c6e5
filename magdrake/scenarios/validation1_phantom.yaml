# Paper validation I: a magnetic catheter (300 mm, OD 1.5 mm, ID 1.0 mm, E 120 MPa, tip magnet
# 0.025 A m^2; Table I) in a planar vascular phantom, steered by a UR5-held 17.5 A m^2 magnet:
# open-loop field of 29 G at the tip in the commanded direction with the magnetic force driven
# towards zero (paper eq. 32), 20 Hz, friction 0.1, teleoperated: advancement and the field
# direction are replayed from validation1_phantom_commands.csv, recorded from the scripted
# operator (rod_control.input: operator) aiming at the phantom's three outlets in turn.
#
# NO CHANNEL WALLS YET: the bundled vascular_phantom (4 x 4 mm channels, inlet at the origin,
# +x into the plate, z towards the lid) is used for geometry and metrics only.  The catheter lies
# on the phantom floor (a plane, friction 0.1) and enters through a 280 mm rigid introducer
# (the delivery guide) that ends at the inlet, so it bends only beyond the inlet.  A 29 G field
# and a zero force cannot both hold unless the field is normal to the tip (a dipole's force
# vanishes only there), so the allocation trades them off: force_scale 0.02 N keeps the field
# near 29 G and lowers the force where it can (both are logged).
name: validation1_phantom
description: "catheter in the planar phantom, UR5-held 17.5 A m^2 magnet, 29 G open-loop field, zero force (paper validation I)"
simulation:
  duration: 40.0
  time_step: 0.002
  control_rate: 20.0
  log_rate: 40.0
environment:
  anatomy: floor
  pose: {position: [0.1, 0.0, -0.001], rpy_deg: [0, 0, 0]}  # floor (x -0.1..0.3) level with the introducer floor
  friction: 0.1
  contact_stiffness: 2000.0
  hunt_crossley_dissipation: 5.0
robots:
- !ContinuumRobot
  name: catheter
  length: 0.3
  outer_diameter: 1.5e-3
  inner_diameter: 1.0e-3
  youngs_modulus: 120.0e6
  density: 1100.0
  n_segments: 20
  tip_magnet_moment: 0.025
  entry_pose: {position: [-0.3, 0.0, 0.0], rpy_deg: [0, 0, 0]}  # tip at the inlet at zero insertion
  initial_insertion: 0.005
actuators:
- !RobotArmMagnet
  name: arm
  base_pose: {position: [0.05, 0.45, -0.05], rpy_deg: [0, 0, -90]}
  initial_joints_deg: [174.4, -49.1, 91.7, 83.9, 93.3, 175.5]  # magnet 85 mm above the inlet, moment -x
  magnet_moment: 17.5
rod_control:
  kind: teleoperation
  input: replay
  replay_file: validation1_phantom_commands.csv
  steering: field
  force: zero
  field_magnitude: 2.9e-3
  force_scale: 0.02
  anatomy: vascular_phantom
  targets: [outlet_upper, outlet_lower_straight, outlet_lower_down]
  target_radius: 0.002
  introducer_length: 0.28
  insertion_speed: 0.01
  max_insertion: 0.11
  operator_home_insertion: 0.005

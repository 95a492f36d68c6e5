# Paper validation I: a magnetic catheter (300 mm, OD 1.5 mm, ID 1.0 mm, E 120 MPa, tip magnet
# 0.025 A m^2; Table I) in a planar vascular phantom, steered by a UR5-held 17.5 A m^2 magnet:
# open-loop field of 29 G at the tip in the commanded direction with the magnetic force driven
# towards zero (paper eq. 32), 20 Hz, friction 0.1, teleoperated: advancement and the field
# direction are replayed from validation1_phantom_commands.csv, recorded from the scripted
# operator (rod_control.input: operator) aiming at the phantom's three outlets in turn.
#
# IN THE PHANTOM, WITH CHANNEL WALLS: the bundled vascular_phantom (4 x 4 mm channels milled in a
# plate, lid closed, inlet at the origin, +x into the plate, z towards the lid) is a rigid plate
# (model rigid); its walls are convex point-contact tiles built from the exact channel centerline
# (contact_method wall_boxes, stiffness from the plate's E, PMMA 3 GPa), friction 0.1.  The rigid
# hydroelastic wall mesh was tried and rejected: the catheter tunnelled through it (docs/contact.md).
# The catheter enters through a 280 mm rigid introducer (the delivery guide) that ends at the
# inlet, and the sheath lock keeps it straight behind the inlet, so it bends only in the channels.
# 40 elements (7.5 mm): a 15 mm rigid element cannot pass the channels' 8 mm bends (it jammed).
# The operator retracts at 20 mm/s to 20 mm (before the first bend) between outlets.
# A 29 G field and a zero force cannot both hold unless the field is normal to the tip (a dipole's
# force vanishes only there), so the allocation trades them off: force_scale 0.02 N keeps the field
# near 29 G and lowers the force where it can (both are logged).
name: validation1_phantom
description: "catheter in the planar phantom, UR5-held 17.5 A m^2 magnet, 29 G open-loop field, zero force (paper validation I)"
simulation:
  duration: 40.0
  control_rate: 20.0
  log_rate: 40.0
plant_config: {time_step: 0.002}
environment:
  anatomy: vascular_phantom   # the milled plate, at the origin
  model: rigid
  contact_method: wall_boxes  # convex tiles along the exact centerline (the rigid mesh let the rod tunnel)
  youngs_modulus: 3.0e9       # plate (PMMA): the tiles' point stiffness
  poisson_ratio: 0.37
  friction: 0.1
  hunt_crossley_dissipation: 5.0
  entry: inlet                # sheath lock at the inlet
robots:
- !ContinuumRobot
  name: catheter
  length: 0.3
  outer_diameter: 1.5e-3
  inner_diameter: 1.0e-3
  youngs_modulus: 120.0e6
  density: 1100.0
  n_segments: 40  # 7.5 mm elements: they pass the 8 mm channel bends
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
  anatomy: ''  # targets and entry from environment.anatomy
  targets: [outlet_upper, outlet_lower_straight, outlet_lower_down]
  target_radius: 0.002
  introducer_length: 0.28
  insertion_speed: 0.01
  max_insertion: 0.11
  operator_home_insertion: 0.02  # retract to 20 mm, before the first bend
  operator_retract_speed: 0.02  # slower than the default 40 mm/s, at which the rod snapped across the bends

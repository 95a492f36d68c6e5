# case1_bronchoscopy_basic with the REFERENCE SIMULATOR'S EFFECTIVE PARAMETERS (paper-equivalent variant), driven by
# the navigator instead of the recorded replay.  Differences from case1_bronchoscopy_basic.yaml, each with its source
# (docs/paper_comparison.md, "Variants"):
# - youngs_modulus 6.25 MPa instead of the tube's 100 MPa: the reference simulator's catheter bending
#   stiffness is 1/16 of the specified tube's (its beam radius is halved twice;
#   reference_implementation_notes.md, "Pitfalls"), so E/16 gives its E I with our true section.
# - rod_control.input navigator (plans along the bronchial tree's centerline graph, steers into the
#   child before each carina, retracts and retries up to four times; a competent operator, as the
#   paper's haptic-device user) instead of the scripted operator's replay file.
# - duration 120 s: four targets with retries.
# Field magnitudes (12 / 24 G) and moments (350 / 700 A m^2, tip 0.03 / 0.05 A m^2) are the paper's
# (section VI.A), as in the true-stiffness file.
name: case1_bronchoscopy_basic_reference_stiffness
description: "bronchoscope, 12 G arm-held magnet, tip 0.03 A m^2: the reference simulator's E I (E/16), navigator (paper case I, reference stiffness)"
simulation:
  duration: 120.0  # four targets, up to four tries each (the navigator is done before)
  control_rate: 33.0
  log_rate: 33.0
plant_config: {time_step: 0.002}
environment:
  anatomy: bronchial_tree  # bundled airway tree, trachea entry at the origin, +z cranial
  model: rigid             # rigid wall surface, the scope compliant (its Young's modulus): "Bronchi (rigid)"
  friction: 0.015
  contact_distance: 0.002
  entry: trachea           # sheath lock: the scope is held straight above the trachea entry
robots:
- !ContinuumRobot
  name: bronchoscope
  length: 0.6
  outer_diameter: 2.0e-3
  inner_diameter: 1.5e-3
  youngs_modulus: 6.25e6  # the reference simulator's effective E I: 1/16 of the tube's (see the header)
  density: 1100.0
  n_segments: 30
  tip_magnet_moment: 0.03
  entry_pose: {position: [0, 0, 0.6], rpy_deg: [0, 90, 0]}  # +x of the rod = -z (down the trachea)
  initial_insertion: 0.09  # tip 90 mm down the trachea
actuators:
- !RobotArmMagnet
  name: arm
  base_pose: {position: [0.3, 0.7, -0.4], rpy_deg: [0, 0, 90]}
  initial_joints_deg: [-50.6, -60.3, 86.7, -26.4, -88.9, 90.0]  # magnet 0.31 m in front of the tip
  magnet_moment: 350.0
rod_control:
  kind: teleoperation
  input: navigator  # plans on the centerline graph, retries (models/navigation.py)
  steering: field
  force: none
  field_magnitude: 1.2e-3
  force_scale: 1.0e-3
  anatomy: ''  # targets and entry from environment.anatomy
  target_radius: 0.004
  introducer_length: 0.05
  insertion_speed: 0.023
  max_insertion: 0.2

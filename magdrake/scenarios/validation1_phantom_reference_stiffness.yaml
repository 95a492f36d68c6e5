# Paper validation I with the REFERENCE SIMULATOR'S EFFECTIVE PARAMETERS (paper-equivalent variant),
# driven by the navigator to each of the phantom's three outlets.  Differences from validation1_phantom.yaml,
# each with its source (docs/paper_comparison.md, "Variants"):
# - youngs_modulus 7.5 MPa instead of the tube's 120 MPa (paper Table I): the reference simulator's
#   catheter bending stiffness is 1/16 of the specified tube's (reference_implementation_notes.md,
#   "Pitfalls"), so E/16 gives its E I with our true section.
# - rod_control.input navigator instead of the recorded replay (the paper's user teleoperated one
#   trajectory with a keyboard; our goal is every outlet, with the paper's 29 G and zero force).
# - duration 240 s: three outlets with up to four tries each.
# - max_insertion 0.12 m instead of 0.11 m (the replay's stop): the farthest target (outlet_lower_down) is
#   107 mm of centerline in and the rod runs ~6 mm longer in the bends; 0.11 m stopped the navigator 3.4 mm
#   short. benchmarks/paper_cases.py gives the true-stiffness navigator run the same three settings.
# Field (29 G), force (zero, eq. 32), 17.5 A m^2 actuating magnet, 20 Hz, friction 0.1: the paper's.
name: validation1_phantom_reference_stiffness
description: "catheter in the planar phantom, 29 G open-loop field, zero force: the reference simulator's E I (E/16), navigator to each outlet (paper validation I, reference stiffness)"
simulation:
  duration: 240.0  # three outlets, up to four tries each (stopped once the navigator is done)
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
  youngs_modulus: 7.5e6  # the reference simulator's effective E I: 1/16 of the tube's (see the header)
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
  input: navigator  # plans on the phantom's centerline graph, retries (models/navigation.py)
  steering: field
  force: zero
  field_magnitude: 2.9e-3
  force_scale: 0.02
  anatomy: ''  # targets and entry from environment.anatomy
  targets: [outlet_upper, outlet_lower_straight, outlet_lower_down]
  target_radius: 0.002
  introducer_length: 0.28
  insertion_speed: 0.01
  max_insertion: 0.12  # the farthest target (outlet_lower_down) is 107 mm of centerline in; the rod runs ~6 mm longer in the bends
  operator_home_insertion: 0.02  # retract to 20 mm, before the first bend
  operator_retract_speed: 0.02  # slower than the default 40 mm/s, at which the rod snapped across the bends

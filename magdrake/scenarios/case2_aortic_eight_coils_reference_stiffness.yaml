# Paper use case II, eight coils, with the REFERENCE SIMULATOR'S EFFECTIVE PARAMETERS (paper-equivalent
# variant).  Differences from case2_aortic_eight_coils.yaml, each with its source (docs/paper_comparison.md, "Variants"):
# - youngs_modulus 10 MPa instead of the tube's 160 MPa (reference scene: E 160 MPa): the reference
#   simulator's catheter bending stiffness is 1/16 of the specified tube's
#   (reference_implementation_notes.md, "Pitfalls"), so E/16 gives its E I with our true section.
# - coils: the reference scene's coils as it models them, air-core point dipoles of radius 0.05 m and
#   100 turns at the same centres and axes (reference_implementation_notes.md, "Scene parameters"),
#   allocated without a practical current limit (1e5 A, our largest accepted value; the reference's
#   pseudo-inverse asks for up to ~50 kA: "Pitfalls"), instead of the cored 35 A coils that fit.
# Everything else (path, speed 35 mm/s, 200 Hz, controller, EKF with 25 sensors at 13 nT) as in
# case2_aortic_eight_coils.yaml.
name: case2_aortic_eight_coils_reference_stiffness
description: "catheter through the aortic arch, eight air-core dipole coils without current limits, the reference simulator's E I (E/16): orientation + lateral PID, EKF (paper case II, improved, reference stiffness)"
simulation:
  duration: 4.5
  control_rate: 200.0
  log_rate: 100.0
  gravity: [0, 0, -0.357]
plant_config: {time_step: 0.005}
environment:
  anatomy: aortic_arch
  model: soft
  pose: {position: [0.035, 0.225, 0.97], rpy_deg: [-90, 0, 0]}
  youngs_modulus: 0.5e6
  poisson_ratio: 0.2
  friction: 0.01
  contact_distance: 0.001
  contact_stiffness: 1.0e6  # N/m: point contact of the rod in the introducer (stiff guide; the tissue is hydroelastic)
  sheath: true
robots:
- !ContinuumRobot
  name: catheter
  length: 1.0
  outer_diameter: 1.6e-3
  inner_diameter: 0.9e-3
  youngs_modulus: 10.0e6  # the reference simulator's effective E I: 1/16 of the tube's (see the header)
  density: 1100.0
  n_segments: 100
  tip_magnet_moment: 0.04
  damping_ratio: 0.05  # of the full 1 m tube's first mode (w1 = 0.62 rad/s): Kelvin-Voigt time 0.16 s
  entry_pose: {position: [0.035, -0.675, 0.97], rpy_deg: [0, 0, 90]}  # rod +x = world +y; tip at the arch start
actuators:
- !ElectromagnetArray
  name: coils
  coils:
  - {name: c1, center: [-0.1700, 0.3000, 1.1500], axis: [1.0000, 0.0000, 0.0000], radius: 0.05, turns: 100, model: dipole, core: air, current_limit: 1.0e5}
  - {name: c2, center: [0.1700, 0.3000, 1.1500], axis: [-1.0000, 0.0000, 0.0000], radius: 0.05, turns: 100, model: dipole, core: air, current_limit: 1.0e5}
  - {name: c3, center: [0.0000, 0.1300, 1.1500], axis: [0.0000, 1.0000, 0.0000], radius: 0.05, turns: 100, model: dipole, core: air, current_limit: 1.0e5}
  - {name: c4, center: [0.0000, 0.4700, 1.1500], axis: [0.0000, -1.0000, 0.0000], radius: 0.05, turns: 100, model: dipole, core: air, current_limit: 1.0e5}
  - {name: c5, center: [0.1012, 0.4012, 1.2034], axis: [-0.6247, -0.6247, -0.4685], radius: 0.05, turns: 100, model: dipole, core: air, current_limit: 1.0e5}
  - {name: c6, center: [-0.1012, 0.4012, 1.2034], axis: [0.6247, -0.6247, -0.4685], radius: 0.05, turns: 100, model: dipole, core: air, current_limit: 1.0e5}
  - {name: c7, center: [-0.1012, 0.1988, 1.2034], axis: [0.6247, 0.6247, -0.4685], radius: 0.05, turns: 100, model: dipole, core: air, current_limit: 1.0e5}
  - {name: c8, center: [0.1012, 0.1988, 1.2034], axis: [-0.6247, 0.6247, -0.4685], radius: 0.05, turns: 100, model: dipole, core: air, current_limit: 1.0e5}
sensors:
- name: table_sensors
  layout: grid
  nx: 5
  ny: 5
  spacing: 0.04
  center: [0.0, 0.3, 0.89]
  noise_std: 13.0e-9
  sample_rate: 200.0
estimator:
  kind: ekf
  robot: catheter
  sensors: table_sensors
  subtract_actuators: true
  close_loop: true
  sigma_a: 6.0  # m/s^2: the tip's unmodelled acceleration (snap-through, wall contact)
rod_control:
  kind: autonomous
  steering: heading
  force: lateral
  path: anatomy
  path_target: aortic_root
  insertion_speed: 0.035
  introducer_length: 0.11  # ends at the arch start: the tip at zero insertion (the sheath's clamp)
  feedforward: statics  # the tip wrench holding the free length on the centerline (models/rod_statics.py)
  statics_force_scale: 4.0e-3  # this array's lateral force is short of the exact wrench's: trade heading for force
  lookahead: 0.0
  coil_torque: field
  field_magnitude: 0.035
  parallel_field: 0.005
  kp: 3.0e-3
  ki: 3.0e-3
  kd: 0.0
  max_torque: 2.0e-3  # 50 mT perpendicular to the 0.04 A m^2 tip magnet
  lateral_kp: 2.0
  lateral_ki: 1.0
  lateral_kd: 0.0
  axial_kp: 0.5  # pull along the path on the tip's lag behind its commanded arc length
  max_force: 1.5e-2
  force_scale: 1.0e-2

# Paper use case II (endovascular intervention, section V.B, Fig. 9, Tables IV/V): a magnetic
# catheter (1000 mm, OD 1.6 mm, ID 0.9 mm, E 160 MPa, tip magnet 0.04 A m^2) advanced at 35 mm/s over
# the aortic arch to the aortic root along the extracted centerline (rod_control.path_target),
# 200 Hz control (5 ms plant step), the reference scene's eight-coil array (its improved design): orientation PID + lateral
# position control (force PID towards the centerline) on top of the quasi-static feed-forward (as in
# case2_aortic_six_coils.yaml, which explains the delivery, the feed-forward and the timing).
# With the same coils as the six-coil ring this layout gives ~26-33 mT perpendicular in the first
# half of the arch (1.32 mN m needs 33 mT) and 6-12 mN lateral force in the ascending aorta, where
# the exact statics wrench needs up to 27 mN: the feed-forward is the weighted compromise
# (statics_force_scale), which leaves the tip up to ~20 deg off the tangent there.
# Tracking (paper section IV): 25 magnetometers (5 x 5, 40 mm pitch, 13 nT per axis, 200 Hz) on a
# plane 80 mm below the vessel (the patient table); the coils' fields, known from the commanded
# currents, are subtracted; an EKF estimates the tip magnet's position and direction from a prior at
# its initial pose; the controller reads only the estimate (TipStateOverride: q from the drive).
# Anatomy: the procedural aortic arch, soft (compliant hydroelastic tissue, E 0.5 MPa, nu 0.2 from
# the reference scene), friction 0.01 and contact distance 1 mm (paper). Posed roll -90 deg (its
# cranial axis along world +y, the arch in the horizontal plane z = 0.97 m) and centred on
# (0, 0.3, 0.97), where the reference coil layouts expect the vessel (anatomy origin = descending
# aorta entry at (0.035, 0.225, 0.97)). Gravity is the catheter's net weight in blood,
# 9.81 (1 - 1060/1100) = 0.357 m/s^2 (the catheter is the only body).
# Delivery: the catheter runs in a guiding sheath through the descending aorta up to the start of
# the arch: the 110 mm introducer ends there, and with environment.sheath the rod's joints stay
# locked (straight) until they leave the introducer's exit, a clamp; only the part in the arch
# bends (see case2_aortic_six_coils.yaml).
# 100 segments of 10 mm; damping_ratio refers to the full 1 m tube's first mode (0.62 rad/s):
# 0.05 gives a Kelvin-Voigt time of 0.16 s (the default 0.5 gives 1.6 s and a tube that creeps).
# Coils (cored electromagnets, all alike) at the reference layout's centres/axes
# (reference_implementation_notes.md). Its nearest centres are 133 mm apart and the axes converge,
# so coil bodies of 50 mm outer radius (the reference's coil radius) fit only up to 100 mm long and
# of 60 mm up to 60 mm. The strongest coils of this kind that fit (checked at load): a soft-iron core of 20 mm radius and
# 150 mm length (saturation polarisation 2.0 T, mu_r 1000) inside 850 turns over the same length,
# winding 20-40 mm (mean radius 30 mm): 9.9 A/mm^2 at the 35 A limit (water-cooled). Gain and
# saturation follow from the dimensions (models/coil_core.py): gain 6.0, I_sat 25 A; 350 A m^2 at
# 35 A, of which the saturated core gives at most M_s V = 300 A m^2. At the vessel, 250-275 mm
# away, this is a few mT: far too weak for this tube, whose arch needs 33 mT normal to the tip
# magnet (EI / R = 1.32 mN m for R = 35 mm); see docs/tracking_systems.md.
# Currents beyond the limit are clipped by the bounded allocation and reported (events "saturation").
# Control: the desired torque (orientation PID, eq. 31, + the feed-forward EI kappa of the path) is
# allocated as the least field giving it plus 5 mT along the tip magnet (parallel_field: stable side).
name: case2_aortic_eight_coils
description: "catheter through the aortic arch, eight cored coils: orientation + lateral position PID, EKF tracking closing the loop (paper case II, improved)"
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
  youngs_modulus: 160.0e6
  density: 1100.0
  n_segments: 100
  tip_magnet_moment: 0.04
  damping_ratio: 0.05  # of the full 1 m tube's first mode (w1 = 0.62 rad/s): Kelvin-Voigt time 0.16 s
  entry_pose: {position: [0.035, -0.675, 0.97], rpy_deg: [0, 0, 90]}  # rod +x = world +y; tip at the arch start
actuators:
- !ElectromagnetArray
  name: coils
  coils:
  - {name: c1, center: [-0.1700, 0.3000, 1.1500], axis: [1.0000, 0.0000, 0.0000], radius: 0.03, turns: 850, length: 0.15, core: ferrous, core_radius: 0.02, current_limit: 35.0}
  - {name: c2, center: [0.1700, 0.3000, 1.1500], axis: [-1.0000, 0.0000, 0.0000], radius: 0.03, turns: 850, length: 0.15, core: ferrous, core_radius: 0.02, current_limit: 35.0}
  - {name: c3, center: [0.0000, 0.1300, 1.1500], axis: [0.0000, 1.0000, 0.0000], radius: 0.03, turns: 850, length: 0.15, core: ferrous, core_radius: 0.02, current_limit: 35.0}
  - {name: c4, center: [0.0000, 0.4700, 1.1500], axis: [0.0000, -1.0000, 0.0000], radius: 0.03, turns: 850, length: 0.15, core: ferrous, core_radius: 0.02, current_limit: 35.0}
  - {name: c5, center: [0.1012, 0.4012, 1.2034], axis: [-0.6247, -0.6247, -0.4685], radius: 0.03, turns: 850, length: 0.15, core: ferrous, core_radius: 0.02, current_limit: 35.0}
  - {name: c6, center: [-0.1012, 0.4012, 1.2034], axis: [0.6247, -0.6247, -0.4685], radius: 0.03, turns: 850, length: 0.15, core: ferrous, core_radius: 0.02, current_limit: 35.0}
  - {name: c7, center: [-0.1012, 0.1988, 1.2034], axis: [0.6247, 0.6247, -0.4685], radius: 0.03, turns: 850, length: 0.15, core: ferrous, core_radius: 0.02, current_limit: 35.0}
  - {name: c8, center: [0.1012, 0.1988, 1.2034], axis: [-0.6247, 0.6247, -0.4685], radius: 0.03, turns: 850, length: 0.15, core: ferrous, core_radius: 0.02, current_limit: 35.0}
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

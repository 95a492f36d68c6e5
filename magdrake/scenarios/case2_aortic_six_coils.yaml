# Paper use case II (endovascular intervention, section V.B, Fig. 9, Tables IV/V): a magnetic
# catheter (1000 mm, OD 1.6 mm, ID 0.9 mm, E 160 MPa, tip magnet 0.04 A m^2) advanced at 35 mm/s over
# the aortic arch to the aortic root along the extracted centerline (rod_control.path_target),
# 200 Hz control (5 ms plant step), six stationary coils uniformly on a 300 mm ring, 300 mm above the vessel (z = 1.27 m), tilted
# 45 deg (axes 45 deg below the horizontal, towards the ring axis; the paper's improved design):
# orientation PID + lateral position control (force PID towards the centerline), both on top of a
# quasi-static feed-forward: the tip force and torque that hold the free length on the centerline.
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
# locked (straight) until they leave the introducer's exit, a clamp.  Only the part in the arch
# bends: a clamped tube under a tip moment tau is an arc of curvature tau / EI, which is what the
# arch needs (EI / R = 1.32e-3 N m for R = 35 mm); past the arch, in the straight ascending aorta,
# it needs a lateral tip force of up to 27 mN instead (models/rod_statics.py solves the clamped
# Kirchhoff rod for every insertion: rod_control.feedforward 'statics').
# 100 segments of 10 mm; damping_ratio refers to the full 1 m tube's first mode (0.62 rad/s):
# 0.05 gives a Kelvin-Voigt time of 0.16 s (the default 0.5 gives 1.6 s and a tube that creeps).
# Coils (cored electromagnets, all alike; clinical scale): a soft-iron core of 60 mm radius and
# 400 mm length (36 kg of iron; saturation polarisation 2.0 T, mu_r 1000) inside 2250 turns over the
# same length, winding 60-80 mm (mean radius 70 mm): 9.8 A/mm^2 over the winding section at the
# 35 A limit (water-cooled). The core's gain and saturation follow from those dimensions
# (models/coil_core.py: demagnetising factor of the core's spheroid, M_s V): gain 8.2, I_sat 29 A
# (tanh law); 7.2e3 A m^2 at 35 A, where the core's share can never exceed its M_s V = 7.2e3 A m^2. These are the largest coils of
# that kind the ring holds without the bodies intersecting (checked at load); their front faces
# are 224 mm from the vessel centre, 100 mm above its plane. At the vessel they give 58-63 mT
# normal to the tip with zero force (1.32 mN m needs 33 mT) and 10-13 mN of lateral force in the
# ascending aorta, where the exact statics wrench needs up to 27 mN (benchmarks/coil_authority.py).
# Currents beyond the limit are clipped by the bounded allocation and reported (events "saturation").
# Control: the desired torque (orientation PID, eq. 31, + the statics feed-forward) is
# allocated as the least field giving it plus 5 mT along the tip magnet (parallel_field: stable side);
# the force, PID on the lateral error + the feed-forward + a pull on the tip's lag behind its
# commanded arc length (axial_kp), at most 30 mN.  The allocation is solved in small-signal-equivalent
# currents and mapped through the cores' saturation law, so the coils deliver the field it asked for.
# The controller runs just after the EKF's update (one sample of delay less: with it the loop rang at
# ~16 Hz once the insertion stopped).
name: case2_aortic_six_coils
description: "catheter through the aortic arch, six cored coils tilted 45 deg: orientation + lateral position PID, EKF tracking closing the loop (paper case II, improved)"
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
  - {name: c1, center: [0.2598, 0.4500, 1.2700], axis: [-0.6124, -0.3536, -0.7071], radius: 0.07, turns: 2250, length: 0.4, core: ferrous, core_radius: 0.06, current_limit: 35.0}
  - {name: c2, center: [0.0000, 0.6000, 1.2700], axis: [-0.0000, -0.7071, -0.7071], radius: 0.07, turns: 2250, length: 0.4, core: ferrous, core_radius: 0.06, current_limit: 35.0}
  - {name: c3, center: [-0.2598, 0.4500, 1.2700], axis: [0.6124, -0.3536, -0.7071], radius: 0.07, turns: 2250, length: 0.4, core: ferrous, core_radius: 0.06, current_limit: 35.0}
  - {name: c4, center: [-0.2598, 0.1500, 1.2700], axis: [0.6124, 0.3536, -0.7071], radius: 0.07, turns: 2250, length: 0.4, core: ferrous, core_radius: 0.06, current_limit: 35.0}
  - {name: c5, center: [-0.0000, 0.0000, 1.2700], axis: [0.0000, 0.7071, -0.7071], radius: 0.07, turns: 2250, length: 0.4, core: ferrous, core_radius: 0.06, current_limit: 35.0}
  - {name: c6, center: [0.2598, 0.1500, 1.2700], axis: [-0.6124, 0.3536, -0.7071], radius: 0.07, turns: 2250, length: 0.4, core: ferrous, core_radius: 0.06, current_limit: 35.0}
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
  statics_force_scale: 6.0e-3  # the array's lateral force is short of the exact wrench's past the arch: trade tip heading for force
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
  max_force: 2.0e-2
  force_scale: 1.0e-2

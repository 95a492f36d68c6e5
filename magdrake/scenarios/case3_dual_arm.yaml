# Paper use case III (capsule endoscopy), dual-magnet actuator: two UR5 arms, each holding a 20 A
# m^2 magnet, hold and steer a 8.60 g capsule (0.13 A m^2) along a square at a fixed heading;
# position PID (eq. 26) + open-loop heading (eq. 25), allocated jointly (eqs. 27-30).
# arm_left stands on the single arm's side (6 mm nearer, at the edge of its reach on the far side
# of the square); arm_right stands on the other side, within easy reach of the whole square. The joint
# allocation keeps the magnets >= 15 cm apart (min_magnet_distance: the UR5 wrists would collide
# otherwise) and pulls the arms towards their initial postures in the task null space; it ends up
# carrying the capsule with arm_right while arm_left stays parked. Lifting the 8.6 g capsule needs
# a magnet within ~7 cm, so two 20 A m^2 magnets cannot share the load while 15 cm apart.
# The capsule floats in gastric fluid (buoyancy 0.0148 N as in the reference scene, viscous drag).
# The stomach (issue 5): the bundled procedural stomach (anatomies/stomach_*, ~1.1 L lumen, the
# distension of magnetically controlled capsule endoscopy, so no extra scale), soft: its 4 mm
# tissue wall is compliant hydroelastic with E = 0.1 MPa, nu = 0.3 (reference notes), the capsule
# rigid hydroelastic; friction 0.1 and 1 mm contact distance as in the paper. The patient lies
# supine: rpy (90, 0, 79.35) deg turns the stomach's anterior direction (local +y) to world +z, so
# the arm magnets above pull the capsule against the anterior wall from inside, and lines up the
# ridge of the anterior wall of the gastric body (local (x, z) = (43, -120) mm, lumen radius 43 mm)
# with world x through the origin, the inner wall 6 mm above the origin (as the plate before).
# The wall is flat along that ridge but curved across it, so the square is small: 30 mm, its
# sides 15 mm off the ridge where the wall slopes by ~20 deg (a 100 mm square does not fit under
# the 86 mm wide body). Waypoints 1.5 mm apart (degree 1: corners exact) on the wall: each is the
# highest centre of the capsule (axis along x, pitched by up to 18 deg to lie along the wall)
# touching the posed lumen surface (anatomies/stomach_lumen.obj), so the desired path runs on the
# wall (z from -4.4 to -0.2 mm) and the position error is not dominated by its curvature. The
# loop starts on the ridge, halfway along the -x side, where the capsule rests without lateral
# wall force, and runs counter-clockwise.
name: case3_dual_arm
description: capsule held on the stomach wall and steered along a square by two arm-held magnets (paper case III)
simulation:
  duration: 32.0
  control_rate: 50.0
  log_rate: 50.0
  workspace_radius: 0.3
# 2.5 ms plant step (issue 16; 2 ms before; a divisor of the 20 ms control period): the capsule
# moves quasi-statically (4 mm/s, 10 um a step), the wall contact's period is ~19 ms (8 steps), SAP
# is implicit; the full 32 s run kept its results (docs/contact.md). 4 ms did not.
plant_config: {time_step: 0.0025}
environment:
  anatomy: stomach
  model: soft
  pose: {position: [0.11, -0.0644, -0.037], rpy_deg: [90, 0, 79.35]}
  youngs_modulus: 1.0e5
  poisson_ratio: 0.3
  friction: 0.1
  contact_distance: 0.001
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
  initial_pose: {position: [-0.015, 0, -0.00023], rpy_deg: [0, 0, 0]}
  buoyancy: 0.0148
  drag_linear: 0.02
  angular_drag: 2.0e-6
actuators:
- !RobotArmMagnet
  name: arm_left
  base_pose: {position: [-0.893, -0.109, -0.03], rpy_deg: [0, 0, 180]}
  initial_joints_deg: [0.0, -52.2, 86.8, -124.6, -90.0, 90.0]  # magnet parked 20 cm to -x of the start
  magnet_moment: 20.0
  magnet_offset: 0.03
  tool_axis: [0, 0, 1]
  moment_axis: [1, 0, 0]
  magnet_diameter: 0.03
  magnet_length: 0.03
- !RobotArmMagnet
  name: arm_right
  base_pose: {position: [0.55, 0.109, -0.03], rpy_deg: [0, 0, 0]}
  initial_joints_deg: [-0.02, -64.15, 107.55, -133.4, -90.0, -90.02]  # magnet 6 cm above the start
  magnet_moment: 20.0
  magnet_offset: 0.03
  tool_axis: [0, 0, 1]
  moment_axis: [1, 0, 0]
  magnet_diameter: 0.03
  magnet_length: 0.03
trajectories:
- robot: capsule
  kind: waypoints
  degree: 1
  waypoints: [
    [-0.015, 0.0, -0.00023], [-0.015, -0.0015, -0.00017], [-0.015, -0.003, -0.00025], [-0.015, -0.0045, -0.00037],
    [-0.015, -0.006, -0.00052], [-0.015, -0.0075, -0.00079], [-0.015, -0.009, -0.00116], [-0.015, -0.0105, -0.00157],
    [-0.015, -0.012, -0.00207], [-0.015, -0.0135, -0.00263], [-0.015, -0.015, -0.0032], [-0.0135, -0.015, -0.00326],
    [-0.012, -0.015, -0.00329], [-0.0105, -0.015, -0.00333], [-0.009, -0.015, -0.00336], [-0.0075, -0.015, -0.0034],
    [-0.006, -0.015, -0.00346], [-0.0045, -0.015, -0.00352], [-0.003, -0.015, -0.00357], [-0.0015, -0.015, -0.00363],
    [0.0, -0.015, -0.00371], [0.0015, -0.015, -0.00377], [0.003, -0.015, -0.00381], [0.0045, -0.015, -0.00387],
    [0.006, -0.015, -0.00393], [0.0075, -0.015, -0.00403], [0.009, -0.015, -0.00409], [0.0105, -0.015, -0.00416],
    [0.012, -0.015, -0.00423], [0.0135, -0.015, -0.0043], [0.015, -0.015, -0.00438], [0.015, -0.0135, -0.00369],
    [0.015, -0.012, -0.00307], [0.015, -0.0105, -0.00254], [0.015, -0.009, -0.00205], [0.015, -0.0075, -0.00167],
    [0.015, -0.006, -0.00131], [0.015, -0.0045, -0.00108], [0.015, -0.003, -0.00084], [0.015, -0.0015, -0.00073],
    [0.015, 0.0, -0.00065], [0.015, 0.0015, -0.00063], [0.015, 0.003, -0.00068], [0.015, 0.0045, -0.00081],
    [0.015, 0.006, -0.00101], [0.015, 0.0075, -0.00125], [0.015, 0.009, -0.00157], [0.015, 0.0105, -0.00197],
    [0.015, 0.012, -0.0024], [0.015, 0.0135, -0.00296], [0.015, 0.015, -0.00354], [0.0135, 0.015, -0.00338],
    [0.012, 0.015, -0.00324], [0.0105, 0.015, -0.00315], [0.009, 0.015, -0.00313], [0.0075, 0.015, -0.00313],
    [0.006, 0.015, -0.00313], [0.0045, 0.015, -0.00307], [0.003, 0.015, -0.00299], [0.0015, 0.015, -0.00291],
    [0.0, 0.015, -0.00288], [-0.0015, 0.015, -0.00293], [-0.003, 0.015, -0.003], [-0.0045, 0.015, -0.00306],
    [-0.006, 0.015, -0.00313], [-0.0075, 0.015, -0.00313], [-0.009, 0.015, -0.00314], [-0.0105, 0.015, -0.00317],
    [-0.012, 0.015, -0.00319], [-0.0135, 0.015, -0.00332], [-0.015, 0.015, -0.00346], [-0.015, 0.0135, -0.00278],
    [-0.015, 0.012, -0.00221], [-0.015, 0.0105, -0.00172], [-0.015, 0.009, -0.00132], [-0.015, 0.0075, -0.00099],
    [-0.015, 0.006, -0.00073], [-0.015, 0.0045, -0.00053], [-0.015, 0.003, -0.00038], [-0.015, 0.0015, -0.00028],
    [-0.015, 0.0, -0.00023]]
  speed: 0.004
  start_time: 1.0
  headings: [[1, 0, 0]]
  heading_mode: interpolate
controller:
  kind: capsule_pid
  # Lateral PID only: the wall carries the vertical load; the preload keeps the capsule on it
  # against the dipole's negative vertical stiffness (Earnshaw). Across the curved wall the normal
  # force has a lateral part (preload x tan(slope), up to ~15 mN) pushing the capsule towards the
  # ridge, where it rolls freely: a larger integral gain than on the flat plate (kp 2, ki 1)
  # holds it off the ridge; kp 4 oscillated at the start (arm lag), kp 3 / ki 8 did not.
  kp: [3.0, 3.0, 0.0]
  ki: [8.0, 8.0, 0.0]
  kd: [0.45, 0.45, 0.0]
  force_offset: [0, 0, 0.04]
  max_force: 0.2
  orientation: open_loop
  damping: 0.05
  max_joint_speed: 1.0
  manipulability_threshold: 0.02
  min_magnet_distance: 0.15
  posture_gain: 0.05

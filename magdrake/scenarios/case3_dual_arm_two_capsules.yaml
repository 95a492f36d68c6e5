# Paper use case III (capsule endoscopy), dual-magnet actuator: two UR5 arms, each holding a 20 A
# m^2 magnet, hold and steer a 8.60 g capsule (0.13 A m^2) along a square at a fixed heading;
# position PID (eq. 26) + open-loop heading (eq. 25), allocated jointly (eqs. 27-30).
# Two capsules, each on its own 20 mm square, the two arms allocated jointly (12 joints for
# 2 x 5 targets), each magnet ending up above its own capsule. Each magnet must stay within ~6 cm
# of its capsule and roughly above it (an offset magnet pulls sideways), and the wrist_2/3 stacks
# above the magnets are 9 cm wide: the capsules are 12 cm apart, the allocation keeps the
# magnets >= 11 cm apart (15 cm in case3_dual_arm). In the 1.1 L stomach of the other case III
# scenarios, the anterior wall 12-15 cm apart (antrum and fundus side) slopes by 17-30 deg and
# the capsules slid off the wall at the start (three layouts tried), so here the stomach is
# distended further: scale 1.25 (~2.1 L lumen; radius 54 mm).
# Placement: a map of the posed wall (height of the lumen surface above each point of a 1 mm
# grid, anatomies/stomach_lumen.obj) gives its slope; the ridge of the anterior wall of the body
# runs along world x with a hump (highest at x ~ -6 mm) and bends to -y at -x. Of all pairs of
# 20 mm squares 12 cm apart along x, centres near x = -73 and +47 mm have the least RMS wall
# slope on their perimeters; each square is centred across on the ridge line there (y = -16 /
# -1 mm; perimeter RMS slope 13.0 / 11.9 deg, against 11.7 / 14.4 deg for the squares at x = -60
# / +60 mm, which gave 0.78 / 0.67 mm RMS). Both squares start halfway along their +x side (wall
# slope 6.5 / 10 deg there; 14 deg on the -x side of square a, where a released capsule slid
# 1.5 mm before the integral caught it) and run in step, counter-clockwise, so the capsules stay
# 12 cm apart. A 0.045 N preload (0.03 N let capsule_a rock off the wall).
# The capsules float in gastric fluid (buoyancy 0.0148 N as in the reference scene, viscous drag).
# The stomach (issue 5): the bundled procedural stomach (anatomies/stomach_*) scaled by 1.25
# (above), soft: its 4 mm tissue wall (5 mm scaled) has E = 0.1 MPa, nu = 0.3 (reference notes),
# its compliance on the capsules' side (compliance: robot, issue 16: the rigid wall surface against
# capsules whose pressure rises with the tissue's slope E/h; same results over the full run as the
# compliant tissue volume, no volume field to build, docs/contact.md); friction 0.1 and 1 mm contact
# distance as in the paper. The patient lies supine: rpy (90, 0, 79.35) deg turns the stomach's
# anterior direction (local +y) to world +z, so the arm magnets above pull the capsules against
# the anterior wall from inside, and lines up the ridge of the anterior wall of the gastric body
# (local (x, z) = 1.25 x (43, -120) mm) with world x through the origin, the inner wall 6 mm
# above the origin (as the plate before). Waypoints 2 mm apart (degree 1: corners exact): each
# is the highest centre of the capsule (axis along x, pitched by up to 18 deg, 3 deg grid)
# touching the posed lumen surface, raised by the equilibrium indentation d of the soft wall, so
# the desired path is where the capsule rests on the tissue. The wall curves along the capsule
# axis (the hump), so the capsule rests on its two end caps, each carrying half the preload F:
# for a sphere of radius R in the Winkler layer of magdrake.plant.anatomy_contact (p = E d' / h)
# F / 2 = pi (E / h) R d^2, d = sqrt(F h / (2 pi E R)) = sqrt(0.045 x 0.005 / (2 pi x 1e5 x
# 0.006)) = 0.24 mm (measured: max penetration 0.23-0.29 mm, mean z residual +0.05 to +0.10 mm).
# The desired heading follows the wall: x, pitched per waypoint by the pitch found above (-3 to
# 18 deg for capsule_a, -12 to -3 deg for capsule_b); with a horizontal heading the field held
# the capsule ~8 deg flatter than the wall, on one end cap and 0.6-0.9 mm below its path.
name: case3_dual_arm_two_capsules
description: two capsules on their own squares on the stomach wall, each steered by one of two arm-held magnets (paper case III)
simulation:
  duration: 22.0
  control_rate: 50.0
  log_rate: 50.0
  workspace_radius: 0.3
# 4 ms plant step (issue 16; 2 ms before): the capsules move quasi-statically (4 mm/s, 16 um a step
# against their 0.24 mm resting indentation), the wall contact's period is ~31 ms (8 steps), SAP is
# implicit and the 50 Hz control is 5 steps; the full 22 s run kept its results (docs/contact.md).
plant_config: {time_step: 0.004}
environment:
  anatomy: stomach
  model: soft
  compliance: robot   # the tissue's pressure slope on the capsule side, rigid wall surface (docs/contact.md, issue 16)
  pose: {position: [0.1375, -0.0805, -0.0477], rpy_deg: [90, 0, 79.35]}
  scale: 1.25
  youngs_modulus: 1.0e5
  poisson_ratio: 0.3
  friction: 0.1
  contact_distance: 0.001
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
  initial_pose: {position: [-0.063, -0.016, -0.00289], rpy_deg: [0, -3.0, 0]}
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
  initial_pose: {position: [0.057, -0.001, -0.00439], rpy_deg: [0, 9.0, 0]}
  buoyancy: 0.0148
  drag_linear: 0.02
  angular_drag: 2.0e-6
actuators:
- !RobotArmMagnet
  name: arm_left
  base_pose: {position: [-0.663, -0.105, -0.03], rpy_deg: [0, 0, 180]}
  initial_joints_deg: [-1.93, -59.7, 102.54, -132.84, -90, 88.07]  # magnet 5 cm above the start of capsule_a (IK seed)
  magnet_moment: 20.0
  magnet_offset: 0.03
  tool_axis: [0, 0, 1]
  moment_axis: [1, 0, 0]
  magnet_diameter: 0.03
  magnet_length: 0.03
- !RobotArmMagnet
  name: arm_right
  base_pose: {position: [0.657, 0.128, -0.03], rpy_deg: [0, 0, 0]}
  initial_joints_deg: [1.89, -58.83, 101.31, -132.48, -90, -88.11]  # magnet 5 cm above the start of capsule_b (IK seed)
  magnet_moment: 20.0
  magnet_offset: 0.03
  tool_axis: [0, 0, 1]
  moment_axis: [1, 0, 0]
  magnet_diameter: 0.03
  magnet_length: 0.03
trajectories:
- robot: capsule_a
  kind: waypoints
  degree: 1
  waypoints: [
    [-0.063, -0.016, -0.00289], [-0.063, -0.014, -0.00271], [-0.063, -0.012, -0.00256], [-0.063, -0.01, -0.00264],
    [-0.063, -0.008, -0.00274], [-0.063, -0.006, -0.00277], [-0.065, -0.006, -0.00316], [-0.067, -0.006, -0.00362],
    [-0.069, -0.006, -0.0039], [-0.071, -0.006, -0.00435], [-0.073, -0.006, -0.0049], [-0.075, -0.006, -0.00531],
    [-0.077, -0.006, -0.00599], [-0.079, -0.006, -0.00651], [-0.081, -0.006, -0.00722], [-0.083, -0.006, -0.00816],
    [-0.083, -0.008, -0.00749], [-0.083, -0.01, -0.00683], [-0.083, -0.012, -0.00661], [-0.083, -0.014, -0.00624],
    [-0.083, -0.016, -0.00596], [-0.083, -0.018, -0.00589], [-0.083, -0.02, -0.0056], [-0.083, -0.022, -0.00564],
    [-0.083, -0.024, -0.00565], [-0.083, -0.026, -0.00563], [-0.081, -0.026, -0.00546], [-0.079, -0.026, -0.00507],
    [-0.077, -0.026, -0.00502], [-0.075, -0.026, -0.0048], [-0.073, -0.026, -0.00464], [-0.071, -0.026, -0.0047],
    [-0.069, -0.026, -0.00453], [-0.067, -0.026, -0.00448], [-0.065, -0.026, -0.00455], [-0.063, -0.026, -0.00467],
    [-0.063, -0.024, -0.00404], [-0.063, -0.022, -0.00368], [-0.063, -0.02, -0.00334], [-0.063, -0.018, -0.00299],
    [-0.063, -0.016, -0.00289]]
  speed: 0.004
  start_time: 1.0
  headings: [
    [0.9986, 0, 0.0523], [0.9945, 0, 0.1045], [0.9945, 0, 0.1045], [0.9945, 0, 0.1045],
    [0.9877, 0, 0.1564], [0.9877, 0, 0.1564], [0.9877, 0, 0.1564], [0.9781, 0, 0.2079],
    [0.9781, 0, 0.2079], [0.9781, 0, 0.2079], [0.9659, 0, 0.2588], [0.9659, 0, 0.2588],
    [0.9659, 0, 0.2588], [0.9511, 0, 0.309], [0.9511, 0, 0.309], [0.9511, 0, 0.309],
    [0.9511, 0, 0.309], [0.9511, 0, 0.309], [0.9511, 0, 0.309], [0.9659, 0, 0.2588],
    [0.9659, 0, 0.2588], [0.9781, 0, 0.2079], [0.9781, 0, 0.2079], [0.9781, 0, 0.2079],
    [0.9877, 0, 0.1564], [0.9877, 0, 0.1564], [0.9945, 0, 0.1045], [0.9945, 0, 0.1045],
    [0.9945, 0, 0.1045], [0.9986, 0, 0.0523], [0.9986, 0, 0.0523], [0.9986, 0, 0.0523],
    [1, 0, 0], [1, 0, 0], [1, 0, 0], [0.9986, 0, -0.0523],
    [1, 0, 0], [1, 0, 0], [0.9986, 0, 0.0523], [0.9986, 0, 0.0523],
    [0.9986, 0, 0.0523]]
  heading_mode: interpolate
- robot: capsule_b
  kind: waypoints
  degree: 1
  waypoints: [
    [0.057, -0.001, -0.00439], [0.057, 0.001, -0.00459], [0.057, 0.003, -0.00482], [0.057, 0.005, -0.00514],
    [0.057, 0.007, -0.00545], [0.057, 0.009, -0.00593], [0.055, 0.009, -0.00557], [0.053, 0.009, -0.00523],
    [0.051, 0.009, -0.00487], [0.049, 0.009, -0.00444], [0.047, 0.009, -0.00407], [0.045, 0.009, -0.0038],
    [0.043, 0.009, -0.00357], [0.041, 0.009, -0.00334], [0.039, 0.009, -0.00304], [0.037, 0.009, -0.00276],
    [0.037, 0.007, -0.00239], [0.037, 0.005, -0.00202], [0.037, 0.003, -0.00194], [0.037, 0.001, -0.00187],
    [0.037, -0.001, -0.00185], [0.037, -0.003, -0.00198], [0.037, -0.005, -0.00215], [0.037, -0.007, -0.00238],
    [0.037, -0.009, -0.00271], [0.037, -0.011, -0.00312], [0.039, -0.011, -0.00331], [0.041, -0.011, -0.00348],
    [0.043, -0.011, -0.00365], [0.045, -0.011, -0.00378], [0.047, -0.011, -0.00391], [0.049, -0.011, -0.00405],
    [0.051, -0.011, -0.0043], [0.053, -0.011, -0.00459], [0.055, -0.011, -0.00488], [0.057, -0.011, -0.00513],
    [0.057, -0.009, -0.0048], [0.057, -0.007, -0.00449], [0.057, -0.005, -0.00435], [0.057, -0.003, -0.00432],
    [0.057, -0.001, -0.00439]]
  speed: 0.004
  start_time: 1.0
  headings: [
    [0.9877, 0, -0.1564], [0.9877, 0, -0.1564], [0.9781, 0, -0.2079], [0.9781, 0, -0.2079],
    [0.9781, 0, -0.2079], [0.9781, 0, -0.2079], [0.9781, 0, -0.2079], [0.9781, 0, -0.2079],
    [0.9877, 0, -0.1564], [0.9877, 0, -0.1564], [0.9877, 0, -0.1564], [0.9877, 0, -0.1564],
    [0.9877, 0, -0.1564], [0.9877, 0, -0.1564], [0.9945, 0, -0.1045], [0.9945, 0, -0.1045],
    [0.9945, 0, -0.1045], [0.9945, 0, -0.1045], [0.9945, 0, -0.1045], [0.9945, 0, -0.1045],
    [0.9945, 0, -0.1045], [0.9945, 0, -0.1045], [0.9945, 0, -0.1045], [0.9986, 0, -0.0523],
    [0.9986, 0, -0.0523], [0.9986, 0, -0.0523], [0.9986, 0, -0.0523], [0.9986, 0, -0.0523],
    [0.9945, 0, -0.1045], [0.9945, 0, -0.1045], [0.9945, 0, -0.1045], [0.9945, 0, -0.1045],
    [0.9945, 0, -0.1045], [0.9945, 0, -0.1045], [0.9945, 0, -0.1045], [0.9877, 0, -0.1564],
    [0.9877, 0, -0.1564], [0.9877, 0, -0.1564], [0.9877, 0, -0.1564], [0.9877, 0, -0.1564],
    [0.9877, 0, -0.1564]]
  heading_mode: interpolate
controller:
  kind: capsule_pid
  # Lateral PID only: the wall carries the vertical load; the preload keeps the capsule on it
  # against the dipole's negative vertical stiffness (Earnshaw). Across the curved wall the normal
  # force has a lateral part (preload x tan(slope), up to ~11 mN) pushing the capsule towards the
  # ridge, and friction (~4.5 mN) reverses at each corner: the stiffer gains hold it within
  # ~1.3 mm there: 0.37 / 0.37 mm RMS (kp 3 / ki 8: 0.56 / 0.59 mm; kp 4.5 / ki 12: 0.41 / 0.41;
  # kp 5.5 / ki 16: 0.34 / 0.36). On squares off the ridge line kp 4.5 and 6 lost both capsules
  # near 19 s (wrist chatter, then the magnets dropped), kp 5 did not.
  kp: [5.0, 5.0, 0.0]
  ki: [14.0, 14.0, 0.0]
  kd: [0.5, 0.5, 0.0]
  force_offset: [0, 0, 0.045]
  max_force: 0.2
  orientation: open_loop
  damping: 0.05
  max_joint_speed: 1.0
  manipulability_threshold: 0.02
  min_magnet_distance: 0.11
  posture_gain: 0.05

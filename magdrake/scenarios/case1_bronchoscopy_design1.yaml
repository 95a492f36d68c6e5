# Paper use case I (bronchoscopy), designed configuration 1: the basic configuration
# (case1_bronchoscopy_basic.yaml) with the actuating magnet doubled to 700 A m^2, which sets
# 24 G at the tip from the same distance.  Bronchoscope 600 mm (OD 2.0 mm, ID 1.5 mm, E 100 MPa,
# tip magnet 0.03 A m^2), open-loop field in the commanded direction (force not controlled),
# 33 Hz, teleoperated: advancement and the field direction are replayed from
# case1_bronchoscopy_design1_commands.csv, recorded from the scripted operator
# (rod_control.input: operator) aiming at the four targets of the bundled bronchial tree
# (55, 80, 80 and 110 deg of tip deflection needed through the airways).
#
# IN THE BRONCHI, WITH WALL CONTACT ("Bronchi (rigid)", Table V): the bundled bronchial tree's
# closed wall surface is rigid hydroelastic and the scope's capsules compliant (E_h = its 100 MPa),
# friction 0.015.  The replay file was recorded by the scripted operator inside the tree.  A
# 50 mm rigid introducer ends at the trachea entry and the sheath lock keeps the scope straight
# above it, so the scope bends only inside the airways (its free length = the insertion
# coordinate).  The trachea is vertical (+z cranial, gravity along the insertion), the bending
# reference is the vertical entry axis.  Density 1100 kg/m^3 (polymer tube; the paper gives
# none).  Our stiffness is the tube's true E I (the reference simulator's was 1/16 of it): the
# tip torque alone curves the scope by m B / E I = 0.67 / 1.34 / 2.2 1/m (basic / design 1 /
# design 2), so the airway walls, not the magnet, bend it; docs/continuum_robot.md has the
# results and why no target is reached.
name: case1_bronchoscopy_design1
description: "bronchoscope, 24 G arm-held magnet (700 A m^2), tip 0.03 A m^2: teleoperated replay (paper case I, design 1)"
simulation:
  duration: 24.0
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
  youngs_modulus: 100.0e6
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
  magnet_moment: 700.0
rod_control:
  kind: teleoperation
  input: replay
  replay_file: case1_bronchoscopy_design1_commands.csv
  steering: field
  force: none
  field_magnitude: 2.4e-3
  force_scale: 1.0e-3
  anatomy: ''  # targets and entry from environment.anatomy
  target_radius: 0.004
  introducer_length: 0.05
  insertion_speed: 0.023
  max_insertion: 0.2

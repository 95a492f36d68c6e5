# Paper validation II: a capsule (Table I) rolls on a tissue surface (friction 0.4) under three
# orthogonal Helmholtz pairs and three Maxwell pairs (Table III per-ampere constants on exact
# loops of the tabulated radii). The Helmholtz field rotates about the capsule's long axis, so
# the diametrically magnetised capsule rolls; turning the rotation axis steers it along a
# square-wave path with a 90 deg turn at each vertex. Control at 50 Hz (Table II).
name: validation2_capsule_hm_coils
description: capsule rolling along a square wave under Helmholtz-Maxwell coils (paper validation II)
simulation:
  duration: 30.0
  control_rate: 50.0
  log_rate: 50.0
  workspace_radius: 0.3
plant_config: {time_step: 0.001}
environment:
  anatomy: floor
  friction: 0.4
  contact_stiffness: 2000.0
  hunt_crossley_dissipation: 5.0
robots:
- !CapsuleRobot
  name: capsule
  mass: 0.00516
  inertia_diag: [0.08e-6, 0.2e-6, 0.2e-6]
  diameter: 0.013
  length: 0.025
  magnet_moment: 0.253
  magnet_axis: [0, 0, 1]
  initial_pose: {position: [0, 0, 0.0065], rpy_deg: [0, 0, 0]}
  angular_drag: 1.0e-6
actuators:
- !HelmholtzMaxwellCoils
  name: hm_coils
  center: [0, 0, 0]
  helmholtz_radii: [0.375, 0.265, 0.170]
  maxwell_radii: [0.560, 0.385, 0.280]
  helmholtz_constants: [8.90e-4, 8.80e-4, 8.55e-4]
  maxwell_constants: [18.90e-4, 31.70e-4, 180.0e-4]
  current_limit: 10.0
trajectories:
- robot: capsule
  kind: square_wave
  center: [0, 0, 0.0065]
  side: 0.02
  periods: 1
  speed: 0.004
  start_time: 0.5
  heading_mode: segment
controller:
  kind: rolling
  field_magnitude: 0.005

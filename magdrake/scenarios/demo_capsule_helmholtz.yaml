# A capsule lying on a tissue-like floor aligns itself with the uniform field of a Helmholtz pair.
# Physics: magnetic torque tau = m x B (paper eq. 14) against friction and viscous drag; the
# field comes from exact circular loops (elliptic integrals), the contact from Drake's SAP solver.
name: demo_capsule_helmholtz
description: capsule on a floor turning to the field of an x Helmholtz pair (open loop, 2 s)
simulation:
  duration: 2.0
  log_rate: 100.0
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
  magnet_axis: [1, 0, 0]
  initial_pose: {position: [0, 0, 0.0065], rpy_deg: [0, 0, 40]}
  angular_drag: 2.0e-6
actuators:
- !HelmholtzMaxwellCoils
  name: hm_coils
  center: [0, 0, 0]
  helmholtz_radii: [0.375, 0.265, 0.170]
  maxwell_radii: [0.560, 0.385, 0.280]
  helmholtz_turns: [300, 300, 300]
  maxwell_turns: [300, 300, 300]
  current_limit: 10.0
  currents: [3.0, 0, 0, 0, 0, 0]
trajectories:
- kind: hold
  headings: [[1, 0, 0]]

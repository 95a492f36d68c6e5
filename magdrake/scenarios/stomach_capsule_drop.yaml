# A capsule dropped in the soft stomach (issue 5 demo): no actuation; the 8.6 g capsule of use
# case III is released 20 mm above the antrum target, falls through gastric fluid (buoyancy
# 0.0148 N, viscous drag) onto the greater curvature and comes to rest there. At rest the wall
# force (normal + friction, metrics.json / timeseries.csv contact columns) balances weight minus
# buoyancy: m g - B = 0.0086 x 9.81 - 0.0148 = 0.0696 N (tests/test_capsule_scenarios.py).
# The stomach is the bundled one in its own frame (upright patient: +z cranial), soft: the 4 mm
# tissue wall compliant hydroelastic with E = 0.1 MPa, nu = 0.3 (reference notes), friction 0.1.
name: stomach_capsule_drop
description: capsule dropped onto the soft stomach's greater curvature at the antrum, resting force balance
simulation:
  duration: 1.5
  control_rate: 50.0
  log_rate: 50.0
  workspace_radius: 0.5
plant_config: {time_step: 0.002}
environment:
  anatomy: stomach
  model: soft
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
  initial_pose: {position: [-0.0293, 0.0, -0.1684], rpy_deg: [0, 0, 0]}
  buoyancy: 0.0148
  drag_linear: 0.02
  angular_drag: 2.0e-6

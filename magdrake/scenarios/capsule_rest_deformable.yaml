# A capsule resting on a deformable (FEM) tissue wall patch (issue 18): the 8.6 g capsule of use
# case III lies on a 60 mm x 40 mm x 6 mm slab of soft tissue (E = 0.1 MPa, nu = 0.3, 1040 kg/m^3,
# Drake's DeformableModel, linear corotated tets), held on its underside (a wall boundary
# condition), in gastric fluid (buoyancy 0.0148 N, viscous drag). At rest the wall force balances
# weight minus buoyancy, m g - B = 0.0086 x 9.81 - 0.0148 = 0.0696 N (tests/test_deformable_scenarios.py),
# and metrics.json reports the tissue's displacement and strain (docs/deformable.md).
name: capsule_rest_deformable
description: capsule resting on a deformable (FEM) tissue patch, force balance and tissue indentation
simulation:
  duration: 0.6
  control_rate: 50.0
  log_rate: 50.0
  workspace_radius: 0.5
# A 5 ms step (2 ms in the other scenarios): Drake's FEM costs ~6-8 ms of CPU per step at 600 tets, so 2 ms
# steps run at 0.32x real time, 4 ms at 0.50-0.63x, 5 ms at ~0.7x (benchmarks/deformable.py); the implicit FEM and the
# stiff capsule contact stay stable and the weight balance within 0.1 % (tests/test_deformable_scenarios.py).
plant_config: {time_step: 0.005, discrete_contact_approximation: sap}
environment:
  anatomy: floor
  model: deformable
  youngs_modulus: 1.0e5
  poisson_ratio: 0.3
  friction: 0.1
  hunt_crossley_dissipation: 5.0
  deformable:
    half_size: [0.03, 0.02]
    thickness: 0.006
    layers: 2
    target_elements: 600
    hold: outer_surface
robots:
- !CapsuleRobot
  name: capsule
  mass: 0.0086
  inertia_diag: [0.6e-6, 0.6e-6, 0.6e-6]
  diameter: 0.012
  length: 0.025
  magnet_moment: 0.13
  magnet_axis: [1, 0, 0]
  initial_pose: {position: [0, 0, 0.0061], rpy_deg: [0, 0, 0]}
  buoyancy: 0.0148
  drag_linear: 0.02
  angular_drag: 2.0e-6

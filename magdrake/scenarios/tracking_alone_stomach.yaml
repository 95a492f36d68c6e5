# Tracking alone (paper section IV; no actuation): a capsule is released inside the soft stomach,
# falls onto the wall of the gastric body, slides down and comes to rest in the antrum, while a
# 4 x 4 magnetometer grid under the patient (5 cm pitch, 13 nT, 200 Hz) and an EKF follow its
# magnet. The estimate is logged and scored (metrics.json robots.capsule.tracking) but closes no
# loop. The EKF's constant-velocity model does not know gravity: during the free fall the
# innovation grows and a "tracking" NIS event is raised, then the estimate converges again.
name: tracking_alone_stomach
description: "tracking only: a capsule falls and slides in the soft stomach, a sensor grid and an EKF follow it"
simulation: {duration: 1.5, workspace_radius: 0.5, log_rate: 100.0}
plant_config: {time_step: 0.002}
environment:
  anatomy: stomach
  model: soft
  youngs_modulus: 1.0e5      # stomach tissue (reference scene: E 0.1 MPa, Poisson 0.3)
  poisson_ratio: 0.3
  friction: 0.1
  pose: {position: [0, 0, 0.15], rpy_deg: [0, 0, 0]}   # the antrum's floor at z = -0.078 m
robots:
- !CapsuleRobot
  name: capsule
  mass: 0.0086
  inertia_diag: [0.6e-6, 0.6e-6, 0.6e-6]
  diameter: 0.012
  length: 0.025
  magnet_moment: 0.13
  initial_pose: {position: [0.039, 0, 0.013], rpy_deg: [0, 30, 0]}   # the stomach's "body" target
sensors:
- name: array
  layout: grid
  nx: 4
  ny: 4
  spacing: 0.05
  center: [0.0, 0.0, -0.15]   # 7 cm below the resting capsule
  noise_std: 13.0e-9
  sample_rate: 200.0
estimator:
  kind: ekf
  close_loop: false
  sigma_a: 10.0       # m/s^2: of the order of g, the free fall is the largest unmodelled acceleration
  sigma_omega: 20.0

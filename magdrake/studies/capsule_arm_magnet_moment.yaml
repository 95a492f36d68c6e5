# Capsule endoscopy with one arm-held magnet (paper use case III, scenario case3_single_arm):
# how do the actuating magnet's moment and the capsule's own magnet moment affect the tracking
# error? The first 6 s of the square path (start, first 40 mm of the first side) keep each run
# to a few seconds; raise simulation.duration (52 s: the whole square, including the arm's
# elbow singularity on the far side) for the full study.
name: capsule_arm_magnet_moment
description: "case3_single_arm: arm magnet moment x capsule magnet moment vs tracking error (grid, 12 runs of 6 s)"
base: case3_single_arm
overrides:
- simulation.duration=6.0
parameters:
- path: actuators[0].magnet_moment      # A*m^2, the UR5's actuating magnet
  values: [5.0, 10.0, 20.0, 40.0]
- path: robots[0].magnet_moment         # A*m^2, the capsule's embedded magnet
  values: [0.05, 0.13, 0.3]
sampling:
  method: grid
metrics:
- robots.capsule.position_rms_m
- robots.capsule.position_max_m
- robots.capsule.orientation_rms_deg
- realtime_factor

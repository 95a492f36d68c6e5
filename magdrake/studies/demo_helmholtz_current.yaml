# How fast does a capsule lying on tissue turn to the field of a Helmholtz pair? Orientation error
# over the pair current and the capsule's magnet moment: the magnetic torque m x B (paper eq. 14)
# grows with both, against friction and rotational drag.
name: demo_helmholtz_current
description: "demo_capsule_helmholtz: Helmholtz current x capsule moment vs alignment error (grid, 18 runs of 1 s)"
base: demo_capsule_helmholtz
overrides:
- simulation.duration=1.0
parameters:
- path: actuators[0].currents[0]        # A, the x Helmholtz pair
  range: [0.5, 5.0]
  num: 6
- path: robots[0].magnet_moment         # A*m^2
  values: [0.1, 0.253, 0.5]
sampling:
  method: grid
metrics:
- robots.capsule.orientation_rms_deg
- robots.capsule.orientation_max_deg
- robots.capsule.position_rms_m
- realtime_factor

# How fast does a capsule lying on tissue turn to the field of a Helmholtz pair? Orientation error
# over the pair current and the capsule's magnet moment: the magnetic torque m x B (paper eq. 14)
# grows with both, against friction and rotational drag.  Every run starts 40 deg off the field,
# so the max orientation error over the whole run is that constant: it is scored from 0.5 s on
# (metrics.settle_time_s), the misalignment left after half a second.
name: demo_helmholtz_current
description: "demo_capsule_helmholtz: Helmholtz current x capsule moment vs alignment error (grid, 18 runs of 1 s)"
base: demo_capsule_helmholtz
overrides:
- simulation.duration=1.0
- metrics.settle_time_s=0.5
parameters:
- path: actuators[0].currents[0]        # A, the x Helmholtz pair
  range: [0.5, 5.0]
  num: 6
- path: robots[0].magnet_moment         # A*m^2
  values: [0.1, 0.253, 0.5]
sampling:
  method: grid
metrics:
- robots.capsule.orientation_rms_deg    # over the whole second: how fast it turns
- robots.capsule.position_rms_m         # how far it slides or rolls meanwhile
- robots.capsule.orientation_max_deg    # from 0.5 s on: the misalignment left
- realtime_factor

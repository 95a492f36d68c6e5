# Optimisation: the smallest Helmholtz current that still aligns the capsule well enough, i.e.
# minimise the current (a parameter) subject to an RMS orientation error of at most 10 deg over
# the first second. Differential evolution; each generation runs as one batch on the executor.
name: demo_min_current
description: "demo_capsule_helmholtz: smallest Helmholtz current with RMS alignment error <= 10 deg (differential evolution)"
base: demo_capsule_helmholtz
overrides:
- simulation.duration=1.0
parameters:
- path: actuators[0].currents[0]        # A
  range: [0.2, 6.0]
metrics:
- robots.capsule.orientation_rms_deg
- robots.capsule.position_rms_m
objective:
  metric: actuators[0].currents[0]
  sense: minimize
  constraints:
  - metric: robots.capsule.orientation_rms_deg
    max: 10.0
  optimizer:
    maxiter: 4
    popsize: 6
    seed: 0

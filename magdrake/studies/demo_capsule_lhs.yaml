# Sensitivity of the capsule's alignment to uncertain tissue and drag properties: a Latin
# hypercube over the Helmholtz current, the capsule-tissue friction coefficient and the
# rotational drag coefficient (log-uniform: it is only known to an order of magnitude).
name: demo_capsule_lhs
description: "demo_capsule_helmholtz: Latin hypercube over current, friction and rotational drag (16 runs of 1 s)"
base: demo_capsule_helmholtz
overrides:
- simulation.duration=1.0
parameters:
- path: actuators[0].currents[0]        # A
  distribution: uniform
  low: 1.0
  high: 5.0
- path: environment.friction
  distribution: uniform
  low: 0.1
  high: 0.8
- path: robots[0].angular_drag          # N*m*s
  distribution: log-uniform
  low: 2.0e-7
  high: 2.0e-5
sampling:
  method: lhs
  samples: 16
  seed: 1
metrics:
- robots.capsule.orientation_rms_deg
- robots.capsule.position_rms_m

# Paper use case I as a design study: reachability of the four bronchial targets over the
# actuating magnet's moment (350 / 700 A m^2: about 12 / 24 G at the tip) and the tip magnet's
# moment (0.03 / 0.05 A m^2), each variant teleoperated by the bundled replay file of
# case1_bronchoscopy_basic. The 2-D map of targets reached is the figure the paper's design
# argument rests on.
name: bronchoscopy_reachability
description: "case1_bronchoscopy_basic: actuator moment x tip moment vs max bending and targets reached (grid, 4 runs)"
base: case1_bronchoscopy_basic
parameters:
- path: actuators[0].magnet_moment      # A*m^2, arm-held magnet
  values: [350.0, 700.0]
- path: robots[0].tip_magnet_moment     # A*m^2, bronchoscope tip magnet
  values: [0.03, 0.05]
sampling:
  method: grid
metrics:
- robots.bronchoscope.max_bending_deg
- robots.bronchoscope.max_deviation_deg
- robots.bronchoscope.n_targets_reached
- realtime_factor

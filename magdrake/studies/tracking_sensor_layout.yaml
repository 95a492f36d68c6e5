# Magnetic tracking design (paper section IV): how the sensor pitch of a 5 x 5 planar array and
# the sensor noise set the tracking error of the EKF that closes the capsule loop in
# case3_dual_arm_tracking. Short runs (3 s of the square path) keep the study to a minute.
name: tracking_sensor_layout
description: "case3_dual_arm_tracking: sensor pitch x sensor noise vs tracking error (grid, 9 runs of 3 s)"
base: case3_dual_arm_tracking
overrides:
- simulation.duration=3.0
parameters:
- path: sensors[0].spacing      # m, grid pitch
  values: [0.02, 0.03, 0.05]
- path: sensors[0].noise_std    # T per axis
  values: [13.0e-9, 1.0e-7, 8.0e-7]
sampling:
  method: grid
metrics:
- robots.capsule.tracking.position_rms_m
- robots.capsule.tracking.orientation_rms_deg
- robots.capsule.position_rms_m
- realtime_factor

# A 3 g capsule (0.1 A m^2 magnet) levitated against gravity at the centre of eight cored coils
# 140 mm away by position PID + open-loop heading, the currents solved each step as a bounded
# least-squares problem (rank, condition number, residual and saturated coils logged). Vertical
# levitation is open-loop unstable; the 50 Hz feedback holds it.
# Coils (all alike): a soft-iron core of 25 mm radius and 140 mm length (saturation polarisation
# 2.0 T, mu_r 1000) inside 700 turns over the same length, winding 25-35 mm (mean radius 30 mm):
# 10 A/mm^2 at the 20 A limit. Gain and saturation follow from the dimensions (models/coil_core.py):
# gain 6.3, I_sat 41 A; 236 A m^2 at 20 A. The largest coils of this kind whose bodies do not
# intersect in this layout (checked at load) are too weak to hold a 5 g capsule (the coils
# saturate); earlier sessions levitated 5 g with "core gain 20" flat coils, 3.4x stronger than
# these and more than their iron could give.
name: capsule_em_hover
description: capsule levitated at a point by eight cored electromagnets (bounded current allocation, eqs. 9, 27)
simulation: {duration: 1.0, gravity: [0, 0, -9.81]}
plant_config: {time_step: 0.001}
robots:
- !CapsuleRobot {name: capsule, mass: 0.003, magnet_moment: 0.1, initial_pose: {position: [0, 0, 0]}, drag_linear: 0.05, angular_drag: 1.0e-6}
actuators:
- !ElectromagnetArray
  name: coils
  coils:
  - {center: [0.1400, 0.0000, 0.0000], axis: [-1, 0, 0], radius: 0.0300, turns: 700, length: 0.140, core: ferrous, core_radius: 0.0250, current_limit: 20}
  - {center: [-0.1400, 0.0000, 0.0000], axis: [1, 0, 0], radius: 0.0300, turns: 700, length: 0.140, core: ferrous, core_radius: 0.0250, current_limit: 20}
  - {center: [0.0000, 0.1400, 0.0000], axis: [0, -1, 0], radius: 0.0300, turns: 700, length: 0.140, core: ferrous, core_radius: 0.0250, current_limit: 20}
  - {center: [0.0000, -0.1400, 0.0000], axis: [0, 1, 0], radius: 0.0300, turns: 700, length: 0.140, core: ferrous, core_radius: 0.0250, current_limit: 20}
  - {center: [0.0000, 0.0000, 0.1400], axis: [0, 0, -1], radius: 0.0300, turns: 700, length: 0.140, core: ferrous, core_radius: 0.0250, current_limit: 20}
  - {center: [0.0000, 0.0000, -0.1400], axis: [0, 0, 1], radius: 0.0300, turns: 700, length: 0.140, core: ferrous, core_radius: 0.0250, current_limit: 20}
  - {center: [0.0808, 0.0808, 0.0808], axis: [-1, -1, -1], radius: 0.0300, turns: 700, length: 0.140, core: ferrous, core_radius: 0.0250, current_limit: 20}
  - {center: [-0.0808, -0.0808, 0.0808], axis: [1, 1, -1], radius: 0.0300, turns: 700, length: 0.140, core: ferrous, core_radius: 0.0250, current_limit: 20}
trajectories: [{kind: hold, headings: [[1, 0, 0]]}]
controller: {kind: capsule_pid, kp: [1, 1, 1], ki: [0.5, 0.5, 0.5], kd: [0.1, 0.1, 0.1], max_force: 0.2, field_magnitude: 0.005}

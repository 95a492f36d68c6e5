# The bundled capsule_em_hover with our own controller, a plug-in: examples/custom_controller.py
# defines a LeafSystem (PD on a filtered velocity, gravity fed forward) and make(station,
# scenario, **params) returns it. Its output 'targets' goes to the built-in current allocation.
# Run from the repository root: magdrake run examples/capsule_em_hover_custom.yaml
name: capsule_em_hover_custom
description: capsule_em_hover with our own PD controller (examples/custom_controller.py) as a plug-in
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
controller: !PythonSystem {factory: "examples/custom_controller.py:make", params: {kp: [2, 2, 2], kd: [0.15, 0.15, 0.15], tau: 0.01, max_force: 0.2}}

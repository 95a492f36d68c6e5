"""The station (issue 15): exported ports, a diagram of one's own on top of it, plug-ins.

References: the field at the centre of a Helmholtz pair points along its axis (closed form,
symmetry), so a free capsule magnet turns to that axis; a plug-in wrapping the built-in
controller class reproduces the built-in run exactly (same systems, same wiring by name).
"""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource

from magdrake import (BuildError, add_logging, add_open_loop_commands, add_trajectories, build_station,
                      load_scenario, make_station, parse_scenario_text, set_initial_conditions)
from magdrake.builders import Simulation, check_build

ROOT = Path(__file__).resolve().parents[1]


def _ports(diagram, kind):
    n = diagram.num_input_ports() if kind == "in" else diagram.num_output_ports()
    get = diagram.get_input_port if kind == "in" else diagram.get_output_port
    return {get(k).get_name(): get(k) for k in range(n)}


def test_station_exports_the_documented_ports():
    s = load_scenario("case3_dual_arm_tracking")
    station = make_station(s)
    ins, outs = _ports(station, "in"), _ports(station, "out")
    arms = [a.name for a in s.actuators if type(a).__name__ == "RobotArmMagnet"]
    assert sorted(ins) == sorted(f"{a}.desired_state" for a in arms)
    assert all(ins[f"{a}.desired_state"].size() == 12 for a in arms)
    for name in ("body_poses", "body_spatial_velocities", "state", "contact_results", "query_object", "robot_poses",
                 "magnet_field", "magnet_force", "magnet_torque"):
        assert name in outs, name
    assert outs["robot_poses"].size() == 6 and outs["magnet_field"].size() == 3
    for a in arms:
        assert outs[f"{a}.state"].size() == 12
    array = s.sensors[0]
    n = array.nx * array.ny
    assert outs[f"{array.name}.readings"].size() == 3 * n and outs[f"{array.name}.valid"].size() == n
    assert outs[f"{array.name}.sampled_pose"].size() == 6
    rod = make_station(load_scenario("case2_aortic_six_coils"))
    ins = _ports(rod, "in")
    assert ins["coils.currents"].size() == 6 and "catheter.desired_state" in ins
    assert _ports(rod, "out")["coils.applied_currents"].size() == 6


class HeadingHold(LeafSystem):
    """Our own 'controller': constant Helmholtz x currents (A), no feedback."""

    def __init__(self, amps):
        super().__init__()
        self.DeclareVectorOutputPort("hm_coils.currents", 6, lambda c, o: o.SetFromVector([amps, 0, 0, 0, 0, 0]))


def test_own_diagram_on_a_station_turns_the_capsule_to_the_helmholtz_axis():
    """A capsule lying at 40 deg in the centre of an x Helmholtz pair: the field there is along
    +x (closed form), so the magnet (body x) turns to +x; with the pair reversed, to -x."""
    s = load_scenario("demo_capsule_helmholtz", ["simulation.duration=1.5"])
    for amps, expected in ((3.0, [1.0, 0.0, 0.0]), (-3.0, [-1.0, 0.0, 0.0])):
        builder = DiagramBuilder()
        st = build_station(s)
        builder.AddSystem(st.diagram)
        ctrl = builder.AddSystem(HeadingHold(amps))
        builder.Connect(ctrl.get_output_port(), st.input_port("hm_coils.currents"))
        models, desired = add_trajectories(builder, st, s)
        logger, _ = add_logging(builder, st, out_dir=None, desired_ports=desired)
        diagram = builder.Build()
        sim = Simulation(s, diagram, st.plant, st.scene_graph, st.robots, st.wrench, logger, st.events, models,
                         st.arms, st.arm_q0, {}, st)
        simulator = Simulator(diagram)
        ctx = simulator.get_mutable_context()
        set_initial_conditions(sim, ctx)
        simulator.AdvanceTo(1.5)
        poses = st.diagram.GetOutputPort("robot_poses").Eval(st.diagram.GetMyContextFromRoot(ctx))
        angle = np.degrees(np.arccos(np.clip(poses[3:6] @ np.array(expected), -1, 1)))
        assert angle < 2.0, (amps, angle)
        applied = st.output_port("hm_coils.applied_currents").Eval(st.diagram.GetMyContextFromRoot(ctx))
        assert applied[0] == pytest.approx(amps)


PLUGIN = textwrap.dedent('''
    import numpy as np
    from pydrake.systems.framework import LeafSystem
    from magdrake.systems.capsule_controller import CapsulePositionController


    def builtin(station, scenario, kp, ki, kd, max_force):
        """The built-in PID class, made by a factory: the run must equal the built-in one."""
        names = list(station.robots)
        ctrl = CapsulePositionController(names, [station.robots[n].spec.mass for n in names], [0.0],
                                         scenario.simulation.gravity, kp=np.array(kp), ki=np.array(ki), kd=np.array(kd),
                                         period=1.0 / scenario.simulation.control_rate, max_force=max_force)
        ctrl.allocation_settings = dict(max_force=max_force, field_magnitude=0.005)  # as the scenario's controller
        return ctrl


    class Bad(LeafSystem):
        def __init__(self, inputs=(), outputs=()):
            super().__init__()
            for name, n in inputs:
                self.DeclareVectorInputPort(name, n)
            for name, n in outputs:
                self.DeclareVectorOutputPort(name, n, lambda c, o: o.SetFromVector(np.zeros(o.size())))


    def bad(station, scenario, inputs=(), outputs=()):
        return Bad([tuple(x) for x in inputs], [tuple(x) for x in outputs])


    def raises(station, scenario):
        raise RuntimeError("no coils here")


    def not_a_system(station, scenario):
        return 42
''')

HOVER_PID = "{kp: [1, 1, 1], ki: [0.5, 0.5, 0.5], kd: [0.1, 0.1, 0.1], max_force: 0.2}"


@pytest.fixture
def plugin_file(tmp_path):
    path = tmp_path / "my_plugins.py"
    path.write_text(PLUGIN)
    return path


def _hover(overrides=()):
    return load_scenario("capsule_em_hover", list(overrides))


def test_a_plugin_wrapping_the_builtin_controller_reproduces_the_builtin_run(plugin_file, tmp_path):
    from magdrake.runner import run_scenario

    base = run_scenario(_hover(["simulation.duration=0.5"]), tmp_path / "builtin")
    plug = _hover(["simulation.duration=0.5",
                   f'controller=!PythonSystem {{factory: "{plugin_file}:builtin", params: {HOVER_PID}}}'])
    out = run_scenario(plug, tmp_path / "plugin")
    assert base["status"] == out["status"] == "ok"
    a = np.genfromtxt(tmp_path / "builtin" / "timeseries.csv", delimiter=",", names=True)
    b = np.genfromtxt(tmp_path / "plugin" / "timeseries.csv", delimiter=",", names=True)
    assert a.dtype.names == b.dtype.names and len(a) == len(b) > 40
    for col in a.dtype.names:
        assert np.allclose(a[col], b[col], rtol=1e-12, atol=0.0, equal_nan=True), col
    assert base["robots"]["capsule"]["position_rms_m"] == pytest.approx(out["robots"]["capsule"]["position_rms_m"],
                                                                         rel=1e-12)


@pytest.mark.parametrize("part, words", [
    ('controller=!PythonSystem {factory: "PLUGIN:bad", params: {inputs: [[poses, 3]]}}',
     "controller: input port 'poses' has size 3, the signal has size 6"),
    ('controller=!PythonSystem {factory: "PLUGIN:bad", params: {inputs: [[wind, 3]], outputs: [[targets, 6]]}}',
     "controller: input port 'wind' matches no signal; available: desired_capsule, poses, "),
    ('controller=!PythonSystem {factory: "PLUGIN:bad", params: {outputs: [[targets, 5]]}}',
     "controller: output port 'targets' has size 5, expected 6"),
    ('controller=!PythonSystem {factory: "PLUGIN:bad", params: {outputs: [[x, 1]]}}',
     "controller: the plug-in has neither a 'targets' output nor an output named like a station input (coils.currents)"),
    ('controller=!PythonSystem {factory: "PLUGIN:bad", params: {outputs: [[coils.currents, 7]]}}',
     "controller: output port 'coils.currents' has size 7, the station input expects 8"),
    ('trajectories=[!PythonSystem {factory: "PLUGIN:bad", params: {outputs: [[pose, 9]]}}]',
     "trajectories[0]: the system has no output port 'desired' (it has ['pose'])"),
    ('controller=!PythonSystem {factory: "PLUGIN:raises"}',
     "controller: PLUGIN:raises(station, scenario, **params) raised RuntimeError: no coils here"),
    ('controller=!PythonSystem {factory: "PLUGIN:not_a_system"}', "controller: PLUGIN:not_a_system returned int"),
    ('controller=!PythonSystem {factory: "PLUGIN:missing"}', "controller.factory: 'PLUGIN' has no function 'missing'"),
    ('controller=!PythonSystem {factory: "no_such_pkg.mod:make"}',
     "controller.factory: cannot import 'no_such_pkg.mod': ModuleNotFoundError"),
    ('estimator=!PythonSystem {factory: "PLUGIN:bad", params: {outputs: [[poses, 5]]}}',
     "estimator: output port 'poses' has size 5, expected 6"),
])
def test_check_names_the_missing_or_wrong_port(plugin_file, part, words):
    s = _hover([part.replace("PLUGIN", str(plugin_file))])
    with pytest.raises(BuildError) as info:
        check_build(s)
    assert words.replace("PLUGIN", str(plugin_file)) in str(info.value)


def test_plugin_params_and_factory_are_checked_at_load():
    from magdrake.scenario_io import ScenarioError

    with pytest.raises(ScenarioError, match=r"controller.factory: expected 'package.module:function'"):
        _hover(['controller=!PythonSystem {factory: "nocolon"}'])
    with pytest.raises(ScenarioError, match=r"controller.params: keys must be Python identifiers"):
        _hover(['controller=!PythonSystem {factory: "a:b", params: {"not an id": 1}}'])
    with pytest.raises(ScenarioError, match=r"controller.params.k: must be a finite number"):
        _hover(['controller=!PythonSystem {factory: "a:b", params: {k: .nan}}'])


def test_plugin_scenario_runs_from_the_command_line(tmp_path):
    """The example plug-in (examples/custom_controller.py) from its scenario file, as a user runs it."""
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "magdrake.cli", "run", "examples/capsule_em_hover_custom.yaml",
                           "--out", str(out), "--no-report", "--quiet"], cwd=ROOT, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "ok"
    assert m["robots"]["capsule"]["position_rms_m"] < 1e-3  # levitated within a millimetre
    written = parse_scenario_text((out / "scenario.yaml").read_text(), "scenario.yaml")
    assert written.controller.factory == "examples/custom_controller.py:make"

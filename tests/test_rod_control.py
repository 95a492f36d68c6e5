"""Continuum-robot control: command files, devices, insertion drive, steering, allocation, metrics.

References are independent of the code under test: the end-moment elastica solved here with
brentq, hand-computed ramps, geometry computed in the test from the logged columns, and exact
byte equality of the result files of a recorded and a replayed run.
"""
import filecmp
import math

import numpy as np
import pandas as pd
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource
from scipy.optimize import brentq

from magdrake.runner import run_scenario
from magdrake.scenario_io import ScenarioError, parse_scenario_text
from magdrake.systems import rod as rcs

EI_CATHETER = 120e6 * math.pi / 64 * ((1.5e-3) ** 4 - (1.0e-3) ** 4)  # N m^2, Table I tube

# A 100 mm catheter in ideal (uniform-field, linear-gradient) Helmholtz-Maxwell pairs, no gravity.
BASE = """
name: rod_test
simulation: {{duration: {duration}, control_rate: {rate}, log_rate: 50.0, gravity: [0, 0, 0]}}
plant_config: {{time_step: 0.002}}
robots:
- !ContinuumRobot
  name: cath
  length: 0.1
  n_segments: 10
  tip_magnet_moment: 0.025
  entry_pose: {{position: [-0.1, 0, 0]}}
actuators:
- !HelmholtzMaxwellCoils
  name: hm
  helmholtz_constants: [1.0e-3, 1.0e-3, 1.0e-3]
  maxwell_constants: [1.0e-2, 1.0e-2, 1.0e-2]
  ideal_pairs: true
rod_control:
{rod_control}
"""


def scenario(rod_control: str, duration=1.0, rate=50.0, overrides=()):
    return parse_scenario_text(BASE.format(duration=duration, rate=rate, rod_control=rod_control), "test",
                               list(overrides))


def replay_block(path, extra=""):
    return (f"  kind: teleoperation\n  input: replay\n  replay_file: {path}\n  steering: field\n"
            f"  field_magnitude: 2.0e-3\n  force: zero\n{extra}")


# ------------------------------------------------------------------------------------------------
# Command files
# ------------------------------------------------------------------------------------------------
def test_command_file_round_trip_is_exact(tmp_path):
    rng = np.random.default_rng(3)
    t = np.concatenate([[0.0], np.cumsum(rng.uniform(1e-3, 0.1, 20))])
    u = rng.normal(size=(21, 4))
    path = tmp_path / "c.csv"
    rcs.write_command_file(path, t, u, "position", "heading")
    table = rcs.read_command_file(path)
    assert table.insertion_mode == "position" and table.direction_kind == "heading"
    assert np.array_equal(table.times, t)  # bit for bit
    assert np.array_equal(table.insertion, u[:, 0]) and np.array_equal(table.directions, u[:, 1:])


@pytest.mark.parametrize("text, words", [
    ("time,insertion_m_per_s,field_x,field_y,field_z\n0,0,1,0,0\n", "header"),
    ("time_s,insertion_m_per_s,field_x,field_y\n0,0,1,0\n", "header"),
    ("time_s,insertion_m_per_s,field_x,field_y,field_z\n", "no command rows"),
    ("time_s,insertion_m_per_s,field_x,field_y,field_z\n0.1,0,1,0,0\n", "time_s = 0"),
    ("time_s,insertion_m_per_s,field_x,field_y,field_z\n0,0,1,0,0\n0.2,0,1,0,0\n0.2,0,0,1,0\n", "increase"),
    ("time_s,insertion_m_per_s,field_x,field_y,field_z\n0,0,0,0,0\n", "non-zero"),
    ("time_s,insertion_m_per_s,field_x,field_y,field_z\n0,nan,1,0,0\n", "finite"),
    ("time_s,insertion_m_per_s,field_x,field_y,field_z\n0,a,1,0,0\n", "numbers"),
    ("time_s,insertion_m_per_s,field_x,field_y,field_z\n0,0,1,0\n", "5 values"),
])
def test_command_file_errors_name_the_problem(tmp_path, text, words):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(rcs.CommandFileError, match=words):
        rcs.read_command_file(path)


def test_zero_order_hold_between_rows(tmp_path):
    path = tmp_path / "c.csv"
    rcs.write_command_file(path, [0.0, 0.5, 1.25], [[0.01, 1, 0, 0], [0.0, 0, 1, 0], [-0.02, 0, 0, 1]])
    table = rcs.read_command_file(path)
    assert table.at(0.0).tolist() == [0.01, 1, 0, 0]
    assert table.at(0.4999).tolist() == [0.01, 1, 0, 0]
    assert table.at(0.5).tolist() == [0.0, 0, 1, 0]
    assert table.at(7.0).tolist() == [-0.02, 0, 0, 1]


# ------------------------------------------------------------------------------------------------
# Insertion drive (hand-computed ramps)
# ------------------------------------------------------------------------------------------------
def _rod_plant():
    from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig

    from magdrake.models.rod import RodParameters
    from magdrake.plant.continuum_robot import add_continuum_robot

    b = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=1e-3, discrete_contact_approximation="sap"), b)
    h = add_continuum_robot(plant, RodParameters(0.1, 1.5e-3, 1e-3, 120e6, 1100.0, n_segments=3), collision=False,
                            visual=False)
    plant.Finalize()
    return plant, h


@pytest.mark.parametrize("mode, u, q_end, v_ramp", [
    ("velocity", 0.03, 0.010 + 0.02 * 0.5, 0.02),   # speed clipped to v_max = 0.02
    ("velocity", -0.01, 0.005, -0.01),              # retraction stops at q_min = 0.005
    ("position", 0.013, 0.013, 0.02),               # position reached at v_max, then held
    ("position", 0.5, 0.02, 0.02),                  # position clipped to q_max = 0.02
])
def test_insertion_drive_ramps_and_limits(mode, u, q_end, v_ramp):
    plant, h = _rod_plant()
    b = DiagramBuilder()
    cmd = b.AddSystem(ConstantVectorSource(np.array([u, 1.0, 0.0, 0.0])))
    T = 0.1
    drive = b.AddSystem(rcs.InsertionDrive(plant, h, period=T, offset=0.0, mode=mode, max_speed=0.02, q_min=0.005,
                                           q_max=0.02 if mode == "position" else 1.0, q0=0.010))
    b.Connect(cmd.get_output_port(), drive.GetInputPort("command"))
    diagram = b.Build()
    sim = Simulator(diagram)
    ctx = drive.GetMyContextFromRoot(sim.get_mutable_context())
    iq = h.actuators.index(next(a for a in h.actuators if a.joint().index() == h.insertion_joint.index()))
    n = len(h.actuators)
    sim.AdvanceTo(0.05)  # mid-ramp of the first period
    x = drive.get_output_port().Eval(ctx)
    q_mid = 0.010 + 0.5 * float(np.clip(v_ramp * T, 0.005 - 0.010, 1.0))
    if mode == "position":
        q_mid = 0.010 + 0.5 * min(0.02 * T, min(u, 0.02) - 0.010)
    assert x[iq] == pytest.approx(q_mid, abs=1e-12)
    assert np.count_nonzero(np.delete(x, [iq, n + iq])) == 0  # elastic joints: straight rest shape
    sim.AdvanceTo(0.5 - 1e-9)
    assert drive.get_output_port().Eval(ctx)[iq] == pytest.approx(q_end, abs=1e-9)


# ------------------------------------------------------------------------------------------------
# Keyboard (Meshcat controls)
# ------------------------------------------------------------------------------------------------
class FakeMeshcat:
    """Offers the four Meshcat calls the keyboard device uses."""

    def __init__(self):
        self.buttons, self.sliders = {}, {}

    def AddButton(self, name, keycode=""):
        self.buttons[name] = [0, keycode]

    def GetButtonClicks(self, name):
        return self.buttons[name][0]

    def AddSlider(self, name, min, max, step, value, decrement_keycode="", increment_keycode=""):
        self.sliders[name] = [value, (decrement_keycode, increment_keycode)]
        return value

    def GetSliderValue(self, name):
        return self.sliders[name][0]


def test_keyboard_device_commands_and_records(tmp_path):
    mc = FakeMeshcat()
    axis, basis = np.array([1.0, 0, 0]), (np.array([0, 1.0, 0]), np.array([0, 0, 1.0]))
    b = DiagramBuilder()
    kb = b.AddSystem(rcs.KeyboardCommandSource(mc, 0.1, axis, basis, speed=0.01, max_speed=0.05))
    rec = b.AddSystem(rcs.CommandRecorder.for_device(kb, tmp_path / "commands.csv"))
    b.Connect(kb.get_output_port(), rec.get_input_port())
    sim = Simulator(b.Build())
    ctx = kb.GetMyContextFromRoot(sim.get_mutable_context())
    assert mc.buttons["Advance (W)"][1] == "KeyW" and mc.sliders["Bend angle (deg)"][1] == ("KeyA", "KeyD")
    sim.AdvanceTo(0.05)
    assert kb.get_output_port().Eval(ctx).tolist() == [0.0, 1.0, 0.0, 0.0]
    mc.buttons["Advance (W)"][0] += 1
    mc.sliders["Bend angle (deg)"][0] = 30.0
    mc.sliders["Bend plane (deg)"][0] = 90.0
    sim.AdvanceTo(0.15)
    u = kb.get_output_port().Eval(ctx)
    assert u[0] == pytest.approx(0.01)
    assert u[1:] == pytest.approx([math.cos(math.radians(30)), 0.0, math.sin(math.radians(30))], abs=1e-15)
    mc.buttons["Retract (S)"][0] += 1
    mc.sliders["Insertion speed (mm/s)"][0] = 20.0
    sim.AdvanceTo(0.25)
    assert kb.get_output_port().Eval(ctx)[0] == pytest.approx(-0.02)
    mc.buttons["Stop (X)"][0] += 1
    sim.AdvanceTo(0.35)
    assert kb.get_output_port().Eval(ctx)[0] == 0.0
    rec.finish_run(rec.GetMyMutableContextFromRoot(sim.get_mutable_context()))  # the last tick's command
    times, commands = rec.rows(rec.GetMyContextFromRoot(sim.get_context()))  # the rows are Context state
    rec.close()
    table = rcs.read_command_file(tmp_path / "commands.csv")
    assert table.times == pytest.approx([0.0, 0.1, 0.2, 0.3], abs=1e-15)  # one row per change, at the ticks
    assert table.insertion.tolist() == [0.0, 0.01, -0.02, 0.0]
    assert np.array_equal(times, table.times) and np.array_equal(commands[:, 0], table.insertion)


def test_keyboard_controls_in_a_real_meshcat():
    msgpack = pytest.importorskip("msgpack")
    from pydrake.geometry import Meshcat, MeshcatParams

    mc = Meshcat(MeshcatParams(host="127.0.0.1"))  # loopback: Drake's default is every interface
    rcs.KeyboardCommandSource(mc, 0.1, [1, 0, 0], None, speed=0.01, max_speed=0.05)
    assert {"Advance (W)", "Stop (X)", "Retract (S)"} <= set(mc.GetButtonNames())
    assert {"Insertion speed (mm/s)", "Bend angle (deg)", "Bend plane (deg)"} <= set(mc.GetSliderNames())
    mc._InjectWebsocketMessage(message=msgpack.packb({"type": "button", "name": "Advance (W)"}))
    assert mc.GetButtonClicks("Advance (W)") == 1


def test_keyboard_needs_a_meshcat(tmp_path):
    from magdrake.builders import build_simulation

    s = scenario("  kind: teleoperation\n  input: keyboard\n")
    with pytest.raises(ValueError, match="Meshcat"):
        build_simulation(s, tmp_path)


# ------------------------------------------------------------------------------------------------
# Open-loop field mode against the end-moment elastica
# ------------------------------------------------------------------------------------------------
def test_open_loop_field_bends_the_tip_to_the_elastica_angle(tmp_path):
    B = 2.0e-3
    cmd = tmp_path / "c.csv"
    rcs.write_command_file(cmd, [0.0], [[0.0, 0.0, 1.0, 0.0]])  # field normal to the rod
    m = run_scenario(scenario(replay_block(cmd), duration=2.0), tmp_path / "run")
    assert m["status"] == "ok"
    df = pd.read_csv(tmp_path / "run" / "timeseries.csv")
    # Free rod clamped at its base, pure end moment m x B: theta = (m B L / EI) sin(90 deg - theta).
    lam = 0.025 * B * 0.1 / EI_CATHETER
    theta = brentq(lambda t: t - lam * math.cos(t), 0.0, math.pi / 2)
    assert df["cath.bending_deg"].iloc[-1] == pytest.approx(math.degrees(theta), rel=5e-4)
    assert m["robots"]["cath"]["final_bending_deg"] == pytest.approx(df["cath.bending_deg"].iloc[-1], rel=1e-9)
    late = df[df.time_s > 0.5]
    Bv = late[[f"cath.tip_magnet.field_{c}_T" for c in "xyz"]].values
    assert np.linalg.norm(Bv, axis=1) == pytest.approx(B, rel=1e-9)       # the commanded magnitude ...
    assert Bv / B == pytest.approx(np.tile([0, 1, 0], (len(Bv), 1)), abs=1e-9)  # ... and direction
    F = late[[f"cath.tip_magnet.force_{c}_N" for c in "xyz"]].values
    assert np.abs(F).max() < 1e-12                                         # force driven to zero
    h = late[[f"cath.tip_heading_{c}" for c in "xyz"]].values
    dev = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", h, Bv) / B, -1, 1)))
    assert late["cath.deviation_deg"].values == pytest.approx(dev, abs=1e-6)
    assert m["robots"]["cath"]["max_deviation_deg"] == pytest.approx(df["cath.deviation_deg"].max())


# ------------------------------------------------------------------------------------------------
# Exact replay
# ------------------------------------------------------------------------------------------------
def test_replaying_the_recorded_commands_reproduces_the_run_exactly(tmp_path):
    # Rows at times that are not control ticks: the device samples them at its ticks.
    cmd = tmp_path / "in.csv"
    rcs.write_command_file(cmd, [0.0, 0.137, 0.33, 0.61],
                           [[0.02, 0, 1, 0], [0.02, 0, 1, 1], [-0.01, 1, -1, 0], [0.0, 0.3, 0.2, -1]])
    extra = "  max_insertion: 0.05\n"
    a = run_scenario(scenario(replay_block(cmd, extra), duration=0.8), tmp_path / "a")
    rec = tmp_path / "a" / "commands.csv"
    table = rcs.read_command_file(rec)
    assert np.all(np.isclose(table.times / 0.02, np.round(table.times / 0.02)))  # control ticks (50 Hz)
    b = run_scenario(scenario(replay_block(rec, extra), duration=0.8), tmp_path / "b")
    c = run_scenario(scenario(replay_block(rec, extra), duration=0.8), tmp_path / "c")
    assert a["status"] == b["status"] == "ok"
    for run in ("b", "c"):
        assert filecmp.cmp(tmp_path / "a" / "timeseries.csv", tmp_path / run / "timeseries.csv", shallow=False)
        assert filecmp.cmp(rec, tmp_path / run / "commands.csv", shallow=False)
    df = pd.read_csv(tmp_path / "a" / "timeseries.csv")
    # Advance at 0.02 m/s over the 17 ticks t_k < 0.33 s (T = 0.02 s), then retract (hand count).
    assert df["cath.insertion_m"].max() == pytest.approx(17 * 0.02 * 0.02, abs=1e-4)


def test_keyboard_run_replays_exactly_headless(tmp_path):
    from pydrake.geometry import Meshcat, MeshcatParams

    class ScriptedMeshcat(Meshcat):
        """A real Meshcat (visualisation included) whose user pressed W at 0.1 s and set 40 deg."""

        def __init__(self):
            super().__init__(MeshcatParams(host="127.0.0.1"))  # loopback only
            self.time = 0.0

        def GetButtonClicks(self, name):
            return super().GetButtonClicks(name) + int(name == "Advance (W)" and self.time >= 0.1)

        def GetSliderValue(self, name):
            return 40.0 if name == "Bend angle (deg)" and self.time >= 0.1 else super().GetSliderValue(name)

    mc = ScriptedMeshcat()
    s = scenario("  kind: teleoperation\n  input: keyboard\n  steering: field\n  field_magnitude: 2.0e-3\n"
                 "  force: zero\n  insertion_speed: 0.01\n", duration=0.6)
    m = run_scenario(s, tmp_path / "kb", meshcat=mc,
                     progress=lambda t, *_: setattr(mc, "time", t))
    assert m["status"] == "ok"
    table = rcs.read_command_file(tmp_path / "kb" / "commands.csv")
    assert table.insertion.tolist() == [0.0, 0.01]
    assert math.degrees(math.acos(table.directions[1] @ [1, 0, 0])) == pytest.approx(40.0)
    r = run_scenario(scenario(replay_block(tmp_path / "kb" / "commands.csv"), duration=0.6), tmp_path / "rp")
    assert r["status"] == "ok"
    assert filecmp.cmp(tmp_path / "kb" / "timeseries.csv", tmp_path / "rp" / "timeseries.csv", shallow=False)


# ------------------------------------------------------------------------------------------------
# Autonomous path following and lateral control
# ------------------------------------------------------------------------------------------------
AUTO = """  kind: autonomous
  steering: heading
  path: waypoints
  waypoints: [[0, 0, 0], [0.02, 0, 0], [0.04, 0.004, 0], [0.06, 0.012, 0]]
  insertion_speed: 0.02
  introducer_length: 0.02
  kp: 5.0e-4
  ki: 2.0e-3
"""


def test_autonomous_mode_follows_the_path_tangent(tmp_path):
    m = run_scenario(scenario(AUTO, duration=3.6, rate=100.0), tmp_path / "auto")
    assert m["status"] == "ok"
    r = m["robots"]["cath"]
    assert r["allocation_mode"] == "torque" and r["path_completed"]
    df = pd.read_csv(tmp_path / "auto" / "timeseries.csv")
    # The desired heading is the path tangent at the tip's arc length (= insertion here).
    from magdrake.models.trajectory import PathTrajectory

    path = PathTrajectory(np.array([[0, 0, 0], [0.02, 0, 0], [0.04, 0.004, 0], [0.06, 0.012, 0]]), None, 0.02, 0.0,
                          3, "path_tangent")
    # Logged desired heading = tangent at the arc length the follower saw one tick earlier.
    s_prev = np.clip(df["cath.insertion_m"].values - 0.02 * 0.01, 0.0, path.total_length)
    tan = path.tangent_at_arclength(s_prev)
    d = df[[f"cath.desired_heading_{c}" for c in "xyz"]].values
    assert rcs.angle_deg(d[5:], tan[5:]).max() < 0.5
    h = df[[f"cath.tip_heading_{c}" for c in "xyz"]].values
    err = rcs.angle_deg(h, d)
    assert r["heading_error_rms_deg"] == pytest.approx(float(np.sqrt(np.mean(err**2))))
    assert r["heading_error_rms_deg"] < 4.0 and err[-1] < 2.0
    assert rcs.angle_deg(h[-1], path.tangent_at_arclength(path.total_length)[0])[0] < 2.0
    # Heading control alone does not place the tip on the path: the tip moment bends the whole
    # free length, so the tip drifts off the straight-then-curved path by a few mm.
    assert 1e-3 < r["lateral_error_max_m"] < 8e-3


COIL = "  - {{name: c{k}, center: {c}, axis: {a}, radius: 0.05, turns: 100}}\n"
EIGHT = [([-0.17, 0.30, 1.15], [1, 0, 0]), ([0.17, 0.30, 1.15], [-1, 0, 0]), ([0, 0.13, 1.15], [0, 1, 0]),
         ([0, 0.47, 1.15], [0, -1, 0]), ([0.1012, 0.4012, 1.2034], [-0.6247, -0.6247, -0.4685]),
         ([-0.1012, 0.4012, 1.2034], [0.6247, -0.6247, -0.4685]),
         ([-0.1012, 0.1988, 1.2034], [0.6247, 0.6247, -0.4685]),
         ([0.1012, 0.1988, 1.2034], [-0.6247, 0.6247, -0.4685])]


def _coil_scenario(coils):
    text = BASE.format(duration=1.0, rate=100.0, rod_control=AUTO + "  force: lateral\n")
    text = text.replace("entry_pose: {position: [-0.1, 0, 0]}", "entry_pose: {position: [-0.12, 0.3, 0.97]}")
    text = text.replace("waypoints: [[0, 0, 0], [0.02, 0, 0], [0.04, 0.004, 0], [0.06, 0.012, 0]]",
                        "waypoints: [[-0.02, 0.3, 0.97], [0.0, 0.3, 0.97], [0.02, 0.302, 0.97]]")
    hm = text[text.index("- !HelmholtzMaxwellCoils"):text.index("rod_control:")]
    arr = "- !ElectromagnetArray\n  name: coils\n  coils:\n" + "".join(
        COIL.format(k=k, c=c, a=a) for k, (c, a) in enumerate(coils))
    return parse_scenario_text(text.replace(hm, arr), "coils")


def test_lateral_control_reports_the_actuation_rank(tmp_path):
    from magdrake.builders import build_simulation

    three = build_simulation(_coil_scenario([EIGHT[i] for i in (4, 5, 6)]), tmp_path)
    rank = [e for e in three.events.events if e.kind == "actuation_rank"]
    assert len(rank) == 1 and "rank 3 < 5" in rank[0].detail
    assert three.handles["rods"].mode == "torque"  # falls back to orientation control
    eight = build_simulation(_coil_scenario(EIGHT), tmp_path)
    assert not [e for e in eight.events.events if e.kind == "actuation_rank"]
    assert eight.handles["rods"].mode == "torque_force"


def test_lateral_force_target_points_at_the_path():
    from magdrake.models.trajectory import PathTrajectory

    class NullBackend:
        kind = "coils"

        def initial(self):
            return {}

        def declare_outputs(self, system, state):
            pass

    path = PathTrajectory(np.array([[0, 0, 0], [0.1, 0, 0]]), None, 0.01, 0.0, 1, "path_tangent")
    ctrl = rcs.RodController(NullBackend(), period=0.01, offset=0.0, steering="heading", force="lateral",
                             field_magnitude=1e-3, initial_direction=[1, 0, 0], lateral_gains=(0.5, 0.0, 0.0),
                             max_force=1.0, path=path)
    state = ctrl.CreateDefaultContext().get_abstract_state(0).get_value()
    x = np.zeros(rcs.TIP_STATE_SIZE)
    x[0:3] = [0.05, 0.003, -0.004]            # tip off the path
    x[3:6] = [1, 0, 0]
    x[10:13] = [0.025, 0, 0]
    d, y = ctrl.targets_for(state, np.array([0.0, 1, 0, 0]), x)
    assert y[3:] == pytest.approx(0.5 * np.array([0.0, -0.003, 0.004]), abs=1e-9)  # kp * (c - p), normal part
    assert y[:3] == pytest.approx(np.zeros(3), abs=1e-15)  # heading already on target: no torque


# ------------------------------------------------------------------------------------------------
# Arm-held magnet in open-loop field mode (validation I setup)
# ------------------------------------------------------------------------------------------------
def test_arm_magnet_sets_the_field_at_the_tip(tmp_path):
    from magdrake.scenario_io import load_scenario

    m = run_scenario(load_scenario("validation1_phantom", ["simulation.duration=1.0"]), tmp_path / "v1")
    assert m["status"] == "ok"
    df = pd.read_csv(tmp_path / "v1" / "timeseries.csv")
    B = df[[f"catheter.tip_magnet.field_{c}_T" for c in "xyz"]].values
    d = df[[f"catheter.cmd_dir_{c}" for c in "xyz"]].values
    F = np.linalg.norm(df[[f"catheter.tip_magnet.force_{c}_N" for c in "xyz"]].values, axis=1)
    # The first command turns the field by ~35 deg; the arm (joint steps <= 1 rad/s) follows in
    # ~0.7 s.  Then: 29 G within 5 %, in the commanded direction within 2 deg.
    late = df.time_s.values >= 0.7
    assert np.linalg.norm(B[late], axis=1) == pytest.approx(2.9e-3, rel=0.05)
    assert rcs.angle_deg(B[late], d[late]).max() < 2.0
    assert F[late].max() < F[0]  # the force rows lower the force (it cannot vanish here)
    assert m["robots"]["catheter"]["allocation_mode"] == "field_force"


# ------------------------------------------------------------------------------------------------
# Metrics
# ------------------------------------------------------------------------------------------------
def test_targets_reached_and_when():
    from types import SimpleNamespace

    from magdrake.builders.rods import RodSetup, RodWiring, rod_metrics

    cols = ["time_s"] + [f"r.{c}" for c in ("tip_x_m", "tip_y_m", "tip_z_m", "tip_heading_x", "tip_heading_y",
                                             "tip_heading_z", "desired_heading_x", "desired_heading_y",
                                             "desired_heading_z", "tip_field_T", "deviation_deg", "bending_deg",
                                             "insertion_m")]
    t = np.linspace(0, 1, 11)
    tip = np.stack([t * 0.1, np.zeros_like(t), np.zeros_like(t)], axis=1)  # 0.1 m/s along x
    head = np.tile([1.0, 0, 0], (11, 1))
    data = np.column_stack([t, tip, head, head, np.full(11, 1e-3), np.linspace(0, 50, 11), np.linspace(0, 20, 11),
                            t * 0.1])
    wiring = RodWiring(setup=RodSetup({"r": None}, {}, []), controlled="r", target_radius=0.01,
                       targets={"near": (np.array([0.05, 0.005, 0.0]), 55.0), "far": (np.array([0.0, 0.2, 0.0]), None)},
                       magnet_names={"r": None})
    out = rod_metrics(SimpleNamespace(handles={"rods": wiring}), data, cols)["r"]
    assert out["max_bending_deg"] == 20.0 and out["max_deviation_deg"] == 50.0
    near = out["targets"]["near"]
    # |tip - target| = hypot(0.1 t - 0.05, 0.005) <= 0.01 first at the logged t = 0.5.
    assert near["reached"] and near["time_s"] == pytest.approx(0.5) and near["min_distance_m"] == pytest.approx(0.005)
    assert near["required_deflection_deg"] == 55.0
    assert not out["targets"]["far"]["reached"] and out["targets"]["far"]["time_s"] is None
    assert out["targets_reached"] == ["near"] and out["n_targets_reached"] == 1


# ------------------------------------------------------------------------------------------------
# Load-time validation
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("overrides, words", [
    (["rod_control.kind=joystick"], "rod_control.kind: must be one of"),
    (["rod_control.input=mouse"], "rod_control.input: must be one of"),
    (["rod_control.replay_file=/nonexistent/c.csv"], "command file not found"),
    (["rod_control.steering=heading"], "direction columns are field"),
    (["rod_control.field_magnitude=0"], "rod_control.field_magnitude: must be > 0"),
    (["rod_control.initial_direction=[0, 0, 0]"], "initial_direction: expected a non-zero"),
    (["rod_control.min_insertion=0.1", "rod_control.max_insertion=0.05"], "max_insertion: must be >"),
    (["rod_control.force=lateral"], "force: lateral position control needs a path"),
    (["rod_control.kind=autonomous", "rod_control.steering=field"], "autonomous mode steers the tip heading"),
    (["rod_control.kind=autonomous", "rod_control.steering=heading", "rod_control.path=waypoints"],
     "waypoints: path 'waypoints' needs at least 2"),
    (["robots[0].inner_diameter=0.002"], "inner_diameter: must be < outer_diameter"),
    (["robots[0].n_segments=1"], "n_segments: must be >= 2"),
    (["robots[0].youngs_modulus=0"], "youngs_modulus: must be > 0"),
    (["robots[0].outer_diameter=-1e-3"], "outer_diameter: must be > 0"),
])
def test_bad_rod_inputs_are_rejected_at_load_time(tmp_path, overrides, words):
    cmd = tmp_path / "c.csv"
    rcs.write_command_file(cmd, [0.0], [[0.0, 1.0, 0.0, 0.0]])
    with pytest.raises(ScenarioError, match=words):
        scenario(replay_block(cmd), overrides=overrides)


def test_bundled_rod_scenarios_and_command_files_load():
    from magdrake.scenario_io import load_scenario

    for name in ("validation1_phantom", "case1_bronchoscopy_basic", "case1_bronchoscopy_design1",
                 "case1_bronchoscopy_design2"):
        s = load_scenario(name)
        table = rcs.read_command_file(rcs.resolve_command_file(s.rod_control.replay_file))
        assert table.direction_kind == s.rod_control.steering == "field"
        assert table.end_time < s.simulation.duration


def test_arm_torque_is_realised_as_a_stable_field():
    class NullBackend:
        kind = "arms"

        def initial(self):
            return {}

        def declare_outputs(self, system, state):
            pass

    B = 2.0e-3
    ctrl = rcs.RodController(NullBackend(), period=0.01, offset=0.0, steering="heading", force="none",
                             field_magnitude=B, initial_direction=[1, 0, 0], torque_as_field=True)
    assert ctrl.mode == "field"
    rng = np.random.default_rng(7)
    for _ in range(20):
        m = rng.normal(size=3)
        m *= 0.025 / np.linalg.norm(m)
        tau = np.cross(m, rng.normal(size=3))
        tau *= rng.uniform(0.05, 0.95) * 0.025 * B / np.linalg.norm(tau)  # reachable: |tau| < |m| B
        b = ctrl.field_for_torque(tau, m)
        assert np.linalg.norm(b) == pytest.approx(B, rel=1e-12)
        assert np.cross(m, b) == pytest.approx(tau, rel=1e-9, abs=1e-18)
        assert b @ m > 0  # the stable side: deviation below 90 deg
    big = ctrl.field_for_torque(np.array([0.0, 0.0, 1.0]), np.array([0.025, 0.0, 0.0]))
    assert big == pytest.approx([0.0, B, 0.0], abs=1e-15)  # saturated at 90 deg: maximum torque


def test_centerline_path_to_a_target_runs_forward_from_the_entry():
    from pydrake.math import RigidTransform

    from magdrake.models.anatomy.anatomy_files import load_bundled_anatomy
    from magdrake.builders.rods import centerline_to_target

    a = load_bundled_anatomy("bronchial_tree")
    X = RigidTransform([0.1, 0.2, 0.3])
    branch_points = np.vstack([b.points for b in a.branches]) + [0.1, 0.2, 0.3]
    for name, t in a.targets.items():
        P = centerline_to_target(a, name, X)
        assert P[0] == pytest.approx(a.entry_points["trachea"].position + [0.1, 0.2, 0.3])
        assert P[-1] == pytest.approx(t.position + [0.1, 0.2, 0.3])
        d = np.diff(P, axis=0)
        assert np.all(np.linalg.norm(d, axis=1) > 0)
        u = d / np.linalg.norm(d, axis=1)[:, None]
        assert np.all(np.einsum("ij,ij->i", u[1:], u[:-1]) > 0)  # no step backwards
        for p in P[:-1]:  # every interior point is a centerline point
            assert np.min(np.linalg.norm(branch_points - p, axis=1)) < 1e-12
        # Its length: trachea + branch chain lengths up to the target (table in procedural.py).
        assert np.linalg.norm(d, axis=1).sum() > 0.11

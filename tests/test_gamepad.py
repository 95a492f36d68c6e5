"""Gamepad teleoperation of a continuum robot through Meshcat.

The mapping from a gamepad state to the command is checked case by case against the stated rule;
then a gamepad state is injected into a real Meshcat as the browser sends it (the websocket's
msgpack message ``{"type": "gamepad", "gamepad": {index, button_values, axes}}``, handled by
Drake's own message handler) and the device, in a Simulator, outputs the command of the closed
form d = cos(b) e0 + sin(b) (cos(p) e1 + sin(p) e2).
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from magdrake.systems import rod as rcs
from magdrake.systems.rod.gamepad import GamepadCommandSource, gamepad_command

KW = dict(max_speed=0.05, max_bend_deg=90.0, deadzone=0.1)


@pytest.mark.parametrize("axes, buttons, expected", [
    ((), (), (0.0, 0.0, 0.0)),                                  # no axes: centred
    ((0, 0, 0, 0), (0,) * 17, (0.0, 0.0, 0.0)),
    ((0, -1, 0, 0), (), (0.05, 0.0, 0.0)),                      # left stick pushed away: advance at full speed
    ((0, 1, 0, 0), (), (-0.05, 0.0, 0.0)),                      # pulled: retract
    ((0, -0.55, 0, 0), (), (0.025, 0.0, 0.0)),                  # half-way past the deadzone: half speed
    ((0, -0.08, 0.05, 0.05), (), (0.0, 0.0, 0.0)),              # inside the deadzones
    ((0, 0, 1, 0), (), (0.0, 90.0, 0.0)),                       # right stick right: full bend towards e1
    ((0, 0, 0, -1), (), (0.0, 90.0, 90.0)),                     # up: towards e2
    ((0, 0, -0.55, 0), (), (0.0, 45.0, 180.0)),                 # half left: half the bend, towards -e1
    ((0, -1, 0.6, 0.8), (0, 1), (0.0, 90.0, -53.13010235415598)),  # B held: stopped, still bent
    ((float("nan"), -1, 0, 0), (), (0.05, 0.0, 0.0)),           # a NaN axis counts as centred
])
def test_gamepad_mapping(axes, buttons, expected):
    assert gamepad_command(axes, buttons, **KW) == pytest.approx(expected, abs=1e-12)


def test_gamepad_mapping_refuses_bad_settings():
    with pytest.raises(ValueError, match="deadzone"):
        gamepad_command((), (), max_speed=0.05, max_bend_deg=90, deadzone=1.0)
    with pytest.raises(ValueError, match="max_speed"):
        GamepadCommandSource(None, 0.1, [1, 0, 0], None, max_speed=0.0)


def _inject(meshcat, axes, buttons):
    import msgpack

    msg = {"type": "gamepad", "name": "", "gamepad": {"index": 0, "button_values": list(buttons), "axes": list(axes)}}
    meshcat._InjectWebsocketMessage(message=msgpack.packb(msg))


def test_gamepad_device_in_a_real_meshcat():
    pytest.importorskip("msgpack")
    from magdrake.systems.visualization import open_meshcat

    mc = open_meshcat(port=0)
    axis = np.array([1.0, 0.0, 0.0])
    e1, e2 = np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])
    b = DiagramBuilder()
    pad = b.AddSystem(GamepadCommandSource(mc, 0.1, axis, (e1, e2), max_speed=0.04, max_bend_deg=60.0))
    sim = Simulator(b.Build())
    ctx = pad.GetMyContextFromRoot(sim.get_mutable_context())
    assert mc.GetGamepad().index is None
    sim.AdvanceTo(0.05)  # no gamepad yet: stopped, straight
    assert pad.get_output_port().Eval(ctx).tolist() == [0.0, 1.0, 0.0, 0.0]
    _inject(mc, [0.0, -1.0, 0.0, -0.55], [0.0] * 17)  # advance, right stick half up
    assert mc.GetGamepad().index == 0
    sim.AdvanceTo(0.15)
    u = pad.get_output_port().Eval(ctx)
    bend, plane = math.radians(30.0), math.radians(90.0)
    d = math.cos(bend) * axis + math.sin(bend) * (math.cos(plane) * e1 + math.sin(plane) * e2)
    assert u[0] == pytest.approx(0.04) and u[1:] == pytest.approx(d, abs=1e-12)
    _inject(mc, [0.0, -1.0, 0.0, -0.55], [0.0, 1.0] + [0.0] * 15)  # B: stop, the bend kept
    sim.AdvanceTo(0.25)
    u = pad.get_output_port().Eval(ctx)
    assert u[0] == 0.0 and u[1:] == pytest.approx(d, abs=1e-12)
    # The device state is Context state: a reset context starts straight again.
    sim.get_mutable_context().SetTimeStateAndParametersFrom(sim.get_system().CreateDefaultContext())
    assert pad.get_output_port().Eval(pad.GetMyContextFromRoot(sim.get_context())).tolist() == [0.0, 1.0, 0.0, 0.0]


@pytest.mark.slow  # a full phantom build (~15 s loaded); the device and its mapping are tested above
def test_rod_scenario_builds_with_a_gamepad(tmp_path):
    """``rod_control.input: gamepad`` gives the rod a GamepadCommandSource (reading the Meshcat)."""
    from magdrake.builders import build_simulation
    from magdrake.scenario_io import load_scenario
    from magdrake.systems.visualization import open_meshcat

    s = load_scenario("validation1_phantom", ["rod_control.kind=teleoperation", "rod_control.input=gamepad",
                                              "simulation.duration=0.1"])
    sim = build_simulation(s, None, meshcat=open_meshcat(port=0))
    assert isinstance(sim.handles["rods"].source, rcs.GamepadCommandSource)

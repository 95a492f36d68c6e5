"""Scenario loading: typed load, path-aware errors, overrides, round trip."""
import textwrap

import pytest

from magdrake import scenario as sc
from magdrake.scenario_io import (ScenarioError, bundled_scenarios, load_scenario, parse_scenario_text,
                                  scenario_to_yaml)

BASE = textwrap.dedent("""
    name: t
    simulation: {duration: 0.2, time_step: 0.001}
    robots:
    - !CapsuleRobot {name: cap, mass: 0.005}
    actuators:
    - !FixedPermanentMagnet {name: pm, position: [0.2, 0, 0], moment: [1, 0, 0]}
""")


def _err(text, overrides=()):
    with pytest.raises(ScenarioError) as info:
        parse_scenario_text(text, "file.yaml", overrides)
    return str(info.value)


def test_typed_load():
    s = parse_scenario_text(BASE, "file.yaml")
    assert isinstance(s.robots[0], sc.CapsuleRobot)
    assert s.robots[0].mass == 0.005
    assert isinstance(s.actuators[0], sc.FixedPermanentMagnet)
    assert s.actuators[0].moment == [1.0, 0.0, 0.0]
    assert s.simulation.duration == 0.2


def test_unknown_key_names_path_file_and_suggestion():
    msg = _err(BASE.replace("mass: 0.005", "mas: 0.005"))
    assert "file.yaml" in msg and "robots[0].mas" in msg and "did you mean 'mass'" in msg


def test_wrong_type_names_path():
    msg = _err(BASE.replace("duration: 0.2", "duration: fast"))
    assert "simulation.duration" in msg and "expected a number" in msg and "'fast'" in msg


def test_out_of_range_names_path_and_bound():
    msg = _err(BASE.replace("mass: 0.005", "mass: -1"))
    assert "robots[0].mass" in msg and "> 0.0 kg" in msg and "-1" in msg


def test_unknown_tag():
    msg = _err(BASE.replace("!CapsuleRobot", "!CapsulRobot"))
    assert "robots[0]" in msg and "!CapsulRobot" in msg and "!CapsuleRobot" in msg


def test_choices_and_vector_length():
    msg = _err(BASE + "environment: {model: squishy}\n")
    assert "environment.model" in msg and "rigid" in msg
    msg = _err(BASE.replace("position: [0.2, 0, 0]", "position: [0.2, 0]"))
    assert "actuators[0].position" in msg and "3 values" in msg


def test_several_errors_reported_together():
    msg = _err(BASE.replace("duration: 0.2", "duration: -1").replace("mass: 0.005", "mass: 0"))
    assert "2 problems" in msg and "simulation.duration" in msg and "robots[0].mass" in msg


def test_overrides_apply_with_validation():
    s = parse_scenario_text(BASE, "f", ["simulation.duration=3", "robots[0].mass=0.01",
                                         "actuators[0].moment=[0, 0, 2]"])
    assert s.simulation.duration == 3.0 and s.robots[0].mass == 0.01 and s.actuators[0].moment == [0, 0, 2]
    assert "robots[0].mass" in _err(BASE, ["robots[0].mass=-2"])
    assert "no index 5" in _err(BASE, ["robots[5].mass=1"])
    assert "unknown field" in _err(BASE, ["simulation.durration=1"])
    assert "path.to.field=value" in _err(BASE, ["simulation.duration"])


def test_round_trip_of_resolved_scenario():
    s = parse_scenario_text(BASE, "f")
    again = parse_scenario_text(scenario_to_yaml(s), "resolved")
    assert again == s


def test_not_a_mapping_and_bad_yaml():
    assert "top level must be a mapping" in _err("- 1\n- 2\n")
    assert "not valid YAML" in _err("a: [1, 2\n")


def test_missing_file_and_unknown_bundled_name(tmp_path):
    with pytest.raises(ScenarioError, match="not found"):
        load_scenario(str(tmp_path / "nope.yaml"))
    with pytest.raises(ScenarioError, match="unknown scenario"):
        load_scenario("no_such_scenario_name")


def test_every_bundled_scenario_loads():
    names = bundled_scenarios()
    assert names, "no bundled scenarios"
    for name, desc in names.items():
        s = load_scenario(name)
        assert desc, f"bundled scenario {name} has no description"
        assert s.name == name

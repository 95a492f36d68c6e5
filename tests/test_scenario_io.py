"""Scenario loading: typed load, path-aware errors, overrides, round trip."""
import textwrap

import pytest

from magdrake import scenario as sc
from magdrake.scenario_io import (ScenarioError, bundled_scenarios, load_scenario, parse_scenario_text,
                                  scenario_to_yaml)

BASE = textwrap.dedent("""
    name: t
    simulation: {duration: 0.2}
    plant_config: {time_step: 0.001}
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
    assert "accepted range [1e-09, 10] kg" in msg and "\n" not in msg  # one problem: one line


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
    assert scenario_to_yaml(again) == scenario_to_yaml(s)  # Drake's config types have no __eq__
    drake = ("simulator_config", "plant_config", "visualization")
    assert dc.replace(again, **{k: None for k in drake}) == dc.replace(s, **{k: None for k in drake})


def test_not_a_mapping_and_bad_yaml():
    assert "top level must be a mapping" in _err("- 1\n- 2\n")
    assert "top level must be a mapping" in _err("42\n")
    assert "top level must be a mapping" in _err("just some text\n")
    msg = _err("a: [1, 2\n")
    assert "not valid YAML" in msg and "\n" not in msg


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


# ---------------------------------------------------------------------------------------------
# Hardening (issue 14): encodings, huge and hostile input, plausibility ranges, cross checks
# ---------------------------------------------------------------------------------------------
import dataclasses as dc  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import re  # noqa: E402
import time  # noqa: E402
import typing  # noqa: E402

from magdrake.scenario_io import schema as sio  # noqa: E402


def _file_err(path):
    with pytest.raises(ScenarioError) as info:
        load_scenario(str(path))
    msg = str(info.value)
    assert "\n" not in msg and "Traceback" not in msg
    return msg


def test_binary_and_utf16_files_name_the_file_and_the_encoding(tmp_path):
    binary = tmp_path / "photo.yaml"
    binary.write_bytes(b"\x91\x92\x00\xff binary")
    msg = _file_err(binary)
    assert str(binary) in msg and "not UTF-8 YAML text" in msg and "0x91" in msg
    utf16 = tmp_path / "utf16.yaml"
    utf16.write_text(BASE, encoding="utf-16")  # with a byte-order mark
    msg = _file_err(utf16)
    assert str(utf16) in msg and "UTF-16" in msg and "save it as UTF-8" in msg
    bare = tmp_path / "utf16le.yaml"
    bare.write_bytes(BASE.encode("utf-16-le"))  # no byte-order mark: NUL bytes
    msg = _file_err(bare)
    assert str(bare) in msg and "not UTF-8 YAML text" in msg and "NUL" in msg
    bom8 = tmp_path / "bom8.yaml"
    bom8.write_bytes(b"\xef\xbb\xbf" + BASE.encode())  # a UTF-8 byte-order mark is fine
    assert load_scenario(str(bom8)).name == "t"


def test_thousands_of_digits_name_the_field_and_the_range():
    msg = _err(BASE, ["robots[0].mass=" + "9" * 5000])
    assert "robots[0].mass" in msg and "5000-digit integer" in msg and "accepted range [1e-09, 10] kg" in msg
    msg = _err(BASE.replace("mass: 0.005", "mass: " + "1" * 400))
    assert "robots[0].mass" in msg and "400-digit" in msg
    msg = _err(BASE, ["simulation.random_seed=" + "7" * 5000])
    assert "simulation.random_seed" in msg and "expected an integer" in msg
    msg = _err(BASE, ["robots[" + "9" * 500 + "].mass=1"])
    assert "list index" in msg and "too large" in msg and len(msg) < 300
    msg = _err(BASE, ["robots[" + "9" * 5000 + "].mass=1"])
    assert "the path is 5,013 characters long" in msg and len(msg) < 300


def test_huge_names_and_paths_give_clean_errors(tmp_path):
    for arg in ("a" * 1_000_000, "a" * 1_000_000 + ".yaml"):
        with pytest.raises(ScenarioError, match="too long") as info:
            load_scenario(arg)
        assert len(str(info.value)) < 500
    with pytest.raises(ScenarioError, match="cannot (access|read) scenario file") as info:
        load_scenario(str(tmp_path / ("b" * 300 + ".yaml")))  # one component beyond NAME_MAX
    assert "File name too long" in str(info.value) and len(str(info.value)) < 500
    with pytest.raises(ScenarioError, match="is a folder"):
        load_scenario(str(tmp_path))
    with pytest.raises(ScenarioError, match="unknown scenario"):
        load_scenario("../../definitely/not/here")
    with pytest.raises(ScenarioError, match="empty name"):
        load_scenario("")


def test_empty_file_and_no_robot(tmp_path):
    for text in ("", "\n# only a comment\n", "{}\n", "~\n"):
        assert "the scenario is empty" in _err(text)
    msg = _err("name: lonely\nsimulation: {duration: 1.0}\n")
    assert "robots: the scenario has no robot and no anatomy" in msg
    parse_scenario_text("name: anatomy_only\nenvironment: {anatomy: floor}\n", "f")  # an anatomy alone: fine


def test_deep_nesting_recursive_aliases_and_billion_laughs_are_rejected_quickly():
    assert "nested" in _err("a: " + "[" * 5000 + "]" * 5000 + "\n")
    assert "nested more than 64 levels" in _err("a: " + "[" * 100 + "]" * 100 + "\n")
    assert "recursive YAML alias" in _err("name: &a [*a]\n")
    lol = ['a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    for k, (prev, cur) in enumerate(zip("abcdefgh", "bcdefghi")):
        lol.append(f"{cur}: &{cur} [{', '.join(['*' + prev] * 9)}]")
    t0 = time.perf_counter()
    msg = _err("\n".join(lol) + "\n")
    assert "expands to more than 1,000,000 values" in msg and time.perf_counter() - t0 < 5.0
    t0 = time.perf_counter()
    msg = _err(BASE, ["robots[0].name=" + "[" + ", ".join(["&x [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]"] + ["*x"] * 10) + "]"])
    assert "robots[0].name: expected a string" in msg
    # a moderate alias use is fine
    s = parse_scenario_text(BASE + "trajectories: [{kind: hold, headings: [&h [1, 0, 0]]}]\n", "f")
    assert s.trajectories[0].headings == [[1.0, 0.0, 0.0]]


def test_strings_are_bounded_and_names_safe():
    assert "expected a string of at most 64 characters" in _err(BASE.replace("name: cap", "name: " + "c" * 1000))
    msg = _err(BASE, ["description=" + "x" * 100_000])
    assert "description: expected a string of at most 1,000 characters" in msg and len(msg) < 500
    for bad in ("../../x", "a/b", "..", ".hidden", "a\\\\b", "x..y", "", "semi;colon"):
        msg = _err(BASE, [f"name={json.dumps(bad)}"])
        assert "name: must be a safe folder name" in msg, bad
    assert "name: expected a string of at most 100" in _err(BASE, ["name=" + "n" * 101])
    for ok in ("case1_bronchoscopy_basic", "run-2.5", "v+1", "Kapsel_ä"):
        assert parse_scenario_text(BASE, "f", [f"name={json.dumps(ok)}"]).name == ok
    msg = _err(BASE, ['robots[0].name="cap,1"'])
    assert "robots[0].name: must be a name of letters, digits" in msg
    assert "NUL" in _err(BASE, ['description="a\\0b"'])


@pytest.mark.parametrize("override, words", [
    ("plant_config.time_step=1e-9", "plant_config.time_step: must be >= 1e-05 s, got 1e-09 (accepted range [1e-05, 0.05] s"),
    ("plant_config.time_step=0.5", "plant_config.time_step: must be <= 0.05 s"),
    ("simulator_config.target_realtime_rate=-1", "simulator_config.target_realtime_rate: must be >= 0.0, got -1"),
    ("simulator_config.target_realtime_rate=1e4", "simulator_config.target_realtime_rate: must be <= 1000.0, got 10000"),
    ("simulator_config.start_time=1", "simulator_config.start_time: must be <= 0.0 s"),
    ("visualization.publish_period=0", "visualization.publish_period: must be > 0.0 s"),
    ("visualization.default_proximity_color.rgba=[1, 2, 0, 1]",
     "visualization.default_proximity_color.rgba[1]: must be <= 1.0, got 2"),
    ("robots[0].mass=1e-12", "robots[0].mass: must be >= 1e-09 kg"),
    ("robots[0].diameter=1e-9", "robots[0].diameter: must be >= 0.0001 m"),
    ("robots[0].buoyancy=1e6", "robots[0].buoyancy: must be <= 1000.0 N"),
    ("robots[0].buoyancy=1.0", "robots[0].buoyancy: buoyancy 1 N is 20.4 times the capsule's weight"),
    ("simulation.duration=1e300", "simulation.duration: must be <= 10000.0 s"),
    ("simulation.duration=.nan", "simulation.duration: must be a finite number, got nan"),
    ("simulation.gravity=[0, 0, -.inf]", "simulation.gravity[2]: must be a finite number"),
    ("actuators[0].moment=[1e300, 0, 0]", "actuators[0].moment[0]: must be <= 100000.0 A*m^2"),
    ("robots[0].initial_pose.rpy_deg=[0, 0, 1e6]", "robots[0].initial_pose.rpy_deg[2]: must be <= 360.0 deg"),
    ("simulation.random_seed=-1", "simulation.random_seed: must be >= 0"),
    ("robots[0].inertia_diag=[1e-6, 1e-9, 1e-9]", "robots[0].inertia_diag: principal moments must satisfy the triangle"),
])
def test_absurd_but_typed_values_name_the_field_and_the_accepted_range(override, words):
    msg = _err(BASE, [override])
    assert words in msg, msg


def test_step_log_and_rate_bounds():
    assert "is 1e+09 steps; accepted at most 1e+07" in _err(BASE, ["simulation.duration=1e4", "plant_config.time_step=1e-5"])
    assert "rows of timeseries.csv" in _err(BASE, ["simulation.duration=1e4", "simulation.log_rate=1e3"])
    assert "simulation.control_rate: must be <= 1 / plant_config.time_step (1000 Hz)" in _err(
        BASE, ["simulation.control_rate=2000"])
    assert "simulation.duration: must be >= plant_config.time_step" in _err(BASE, ["simulation.duration=1e-4"])


ROD = textwrap.dedent("""
    name: rod
    simulation: {duration: 0.1}
    plant_config: {time_step: 0.002}
    robots:
    - !ContinuumRobot {name: cath, length: 0.3}
""")


def test_rod_counts_and_lengths():
    assert "robots[0].n_segments: must be <= 1000" in _err(ROD, ["robots[0].n_segments=5000"])
    msg = _err(ROD, ["robots[0].n_segments=10000000000000000000000000"])  # 1e25 written out
    assert "robots[0].n_segments: expected an integer (accepted range [0, 1000]" in msg
    assert "robots[0].n_segments: expected an integer, got float 1e+25" in _err(ROD, ["robots[0].n_segments=1e25"])
    assert "makes 3e+08 segments" in _err(ROD, ["robots[0].n_segments=0", "robots[0].segment_length=1e-9"])
    assert "robots[0].magnets[0].arc_length: must be <= the rod's length" in _err(
        ROD, ["robots[0].magnets=[{arc_length: 0.5}]"])
    coil = "actuators=[!ElectromagnetArray {name: em, coils: [{turns: 1208925819614629174706176}]}]"  # 2^80
    msg = _err(BASE, [coil])
    assert "actuators[0].coils[0].turns: expected an integer (accepted range [1, 100000]" in msg
    assert "got an integer of 25 digits" in msg
    coil = coil.replace("1208925819614629174706176", "2000000")
    assert "actuators[0].coils[0].turns: must be <= 100000" in _err(BASE, [coil])


def test_sources_and_sensors_at_a_magnet_and_dead_sensors():
    msg = _err(BASE, ["actuators[0].position=[0, 0, 0.001]"])
    assert "actuators[0].position: the magnet is inside capsule 'cap'" in msg and "singular" in msg
    dip = "actuators=[!ElectromagnetArray {name: em, coils: [{center: [0, 0, 0], model: dipole}]}]"
    assert "actuators[0].coils[0].center: the dipole-model coil's centre is inside capsule 'cap'" in _err(BASE, [dip])
    grid = "sensors=[{name: s, nx: 1, ny: 1, center: [0, 0, 0.002]}]"
    assert "sensors[0]: sensor 0 at [0.0, 0.0, 0.002] m is inside capsule 'cap'" in _err(BASE, [grid])
    pts = "sensors=[{name: s, layout: points, positions: [[0.2, 0, 0.0005]]}]"
    assert "within 1 mm of the magnet of actuators[0] ('pm')" in _err(BASE, [pts])
    two = "robots=[!CapsuleRobot {name: a}, !CapsuleRobot {name: b, initial_pose: {position: [0.005, 0, 0]}}]"
    assert "robots[1].initial_pose.position: capsule 'b' overlaps capsule 'a'" in _err(BASE, [two])
    ekf = ["estimator.kind=ekf"]
    assert "estimator.sensors: estimator 'ekf' needs at least one entry in 'sensors'" in _err(BASE, ekf)
    s1 = "sensors=[{name: table, nx: 2, ny: 2, center: [0, 0, -0.1]}]"
    assert "estimator.sensors: 'desk' is not a sensor array name; arrays are ['table']" in _err(
        BASE, ekf + [s1, "estimator.sensors=desk"])
    assert "estimator.robot: 'nobody' is not a robot name" in _err(BASE, ekf + [s1, "estimator.robot=nobody"])
    assert "sensors[0].dead_sensors: indices must be in [0, 4) (the array has 4 sensors), got [7]" in _err(
        BASE, [s1, "sensors[0].dead_sensors=[7]"])
    assert "sensors[0].dead_sensors: all 4 sensors are dead" in _err(BASE, [s1, "sensors[0].dead_sensors=[0, 1, 2, 3]"])
    assert "sensors[0].noise_std: estimation needs a positive noise level" in _err(
        BASE, ekf + [s1, "sensors[0].noise_std=0"])
    assert parse_scenario_text(BASE, "f", ekf + [s1, "sensors[0].dead_sensors=[0, 3]"]).sensors[0].dead_sensors == [0, 3]


def test_unknown_names_at_load_time():
    assert "actuators[0].coils: an electromagnet array needs at least one coil" in _err(
        BASE, ["actuators=[!ElectromagnetArray {name: em}]"])
    msg = _err(ROD, ["trajectories=[{robot: cath}]"])
    assert "trajectories[0].robot: 'cath' is a continuum robot" in msg
    auto = ["rod_control.kind=autonomous", "rod_control.steering=heading", "rod_control.path=anatomy",
            "rod_control.anatomy=aortic_arch", "actuators=[!ElectromagnetArray {name: em, coils: [{center: [0, 0.3, 0]}]}]"]
    msg = _err(ROD, auto + ["rod_control.path_target=heart"])
    assert "rod_control.path_target: 'heart' is not a target of aortic_arch (aortic_root," in msg
    msg = _err(ROD, auto + ["rod_control.path_target=aortic_root", "rod_control.targets=[aortic_root, knee]"])
    assert "rod_control.targets[1]: 'knee' is not a target of aortic_arch" in msg
    assert "rod_control.anatomy: 'lungs' is not a bundled anatomy" in _err(ROD, ["rod_control.anatomy=lungs"])
    assert "rod_control.robot: 'other' is not a continuum robot" in _err(
        ROD, auto + ["rod_control.path_target=aortic_root", "rod_control.robot=other"])


# Every schema class with a non-empty list wherever a list holds dataclasses or numbers.
FULL = textwrap.dedent("""
    name: full
    simulation: {duration: 0.1}
    plant_config: {time_step: 0.001}
    robots:
    - !CapsuleRobot {name: cap}
    - !ContinuumRobot {name: rod, magnets: [{arc_length: 0.1, name: m1}], entry_pose: {position: [0.5, 0, 0]}}
    actuators:
    - !ElectromagnetArray {name: ema, coils: [{name: c1, center: [0, 0.3, 0]}], currents: [1.0]}
    - !HelmholtzMaxwellCoils {name: hm, helmholtz_constants: [1.0e-3, 1.0e-3, 1.0e-3],
                              maxwell_constants: [1.0e-2, 1.0e-2, 1.0e-2], currents: [0, 0, 0, 0, 0, 0]}
    - !FixedPermanentMagnet {name: pm, position: [0.3, 0, 0]}
    - !RobotArmMagnet {name: arm, moment_axis: [1, 0, 0], base_pose: {position: [0.5, 0.5, 0]}}
    sensors:
    - {name: s1, positions: [[0, 0, -0.1]], dead_sensors: [0], beacon_positions: [[0.1, 0, 0], [0, 0.1, 0]],
       beacon_axes: [[1, 0, 0], [0, 1, 0]]}
    trajectories:
    - {robot: cap, waypoints: [[0, 0, 0], [0.01, 0, 0]], headings: [[1, 0, 0]]}
    estimator: {prior_position: [0, 0, 0], prior_direction: [1, 0, 0]}
    rod_control: {initial_direction: [1, 0, 0], waypoints: [[0, 0, 0], [0.1, 0, 0]], reference_direction: [1, 0, 0]}
""")


def _numeric_leaves(obj, path=""):
    """(override path, expected error path) of the first number of every numeric field."""
    out = []
    for name in sio.record_hints(type(obj)):  # dataclasses and Drake's embedded configs
        value = getattr(obj, name)
        p = f"{path}.{name}" if path else name
        if isinstance(value, bool):
            continue
        if isinstance(value, (int, float)):
            out.append((p, p))
        elif isinstance(value, list) and value and all(dc.is_dataclass(v) for v in value):
            for i, v in enumerate(value):
                out += _numeric_leaves(v, f"{p}[{i}]")
        elif isinstance(value, list) and value:
            q = p
            while isinstance(value, list):
                q, value = f"{q}[0]", value[0]
            if isinstance(value, (int, float)):
                out.append((q, q))
        elif sio.is_record(type(value)):
            out += _numeric_leaves(value, p)
    return out


def _set_leaf(obj, path: str, value):
    """Set the number at ``path`` (``robots[1].magnets[0].moment``, ``waypoints[0][0]``) of a typed tree."""
    tokens = re.findall(r"[^.\[\]]+", path)
    for k, tok in enumerate(tokens):
        last = k == len(tokens) - 1
        if tok.isdigit():
            if last:
                obj[int(tok)] = value
            obj = obj[int(tok)]
        else:
            if last:
                setattr(obj, tok, value)
            obj = getattr(obj, tok)


def test_every_numeric_field_rejects_1e300_and_nan_by_dotted_path():
    import copy

    s = parse_scenario_text(FULL, "full.yaml")
    leaves = _numeric_leaves(s)
    assert len(leaves) > 150
    fails = []
    for set_path, err_path in leaves:  # the typed-stage range check of every number
        for value in (1e300, -1e300, math.nan, math.inf):
            t = copy.deepcopy(s)
            _set_leaf(t, set_path, value)
            errors = []
            sio.check_ranges(t, "", errors)
            if not any(e.startswith(err_path + ":") for e in errors):
                fails.append(f"{set_path}={value}: {errors}")
    assert not fails, "\n".join(fails[:20])
    for set_path, err_path in leaves[::12]:  # and a sample through YAML, --set and the loader
        with pytest.raises(ScenarioError, match=re.escape(err_path + ":")):
            parse_scenario_text(FULL, "full.yaml", [f"{set_path}=1e300"])


def _schema_classes(cls=sc.Scenario, seen=None):
    seen = {} if seen is None else seen
    if cls in seen:
        return seen
    seen[cls] = True
    hints = sio.record_hints(cls)
    for name in hints:
        stack = [hints[name]]
        while stack:
            tp = stack.pop()
            if sio.is_record(tp):
                _schema_classes(tp, seen)
            stack += list(typing.get_args(tp))
    return seen


def test_schema_every_number_has_a_documented_range_and_every_list_a_bound():
    missing = []
    for cls in _schema_classes():
        hints, metas = sio.record_hints(cls), sio.record_metas(cls)
        for name in hints:
            tp, m = hints[name], metas[name]
            text = str(tp)
            numeric = tp in (int, float) or ("float" in text or "int" in text) and "List" in text or "list[" in text
            if tp is bool:
                continue
            if numeric and "str" not in text:
                if not ({"min", "gt"} & set(m) and {"max", "lt"} & set(m)):
                    missing.append(f"{cls.__name__}.{name}: no lower or upper bound")
                elif not m.get("why"):
                    missing.append(f"{cls.__name__}.{name}: range without a reason ('why')")
            if typing.get_origin(tp) in (list, typing.List) and "length" not in m and "max_items" not in m:
                missing.append(f"{cls.__name__}.{name}: a list without max_items")
    assert not missing, "\n".join(missing)


def test_bundled_studies_stay_within_the_accepted_ranges():
    """Each parameter's levels (grid values, range and distribution end points) load in the base."""
    from magdrake.study import base_source, bundled_studies, grid_levels, load_study

    for name in bundled_studies():
        st = load_study(name)
        text, label = base_source(st)
        sets = []
        for p in st.parameters:
            levels = grid_levels(p) if (p.values or p.num) else []
            levels += [p.low, p.high] if p.distribution in ("uniform", "log-uniform") else list(p.range)
            sets += [f"{p.path}={json.dumps(x)}" for x in dict.fromkeys(levels)]
        assert sets, name
        for extra in sets:
            parse_scenario_text(text, f"{label} ({name})", list(st.overrides) + [extra])


# ---------------------------------------------------------------------------------------------
# check builds the diagram (magdrake.builders.check_build; 'magdrake check' in-process)
# ---------------------------------------------------------------------------------------------
def _check(capsys, *argv):
    from magdrake.cli import main

    code = main(["check", *argv])
    out, err = capsys.readouterr()
    assert "Traceback" not in err
    return code, out, err


def test_check_builds_without_writing_files(tmp_path, capsys, monkeypatch):
    path = tmp_path / "s.yaml"
    path.write_text(BASE + "trajectories: [{kind: hold, headings: [[1, 0, 0]]}]\n")
    monkeypatch.chdir(tmp_path)
    code, out, err = _check(capsys, str(path))
    assert code == 0, err
    assert "ok" in out and "diagram built and initial state evaluated" in out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.yaml"]  # no results folder, no timeseries.csv


def test_check_turns_build_failures_into_exit_2_naming_the_field(tmp_path, capsys):
    from magdrake.builders import BuildError, check_build

    s = parse_scenario_text(BASE, "f")
    s.actuators[0].position = [0.0, 0.0, 0.0]  # what the load-time check rejects: the build catches it too
    with pytest.raises(BuildError, match="initial state cannot be evaluated: dipole field is singular"):
        check_build(s)
    s = parse_scenario_text(BASE, "f", ["estimator.kind=ekf", "sensors=[{name: s, nx: 2, ny: 2, center: [0, 0, -0.1]}]"])
    s.sensors[0].dead_sensors = [9]
    with pytest.raises(BuildError, match=r"sensors\[0\]: dead_sensors must be indices in \[0, 4\)"):
        check_build(s)
    s.sensors[0].dead_sensors, s.estimator.sensors = [], "desk"
    with pytest.raises(BuildError, match="estimator.sensors: 'desk' is not a sensor array name"):
        check_build(s)
    s.sensors = []
    with pytest.raises(BuildError, match="estimator: a pose estimator needs at least one entry in 'sensors'"):
        check_build(s)
    s = parse_scenario_text(BASE, "f")
    s.actuators = [sc.ElectromagnetArray(name="em")]
    with pytest.raises(BuildError, match=r"actuators\[0\].coils: an electromagnet array needs at least one coil"):
        check_build(s)
    # through the command line: exit 2, one line, the file and the field named
    path = tmp_path / "s.yaml"
    path.write_text(BASE)
    for sets, words in ((["actuators[0].position=[0.0, 0.0, 0.0]"], "actuators[0].position"),
                        (["actuators=[!ElectromagnetArray {name: em}]"], "actuators[0].coils"),
                        (["estimator.kind=lm"], "estimator.sensors")):
        code, out, err = _check(capsys, str(path), *[a for x in sets for a in ("--set", x)])
        assert code == 2 and str(path) in err and words in err and err.count("\n") == 1, err


def test_check_of_cheap_bundled_scenarios(capsys):
    for name in ("demo_capsule_helmholtz", "validation2_capsule_hm_coils", "capsule_em_hover"):
        code, out, err = _check(capsys, name)
        assert code == 0, err


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(bundled_scenarios()))
def test_check_of_every_bundled_scenario(name, capsys):
    code, out, err = _check(capsys, name)
    assert code == 0, err


# ---------------------------------------------------------------------------------------------
# Drake's config types in the scenario: simulator_config, plant_config, visualization
# ---------------------------------------------------------------------------------------------
OLD_FIELDS = [
    ("time_step: 0.002", "simulation.time_step moved to plant_config.time_step",
     "plant_config: {time_step: 0.002}"),
    ("contact_approximation: lagged",
     "simulation.contact_approximation moved to plant_config.discrete_contact_approximation",
     "plant_config: {discrete_contact_approximation: lagged}"),
    ("realtime_rate: 1.0", "simulation.realtime_rate moved to simulator_config.target_realtime_rate",
     "simulator_config: {target_realtime_rate: 1.0}"),
]


@pytest.mark.parametrize("old, moved, hint", OLD_FIELDS)
def test_an_old_scenario_names_the_old_field_the_file_and_the_new_field(old, moved, hint, tmp_path, capsys):
    text = BASE.replace("simulation: {duration: 0.2}", f"simulation: {{duration: 0.2, {old}}}")
    msg = _err(text)
    assert msg.startswith("file.yaml: " + moved) and hint in msg, msg
    # the same as a --set override, and through the command line: exit 2, one line
    msg = _err(BASE, [f"simulation.{old.replace(': ', '=')}"])
    assert moved in msg and hint in msg, msg
    path = tmp_path / "old.yaml"
    path.write_text(text)
    code, out, err = _check(capsys, str(path))
    assert code == 2 and f"{path}: {moved}" in err and err.count("\n") == 1, err


def test_all_old_fields_are_reported_at_once():
    text = BASE.replace("simulation: {duration: 0.2}",
                        "simulation: {duration: 0.2, time_step: 0.001, realtime_rate: 0, contact_approximation: sap}")
    msg = _err(text)
    assert "3 problems" in msg and all(moved in msg for _, moved, _ in OLD_FIELDS), msg


def test_drake_configs_load_typed_with_magdrake_defaults():
    from pydrake.multibody.plant import MultibodyPlantConfig
    from pydrake.systems.analysis import SimulatorConfig
    from pydrake.visualization import VisualizationConfig

    s = parse_scenario_text("name: d\nrobots: [!CapsuleRobot {name: c}]\n", "d.yaml")
    assert isinstance(s.plant_config, MultibodyPlantConfig) and isinstance(s.simulator_config, SimulatorConfig)
    assert isinstance(s.visualization, VisualizationConfig)
    # magdrake's defaults: 1 ms and SAP (Drake's default approximation is 'lagged'), as fast as possible
    assert (s.plant_config.time_step, s.plant_config.discrete_contact_approximation) == (1e-3, "sap")
    assert s.simulator_config.target_realtime_rate == 0.0
    assert s.visualization.publish_period == pytest.approx(1 / 30) and not s.visualization.publish_proximity
    s = parse_scenario_text(BASE, "f", ["plant_config.discrete_contact_approximation=lagged",
                                        "simulator_config.target_realtime_rate=1",
                                        "visualization.default_proximity_color.rgba=[0, 0, 1, 0.5]"])
    assert s.plant_config.discrete_contact_approximation == "lagged" and s.plant_config.time_step == 1e-3
    assert s.simulator_config.target_realtime_rate == 1.0
    assert list(s.visualization.default_proximity_color.rgba) == [0, 0, 1, 0.5]
    text = scenario_to_yaml(s)  # the resolved scenario has every Drake field and loads unchanged
    assert "plant_config:" in text and "target_realtime_rate: 1.0" in text and "rgba: [0.0, 0.0, 1.0, 0.5]" in text
    assert scenario_to_yaml(parse_scenario_text(text, "resolved.yaml")) == text


@pytest.mark.parametrize("override, words", [
    ("plant_config.time_stepp=0.001",
     "plant_config.time_stepp: unknown field (did you mean 'time_step'?); MultibodyPlantConfig has fields time_step,"),
    ("simulator_config.target_realtime=1",
     "simulator_config.target_realtime: unknown field (did you mean 'target_realtime_rate'?); SimulatorConfig has"),
    ("visualization.publish_periode=0.1", "visualization.publish_periode: unknown field (did you mean 'publish_period'?)"),
    ("plant_config.time_step=fast", "plant_config.time_step: expected a number, got str 'fast'"),
    ("plant_config.use_sampled_output_ports=3", "plant_config.use_sampled_output_ports: expected true or false, got int 3"),
    ("simulator_config.target_realtime_rate=[1]", "simulator_config.target_realtime_rate: expected a number, got a list"),
    ("visualization.default_proximity_color=[1, 0, 0, 1]",
     "visualization.default_proximity_color: expected a mapping (Rgba), got a list of 4 items"),
    ("visualization.default_proximity_color.rgba=[1, 0, 0]",
     "visualization.default_proximity_color.rgba: expected 4 values, got 3"),
    ("plant_config=0.001", "plant_config: expected a mapping (MultibodyPlantConfig), got float 0.001"),
    ("plant_config.time_step=0", "plant_config.time_step: must be > 0.0 s, got 0 (accepted range [1e-05, 0.05] s"),
    ("plant_config.time_step=.nan", "plant_config.time_step: must be a finite number, got nan"),
    ("plant_config.discrete_contact_approximation=tamsi",
     "plant_config.discrete_contact_approximation: must be one of ['sap', 'lagged', 'similar'], got 'tamsi' "
     "(Drake also accepts 'tamsi', but the continuum robot's implicit joint stiffness needs a SAP-based"),
    ("plant_config.discrete_contact_approximation=sapp", "plant_config.discrete_contact_approximation: must be one of"),
    ("plant_config.contact_model=soft", "plant_config.contact_model: must be one of ['point', 'hydroelastic',"),
    ("simulator_config.integration_scheme=rk4", "simulator_config.integration_scheme: must be one of"),
    ("visualization.lcm_bus=other", "visualization.lcm_bus: must be one of ['default'], got 'other' (magdrake"),
])
def test_drake_config_errors_name_the_dotted_path(override, words):
    msg = _err(BASE, [override])
    assert msg.startswith("file.yaml: ") and words in msg, msg


def test_drake_configs_reach_the_plant_and_the_simulator(tmp_path):
    from pydrake.multibody.plant import ContactModel, DiscreteContactApproximation

    from magdrake.builders import build_simulation
    from magdrake.runner import run_scenario

    s = parse_scenario_text(BASE, "f", ["plant_config.time_step=0.002",
                                        "plant_config.discrete_contact_approximation=similar",
                                        "plant_config.contact_model=point"])
    sim = build_simulation(s, None)
    assert sim.plant.time_step() == 0.002
    assert sim.plant.get_discrete_contact_approximation() == DiscreteContactApproximation.kSimilar
    assert sim.plant.get_contact_model() == ContactModel.kPoint
    s = parse_scenario_text(BASE, "f", ["simulation.duration=0.05", "simulator_config.target_realtime_rate=1"])
    m = run_scenario(s, tmp_path / "paced")
    assert m["status"] == "ok" and m["realtime_factor"] <= 1.2, m

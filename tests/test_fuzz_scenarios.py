"""Fuzzing the scenario loader and ``magdrake check`` (issue 14, hardening).

Mutations of the bundled scenarios (a dropped field, a value of the wrong type, extreme numbers,
NaN and inf, negative values, huge strings and integers, wrong tags) and hostile ``--set``
overrides must end either in a valid scenario or in a :class:`ScenarioError` that names the file
(or the ``--set`` assignment) and the dotted path of the field; never another exception, never a
hang.  A few mutations also go through ``magdrake check`` in-process, which builds the diagram:
exit 0 or 2, never a traceback.

Reproducible and bounded for CI (2 cores): ``derandomize=True`` with no example database, a
per-example deadline and a hard per-example time limit (SIGALRM), and ``max_examples`` sized so
that the file takes well under 60 s.
"""
from __future__ import annotations

import contextlib
import io
import math
import re
import signal
from datetime import timedelta
from functools import lru_cache

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from magdrake.scenario_io import ScenarioError, bundled_scenarios, parse_scenario_text, resolve_scenario_source
from magdrake.scenario_io.yaml_text import Tagged, dump_raw, load_yaml_text

FUZZ = dict(derandomize=True, database=None, deadline=timedelta(seconds=10), print_blob=True,
            suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
EXAMPLE_TIME_LIMIT_S = 30  # a hang, not a slow example: the deadline catches those
DIGITS = "__FUZZ_DIGITS__"
DOTTED = re.compile(r"(?:^|[\s'(])(?:[a-z_]+(?:\[-?\d+\])*)(?:\.[a-z_]+(?:\[-?\d+\])*)*:")


@contextlib.contextmanager
def time_limit(seconds: float):
    """Raise TimeoutError in the main thread after ``seconds`` (a hang would otherwise stall CI)."""

    def on_alarm(signum, frame):
        raise TimeoutError(f"example took more than {seconds} s: a hang")

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


@lru_cache(maxsize=None)
def _base(name: str):
    """(text, label, raw tree, [(path, parent, key)]) of a bundled scenario, loaded once."""
    text, label = resolve_scenario_source(name)
    parse_scenario_text(text, label)  # valid as bundled (and warms the anatomy caches)
    tree = load_yaml_text(text, label)
    slots = []

    def walk(node, path):
        items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
        for key, sub in items:
            p = f"{path}[{key}]" if isinstance(key, int) else (f"{path}.{key}" if path else key)
            slots.append((p, key))
            walk(sub, p)

    walk(tree, "")
    return text, label, tree, slots


def _get_parent(tree, path: str):
    tokens = re.findall(r"[^.\[\]]+", path)
    node = tree
    for tok in tokens[:-1]:
        node = node[int(tok)] if isinstance(node, list) else node[tok]
    last = tokens[-1]
    return node, (int(last) if isinstance(node, list) else last)


def _copy(node):
    if isinstance(node, Tagged):
        return Tagged(node.tag, {k: _copy(v) for k, v in node.items()})
    if isinstance(node, dict):
        return {k: _copy(v) for k, v in node.items()}
    if isinstance(node, list):
        return [_copy(v) for v in node]
    return node


# (kind, value, strict): a strict mutation must be reported at its own path; a lenient one may be
# valid or reported at another field (a dropped name breaks a reference elsewhere).
MUTATIONS = [
    ("drop", None, False),
    ("string", "fuzz", False),
    ("huge string", "x" * 100_000, True),
    ("list", [1, "a", None], False),
    ("mapping", {"fuzz_key": 1}, True),
    ("null", None, False),
    ("bool", True, False),
    ("1e300", 1e300, True),
    ("-1e300", -1e300, True),
    ("1e-300", 1e-300, False),
    ("zero", 0, False),
    ("minus one", -1, False),
    ("nan", math.nan, True),
    ("inf", math.inf, True),
    ("-inf", -math.inf, True),
    ("2^80", 2**80, True),
    ("5000 digits", DIGITS, True),
    ("wrong tag", Tagged("FuzzRobot", {"name": "x"}), True),
]


def _strict_applies(kind: str, old) -> bool:
    """Whether a strict mutation's error must name its own path (always, except a mapping put
    where a mapping is expected: its unknown key is reported one level down, still under it)."""
    return not (kind == "mapping" and not isinstance(old, dict))


def _assert_clean(exc: ScenarioError, label: str):
    msg = str(exc)
    assert label in msg.splitlines()[0] or msg.startswith("--set"), msg[:500]
    assert "Traceback" not in msg
    assert len(msg) < 30_000 and max(len(line) for line in msg.splitlines()) < 6000, msg[:500]
    return msg


@settings(max_examples=250, **FUZZ)
@given(data=st.data(), name=st.sampled_from(sorted(bundled_scenarios())),
       mutation=st.sampled_from(MUTATIONS))
def test_mutated_bundled_scenarios_load_or_name_the_field(data, name, mutation):
    text, label, tree, slots = _base(name)
    path, key = data.draw(st.sampled_from(slots), label="slot")
    kind, value, strict = mutation
    tree = _copy(tree)
    parent, k = _get_parent(tree, path)
    old = parent[k]
    if kind == "drop":
        del parent[k]
    elif kind == "wrong tag" and isinstance(old, Tagged):
        parent[k] = Tagged("Fuzz" + old.tag, dict(old))
    else:
        parent[k] = _copy(value)
    mutated = dump_raw(tree).replace(DIGITS, "9" * 5000)
    with time_limit(EXAMPLE_TIME_LIMIT_S):
        try:
            parse_scenario_text(mutated, label)
        except ScenarioError as exc:
            msg = _assert_clean(exc, label)
            assert DOTTED.search(msg) or "the scenario is empty" in msg, msg[:500]
            if strict and _strict_applies(kind, old):
                assert path in msg, f"{kind} at {path}: {msg[:800]}"
            return
    assert not strict or kind == "mapping", f"{kind} at {path} was accepted"


SET_VALUES = ["", "[", "{", "]", "!Bogus {}", "!CapsuleRobot 3", "&a [*a]", "*undefined", "9" * 5000,
              "-" + "1" * 400, "1e999", "-.inf", ".nan", "[1, 2", "'unterminated", "\t", "x" * 100_000,
              "{a: [b: c]}", "? [a]: 1", "!!python/object:os.system", "2001-13-45", "0x" + "f" * 100, "1_000",
              "0o777", "~", "true", "[" * 200 + "]" * 200, "[.nan, .inf, -.inf]", "{mass: 1}", "[[1, 2], [3]]",
              "!!binary AAAA", "!!binary ???", "1:2:3:4:5:6:7:8:9:10:11:12:13:14:15:16:17:18:19:20:21:22",
              "a: &x [1, 2]\nb: [*x, *x]", "0", "-1", "1e-300", "1e300", "3", "capsule", "\x00", "\x1b[31m"]
SET_PATHS = ["robots[99].mass", "robots[-1].mass", "robots[x].mass", "robots[0]..mass", ".", "a..b",
             "robots[0].mass.sub", "simulation[0]", "", "robots[" + "9" * 20 + "]", "simulation.duration.x",
             "z" * 2000, "robots[0].nonexistent_field", "sensors[0].positions[0][0]", "a.b.c.d.e.f.g.h.i.j"]


@settings(max_examples=300, **FUZZ)
@given(data=st.data(), name=st.sampled_from(["demo_capsule_helmholtz", "case3_single_arm",
                                             "case1_bronchoscopy_basic", "case2_aortic_three_coils",
                                             "case3_dual_arm_tracking"]),
       value=st.sampled_from(SET_VALUES) | st.text(max_size=30))
def test_hostile_set_overrides_are_reported_not_raised(data, name, value):
    text, label, tree, slots = _base(name)
    path = data.draw(st.sampled_from([p for p, _ in slots] + SET_PATHS), label="path")
    with time_limit(EXAMPLE_TIME_LIMIT_S):
        try:
            parse_scenario_text(text, label, [f"{path}={value}"])
        except ScenarioError as exc:
            msg = _assert_clean(exc, label)
            assert "--set" in msg or DOTTED.search(msg) or "the scenario is empty" in msg, msg[:500]


@settings(max_examples=15, **FUZZ)
@given(data=st.data(), name=st.sampled_from(["demo_capsule_helmholtz", "validation2_capsule_hm_coils"]),
       mutation=st.sampled_from([m for m in MUTATIONS if m[0] not in ("huge string", "5000 digits")]))
def test_check_builds_mutated_scenarios_exit_0_or_2(tmp_path_factory, data, name, mutation):
    """``magdrake check`` (in-process) on a mutated cheap scenario: it builds the diagram and
    evaluates the initial state; the outcome is exit 0 or 2, never an escaping exception."""
    from magdrake.cli import main

    text, label, tree, slots = _base(name)
    path, key = data.draw(st.sampled_from(slots), label="slot")
    kind, value, strict = mutation
    tree = _copy(tree)
    parent, k = _get_parent(tree, path)
    if kind == "drop":
        del parent[k]
    else:
        parent[k] = _copy(value)
    f = tmp_path_factory.mktemp("fuzz") / f"{name}.yaml"
    f.write_text(dump_raw(tree))
    out, err = io.StringIO(), io.StringIO()
    with time_limit(120), contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["check", str(f)])
    assert code in (0, 2), (code, err.getvalue())
    assert "Traceback" not in err.getvalue()
    if code == 2:
        line = err.getvalue().splitlines()[0]
        assert line.startswith("magdrake: error: ") and str(f) in line, err.getvalue()[:500]


@pytest.mark.parametrize("set_value", ["[0, 0, 0]", "[0.0, 0.003, 0.0]"])
def test_check_catches_a_magnet_at_the_capsule(tmp_path, set_value, capsys):
    """The case that used to pass ``check`` and fail in ``run`` ('dipole field is singular')."""
    from magdrake.cli import main

    f = tmp_path / "s.yaml"
    f.write_text("name: pm\nsimulation: {duration: 0.1}\nrobots:\n- !CapsuleRobot {name: cap}\n"
                 "actuators:\n- !FixedPermanentMagnet {name: pm, position: [0.2, 0, 0]}\n")
    code = main(["check", str(f), "--set", f"actuators[0].position={set_value}"])
    err = capsys.readouterr().err
    assert code == 2 and "actuators[0].position: the magnet is inside capsule 'cap'" in err and "singular" in err

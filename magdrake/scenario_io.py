"""Loading, validating, overriding and writing scenario files.

The typed load itself is Drake's ``pydrake.common.yaml.yaml_load_typed``.  Before it, the raw
YAML tree is checked against the dataclass schema so that every problem is reported with the
file, the dotted path of the field (``robots[0].mass``) and what was expected; after it, the
value ranges declared in the fields' metadata and each config's own ``validate`` hook run.
"""
from __future__ import annotations

import dataclasses as dc
import difflib
import math
import typing
from importlib import resources
from pathlib import Path
from typing import Any, Iterable

import yaml

from . import scenario as sc


class ScenarioError(ValueError):
    """A scenario file or override is invalid.  The message names file, field and expectation."""


# ---------------------------------------------------------------------------------------------
# YAML with tags (``- !CapsuleRobot {...}``) kept as data
# ---------------------------------------------------------------------------------------------
class Tagged(dict):
    """A mapping that carried a YAML tag such as ``!CapsuleRobot``."""

    def __init__(self, tag: str, mapping: dict):
        super().__init__(mapping)
        self.tag = tag


class _Loader(yaml.SafeLoader):
    pass


def _construct_tagged(loader, tag_suffix, node):
    if isinstance(node, yaml.MappingNode):
        return Tagged(tag_suffix, loader.construct_mapping(node, deep=True))
    raise yaml.constructor.ConstructorError(
        None, None, f"tag !{tag_suffix} must be applied to a mapping", node.start_mark)


_Loader.add_multi_constructor("!", _construct_tagged)
# YAML 1.1 (PyYAML) reads 1e-3 as a string; scenario authors mean a number (as YAML 1.2 does).
import re as _re  # noqa: E402

_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    _re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                    |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                    |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
                    |[-+]?\.(?:inf|Inf|INF)
                    |\.(?:nan|NaN|NAN))$""", _re.X),
    list("-+0123456789."))


class _Dumper(yaml.SafeDumper):
    pass


def _represent_tagged(dumper, data: Tagged):
    return dumper.represent_mapping("!" + data.tag, dict(data))


_Dumper.add_representer(Tagged, _represent_tagged)


def dump_raw(tree) -> str:
    return yaml.dump(tree, Dumper=_Dumper, sort_keys=False, default_flow_style=None)


# ---------------------------------------------------------------------------------------------
# Locating scenarios
# ---------------------------------------------------------------------------------------------
def bundled_scenarios() -> dict[str, str]:
    """Bundled scenario name -> its one-line description."""
    out = {}
    folder = resources.files("magdrake.scenarios")
    for entry in sorted(folder.iterdir(), key=lambda p: p.name):
        if entry.name.endswith(".yaml"):
            raw = yaml.load(entry.read_text(), Loader=_Loader) or {}
            out[entry.name[:-5]] = str(raw.get("description", "")).strip()
    return out


def resolve_scenario_source(name_or_path: str) -> tuple[str, str]:
    """Return (yaml text, label for messages) of a bundled name or a file path."""
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml") or path.exists():
        if not path.is_file():
            raise ScenarioError(f"scenario file not found: {name_or_path}")
        return path.read_text(), str(path)
    folder = resources.files("magdrake.scenarios")
    entry = folder / f"{name_or_path}.yaml"
    if not entry.is_file():
        names = list(bundled_scenarios())
        close = difflib.get_close_matches(name_or_path, names, n=3)
        hint = f" Did you mean {', '.join(close)}?" if close else ""
        raise ScenarioError(
            f"unknown scenario '{name_or_path}': not a file and not a bundled scenario "
            f"(bundled: {', '.join(names)}).{hint}")
    return entry.read_text(), f"bundled:{name_or_path}"


# ---------------------------------------------------------------------------------------------
# Schema walk over the raw tree
# ---------------------------------------------------------------------------------------------
def _hints(cls) -> dict[str, Any]:
    return typing.get_type_hints(cls, vars(sc))


def _type_name(tp) -> str:
    origin = typing.get_origin(tp)
    if origin in (list, typing.List):
        return f"a list of {_type_name(typing.get_args(tp)[0])}"
    if origin is typing.Union:
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if all(dc.is_dataclass(a) for a in args):
            return "a mapping tagged one of " + ", ".join("!" + a.__name__ for a in args)
        return " or ".join(_type_name(a) for a in args)
    if dc.is_dataclass(tp):
        return f"a mapping ({tp.__name__})"
    return {float: "a number", int: "an integer", str: "a string", bool: "true or false"}.get(tp, str(tp))


def _check_raw(value, tp, path: str, errors: list[str]) -> None:
    origin = typing.get_origin(tp)
    if origin is typing.Union:
        args = typing.get_args(tp)
        if type(None) in args:
            if value is None:
                return
            rest = [a for a in args if a is not type(None)]
            return _check_raw(value, rest[0] if len(rest) == 1 else typing.Union[tuple(rest)], path, errors)
        # Tagged union of dataclasses (Drake convention: untagged means the first variant).
        if not isinstance(value, dict):
            errors.append(f"{path}: expected {_type_name(tp)}, got {_describe(value)}")
            return
        tag = value.tag if isinstance(value, Tagged) else args[0].__name__
        match = [a for a in args if a.__name__ == tag]
        if not match:
            close = difflib.get_close_matches(tag, [a.__name__ for a in args], n=1)
            hint = f" (did you mean !{close[0]}?)" if close else ""
            errors.append(f"{path}: unknown type tag !{tag}{hint}; expected one of "
                          + ", ".join("!" + a.__name__ for a in args))
            return
        return _check_raw(value, match[0], path, errors)
    if origin in (list, typing.List):
        if not isinstance(value, list):
            errors.append(f"{path}: expected {_type_name(tp)}, got {_describe(value)}")
            return
        (item_tp,) = typing.get_args(tp)
        for i, item in enumerate(value):
            _check_raw(item, item_tp, f"{path}[{i}]", errors)
        return
    if dc.is_dataclass(tp):
        if not isinstance(value, dict):
            errors.append(f"{path or '<top>'}: expected {_type_name(tp)}, got {_describe(value)}")
            return
        if isinstance(value, Tagged) and value.tag != tp.__name__:
            errors.append(f"{path}: unknown type tag !{value.tag}; expected !{tp.__name__}")
            return
        hints = _hints(tp)
        for key, sub in value.items():
            sub_path = f"{path}.{key}" if path else str(key)
            if key not in hints:
                close = difflib.get_close_matches(str(key), list(hints), n=1)
                hint = f" (did you mean '{close[0]}'?)" if close else ""
                errors.append(f"{sub_path}: unknown field{hint}; {tp.__name__} has fields "
                              + ", ".join(hints))
                continue
            _check_raw(sub, hints[key], sub_path, errors)
        return
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            errors.append(f"{path}: expected a number, got {_describe(value)}")
        return
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            errors.append(f"{path}: expected an integer, got {_describe(value)}")
        return
    if tp is bool:
        if not isinstance(value, bool):
            errors.append(f"{path}: expected true or false, got {_describe(value)}")
        return
    if tp is str:
        if not isinstance(value, str):
            errors.append(f"{path}: expected a string, got {_describe(value)}")
        return


def _for_drake(value, tp):
    """Copy of the raw tree with tags only where the schema has a Union (Drake's rule)."""
    origin = typing.get_origin(tp)
    if origin is typing.Union:
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return None
        if all(dc.is_dataclass(a) for a in args) and isinstance(value, dict):
            tag = value.tag if isinstance(value, Tagged) else args[0].__name__
            cls = next(a for a in args if a.__name__ == tag)
            return Tagged(tag, _for_drake(value, cls))
        return _for_drake(value, args[0])
    if origin in (list, typing.List):
        (item_tp,) = typing.get_args(tp)
        return [_for_drake(v, item_tp) for v in value]
    if dc.is_dataclass(tp):
        hints = _hints(tp)
        return {k: _for_drake(v, hints[k]) for k, v in value.items()}
    return value


def _describe(value) -> str:
    if isinstance(value, Tagged):
        return f"a mapping tagged !{value.tag}"
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list):
        return f"a list of {len(value)} items"
    if value is None:
        return "nothing (null)"
    return f"{type(value).__name__} {value!r}"


# ---------------------------------------------------------------------------------------------
# Range checks over the typed tree
# ---------------------------------------------------------------------------------------------
def _check_number(x, meta: dict, path: str, unit: str, errors: list[str]) -> None:
    u = f" {unit}" if unit else ""
    if isinstance(x, float) and not math.isfinite(x):
        errors.append(f"{path}: must be finite, got {x}")
        return
    if "gt" in meta and not x > meta["gt"]:
        errors.append(f"{path}: must be > {meta['gt']}{u}, got {x}")
    if "min" in meta and not x >= meta["min"]:
        errors.append(f"{path}: must be >= {meta['min']}{u}, got {x}")
    if "lt" in meta and not x < meta["lt"]:
        errors.append(f"{path}: must be < {meta['lt']}{u}, got {x}")
    if "max" in meta and not x <= meta["max"]:
        errors.append(f"{path}: must be <= {meta['max']}{u}, got {x}")


def _check_ranges(obj, path: str, errors: list[str]) -> None:
    if isinstance(obj, list):
        for i, item in enumerate(obj):
            _check_ranges(item, f"{path}[{i}]", errors)
        return
    if not dc.is_dataclass(obj):
        return
    for f in dc.fields(obj):
        value = getattr(obj, f.name)
        p = f"{path}.{f.name}" if path else f.name
        meta = f.metadata
        unit = meta.get("unit", "")
        if "choices" in meta and value not in meta["choices"]:
            errors.append(f"{p}: must be one of {meta['choices']}, got {value!r}")
        if "length" in meta and isinstance(value, list) and len(value) != meta["length"]:
            errors.append(f"{p}: expected {meta['length']} values, got {len(value)}")
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            _check_number(value, meta, p, unit, errors)
        elif isinstance(value, list) and value and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            for i, v in enumerate(value):
                _check_number(v, meta, f"{p}[{i}]", unit, errors)
        _check_ranges(value, p, errors)
    hook = getattr(obj, "validate", None)
    if callable(hook):
        for msg in hook() or ():
            errors.append(f"{path + '.' if path else ''}{msg}")


def _check_cross(s: sc.Scenario, errors: list[str]) -> None:
    names = [r.name for r in s.robots] + [a.name for a in s.actuators]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        errors.append(f"robots/actuators: names must be unique, repeated: {dup}")
    for i, r in enumerate(s.robots):
        if isinstance(r, sc.CapsuleRobot):
            if r.length < r.diameter:
                errors.append(f"robots[{i}].length: must be >= diameter ({r.diameter} m) for a capsule, got {r.length}")
            if math.sqrt(sum(a * a for a in r.magnet_axis)) < 1e-12:
                errors.append(f"robots[{i}].magnet_axis: must be a non-zero vector")
    for i, a in enumerate(s.actuators):
        if isinstance(a, sc.ElectromagnetArray):
            if a.currents and len(a.currents) != len(a.coils):
                errors.append(f"actuators[{i}].currents: expected {len(a.coils)} values (one per coil), got {len(a.currents)}")
            for j, c in enumerate(a.coils):
                if math.sqrt(sum(x * x for x in c.axis)) < 1e-12:
                    errors.append(f"actuators[{i}].coils[{j}].axis: must be a non-zero vector")
        if isinstance(a, sc.HelmholtzMaxwellCoils):
            for fname in ("helmholtz_constants", "maxwell_constants"):
                v = getattr(a, fname)
                if v and len(v) != 3:
                    errors.append(f"actuators[{i}].{fname}: expected 3 values (x, y, z) or none, got {len(v)}")
            if a.currents and len(a.currents) != 6:
                errors.append(f"actuators[{i}].currents: expected 6 values [hx, hy, hz, mx, my, mz], got {len(a.currents)}")
    robot_names = [r.name for r in s.robots]
    followed = []
    for i, t in enumerate(s.trajectories):
        name = t.robot or (robot_names[0] if robot_names else "")
        if name not in robot_names:
            errors.append(f"trajectories[{i}].robot: '{t.robot}' is not a robot name; robots are {robot_names}")
        elif name in followed:
            errors.append(f"trajectories[{i}].robot: robot '{name}' already has a trajectory")
        followed.append(name)
        if t.kind == "waypoints" and len(t.waypoints) < 2:
            errors.append(f"trajectories[{i}].waypoints: kind 'waypoints' needs at least 2 waypoints, got {len(t.waypoints)}")
        for j, w in enumerate(t.waypoints):
            if len(w) != 3:
                errors.append(f"trajectories[{i}].waypoints[{j}]: expected 3 values (x, y, z in m), got {len(w)}")
        for j, h in enumerate(t.headings):
            if len(h) != 3 or math.sqrt(sum(x * x for x in h)) < 1e-12:
                errors.append(f"trajectories[{i}].headings[{j}]: expected a non-zero 3-vector, got {h}")
        if len(t.headings) not in (0, 1) and len(t.headings) != len(t.waypoints):
            errors.append(f"trajectories[{i}].headings: give one heading or one per waypoint "
                          f"({len(t.waypoints)}), got {len(t.headings)}")
    for i, a in enumerate(s.actuators):
        if isinstance(a, sc.RobotArmMagnet):
            for fname in ("tool_axis", "moment_axis"):
                v = getattr(a, fname)
                if v and (len(v) != 3 or math.sqrt(sum(x * x for x in v)) < 1e-12):
                    errors.append(f"actuators[{i}].{fname}: expected a non-zero 3-vector, got {v}")


# ---------------------------------------------------------------------------------------------
# Overrides
# ---------------------------------------------------------------------------------------------
def _split_path(path: str) -> list:
    parts: list = []
    for token in path.replace("]", "").split("."):
        if not token:
            raise ScenarioError(f"--set {path}: empty path component")
        head, *idx = token.split("[")
        if head:
            parts.append(head)
        for i in idx:
            if not i.lstrip("-").isdigit():
                raise ScenarioError(f"--set {path}: list index must be an integer, got '{i}'")
            parts.append(int(i))
    return parts


def apply_override(tree: dict, assignment: str) -> None:
    """Apply one ``path.to.field=value`` (value parsed as YAML) to the raw tree in place."""
    if "=" not in assignment:
        raise ScenarioError(f"--set '{assignment}': expected path.to.field=value")
    path, text = assignment.split("=", 1)
    path = path.strip()
    try:
        value = yaml.load(text, Loader=_Loader)
    except yaml.YAMLError as exc:
        raise ScenarioError(f"--set {path}: cannot parse value '{text}': {exc}") from None
    parts = _split_path(path)
    node: Any = tree
    walked = ""
    for k, part in enumerate(parts):
        last = k == len(parts) - 1
        if isinstance(part, int):
            if not isinstance(node, list) or not -len(node) <= part < len(node):
                n = len(node) if isinstance(node, list) else 0
                raise ScenarioError(f"--set {path}: {walked or '<top>'} has {n} items, no index {part}")
            if last:
                node[part] = value
            else:
                node = node[part]
        else:
            if not isinstance(node, dict):
                raise ScenarioError(f"--set {path}: {walked or '<top>'} is not a mapping")
            if last:
                node[part] = value
            else:
                if part not in node or node[part] is None:
                    node[part] = {}
                node = node[part]
        walked = f"{walked}[{part}]" if isinstance(part, int) else (f"{walked}.{part}" if walked else part)


# ---------------------------------------------------------------------------------------------
# Public API
# ---------------------------------------------------------------------------------------------
def parse_scenario_text(text: str, label: str = "<string>", overrides: Iterable[str] = ()) -> sc.Scenario:
    """Parse and validate scenario YAML text; raise :class:`ScenarioError` naming ``label``."""
    from pydrake.common.yaml import yaml_load_typed

    try:
        tree = yaml.load(text, Loader=_Loader)
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{label}: not valid YAML: {exc}") from None
    if tree is None:
        tree = {}
    if not isinstance(tree, dict):
        raise ScenarioError(f"{label}: the top level must be a mapping of scenario fields, got {_describe(tree)}")
    for assignment in overrides:
        apply_override(tree, assignment)
    errors: list[str] = []
    _check_raw(tree, sc.Scenario, "", errors)
    if errors:
        raise ScenarioError(_format(label, errors))
    try:
        scenario = yaml_load_typed(schema=sc.Scenario, data=dump_raw(_for_drake(tree, sc.Scenario)))
    except Exception as exc:  # Drake's own message, still with the file named
        raise ScenarioError(f"{label}: {exc}") from None
    _check_ranges(scenario, "", errors)
    _check_cross(scenario, errors)
    if errors:
        raise ScenarioError(_format(label, errors))
    return scenario


def load_scenario(name_or_path: str, overrides: Iterable[str] = ()) -> sc.Scenario:
    """Load a bundled scenario by name, or a YAML file by path, with ``--set`` overrides."""
    text, label = resolve_scenario_source(name_or_path)
    return parse_scenario_text(text, label, overrides)


def scenario_to_yaml(scenario: sc.Scenario) -> str:
    """The fully resolved scenario as YAML (every field, tags on every variant)."""
    tree = _to_tree(scenario, sc.Scenario)
    return dump_raw(tree)


def _to_tree(obj, tp):
    origin = typing.get_origin(tp)
    if origin is typing.Union:
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if obj is None:
            return None
        if all(dc.is_dataclass(a) for a in args):
            return Tagged(type(obj).__name__, _to_tree(obj, type(obj)))
        return _to_tree(obj, args[0])
    if origin in (list, typing.List):
        (item_tp,) = typing.get_args(tp)
        if dc.is_dataclass(item_tp):  # a single-variant union collapses; keep its tag visible
            return [Tagged(type(v).__name__, _to_tree(v, item_tp)) for v in obj]
        return [_to_tree(v, item_tp) for v in obj]
    if dc.is_dataclass(tp):
        hints = _hints(tp)
        return {f.name: _to_tree(getattr(obj, f.name), hints[f.name]) for f in dc.fields(tp)}
    return obj


def _format(label: str, errors: list[str]) -> str:
    head = f"{label}: {len(errors)} problem{'s' if len(errors) > 1 else ''} in the scenario:"
    return head + "".join(f"\n  - {e}" for e in errors)

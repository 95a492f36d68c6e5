"""Loading, validating, overriding and writing scenario files.

The typed load itself is Drake's ``pydrake.common.yaml.yaml_load_typed``.  Before it, the raw
YAML tree is checked against the dataclass schema so that every problem is reported with the
file, the dotted path of the field (``robots[0].mass``) and what was expected; after it, the
value ranges declared in the fields' metadata (:mod:`magdrake.config_fields`), each config's own
``validate`` hook and the cross-field checks of :func:`_check_cross` run.

Bad input of any kind ends in a :class:`ScenarioError` whose message names the file (or the
``--set`` assignment), the dotted path and the expectation: a file that is not UTF-8 text, a
name or path too long for the file system, YAML that is not a mapping, nested too deeply, or
expands aliases beyond :data:`MAX_YAML_NODES` values ("billion laughs"), numbers with thousands
of digits, NaN, inf and values outside the accepted ranges.
"""
from __future__ import annotations

import codecs
import dataclasses as dc
import difflib
import math
import re
import typing
from importlib import resources
from pathlib import Path
from typing import Any, Iterable

import numpy as np
import yaml

from . import scenario as sc
from .config_fields import MAX_TEXT

#: Longest scenario name or path argument (PATH_MAX on Linux).
MAX_SOURCE_CHARS = 4096
#: Largest scenario file or text (the bundled ones are below 40 kB).
MAX_FILE_BYTES = 16 * 1024 * 1024
#: Most YAML values in one document, aliases counted at every use.
MAX_YAML_NODES = 1_000_000
#: Deepest YAML nesting (a scenario needs about 6 levels).
MAX_YAML_DEPTH = 64
#: Most time steps of one run (simulation.duration / plant_config.time_step).
MAX_STEPS = 10_000_000
#: Most rows of timeseries.csv (duration x log_rate).
MAX_LOG_ROWS = 2_000_000
#: Most sensors of one array.
MAX_SENSORS = 1000
#: Problems listed in one message (the rest are counted).
MAX_LISTED_PROBLEMS = 20
#: Integers with more digits than this are not parsed (Python refuses above 4300).
_MAX_INT_DIGITS = 30


class ScenarioError(ValueError):
    """A scenario file or override is invalid.  The message names file, field and expectation."""


def short_text(text, n: int = 80) -> str:
    """``text`` cut to ``n`` characters for a message, with its length when cut."""
    text = str(text)
    return text if len(text) <= n else f"{text[:n]}... ({len(text)} characters)"


def _one_line(exc) -> str:
    """An exception's message on one line (PyYAML's span several, with a context snippet)."""
    return short_text(" ".join(str(exc).split()), 400)


# ---------------------------------------------------------------------------------------------
# YAML with tags (``- !CapsuleRobot {...}``) kept as data
# ---------------------------------------------------------------------------------------------
class Tagged(dict):
    """A mapping that carried a YAML tag such as ``!CapsuleRobot``."""

    def __init__(self, tag: str, mapping: dict):
        super().__init__(mapping)
        self.tag = tag


class BigNumber:
    """An integer literal with too many digits to be meant (or parsed: Python refuses > 4300)."""

    def __init__(self, text: str):
        self.text = text
        self.digits = sum(c.isdigit() for c in text)

    def __repr__(self) -> str:
        return f"a {self.digits}-digit integer"


class ScenarioLoader(yaml.SafeLoader):
    pass


def _construct_tagged(loader, tag_suffix, node):
    if isinstance(node, yaml.MappingNode):
        return Tagged(tag_suffix, loader.construct_mapping(node, deep=True))
    raise yaml.constructor.ConstructorError(
        None, None, f"tag !{tag_suffix} must be applied to a mapping", node.start_mark)


def _construct_int(loader, node):
    text = loader.construct_scalar(node)
    if sum(c.isdigit() for c in str(text)) > _MAX_INT_DIGITS:
        return BigNumber(str(text))
    return yaml.SafeLoader.construct_yaml_int(loader, node)


ScenarioLoader.add_multi_constructor("!", _construct_tagged)
ScenarioLoader.add_constructor("tag:yaml.org,2002:int", _construct_int)
# A date-like scalar (2024-01-31) stays a string: no scenario field is a date, and an invalid
# date (2024-13-45) would otherwise fail with a bare ValueError.
ScenarioLoader.add_constructor("tag:yaml.org,2002:timestamp", yaml.SafeLoader.construct_yaml_str)
# YAML 1.1 (PyYAML) reads 1e-3 as a string; scenario authors mean a number (as YAML 1.2 does).
ScenarioLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                    |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                    |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
                    |[-+]?\.(?:inf|Inf|INF)
                    |\.(?:nan|NaN|NAN))$""", re.X),
    list("-+0123456789."))


class _Dumper(yaml.SafeDumper):
    pass


def _represent_tagged(dumper, data: Tagged):
    return dumper.represent_mapping("!" + data.tag, dict(data))


_Dumper.add_representer(Tagged, _represent_tagged)


def dump_raw(tree) -> str:
    return yaml.dump(tree, Dumper=_Dumper, sort_keys=False, default_flow_style=None)


def _node_children(node) -> list:
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    if isinstance(node, yaml.MappingNode):
        return [n for kv in node.value for n in kv]
    return []


def _check_node_graph(root, label: str) -> None:
    """Reject recursive aliases, nesting deeper than MAX_YAML_DEPTH and documents that expand
    (aliases counted at every use) to more than MAX_YAML_NODES values, without expanding them."""
    size: dict[int, int] = {}
    depth: dict[int, int] = {}
    state: dict[int, int] = {}  # 1: on the current path, 2: done
    stack = [(root, False)]
    while stack:
        node, done = stack.pop()
        nid = id(node)
        children = _node_children(node)
        if done:
            size[nid] = 1 + sum(size[id(c)] for c in children)
            depth[nid] = 1 + max((depth[id(c)] for c in children), default=0)
            state[nid] = 2
            if size[nid] > MAX_YAML_NODES:
                raise ScenarioError(f"{label}: the YAML expands to more than {MAX_YAML_NODES:,} values (aliases "
                                    f"counted at every use, line {node.start_mark.line + 1}); a scenario has far fewer")
            if depth[nid] > MAX_YAML_DEPTH:
                raise ScenarioError(f"{label}: the YAML is nested more than {MAX_YAML_DEPTH} levels deep "
                                    f"(line {node.start_mark.line + 1}); a scenario needs about 6")
            continue
        if state.get(nid) == 2:
            continue
        state[nid] = 1
        stack.append((node, True))
        for c in children:
            if state.get(id(c)) == 1:
                raise ScenarioError(f"{label}: recursive YAML alias at line {c.start_mark.line + 1}: a node "
                                    "refers to itself")
            stack.append((c, False))


def load_yaml_text(text: str, label: str):
    """Parse YAML ``text`` with the scenario loader, guarded against bombs and deep nesting.

    Raises :class:`ScenarioError` naming ``label`` for text that is too long, not valid YAML,
    nested deeper than :data:`MAX_YAML_DEPTH`, with recursive aliases, or expanding to more
    than :data:`MAX_YAML_NODES` values.
    """
    if not isinstance(text, str):
        raise ScenarioError(f"{label}: expected YAML text, got {type(text).__name__}")
    if len(text) > MAX_FILE_BYTES:
        raise ScenarioError(f"{label}: the text is {len(text):,} characters long; scenario files are at most "
                            f"{MAX_FILE_BYTES // 2**20} MB")
    loader = None
    try:
        loader = ScenarioLoader(text)  # the reader rejects control characters here
        node = loader.get_single_node()
        if node is None:
            return None
        _check_node_graph(node, label)
        return loader.construct_document(node)
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{label}: not valid YAML: {_one_line(exc)}") from None
    except RecursionError:
        raise ScenarioError(f"{label}: the YAML is nested too deeply (more than {MAX_YAML_DEPTH} levels); "
                            "a scenario needs about 6") from None
    except (ValueError, TypeError, OverflowError) as exc:  # a scalar PyYAML cannot construct
        if isinstance(exc, ScenarioError):
            raise
        raise ScenarioError(f"{label}: not valid YAML: {_one_line(exc)}") from None
    finally:
        if loader is not None:
            loader.dispose()


# ---------------------------------------------------------------------------------------------
# Locating scenarios
# ---------------------------------------------------------------------------------------------
def bundled_scenarios() -> dict[str, str]:
    """Bundled scenario name -> its one-line description."""
    out = {}
    folder = resources.files("magdrake.scenarios")
    for entry in sorted(folder.iterdir(), key=lambda p: p.name):
        if entry.name.endswith(".yaml"):
            raw = yaml.load(entry.read_text(), Loader=ScenarioLoader) or {}
            out[entry.name[:-5]] = str(raw.get("description", "")).strip()
    return out


def decode_scenario_bytes(data: bytes, label: str) -> str:
    """UTF-8 text of a scenario file (a UTF-8 byte-order mark is dropped); ScenarioError naming
    ``label`` for UTF-16/32, another encoding or a binary file."""
    for bom, name in ((codecs.BOM_UTF32_LE, "UTF-32"), (codecs.BOM_UTF32_BE, "UTF-32"),
                      (codecs.BOM_UTF16_LE, "UTF-16"), (codecs.BOM_UTF16_BE, "UTF-16")):
        if data.startswith(bom):
            raise ScenarioError(f"{label}: not UTF-8 YAML text: the file is {name} encoded (byte-order mark "
                                f"{' '.join(f'0x{b:02x}' for b in bom)}); save it as UTF-8")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{label}: not UTF-8 YAML text: byte 0x{data[exc.start]:02x} at offset {exc.start} is "
                            "not valid UTF-8 (a binary file, or text in another encoding: save it as UTF-8)") from None
    if "\x00" in text:
        raise ScenarioError(f"{label}: not UTF-8 YAML text: it contains NUL bytes (offset {text.index(chr(0))}; "
                            "a binary file, or UTF-16 text without a byte-order mark)")
    return text


def _read_scenario_file(path: Path, shown: str) -> str:
    try:
        if path.is_dir():
            raise ScenarioError(f"scenario path '{shown}' is a folder, not a YAML file")
        if not path.is_file():
            raise ScenarioError(f"scenario file not found: {shown}")
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise ScenarioError(f"{shown}: the file is {size:,} bytes; scenario files are at most "
                                f"{MAX_FILE_BYTES // 2**20} MB")
        data = path.read_bytes()
    except OSError as exc:
        raise ScenarioError(f"cannot read scenario file '{shown}': {exc.strerror or exc}") from None
    return decode_scenario_bytes(data, shown)


def resolve_scenario_source(name_or_path: str) -> tuple[str, str]:
    """Return (yaml text, label for messages) of a bundled name or a file path."""
    name = str(name_or_path)
    if not name.strip():
        raise ScenarioError("scenario: empty name; give a bundled scenario name (magdrake list) or a YAML file path")
    if "\x00" in name:
        raise ScenarioError(f"scenario '{short_text(name.replace(chr(0), '?'))}': the name contains a NUL character")
    if len(name) > MAX_SOURCE_CHARS:
        raise ScenarioError(f"scenario name or path '{short_text(name, 60)}' is too long ({len(name):,} characters); "
                            f"expected a bundled scenario name or a file path of at most {MAX_SOURCE_CHARS} characters")
    path = Path(name)
    shown = short_text(name, 120)
    try:
        is_file_arg = path.suffix.lower() in (".yaml", ".yml") or path.exists()
    except OSError as exc:  # e.g. a path component longer than the file system allows
        raise ScenarioError(f"cannot access scenario file '{shown}': {exc.strerror or exc}") from None
    if is_file_arg:
        label = str(path) if len(str(path)) <= 300 else shown
        return _read_scenario_file(path, label), label
    folder = resources.files("magdrake.scenarios")
    entry = folder / f"{name}.yaml"
    try:
        found = "/" not in name and "\\" not in name and entry.is_file()
    except OSError:
        found = False
    if found:
        return decode_scenario_bytes(entry.read_bytes(), f"bundled:{name}"), f"bundled:{name}"
    names = list(bundled_scenarios())
    close = difflib.get_close_matches(name, names, n=3) if len(name) <= 100 else []
    hint = f" Did you mean {', '.join(close)}?" if close else ""
    raise ScenarioError(
        f"unknown scenario '{short_text(name)}': not a file and not a bundled scenario "
        f"(bundled: {', '.join(names)}).{hint}")


# ---------------------------------------------------------------------------------------------
# Schema walk over the raw tree
# ---------------------------------------------------------------------------------------------
def is_record(tp) -> bool:
    """Whether ``tp`` is a schema class with named fields: a dataclass of :mod:`magdrake.scenario`
    or one of Drake's config classes embedded in it (:data:`magdrake.scenario.DRAKE_CONFIG_FIELDS`:
    ``MultibodyPlantConfig``, ``SimulatorConfig``, ``VisualizationConfig``, ``Rgba``)."""
    return dc.is_dataclass(tp) or tp in sc.DRAKE_CONFIG_FIELDS


def record_hints(cls) -> dict[str, Any]:
    """Field name -> type of a schema class (:func:`is_record`), in declaration order; a Drake
    array field (``Rgba.rgba``) is a list of numbers."""
    if cls in sc.DRAKE_CONFIG_FIELDS:
        return {f.name: (typing.List[float] if f.type is np.ndarray else f.type) for f in cls.__fields__}
    return typing.get_type_hints(cls, vars(sc))


def record_metas(cls) -> dict[str, Any]:
    """Field name -> validation metadata (:mod:`magdrake.config_fields` keys) of a schema class."""
    if cls in sc.DRAKE_CONFIG_FIELDS:
        return {f.name: sc.DRAKE_CONFIG_FIELDS[cls].get(f.name, {}) for f in cls.__fields__}
    return {f.name: f.metadata for f in dc.fields(cls)}


_hints = record_hints
_metas = record_metas


def _type_name(tp) -> str:
    origin = typing.get_origin(tp)
    if origin in (list, typing.List):
        return f"a list of {_type_name(typing.get_args(tp)[0])}"
    if origin is typing.Union:
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if all(dc.is_dataclass(a) for a in args):
            return "a mapping tagged one of " + ", ".join("!" + a.__name__ for a in args)
        return " or ".join(_type_name(a) for a in args)
    if is_record(tp):
        return f"a mapping ({tp.__name__})"
    return {float: "a number", int: "an integer", str: "a string", bool: "true or false"}.get(tp, str(tp))


def _num(x) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)


def _bounds(meta) -> tuple:
    """(lower text, upper text) of the accepted range, e.g. ('[1e-05', '0.05]'); the tighter of
    ``gt``/``min`` and of ``lt``/``max``."""
    lo = hi = None
    if "gt" in meta:
        lo = f"({_num(meta['gt'])}"
    if "min" in meta and ("gt" not in meta or meta["min"] > meta["gt"]):
        lo = f"[{_num(meta['min'])}"
    if "lt" in meta:
        hi = f"{_num(meta['lt'])})"
    if "max" in meta and ("lt" not in meta or meta["max"] < meta["lt"]):
        hi = f"{_num(meta['max'])}]"
    return lo, hi


def _range_text(meta, unit: str = "") -> str:
    """'accepted range [1e-05, 0.05] s: <why>' (or '' without bounds)."""
    if meta is None:
        return ""
    lo, hi = _bounds(meta)
    if lo is None and hi is None:
        return ""
    u = f" {unit}" if unit else ""
    text = f"accepted range {lo or '(-inf'}, {hi or 'inf)'}{u}"
    return text + (f": {meta['why']}" if meta.get("why") else "")


def check_raw(value, tp, path: str, errors: list[str], meta=None) -> None:
    origin = typing.get_origin(tp)
    if origin is typing.Union:
        args = typing.get_args(tp)
        if type(None) in args:
            if value is None:
                return
            rest = [a for a in args if a is not type(None)]
            return check_raw(value, rest[0] if len(rest) == 1 else typing.Union[tuple(rest)], path, errors, meta)
        # Tagged union of dataclasses (Drake convention: untagged means the first variant).
        if not isinstance(value, dict):
            errors.append(f"{path}: expected {_type_name(tp)}, got {describe_value(value)}")
            return
        tag = value.tag if isinstance(value, Tagged) else args[0].__name__
        match = [a for a in args if a.__name__ == tag]
        if not match:
            close = difflib.get_close_matches(tag, [a.__name__ for a in args], n=1) if len(tag) <= 100 else []
            hint = f" (did you mean !{close[0]}?)" if close else ""
            errors.append(f"{path}: unknown type tag !{short_text(tag, 60)}{hint}; expected one of "
                          + ", ".join("!" + a.__name__ for a in args))
            return
        return check_raw(value, match[0], path, errors, meta)
    if origin in (list, typing.List):
        if not isinstance(value, list):
            errors.append(f"{path}: expected {_type_name(tp)}, got {describe_value(value)}")
            return
        limit = (meta or {}).get("max_items")
        if limit is not None and len(value) > limit:
            errors.append(f"{path}: expected at most {limit:,} items, got {len(value):,}")
            return
        (item_tp,) = typing.get_args(tp)
        for i, item in enumerate(value):
            check_raw(item, item_tp, f"{path}[{i}]", errors, meta)
        return
    if is_record(tp):
        if not isinstance(value, dict):
            errors.append(f"{path or '<top>'}: expected {_type_name(tp)}, got {describe_value(value)}")
            return
        if isinstance(value, Tagged) and value.tag != tp.__name__:
            errors.append(f"{path}: unknown type tag !{short_text(value.tag, 60)}; expected !{tp.__name__}")
            return
        hints = record_hints(tp)
        metas = record_metas(tp)
        for key, sub in value.items():
            name = short_text(key, 60)
            sub_path = f"{path}.{name}" if path else name
            moved = sc.MOVED_FIELDS.get((tp.__name__, key))
            if moved is not None:
                head, tail = moved.split(".", 1)
                shown = dump_raw(sub).strip().removesuffix("...").strip() if not isinstance(sub, (dict, list)) else "..."
                errors.append(f"{sub_path} moved to {moved} (Drake's "
                              f"{record_hints(sc.Scenario)[head].__name__}): write '{head}: {{{tail}: "
                              f"{short_text(shown, 40)}}}' at the top level of the scenario instead")
                continue
            if key not in hints:
                close = difflib.get_close_matches(str(key), list(hints), n=1) if len(str(key)) <= 100 else []
                hint = f" (did you mean '{close[0]}'?)" if close else ""
                errors.append(f"{sub_path}: unknown field{hint}; {tp.__name__} has fields "
                              + ", ".join(hints))
                continue
            before = len(errors)
            check_raw(sub, hints[key], sub_path, errors, metas.get(key))
            if tp in sc.DRAKE_CONFIG_FIELDS and len(errors) == before:
                _check_drake_value(sub, metas.get(key) or {}, sub_path, errors)
        return
    if tp in (float, int) and (isinstance(value, BigNumber) or (
            isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 2**63)):
        rng = _range_text(meta, (meta or {}).get("unit", ""))
        got = describe_value(value) if isinstance(value, BigNumber) else f"an integer of {len(str(abs(value)))} digits"
        errors.append(f"{path}: expected {'an integer' if tp is int else 'a number'}"
                      + (f" ({rng})" if rng else " of at most 18 digits") + f", got {got}")
        return
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            errors.append(f"{path}: expected a number, got {describe_value(value)}")
        return
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            errors.append(f"{path}: expected an integer, got {describe_value(value)}")
        return
    if tp is bool:
        if not isinstance(value, bool):
            errors.append(f"{path}: expected true or false, got {describe_value(value)}")
        return
    if tp is str and (meta or {}).get("yaml_mapping") and isinstance(value, dict):
        _check_plain_mapping(value, path, errors)
        return
    if tp is str:
        if not isinstance(value, str):
            errors.append(f"{path}: expected a string, got {describe_value(value)}")
            return
        limit = (meta or {}).get("max_len", MAX_TEXT)
        if len(value) > limit:
            errors.append(f"{path}: expected a string of at most {limit:,} characters, got {len(value):,} "
                          f"characters ('{short_text(value, 40)}')")
        elif "\x00" in value:
            errors.append(f"{path}: the string contains a NUL character")
        return


def _check_plain_mapping(value, path: str, errors: list[str], depth: int = 0) -> None:
    """A plug-in's ``params``: string keys; numbers, strings, booleans, null and lists or mappings of
    them (at most 8 levels, 100 000 values in all)."""
    count = [0]

    def walk(v, p, d):
        count[0] += 1
        if count[0] > 100_000:
            errors.append(f"{path}: more than 100,000 values")
            return False
        if d > 8:
            errors.append(f"{p}: nested more than 8 levels")
            return False
        if isinstance(v, dict):
            for k, sub in v.items():
                if not isinstance(k, str) or not k.isidentifier():
                    errors.append(f"{p}: keys must be Python identifiers (keyword arguments), got {short_text(repr(k), 40)}")
                    return False
                if not walk(sub, f"{p}.{k}", d + 1):
                    return False
        elif isinstance(v, list):
            for i, sub in enumerate(v):
                if not walk(sub, f"{p}[{i}]", d + 1):
                    return False
        elif isinstance(v, BigNumber) or not (v is None or isinstance(v, (bool, int, float, str))):
            errors.append(f"{p}: expected a number, string, boolean, list or mapping, got {describe_value(v)}")
            return False
        elif isinstance(v, float) and not math.isfinite(v):
            errors.append(f"{p}: must be a finite number, got {v}")
            return False
        return True

    walk(value, path, depth)


def plugin_params(system) -> dict:
    """The keyword arguments of a ``PythonSystem`` plug-in (its ``params`` YAML mapping)."""
    text = system.params if isinstance(system.params, str) else dump_raw(system.params)
    value = load_yaml_text(text, "params") if text.strip() else {}
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise ScenarioError(f"params: expected a mapping of keyword arguments, got {describe_value(value)}")
    return dict(value)


def _check_drake_value(value, meta: dict, path: str, errors: list[str]) -> None:
    """Ranges, choices and lengths of a field of Drake's config classes, checked on the raw value
    (Drake's own checks, e.g. of an Rgba, run during the typed load and name no path)."""
    if "choices" in meta and value not in meta["choices"]:
        why = f" ({meta['why']})" if meta.get("why") else ""
        errors.append(f"{path}: must be one of {meta['choices']}, got {short_text(repr(value), 70)}{why}")
    if "length" in meta and isinstance(value, list) and len(value) != meta["length"]:
        errors.append(f"{path}: expected {meta['length']} values, got {len(value)}")
    _check_values(value, meta, path, meta.get("unit", ""), errors)


def _for_drake(value, tp):
    """Copy of the raw tree with tags only where the schema has a Union (Drake's rule)."""
    origin = typing.get_origin(tp)
    if origin is typing.Union:
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return None
        if len(args) > 1 and all(dc.is_dataclass(a) for a in args) and isinstance(value, dict):
            tag = value.tag if isinstance(value, Tagged) else args[0].__name__
            cls = next(a for a in args if a.__name__ == tag)
            return Tagged(tag, _for_drake(value, cls))
        return _for_drake(dict(value) if isinstance(value, Tagged) else value, args[0])
    if origin in (list, typing.List):
        (item_tp,) = typing.get_args(tp)
        return [_for_drake(v, item_tp) for v in value]
    if is_record(tp):
        hints = record_hints(tp)
        metas = record_metas(tp)
        return {k: (dump_raw(v).strip() if isinstance(v, dict) and (metas.get(k) or {}).get("yaml_mapping")
                    else _for_drake(v, hints[k])) for k, v in value.items()}
    return value


def describe_value(value) -> str:
    if isinstance(value, Tagged):
        return f"a mapping tagged !{short_text(value.tag, 60)}"
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list):
        return f"a list of {len(value)} items"
    if value is None:
        return "nothing (null)"
    if isinstance(value, BigNumber):
        return repr(value)
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10**18:
        return f"an integer of {len(str(abs(value)))} digits"
    if isinstance(value, str):
        return f"str {short_text(repr(value), 80)}"
    try:
        text = repr(value)
    except Exception:  # noqa: BLE001 - only for the message
        text = "?"
    return f"{type(value).__name__} {short_text(text, 80)}"


# ---------------------------------------------------------------------------------------------
# Range checks over the typed tree
# ---------------------------------------------------------------------------------------------
def _check_number(x, meta: dict, path: str, unit: str, errors: list[str]) -> None:
    u = f" {unit}" if unit else ""
    rng = _range_text(meta, unit)
    tail = f" ({rng})" if rng else ""
    if isinstance(x, float) and not math.isfinite(x):
        errors.append(f"{path}: must be a finite number, got {x}{tail}")
        return
    if "gt" in meta and not x > meta["gt"]:
        errors.append(f"{path}: must be > {meta['gt']}{u}, got {x}{tail}")
    elif "min" in meta and not x >= meta["min"]:
        errors.append(f"{path}: must be >= {meta['min']}{u}, got {x}{tail}")
    if "lt" in meta and not x < meta["lt"]:
        errors.append(f"{path}: must be < {meta['lt']}{u}, got {x}{tail}")
    elif "max" in meta and not x <= meta["max"]:
        errors.append(f"{path}: must be <= {meta['max']}{u}, got {x}{tail}")


_IDENTIFIER = re.compile(r"\w[\w-]*")
_FOLDER = re.compile(r"\w[\w.+-]*")


def _check_text(value: str, meta, default, path: str, errors: list[str]) -> None:
    kind = meta.get("text")
    if kind == "identifier":
        if value == "" and default == "":
            return
        if not _IDENTIFIER.fullmatch(value):
            errors.append(f"{path}: must be a name of letters, digits, '_' and '-' (used in signal and column "
                          f"names), got {short_text(repr(value), 70)}")
    elif kind == "folder":
        if not _FOLDER.fullmatch(value) or ".." in value:
            errors.append(f"{path}: must be a safe folder name (it names the results folder): 1-"
                          f"{meta.get('max_len', 100)} letters, digits, '_', '-', '+' and '.', starting with a "
                          f"letter, digit or '_', without path separators or '..', got {short_text(repr(value), 70)}")


def _check_values(value, meta, path: str, unit: str, errors: list[str]) -> None:
    """Range checks of a number or of every number in a (nested) list of numbers."""
    if isinstance(value, bool):
        return
    if isinstance(value, (int, float)):
        _check_number(value, meta, path, unit, errors)
    elif isinstance(value, list):
        for i, v in enumerate(value):
            _check_values(v, meta, f"{path}[{i}]", unit, errors)


def check_ranges(obj, path: str, errors: list[str]) -> None:
    if isinstance(obj, list):
        for i, item in enumerate(obj):
            check_ranges(item, f"{path}[{i}]", errors)
        return
    if not is_record(type(obj)):
        return
    before = len(errors)
    defaults = {f.name: f.default for f in dc.fields(obj)} if dc.is_dataclass(obj) else {}
    for name, meta in record_metas(type(obj)).items():
        value = getattr(obj, name)
        if isinstance(value, np.ndarray):  # a Drake array field (Rgba.rgba)
            value = value.tolist()
        p = f"{path}.{name}" if path else name
        unit = meta.get("unit", "")
        if "choices" in meta and value not in meta["choices"]:
            why = f" ({meta['why']})" if meta.get("why") and not any(k in meta for k in ("min", "max", "gt", "lt")) else ""
            errors.append(f"{p}: must be one of {meta['choices']}, got {short_text(repr(value), 70)}{why}")
        if "length" in meta and isinstance(value, list) and len(value) != meta["length"]:
            errors.append(f"{p}: expected {meta['length']} values, got {len(value)}")
        if isinstance(value, str):
            _check_text(value, meta, defaults.get(name), p, errors)
        _check_values(value, meta, p, unit, errors)
        check_ranges(value, p, errors)
    hook = getattr(obj, "validate", None)
    if callable(hook) and len(errors) == before:  # cross-field checks need fields in range
        for msg in hook() or ():
            errors.append(f"{path + '.' if path else ''}{msg}")


def _norm(v) -> float:
    return math.sqrt(sum(float(x) * float(x) for x in v))


def _dist(a, b) -> float:
    return math.sqrt(sum((float(x) - float(y)) ** 2 for x, y in zip(a, b)))


def _sensor_positions(c: sc.SensorArrayConfig) -> list:
    """World positions of a stationary array's sensors (as ``models.tracking.sensors``)."""
    if c.layout == "points":
        return [list(p) for p in c.positions]
    if c.layout != "grid":
        return []
    cx, cy, z = c.center
    xs = [cx + (i - 0.5 * (c.nx - 1)) * c.spacing for i in range(c.nx)]
    ys = [cy + (j - 0.5 * (c.ny - 1)) * c.spacing for j in range(c.ny)]
    return [[x, y, z] for y in ys for x in xs]


def _sensor_count(c: sc.SensorArrayConfig) -> int:
    if c.layout == "grid":
        return c.nx * c.ny
    return len(c.positions) if c.layout == "points" else len(c.beacon_positions)


def _check_simulation(s: sc.Scenario, errors: list[str]) -> None:
    sim = s.simulation
    dt = s.plant_config.time_step
    steps = sim.duration / dt
    if steps > MAX_STEPS:
        errors.append(f"simulation.duration: {sim.duration} s at plant_config.time_step {dt} s is {steps:.3g} steps; "
                      f"accepted at most {MAX_STEPS:.0e} (shorten the duration or raise the time step)")
    if sim.duration < dt:
        errors.append(f"simulation.duration: must be >= plant_config.time_step ({dt} s), got {sim.duration}")
    rows = sim.duration * sim.log_rate
    if rows > MAX_LOG_ROWS:
        errors.append(f"simulation.log_rate: {sim.log_rate} Hz over {sim.duration} s is {rows:.3g} rows of "
                      f"timeseries.csv; accepted at most {MAX_LOG_ROWS:.0e}")
    plant_rate = 1.0 / dt
    if sim.control_rate > plant_rate * (1 + 1e-9):
        errors.append(f"simulation.control_rate: must be <= 1 / plant_config.time_step ({plant_rate:g} Hz), the "
                      f"plant's rate, got {sim.control_rate}")
    for i, c in enumerate(s.sensors):
        if c.sample_rate > plant_rate * (1 + 1e-9):
            errors.append(f"sensors[{i}].sample_rate: must be <= 1 / plant_config.time_step ({plant_rate:g} Hz), "
                          f"got {c.sample_rate}")


def _check_robots(s: sc.Scenario, errors: list[str]) -> None:
    if not s.robots and s.environment.anatomy == "none":
        errors.append("robots: the scenario has no robot and no anatomy, so nothing to simulate; add a "
                      "!CapsuleRobot or !ContinuumRobot to robots")
    g_ref = max(_norm(s.simulation.gravity), 9.81)
    caps = [(i, r) for i, r in enumerate(s.robots) if isinstance(r, sc.CapsuleRobot)]
    for i, r in caps:
        if r.length < r.diameter:
            errors.append(f"robots[{i}].length: must be >= diameter ({r.diameter} m) for a capsule, got {r.length}")
        if _norm(r.magnet_axis) < 1e-12:
            errors.append(f"robots[{i}].magnet_axis: must be a non-zero vector")
        I = r.inertia_diag
        for k in range(3):
            if I[k] > (I[(k + 1) % 3] + I[(k + 2) % 3]) * (1 + 1e-9):
                errors.append(f"robots[{i}].inertia_diag: principal moments must satisfy the triangle inequality "
                              f"(each <= the sum of the other two), got {list(I)}")
                break
        radius = 0.5 * r.diameter
        volume = math.pi * radius**2 * max(r.length - r.diameter, 0.0) + 4.0 / 3.0 * math.pi * radius**3
        buoyancy = r.buoyancy if r.buoyancy >= 0 else s.environment.fluid_density * _norm(s.simulation.gravity) * volume
        weight = r.mass * g_ref
        if buoyancy > 10.0 * weight:
            what = "buoyancy" if r.buoyancy >= 0 else "buoyancy (from environment.fluid_density)"
            errors.append(f"robots[{i}].buoyancy: {what} {buoyancy:.4g} N is {buoyancy / weight:.3g} times the "
                          f"capsule's weight ({weight:.4g} N at {g_ref:g} m/s^2); accepted at most 10 times (the "
                          "displaced fluid's weight: fluid over mean capsule density)")
    for a_idx, (i, r) in enumerate(caps):
        for j, q in caps[a_idx + 1:]:
            d = _dist(r.initial_pose.position, q.initial_pose.position)
            if d < 0.5 * (r.diameter + q.diameter):
                errors.append(f"robots[{j}].initial_pose.position: capsule '{q.name}' overlaps capsule '{r.name}' "
                              f"(centres {d:.4g} m apart, less than the sum of their radii "
                              f"{0.5 * (r.diameter + q.diameter):.4g} m)")


def _check_actuators(s: sc.Scenario, errors: list[str]) -> None:
    caps = [r for r in s.robots if isinstance(r, sc.CapsuleRobot)]

    def inside(point, what: str, path: str):
        for r in caps:
            d = _dist(point, r.initial_pose.position)
            if d < 0.5 * r.diameter:
                errors.append(f"{path}: the {what} is inside capsule '{r.name}' at its initial position ({d:.3g} m "
                              f"from its centre, within its radius {0.5 * r.diameter:g} m): the dipole field is "
                              "singular there")
                return

    for i, a in enumerate(s.actuators):
        if isinstance(a, sc.ElectromagnetArray):
            if not a.coils:
                errors.append(f"actuators[{i}].coils: an electromagnet array needs at least one coil")
            if a.currents and len(a.currents) != len(a.coils):
                errors.append(f"actuators[{i}].currents: expected {len(a.coils)} values (one per coil), got {len(a.currents)}")
            named = [c.name for c in a.coils if c.name != "coil"]
            dup = sorted({n for n in named if named.count(n) > 1})
            if dup:
                errors.append(f"actuators[{i}].coils: coil names must be unique, repeated: {dup}")
            for j, c in enumerate(a.coils):
                if _norm(c.axis) < 1e-12:
                    errors.append(f"actuators[{i}].coils[{j}].axis: must be a non-zero vector")
                if c.model == "dipole":
                    inside(c.center, "dipole-model coil's centre", f"actuators[{i}].coils[{j}].center")
        if isinstance(a, sc.HelmholtzMaxwellCoils):
            for fname in ("helmholtz_constants", "maxwell_constants"):
                v = getattr(a, fname)
                if v and len(v) != 3:
                    errors.append(f"actuators[{i}].{fname}: expected 3 values (x, y, z) or none, got {len(v)}")
            if a.currents and len(a.currents) != 6:
                errors.append(f"actuators[{i}].currents: expected 6 values [hx, hy, hz, mx, my, mz], got {len(a.currents)}")
        if isinstance(a, sc.FixedPermanentMagnet):
            inside(a.position, "magnet", f"actuators[{i}].position")
        if isinstance(a, sc.RobotArmMagnet):
            for fname in ("tool_axis", "moment_axis"):
                v = getattr(a, fname)
                if v and (len(v) != 3 or _norm(v) < 1e-12):
                    errors.append(f"actuators[{i}].{fname}: expected a non-zero 3-vector, got {v}")


def _check_trajectories(s: sc.Scenario, errors: list[str]) -> None:
    robot_names = [r.name for r in s.robots]
    capsule_names = [r.name for r in s.robots if isinstance(r, sc.CapsuleRobot)]
    followed = []
    for i, t in enumerate(s.trajectories):
        name = t.robot or (robot_names[0] if robot_names else "")
        if isinstance(t, sc.PythonSystem):
            if name not in capsule_names:
                errors.append(f"trajectories[{i}].robot: '{name}' is not a capsule; capsules are {capsule_names}")
            elif name in followed:
                errors.append(f"trajectories[{i}].robot: robot '{name}' already has a trajectory")
            followed.append(name)
            continue
        if name not in robot_names:
            errors.append(f"trajectories[{i}].robot: '{t.robot}' is not a robot name; robots are {robot_names}")
        elif name not in capsule_names:
            errors.append(f"trajectories[{i}].robot: '{name}' is a continuum robot; trajectories drive capsules "
                          f"({capsule_names or 'none'}); continuum robots follow rod_control")
        elif name in followed:
            errors.append(f"trajectories[{i}].robot: robot '{name}' already has a trajectory")
        followed.append(name)
        if t.kind == "waypoints" and len(t.waypoints) < 2:
            errors.append(f"trajectories[{i}].waypoints: kind 'waypoints' needs at least 2 waypoints, got {len(t.waypoints)}")
        for j, w in enumerate(t.waypoints):
            if len(w) != 3:
                errors.append(f"trajectories[{i}].waypoints[{j}]: expected 3 values (x, y, z in m), got {len(w)}")
        for j, h in enumerate(t.headings):
            if len(h) != 3 or _norm(h) < 1e-12:
                errors.append(f"trajectories[{i}].headings[{j}]: expected a non-zero 3-vector, got {h}")
        if len(t.headings) not in (0, 1) and len(t.headings) != len(t.waypoints):
            errors.append(f"trajectories[{i}].headings: give one heading or one per waypoint "
                          f"({len(t.waypoints)}), got {len(t.headings)}")


def _check_sensors(s: sc.Scenario, errors: list[str]) -> None:
    names = [c.name for c in s.sensors]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        errors.append(f"sensors: sensor array names must be unique, repeated: {dup}")
    caps = [r for r in s.robots if isinstance(r, sc.CapsuleRobot)]
    magnets = [(f"actuators[{i}] ('{a.name}')", a.position) for i, a in enumerate(s.actuators)
               if isinstance(a, sc.FixedPermanentMagnet)]
    for i, c in enumerate(s.sensors):
        n = _sensor_count(c)
        what = "beacons" if c.layout == "on_robot" else "sensors"
        if n > MAX_SENSORS:
            errors.append(f"sensors[{i}]: {n} {what}; accepted at most {MAX_SENSORS} per array")
            continue
        bad = [k for k in c.dead_sensors if k >= n]
        if bad:
            errors.append(f"sensors[{i}].dead_sensors: indices must be in [0, {n}) (the array has {n} {what}), "
                          f"got {bad}")
        elif n and len(set(c.dead_sensors)) >= n:
            errors.append(f"sensors[{i}].dead_sensors: all {n} {what} are dead; at least one must read")
        for k, p in enumerate(_sensor_positions(c)):
            hit = next((r for r in caps if _dist(p, r.initial_pose.position) < 0.5 * r.diameter), None)
            if hit is not None:
                errors.append(f"sensors[{i}]: sensor {k} at {[round(float(x), 6) for x in p]} m is inside capsule "
                              f"'{hit.name}' at its initial position: the magnet's field is singular there")
                break
            near = next((m for m in magnets if _dist(p, m[1]) < 1e-3), None)
            if near is not None:
                errors.append(f"sensors[{i}]: sensor {k} at {[round(float(x), 6) for x in p]} m is within 1 mm of "
                              f"the magnet of {near[0]}: the dipole field is singular there")
                break
        if c.layout == "on_robot":
            for k, b in enumerate(c.beacon_positions):
                hit = next((r for r in caps if len(b) == 3 and _dist(b, r.initial_pose.position) < 0.5 * r.diameter),
                           None)
                if hit is not None:
                    errors.append(f"sensors[{i}].beacon_positions[{k}]: the beacon is inside capsule '{hit.name}' "
                                  "at its initial position (where the sensor is): its field is singular there")
                    break


def _check_plugins(s: sc.Scenario, errors: list[str]) -> None:
    """Each ``!PythonSystem`` names a factory as 'module:function' or 'file.py:function'."""
    parts = [("controller", s.controller), ("estimator", s.estimator), ("allocation", s.allocation)]
    parts += [(f"trajectories[{i}]", t) for i, t in enumerate(s.trajectories)]
    for path, part in parts:
        if not isinstance(part, sc.PythonSystem):
            continue
        mod, sep, fn = part.factory.rpartition(":")
        if not sep or not mod or not fn.isidentifier():
            errors.append(f"{path}.factory: expected 'package.module:function' or 'file.py:function', got "
                          f"{short_text(repr(part.factory), 80)}")
        try:
            plugin_params(part)
        except ScenarioError as exc:
            errors.append(f"{path}.{exc}")
    if s.allocation is not None and not (isinstance(s.controller, sc.PythonSystem)
                                         or s.controller.kind == "capsule_pid"):
        errors.append("allocation: a plug-in allocation turns a controller's targets into commands; "
                      "controller.kind must be 'capsule_pid' (or the controller a plug-in)")


def _check_estimator(s: sc.Scenario, errors: list[str]) -> None:
    e = s.estimator
    if isinstance(e, sc.PythonSystem):
        return
    if e.kind == "none":
        return
    if not s.sensors:
        errors.append(f"estimator.sensors: estimator '{e.kind}' needs at least one entry in 'sensors'")
        return
    names = [c.name for c in s.sensors]
    cfg = next((c for c in s.sensors if c.name == e.sensors), None) if e.sensors else s.sensors[0]
    if cfg is None:
        errors.append(f"estimator.sensors: '{e.sensors}' is not a sensor array name; arrays are {names}")
        return
    idx = names.index(cfg.name)
    robots = {r.name: r for r in s.robots}
    robot = e.robot or (s.robots[0].name if s.robots else "")
    if robot not in robots:
        errors.append(f"estimator.robot: '{robot}' is not a robot name; robots are {list(robots)}")
    elif cfg.layout == "on_robot" and not isinstance(robots[robot], sc.CapsuleRobot):
        errors.append(f"estimator.robot: an on_robot sensor is carried by a capsule; '{robot}' is a continuum robot")
    elif isinstance(robots[robot], sc.CapsuleRobot) and robots[robot].magnet_moment <= 0:
        errors.append(f"estimator.robot: capsule '{robot}' has no magnet to track (magnet_moment 0)")
    elif isinstance(robots[robot], sc.ContinuumRobot) and not (robots[robot].tip_magnet_moment > 0
                                                                or robots[robot].magnets):
        errors.append(f"estimator.robot: continuum robot '{robot}' has no magnet to track "
                      "(tip_magnet_moment 0, no magnets)")
    if cfg.noise_std <= 0:
        errors.append(f"sensors[{idx}].noise_std: estimation needs a positive noise level, got {cfg.noise_std}")
    if e.prior_position and len(e.prior_position) != 3:
        errors.append(f"estimator.prior_position: expected 3 values (x, y, z in m) or none, got {len(e.prior_position)}")
    if e.prior_direction and (len(e.prior_direction) != 3 or _norm(e.prior_direction) < 1e-12):
        errors.append(f"estimator.prior_direction: expected a non-zero 3-vector or none, got {e.prior_direction}")


def _check_rods(s: sc.Scenario, errors: list[str]) -> None:
    rc = s.rod_control
    rods = [r.name for r in s.robots if isinstance(r, sc.ContinuumRobot)]
    from .environment_anatomy import bundled_anatomy_names, bundled_target_names

    if rc.anatomy and rc.anatomy not in bundled_anatomy_names():
        errors.append(f"rod_control.anatomy: '{short_text(rc.anatomy, 60)}' is not a bundled anatomy "
                      f"({', '.join(bundled_anatomy_names())})")
        return
    if rc.kind == "none":
        return
    if not rods:
        errors.append(f"rod_control.kind: '{rc.kind}' drives a continuum robot, but robots has none")
        return
    if rc.robot and rc.robot not in rods:
        errors.append(f"rod_control.robot: '{rc.robot}' is not a continuum robot (continuum robots: {rods})")
    coil_or_arm = [a.name for a in s.actuators if not isinstance(a, sc.FixedPermanentMagnet)]
    if rc.actuator and rc.actuator not in coil_or_arm:
        errors.append(f"rod_control.actuator: '{rc.actuator}' is not a coil actuator or arm magnet "
                      f"(available: {coil_or_arm})")
    anatomy = rc.anatomy or (s.environment.anatomy if s.environment.anatomy in bundled_anatomy_names() else "")
    if not anatomy:
        return
    targets = bundled_target_names(anatomy)
    for j, t in enumerate(rc.targets):
        if t not in targets:
            errors.append(f"rod_control.targets[{j}]: '{short_text(t, 60)}' is not a target of {anatomy} "
                          f"({', '.join(targets)})")
    if rc.kind == "autonomous" and rc.path == "anatomy" and rc.path_target and rc.path_target not in targets:
        errors.append(f"rod_control.path_target: '{short_text(rc.path_target, 60)}' is not a target of {anatomy} "
                      f"({', '.join(targets)})")


def _check_cross(s: sc.Scenario, errors: list[str]) -> None:
    names = [r.name for r in s.robots] + [a.name for a in s.actuators]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        errors.append(f"robots/actuators: names must be unique, repeated: {dup}")
    _check_simulation(s, errors)
    _check_robots(s, errors)
    _check_actuators(s, errors)
    _check_trajectories(s, errors)
    _check_sensors(s, errors)
    _check_estimator(s, errors)
    _check_plugins(s, errors)
    _check_rods(s, errors)


# ---------------------------------------------------------------------------------------------
# Overrides
# ---------------------------------------------------------------------------------------------
_MAX_OVERRIDE_PATH = 1000


def split_path(path: str) -> list:
    if len(path) > _MAX_OVERRIDE_PATH:
        raise ScenarioError(f"--set {short_text(path, 60)}: the path is {len(path):,} characters long; expected a dotted "
                            f"field path such as robots[0].mass")
    parts: list = []
    for token in path.replace("]", "").split("."):
        if not token:
            raise ScenarioError(f"--set {path}: empty path component")
        head, *idx = token.split("[")
        if head:
            parts.append(head)
        for i in idx:
            if not i.lstrip("-").isdigit() or not i.lstrip("-").isascii():
                raise ScenarioError(f"--set {path}: list index must be an integer, got '{short_text(i, 40)}'")
            if len(i.lstrip("-")) > 9:
                raise ScenarioError(f"--set {short_text(path, 80)}: list index '{short_text(i, 20)}' is too large")
            parts.append(int(i))
    return parts


def apply_override(tree: dict, assignment: str) -> None:
    """Apply one ``path.to.field=value`` (value parsed as YAML) to the raw tree in place."""
    if "=" not in assignment:
        raise ScenarioError(f"--set '{short_text(assignment)}': expected path.to.field=value")
    path, text = assignment.split("=", 1)
    path = path.strip()
    parts = split_path(path)
    value = load_yaml_text(text, f"--set {short_text(path, 80)}")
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

    tree = load_yaml_text(text, label)
    if tree is None or (isinstance(tree, dict) and not tree):
        raise ScenarioError(f"{label}: the scenario is empty: expected a mapping of scenario fields "
                            "(name, simulation, robots, ...) with at least one robot")
    if not isinstance(tree, dict):
        raise ScenarioError(f"{label}: the top level must be a mapping of scenario fields, got {describe_value(tree)}")
    for assignment in overrides:
        apply_override(tree, assignment)
    errors: list[str] = []
    check_raw(tree, sc.Scenario, "", errors)
    if errors:
        raise ScenarioError(_format(label, errors))
    try:
        scenario = yaml_load_typed(schema=sc.Scenario, data=dump_raw(_for_drake(tree, sc.Scenario)))
    except Exception as exc:  # Drake's own message, still with the file named
        raise ScenarioError(f"{label}: {_one_line(exc)}") from None
    check_ranges(scenario, "", errors)
    if not errors:  # the cross-field checks need every field in range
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
    if is_record(tp):
        out = {}
        metas = record_metas(tp)
        for name, sub_tp in record_hints(tp).items():
            value = getattr(obj, name)
            if (metas.get(name) or {}).get("yaml_mapping") and isinstance(value, str):
                out[name] = plugin_params(obj)  # written as the mapping it was given as
                continue
            out[name] = _to_tree(value.tolist() if isinstance(value, np.ndarray) else value, sub_tp)
        return out
    return obj


def _format(label: str, errors: list[str]) -> str:
    """One line for one problem; else a count and one line per problem (at most MAX_LISTED_PROBLEMS)."""
    if len(errors) == 1:
        return f"{label}: {errors[0]}"
    head = f"{label}: {len(errors)} problems in the scenario:"
    shown = errors[:MAX_LISTED_PROBLEMS]
    more = len(errors) - len(shown)
    return head + "".join(f"\n  - {e}" for e in shown) + (f"\n  - ... and {more} more" if more else "")

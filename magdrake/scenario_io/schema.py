"""The scenario schema (the dataclasses of :mod:`magdrake.scenario` and the Drake config classes in
them) walked over a raw YAML tree (:func:`check_raw`, :func:`for_drake`), over a typed scenario
(:func:`check_ranges`) and back to a tree (:func:`to_tree`)."""
from __future__ import annotations

import dataclasses as dc
import difflib
import math
import typing
from typing import Any

import numpy as np

from .. import scenario as sc
from ..config_fields import MAX_TEXT
from .errors import ScenarioError, short_text
from .values import check_drake_value, check_text, check_values, range_text
from .yaml_text import BigNumber, Tagged, dump_raw, load_yaml_text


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
                check_drake_value(sub, metas.get(key) or {}, sub_path, errors)
        return
    if tp in (float, int) and (isinstance(value, BigNumber) or (
            isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 2**63)):
        rng = range_text(meta, (meta or {}).get("unit", ""))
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


def for_drake(value, tp):
    """Copy of the raw tree with tags only where the schema has a Union (Drake's rule)."""
    origin = typing.get_origin(tp)
    if origin is typing.Union:
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return None
        if len(args) > 1 and all(dc.is_dataclass(a) for a in args) and isinstance(value, dict):
            tag = value.tag if isinstance(value, Tagged) else args[0].__name__
            cls = next(a for a in args if a.__name__ == tag)
            return Tagged(tag, for_drake(value, cls))
        return for_drake(dict(value) if isinstance(value, Tagged) else value, args[0])
    if origin in (list, typing.List):
        (item_tp,) = typing.get_args(tp)
        return [for_drake(v, item_tp) for v in value]
    if is_record(tp):
        hints = record_hints(tp)
        metas = record_metas(tp)
        return {k: (dump_raw(v).strip() if isinstance(v, dict) and (metas.get(k) or {}).get("yaml_mapping")
                    else for_drake(v, hints[k])) for k, v in value.items()}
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
            check_text(value, meta, defaults.get(name), p, errors)
        check_values(value, meta, p, unit, errors)
        check_ranges(value, p, errors)
    hook = getattr(obj, "validate", None)
    if callable(hook) and len(errors) == before:  # cross-field checks need fields in range
        for msg in hook() or ():
            errors.append(f"{path + '.' if path else ''}{msg}")


def to_tree(obj, tp):
    origin = typing.get_origin(tp)
    if origin is typing.Union:
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if obj is None:
            return None
        if all(dc.is_dataclass(a) for a in args):
            return Tagged(type(obj).__name__, to_tree(obj, type(obj)))
        return to_tree(obj, args[0])
    if origin in (list, typing.List):
        (item_tp,) = typing.get_args(tp)
        if dc.is_dataclass(item_tp):  # a single-variant union collapses; keep its tag visible
            return [Tagged(type(v).__name__, to_tree(v, item_tp)) for v in obj]
        return [to_tree(v, item_tp) for v in obj]
    if is_record(tp):
        out = {}
        metas = record_metas(tp)
        for name, sub_tp in record_hints(tp).items():
            value = getattr(obj, name)
            if (metas.get(name) or {}).get("yaml_mapping") and isinstance(value, str):
                out[name] = plugin_params(obj)  # written as the mapping it was given as
                continue
            out[name] = to_tree(value.tolist() if isinstance(value, np.ndarray) else value, sub_tp)
        return out
    return obj

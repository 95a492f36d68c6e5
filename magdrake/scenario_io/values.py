"""Checks of one field value against its metadata (:mod:`magdrake.config_fields` keys): ranges,
choices, lengths and text kinds, with messages that give the accepted range and why."""
from __future__ import annotations

import math
import re

from .errors import short_text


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


def range_text(meta, unit: str = "") -> str:
    """'accepted range [1e-05, 0.05] s: <why>' (or '' without bounds)."""
    if meta is None:
        return ""
    lo, hi = _bounds(meta)
    if lo is None and hi is None:
        return ""
    u = f" {unit}" if unit else ""
    text = f"accepted range {lo or '(-inf'}, {hi or 'inf)'}{u}"
    return text + (f": {meta['why']}" if meta.get("why") else "")


def check_drake_value(value, meta: dict, path: str, errors: list[str]) -> None:
    """Ranges, choices and lengths of a field of Drake's config classes, checked on the raw value
    (Drake's own checks, e.g. of an Rgba, run during the typed load and name no path)."""
    if "choices" in meta and value not in meta["choices"]:
        why = f" ({meta['why']})" if meta.get("why") else ""
        errors.append(f"{path}: must be one of {meta['choices']}, got {short_text(repr(value), 70)}{why}")
    if "length" in meta and isinstance(value, list) and len(value) != meta["length"]:
        errors.append(f"{path}: expected {meta['length']} values, got {len(value)}")
    check_values(value, meta, path, meta.get("unit", ""), errors)


def check_number(x, meta: dict, path: str, unit: str, errors: list[str]) -> None:
    u = f" {unit}" if unit else ""
    rng = range_text(meta, unit)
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


def check_text(value: str, meta, default, path: str, errors: list[str]) -> None:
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


def check_values(value, meta, path: str, unit: str, errors: list[str]) -> None:
    """Range checks of a number or of every number in a (nested) list of numbers."""
    if isinstance(value, bool):
        return
    if isinstance(value, (int, float)):
        check_number(value, meta, path, unit, errors)
    elif isinstance(value, list):
        for i, v in enumerate(value):
            check_values(v, meta, f"{path}[{i}]", unit, errors)

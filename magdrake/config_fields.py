"""Dataclass fields with validation metadata, shared by the scenario schemas.

Metadata keys read by :mod:`magdrake.scenario_io`:

``unit``, ``doc``
    SI unit and one-line description.
``min`` / ``max`` (inclusive), ``gt`` / ``lt`` (exclusive)
    bounds of a number, or of every number of a (nested) list of numbers.  A field may carry
    both ``gt`` (the physical sign constraint, e.g. a mass is > 0) and ``min`` (the plausibility
    floor, e.g. >= 1 ug): the first failing bound is reported, with the whole accepted range.
    Every numeric scenario field has a lower and an upper bound (``tests/test_scenario_io.py``
    checks this), so a typed but absurd value (``1e300``, ``1e-12 kg``) is an error.
``why``
    the reason of the accepted range, shown in the error message.
``choices``, ``length``
    allowed values; exact list length.
``max_items``
    the longest list accepted (checked before the typed load, so a huge list is never built).
``max_len``
    the longest string accepted (default :data:`MAX_TEXT`).
``text``
    ``"identifier"`` (a robot, actuator, sensor or coil name: used in signal and column names),
    ``"folder"`` (the scenario name: the default results folder name).
"""
from dataclasses import field

#: Default longest string (file paths, free text).
MAX_TEXT = 4096

# Shared ranges (``**POSITION`` etc. in a field definition).
POSITION = dict(min=-10.0, max=10.0, why="a point in a 10 m room around the world origin")
OFFSET = dict(min=-1.0, max=1.0, why="an offset within 1 m of the carrying body")
DIRECTION = dict(min=-1e3, max=1e3, why="a direction, normalised on use")
ANGLE_DEG = dict(min=-360.0, max=360.0, why="at most one turn either way")
NAME = dict(text="identifier", max_len=64)


def config_field(default, unit: str = "", doc: str = "", **checks):
    """A dataclass field with a default value and validation metadata (``unit``, ``doc``,
    ``min``/``max``/``gt``/``lt``, ``why``, ``choices``, ``length``, ``max_items``, ``max_len``,
    ``text``) read by ``scenario_io``."""
    meta = dict(unit=unit, doc=doc, **checks)
    if isinstance(default, list):
        value = list(default)
        return field(default_factory=lambda: list(value), metadata=meta)
    return field(default=default, metadata=meta)

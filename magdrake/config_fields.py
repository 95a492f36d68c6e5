"""Dataclass fields with validation metadata, shared by the scenario schemas."""
from dataclasses import field


def _f(default, unit: str = "", doc: str = "", **checks):
    """A dataclass field with a default value and validation metadata (``unit``, ``doc``,
    ``min``/``max``/``gt``/``lt``, ``choices``, ``length``) read by ``scenario_io``."""
    meta = dict(unit=unit, doc=doc, **checks)
    if isinstance(default, list):
        value = list(default)
        return field(default_factory=lambda: list(value), metadata=meta)
    return field(default=default, metadata=meta)

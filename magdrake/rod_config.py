"""Scenario settings of continuum-robot control (teleoperation, autonomous navigation).

Kept apart from ``scenario.py`` so that the rod capability can grow without touching the rest;
``Scenario.rod_control`` holds one of these.
"""
from dataclasses import dataclass, field


@dataclass
class RodControlConfig:
    kind: str = field(default="none", metadata=dict(unit="", doc="continuum-robot controller",
                                                     choices=["none"]))

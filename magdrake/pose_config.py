"""A rigid pose in a scenario: position in metres, roll-pitch-yaw in degrees (config layer)."""

from dataclasses import dataclass
from typing import List

from .config_fields import ANGLE_DEG, POSITION
from .config_fields import config_field as _f

__all__ = ['Pose']

@dataclass
class Pose:
    """A rigid pose: position in metres and roll-pitch-yaw (extrinsic XYZ) in degrees."""

    position: List[float] = _f([0.0, 0.0, 0.0], "m", "position of the frame origin", length=3, **POSITION)
    rpy_deg: List[float] = _f([0.0, 0.0, 0.0], "deg", "roll, pitch, yaw (extrinsic X-Y-Z)", length=3, **ANGLE_DEG)

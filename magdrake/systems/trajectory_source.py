"""``DesiredPoseSource``: desired pose of one robot over time (wraps ``models.trajectory``).

Ports
-----
Output ``desired``: 9-vector [p* (m), v* (m/s), heading* (unit vector)], world frame, from a
constant-speed, arc-length parameterised path; the last point is held after the end.
"""
from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

from ..models.trajectory import PathTrajectory


class ConstantPose:
    """A held pose: p* constant, v* = 0, heading* constant (the 'hold' trajectory kind)."""

    def __init__(self, position, heading):
        self.position = np.asarray(position, float)
        h = np.asarray(heading, float)
        self.heading = h / np.linalg.norm(h)
        self.end_time = 0.0

    def evaluate(self, t):
        return self.position, np.zeros(3), self.heading


class DesiredPoseSource(LeafSystem):
    def __init__(self, trajectory: PathTrajectory | ConstantPose):
        super().__init__()
        self.trajectory = trajectory
        self.DeclareVectorOutputPort("desired", 9, self._calc)

    def _calc(self, context, output):
        p, v, h = self.trajectory.evaluate(context.get_time())
        output.SetFromVector(np.concatenate([p, v, h]))

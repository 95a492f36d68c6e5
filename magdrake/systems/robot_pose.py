"""``RobotPoses``: the pose port every controller reads (true pose from the plant).

Controllers never read the plant state directly: they read a 6R-vector of robot poses, which is
this system's output now and an estimator's output once magnetic tracking closes the loop.

Ports
-----
Input ``body_poses``: the plant's body poses.
Output ``poses``: per robot [p (m), m_hat (unit magnet moment direction)], world frame, 6R.
"""
from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem


class RobotPoses(LeafSystem):
    def __init__(self, robots):
        """``robots``: objects with ``body`` (a plant body), ``moment_B`` (3,) and ``p_BM`` (3,)."""
        super().__init__()
        self._robots = list(robots)
        self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self.DeclareVectorOutputPort("poses", 6 * len(self._robots), self._calc)

    def _calc(self, context, output):
        poses = self.get_input_port(0).Eval(context)
        out = np.empty(6 * len(self._robots))
        for k, r in enumerate(self._robots):
            X = poses[int(r.body.index())]
            R = X.rotation().matrix()
            m = R @ r.moment_B
            out[6 * k:6 * k + 3] = X.translation() + R @ getattr(r, "p_BM", np.zeros(3))
            out[6 * k + 3:6 * k + 6] = m / np.linalg.norm(m)
        output.SetFromVector(out)


class PoseOverride(LeafSystem):
    """Replace robot k's block of a pose vector by an estimate (closing the tracking loop).

    Inputs ``poses`` (6R) and ``estimate`` (6: p, m_hat of robot k); output ``poses`` (6R) with
    block k taken from the estimate.  The controller then never sees the true pose of robot k.
    """

    def __init__(self, n_robots: int, index: int):
        super().__init__()
        self._k = int(index)
        self._in = self.DeclareVectorInputPort("poses", 6 * n_robots)
        self._est = self.DeclareVectorInputPort("estimate", 6)
        self.DeclareVectorOutputPort("poses", 6 * n_robots, self._calc)

    def _calc(self, context, output):
        v = np.array(self._in.Eval(context), float)
        v[6 * self._k:6 * self._k + 6] = self._est.Eval(context)
        output.SetFromVector(v)

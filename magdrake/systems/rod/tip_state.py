"""The rod's tip state: from the plant's body poses, or with the pose from magnetic tracking."""
from __future__ import annotations

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem

from .ports import TIP_STATE_SIZE

__all__ = ["TipGeometry", "RodTipState", "TipStateOverride"]


class TipGeometry:
    """Tip pose, insertion coordinate and one magnet from a list of body poses (pure helper)."""

    def __init__(self, handle, magnet=None):
        self._tip_body = int(handle.tip_body.index())
        self._p_BT = np.array([float(handle.params.body_lengths[-1]), 0.0, 0.0])
        self._base = int(handle.bodies[0].index())
        self._pE = handle.X_WEntry.translation().copy()
        self._xE = handle.X_WEntry.rotation().matrix()[:, 0].copy()
        self._mag = None if magnet is None else (int(magnet.body.index()), np.asarray(magnet.p_BM, float),
                                                 np.asarray(magnet.moment_B, float))

    def state(self, poses) -> np.ndarray:
        X = poses[self._tip_body]
        R = X.rotation().matrix()
        p = X.translation() + R @ self._p_BT
        q = float((poses[self._base].translation() - self._pE) @ self._xE)
        if self._mag is None:
            pm, mm = p, np.zeros(3)
        else:
            b, p_BM, m_B = self._mag
            Xm = poses[b]
            Rm = Xm.rotation().matrix()
            pm, mm = Xm.translation() + Rm @ p_BM, Rm @ m_B
        return np.concatenate([p, R[:, 0], [q], pm, mm])


class RodTipState(LeafSystem):
    """Tip pose, insertion coordinate and the controlled magnet, from the plant's body poses.

    Output ``tip_state`` (13): p_tip (3, m), tip heading h = x axis of the tip frame (3),
    q = (p_B0 - p_E) . x_E (m, the insertion coordinate), magnet position (3, m) and moment
    (3, A m^2, world).  With no magnet the last six entries are the tip position and zero.
    """

    def __init__(self, handle, magnet=None):
        super().__init__()
        self._geometry = TipGeometry(handle, magnet)
        self._poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self.DeclareVectorOutputPort("tip_state", TIP_STATE_SIZE,
                                     lambda c, o: o.SetFromVector(self._geometry.state(self._poses.Eval(c))))


class TipStateOverride(LeafSystem):
    """The rod's ``tip_state`` with the pose part replaced by a magnetic-tracking estimate.

    Inputs ``tip_state`` (13, from :class:`RodTipState`) and ``estimate`` (6, ``[p_m, m_hat]``:
    the estimator's ``poses`` output for the controlled magnet).  Output ``tip_state`` (13):

        q       = q of the input (the insertion coordinate is the drive encoder's, not tracked),
        h       = s m_hat            (s = +1 if the magnet's moment points along the body x axis, else -1),
        p_tip   = p_m + d h          (d = arc length from the magnet to the tip: the known
                                      magnet offset, the tip straight beyond the magnet),
        p_mag   = p_m,   m = |m| m_hat.

    Nothing else of the input is used: the controller never sees the true tip pose.
    """

    def __init__(self, moment_magnitude: float, *, tip_offset: float = 0.0, polarity: float = 1.0):
        super().__init__()
        m = float(moment_magnitude)
        if not (math.isfinite(m) and m > 0):
            raise ValueError(f"moment_magnitude must be a positive number (A m^2), got {moment_magnitude!r}")
        d = float(tip_offset)
        if not (math.isfinite(d) and d >= 0):
            raise ValueError(f"tip_offset must be a finite distance >= 0 (m), got {tip_offset!r}")
        self.moment, self.tip_offset = m, d
        self.polarity = 1.0 if polarity >= 0 else -1.0
        self._tip = self.DeclareVectorInputPort("tip_state", TIP_STATE_SIZE)
        self._est = self.DeclareVectorInputPort("estimate", 6)
        self.DeclareVectorOutputPort("tip_state", TIP_STATE_SIZE, self._calc)

    def state(self, x, estimate) -> np.ndarray:
        """The overridden 13-vector from a true state ``x`` (only q = x[6] is used) and an estimate."""
        e = np.asarray(estimate, float)
        p_m = e[0:3]
        n = float(np.linalg.norm(e[3:6]))
        m_hat = e[3:6] / n if n > 0 else np.array([1.0, 0.0, 0.0])
        h = self.polarity * m_hat
        return np.concatenate([p_m + self.tip_offset * h, h, [float(x[6])], p_m, self.moment * m_hat])

    def _calc(self, context, output):
        output.SetFromVector(self.state(self._tip.Eval(context), self._est.Eval(context)))

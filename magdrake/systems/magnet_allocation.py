"""``PermanentMagnetAllocation``: arm joint commands that realise the capsules' targets.

Each control step it linearises the superposed dipole model of all arm-held magnets in their
poses, chains it with the arms' geometric Jacobians taken from the plant (eqs. 27-30 with
``CalcJacobianSpatialVelocity``), and takes one damped least-squares joint step with joint
position and speed limits (``models.allocation.PermanentMagnetAllocator``).  The commanded joint
trajectory is a ramp from the previous command to the new one over the control period, so the
arms' PD controllers receive a continuous [q_d, v_d].

Singular and near-singular arm configurations (manipulability below the threshold), joint limits
and unmet targets are reported as events (Context state, :mod:`magdrake.systems.events`); the
per-arm "in a singular episode" flags are part of the allocation state.

Ports
-----
Inputs: ``targets`` (6R: [b_hat* or tau*, f*] per capsule), ``poses`` (6R: p, m_hat per capsule).
With ``field_magnitude`` set, the heading rows are scaled to a field vector of that magnitude
(the allocator then works in "field_force" mode): on a supporting wall the force target no
longer fixes the magnet distance, and a unit-direction target alone would let the magnets drift
away to an arbitrarily weak field.
Outputs: ``<arm>_desired_state`` (12: q_d, v_d in rad, rad/s) per arm; ``diagnostics``
(K + 3R: manipulability per arm, then heading error (deg), force error (N) and field magnitude
(T) at each capsule); before the first control step (the t = 0 row of a log) manipulability and
field are those of the initial joints and poses, and the errors NaN (no target yet), not zeros.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import LeafSystem

from ..models.allocation import PermanentMagnetAllocator
from ..models.dipole import dipole_field
from .events import EventWriter, declare_event_state


class ArmMagnetKinematics:
    """Magnet poses and Jacobians of arm-held magnets as a function of the stacked arm joints."""

    def __init__(self, plant, arms, moments):
        self.plant = plant
        self.arms = list(arms)
        self.moments = np.asarray(moments, float)  # |m| per arm (moment along magnet frame z)
        self.context = plant.CreateDefaultContext()
        self.columns = np.array([j.velocity_start() for a in self.arms for j in a.joints])

    def __call__(self, q):
        q = np.asarray(q, float)
        for k, a in enumerate(self.arms):
            a.set_positions(self.context, q[6 * k:6 * k + 6])
        K = len(self.arms)
        p = np.empty((K, 3))
        m = np.empty((K, 3))
        J = np.empty((K, 6, 6 * K))
        W = self.plant.world_frame()
        for k, a in enumerate(self.arms):
            X = self.plant.EvalBodyPoseInWorld(self.context, a.magnet_body)
            p[k] = X.translation()
            m[k] = self.moments[k] * X.rotation().matrix()[:, 2]
            Jk = self.plant.CalcJacobianSpatialVelocity(self.context, JacobianWrtVariable.kV,
                                                        a.magnet_body.body_frame(), np.zeros(3), W, W)
            J[k] = Jk[:, self.columns]
        return p, m, J


@dataclass
class _AllocState:
    """Immutable once stored (each update stores a new one, so no deep copy is needed)."""

    q_prev: np.ndarray
    q_cmd: np.ndarray
    t0: float
    diagnostics: np.ndarray
    singular: tuple = ()   # per arm: in a singular episode (one event per episode)

    def __post_init__(self):
        self.dq = self.q_cmd - self.q_prev
        n = len(self.q_prev) // 6
        # per arm, for the ramp outputs evaluated every plant step: (q_prev, dq) slices and the
        # [q_d, v_d] at the ramp's end (w = 1: q_prev + 1.0 dq, v_d = 0), the arithmetic of _desired
        self.arm_q_prev = [self.q_prev[6 * k:6 * k + 6].copy() for k in range(n)]
        self.arm_dq = [self.dq[6 * k:6 * k + 6].copy() for k in range(n)]
        self.arm_end = [np.concatenate([qp + 1.0 * d, np.zeros(6)]) for qp, d in zip(self.arm_q_prev, self.arm_dq)]

    def __deepcopy__(self, memo):
        # Immutable (above): a Context copy (the unrestricted update's output state, Simulator
        # resets) may share it instead of copying its arrays.
        return self


class PermanentMagnetAllocation(LeafSystem):
    def __init__(self, kinematics: ArmMagnetKinematics, allocator: PermanentMagnetAllocator, robot_moments,
                 q0, *, period: float, offset: float, events: bool = True, field_magnitude: float | None = None):
        super().__init__()
        self.kin = kinematics
        self.allocator = allocator
        self._moments = np.asarray(robot_moments, float)  # |m| per capsule
        self._period = float(period)
        self._events = bool(events)
        self._bmag = field_magnitude
        K = len(kinematics.arms)
        R = len(self._moments)
        self._K, self._R = K, R
        self._targets = self.DeclareVectorInputPort("targets", 6 * R)
        self._poses = self.DeclareVectorInputPort("poses", 6 * R)
        q0 = np.asarray(q0, float)
        init = _AllocState(q0.copy(), q0.copy(), 0.0, None, (False,) * K)  # diagnostics: see _diagnostics
        self._state = self.DeclareAbstractState(AbstractValue.Make(init))
        if self._events:
            declare_event_state(self)
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._period, offset, self._update)
        for k, a in enumerate(kinematics.arms):
            self.DeclareVectorOutputPort(f"{a.name}_desired_state", 12,
                                         lambda c, o, k=k: o.SetFromVector(self._desired(c, k)),
                                         prerequisites_of_calc={self.all_state_ticket(), self.time_ticket()})
        self.DeclareVectorOutputPort("diagnostics", K + 3 * R, lambda c, o: o.SetFromVector(self._diagnostics(c)),
                                     prerequisites_of_calc={self.all_state_ticket(), self.all_input_ports_ticket()})

    def _desired(self, context, k):
        """[q_d, v_d] of arm k on the ramp q_prev + w (q_cmd - q_prev), w = (t - t0)/T in [0, 1]."""
        s = context.get_abstract_state(self._state).get_value()
        w = min(max((context.get_time() - s.t0) / self._period, 0.0), 1.0)
        if w >= 1.0:
            return s.arm_end[k]
        dq = s.arm_dq[k]
        return np.concatenate([s.arm_q_prev[k] + w * dq, dq / self._period])

    def _diagnostics(self, context):
        """The stored diagnostics of the last control step; before the first one, those of the
        step the allocation would take now (no zeros in a log's first row)."""
        s = context.get_abstract_state(self._state).get_value()
        if s.diagnostics is not None:
            return s.diagnostics
        poses = self._poses.Eval(context).reshape(self._R, 6)
        p_a, m_a, J = self.kin(s.q_cmd)
        manip = np.zeros(self._K)
        for k in range(self._K):  # as PermanentMagnetAllocator.step: prod of the arm Jacobian's singular values
            aj = self.allocator.arm_joints
            cols = aj[k] if aj is not None else (np.arange(J.shape[2]) if self._K == 1
                                                 else np.flatnonzero(np.any(J[k] != 0, axis=0)))
            sv = np.linalg.svd(J[k][:, cols], compute_uv=False) if len(cols) else np.zeros(1)
            manip[k] = float(np.prod(sv[:min(6, len(cols))])) if len(cols) else 0.0
        return np.concatenate([manip, np.full(2 * self._R, np.nan),
                               [np.linalg.norm(b) for b in self._fields(p_a, m_a, poses[:, :3])]])

    def _step(self, context, s):
        """(allocator result, diagnostics) of one step from the state ``s``; pure."""
        targets = np.array(self._targets.Eval(context), float).reshape(self._R, 6)
        if self._bmag is not None:  # heading rows -> a field vector of the requested magnitude
            targets[:, :3] *= self._bmag / np.linalg.norm(targets[:, :3], axis=1, keepdims=True)
        poses = self._poses.Eval(context).reshape(self._R, 6)
        q = s.q_cmd
        p_a, m_a, J = self.kin(q)
        res = self.allocator.step(q, p_a, m_a, J, poses[:, :3], poses[:, 3:] * self._moments[:, None],
                                  targets, self._period)
        diag = np.concatenate([res.manipulability,
                               np.degrees(res.heading_error) if res.heading_error is not None else np.zeros(self._R),
                               res.force_error if res.force_error is not None else np.zeros(self._R),
                               [np.linalg.norm(b) for b in self._fields(p_a, m_a, poses[:, :3])]])
        return res, diag

    def _update(self, context, state):
        s = context.get_abstract_state(self._state).get_value()
        res, diag = self._step(context, s)
        t = context.get_time()
        singular_now = tuple(bool(v) for v in res.arm_singular)
        if self._events:
            events = EventWriter(self, context, state)
            for k, arm_h in enumerate(self.kin.arms):
                arm = arm_h.name
                singular, before = singular_now[k], s.singular[k]
                if singular and not before:  # one event per episode
                    events.add(t, "singularity",
                                     f"arm '{arm}' near a singular configuration: manipulability "
                                     f"{res.manipulability[k]:.3g} < {self.allocator.manipulability_threshold:.3g}")
                elif not singular and before:
                    events.add(t, "singularity_cleared",
                               f"arm '{arm}' left the singular region: manipulability {res.manipulability[k]:.3g}")
            for j in res.joint_limits_hit:
                events.add(t, "joint_limit", f"allocation clipped joint {j} at its limit",
                                 once_key=f"jl:{j}:{int(t)}")
        new = _AllocState(self._desired_all(context, s), np.array(res.q_new, float), t, diag, singular_now)
        state.get_mutable_abstract_state(self._state).set_value(new)

    def _desired_all(self, context, s):
        w = min(max((context.get_time() - s.t0) / self._period, 0.0), 1.0)
        return s.q_prev + w * s.dq

    @staticmethod
    def _fields(p_a, m_a, points):
        B = np.zeros((len(points), 3))
        for p, m in zip(p_a, m_a):
            B += dipole_field(m, p, points)
        return B

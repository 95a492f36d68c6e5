"""Allocation back-ends of the rod controller: coil currents or arm joint commands for the targets.

A back-end keeps its memory in the controller's state (``initial()``, a dict), declares the
controller's actuator output ports (``declare_outputs``) and solves one control tick
(``solve(memory, targets, p_m, m_m, t, period, events)``; ``events`` an
:class:`~magdrake.systems.events.EventWriter` of the controller's update, or None).
"""
from __future__ import annotations

import numpy as np

from ...models.dipole import dipole_field_and_gradient
from ...models.field_ops import force_matrix
from .directions import cross3

__all__ = ["CurrentBackend", "ArmBackend"]


class CurrentBackend:
    """Coil currents for the rod targets: ``ElectromagnetAllocator`` (bounded, eq. 34 generalised).

    With saturating cores (``source.saturating``) the allocation is solved in small-signal-
    equivalent currents c_j(i_j) within c_j(I_max) (the allocator must be built with
    ``source.equivalent_limits()``) and the coils get i_j = c_j^-1(.), so the field they make is
    the one the allocation asked for, not the linear model's 10 % more at the limit."""

    kind = "coils"

    def __init__(self, source, allocator, name: str):
        self.source, self.allocator, self.name = source, allocator, name
        self.n = source.n_inputs
        self._invert = bool(getattr(source, "saturating", False))

    def initial(self):
        # "active": the last bounded solve's active set, the warm start of the next (Context state)
        return {"currents": np.zeros(self.n), "active": np.zeros(self.n)}

    def declare_outputs(self, system, state_index):
        system.DeclareVectorOutputPort(
            "currents", self.n,
            lambda c, o: o.SetFromVector(c.get_abstract_state(state_index).get_value().backend["currents"]),
            prerequisites_of_calc={system.all_state_ticket()})

    def solve(self, memory, targets, p_m, m_m, t, period, events):
        # per-ampere [b; g] from one vectorised evaluation (the same matrix as actuation_matrix)
        per_unit = getattr(self.source, "per_unit_actuation", None)
        B_bar = per_unit(p_m) if per_unit is not None else self.source.actuation_matrix(p_m)
        res = self.allocator.solve(B_bar, m_m, targets, active_set=memory.get("active"))
        memory["active"] = res.active_set
        I = res.currents
        bg = B_bar @ I
        b, g = bg[:3], bg[3:]
        f = force_matrix(m_m) @ g
        memory["currents"] = self.source.current_for_equivalent(I) if self._invert else I
        if events is not None:
            if res.saturated_indices:
                names = [self.source.input_names[j] for j in res.saturated_indices]
                events.add(t, "saturation", f"{self.name}: currents at their limits for {names} (unconstrained "
                           f"request {res.peak_current_ratio:.3g}x the limit)", once_key=f"rodsat:{self.name}:{int(t)}")
            if res.rank < res.task_dof:
                events.add(t, "actuation_rank", f"{self.name}: actuation matrix rank {res.rank} < {res.task_dof} "
                           f"independent targets ({self.allocator.mode})", once_key=f"rodrank:{self.name}")
        return np.array([res.rank, np.linalg.norm(b), np.linalg.norm(f), np.linalg.norm(cross3(m_m, b)),
                         res.weighted_relative_residual])


class ArmBackend:
    """Arm joint commands for the rod targets: ``PermanentMagnetAllocator`` steps (eq. 33 / 27-30).

    Each tick takes ``iterations`` damped least-squares steps from the last command and ramps the
    arm's desired state [q_d, v_d] from the previous command to the new one over the period.
    """

    kind = "arms"

    def __init__(self, kinematics, allocator, q0, iterations: int = 1):
        self.kin, self.allocator = kinematics, allocator
        self.q0 = np.asarray(q0, float).copy()
        self.iterations = int(iterations)
        self.arms = list(kinematics.arms)

    def initial(self):
        return {"q_prev": self.q0.copy(), "q_cmd": self.q0.copy(), "t0": 0.0}

    def declare_outputs(self, system, state_index):
        for k, a in enumerate(self.arms):
            system.DeclareVectorOutputPort(
                f"{a.name}_desired_state", 12,
                lambda c, o, k=k: o.SetFromVector(self._desired(c.get_abstract_state(state_index).get_value(),
                                                                c.get_time(), k, system.period)),
                prerequisites_of_calc={system.all_state_ticket(), system.time_ticket()})

    @staticmethod
    def _ramp(mem, t, period):
        w = min(max((t - mem["t0"]) / period, 0.0), 1.0)
        dq = mem["q_cmd"] - mem["q_prev"]
        return mem["q_prev"] + w * dq, (dq / period if w < 1.0 else np.zeros_like(dq))

    def _desired(self, s, t, k, period):
        q, v = self._ramp(s.backend, t, period)
        return np.concatenate([q[6 * k:6 * k + 6], v[6 * k:6 * k + 6]])

    def solve(self, memory, targets, p_m, m_m, t, period, events):
        q = memory["q_cmd"].copy()
        res = None
        for _ in range(self.iterations):
            p_a, m_a, J = self.kin(q)
            res = self.allocator.step(q, p_a, m_a, J, p_m[None], m_m[None], targets[None], period)
            q = res.q_new
        q_now, _ = self._ramp(memory, t, period)
        memory.update(q_prev=q_now, q_cmd=q, t0=t)
        if events is not None:
            for k in np.flatnonzero(res.arm_singular):
                arm = self.arms[k].name
                events.add(t, "singularity", f"arm '{arm}' near a singular configuration: manipulability "
                           f"{res.manipulability[k]:.3g} < {self.allocator.manipulability_threshold:.3g}",
                           once_key=f"rodsing:{arm}:{int(t)}")
            for j in res.joint_limits_hit:
                events.add(t, "joint_limit", f"rod allocation clipped joint {j} at its limit",
                           once_key=f"rodjl:{j}:{int(t)}")
        p_a, m_a, _ = self.kin(q)
        b, G = np.zeros(3), np.zeros((3, 3))
        for pa, ma in zip(p_a, m_a):
            bk, Gk = dipole_field_and_gradient(ma, pa, p_m[None])
            b, G = b + bk[0], G + Gk[0]
        f = G.T @ m_m
        return np.array([res.sigma_min, np.linalg.norm(b), np.linalg.norm(f), np.linalg.norm(cross3(m_m, b)),
                         res.weighted_error_norm])

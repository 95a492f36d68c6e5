"""Small systems that turn plant outputs into logged signals and fluid forces.

``CapsuleStateSignals``
  Inputs: ``body_poses``, ``body_velocities`` (plant outputs).
  Inputs ``desired_<name>`` (9: p*, v*, heading*) for robots that follow a trajectory.
  Output ``signals``: per robot [x, y, z (m), heading x, y, z (unit magnet direction, world),
  axis x, y, z (body x axis: the capsule's long axis), vx, vy, vz (m/s, the plant's velocity at
  that instant), with ``log_period`` T: mean_vx, mean_vy, mean_vz (m/s, the mean velocity over
  the last log interval, (p(t) - p(t - T)) / T), and with a trajectory: desired x, y, z (m),
  desired heading]; the column names are in ``columns``.

  Why the mean velocity: a capsule lying on a wall rocks between the contact points at its two
  ends at the contact's natural frequency (~100 Hz for the default 2000 N/m point stiffness
  and a 5 g capsule), so the instantaneous velocity sampled at 100 Hz looks like noise of a
  few mm/s while the capsule creeps at a fraction of a mm/s (docs/analysis.md).  The mean over
  the log interval is that creep, and is consistent with the logged positions.  State: per
  robot the time and position of the last log instant (Context discrete state, updated at the
  log period by an unrestricted update, the kind of the logger's; NaN before the first: the
  t = 0 row gives the instantaneous velocity).

``FluidForces``: buoyancy and drag on capsules in a liquid,
  F = b e_up - c1 v - c2 |v| v,  T = -c_w w,
  with b = ``buoyancy`` (N) or, when ``buoyancy`` < 0, rho_fluid g V_capsule (Archimedes).
  Inputs ``body_poses``, ``body_velocities``; output ``spatial_forces``.
"""
from __future__ import annotations

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialForce, SpatialVelocity
from pydrake.multibody.plant import ExternallyAppliedSpatialForce
from pydrake.systems.framework import LeafSystem

from .magnetic_wrench import applied_force


class CapsuleStateSignals(LeafSystem):
    def __init__(self, robots, with_desired=(), log_period: float | None = None):
        super().__init__()
        self._robots = list(robots)
        self._with = set(with_desired)
        self._mean = log_period is not None and bool(self._robots)
        cols = []
        for h in self._robots:
            n = h.name
            cols += [f"{n}.x_m", f"{n}.y_m", f"{n}.z_m", f"{n}.heading_x", f"{n}.heading_y", f"{n}.heading_z",
                     f"{n}.axis_x", f"{n}.axis_y", f"{n}.axis_z", f"{n}.vx_mps", f"{n}.vy_mps", f"{n}.vz_mps"]
            if self._mean:
                cols += [f"{n}.mean_vx_mps", f"{n}.mean_vy_mps", f"{n}.mean_vz_mps"]
            if n in self._with:
                cols += [f"{n}.desired_x_m", f"{n}.desired_y_m", f"{n}.desired_z_m",
                         f"{n}.desired_heading_x", f"{n}.desired_heading_y", f"{n}.desired_heading_z"]
        self.columns = cols
        self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self.DeclareAbstractInputPort("body_velocities", AbstractValue.Make([SpatialVelocity()]))
        self._desired = {h.name: self.DeclareVectorInputPort(f"desired_{h.name}", 9)
                         for h in self._robots if h.name in self._with}
        if self._mean:  # per robot [t, x, y, z] of the last log instant
            self._last = self.DeclareDiscreteState(np.full(4 * len(self._robots), np.nan))
            # an unrestricted update like the logger's and the plant's own: in the same batch, so it
            # sees the state the logger logs at that instant (a discrete update would see the next)
            self.DeclarePeriodicUnrestrictedUpdateEvent(float(log_period), 0.0, self._store)
        self.DeclareVectorOutputPort("signals", len(cols), self._calc)

    def _store(self, context, state):
        poses = self.get_input_port(0).Eval(context)
        t = context.get_time()
        state.get_mutable_discrete_state(self._last).SetFromVector(np.concatenate(
            [[t, *poses[int(h.body.index())].translation()] for h in self._robots]))

    def _calc(self, context, output):
        if not self._robots:  # no capsule (a rod scenario): an empty row, without converting the
            return            # plant's body poses and velocities (two lists of every body)
        poses = self.get_input_port(0).Eval(context)
        vels = self.get_input_port(1).Eval(context)
        last = context.get_discrete_state(self._last).get_value() if self._mean else None
        t = context.get_time()
        out = np.empty(len(self.columns))
        j = 0
        for k, h in enumerate(self._robots):
            i = int(h.body.index())
            X = poses[i]
            R = X.rotation().matrix()
            m = R @ h.moment_B
            nm = np.linalg.norm(m)
            out[j:j + 3] = X.translation()
            out[j + 3:j + 6] = m / nm if nm > 0 else m
            out[j + 6:j + 9] = R[:, 0]
            out[j + 9:j + 12] = vels[i].translational()
            j += 12
            if self._mean:
                t0 = last[4 * k]
                if np.isfinite(t0) and t > t0:
                    out[j:j + 3] = (out[j - 12:j - 9] - last[4 * k + 1:4 * k + 4]) / (t - t0)
                else:  # before the first log instant, or at it: the instantaneous velocity
                    out[j:j + 3] = out[j - 3:j]
                j += 3
            if h.name in self._desired:
                d = self._desired[h.name].Eval(context)
                out[j:j + 3] = d[:3]
                out[j + 3:j + 6] = d[6:9]
                j += 6
        output.SetFromVector(out)


class FluidForces(LeafSystem):
    def __init__(self, capsules, gravity, fluid_density: float = 0.0):
        super().__init__()
        self._caps = list(capsules)
        g = np.asarray(gravity, float)
        gn = np.linalg.norm(g)
        self._up = -g / gn if gn > 0 else np.array([0.0, 0.0, 1.0])
        from ..plant.capsule import capsule_buoyancy

        self._b = [capsule_buoyancy(h.config, fluid_density, gn) for h in self._caps]
        # Per capsule, gathered once: body index, buoyancy force b e_up and the drag coefficients.
        self._terms = [(int(h.body.index()), (b * self._up).tolist(), float(h.config.drag_linear),
                        float(h.config.drag_quadratic), float(h.config.angular_drag))
                       for h, b in zip(self._caps, self._b)]
        self._bodies = [h.body.index() for h in self._caps]  # force objects are made per evaluation
        self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self._vels = self.DeclareAbstractInputPort("body_velocities", AbstractValue.Make([SpatialVelocity()]))
        self.DeclareAbstractOutputPort(
            "spatial_forces", lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]), self._calc)

    def _calc(self, context, output):
        # Python floats: one conversion per capsule instead of a handful of 3-vector numpy ops.
        vels = self._vels.Eval(context)
        out = []
        for body, (i, (b0, b1, b2), c1, c2, cw) in zip(self._bodies, self._terms):
            w0, w1, w2, v0, v1, v2 = vels[i].get_coeffs().tolist()  # [w; v]
            k = c2 * math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
            out.append(applied_force(body, np.zeros(3), np.array([-cw * w0, -cw * w1, -cw * w2]),
                                     np.array([b0 - c1 * v0 - k * v0, b1 - c1 * v1 - k * v1, b2 - c1 * v2 - k * v2])))
        output.set_value(out)


class ArmSignals(LeafSystem):
    """Logged arm signals: per arm ``<arm>`` output (9) = joint angles q (6, rad) and the
    actuating magnet's centre (3, m, world).  Inputs ``body_poses`` and ``<arm>_state`` (12)."""

    def __init__(self, plant, arms):
        super().__init__()
        self._arms = list(arms)
        self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self._states = [self.DeclareVectorInputPort(f"{a.name}_state", 12) for a in self._arms]
        for k, a in enumerate(self._arms):
            self.DeclareVectorOutputPort(a.name, 9, lambda c, o, k=k: o.SetFromVector(self._calc(c, k)))

    def _calc(self, context, k):
        poses = self.get_input_port(0).Eval(context)
        a = self._arms[k]
        q = self._states[k].Eval(context)[:6]
        return np.concatenate([q, poses[int(a.magnet_body.index())].translation()])

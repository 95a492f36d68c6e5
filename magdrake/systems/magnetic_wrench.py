"""``MagneticWrench``: field, gradient, force and torque on every robot magnet (eqs. 12-17).

For each robot magnet k with world moment m_k at world point p_k, the field and gradient are
superposed over all sources, ``B = sum_s B_s(p_k)``, ``G = sum_s G_s(p_k)``, and

    tau_k = m_k x B              (eq. 14)
    f_k   = grad(m_k . B) = G^T m_k,  f_j = sum_i m_i dB_i/dx_j   (eq. 12)

applied at the magnet point as an ``ExternallyAppliedSpatialForce`` (torque and force in the
world frame).  A source carried by a plant body (an arm-held magnet) receives the reaction
(-f, and the torque that conserves angular momentum: -(tau + (p_k - p_s) x f)), so the
system's momentum is conserved.

Ports
-----
Inputs:
  - ``body_poses``: the plant's ``body_poses`` output (list of RigidTransform).
  - ``<source>_command``: one vector port per current-driven source, size = its input count (A).
Outputs:
  - ``spatial_forces``: list of ExternallyAppliedSpatialForce, for the plant's
    ``applied_spatial_force`` input.
  - ``magnet_field``: 3M vector, T (world frame), magnets in declaration order.
  - ``magnet_gradient``: 9M vector, T/m, row-major dB_i/dx_j per magnet.
  - ``magnet_force``: 3M vector, N (world).
  - ``magnet_torque``: 3M vector, N*m (world).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce
from pydrake.systems.framework import LeafSystem

from ..models.field_sources import FieldSource


@dataclass
class RobotMagnet:
    """A magnetised robot body: moment ``moment_B`` (A*m^2) at point ``p_BM`` of body B."""

    name: str
    body_index: object
    moment_B: np.ndarray
    p_BM: np.ndarray = field(default_factory=lambda: np.zeros(3))


@dataclass
class SourceBinding:
    """A field source; ``body_index``/``X_BS`` when it is carried by a plant body."""

    source: FieldSource
    body_index: Optional[object] = None
    X_BS: RigidTransform = field(default_factory=RigidTransform)

    def world_pose(self, poses):
        """(R_WS (3, 3), p_WS (3,)) of a body-carried source from the plant's body poses, or
        (None, None) for a stationary one."""
        if self.body_index is None:
            return None, None
        X_WS = poses[int(self.body_index)] @ self.X_BS
        return X_WS.rotation().matrix(), X_WS.translation()


def declare_command_ports(system, bindings) -> dict:
    """Declare one ``<source>_command`` vector input port (size = input count) on ``system``
    per current-driven source; returns {source name: port}."""
    return {sb.source.name: system.DeclareVectorInputPort(f"{sb.source.name}_command", sb.source.n_inputs)
            for sb in bindings if sb.source.n_inputs > 0}


def _cross(a, b):
    """Row-wise cross product of (M, 3) arrays (numpy's cross is slow for small arrays)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


class MagneticWrench(LeafSystem):
    def __init__(self, magnets: Sequence[RobotMagnet], sources: Sequence[SourceBinding]):
        super().__init__()
        self._magnets = list(magnets)
        self._sources = list(sources)
        M = len(self._magnets)
        self._memo = None
        self._body_poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self._command_ports = declare_command_ports(self, self._sources)
        self.DeclareAbstractOutputPort(
            "spatial_forces", lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]),
            self._calc_spatial_forces)
        self.DeclareVectorOutputPort("magnet_field", 3 * M, lambda c, o: o.SetFromVector(self.compute(c)["B"].ravel()))
        self.DeclareVectorOutputPort("magnet_gradient", 9 * M, lambda c, o: o.SetFromVector(self.compute(c)["G"].ravel()))
        self.DeclareVectorOutputPort("magnet_force", 3 * M, lambda c, o: o.SetFromVector(self.compute(c)["f"].ravel()))
        self.DeclareVectorOutputPort("magnet_torque", 3 * M, lambda c, o: o.SetFromVector(self.compute(c)["tau"].ravel()))

    @property
    def magnets(self):
        return self._magnets

    @property
    def sources(self):
        return self._sources

    def get_command_input_port(self, source_name: str):
        return self._command_ports[source_name]

    def _magnet_states(self, poses):
        p = np.empty((len(self._magnets), 3))
        m = np.empty((len(self._magnets), 3))
        for k, mag in enumerate(self._magnets):
            X = poses[int(mag.body_index)]
            R = X.rotation().matrix()
            p[k] = X.translation() + R @ mag.p_BM
            m[k] = R @ mag.moment_B
        return p, m

    def compute(self, context) -> dict:
        """Field, gradient, force and torque at every robot magnet (all world frame).

        The result is a pure function of the input values; it is memoised on them so that the
        plant's force input and the logging outputs share one evaluation per step.
        """
        poses = self._body_poses.Eval(context)
        commands = {sb.source.name: self._command_ports[sb.source.name].Eval(context)
                    for sb in self._sources if sb.source.n_inputs > 0}
        bodies = [int(m.body_index) for m in self._magnets] + [
            int(sb.body_index) for sb in self._sources if sb.body_index is not None]
        key = b"".join([poses[i].GetAsMatrix34().tobytes() for i in bodies]
                       + [np.asarray(u, float).tobytes() for u in commands.values()])
        if self._memo is not None and self._memo[0] == key:
            return self._memo[1]
        result = self._compute(poses, commands)
        self._memo = (key, result)
        return result

    def _compute(self, poses, commands) -> dict:
        p, m = self._magnet_states(poses)
        M = len(self._magnets)
        B = np.zeros((M, 3))
        G = np.zeros((M, 3, 3))
        src_poses = []
        parts = []
        for sb in self._sources:
            u = None
            if sb.source.n_inputs > 0:
                u = commands[sb.source.name]
            R_WS, p_WS = sb.world_pose(poses)
            src_poses.append(p_WS)
            if M:
                b, g = sb.source.evaluate(p, u, R_WS, p_WS)
                B += b
                G += g
                parts.append((b, g))
            else:
                parts.append((np.zeros((0, 3)), np.zeros((0, 3, 3))))
        tau = _cross(m, B)
        f = np.einsum("kij,ki->kj", G, m)
        return dict(p=p, m=m, B=B, G=G, f=f, tau=tau, source_positions=src_poses, parts=parts)

    def _calc_spatial_forces(self, context, output):
        r = self.compute(context)
        forces = []
        for k, mag in enumerate(self._magnets):
            F = ExternallyAppliedSpatialForce()
            F.body_index = mag.body_index
            F.p_BoBq_B = mag.p_BM
            F.F_Bq_W = SpatialForce(r["tau"][k], r["f"][k])
            forces.append(F)
        # Reactions on moving sources (conservation of linear and angular momentum).
        for sb, p_s, (b, g) in zip(self._sources, r["source_positions"], r["parts"]):
            if sb.body_index is None or not self._magnets:
                continue
            # The field of this source alone determines its share of the reaction.
            f_k = np.einsum("kij,ki->kj", g, r["m"])
            t_k = _cross(r["m"], b)
            f_total = -f_k.sum(axis=0)
            t_total = -(t_k + _cross(r["p"] - p_s, f_k)).sum(axis=0)
            F = ExternallyAppliedSpatialForce()
            F.body_index = sb.body_index
            F.p_BoBq_B = sb.X_BS.translation()
            F.F_Bq_W = SpatialForce(t_total, f_total)
            forces.append(F)
        output.set_value(forces)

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

Cost (see docs/benchmarks.md, "Where a capsule step's time goes"): the evaluation is a Drake
cache entry on the inputs, so the force output and the logged outputs share it; with at most
``SCALAR_MAGNETS`` robot magnets and ``SCALAR_PAIRS`` magnet-dipole pairs (every capsule scenario)
the poses, dipole fields, forces, torques and reactions are done in plain Python floats
(``dipole_field_and_gradient_at``: the same formulas and operation order as the array kernels),
several times cheaper than numpy on a handful of 3-vectors; stationary coil sets made of loops
are evaluated by one call of the compiled loop kernel (``models/loop_kernel.py``) at all magnets.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce
from pydrake.systems.framework import LeafSystem, ValueProducer

from ..models.dipole import dipole_field_and_gradient_at, dipoles_field_and_gradient
from ..models.field_sources import DipoleSource, FieldSource, LinearCurrentSource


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


#: The float path is used up to this many robot magnets and (robot magnet, dipole source) pairs.
SCALAR_MAGNETS = 4
SCALAR_PAIRS = 16


def _coil_plan(src):
    """(LoopSet, A-turns per ampere, input index, current law, loop_kernel module) of stationary
    coils made of loops when the compiled loop kernel is available, else None."""
    plan = src.loop_plan() if isinstance(src, LinearCurrentSource) else None
    if plan is None:
        return None
    from ..models.loop import compiled_kernel

    kernel = compiled_kernel()
    return None if kernel is None else (*plan, kernel)


def _is_identity(X_BS: RigidTransform) -> bool:
    return bool(np.array_equal(X_BS.GetAsMatrix34(), np.eye(3, 4)))


class _Scalar:
    """The result of the float path: per magnet k lists B[k] (3), G[k] (9, row-major), f[k],
    tau[k], p[k], m[k]; per source s its world position and its (B, G) at every magnet; and the
    reaction wrench (t, f) of every body-carried source."""

    __slots__ = ("p", "m", "B", "G", "f", "tau", "src_p", "parts", "reactions")

    def as_dict(self, S: int) -> dict:
        M = len(self.p)
        arr = lambda v, *shape: np.array(v, dtype=float).reshape(*shape)  # noqa: E731
        return dict(p=arr(self.p, M, 3), m=arr(self.m, M, 3), B=arr(self.B, M, 3), G=arr(self.G, M, 3, 3),
                    f=arr(self.f, M, 3), tau=arr(self.tau, M, 3),
                    source_positions=[None if q is None else np.array(q, dtype=float) for q in self.src_p],
                    parts=[(arr([b for b, _ in self.parts[s]], M, 3), arr([g for _, g in self.parts[s]], M, 3, 3))
                           for s in range(S)])


def applied_force(body_index, p_BoBq_B, torque, force) -> ExternallyAppliedSpatialForce:
    """A new ``ExternallyAppliedSpatialForce`` on ``body_index`` at ``p_BoBq_B`` (3, m, body
    frame) with torque (3, N*m) and force (3, N) in world.  Made per evaluation: an output calc
    never changes the system."""
    F = ExternallyAppliedSpatialForce()
    F.body_index = body_index
    F.p_BoBq_B = p_BoBq_B
    F.F_Bq_W = SpatialForce(torque, force)
    return F


class MagneticWrench(LeafSystem):
    """See the module docstring.  Per step the work is one pass over the magnets and sources:
    body poses are read once, then either the float path (at most ``SCALAR_MAGNETS`` magnets:
    :meth:`_compute_scalar`) or the array path (:meth:`_compute`: all permanent-magnet sources in
    one vectorised dipole call, ``dipoles_field_and_gradient``).  Both evaluate coil sources with
    ``LinearCurrentSource.field_and_gradient`` (every loop once).  The result is a cache entry on
    the input ports, so the force output and the logged outputs share one evaluation."""

    def __init__(self, magnets: Sequence[RobotMagnet], sources: Sequence[SourceBinding]):
        super().__init__()
        self._magnets = list(magnets)
        self._sources = list(sources)
        M = len(self._magnets)
        # Static per-magnet and per-source data, gathered once.
        self._mag_bodies = [int(m.body_index) for m in self._magnets]
        self._p_BM = np.array([np.asarray(m.p_BM, float).reshape(3) for m in self._magnets]).reshape(M, 3)
        self._m_B = np.array([np.asarray(m.moment_B, float).reshape(3) for m in self._magnets]).reshape(M, 3)
        self._src_bodies = [int(sb.body_index) for sb in self._sources if sb.body_index is not None]
        self._key_bodies = self._mag_bodies + self._src_bodies
        self._X_BS = [sb.X_BS.GetAsMatrix34() if sb.body_index is not None else None for sb in self._sources]
        # Dipole sources (fixed or body-carried) are evaluated together; the rest one by one.
        self._dipoles = [i for i, sb in enumerate(self._sources) if type(sb.source) is DipoleSource]
        self._body_poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self._command_ports = declare_command_ports(self, self._sources)
        self._commanded = [(sb.source.name, self._command_ports[sb.source.name]) for sb in self._sources
                           if sb.source.n_inputs > 0]
        # Application points (body index, p_BoBq_B); the force objects are made per evaluation.
        self._force_points = [(mag.body_index, np.asarray(mag.p_BM, float)) for mag in self._magnets]
        self._reactions = []  # (source index, application point) for body-carried sources
        for i, sb in enumerate(self._sources):
            if sb.body_index is not None and M:
                self._reactions.append((i, (sb.body_index, sb.X_BS.translation())))
        self._scalar = self._scalar_plan() if 0 < M <= SCALAR_MAGNETS and self._sources \
            and M * len(self._dipoles) <= SCALAR_PAIRS else None
        self._result = self.DeclareCacheEntry(
            "magnetic field, gradient and wrench at the robot magnets",
            ValueProducer(allocate=lambda: AbstractValue.Make(object()), calc=self._calc_result),
            {self.all_input_ports_ticket()})
        self.DeclareAbstractOutputPort(
            "spatial_forces", lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]),
            self._calc_spatial_forces)
        for name, n, key in (("magnet_field", 3, "B"), ("magnet_gradient", 9, "G"), ("magnet_force", 3, "f"),
                             ("magnet_torque", 3, "tau")):
            self.DeclareVectorOutputPort(name, n * M, lambda c, o, key=key: o.SetFromVector(self._flat(c, key)))

    @property
    def magnets(self):
        return self._magnets

    @property
    def sources(self):
        return self._sources

    def get_command_input_port(self, source_name: str):
        return self._command_ports[source_name]

    # -- evaluation -----------------------------------------------------------------------------
    def _calc_result(self, context, value):
        poses = self._body_poses.Eval(context)
        commands = {name: port.Eval(context) for name, port in self._commanded}
        if self._scalar is not None:
            value.set_value(self._compute_scalar(poses, commands))
            return
        X = [poses[i].GetAsMatrix34() for i in self._key_bodies]
        value.set_value(self._compute(X, commands))

    def compute(self, context) -> dict:
        """Field, gradient, force and torque at every robot magnet (all world frame): a dict of
        arrays p, m, B (M, 3), G (M, 3, 3), f, tau (M, 3), source_positions (per source, None
        when stationary) and parts (per source, its (B, G) at the magnets).

        A pure function of the input values, held in a cache entry of ``context`` (computed once
        per change of the inputs)."""
        r = self._result.Eval(context)
        return r.as_dict(len(self._sources)) if isinstance(r, _Scalar) else r

    def _flat(self, context, key):
        r = self._result.Eval(context)
        if isinstance(r, _Scalar):
            v = getattr(r, key)
            return np.array(v, dtype=float).reshape(-1) if v else np.zeros(0)
        return r[key].ravel()

    def _scalar_plan(self):
        """Per-source constants of the float path: (source, world moment and position of a fixed
        dipole or the moment in S of a carried one, pose index of the carrying body, X_BS as
        nested lists when not the identity)."""
        plan = []
        j = len(self._magnets)
        for sb, X_BS in zip(self._sources, self._X_BS):
            src = sb.source
            dip = type(src) is DipoleSource
            if X_BS is None:
                plan.append((sb, dip, src.moment_S.tolist() if dip else None,
                             src.position.tolist() if dip else _coil_plan(src), None, None))
                continue
            plan.append((sb, dip, src.moment_S.tolist() if dip else None, None, j,
                         None if _is_identity(sb.X_BS) else X_BS.tolist()))
            j += 1
        return (plan, self._p_BM.tolist(), self._m_B.tolist(), [i for i, _ in self._reactions])

    def _compute_scalar(self, poses, commands) -> _Scalar:
        """The float path: the quantities of :meth:`_compute` with the same formulas and the same
        order of operations (up to the summation order of 3-term dot products), in Python floats.
        Permanent magnets go through ``dipole_field_and_gradient_at``; other sources (coils) are
        evaluated by their own array methods at the magnet points and summed in source order."""
        plan, p_BM, m_B, reactions = self._scalar
        X = [poses[i].GetAsMatrix34().tolist() for i in self._key_bodies]
        P, Mm = [], []
        for k, (r0, r1, r2) in enumerate(X[:len(p_BM)]):
            b0, b1, b2 = p_BM[k]
            P.append((r0[3] + (r0[0] * b0 + r0[1] * b1 + r0[2] * b2), r1[3] + (r1[0] * b0 + r1[1] * b1 + r1[2] * b2),
                      r2[3] + (r2[0] * b0 + r2[1] * b1 + r2[2] * b2)))
            u0, u1, u2 = m_B[k]
            Mm.append((r0[0] * u0 + r0[1] * u1 + r0[2] * u2, r1[0] * u0 + r1[1] * u1 + r1[2] * u2,
                       r2[0] * u0 + r2[1] * u1 + r2[2] * u2))
        M = len(P)
        points = None
        src_p, parts = [], []
        for sb, dip, mS, pos, j, XBS in plan:
            if j is None:
                rows = None
                src_p.append(None)
            else:
                rows = X[j]
                if XBS is not None:  # X_WS = X_WB X_BS
                    rows = [[r[0] * XBS[0][c] + r[1] * XBS[1][c] + r[2] * XBS[2][c] for c in range(3)]
                            + [r[0] * XBS[0][3] + r[1] * XBS[1][3] + r[2] * XBS[2][3] + r[3]] for r in rows]
                src_p.append((rows[0][3], rows[1][3], rows[2][3]))
            if not dip:  # a coil set (or another array source) at all magnet points at once
                if points is None:
                    points = np.array(P, dtype=float)
                src = sb.source
                u = commands[src.name] if src.n_inputs > 0 else None
                if pos is not None:  # stationary coils made of loops: the compiled kernel directly
                    ls, weights, index, law, kernel = pos
                    ueff = np.zeros(src.n_inputs) if u is None else (law(u) if law is not None else u)
                    status, b, g = kernel.combine(ls.centers, ls.axes, ls.radii, (weights * ueff[index])[None],
                                                  points, True)
                    if status != kernel.OK:  # the checked path raises the error
                        b, g = src.field_and_gradient(points, u)
                elif isinstance(src, LinearCurrentSource) and rows is None:
                    b, g = src.field_and_gradient(points, u)
                else:
                    R_WS = None if rows is None else np.array([r[:3] for r in rows], dtype=float)
                    b, g = src.evaluate(points, u, R_WS, None if rows is None else np.array(src_p[-1]))
                parts.append(list(zip(map(tuple, np.asarray(b).reshape(M, 3).tolist()),
                                      np.asarray(g).reshape(M, 9).tolist())))
                continue
            if rows is None:  # fixed dipole: world moment and position
                (mx, my, mz), (sx, sy, sz) = mS, pos
            else:
                r0, r1, r2 = rows
                u0, u1, u2 = mS
                mx = r0[0] * u0 + r0[1] * u1 + r0[2] * u2
                my = r1[0] * u0 + r1[1] * u1 + r1[2] * u2
                mz = r2[0] * u0 + r2[1] * u1 + r2[2] * u2
                sx, sy, sz = src_p[-1]
            per = []
            for px, py, pz in P:
                bx, by, bz, g = dipole_field_and_gradient_at(mx, my, mz, sx, sy, sz, px, py, pz)
                per.append(((bx, by, bz), g))
            parts.append(per)
        out = _Scalar()
        out.p, out.m, out.src_p, out.parts = P, Mm, src_p, parts
        out.B, out.G, out.f, out.tau = [], [], [], []
        for k, (m0, m1, m2) in enumerate(Mm):
            (bx, by, bz), g = parts[0][k]
            g = list(g)
            for per in parts[1:]:
                (cx, cy, cz), h = per[k]
                bx += cx
                by += cy
                bz += cz
                g = [a + b for a, b in zip(g, h)]
            out.B.append((bx, by, bz))
            out.G.append(g)
            # f_j = sum_i G_ij m_i (eq. 12), tau = m x B (eq. 14)
            out.f.append((g[0] * m0 + g[3] * m1 + g[6] * m2, g[1] * m0 + g[4] * m1 + g[7] * m2,
                          g[2] * m0 + g[5] * m1 + g[8] * m2))
            out.tau.append((m1 * bz - m2 * by, m2 * bx - m0 * bz, m0 * by - m1 * bx))
        # Reactions on body-carried sources: -sum_k f_sk and -sum_k [m_k x B_s(p_k) + (p_k - p_s) x f_sk].
        out.reactions = []
        for i in reactions:
            sx, sy, sz = src_p[i]
            fx = fy = fz = tx = ty = tz = 0.0
            for k, (m0, m1, m2) in enumerate(Mm):
                (bx, by, bz), g = parts[i][k]
                f0 = g[0] * m0 + g[3] * m1 + g[6] * m2
                f1 = g[1] * m0 + g[4] * m1 + g[7] * m2
                f2 = g[2] * m0 + g[5] * m1 + g[8] * m2
                dx, dy, dz = P[k][0] - sx, P[k][1] - sy, P[k][2] - sz
                tx += (m1 * bz - m2 * by) + (dy * f2 - dz * f1)
                ty += (m2 * bx - m0 * bz) + (dz * f0 - dx * f2)
                tz += (m0 * by - m1 * bx) + (dx * f1 - dy * f0)
                fx += f0
                fy += f1
                fz += f2
            out.reactions.append((-tx, -ty, -tz, -fx, -fy, -fz))
        return out

    def _compute(self, X, commands) -> dict:
        """``X``: 3x4 world poses of the magnets' bodies then of the source-carrying bodies."""
        M = len(self._magnets)
        if M:
            A = np.array(X[:M])  # (M, 3, 4)
            R = A[:, :, :3]
            p = A[:, :, 3] + np.einsum("kij,kj->ki", R, self._p_BM)
            m = np.einsum("kij,kj->ki", R, self._m_B)
        else:
            p = np.zeros((0, 3))
            m = np.zeros((0, 3))
        # World poses of body-carried sources (X_WS = X_WB X_BS).
        src_R, src_p = [], []
        j = M
        for sb, X_BS in zip(self._sources, self._X_BS):
            if X_BS is None:
                src_R.append(None)
                src_p.append(None)
                continue
            X_WB = X[j]
            j += 1
            src_R.append(X_WB[:, :3] @ X_BS[:, :3])
            src_p.append(X_WB[:, :3] @ X_BS[:, 3] + X_WB[:, 3])
        parts = [None] * len(self._sources)
        if M:
            if self._dipoles:
                moments = np.empty((len(self._dipoles), 3))
                positions = np.empty((len(self._dipoles), 3))
                for r, i in enumerate(self._dipoles):
                    moments[r], positions[r] = self._sources[i].source.world_moment_and_position(src_R[i], src_p[i])
                b, g = dipoles_field_and_gradient(moments, positions, p)
                for r, i in enumerate(self._dipoles):
                    parts[i] = (b[r], g[r])
            for i, sb in enumerate(self._sources):
                if parts[i] is not None:
                    continue
                u = commands[sb.source.name] if sb.source.n_inputs > 0 else None
                if isinstance(sb.source, LinearCurrentSource) and sb.body_index is None:
                    parts[i] = sb.source.field_and_gradient(p, u)
                else:
                    parts[i] = sb.source.evaluate(p, u, src_R[i], src_p[i])
            B = parts[0][0].copy() if parts else np.zeros((M, 3))
            G = parts[0][1].copy() if parts else np.zeros((M, 3, 3))
            for b, g in parts[1:]:
                B += b
                G += g
        else:
            B = np.zeros((0, 3))
            G = np.zeros((0, 3, 3))
            parts = [(np.zeros((0, 3)), np.zeros((0, 3, 3))) for _ in self._sources]
        tau = _cross(m, B)
        f = np.einsum("kij,ki->kj", G, m)
        return dict(p=p, m=m, B=B, G=G, f=f, tau=tau, source_positions=src_p, parts=parts)

    def _calc_spatial_forces(self, context, output):
        r = self._result.Eval(context)
        if isinstance(r, _Scalar):
            out = [applied_force(b, pt, np.array(t), np.array(f)) for (b, pt), t, f in zip(self._force_points, r.tau, r.f)]
            out += [applied_force(b, pt, np.array(w[:3]), np.array(w[3:]))
                    for (_, (b, pt)), w in zip(self._reactions, r.reactions)]
            output.set_value(out)
            return
        tau, f = r["tau"], r["f"]
        out = [applied_force(b, pt, tau[k], f[k]) for k, (b, pt) in enumerate(self._force_points)]
        # Reactions on moving sources (conservation of linear and angular momentum).  The field
        # of each source alone determines its share: f_s = sum_k G_s(p_k)^T m_k and
        # t_s = sum_k [m_k x B_s(p_k) + (p_k - p_s) x f_sk], applied as -f_s, -t_s.
        if self._reactions:
            m, p = r["m"], r["p"]
            idx = [i for i, _ in self._reactions]
            b = np.stack([r["parts"][i][0] for i in idx])  # (S, M, 3)
            g = np.stack([r["parts"][i][1] for i in idx])  # (S, M, 3, 3)
            ps = np.stack([r["source_positions"][i] for i in idx])  # (S, 3)
            f_k = np.einsum("skij,ki->skj", g, m)
            t_k = _cross(m[None], b) + _cross(p[None] - ps[:, None], f_k)
            f_total = -f_k.sum(axis=1)
            t_total = -t_k.sum(axis=1)
            out += [applied_force(b, pt, t_s, f_s) for (_, (b, pt)), t_s, f_s in zip(self._reactions, t_total, f_total)]
        output.set_value(out)

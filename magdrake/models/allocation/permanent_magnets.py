"""Joint increments for arm-carried permanent magnets: one damped least-squares step per control
tick on the analytically linearised map y(q) (see :mod:`magdrake.models.allocation`)."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, List, Optional, Sequence

import numpy as np

from ..field_ops import force_matrix, gradient_to_g5, torque_matrix
from ..pid import orientation_error
from .magnet_pose import magnet_pose_jacobian
from .targets import BLOCK_DOF, FIELD_REF, GRADIENT_REF, block_weights, parse_mode, positive, rows3


@dataclass
class ArmAllocation:
    """Result of one :meth:`PermanentMagnetAllocator.step` (or of :meth:`~PermanentMagnetAllocator.solve`)."""

    dq: np.ndarray  # (n_q,) joint increment
    q_new: np.ndarray  # q + dq
    mode: str
    y: np.ndarray  # (R, rows_per_robot) achieved at q (bhat rows: unit field direction)
    y_target: np.ndarray  # (R, rows_per_robot)
    error: np.ndarray  # (R*rows,) task error at q (bhat rows: tangent rotation error, rad)
    weighted_error_norm: float  # |W^(1/2) e| at q
    predicted_weighted_error_norm: float  # |W^(1/2) (e - J dq)| (linear prediction)
    heading_error: Optional[np.ndarray]  # (R,) rad, bhat mode
    field_error: Optional[np.ndarray]  # (R,) T
    torque_error: Optional[np.ndarray]  # (R,) N m
    force_error: Optional[np.ndarray]  # (R,) N
    targets_met: bool  # every block's weighted error norm <= tolerance
    jacobian: np.ndarray  # dy/dq (R*rows, n_q), unweighted
    manipulability: np.ndarray  # (K,) per magnet's arm, prod of singular values of J_arm
    arm_sigma_min: np.ndarray  # (K,)
    arm_singular: np.ndarray  # (K,) bool, manipulability < threshold
    sigma_min: float  # r-th singular value of the weighted dy/dq, r = min(task dof, n_q)
    sigma_min_magnetic: float  # same for dy/dxi (all magnet twists, before the arms)
    task_dof: int
    damping: float  # lambda^2 used
    step_scale: float  # <= 1, uniform scaling applied for the joint-increment limit
    joint_limits_hit: List[int]
    events: List[str] = field(default_factory=list)
    iterations: int = 1
    converged: bool = False


class PermanentMagnetAllocator:
    """Damped least-squares joint increments for arm-carried actuating magnets (eqs. 27-30, 33).

    Parameters
    ----------
    mode : target blocks per robot, "bhat_force" (default; [b^*; f*], eq. 27), "torque_force",
        "bhat", "torque", "field_force", "field", ... ("_"-joined from bhat/field/torque/force).
    joint_lower, joint_upper : (n_q,) position limits (None = unlimited).
    max_joint_speed : scalar or (n_q,) |dq_i| <= max_joint_speed_i * dt (rad/s or m/s).
    damping_max : lambda_max (weighted units) of the adaptive damping
        lambda^2 = lambda_max^2 (1 - (sigma_min/eps)^2) for sigma_min < eps, else damping_min^2.
    singular_threshold : eps of the adaptive damping (weighted task units per joint unit).
    damping_min : constant damping floor.
    manipulability_threshold : per-arm w below which a singularity event is raised.
    heading_weight, field_ref, gradient_ref, torque_ref, force_ref : row weights (module docstring).
    tolerance : targets are met when each block's weighted error norm is <= tolerance.
    arm_joints : optional list (per magnet) of joint indices of its arm, for the manipulability;
        default: all joints for one magnet, else the non-zero columns of each magnet's Jacobian
        (a revolute or prismatic joint's column never vanishes on its own arm).
    min_magnet_distance, separation_ref : with several magnets, each pair closer than
        min_magnet_distance (m) adds the task row (d_min - |p_i - p_j|) / separation_ref, pushing
        the magnets (and the arms carrying them) apart; 0 disables it.
    posture, posture_gain : redundancy resolution. With a posture q_h (n_q,), each step adds the
        null-space motion (I - J^+ J) k (q_h - q), k = posture_gain per step, which pulls the
        arms towards q_h without disturbing the magnetic task to first order (keeps several arms
        spread apart and away from joint limits).
    """

    def __init__(self, mode: str = "bhat_force", joint_lower=None, joint_upper=None, max_joint_speed=1.0,
                 damping_max: float = 0.05, singular_threshold: float = 0.01, damping_min: float = 0.0,
                 manipulability_threshold: float = 1e-3, heading_weight: float = 1.0,
                 field_ref: float = FIELD_REF, gradient_ref: float = GRADIENT_REF,
                 torque_ref: Optional[float] = None, force_ref: Optional[float] = None,
                 tolerance: float = 0.01, arm_joints: Optional[Sequence[Sequence[int]]] = None,
                 posture=None, posture_gain: float = 0.0, min_magnet_distance: float = 0.0,
                 separation_ref: float = 0.005):
        self.mode = mode
        if not (np.isfinite(min_magnet_distance) and min_magnet_distance >= 0):
            raise ValueError(f"min_magnet_distance must be >= 0 (m), got {min_magnet_distance}")
        self.min_magnet_distance = float(min_magnet_distance)
        self.separation_ref = positive(separation_ref, "separation_ref")
        self.posture = None if posture is None else np.asarray(posture, dtype=float)
        if not (np.isfinite(posture_gain) and 0.0 <= posture_gain <= 1.0):
            raise ValueError(f"posture_gain must be in [0, 1], got {posture_gain}")
        self.posture_gain = float(posture_gain)
        self.blocks = parse_mode(mode, ("bhat", "field", "torque", "force"))
        if "bhat" in self.blocks and "field" in self.blocks:
            raise ValueError("mode must not contain both 'bhat' and 'field'")
        self.joint_lower = None if joint_lower is None else np.asarray(joint_lower, dtype=float)
        self.joint_upper = None if joint_upper is None else np.asarray(joint_upper, dtype=float)
        if (self.joint_lower is not None and self.joint_upper is not None
                and (self.joint_lower.shape != self.joint_upper.shape or np.any(self.joint_lower > self.joint_upper))):
            raise ValueError("joint_lower and joint_upper must have equal shapes and joint_lower <= joint_upper")
        msp = np.asarray(max_joint_speed, dtype=float)
        if not np.all(np.isfinite(msp)) or np.any(msp <= 0):
            raise ValueError(f"max_joint_speed must be positive, got {max_joint_speed}")
        self.max_joint_speed = msp
        for name, v in (("damping_max", damping_max), ("damping_min", damping_min)):
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be >= 0, got {v}")
        self.damping_max = float(damping_max)
        self.damping_min = float(damping_min)
        self.singular_threshold = positive(singular_threshold, "singular_threshold")
        if not (np.isfinite(manipulability_threshold) and manipulability_threshold >= 0):
            raise ValueError(f"manipulability_threshold must be >= 0, got {manipulability_threshold}")
        self.manipulability_threshold = float(manipulability_threshold)
        self.heading_weight = positive(heading_weight, "heading_weight")
        self.field_ref = positive(field_ref, "field_ref")
        self.gradient_ref = positive(gradient_ref, "gradient_ref")
        self.torque_ref = positive(torque_ref, "torque_ref", True)
        self.force_ref = positive(force_ref, "force_ref", True)
        self.tolerance = positive(tolerance, "tolerance")
        self.arm_joints = None if arm_joints is None else [np.asarray(a, dtype=int) for a in arm_joints]

    @property
    def rows_per_robot(self) -> int:
        return 3 * len(self.blocks)

    # ------------------------------------------------------------------------------------------
    def task(self, magnet_positions, magnet_moments, robot_positions, robot_moments):
        """Task values and their pose Jacobian.

        Returns y (R, rows), J_xi (R*rows, 6K) = dy/d[xi_1 .. xi_K] with xi_k = [dtheta_k; dp_k],
        and the superposed field b (R, 3) and gradient G (R, 3, 3) at the robots.
        For bhat rows y = b/|b| and dy = (I - b^ b^^T)/|b| db; torque rows S(m_r) b; force rows
        M_G(m_r) g (eq. 13) with g from eq. 7.
        """
        pa = rows3(magnet_positions, "magnet_positions")
        K = pa.shape[0]
        ma = rows3(magnet_moments, "magnet_moments", K)
        pr = rows3(robot_positions, "robot_positions")
        R = pr.shape[0]
        mr = rows3(robot_moments, "robot_moments", R)
        b = np.zeros((R, 3))
        G = np.zeros((R, 3, 3))
        db = np.zeros((R, 3, 6 * K))
        dG = np.zeros((R, 3, 3, 6 * K))
        for k in range(K):
            bk, Gk, dbk, dGk = magnet_pose_jacobian(pa[k], ma[k], pr)
            b += bk
            G += Gk
            db[:, :, 6 * k:6 * k + 6] = dbk
            dG[:, :, :, 6 * k:6 * k + 6] = dGk
        rows = self.rows_per_robot
        y = np.zeros((R, rows))
        J = np.zeros((R * rows, 6 * K))
        for j in range(R):
            for i, blk in enumerate(self.blocks):
                sl = slice(3 * i, 3 * i + 3)
                js = slice(j * rows + 3 * i, j * rows + 3 * i + 3)
                if blk == "field":
                    y[j, sl] = b[j]
                    J[js] = db[j]
                elif blk == "bhat":
                    nb = np.linalg.norm(b[j])
                    if nb > 0:
                        bh = b[j] / nb
                        y[j, sl] = bh
                        J[js] = (np.eye(3) - np.outer(bh, bh)) @ db[j] / nb
                elif blk == "torque":
                    S = torque_matrix(mr[j])
                    y[j, sl] = S @ b[j]
                    J[js] = S @ db[j]
                else:
                    MG = force_matrix(mr[j])
                    y[j, sl] = MG @ gradient_to_g5(G[j])
                    J[js] = MG @ gradient_to_g5(np.moveaxis(dG[j], -1, 0)).T
        return y, J, b, G

    def _weights(self, robot_moments):
        mr = rows3(robot_moments, "robot_moments")
        return np.concatenate([block_weights(self.blocks, float(np.linalg.norm(m)), self.heading_weight,
                                              self.field_ref, self.torque_ref, self.force_ref,
                                              self.gradient_ref) for m in mr])

    def _targets(self, targets, R):
        t = np.asarray(targets, dtype=float)
        rows = self.rows_per_robot
        if t.size != R * rows or not np.all(np.isfinite(t)):
            raise ValueError(f"targets must be finite with shape ({R}, {rows}) for mode {self.mode!r} "
                             f"and {R} robot(s), got {t.shape}")
        t = t.reshape(R, rows).copy()
        if "bhat" in self.blocks:
            i = self.blocks.index("bhat")
            n = np.linalg.norm(t[:, 3 * i:3 * i + 3], axis=1)
            if np.any(n == 0):
                raise ValueError("targets: the desired field direction (bhat) must be non-zero")
            t[:, 3 * i:3 * i + 3] /= n[:, None]
        return t

    def _errors(self, y, t):
        """Task error e (flat) with geodesic tangent errors on bhat rows, and per-block norms."""
        e = (t - y).copy()
        R = y.shape[0]
        norms = {}
        for i, blk in enumerate(self.blocks):
            sl = slice(3 * i, 3 * i + 3)
            if blk == "bhat":
                ok = np.linalg.norm(y[:, sl], axis=1) > 0
                ang = np.full(R, np.pi)
                if np.any(ok):
                    rot = orientation_error(y[ok, sl], t[ok, sl])
                    e[ok, sl] = np.cross(rot, y[ok, sl])  # tangent at b^ towards b^*, |.| = angle
                    ang[ok] = np.linalg.norm(rot, axis=1)
                norms[blk] = ang
            else:
                norms[blk] = np.linalg.norm(e[:, sl], axis=1)
        return e.ravel(), norms

    def _arm_jacobians(self, magnet_jacobians, K, nq):
        Ja = np.asarray(magnet_jacobians, dtype=float)
        if Ja.ndim == 2:
            Ja = Ja[None]
        if Ja.shape != (K, 6, nq) or not np.all(np.isfinite(Ja)):
            raise ValueError(f"magnet_jacobians must be finite with shape ({K}, 6, {nq}) (rows [omega; v] "
                             f"per magnet), got {Ja.shape}")
        return Ja

    def _step_bounds(self, q, dt):
        nq = q.shape[0]
        if self.max_joint_speed.ndim != 0 and self.max_joint_speed.shape != (nq,):
            raise ValueError(f"max_joint_speed must be a scalar or have shape ({nq},), "
                             f"got {self.max_joint_speed.shape}")
        msp = np.broadcast_to(self.max_joint_speed, (nq,))
        dmax = msp * dt
        lo, hi = -dmax.copy(), dmax.copy()
        for lim, name in ((self.joint_lower, "joint_lower"), (self.joint_upper, "joint_upper")):
            if lim is not None and lim.shape != (nq,):
                raise ValueError(f"{name} must have shape ({nq},), got {lim.shape}")
        if self.joint_lower is not None:
            lo = np.maximum(lo, self.joint_lower - q)
        if self.joint_upper is not None:
            hi = np.minimum(hi, self.joint_upper - q)
        bad = lo > hi  # q outside its limits by more than one step: move back at full speed
        if np.any(bad):
            back = np.where(lo > 0, np.minimum(lo, dmax), -np.minimum(-hi, dmax))
            lo[bad] = hi[bad] = back[bad]
        return lo, hi, dmax

    def _separation_rows(self, magnet_positions, Ja, K):
        """Rows (weighted) and errors pushing apart magnet pairs closer than min_magnet_distance."""
        if self.min_magnet_distance <= 0 or K < 2:
            return None, None
        P = np.asarray(magnet_positions, dtype=float)
        rows, errs = [], []
        for i in range(K):
            for j in range(i + 1, K):
                dvec = P[i] - P[j]
                dist = float(np.linalg.norm(dvec))
                if 0 < dist < self.min_magnet_distance:
                    u = dvec / dist  # d|p_i - p_j| = u . (v_i - v_j); rows 3:6 of J are v
                    rows.append(u @ (Ja[i][3:6] - Ja[j][3:6]) / self.separation_ref)
                    errs.append((self.min_magnet_distance - dist) / self.separation_ref)
        if not rows:
            return None, None
        return np.array(rows), np.array(errs)

    def _damped_solve(self, Jw, e, r):
        """dq = sum_i s_i/(s_i^2 + lam^2) v_i u_i^T e over the first r singular values."""
        if Jw.shape[1] == 0:
            return np.zeros(0), 0.0, float("inf")
        U, s, Vt = np.linalg.svd(Jw, full_matrices=False)
        r = min(r, s.size)
        smin = float(s[r - 1]) if r > 0 else 0.0
        lam2 = self.damping_min**2
        if smin < self.singular_threshold:
            lam2 = max(lam2, self.damping_max**2 * (1.0 - (smin / self.singular_threshold) ** 2))
        keep = np.arange(s.size) < r
        keep &= s > 1e-12 * (s[0] if s.size else 0.0)
        if lam2 > 0:
            f = np.where(keep, s / (s**2 + lam2), 0.0)
        else:
            f = np.where(keep, 1.0 / np.where(keep, s, 1.0), 0.0)
        return Vt.T @ (f * (U.T @ e)), lam2, smin

    def step(self, q, magnet_positions, magnet_moments, magnet_jacobians, robot_positions, robot_moments,
             targets, dt: float) -> ArmAllocation:
        """One damped least-squares increment of the joints (eqs. 29-30 / 33 with damping and limits).

        q (n_q,); magnet_positions / magnet_moments (K, 3) world; magnet_jacobians (K, 6, n_q) with
        rows [omega; v] of each magnet frame (e.g. Drake CalcJacobianSpatialVelocity wrt qdot);
        robot_positions / robot_moments (R, 3); targets (R, rows_per_robot); dt > 0 (s) sets the
        joint-increment limit max_joint_speed * dt.
        """
        q = np.asarray(q, dtype=float)
        if q.ndim != 1 or not np.all(np.isfinite(q)):
            raise ValueError(f"q must be a finite (n_q,) vector, got shape {q.shape}")
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be > 0 (s), got {dt}")
        nq = q.shape[0]
        y, Jxi, _, _ = self.task(magnet_positions, magnet_moments, robot_positions, robot_moments)
        R = y.shape[0]
        K = Jxi.shape[1] // 6
        Ja = self._arm_jacobians(magnet_jacobians, K, nq)
        t = self._targets(targets, R)
        e, norms = self._errors(y, t)
        w = self._weights(robot_moments)
        J = sum(Jxi[:, 6 * k:6 * k + 6] @ Ja[k] for k in range(K))
        Jw = w[:, None] * J
        ew = w * e
        task_dof = R * sum(BLOCK_DOF[b] for b in self.blocks)
        events = []
        sep_rows, sep_err = self._separation_rows(magnet_positions, Ja, K)
        if sep_rows is not None:
            Jw = np.vstack([Jw, sep_rows])
            ew = np.concatenate([ew, sep_err])
            task_dof += len(sep_err)
            events.append(f"magnets closer than min_magnet_distance {self.min_magnet_distance} m: "
                          f"{len(sep_err)} separation row(s) active")
        r_all = min(task_dof, nq)

        # diagnostics: arms and Jacobians
        manip = np.zeros(K)
        arm_smin = np.zeros(K)
        for k in range(K):
            if self.arm_joints is not None:
                cols = self.arm_joints[k]
            elif K == 1:
                cols = np.arange(nq)
            else:  # a revolute or prismatic joint's column is never zero on its own arm
                cols = np.flatnonzero(np.any(Ja[k] != 0, axis=0))
            sv = np.linalg.svd(Ja[k][:, cols], compute_uv=False) if len(cols) else np.zeros(1)
            manip[k] = float(np.prod(sv[:min(6, len(cols))])) if len(cols) else 0.0
            arm_smin[k] = float(sv[min(6, len(cols)) - 1]) if len(cols) else 0.0
        arm_sing = manip < self.manipulability_threshold
        for k in np.flatnonzero(arm_sing):
            events.append(f"arm singularity: magnet {k} arm manipulability {manip[k]:.3g} < "
                          f"{self.manipulability_threshold:.3g} (sigma_min {arm_smin[k]:.3g})")
        s_task = np.linalg.svd(Jw, compute_uv=False)
        sigma_min = float(s_task[r_all - 1]) if r_all > 0 else 0.0
        s_mag = np.linalg.svd(w[:, None] * Jxi, compute_uv=False)
        r_mag = min(task_dof, Jxi.shape[1])
        sigma_min_mag = float(s_mag[r_mag - 1]) if r_mag > 0 else 0.0
        if sigma_min < self.singular_threshold:
            events.append(f"magnetic task near-singular: sigma_min {sigma_min:.3g} < {self.singular_threshold:.3g} "
                          f"(adaptive damping on)")

        # solve with step and joint limits (active set on the joint limits)
        lo, hi, dmax = self._step_bounds(q, dt)
        free = np.ones(nq, dtype=bool)
        dq = np.zeros(nq)
        hit = []
        lam2 = 0.0
        scale = 1.0
        for _ in range(nq + 1):
            fixed = ~free
            e_res = ew - Jw[:, fixed] @ dq[fixed]
            dqf, lam2, _ = self._damped_solve(Jw[:, free], e_res, min(task_dof, int(free.sum())))
            if self.posture is not None and self.posture_gain > 0 and dqf.size:
                Jf = Jw[:, free]
                N = np.eye(Jf.shape[1]) - np.linalg.pinv(Jf, rcond=1e-9) @ Jf
                dqf = dqf + N @ (self.posture_gain * (self.posture - q)[free])
            big = np.max(np.abs(dqf) / dmax[free]) if dqf.size else 0.0
            scale = 1.0 / big if big > 1.0 else 1.0
            dq[free] = dqf * scale
            viol = free & ((dq < lo - 1e-15) | (dq > hi + 1e-15))
            if not np.any(viol):
                break
            dq[viol] = np.clip(dq[viol], lo[viol], hi[viol])
            free &= ~viol
            hit += np.flatnonzero(viol).tolist()
        dq = np.clip(dq, lo, hi)
        if hit:
            events.append(f"joint limits: joints {sorted(hit)} clipped at their limits")
        if scale < 1.0:
            events.append(f"joint increment limited: step scaled by {scale:.3g}")
        pred = float(np.linalg.norm(ew - Jw @ dq))
        met = True
        wr = w.reshape(R, -1)
        for i, blk in enumerate(self.blocks):
            wb = wr[:, 3 * i]
            met &= bool(np.all(norms[blk] * wb <= self.tolerance))
        if not met:
            events.append("targets not met at q: " + ", ".join(
                f"{blk} error {np.max(norms[blk]):.3g}" + (" rad" if blk == "bhat" else "") for blk in self.blocks))
        return ArmAllocation(
            dq=dq, q_new=q + dq, mode=self.mode, y=y, y_target=t, error=e,
            weighted_error_norm=float(np.linalg.norm(ew)), predicted_weighted_error_norm=pred,
            heading_error=norms.get("bhat"), field_error=norms.get("field"), torque_error=norms.get("torque"),
            force_error=norms.get("force"), targets_met=met, jacobian=J, manipulability=manip,
            arm_sigma_min=arm_smin, arm_singular=arm_sing, sigma_min=sigma_min,
            sigma_min_magnetic=sigma_min_mag, task_dof=task_dof, damping=lam2, step_scale=scale,
            joint_limits_hit=sorted(hit), events=events)

    __call__ = step

    def solve(self, q0, kinematics: Callable, robot_positions, robot_moments, targets, dt: float = 1.0,
              max_iterations: int = 100, max_halvings: int = 8) -> ArmAllocation:
        """Iterate :meth:`step` from q0 until the targets are met (bounded, warm-started).

        kinematics(q) -> (magnet_positions (K, 3), magnet_moments (K, 3), magnet_jacobians (K, 6, n_q)).
        Each step is accepted only if the weighted error decreases (step halving up to
        ``max_halvings`` times); the loop stops when the targets are met, when no decrease is
        possible (stalled), or after ``max_iterations``. Returns the diagnostics at the best q
        (``q_new`` = best q, ``dq`` = best q - q0) with ``iterations`` and ``converged``.
        """
        q = np.asarray(q0, dtype=float).copy()
        q_start = q.copy()
        if int(max_iterations) < 1:
            raise ValueError(f"max_iterations must be >= 1, got {max_iterations}")
        kin = kinematics(q)
        res = self.step(q, *kin, robot_positions, robot_moments, targets, dt)
        events = []
        it = 0
        while not res.targets_met and it < max_iterations:
            it += 1
            accepted = False
            dq = res.dq
            for _ in range(max_halvings + 1):
                q_try = q + dq
                kin_try = kinematics(q_try)
                res_try = self.step(q_try, *kin_try, robot_positions, robot_moments, targets, dt)
                if res_try.weighted_error_norm < res.weighted_error_norm:
                    accepted = True
                    break
                dq = 0.5 * dq
            if not accepted:
                events.append(f"allocation stalled after {it} iterations (no decrease of the weighted error)")
                break
            q, res = q_try, res_try
        final = self.step(q, *kinematics(q), robot_positions, robot_moments, targets, dt)
        final.events = events + final.events
        if not final.targets_met and not events and it >= max_iterations:
            final.events.insert(0, f"allocation did not converge in {max_iterations} iterations")
        final.dq = q - q_start
        final.q_new = q
        final.iterations = it
        final.converged = bool(final.targets_met)
        return final

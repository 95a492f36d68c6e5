"""Current allocation for stationary electromagnets: bounded, weighted, optionally regularised
least squares ``min ||W (A I - y*)||^2 + lam ||I||^2  s.t. |I_j| <= I_max,j`` (see
:mod:`magdrake.models.allocation`)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import List, Optional

import numpy as np

from ..field_ops import force_matrix, torque_matrix
from .bvls import bvls, solve_on_active_set, unbounded_solution
from .targets import BLOCK_DOF, FIELD_REF, GRADIENT_REF, block_weights, parse_mode, positive, vec3


def _norm(v) -> float:
    """Euclidean norm of a real 1-D array, computed as ``np.linalg.norm`` does (sqrt(v . v))."""
    return math.sqrt(float(v.dot(v)))


@dataclass
class CurrentAllocation:
    """Result of :meth:`ElectromagnetAllocator.solve` (all arrays are copies)."""

    currents: np.ndarray  # (n,) A
    mode: str
    target: np.ndarray  # y* (rows,)
    achieved: np.ndarray  # A I (rows,)
    residual: np.ndarray  # achieved - target
    residual_norm: float  # |A I - y*| in mixed units (use the weighted one to compare)
    relative_residual: float  # |A I - y*| / |y*| (0 if both zero, inf if only y* = 0)
    weighted_residual_norm: float  # |W (A I - y*)|
    weighted_relative_residual: float  # |W (A I - y*)| / |W y*|
    feasible: bool  # target met within limits (weighted relative residual <= feasibility_rtol)
    saturated: np.ndarray  # (n,) bool: current at a bound
    saturated_indices: List[int]
    rank: int  # numerical rank of W A (SVD, relative tolerance)
    n_targets: int  # rows of A
    task_dof: int  # independent target components (torque blocks count 2: tau = m x b is normal to m)
    singular_values: np.ndarray  # of W A
    condition_number: float  # sigma_1 / sigma_r, r = min(task_dof, n) (inf if sigma_r = 0)
    unconstrained_currents: np.ndarray  # what the unbounded (pseudo-inverse) solution would ask
    peak_current_ratio: float  # max_j |I_unconstrained,j| / I_max,j
    matrix: np.ndarray  # A = M(m) B_bar (rows, n)
    weights: np.ndarray  # row weights w (W = diag(w))
    regularization: float
    events: List[str] = field(default_factory=list)
    # (n,) -1 / 0 / +1: current at its lower bound / free / at its upper bound in the bounded
    # solve (all 0 when the unbounded optimum was within the limits); pass it back as
    # ``solve(..., active_set=)`` at the next call to warm-start the bounded solve.
    active_set: Optional[np.ndarray] = None


class ElectromagnetAllocator:
    """Bounded weighted least-squares current allocation for stationary electromagnets.

    Parameters
    ----------
    current_limits : scalar or (n,) positive bounds I_max (A); |I_j| <= I_max,j.
    mode : "field_force" (y* = [b*; f*], b* = field vector = direction * magnitude), "torque_force"
        ([tau*; f*], eq. 34 generalised), "torque" (eq. 34), "field", "force", or other
        "_"-joined combinations of field/torque/force.
    regularization : lam >= 0 in (weighted residual)^2 per A^2. lam = 0: exact least squares; when
        the unbounded optimum is inside the limits the minimum-norm solution (pseudo-inverse on
        the numerical rank) is returned, otherwise BVLS gives the bounded optimum.
    field_ref, gradient_ref, torque_ref, force_ref, weights : row scaling (see module docstring);
        ``weights`` (rows,) overrides all of them.
    rank_rtol : singular values below rank_rtol * sigma_max do not count towards the rank.
    feasibility_rtol : weighted relative residual below which a request counts as met.
    condition_warning : condition number above which an event is reported.
    axial_weight : relative weight (0, 1] of the field and force components along the robot
        moment m.  1 (default): every row as given.  Below 1, each field/force block is solved in
        the frame [m_hat, e1, e2] with its m_hat row scaled by ``axial_weight``: the components that
        neither turn the magnet nor push it sideways (the field along m, which only keeps the
        magnet on the stable side, and the force along m, e.g. along a catheter's axis) give way
        first when the limits do not allow the whole request.  A torque block has no m_hat
        component (tau = m x b), so it is unchanged.
    """

    def __init__(self, current_limits, mode: str = "field_force", regularization: float = 0.0,
                 field_ref: float = FIELD_REF, gradient_ref: float = GRADIENT_REF,
                 torque_ref: Optional[float] = None, force_ref: Optional[float] = None, weights=None,
                 rank_rtol: float = 1e-9, feasibility_rtol: float = 1e-6, condition_warning: float = 1e6,
                 axial_weight: float = 1.0):
        lim = np.atleast_1d(np.asarray(current_limits, dtype=float))
        if lim.ndim != 1 or not np.all(np.isfinite(lim)) or np.any(lim <= 0):
            raise ValueError(f"current_limits must be positive finite (scalar or (n,)), got {current_limits}")
        self.current_limits = lim
        self.mode = mode
        self.blocks = parse_mode(mode, ("field", "torque", "force"))
        if not (np.isfinite(regularization) and regularization >= 0):
            raise ValueError(f"regularization must be >= 0, got {regularization}")
        self.regularization = float(regularization)
        self.field_ref = positive(field_ref, "field_ref")
        self.gradient_ref = positive(gradient_ref, "gradient_ref")
        self.torque_ref = positive(torque_ref, "torque_ref", True)
        self.force_ref = positive(force_ref, "force_ref", True)
        n_rows = 3 * len(self.blocks)
        if weights is not None:
            w = np.asarray(weights, dtype=float)
            if w.shape != (n_rows,) or not np.all(np.isfinite(w)) or np.any(w <= 0):
                raise ValueError(f"weights must be positive with shape ({n_rows},) for mode {mode!r}, got {w.shape}")
            weights = w
        self.weights = weights
        self.rank_rtol = float(rank_rtol)
        self.feasibility_rtol = float(feasibility_rtol)
        self.condition_warning = float(condition_warning)
        if not (np.isfinite(axial_weight) and 0 < axial_weight <= 1):
            raise ValueError(f"axial_weight must be in (0, 1], got {axial_weight!r}")
        if weights is not None and axial_weight != 1.0:
            raise ValueError("give either weights (rows in the world frame) or axial_weight, not both")
        self.axial_weight = float(axial_weight)

    @property
    def n_targets(self) -> int:
        return 3 * len(self.blocks)

    def _axial_frame(self, m):
        """Row rotation Q (rows, rows) into [m_hat, e1, e2] per field/force block (identity for a
        torque block), and the matching extra row scale (rows,); (None, None) when axial_weight = 1."""
        if self.axial_weight == 1.0:
            return None, None
        mh = m / np.linalg.norm(m)
        e1 = np.cross(mh, [1.0, 0.0, 0.0] if abs(mh[0]) < 0.9 else [0.0, 1.0, 0.0])
        e1 /= np.linalg.norm(e1)
        F = np.array([mh, e1, np.cross(mh, e1)])
        Q = np.zeros((self.n_targets, self.n_targets))
        scale = np.ones(self.n_targets)
        for k, b in enumerate(self.blocks):
            r = slice(3 * k, 3 * k + 3)
            if b == "torque":
                Q[r, r] = np.eye(3)
            else:
                Q[r, r] = F
                scale[3 * k] = self.axial_weight
        return Q, scale

    @property
    def task_dof(self) -> int:
        """Independent target components: 3 per field/force block, 2 per torque block."""
        return sum(BLOCK_DOF[b] for b in self.blocks)

    def wrench_map(self, moment):
        """M(m) (rows, 8) mapping [b; g] to the target rows (eqs. 17, 28)."""
        m = vec3(moment, "moment")
        M = np.zeros((self.n_targets, 8))
        for k, b in enumerate(self.blocks):
            r = slice(3 * k, 3 * k + 3)
            if b == "field":
                M[r, :3] = np.eye(3)
            elif b == "torque":
                M[r, :3] = torque_matrix(m)
            else:
                M[r, 3:] = force_matrix(m)
        return M

    def row_weights(self, moment):
        """Row weights w (rows,) for robot moment m."""
        if self.weights is not None:
            return self.weights.copy()
        return block_weights(self.blocks, float(np.linalg.norm(moment)), 1.0, self.field_ref,
                              self.torque_ref, self.force_ref, self.gradient_ref)

    def solve(self, B_bar, moment, target, active_set=None) -> CurrentAllocation:
        """Currents for target y* given the per-ampere actuation matrix B_bar (8, n) at the robot.

        B_bar columns are [b_j; g_j] per ampere (eq. 9, g per eq. 7); moment is the robot's m_r (3,).
        ``active_set``: an optional guess of the bounded solution's active set (the previous
        call's ``CurrentAllocation.active_set``).  It is used only when the bounded minimiser is
        unique (W A of full column rank, or lam > 0) and the guess passes the KKT test
        (:func:`~magdrake.models.allocation.bvls.solve_on_active_set`); otherwise, and always
        when the minimiser is not unique, BVLS runs from the clipped unbounded solution as
        ``scipy.optimize.lsq_linear(method="bvls")`` does (:func:`~magdrake.models.allocation.bvls.bvls`).
        """
        Bb = np.asarray(B_bar, dtype=float)
        if Bb.ndim != 2 or Bb.shape[0] != 8 or not np.isfinite(Bb).all():
            raise ValueError(f"B_bar must be a finite (8, n) matrix, got shape {Bb.shape}")
        n = Bb.shape[1]
        lim = self.current_limits
        if lim.shape[0] == 1:
            lim = np.full(n, lim[0])
        if lim.shape[0] != n:
            raise ValueError(f"current_limits has {lim.shape[0]} entries but B_bar has {n} columns")
        m = vec3(moment, "moment")
        y = np.asarray(target, dtype=float)
        if y.shape != (self.n_targets,) or not np.isfinite(y).all():
            raise ValueError(f"target must be a finite ({self.n_targets},) vector for mode {self.mode!r}, got {y.shape}")
        if not m.any() and any(b in ("torque", "force") for b in self.blocks):
            raise ValueError("moment must be non-zero for torque or force targets")
        A = self.wrench_map(m) @ Bb
        w = self.row_weights(m)
        Q, scale = self._axial_frame(m)
        if Q is None:
            Aw = w[:, None] * A
            yw = w * y
        else:  # rows in the [m_hat, e1, e2] frame (w is uniform within a block, so Q commutes with it)
            Aw = (w * scale)[:, None] * (Q @ A)
            yw = (w * scale) * (Q @ y)
        lam = self.regularization
        U, s, Vt = np.linalg.svd(Aw, full_matrices=False)
        smax = s[0] if s.size else 0.0
        rank = int(np.sum(s > self.rank_rtol * smax)) if smax > 0 else 0
        r_dof = min(self.task_dof, n)
        cond = float(smax / s[r_dof - 1]) if r_dof > 0 and s[r_dof - 1] > 0 else float("inf")
        # unbounded optimum (regularised, or minimum-norm on the numerical rank)
        uty = U.T @ yw
        if lam > 0:
            I_u = Vt.T @ (s / (s**2 + lam) * uty)
        else:
            inv = np.zeros_like(s)
            inv[:rank] = 1.0 / s[:rank]
            I_u = Vt.T @ (inv * uty)
        tol = 1e-12
        on_bound = np.zeros(n)
        if (np.abs(I_u) <= lim * (1 + tol)).all():
            I = np.clip(I_u, -lim, lim)
        else:
            if lam > 0:
                C = np.vstack([Aw, np.sqrt(lam) * np.eye(n)])
                d = np.concatenate([yw, np.zeros(n)])
            else:
                C, d = Aw, yw
            I = None
            if active_set is not None and (lam > 0 or rank == n) and np.shape(active_set) == (n,):
                # unique minimiser: a KKT point on the guessed active set is BVLS's answer
                I = solve_on_active_set(C, d, -lim, lim, active_set, tol=tol)
                if I is not None:
                    on_bound = np.asarray(active_set, dtype=float).copy()
            if I is None:
                x_lsq = unbounded_solution(C, d)
                if ((x_lsq >= -lim) & (x_lsq <= lim)).all():  # as lsq_linear: in bounds, no BVLS
                    I = x_lsq
                else:
                    I, on_bound = bvls(C, d, -lim, lim, x_lsq, tol=tol, max_iter=max(100, 20 * n))
            I = np.clip(I, -lim, lim)
        achieved = A @ I
        r = achieved - y
        rn = _norm(r)  # = np.linalg.norm (sqrt of the dot product), without its dispatch
        yn = _norm(y)
        wr = _norm(w * r) if Q is None else _norm((w * scale) * (Q @ r))
        wy = _norm(yw)
        rel = rn / yn if yn > 0 else (0.0 if rn == 0 else float("inf"))
        wrel = wr / wy if wy > 0 else (0.0 if wr == 0 else float("inf"))
        feasible = wrel <= self.feasibility_rtol
        sat = np.abs(I) >= lim * (1 - 1e-9)
        peak = float(np.max(np.abs(I_u) / lim)) if n else 0.0
        events = []
        sat_idx = np.flatnonzero(sat).tolist()
        if sat_idx:
            events.append(f"current saturation: coils {sat_idx} at their limits "
                          f"(unconstrained solution would need {peak:.3g} x the limit)")
        if rank < self.task_dof:
            events.append(f"rank deficient: rank {rank} < {self.task_dof} independent targets (mode {self.mode})")
        if cond > self.condition_warning:
            events.append(f"ill-conditioned actuation: condition number {cond:.3g}")
        if not feasible:
            events.append(f"target not met: weighted relative residual {wrel:.3g}")
        return CurrentAllocation(
            currents=I, mode=self.mode, target=y.copy(), achieved=achieved, residual=r,
            residual_norm=rn, relative_residual=rel, weighted_residual_norm=wr,
            weighted_relative_residual=wrel, feasible=bool(feasible), saturated=sat,
            saturated_indices=sat_idx, rank=rank, n_targets=self.n_targets,
            task_dof=self.task_dof,
            singular_values=s, condition_number=cond, unconstrained_currents=I_u,
            peak_current_ratio=peak, matrix=A, weights=w, regularization=lam, events=events,
            active_set=on_bound)

    __call__ = solve

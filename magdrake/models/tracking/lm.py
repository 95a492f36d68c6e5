"""Per-sample Levenberg-Marquardt pose estimation (paper section IV-B, "optimisation-based").

Weighted nonlinear least squares on the measurement models of eqs. 35-40::

    min_x  1/2 sum_rows ((h_r(x) - z_r) / sigma_r)^2 = 1/2 |r_w(x)|^2

solved on the pose manifold: position plus the 2-parameter tangent space of the unit moment
direction (5-DoF, ``m_hat <- normalize(m_hat + E delta)``) or the 3-parameter body-frame
rotation vector of the quaternion (6-DoF, ``q <- q (x) exp(theta/2)``).

The solver is damped Gauss-Newton with Marquardt scaling (Marquardt 1963; Nielsen's damping
update, Madsen, Nielsen & Tingleff, "Methods for non-linear least squares problems", 2004)::

    (J^T J + lambda diag(J^T J)) delta = -J^T r,
    rho = (F(x) - F(x + delta)) / (1/2 delta^T (lambda diag(J^T J) delta - J^T r)),
    rho > 0: accept, lambda *= max(1/3, 1 - (2 rho - 1)^3);  else lambda *= nu, nu *= 2.

Stopping (MINPACK-style): relative cost reduction <= ftol, step ``|delta| <= xtol (|x| + xtol)``
(``|x|`` counts the orientation as 1), scaled gradient ``max_j |J_j^T r| / (|J_j| |r|) <= gtol``,
or ``max_iterations`` trial steps (then ``converged`` is False).  At the solution the covariance
is the inverse Gauss-Newton information ``(J^T W J)^-1`` in tangent coordinates and the
goodness-of-fit statistic is ``NIS = |r_w|^2`` with ``dof = rows - parameters``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from .ekf import chi2_threshold
from .measurement import (
    MagnetOnRobotModel,
    SensorOnRobotModel,
    per_row_std,
    retract_direction,
    retract_quaternion,
    rotation_to_quaternion,
    tangent_basis,
    valid_rows,
)
from ..vectors import unit_vector

__all__ = [
    "LmResult",
    "levenberg_marquardt",
    "solve_magnet_pose",
    "solve_sensor_pose",
    "multistart_magnet_pose",
    "multistart_sensor_pose",
    "DipoleLmTracker",
    "SensorPoseLmTracker",
]


@dataclass(frozen=True)
class LmResult:
    """Pose estimate of one LM solve.

    ``position`` (3,) m; ``orientation`` unit direction (3,) or quaternion (4,);
    ``covariance`` (5, 5) / (6, 6) in tangent coordinates ``[dp, delta]`` / ``[dp, theta]``;
    ``position_covariance`` (3, 3) m^2; ``orientation_covariance`` (3, 3): direction covariance
    ``E C_delta E^T`` (5-DoF) or body rotation-vector covariance rad^2 (6-DoF);
    ``tangent_basis`` E (3, 2) (5-DoF, else None); ``cost`` = 1/2 |r_w|^2; ``nis`` = |r_w|^2 with
    ``dof`` = rows - parameters; ``iterations`` (trial steps, summed over starts);
    ``converged``; ``status``; ``n_starts``; ``valid_rows`` (3n,) bool; ``t`` (s, NaN if unset).
    """

    position: np.ndarray
    orientation: np.ndarray
    covariance: np.ndarray
    position_covariance: np.ndarray
    orientation_covariance: np.ndarray
    tangent_basis: Optional[np.ndarray]
    cost: float
    nis: float
    dof: int
    nis_threshold: float
    nis_exceeded: bool
    iterations: int
    converged: bool
    status: str
    n_starts: int
    valid_rows: np.ndarray
    t: float = float("nan")

    @property
    def pose(self) -> np.ndarray:
        """``[position, orientation]`` (6,) or (7,)."""
        return np.concatenate([self.position, self.orientation])

    @property
    def position_std(self) -> float:
        """sqrt(trace(position covariance)) in m (RMS position uncertainty)."""
        return float(np.sqrt(np.trace(self.position_covariance)))

    @property
    def orientation_std_deg(self) -> float:
        """sqrt(trace(tangent orientation covariance)) in degrees."""
        return float(np.degrees(np.sqrt(np.trace(self.covariance[3:, 3:]))))


# --------------------------------------------------------------------------------------------
# Generic manifold LM
# --------------------------------------------------------------------------------------------
def levenberg_marquardt(evaluate, retract, x0, *, x_norm=None, max_iterations=50, ftol=1e-10,
                        xtol=1e-10, gtol=1e-10, lambda0=1e-3):
    """Damped Gauss-Newton with Marquardt scaling on a manifold (see module docstring).

    ``evaluate(x) -> (r (k,), J (k, p))`` whitened residual and its Jacobian w.r.t. the tangent
    parameters at ``x`` (non-finite values reject the point); ``retract(x, delta) -> x'``;
    ``x_norm(x) -> float`` scale for the step test (default 1).  Returns
    ``(x, r, J, iterations, converged, status)``.
    """
    if max_iterations < 1:
        raise ValueError(f"max_iterations must be >= 1, got {max_iterations}")
    x = x0
    r, J = evaluate(x)
    if not (np.all(np.isfinite(r)) and np.all(np.isfinite(J))):
        return x, r, J, 0, False, "model not finite at the initial point"
    cost = 0.5 * float(r @ r)
    lam, nu = float(lambda0), 2.0
    it = 0
    xn = (lambda x_: 1.0) if x_norm is None else x_norm
    while it < max_iterations:
        g = J.T @ r
        A = J.T @ J
        D = np.diag(A).copy()
        dmax = D.max() if D.size else 0.0
        if not dmax > 0:
            return x, r, J, it, False, "Jacobian is zero"
        D = np.maximum(D, 1e-15 * dmax)
        rn = np.sqrt(2.0 * cost)
        if rn == 0.0 or np.max(np.abs(g) / (np.sqrt(D) * rn)) <= gtol:
            return x, r, J, it, True, "gtol: scaled gradient below tolerance"
        it += 1
        try:
            delta = -np.linalg.solve(A + np.diag(lam * D), g)
        except np.linalg.LinAlgError:
            lam *= nu
            nu *= 2.0
            continue
        small_step = np.linalg.norm(delta) <= xtol * (xn(x) + xtol)
        x_new = retract(x, delta)
        r_new, J_new = evaluate(x_new)
        pred = 0.5 * float(delta @ (lam * D * delta - g))
        if np.all(np.isfinite(r_new)) and np.all(np.isfinite(J_new)) and pred > 0:
            cost_new = 0.5 * float(r_new @ r_new)
            rho = (cost - cost_new) / pred
        else:
            cost_new, rho = np.inf, -np.inf
        if rho > 0:
            actual = cost - cost_new
            x, r, J, cost_old, cost = x_new, r_new, J_new, cost, cost_new
            lam *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
            nu = 2.0
            if actual <= ftol * cost_old and pred <= ftol * cost_old:
                return x, r, J, it, True, "ftol: relative cost reduction below tolerance"
            if small_step:
                return x, r, J, it, True, "xtol: step below tolerance"
        else:
            if small_step:
                return x, r, J, it, True, "xtol: step below tolerance"
            lam *= nu
            nu *= 2.0
    return x, r, J, it, False, "max_iterations reached"


# --------------------------------------------------------------------------------------------
# Problem set-up helpers
# --------------------------------------------------------------------------------------------
def _prepare(model, readings, noise_std, mask):
    z = np.asarray(readings, dtype=float).reshape(-1)
    if z.shape != (model.n_rows,):
        raise ValueError(f"readings must have {model.n_rows} entries ((n, 3) or (3n,)), "
                         f"got shape {np.shape(readings)}")
    rows = valid_rows(z, mask)
    w = 1.0 / per_row_std(noise_std, model.n_rows // 3)
    return z, rows, w


def _finish(model, x, r, J, rows, iterations, converged, status, n_starts, nis_probability, t):
    p, o = x
    npar = model.n_tangent
    k = int(rows.sum())
    dof = k - npar
    try:
        cov = np.linalg.inv(J.T @ J)
        if not np.all(np.isfinite(cov)):
            raise np.linalg.LinAlgError
    except np.linalg.LinAlgError:
        cov = np.full((npar, npar), np.nan)
    if isinstance(model, MagnetOnRobotModel):
        E = tangent_basis(o)
        ocov = E @ cov[3:, 3:] @ E.T
    else:
        E = None
        ocov = cov[3:, 3:].copy()
    cost = 0.5 * float(r @ r)
    nis = 2.0 * cost
    thr = chi2_threshold(nis_probability, dof)
    return LmResult(
        position=p.copy(), orientation=o.copy(), covariance=cov, position_covariance=cov[:3, :3].copy(),
        orientation_covariance=ocov, tangent_basis=E, cost=cost, nis=nis, dof=dof,
        nis_threshold=thr, nis_exceeded=bool(dof > 0 and not nis <= thr), iterations=int(iterations),
        converged=bool(converged), status=status, n_starts=int(n_starts), valid_rows=rows, t=float(t),
    )


def _magnet_problem(model, z, rows, w):
    all_rows = bool(rows.all())
    zw = (z * w)[rows]
    wr = w[rows]
    nr = model.n_rows

    def evaluate(x):
        p, m = x
        h, Jp, Jm = model._eval(p, m)
        J = np.empty((nr, 5))
        J[:, :3] = Jp
        J[:, 3:] = Jm @ tangent_basis(m)
        if not all_rows:
            h, J = h[rows], J[rows]
        return h * wr - zw, J * wr[:, None]

    def retract(x, d):
        p, m = x
        return p + d[:3], retract_direction(m, d[3:])

    return evaluate, retract


def _sensor_problem(model, z, rows, w):
    all_rows = bool(rows.all())
    zw = (z * w)[rows]
    wr = w[rows]
    nr = model.n_rows

    def evaluate(x):
        p, q = x
        h, Jp, Jth = model._eval(p, q, tangent=True)
        J = np.empty((nr, 6))
        J[:, :3] = Jp
        J[:, 3:] = Jth
        if not all_rows:
            h, J = h[rows], J[rows]
        return h * wr - zw, J * wr[:, None]

    def retract(x, d):
        p, q = x
        return p + d[:3], retract_quaternion(q, d[3:])

    return evaluate, retract


def _x_norm(x):
    return float(np.sqrt(x[0] @ x[0] + 1.0))


def _check_rows(model, rows):
    if rows.sum() < model.n_tangent:
        raise ValueError(f"need at least {model.n_tangent} valid measurement rows, got {int(rows.sum())}")


def _vec3(v, name):
    v = np.array(v, dtype=float).reshape(-1)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be a finite (3,) vector, got {v!r}")
    return v


# --------------------------------------------------------------------------------------------
# Single-start solvers
# --------------------------------------------------------------------------------------------
def solve_magnet_pose(model: MagnetOnRobotModel, readings, position0, direction0, *, noise_std,
                      mask=None, max_iterations=50, ftol=1e-10, xtol=1e-10, gtol=1e-10,
                      lambda0=1e-3, nis_probability=0.999, t=float("nan")) -> LmResult:
    """5-DoF LM solve (magnet on robot) from ``(position0, direction0)``; see module docstring.

    ``readings`` (n, 3) / (3n,) T in the sensor frames; ``noise_std`` T (scalar, (n,), (n, 3));
    ``mask`` per-sensor (n,) or per-row (3n,) validity (NaN rows are always excluded).
    """
    z, rows, w = _prepare(model, readings, noise_std, mask)
    _check_rows(model, rows)
    ev, re = _magnet_problem(model, z, rows, w)
    x0 = (_vec3(position0, "position0"), unit_vector(direction0, "direction0", dim=3))
    x, r, J, it, ok, st = levenberg_marquardt(ev, re, x0, x_norm=_x_norm, max_iterations=max_iterations,
                                              ftol=ftol, xtol=xtol, gtol=gtol, lambda0=lambda0)
    return _finish(model, x, r, J, rows, it, ok, st, 1, nis_probability, t)


def solve_sensor_pose(model: SensorOnRobotModel, readings, position0, quaternion0, *, noise_std,
                      mask=None, max_iterations=50, ftol=1e-10, xtol=1e-10, gtol=1e-10,
                      lambda0=1e-3, nis_probability=0.999, t=float("nan")) -> LmResult:
    """6-DoF LM solve (sensor on robot) from ``(position0, quaternion0)``; readings (m, 3) / (3m,)
    one sensor-frame 3-vector per coil; ``noise_std`` per coil reading."""
    z, rows, w = _prepare(model, readings, noise_std, mask)
    _check_rows(model, rows)
    ev, re = _sensor_problem(model, z, rows, w)
    x0 = (_vec3(position0, "position0"), unit_vector(quaternion0, "quaternion0", dim=4))
    x, r, J, it, ok, st = levenberg_marquardt(ev, re, x0, x_norm=_x_norm, max_iterations=max_iterations,
                                              ftol=ftol, xtol=xtol, gtol=gtol, lambda0=lambda0)
    return _finish(model, x, r, J, rows, it, ok, st, 1, nis_probability, t)


# --------------------------------------------------------------------------------------------
# Multi-start (no prior)
# --------------------------------------------------------------------------------------------
def _start_positions(bounds, n_starts, method, rng):
    b = np.asarray(bounds, dtype=float)
    if b.shape != (2, 3) or not np.all(np.isfinite(b)) or np.any(b[1] < b[0]):
        raise ValueError(f"bounds must be [[xmin, ymin, zmin], [xmax, ymax, zmax]] (m) with min <= max, "
                         f"got {bounds!r}")
    n_starts = int(n_starts)
    if n_starts < 1:
        raise ValueError(f"n_starts must be >= 1, got {n_starts}")
    if method == "random":
        return b[0] + (b[1] - b[0]) * rng.random((n_starts, 3)), b
    if method == "grid":
        k = max(1, int(np.ceil(n_starts ** (1.0 / 3.0) - 1e-9)))
        axes = [np.linspace(b[0, i], b[1, i], k + 2)[1:-1] for i in range(3)]
        X, Y, Z = np.meshgrid(*axes, indexing="ij")
        return np.column_stack([X.ravel(), Y.ravel(), Z.ravel()]), b
    raise ValueError(f"method must be 'random' or 'grid', got {method!r}")


def _pick_best(results, box, tol=1e-9):
    """Lowest cost among solutions inside the box (mirror ambiguities), else lowest overall."""
    inside = [r for r in results if np.all(r[0][0] >= box[0] - tol) and np.all(r[0][0] <= box[1] + tol)]
    pool = inside if inside else results
    return min(pool, key=lambda r: r[5])


def _multistart(model, ev, re, starts, box, lm_options):
    results = []
    total_it = 0
    for x0 in starts:
        x, r, J, it, ok, st = levenberg_marquardt(ev, re, x0, x_norm=_x_norm, **lm_options)
        total_it += it
        if np.all(np.isfinite(r)) and np.all(np.isfinite(J)):
            results.append((x, r, J, ok, st, 0.5 * float(r @ r)))
    if not results:
        raise ValueError("multi-start failed: the model was not finite at any start position")
    x, r, J, ok, st, _ = _pick_best(results, box)
    return x, r, J, total_it, ok, st


def multistart_magnet_pose(model: MagnetOnRobotModel, readings, bounds, *, noise_std, mask=None,
                           n_starts=8, method="random", seed=None, nis_probability=0.999,
                           t=float("nan"), **lm_options) -> LmResult:
    """5-DoF solve without a prior: LM from ``n_starts`` positions in the box ``bounds``
    ((2, 3) min/max corners, m), seeded uniform (``method="random"``, ``seed``) or a regular
    interior grid (``"grid"``).  At each start position the direction comes from the linear
    least-squares moment ``m = argmin |W (A(p) m - z)|`` (the field is linear in ``m``).
    The lowest-cost solution inside the box is returned (planar arrays have a mirror solution).
    """
    z, rows, w = _prepare(model, readings, noise_std, mask)
    _check_rows(model, rows)
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    P, box = _start_positions(bounds, n_starts, method, rng)
    ev, re = _magnet_problem(model, z, rows, w)
    zw = (z * w)[rows]
    starts = []
    for p in P:
        with np.errstate(all="ignore"):
            A = model._linear_moment_matrix(p)[rows] * w[rows][:, None]
        if not np.all(np.isfinite(A)):
            continue
        m = np.linalg.lstsq(A, zw, rcond=None)[0]
        nm = np.linalg.norm(m)
        starts.append((p.copy(), m / nm if nm > 0 else np.array([0.0, 0.0, 1.0])))
    x, r, J, it, ok, st = _multistart(model, ev, re, starts, box, lm_options)
    return _finish(model, x, r, J, rows, it, ok, st, len(starts), nis_probability, t)


def multistart_sensor_pose(model: SensorOnRobotModel, readings, bounds, *, noise_std, mask=None,
                           n_starts=8, method="random", seed=None, nis_probability=0.999,
                           t=float("nan"), **lm_options) -> LmResult:
    """6-DoF solve without a prior: LM from ``n_starts`` positions in ``bounds``; at each start
    the orientation is the weighted Kabsch fit ``R = argmin sum_j w_j |R b_s,j - b_w,j(p)|^2``
    between the measured (sensor-frame) and modelled (world-frame) coil fields."""
    z, rows, w = _prepare(model, readings, noise_std, mask)
    _check_rows(model, rows)
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    P, box = _start_positions(bounds, n_starts, method, rng)
    ev, re = _sensor_problem(model, z, rows, w)
    coil_ok = rows.reshape(-1, 3).all(axis=1)
    wc = (w.reshape(-1, 3) ** 2).mean(axis=1) * coil_ok
    bs = np.where(coil_ok[:, None], z.reshape(-1, 3), 0.0)
    starts = []
    for p in P:
        try:
            bw = model.world_field(p)
        except ValueError:
            continue
        H = (bs * wc[:, None]).T @ bw  # sum_j w_j b_s b_w^T
        U, _, Vt = np.linalg.svd(H)
        d = np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0
        R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T  # body -> world: R b_s ~ b_w
        starts.append((p.copy(), rotation_to_quaternion(R)))
    x, r, J, it, ok, st = _multistart(model, ev, re, starts, box, lm_options)
    return _finish(model, x, r, J, rows, it, ok, st, len(starts), nis_probability, t)


# --------------------------------------------------------------------------------------------
# Trackers (warm-started, LeafSystem-friendly step API)
# --------------------------------------------------------------------------------------------
class _LmTracker:
    def __init__(self, model, *, noise_std, bounds, initial, n_starts, start_method, seed,
                 restart_on_failure, nis_probability, lm_options):
        self.model = model
        per_row_std(noise_std, model.n_rows // 3)  # validate now
        self.noise_std = noise_std
        if bounds is not None:
            _start_positions(bounds, n_starts, start_method, np.random.default_rng(0))
        self.bounds = None if bounds is None else np.asarray(bounds, dtype=float)
        self.n_starts = int(n_starts)
        self.start_method = start_method
        self.rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        self.restart_on_failure = bool(restart_on_failure)
        self.nis_probability = float(nis_probability)
        self.lm_options = dict(lm_options)
        self.last: Optional[LmResult] = None
        self._initial = initial
        self.t = float("nan")

    def reset(self, position=None, orientation=None):
        """Forget the warm start; optionally set a new initial guess."""
        self.last = None
        self._initial = None if position is None else (position, orientation)

    def _single(self, z, p0, o0, mask, t):  # pragma: no cover - abstract
        raise NotImplementedError

    def _multi(self, z, mask, t):  # pragma: no cover - abstract
        raise NotImplementedError

    def solve(self, readings, mask=None, t=float("nan")) -> LmResult:
        """Estimate the pose of one sample: warm start from the last estimate (or the initial
        guess); multi-start in ``bounds`` when there is no prior; one bounded multi-start retry
        when the warm start fails (not converged or NIS above threshold) and
        ``restart_on_failure``.  Never loops without bound."""
        start = (self.last.position, self.last.orientation) if self.last is not None else self._initial
        if start is None:
            if self.bounds is None:
                raise ValueError("no prior estimate: give an initial guess or bounds for multi-start")
            res = self._multi(readings, mask, t)
        else:
            res = self._single(readings, start[0], start[1], mask, t)
            if (self.restart_on_failure and self.bounds is not None
                    and (not res.converged or res.nis_exceeded)):
                alt = self._multi(readings, mask, t)
                if alt.cost < res.cost:
                    res = alt
        self.last = res
        return res

    def step(self, readings, t, mask=None) -> LmResult:
        """LeafSystem-style step: ``readings`` at time ``t`` (s) -> :class:`LmResult`."""
        self.t = float(t)
        return self.solve(readings, mask, t=float(t))


class DipoleLmTracker(_LmTracker):
    """Per-sample LM tracker for a magnet on the robot (5-DoF).

    ``DipoleLmTracker(sensor_positions, moment_magnitude, *, noise_std, sensor_orientations=None,
    bounds=None, initial_position=None, initial_direction=None, n_starts=8,
    start_method="random", seed=None, restart_on_failure=True, nis_probability=0.999,
    max_iterations=50, ftol=1e-10, xtol=1e-10, gtol=1e-10, lambda0=1e-3)``
    """

    def __init__(self, sensor_positions, moment_magnitude, *, noise_std, sensor_orientations=None,
                 bounds=None, initial_position=None, initial_direction=None, n_starts=8,
                 start_method="random", seed=None, restart_on_failure=True, nis_probability=0.999,
                 **lm_options):
        model = MagnetOnRobotModel(sensor_positions, moment_magnitude, sensor_orientations)
        initial = None
        if initial_position is not None:
            if initial_direction is None:
                raise ValueError("initial_direction is required with initial_position")
            initial = (_vec3(initial_position, "initial_position"),
                       unit_vector(initial_direction, "initial_direction", dim=3))
        super().__init__(model, noise_std=noise_std, bounds=bounds, initial=initial,
                         n_starts=n_starts, start_method=start_method, seed=seed,
                         restart_on_failure=restart_on_failure, nis_probability=nis_probability,
                         lm_options=lm_options)

    def _single(self, z, p0, o0, mask, t):
        return solve_magnet_pose(self.model, z, p0, o0, noise_std=self.noise_std, mask=mask,
                                 nis_probability=self.nis_probability, t=t, **self.lm_options)

    def _multi(self, z, mask, t):
        return multistart_magnet_pose(self.model, z, self.bounds, noise_std=self.noise_std, mask=mask,
                                      n_starts=self.n_starts, method=self.start_method, seed=self.rng,
                                      nis_probability=self.nis_probability, t=t, **self.lm_options)


class SensorPoseLmTracker(_LmTracker):
    """Per-sample LM tracker for a sensor on the robot (6-DoF), coils excited one at a time.

    ``SensorPoseLmTracker(coil_positions, coil_moments, *, noise_std, bounds=None,
    initial_position=None, initial_quaternion=None, n_starts=8, start_method="random",
    seed=None, restart_on_failure=True, nis_probability=0.999, **lm_options)``
    """

    def __init__(self, coil_positions, coil_moments, *, noise_std, bounds=None,
                 initial_position=None, initial_quaternion=None, n_starts=8,
                 start_method="random", seed=None, restart_on_failure=True, nis_probability=0.999,
                 **lm_options):
        model = SensorOnRobotModel(coil_positions, coil_moments)
        initial = None
        if initial_position is not None:
            if initial_quaternion is None:
                raise ValueError("initial_quaternion is required with initial_position")
            initial = (_vec3(initial_position, "initial_position"),
                       unit_vector(initial_quaternion, "initial_quaternion", dim=4))
        super().__init__(model, noise_std=noise_std, bounds=bounds, initial=initial,
                         n_starts=n_starts, start_method=start_method, seed=seed,
                         restart_on_failure=restart_on_failure, nis_probability=nis_probability,
                         lm_options=lm_options)

    def _single(self, z, p0, o0, mask, t):
        return solve_sensor_pose(self.model, z, p0, o0, noise_std=self.noise_std, mask=mask,
                                 nis_probability=self.nis_probability, t=t, **self.lm_options)

    def _multi(self, z, mask, t):
        return multistart_sensor_pose(self.model, z, self.bounds, noise_std=self.noise_std, mask=mask,
                                      n_starts=self.n_starts, method=self.start_method, seed=self.rng,
                                      nis_probability=self.nis_probability, t=t, **self.lm_options)

"""Extended Kalman filters for magnetic pose tracking (paper eqs. 41-52, Algorithm 1), corrected.

* :class:`DipoleEkf`: magnet on the robot, state ``x = [p, v, m_hat]`` (9,) (eq. 41).
* :class:`SensorPoseEkf`: sensor on the robot, state ``x = [p, v, q]`` (10,) (eq. 42).

Process model (constant velocity, eqs. 43-45), with the *actual* sample period ``dt`` of each
step::

    x_k = A(dt) x_{k-1} + G_k(dt) w_{k-1},   w ~ N(0, Q),   Q = diag(sigma_a^2, sigma_omega^2)
    A = [[I, I dt, 0], [0, I, 0], [0, 0, I]]                                   (eq. 44)
    G_k = [[dt^2/2 I, 0], [dt I, 0], [0, C(o_{k-1}) dt]]                        (eqs. 46, 48)

with ``C = C_m(m_hat)`` of eq. 47 for a direction (``m_hat_dot = omega x m_hat = C_m omega``,
omega in the world frame) and ``C = C_s(q)/2`` of eq. 49 for a quaternion
(``q_dot = 1/2 q (x) [0, omega]``, omega in the body frame).  Note: eq. 46 prints ``1/2 C_m dt``;
the factor 1/2 belongs to the quaternion kinematics only, so it is dropped here (with the
paper's factor the effective angular-rate noise would be sigma_omega / 2).

Measurement model ``z = h(x) + u``, ``u ~ N(0, U)``, ``U = diag(sigma_b^2)`` from the sensor
noise (eqs. 50-52, physical units, not rescaled), with the physical dipole field.

Algorithm 1 with these corrections:

1. the Jacobian ``H_k`` is evaluated at the *predicted* state ``x_k^-`` (the paper writes
   ``x_{k-1}^+``), the same point where the innovation ``z - h(x_k^-)`` is formed;
2. Joseph-form covariance update ``P+ = (I-KH) P- (I-KH)^T + K U K^T`` (the paper's
   ``(I_3 - K H)`` has the wrong size and loses symmetry/positivity numerically);
3. after the update the orientation block is renormalised, ``o <- o/|o|``, and the covariance
   is mapped through the Jacobian of the normalisation, ``J_n = (I - o^ o^^T)/|o|``
   (``P <- T P T^T``, ``T = blkdiag(I_6, J_n)``), so it stays tangent to the unit sphere;
4. the filter starts from a user-given prior ``(x0, P0)`` (see :func:`dipole_prior`,
   :func:`sensor_pose_prior`); invalid sensor rows (mask, NaN) are removed from ``z, h, H, U``;
5. each update reports the normalised innovation squared ``NIS = nu^T S^-1 nu`` with
   ``dof`` = number of valid rows and flags ``NIS > chi2.ppf(nis_probability, dof)``.

The gain is computed in the algebraically identical information form (matrix inversion lemma,
no inverse of ``P`` needed, so a rank-deficient ``P`` is fine)::

    A = H^T U^-1 H,  b = H^T U^-1 nu,  M = P (I + A P)^-1,
    K = P H^T S^-1 = M H^T U^-1,  K nu = M b,  K H = M A,  K U K^T = M A M^T,
    nu^T S^-1 nu = nu^T U^-1 nu - b^T M b,

which costs O(k N^2) for k valid rows and N states instead of O(k^3) for ``S^-1``.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.special import gammaincinv  # chi2.ppf's own formula, without importing scipy.stats (seconds)

from .measurement import (
    MagnetOnRobotModel,
    SensorOnRobotModel,
    per_row_std,
    quaternion_rate_matrix,
    skew,
    valid_rows,
)

__all__ = [
    "EkfResult",
    "DipoleEkf",
    "SensorPoseEkf",
    "direction_rate_matrix",
    "dipole_prior",
    "sensor_pose_prior",
    "chi2_threshold",
]


@lru_cache(maxsize=512)
def chi2_threshold(probability: float, dof: int) -> float:
    """``chi2.ppf(probability, dof)`` (cached); NaN for ``dof <= 0``.

    Computed as scipy.stats.chi2's ``_ppf`` does, 2 gammaincinv(dof / 2, p), with ``ppf``'s own
    ends (0 at p = 0, inf at p = 1, NaN outside [0, 1]): importing scipy.stats costs seconds
    of start-up."""
    p = float(probability)
    if dof <= 0 or not 0.0 <= p <= 1.0:
        return float("nan")
    if p == 0.0:
        return 0.0
    if p == 1.0:
        return float("inf")
    return float(2.0 * gammaincinv(dof / 2.0, p))


def direction_rate_matrix(m_hat):
    """``C_m(m_hat)`` of eq. 47: ``C_m omega = omega x m_hat`` (= -[m_hat]_x)."""
    return -skew(m_hat)


@dataclass(frozen=True)
class EkfResult:
    """Output of one EKF step.

    ``state`` (9,) or (10,), ``covariance`` (N, N), ``position`` (3,) m, ``velocity`` (3,) m/s,
    ``orientation``: unit direction (3,) or quaternion (4,); ``nis`` = nu^T S^-1 nu (NaN when no
    row was valid), ``dof`` = number of valid rows, ``nis_threshold`` = chi2.ppf(p, dof),
    ``nis_exceeded`` (divergence/outlier event), ``innovation`` (3n,) with NaN on excluded rows,
    ``valid_rows`` (3n,) bool.
    """

    t: float
    state: np.ndarray
    covariance: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    orientation: np.ndarray
    nis: float
    dof: int
    nis_threshold: float
    nis_exceeded: bool
    innovation: np.ndarray
    valid_rows: np.ndarray

    @property
    def pose(self) -> np.ndarray:
        """``[position, orientation]`` (6,) or (7,)."""
        return np.concatenate([self.position, self.orientation])

    @property
    def position_covariance(self) -> np.ndarray:
        return self.covariance[:3, :3]


def _std3(value, name):
    a = np.broadcast_to(np.asarray(value, dtype=float), (3,)).copy() if np.ndim(value) <= 1 else None
    if a is None or a.shape != (3,) or not np.all(np.isfinite(a)) or np.any(a < 0):
        raise ValueError(f"{name} must be a finite scalar or (3,) array >= 0, got {value!r}")
    return a


def dipole_prior(position, direction, *, position_std, velocity_std, direction_std,
                 velocity=(0.0, 0.0, 0.0)):
    """Prior ``(x0 (9,), P0 (9, 9))`` for :class:`DipoleEkf`.

    P0 = blkdiag(sigma_p^2 I, sigma_v^2 I, sigma_d^2 (I - m^ m^^T)); ``direction_std`` in rad
    (the direction covariance is tangent to the unit sphere).
    """
    m = np.asarray(direction, dtype=float)
    if m.shape != (3,) or not np.linalg.norm(m) > 0:
        raise ValueError(f"direction must be a non-zero (3,) vector, got {direction!r}")
    m = m / np.linalg.norm(m)
    x0 = np.concatenate([np.asarray(position, float).reshape(3), np.asarray(velocity, float).reshape(3), m])
    P0 = np.zeros((9, 9))
    P0[:3, :3] = np.diag(_std3(position_std, "position_std") ** 2)
    P0[3:6, 3:6] = np.diag(_std3(velocity_std, "velocity_std") ** 2)
    P0[6:, 6:] = float(direction_std) ** 2 * (np.eye(3) - np.outer(m, m))
    return x0, P0


def sensor_pose_prior(position, quaternion, *, position_std, velocity_std, angle_std,
                      velocity=(0.0, 0.0, 0.0)):
    """Prior ``(x0 (10,), P0 (10, 10))`` for :class:`SensorPoseEkf`.

    The quaternion block is ``(angle_std/2)^2 C_s(q) C_s(q)^T`` (eq. 49: dq = 1/2 C_s dtheta,
    body-frame rotation-vector std ``angle_std`` rad per axis).
    """
    q = np.asarray(quaternion, dtype=float)
    if q.shape != (4,) or not np.linalg.norm(q) > 0:
        raise ValueError(f"quaternion must be a non-zero (4,) vector, got {quaternion!r}")
    q = q / np.linalg.norm(q)
    x0 = np.concatenate([np.asarray(position, float).reshape(3), np.asarray(velocity, float).reshape(3), q])
    P0 = np.zeros((10, 10))
    P0[:3, :3] = np.diag(_std3(position_std, "position_std") ** 2)
    P0[3:6, 3:6] = np.diag(_std3(velocity_std, "velocity_std") ** 2)
    C = quaternion_rate_matrix(q)
    P0[6:, 6:] = 0.25 * float(angle_std) ** 2 * C @ C.T
    P0 = 0.5 * (P0 + P0.T)  # exactly symmetric (C C^T is, up to rounding)
    return x0, P0


class _ConstantVelocityEkf:
    """Shared constant-velocity EKF machinery; subclasses define the orientation kinematics."""

    def __init__(self, model, x0, P0, *, noise_std, sigma_a, sigma_omega, t0=0.0,
                 nis_probability=0.999):
        self.model = model
        self._no = model.n_orientation
        self.nx = 6 + self._no
        self._I = np.eye(self.nx)
        self._Io = np.eye(self._no)
        self._std_rows = per_row_std(noise_std, model.n_rows // 3)
        self._var_rows = self._std_rows**2
        self.sigma_a = _std3(sigma_a, "sigma_a")
        self.sigma_omega = _std3(sigma_omega, "sigma_omega")
        self.Q = np.diag(np.concatenate([self.sigma_a**2, self.sigma_omega**2]))  # eq. 45
        if not 0.0 < nis_probability < 1.0:
            raise ValueError(f"nis_probability must be in (0, 1), got {nis_probability}")
        self.nis_probability = float(nis_probability)
        self.reset(x0, P0, t0)

    # ---------------------------------------------------------------- state handling
    def reset(self, x0, P0, t0=0.0):
        """Restart from the prior ``(x0, P0)`` at time ``t0`` (s)."""
        x0 = np.array(x0, dtype=float).reshape(-1)
        P0 = np.array(P0, dtype=float)
        if x0.shape != (self.nx,) or not np.all(np.isfinite(x0)):
            raise ValueError(f"x0 must be a finite ({self.nx},) state vector, got shape {x0.shape}")
        if P0.shape != (self.nx, self.nx) or not np.all(np.isfinite(P0)):
            raise ValueError(f"P0 must be a finite ({self.nx}, {self.nx}) matrix, got {P0.shape}")
        if not np.allclose(P0, P0.T, rtol=1e-9, atol=1e-30):
            raise ValueError("P0 must be symmetric")
        scale = max(np.abs(np.diag(P0)).max(), 1e-300)
        if np.linalg.eigvalsh(P0).min() < -1e-9 * scale:
            raise ValueError("P0 must be positive semi-definite")
        if not np.linalg.norm(x0[6:]) > 1e-12:
            raise ValueError("the orientation part of x0 must be non-zero")
        self.x = x0
        self.P = 0.5 * (P0 + P0.T)
        self._normalise()
        self.t = float(t0)

    @property
    def position(self):
        return self.x[:3].copy()

    @property
    def velocity(self):
        return self.x[3:6].copy()

    @property
    def orientation(self):
        return self.x[6:].copy()

    @property
    def state(self):
        return self.x.copy()

    @property
    def covariance(self):
        return self.P.copy()

    def _orientation_noise_map(self, o):  # pragma: no cover - abstract
        raise NotImplementedError

    def transition_matrix(self, dt):
        """``A(dt)`` of eq. 44."""
        A = self._I.copy()
        A[0, 3] = A[1, 4] = A[2, 5] = dt
        return A

    def noise_input_matrix(self, dt):
        """``G_k(dt)`` of eqs. 46/48 at the current (previous posterior) orientation."""
        G = np.zeros((self.nx, 6))
        G[0, 0] = G[1, 1] = G[2, 2] = 0.5 * dt * dt
        G[3, 0] = G[4, 1] = G[5, 2] = dt
        G[6:, 3:6] = self._orientation_noise_map(self.x[6:]) * dt
        return G

    def _normalise(self):
        o = self.x[6:]
        nrm = np.linalg.norm(o)
        oh = o / nrm
        Jn = (self._Io - np.outer(oh, oh)) / nrm
        self.x[6:] = oh
        self.P[6:, :] = Jn @ self.P[6:, :]
        self.P[:, 6:] = self.P[:, 6:] @ Jn.T

    # ---------------------------------------------------------------- filter steps
    def predict(self, dt):
        """Prediction step with the actual sample period ``dt`` (s):
        x- = A x+, P- = A P+ A^T + G Q G^T."""
        dt = float(dt)
        if not (np.isfinite(dt) and dt >= 0):
            raise ValueError(f"dt must be finite and >= 0 (s), got {dt}")
        if dt == 0.0:
            return
        A = self.transition_matrix(dt)
        G = self.noise_input_matrix(dt)
        self.x = A @ self.x
        self.P = A @ self.P @ A.T + G @ self.Q @ G.T
        self.P = 0.5 * (self.P + self.P.T)

    def update(self, readings, mask=None) -> EkfResult:
        """Measurement update with readings (n, 3) or (3n,) T (sensor frames) and an optional
        per-sensor (n,) / per-row (3n,) validity mask; returns an :class:`EkfResult`."""
        z = np.asarray(readings, dtype=float).reshape(-1)
        nr = self.model.n_rows
        if z.shape != (nr,):
            raise ValueError(f"readings must have {nr} entries ((n, 3) or (3n,)), got {np.shape(readings)}")
        rows = valid_rows(z, mask)
        innovation = np.full(nr, np.nan)
        k = int(rows.sum())
        if k == 0:
            return self._result(np.nan, 0, innovation, rows)
        h, Jp, Jo = self.model._eval(self.x[:3], self.x[6:])  # linearised at x_k^- (fix)
        if not (np.all(np.isfinite(h)) and np.all(np.isfinite(Jp)) and np.all(np.isfinite(Jo))):
            return self._result(np.inf, k, innovation, rows)
        H = np.zeros((k, self.nx))
        if k == nr:  # every row valid (the usual case): the same values without the row selection
            H[:, 0:3] = Jp
            H[:, 6:] = Jo
            nu = z - h
            r_var = self._var_rows
        else:
            H[:, 0:3] = Jp[rows]
            H[:, 6:] = Jo[rows]
            nu = z[rows] - h[rows]
            r_var = self._var_rows[rows]
        # Kalman update in the information (matrix-inversion-lemma) form, exact and O(k N^2):
        #   A = H^T U^-1 H, b = H^T U^-1 nu, M = P (I + A P)^-1,
        #   K = P H^T S^-1 = M H^T U^-1,  nu^T S^-1 nu = nu^T U^-1 nu - b^T M b.
        Hr = H / r_var[:, None]
        A = H.T @ Hr
        b = Hr.T @ nu
        P = self.P
        try:
            M = np.linalg.solve(self._I + P @ A, P).T
        except np.linalg.LinAlgError:
            return self._result(np.inf, k, innovation, rows)
        Mb = M @ b
        nis = float(nu @ (nu / r_var) - b @ Mb)
        self.x = self.x + Mb  # x+ = x- + K nu
        IKH = self._I - M @ A  # I - K H
        self.P = IKH @ P @ IKH.T + M @ A @ M.T  # Joseph form, K U K^T = M A M^T
        self.P = 0.5 * (self.P + self.P.T)
        self._normalise()
        innovation[rows] = nu
        return self._result(nis, k, innovation, rows)

    def step(self, readings, t, mask=None) -> EkfResult:
        """Predict from the last step time to ``t`` (s) with ``dt = t - t_last``, then update."""
        t = float(t)
        dt = t - self.t
        if not (np.isfinite(t) and dt >= 0):
            raise ValueError(f"t must be finite and >= the previous step time {self.t}, got {t}")
        self.predict(dt)
        self.t = t
        return self.update(readings, mask)

    def _result(self, nis, dof, innovation, rows):
        thr = chi2_threshold(self.nis_probability, dof)
        exceeded = bool(dof > 0 and not (nis <= thr))
        return EkfResult(
            t=self.t, state=self.x.copy(), covariance=self.P.copy(), position=self.x[:3].copy(),
            velocity=self.x[3:6].copy(), orientation=self.x[6:].copy(), nis=float(nis),
            dof=int(dof), nis_threshold=thr, nis_exceeded=exceeded, innovation=innovation,
            valid_rows=rows,
        )


class DipoleEkf(_ConstantVelocityEkf):
    """EKF for a magnet (known moment magnitude) on the robot, state ``[p, v, m_hat]`` (eq. 41).

    Parameters: ``sensor_positions`` (n, 3) m; ``moment_magnitude`` A m^2; prior ``x0`` (9,),
    ``P0`` (9, 9); ``sensor_orientations`` (n, 3, 3) world -> sensor (default identity);
    ``noise_std`` T (scalar, (n,), (n, 3)) -> U of eq. 52; ``sigma_a`` m/s^2 and
    ``sigma_omega`` rad/s (scalar or (3,)) -> Q of eq. 45; ``t0`` s the prior's time;
    ``nis_probability`` for the chi-square divergence flag.
    """

    def __init__(self, sensor_positions, moment_magnitude, x0, P0, *, sensor_orientations=None,
                 noise_std, sigma_a, sigma_omega, t0=0.0, nis_probability=0.999):
        model = MagnetOnRobotModel(sensor_positions, moment_magnitude, sensor_orientations)
        super().__init__(model, x0, P0, noise_std=noise_std, sigma_a=sigma_a,
                         sigma_omega=sigma_omega, t0=t0, nis_probability=nis_probability)

    @classmethod
    def from_sensor_array(cls, array, moment_magnitude, x0, P0, *, sigma_a, sigma_omega, t0=0.0,
                          nis_probability=0.999):
        """Build from a :class:`~magdrake.models.tracking.sensors.SensorArray` (positions,
        orientations and noise std taken from it)."""
        return cls(array.positions, moment_magnitude, x0, P0, sensor_orientations=array.orientations,
                   noise_std=array.noise_std, sigma_a=sigma_a, sigma_omega=sigma_omega, t0=t0,
                   nis_probability=nis_probability)

    @property
    def direction(self):
        return self.x[6:].copy()

    def _orientation_noise_map(self, o):
        return direction_rate_matrix(o)  # eq. 47, without the 1/2 of eq. 46 (see module doc)


class SensorPoseEkf(_ConstantVelocityEkf):
    """EKF for a tri-axis sensor on the robot and ``m`` stationary coils, state ``[p, v, q]``
    (eq. 42), ``q`` scalar-first body -> world.

    Parameters: ``coil_positions`` (m, 3) m, ``coil_moments`` (m, 3) A m^2 (during excitation);
    prior ``x0`` (10,), ``P0`` (10, 10); ``noise_std`` T per coil reading (scalar, (m,), (m, 3));
    ``sigma_a`` m/s^2, ``sigma_omega`` rad/s (body frame); ``t0``; ``nis_probability``.
    """

    def __init__(self, coil_positions, coil_moments, x0, P0, *, noise_std, sigma_a, sigma_omega,
                 t0=0.0, nis_probability=0.999):
        model = SensorOnRobotModel(coil_positions, coil_moments)
        super().__init__(model, x0, P0, noise_std=noise_std, sigma_a=sigma_a,
                         sigma_omega=sigma_omega, t0=t0, nis_probability=nis_probability)

    @property
    def quaternion(self):
        return self.x[6:].copy()

    def _orientation_noise_map(self, o):
        return 0.5 * quaternion_rate_matrix(o)  # eqs. 48-49

"""Measurement models of magnetic tracking systems (paper section IV-A, eqs. 35-40).

Two configurations:

* **Magnet on robot** (eqs. 35-36): a point dipole of known moment magnitude ``|m|`` at
  position ``p`` with unit direction ``m_hat``, observed by ``n`` stationary tri-axis sensors at
  ``p_s,i`` with orientations ``R_i``.  5-DoF pose (rotation about the moment axis is
  unobservable).
* **Sensor on robot** (eqs. 37-40): one tri-axis sensor at ``p_s`` with orientation quaternion
  ``q`` observes ``m`` stationary coils (dipoles ``m_j`` at ``p_j``) excited one at a time
  (time-division multiplexing), one 3-vector per coil.  6-DoF pose.

Conventions (SI units throughout: m, A m^2, T):

* ``R_i`` (``sensor_orientations``) is the **world -> sensor** rotation, the paper's
  :math:`{}^s_w R_i`: a field ``b_w`` expressed in the world frame reads ``b_s = R_i @ b_w`` in
  sensor ``i``'s frame.  The rows of ``R_i`` are the sensor axes written in world coordinates.
* Quaternions are scalar-first Hamilton quaternions ``q = [q0, q1, q2, q3]`` (eq. 37) describing
  the sensor (body) orientation: :func:`quaternion_to_rotation` gives the body -> world matrix
  ``R(q)``, so the world -> sensor matrix of eq. 38 is ``R(q).T``
  (:func:`world_to_sensor_rotation`).  Eq. 38 as printed has every diagonal entry equal to
  ``1 - 2 q2^2 - 2 q3^2``; the correct (2,2) entry is ``1 - 2 q1^2 - 2 q3^2`` and the correct
  (3,3) entry is ``1 - 2 q1^2 - 2 q2^2``.  This module uses the corrected matrix.
* Stacked measurement vectors are ``(3n,)``: ``[b_1x, b_1y, b_1z, b_2x, ...]`` (eqs. 36, 40).
* Orientation tangent spaces (for Levenberg-Marquardt and the Cramer-Rao bound):

  - unit direction: ``m_hat(delta) = normalize(m_hat + E delta)`` with ``E = tangent_basis(m_hat)``
    a (3, 2) orthonormal basis of the plane orthogonal to ``m_hat``; ``delta`` (2,) in rad.
  - quaternion: right (body-frame) perturbation ``q(theta) = q (x) exp(theta / 2)``, ``theta``
    (3,) a rotation vector in the body frame in rad, so ``R(q(theta)) = R(q) Exp(theta)``.

All model functions accept a single pose (``(3,)`` position) or a batch of ``K`` poses
(``(K, 3)`` positions, orientations ``(K, 3)`` / ``(K, 4)`` or one broadcast orientation);
batched inputs give a leading ``K`` axis on every output.
"""
from __future__ import annotations

from typing import Callable, Sequence, Union

import numpy as np

from ..constants import MU0_4PI

# The rotation utilities live in rotations.py; re-exported here (the public names of this module).
from .rotations import (
    as_quaternion,
    quaternion_angle,
    quaternion_from_rotvec,
    quaternion_multiply,
    quaternion_rate_matrix,
    quaternion_to_rotation,
    retract_direction,
    retract_quaternion,
    rotation_to_quaternion,
    skew,
    tangent_basis,
    world_to_sensor_rotation,
)

__all__ = [
    "skew",
    "quaternion_to_rotation",
    "world_to_sensor_rotation",
    "rotation_to_quaternion",
    "quaternion_multiply",
    "quaternion_from_rotvec",
    "quaternion_angle",
    "quaternion_rate_matrix",
    "tangent_basis",
    "retract_direction",
    "retract_quaternion",
    "per_sensor_array",
    "per_row_std",
    "valid_rows",
    "dipole_field_matrix",
    "magnet_measurement",
    "magnet_measurement_jacobian",
    "magnet_measurement_jacobian_tangent",
    "sensor_measurement",
    "sensor_measurement_jacobian",
    "sensor_measurement_jacobian_tangent",
    "MagnetOnRobotModel",
    "SensorOnRobotModel",
    "subtract_background",
]

# Below this source-to-sensor distance (m) the dipole model is singular.
_MIN_DISTANCE = 1e-12



# --------------------------------------------------------------------------------------------
# Argument handling
# --------------------------------------------------------------------------------------------
def per_sensor_array(value, n, name):
    """Broadcast a scalar, ``(n,)`` or ``(n, 3)`` per-sensor/per-axis quantity to ``(n, 3)``."""
    a = np.asarray(value, dtype=float)
    if a.ndim == 0:
        return np.full((n, 3), float(a))
    if a.shape == (n,):
        return np.repeat(a[:, None], 3, axis=1)
    if a.shape == (n, 3):
        return a.copy()
    raise ValueError(f"{name} must be a scalar, shape ({n},) or ({n}, 3), got {a.shape}")


def per_row_std(noise_std, n):
    """Per-row noise standard deviation (3n,) in T from a scalar, ``(n,)`` or ``(n, 3)`` std."""
    s = per_sensor_array(noise_std, n, "noise_std").reshape(-1)
    if not np.all(np.isfinite(s)) or np.any(s <= 0):
        raise ValueError("noise_std must be finite and > 0 (T) for every sensor axis")
    return s


def valid_rows(readings, mask=None):
    """Boolean (3n,) mask of usable measurement rows.

    ``readings`` is ``(n, 3)`` or ``(3n,)``; ``mask`` is ``None``, a per-sensor ``(n,)`` or per-row
    ``(3n,)`` boolean array (True = valid).  Non-finite readings are always invalid.
    """
    z = np.asarray(readings, dtype=float).reshape(-1)
    if z.size % 3:
        raise ValueError(f"readings must have shape (n, 3) or (3n,), got {np.shape(readings)}")
    rows = np.isfinite(z)
    if mask is not None:
        mk = np.asarray(mask, dtype=bool).reshape(-1)
        if mk.size == z.size // 3:
            mk = np.repeat(mk, 3)
        elif mk.size != z.size:
            raise ValueError(
                f"mask must have shape ({z.size // 3},) per sensor or ({z.size},) per row, "
                f"got {np.shape(mask)}"
            )
        rows &= mk
    return rows


def as_points(a, name, n=None):
    """``a`` as a float (n, 3) array of points (ValueError naming ``name`` otherwise)."""
    a = np.asarray(a, dtype=float)
    if a.ndim != 2 or a.shape[1] != 3 or (n is not None and a.shape[0] != n):
        exp = f"({n}, 3)" if n is not None else "(n, 3)"
        raise ValueError(f"{name} must have shape {exp}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite")
    return a


def as_rotations(R, n, name="sensor_orientations"):
    """``R`` as n rotation matrices (n, 3, 3); identities when None."""
    if R is None:
        return np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    R = np.asarray(R, dtype=float)
    if R.shape == (3, 3):
        R = np.broadcast_to(R, (n, 3, 3)).copy()
    if R.shape != (n, 3, 3):
        raise ValueError(f"{name} must have shape ({n}, 3, 3) or (3, 3), got {R.shape}")
    err = np.abs(np.einsum("nij,nkj->nik", R, R) - np.eye(3)).max() if n else 0.0
    if not np.isfinite(err) or err > 1e-6 or np.any(np.linalg.det(R) < 0):
        raise ValueError(f"{name} must be proper rotation matrices (orthonormal, det +1)")
    return R


def _pose_batch(position, orientation, dim, oname):
    p = np.asarray(position, dtype=float)
    o = np.asarray(orientation, dtype=float)
    if p.shape[-1:] != (3,) or p.ndim > 2:
        raise ValueError(f"position must have shape (3,) or (K, 3), got {p.shape}")
    if o.shape[-1:] != (dim,) or o.ndim > 2:
        raise ValueError(f"{oname} must have shape ({dim},) or (K, {dim}), got {o.shape}")
    single = p.ndim == 1 and o.ndim == 1
    P, O = np.atleast_2d(p), np.atleast_2d(o)
    K = max(P.shape[0], O.shape[0])
    if P.shape[0] not in (1, K) or O.shape[0] not in (1, K):
        raise ValueError(f"position has {P.shape[0]} poses but {oname} has {O.shape[0]}")
    return np.broadcast_to(P, (K, 3)), np.broadcast_to(O, (K, dim)), single


# --------------------------------------------------------------------------------------------
# Vectorised dipole kernel
# --------------------------------------------------------------------------------------------
def dipole_field_matrix(r):
    """Moment-to-field matrix ``M(r)`` with ``B = M(r) m`` (eq. 35 / eq. 4).

    M(r) = mu0/(4 pi) [3 r r^T / |r|^5 - I / |r|^3],  r = field point - dipole position.
    ``r`` (..., 3) -> (..., 3, 3), symmetric.
    """
    r = np.asarray(r, dtype=float)
    d2 = np.sum(r * r, axis=-1)
    inv_d3 = d2 ** -1.5
    inv_d5 = inv_d3 / d2
    return MU0_4PI * (
        3.0 * inv_d5[..., None, None] * r[..., :, None] * r[..., None, :]
        - inv_d3[..., None, None] * np.eye(3)
    )


_I3 = np.eye(3)


def _dipole_kernel(m, r, need_grad=True):
    """Field ``B``, moment matrix ``M`` (B = M m) and gradient ``G[..., i, j] = dB_i/dr_j``.

    ``m`` and ``r`` broadcast over leading axes (..., 3).  Non-finite at ``r = 0``.
    B = mu0/(4 pi |r|^3) [3 (m.r^) r^ - m],  M = mu0/(4 pi |r|^3) [3 r^ r^^T - I]  (eq. 4),
    G = 3 mu0/(4 pi |r|^4) [m r^^T + r^ m^T + (r^.m)(I - 5 r^ r^^T)]  (eq. 5).
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_d = 1.0 / np.sqrt(np.einsum("...i,...i->...", r, r))
        rh = r * inv_d[..., None]
        mb = np.asarray(m)
        rm = (rh * mb).sum(axis=-1)
        c3 = MU0_4PI * inv_d**3  # mu0/(4 pi |r|^3)
        rr = rh[..., :, None] * rh[..., None, :]
        M = c3[..., None, None] * (3.0 * rr - _I3)
        B = c3[..., None] * (3.0 * rm[..., None] * rh - mb)
        if not need_grad:
            return B, M, None
        G = (3.0 * c3 * inv_d)[..., None, None] * (
            mb[..., :, None] * rh[..., None, :]
            + rh[..., :, None] * mb[..., None, :]
            + rm[..., None, None] * (_I3 - 5.0 * rr)
        )
    return B, M, G


def _check_distance(r, what):
    d = np.sqrt(np.sum(r * r, axis=-1))
    if np.any(~(d >= _MIN_DISTANCE)):
        raise ValueError(f"dipole model is singular: {what} coincides with a dipole position")


# --------------------------------------------------------------------------------------------
# Magnet on robot (5-DoF), eqs. 35-36
# --------------------------------------------------------------------------------------------
def _magnet_eval(P, Mh, moment_magnitude, S, R, want_jac):
    """Batched core: P (K,3), Mh (K,3), S (n,3), R (n,3,3). No validation."""
    r = S[None, :, :] - P[:, None, :]  # (K, n, 3): sensor - magnet
    m = moment_magnitude * Mh[:, None, :]
    B, Mm, G = _dipole_kernel(m, r)
    K = P.shape[0]
    h = np.einsum("nij,knj->kni", R, B).reshape(K, -1)
    if not want_jac:
        return h, None, None
    Jp = -np.einsum("nij,knjl->knil", R, G).reshape(K, -1, 3)
    Jm = moment_magnitude * np.einsum("nij,knjl->knil", R, Mm).reshape(K, -1, 3)
    return h, Jp, Jm


def _magnet_args(position, direction, moment_magnitude, sensor_positions, sensor_orientations):
    S = as_points(sensor_positions, "sensor_positions")
    R = as_rotations(sensor_orientations, S.shape[0])
    P, Mh, single = _pose_batch(position, direction, 3, "direction")
    if not (np.isfinite(moment_magnitude) and moment_magnitude > 0):
        raise ValueError(f"moment_magnitude must be finite and > 0 (A m^2), got {moment_magnitude}")
    if not (np.all(np.isfinite(P)) and np.all(np.isfinite(Mh))):
        raise ValueError("position and direction must be finite")
    _check_distance(S[None] - P[:, None], "a sensor position")
    return P, Mh, S, R, single


def magnet_measurement(position, direction, moment_magnitude, sensor_positions,
                       sensor_orientations=None):
    """Stacked sensor readings ``h(p, m_hat)`` (3n,) of a magnet on the robot, eqs. 35-36.

    b_i = mu0/(4 pi) R_i [3 (m.r_i) r_i / |r_i|^5 - m / |r_i|^3],  r_i = p_s,i - p,
    m = moment_magnitude * direction (the physical dipole field; ``direction`` is used as given,
    so pass a unit vector).  Batched poses give (K, 3n).
    """
    P, Mh, S, R, single = _magnet_args(position, direction, moment_magnitude,
                                       sensor_positions, sensor_orientations)
    h = _magnet_eval(P, Mh, moment_magnitude, S, R, False)[0]
    return h[0] if single else h


def magnet_measurement_jacobian(position, direction, moment_magnitude, sensor_positions,
                                sensor_orientations=None):
    """``(h, dh/dp, dh/dm_hat)`` of eqs. 35-36: shapes (3n,), (3n, 3), (3n, 3).

    dh_i/dp = -R_i G(r_i)  (G = dipole field gradient, eq. 5, r_i = p_s,i - p);
    dh_i/dm_hat = |m| R_i M(r_i)  (the field is linear in the moment, see
    :func:`dipole_field_matrix`).  Batched poses add a leading K axis.
    """
    P, Mh, S, R, single = _magnet_args(position, direction, moment_magnitude,
                                       sensor_positions, sensor_orientations)
    h, Jp, Jm = _magnet_eval(P, Mh, moment_magnitude, S, R, True)
    return (h[0], Jp[0], Jm[0]) if single else (h, Jp, Jm)


def magnet_measurement_jacobian_tangent(position, direction, moment_magnitude,
                                        sensor_positions, sensor_orientations=None):
    """``(h, J, E)``: 5-parameter Jacobian ``J = [dh/dp, dh/dm_hat E]`` (3n, 5).

    Parameters are ``[dp (m), delta (rad, 2)]`` with ``m_hat(delta) = normalize(m_hat + E delta)``
    and ``E = tangent_basis(m_hat)`` (3, 2), returned as the third output.
    """
    P, Mh, S, R, single = _magnet_args(position, direction, moment_magnitude,
                                       sensor_positions, sensor_orientations)
    Mh = Mh / np.linalg.norm(Mh, axis=-1, keepdims=True)
    h, Jp, Jm = _magnet_eval(P, Mh, moment_magnitude, S, R, True)
    E = tangent_basis(Mh)
    J = np.concatenate([Jp, Jm @ E], axis=-1)
    return (h[0], J[0], E[0]) if single else (h, J, E)


# --------------------------------------------------------------------------------------------
# Sensor on robot (6-DoF), eqs. 37-40
# --------------------------------------------------------------------------------------------
def _sensor_eval(P, Q, C, Mc, want_jac):
    """Batched core: P (K,3), Q (K,4), coil positions C (m,3), coil moments Mc (m,3)."""
    qn = np.linalg.norm(Q, axis=-1)
    Qh = Q / qn[:, None]
    Rws = quaternion_to_rotation(Qh)  # body -> world (K, 3, 3)
    r = P[:, None, :] - C[None, :, :]  # sensor - coil (K, m, 3)
    B, _, G = _dipole_kernel(Mc[None, :, :], r)
    bs = np.einsum("kji,kmj->kmi", Rws, B)  # R^T b_w  (K, m, 3)
    K = P.shape[0]
    h = bs.reshape(K, -1)
    if not want_jac:
        return h, None, None, None
    Jp = np.einsum("kji,kmjl->kmil", Rws, G).reshape(K, -1, 3)
    Jth = skew(bs).reshape(K, -1, 3)  # d b_s / d theta (body-frame rotation vector)
    Jq = 2.0 * np.einsum("krt,kqt->krq", Jth, quaternion_rate_matrix(Qh)) / qn[:, None, None]
    return h, Jp, Jq, Jth


def _sensor_args(position, quaternion, coil_positions, coil_moments):
    C = as_points(coil_positions, "coil_positions")
    Mc = as_points(coil_moments, "coil_moments", C.shape[0])
    P, Q, single = _pose_batch(position, quaternion, 4, "quaternion")
    as_quaternion(Q, "quaternion")
    if not np.all(np.isfinite(P)):
        raise ValueError("position must be finite")
    _check_distance(P[:, None] - C[None], "the sensor position")
    return P, Q, C, Mc, single


def sensor_measurement(position, quaternion, coil_positions, coil_moments):
    """Stacked readings ``h(p_s, q)`` (3m,) of a sensor on the robot, eqs. 39-40.

    b_j = R(q)^T mu0/(4 pi) [3 (m_j.r_j) r_j / |r_j|^5 - m_j / |r_j|^3],  r_j = p_s - p_j,
    with ``R(q)^T`` the corrected eq. 38; ``q`` is normalised internally, so ``h`` is invariant to
    the scale of ``q``.  Batched poses give (K, 3m).
    """
    P, Q, C, Mc, single = _sensor_args(position, quaternion, coil_positions, coil_moments)
    h = _sensor_eval(P, Q, C, Mc, False)[0]
    return h[0] if single else h


def sensor_measurement_jacobian(position, quaternion, coil_positions, coil_moments):
    """``(h, J)`` with ``J = [dh/dp_s, dh/dq]`` of shape (3m, 7).

    dh_j/dp_s = R^T G_j(p_s) (eq. 5 gradient at the sensor);
    dh_j/dq = 2 [b_j]_x C_s(q^)^T / |q|  (chain rule through q^ = q/|q|, R(q^ (x) exp(theta/2))
    = R Exp(theta), and dtheta = 2 C_s^T dq^ with C_s of eq. 49); the columns are orthogonal
    to ``q`` because ``h`` does not depend on the scale of ``q``.
    """
    P, Q, C, Mc, single = _sensor_args(position, quaternion, coil_positions, coil_moments)
    h, Jp, Jq, _ = _sensor_eval(P, Q, C, Mc, True)
    J = np.concatenate([Jp, Jq], axis=-1)
    return (h[0], J[0]) if single else (h, J)


def sensor_measurement_jacobian_tangent(position, quaternion, coil_positions, coil_moments):
    """``(h, J)`` with the 6-parameter Jacobian ``J = [dh/dp_s, dh/dtheta]`` (3m, 6).

    ``theta`` (rad) is the body-frame rotation vector of ``q (x) exp(theta/2)``;
    dh_j/dtheta = [b_j]_x  (b_j the sensor-frame reading), since R^T -> (I - [theta]_x) R^T.
    """
    P, Q, C, Mc, single = _sensor_args(position, quaternion, coil_positions, coil_moments)
    h, Jp, _, Jth = _sensor_eval(P, Q, C, Mc, True)
    J = np.concatenate([Jp, Jth], axis=-1)
    return (h[0], J[0]) if single else (h, J)


# --------------------------------------------------------------------------------------------
# Thin model objects (validated once, fast repeated evaluation for the estimators)
# --------------------------------------------------------------------------------------------
class MagnetOnRobotModel:
    """Magnet (known ``|m|``) on the robot, ``n`` stationary sensors; eqs. 35-36.

    ``sensor_orientations``: (n, 3, 3) world -> sensor rotations (default identity).
    Pose: ``position`` (3,) m and unit ``direction`` (3,).  Tangent parameters: 5.
    """

    n_tangent = 5
    n_orientation = 3

    def __init__(self, sensor_positions, moment_magnitude, sensor_orientations=None):
        self.sensor_positions = as_points(sensor_positions, "sensor_positions")
        n = self.sensor_positions.shape[0]
        if n == 0:
            raise ValueError("sensor_positions must contain at least one sensor")
        self.sensor_orientations = as_rotations(sensor_orientations, n)
        self._identity = bool(np.all(self.sensor_orientations == np.eye(3)))
        mm = float(moment_magnitude)
        if not (np.isfinite(mm) and mm > 0):
            raise ValueError(f"moment_magnitude must be finite and > 0 (A m^2), got {moment_magnitude}")
        self.moment_magnitude = mm

    @property
    def n_sensors(self):
        return self.sensor_positions.shape[0]

    @property
    def n_rows(self):
        return 3 * self.n_sensors

    def world_field(self, position, direction):
        """Physical field of the magnet at the sensors in the world frame, (n, 3) T."""
        p = np.asarray(position, dtype=float).reshape(1, 3)
        m = self.moment_magnitude * np.asarray(direction, dtype=float).reshape(1, 3)
        r = self.sensor_positions[None] - p[:, None]
        _check_distance(r, "a sensor position")
        return _dipole_kernel(m[:, None, :], r)[0][0]

    def measure(self, position, direction):
        """Stacked readings (3n,) in the sensor frames (eq. 36)."""
        return magnet_measurement(position, direction, self.moment_magnitude,
                                  self.sensor_positions, self.sensor_orientations)

    def jacobian(self, position, direction):
        """``(h, dh/dp, dh/dm_hat)``, see :func:`magnet_measurement_jacobian`."""
        return magnet_measurement_jacobian(position, direction, self.moment_magnitude,
                                           self.sensor_positions, self.sensor_orientations)

    def jacobian_tangent(self, position, direction):
        """``(h, J (3n, 5), E (3, 2))``, see :func:`magnet_measurement_jacobian_tangent`."""
        return magnet_measurement_jacobian_tangent(position, direction, self.moment_magnitude,
                                                   self.sensor_positions, self.sensor_orientations)

    # fast unvalidated single-pose evaluation used inside the estimators (non-finite on failure)
    def _eval(self, p, o, want_jac=True):
        r = self.sensor_positions - p
        B, M, G = _dipole_kernel(self.moment_magnitude * o, r, want_jac)
        if self._identity:
            h = B.reshape(-1)
            if not want_jac:
                return h, None, None
            return h, -G.reshape(-1, 3), self.moment_magnitude * M.reshape(-1, 3)
        R = self.sensor_orientations
        h = np.einsum("nij,nj->ni", R, B).reshape(-1)
        if not want_jac:
            return h, None, None
        return h, -(R @ G).reshape(-1, 3), self.moment_magnitude * (R @ M).reshape(-1, 3)

    def _linear_moment_matrix(self, p):
        """(3n, 3) matrix A with h = A m for the full moment ``m`` at position ``p``."""
        r = self.sensor_positions - p[None]
        return np.einsum("nij,njl->nil", self.sensor_orientations,
                         dipole_field_matrix(r)).reshape(-1, 3)


class SensorOnRobotModel:
    """Tri-axis sensor on the robot, ``m`` stationary coils excited one at a time; eqs. 37-40.

    ``coil_moments`` (m, 3) A m^2 are the moments during excitation (current times the coil's
    unit-current moment).  Pose: ``position`` (3,) m and quaternion ``q`` (4,) scalar-first,
    body -> world.  Tangent parameters: 6 (position, body rotation vector).
    """

    n_tangent = 6
    n_orientation = 4

    def __init__(self, coil_positions, coil_moments):
        self.coil_positions = as_points(coil_positions, "coil_positions")
        if self.coil_positions.shape[0] == 0:
            raise ValueError("coil_positions must contain at least one coil")
        self.coil_moments = as_points(coil_moments, "coil_moments", self.coil_positions.shape[0])

    @property
    def n_coils(self):
        return self.coil_positions.shape[0]

    n_sensors = n_coils  # one 3-vector reading per coil

    @property
    def n_rows(self):
        return 3 * self.n_coils

    def world_field(self, position):
        """Field of each coil at the sensor position in the world frame, (m, 3) T."""
        p = np.asarray(position, dtype=float).reshape(1, 3)
        r = p[:, None] - self.coil_positions[None]
        _check_distance(r, "the sensor position")
        return _dipole_kernel(self.coil_moments[None], r)[0][0]

    def measure(self, position, quaternion):
        """Stacked readings (3m,) in the sensor frame (eq. 40)."""
        return sensor_measurement(position, quaternion, self.coil_positions, self.coil_moments)

    def jacobian(self, position, quaternion):
        """``(h, J (3m, 7))``, see :func:`sensor_measurement_jacobian`."""
        return sensor_measurement_jacobian(position, quaternion, self.coil_positions,
                                           self.coil_moments)

    def jacobian_tangent(self, position, quaternion):
        """``(h, J (3m, 6))``, see :func:`sensor_measurement_jacobian_tangent`."""
        return sensor_measurement_jacobian_tangent(position, quaternion, self.coil_positions,
                                                   self.coil_moments)

    def _eval(self, p, q, want_jac=True, tangent=False):
        qn = np.sqrt(q @ q)
        qh = q / qn
        R = quaternion_to_rotation(qh)  # body -> world
        B, _, G = _dipole_kernel(self.coil_moments, p - self.coil_positions, want_jac)
        bs = B @ R  # rows (R^T b_j)^T
        h = bs.reshape(-1)
        if not want_jac:
            return h, None, None
        Jp = (R.T @ G).reshape(-1, 3)
        Jth = skew(bs).reshape(-1, 3)
        if tangent:
            return h, Jp, Jth
        return h, Jp, 2.0 * Jth @ quaternion_rate_matrix(qh).T / qn


# --------------------------------------------------------------------------------------------
# Background subtraction
# --------------------------------------------------------------------------------------------
Background = Union[np.ndarray, Callable[[np.ndarray], np.ndarray]]


def subtract_background(readings, backgrounds, *, sensor_positions=None, sensor_orientations=None,
                        frame="sensor"):
    """Remove known fields (actuators, Earth field) from stationary-sensor readings.

    b_magnet,i = b_i - sum_k R_i^(w) B_k(p_s,i)

    ``readings``: (n, 3) or (3n,) in the sensor frames.  ``backgrounds``: one item or a sequence;
    each item is either an (n, 3) array (expressed in ``frame``: "sensor" or "world") or a
    callable ``f(points (n, 3)) -> (n, 3)`` returning the world-frame field in T at the sensor
    positions (``sensor_positions`` then required).  World-frame fields are rotated into the
    sensor frames with ``sensor_orientations`` (world -> sensor, default identity).  Returns the
    corrected readings in the input shape; NaN readings stay NaN.
    """
    z = np.asarray(readings, dtype=float)
    shape = z.shape
    z = z.reshape(-1, 3) if z.ndim == 1 and z.size % 3 == 0 else z
    if z.ndim != 2 or z.shape[1] != 3:
        raise ValueError(f"readings must have shape (n, 3) or (3n,), got {shape}")
    n = z.shape[0]
    if frame not in ("sensor", "world"):
        raise ValueError(f"frame must be 'sensor' or 'world', got {frame!r}")
    R = as_rotations(sensor_orientations, n)
    items: Sequence = backgrounds if isinstance(backgrounds, (list, tuple)) else [backgrounds]
    total = np.zeros((n, 3))
    for k, item in enumerate(items):
        if callable(item):
            if sensor_positions is None:
                raise ValueError("sensor_positions is required when a background is a callable")
            S = as_points(sensor_positions, "sensor_positions", n)
            bw = np.asarray(item(S), dtype=float)
            if bw.shape != (n, 3):
                raise ValueError(f"background callable {k} must return shape ({n}, 3), got {bw.shape}")
            total += np.einsum("nij,nj->ni", R, bw)
        else:
            b = np.asarray(item, dtype=float)
            if b.shape != (n, 3):
                raise ValueError(f"background array {k} must have shape ({n}, 3), got {b.shape}")
            total += np.einsum("nij,nj->ni", R, b) if frame == "world" else b
    return (z - total).reshape(shape)

"""Rotation utilities of the tracking models: skew matrices, scalar-first Hamilton quaternions
(eq. 37), tangent bases of unit directions and their retractions.

Split out of :mod:`magdrake.models.tracking.measurement` (which re-exports every name); the
conventions are that module's: ``quaternion_to_rotation`` gives the body -> world matrix, the
world -> sensor matrix of eq. 38 is its transpose; a direction's tangent perturbation is
``normalize(m_hat + E delta)`` with ``E = tangent_basis(m_hat)``; a quaternion's is the right
(body-frame) ``q (x) exp(theta / 2)``.
"""
from __future__ import annotations

import numpy as np

__all__ = [
    "skew",
    "as_quaternion",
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
]

# --------------------------------------------------------------------------------------------
# Small rotation utilities
# --------------------------------------------------------------------------------------------
def skew(v):
    """Cross-product matrix ``[v]_x`` with ``[v]_x w = v x w``; ``v`` (..., 3) -> (..., 3, 3)."""
    v = np.asarray(v, dtype=float)
    S = np.zeros(v.shape + (3,))
    S[..., 0, 1] = -v[..., 2]
    S[..., 0, 2] = v[..., 1]
    S[..., 1, 0] = v[..., 2]
    S[..., 1, 2] = -v[..., 0]
    S[..., 2, 0] = -v[..., 1]
    S[..., 2, 1] = v[..., 0]
    return S


def as_quaternion(q, name="q"):
    q = np.asarray(q, dtype=float)
    if q.shape[-1:] != (4,):
        raise ValueError(f"{name} must have shape (4,) or (K, 4) [q0, q1, q2, q3], got {q.shape}")
    n = np.linalg.norm(q, axis=-1)
    if not np.all(np.isfinite(q)) or np.any(n < 1e-12):
        raise ValueError(f"{name} must be a finite, non-zero quaternion, got {q.tolist()}")
    return q, n


def quaternion_to_rotation(q):
    """Body -> world rotation matrix of the scalar-first Hamilton quaternion ``q`` (normalised).

    R(q) = [[1-2(q2^2+q3^2), 2(q1q2-q0q3), 2(q1q3+q0q2)],
            [2(q1q2+q0q3), 1-2(q1^2+q3^2), 2(q2q3-q0q1)],
            [2(q1q3-q0q2), 2(q2q3+q0q1), 1-2(q1^2+q2^2)]]
    The paper's eq. 38 (world -> sensor) is ``R(q).T`` (with its diagonal misprints corrected).
    ``q`` (..., 4) -> (..., 3, 3).
    """
    q, n = as_quaternion(q)
    q = q / n[..., None]
    q0, q1, q2, q3 = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (q2 * q2 + q3 * q3)
    R[..., 0, 1] = 2 * (q1 * q2 - q0 * q3)
    R[..., 0, 2] = 2 * (q1 * q3 + q0 * q2)
    R[..., 1, 0] = 2 * (q1 * q2 + q0 * q3)
    R[..., 1, 1] = 1 - 2 * (q1 * q1 + q3 * q3)
    R[..., 1, 2] = 2 * (q2 * q3 - q0 * q1)
    R[..., 2, 0] = 2 * (q1 * q3 - q0 * q2)
    R[..., 2, 1] = 2 * (q2 * q3 + q0 * q1)
    R[..., 2, 2] = 1 - 2 * (q1 * q1 + q2 * q2)
    return R


def world_to_sensor_rotation(q):
    """World -> sensor rotation :math:`{}^s_w R(q)` of eq. 38 (corrected), ``= R(q).T``."""
    return np.swapaxes(quaternion_to_rotation(q), -1, -2)


def rotation_to_quaternion(R):
    """Scalar-first unit quaternion (q0 >= 0) of a body -> world rotation matrix (Shepperd)."""
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3):
        raise ValueError(f"R must have shape (3, 3), got {R.shape}")
    tr = np.trace(R)
    cands = np.array([tr, R[0, 0], R[1, 1], R[2, 2]])
    k = int(np.argmax(cands))
    if k == 0:
        s = 2.0 * np.sqrt(max(1.0 + tr, 0.0))
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif k == 1:
        s = 2.0 * np.sqrt(max(1.0 + 2 * R[0, 0] - tr, 0.0))
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif k == 2:
        s = 2.0 * np.sqrt(max(1.0 + 2 * R[1, 1] - tr, 0.0))
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = 2.0 * np.sqrt(max(1.0 + 2 * R[2, 2] - tr, 0.0))
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    q = np.array(q)
    q /= np.linalg.norm(q)
    return -q if q[0] < 0 else q


def quaternion_multiply(a, b):
    """Hamilton product ``a (x) b`` of scalar-first quaternions, (..., 4)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    a0, a1, a2, a3 = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    b0, b1, b2, b3 = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack(
        [
            a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
            a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
            a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
            a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0,
        ],
        axis=-1,
    )


def quaternion_from_rotvec(theta):
    """Unit quaternion ``exp(theta/2) = [cos(|theta|/2), sin(|theta|/2) theta/|theta|]``."""
    theta = np.asarray(theta, dtype=float)
    a = np.linalg.norm(theta, axis=-1, keepdims=True)
    half = 0.5 * a
    # sin(a/2)/a with its Taylor series near 0
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(a > 1e-8, np.sin(half) / np.where(a > 0, a, 1.0), 0.5 - a * a / 48.0)
    return np.concatenate([np.cos(half), s * theta], axis=-1)


def quaternion_angle(q_a, q_b):
    """Rotation angle (rad) between two orientations, ``2 acos(|<q_a, q_b>|)`` (sign-invariant)."""
    q_a, na = as_quaternion(q_a, "q_a")
    q_b, nb = as_quaternion(q_b, "q_b")
    c = np.abs(np.sum(q_a * q_b, axis=-1)) / (na * nb)
    return 2.0 * np.arccos(np.clip(c, 0.0, 1.0))


def quaternion_rate_matrix(q):
    """Matrix ``C_s(q)`` of eq. 49: ``q_dot = 1/2 C_s(q) omega`` with ``omega`` in the body frame.

    C_s(q) omega = q (x) [0, omega]; its columns are orthonormal and orthogonal to a unit ``q``.
    """
    q = np.asarray(q, dtype=float)
    q0, q1, q2, q3 = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    C = np.empty(q.shape[:-1] + (4, 3))
    C[..., 0, :] = np.stack([-q1, -q2, -q3], axis=-1)
    C[..., 1, :] = np.stack([q0, -q3, q2], axis=-1)
    C[..., 2, :] = np.stack([q3, q0, -q1], axis=-1)
    C[..., 3, :] = np.stack([-q2, q1, q0], axis=-1)
    return C


def tangent_basis_single(m):
    """Single-vector version of :func:`tangent_basis` (same choice of axes, no array overhead)."""
    a0, a1, a2 = abs(m[0]), abs(m[1]), abs(m[2])
    k = 0 if (a0 <= a1 and a0 <= a2) else (1 if a1 <= a2 else 2)
    e1 = -m[k] * m
    e1[k] += 1.0
    e1 /= np.sqrt(e1 @ e1)
    E = np.empty((3, 2))
    E[:, 0] = e1
    E[0, 1] = m[1] * e1[2] - m[2] * e1[1]
    E[1, 1] = m[2] * e1[0] - m[0] * e1[2]
    E[2, 1] = m[0] * e1[1] - m[1] * e1[0]
    return E


def tangent_basis(direction):
    """Orthonormal basis ``E`` (..., 3, 2) of the plane orthogonal to the unit vector(s) ``direction``.

    ``E[:, 0]`` is the world axis least aligned with ``direction`` made orthogonal to it,
    ``E[:, 1] = direction x E[:, 0]``.  Deterministic, so the same basis is used for a Jacobian
    and for the retraction :func:`retract_direction`.
    """
    m = np.asarray(direction, dtype=float)
    if m.shape == (3,):
        return tangent_basis_single(m / np.sqrt(m @ m))
    m = m / np.linalg.norm(m, axis=-1, keepdims=True)
    k = np.argmin(np.abs(m), axis=-1)
    a = np.zeros_like(m)
    np.put_along_axis(a, np.asarray(k)[..., None], 1.0, axis=-1)
    e1 = a - np.sum(a * m, axis=-1, keepdims=True) * m
    e1 /= np.linalg.norm(e1, axis=-1, keepdims=True)
    e2 = np.cross(m, e1)
    return np.stack([e1, e2], axis=-1)


def retract_direction(direction, delta, basis=None):
    """Tangent-space update of a unit vector: ``normalize(m_hat + E delta)``, ``delta`` (2,) rad."""
    m = np.asarray(direction, dtype=float)
    E = tangent_basis(m) if basis is None else basis
    v = m + E @ np.asarray(delta, dtype=float)
    return v / np.sqrt(v @ v)


def retract_quaternion(q, theta):
    """Right (body-frame) update ``q (x) exp(theta/2)`` of a quaternion, normalised."""
    out = quaternion_multiply(q, quaternion_from_rotvec(theta))
    return out / np.linalg.norm(out, axis=-1, keepdims=True)

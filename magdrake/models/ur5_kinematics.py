"""UR5 standard Denavit-Hartenberg kinematics (pure numpy, no Drake).

Parameters are Universal Robots' published UR5 standard-DH table ("Parameters for calculations
of kinematics and dynamics", universal-robots.com; see urdf/README.md). Forward kinematics of
the tool flange (tool0) in the base frame:

    T_06(q) = prod_{i=1..6} A_i(q_i),   A_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i),

    A_i = [[c_t, -s_t c_a,  s_t s_a, a_i c_t],
           [s_t,  c_t c_a, -c_t s_a, a_i s_t],
           [0,    s_a,      c_a,     d_i    ],
           [0,    0,        0,       1      ]]

with theta_i = q_i, c_t = cos(theta_i), s_t = sin(theta_i), c_a = cos(alpha_i), s_a = sin(alpha_i)
(Spong, Hutchinson & Vidyasagar, "Robot Modeling and Control", eq. 3.10). Lengths in m,
angles in rad.
"""
from __future__ import annotations

import numpy as np

__all__ = [
    "UR5_DH",
    "UR5_JOINT_NAMES",
    "UR5_POSITION_LOWER",
    "UR5_POSITION_UPPER",
    "UR5_VELOCITY_LIMIT",
    "UR5_EFFORT_LIMIT",
    "dh_transform",
    "dh_forward_kinematics",
]

# Standard DH table, one row per joint: (d_i, a_i, alpha_i); theta_i = q_i.
UR5_DH = np.array(
    [
        [0.089159, 0.0, np.pi / 2],
        [0.0, -0.425, 0.0],
        [0.0, -0.39225, 0.0],
        [0.10915, 0.0, np.pi / 2],
        [0.09465, 0.0, -np.pi / 2],
        [0.0823, 0.0, 0.0],
    ]
)
UR5_DH.setflags(write=False)

UR5_JOINT_NAMES = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)


def _frozen(values) -> np.ndarray:
    a = np.array(values, dtype=float)
    a.setflags(write=False)
    return a


# UR5 (CB3) datasheet: every joint +-360 deg, 180 deg/s; rated torque 150 N m (base, shoulder,
# elbow) and 28 N m (wrists).
UR5_POSITION_LOWER = _frozen([-2 * np.pi] * 6)
UR5_POSITION_UPPER = _frozen([2 * np.pi] * 6)
UR5_VELOCITY_LIMIT = _frozen([np.pi] * 6)
UR5_EFFORT_LIMIT = _frozen([150.0, 150.0, 150.0, 28.0, 28.0, 28.0])


def dh_transform(theta, d: float, a: float, alpha: float) -> np.ndarray:
    """A = Rz(theta) Tz(d) Tx(a) Rx(alpha) for an array of angles theta (shape S) -> (S, 4, 4)."""
    th = np.asarray(theta, dtype=float)
    ct, st = np.cos(th), np.sin(th)
    ca, sa = np.cos(alpha), np.sin(alpha)
    A = np.zeros(th.shape + (4, 4))
    A[..., 0, 0] = ct
    A[..., 0, 1] = -st * ca
    A[..., 0, 2] = st * sa
    A[..., 0, 3] = a * ct
    A[..., 1, 0] = st
    A[..., 1, 1] = ct * ca
    A[..., 1, 2] = -ct * sa
    A[..., 1, 3] = a * st
    A[..., 2, 1] = sa
    A[..., 2, 2] = ca
    A[..., 2, 3] = d
    A[..., 3, 3] = 1.0
    return A


def dh_forward_kinematics(q, dh=UR5_DH) -> np.ndarray:
    """Pose of tool0 in the base frame, T_06 = prod_i Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i).

    q: joint angles (6,) -> (4, 4), or batched (K, 6) -> (K, 4, 4). dh: (6, 3) rows
    (d_i, a_i, alpha_i), default UR5_DH.
    """
    q = np.asarray(q, dtype=float)
    table = np.asarray(dh, dtype=float)
    if table.ndim != 2 or table.shape[1] != 3:
        raise ValueError(f"dh must have shape (n, 3) rows (d, a, alpha), got {table.shape}")
    n = table.shape[0]
    if q.ndim not in (1, 2) or q.shape[-1] != n:
        raise ValueError(f"q must have shape ({n},) or (K, {n}), got {q.shape}")
    if not np.all(np.isfinite(q)):
        raise ValueError("q must be finite (got NaN or inf)")
    T = np.broadcast_to(np.eye(4), q.shape[:-1] + (4, 4)).copy()
    for i, (d, a, alpha) in enumerate(table):
        T = T @ dh_transform(q[..., i], d, a, alpha)
    return T

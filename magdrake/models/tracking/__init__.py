"""Magnetic pose tracking (paper section IV): measurement models, sensor arrays, EKF and LM.

Pure numpy/scipy; the Drake LeafSystem wrappers live in ``magdrake.systems``.  See
``docs/tracking.md`` for conventions (world -> sensor rotations, scalar-first quaternions) and
the corrections made to the paper's equations.
"""
from .ekf import (
    DipoleEkf,
    EkfResult,
    SensorPoseEkf,
    chi2_threshold,
    dipole_prior,
    direction_rate_matrix,
    sensor_pose_prior,
)
from .lm import (
    DipoleLmTracker,
    LmResult,
    SensorPoseLmTracker,
    levenberg_marquardt,
    multistart_magnet_pose,
    multistart_sensor_pose,
    solve_magnet_pose,
    solve_sensor_pose,
)
from .measurement import (
    MagnetOnRobotModel,
    SensorOnRobotModel,
    dipole_field_matrix,
    magnet_measurement,
    magnet_measurement_jacobian,
    magnet_measurement_jacobian_tangent,
    per_row_std,
    quaternion_angle,
    quaternion_from_rotvec,
    quaternion_multiply,
    quaternion_rate_matrix,
    quaternion_to_rotation,
    retract_direction,
    retract_quaternion,
    rotation_to_quaternion,
    sensor_measurement,
    sensor_measurement_jacobian,
    sensor_measurement_jacobian_tangent,
    skew,
    subtract_background,
    tangent_basis,
    valid_rows,
    world_to_sensor_rotation,
)
from .sensors import SensorArray, grid_positions, ring_orientations, ring_positions

__all__ = [
    "DipoleEkf", "EkfResult", "SensorPoseEkf", "chi2_threshold", "dipole_prior",
    "direction_rate_matrix", "sensor_pose_prior",
    "DipoleLmTracker", "LmResult", "SensorPoseLmTracker", "levenberg_marquardt",
    "multistart_magnet_pose", "multistart_sensor_pose", "solve_magnet_pose", "solve_sensor_pose",
    "MagnetOnRobotModel", "SensorOnRobotModel", "dipole_field_matrix", "magnet_measurement",
    "magnet_measurement_jacobian", "magnet_measurement_jacobian_tangent", "per_row_std",
    "quaternion_angle", "quaternion_from_rotvec", "quaternion_multiply", "quaternion_rate_matrix",
    "quaternion_to_rotation", "retract_direction", "retract_quaternion", "rotation_to_quaternion",
    "sensor_measurement", "sensor_measurement_jacobian", "sensor_measurement_jacobian_tangent",
    "skew", "subtract_background", "tangent_basis", "valid_rows", "world_to_sensor_rotation",
    "SensorArray", "grid_positions", "ring_orientations", "ring_positions",
]

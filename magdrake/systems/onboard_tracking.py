"""Sensor on the robot, stationary beacon coils: 6-DoF tracking systems (paper eqs. 37-40, 42).

``OnboardMagneticSensor`` is a tri-axis magnetometer fixed in a robot body; ``m`` stationary
beacon coils (point dipoles of moment ``M_j`` while excited) are excited one after another
within each sample (time division multiplexing).  The sensor reports, per beacon, the field
difference "coil on" minus "coil off", which removes every field that is constant over the
excitation cycle (the robot's own magnet, the Earth field, slowly varying actuator fields)::

    z_j = clip(R_WS^T B_dip(M_j, c_j; p_WS) + bias + u_j, +/- saturation),  u_j ~ N(0, sigma^2)   (eq. 40)

``p_WS = X_WB p_BS``, ``R_WS = R_WB R_BS`` (the sensor's mounting in the body).  Noise, bias,
saturation, dead channels and reproducible seeding are those of
:class:`~magdrake.models.tracking.sensors.SensorArray`, applied to the ``m`` excitation channels
(identity orientations: the field is already in the sensor frame).  The cycle is assumed short
against the robot's motion (all beacons read at the sample instant).

``SensorPoseEkfEstimator`` (state ``[p, v, q]``, eq. 42, constant velocity, eqs. 43-49 and
Algorithm 1 through :class:`~magdrake.models.tracking.ekf.SensorPoseEkf`) and
``SensorPoseLmEstimator`` (:class:`~magdrake.models.tracking.lm.SensorPoseLmTracker`) estimate
the sensor pose and output the *robot's* pose through the known mounting, with the port
contract of :mod:`magdrake.systems.estimators` (``readings``, ``valid``, ``background`` in;
``poses`` = ``[p_WB (m), heading]`` with heading = R_WB h_B, ``covariance``, ``nis`` out) plus
``quaternion`` (4, scalar-first, R_WB).  ``covariance`` is the (6, 6) tangent covariance of
``[dp_S, dtheta_S]`` (m, rad; body-frame rotation vector of the sensor), row-major.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Optional

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem

from ..models.tracking.ekf import SensorPoseEkf
from ..models.tracking.lm import LmResult, SensorPoseLmTracker
from ..models.tracking.measurement import SensorOnRobotModel, quaternion_to_rotation, rotation_to_quaternion
from ..models.tracking.sensors import SensorArray
from .estimators import EkfState, EstimatorBase, ImmutableState, ekf_update
from .events import declare_event_state
from .sensor_array import seed_entropy

__all__ = ["OnboardMagneticSensor", "SensorPoseEkfEstimator", "SensorPoseLmEstimator", "Mounting"]


@dataclass(frozen=True)
class Mounting:
    """The sensor in the robot body: ``p_BS`` (3,) m, ``R_BS`` (3, 3); ``heading_B`` (3,) unit."""

    p_BS: np.ndarray
    R_BS: np.ndarray
    heading_B: np.ndarray

    @staticmethod
    def make(p_BS=(0.0, 0.0, 0.0), R_BS=None, heading_B=(1.0, 0.0, 0.0)) -> "Mounting":
        p = np.asarray(p_BS, float).reshape(3)
        R = np.eye(3) if R_BS is None else np.asarray(R_BS, float).reshape(3, 3)
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0:
            raise ValueError("R_BS must be a rotation matrix")
        h = np.asarray(heading_B, float).reshape(3)
        if not np.linalg.norm(h) > 0:
            raise ValueError("heading_B must be a non-zero 3-vector")
        return Mounting(p, R, h / np.linalg.norm(h))

    def sensor_pose(self, X_WB: RigidTransform) -> tuple[np.ndarray, np.ndarray]:
        """``(p_WS, R_WS)``."""
        R_WB = X_WB.rotation().matrix()
        return X_WB.translation() + R_WB @ self.p_BS, R_WB @ self.R_BS

    def robot_pose(self, p_WS, q_WS) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(p_WB, heading_W, q_WB)`` from the sensor pose."""
        R_WS = quaternion_to_rotation(np.asarray(q_WS, float) / np.linalg.norm(q_WS))
        R_WB = R_WS @ self.R_BS.T
        return np.asarray(p_WS, float) - R_WB @ self.p_BS, R_WB @ self.heading_B, rotation_to_quaternion(R_WB)


@dataclass(frozen=True)
class _Sample(ImmutableState):
    k: int
    readings: np.ndarray
    valid: np.ndarray
    true_field: np.ndarray
    pose: np.ndarray           # (6,) true [p_WB, heading] at the sample


class OnboardMagneticSensor(LeafSystem):
    """A tri-axis sensor in body ``body_index`` reading ``m`` beacon coils (module docstring).

    ``beacon_positions`` (m, 3) m, ``beacon_moments`` (m, 3) A m^2 during excitation;
    ``mounting``: :class:`Mounting`; ``noise_std`` T (scalar or (m,)), ``bias`` T, ``sample_rate``
    Hz, ``saturation`` T (None: none), ``dead_channels`` (beacon indices read as NaN), ``seed``;
    ``offset`` s: first sample time.

    Input ``body_poses`` (the plant's).  Outputs (held; before the first sample: NaN / 0):
    ``readings`` (3m, T, sensor frame), ``valid`` (m), ``actuator_field`` (3m, zeros: the
    on-off difference has no actuator part), ``true_field`` (3m, noise-free), ``sampled_pose``
    (6, the true ``[p_WB, heading]`` at the sample instant: the reference of the localisation error).
    """

    def __init__(self, body_index, beacon_positions, beacon_moments, *, mounting: Mounting | None = None,
                 noise_std=0.0, bias=None, sample_rate: float = 100.0, saturation=None, dead_channels=(),
                 seed=0, offset: float = 0.0, name: str = "onboard_sensor"):
        super().__init__()
        self.model = SensorOnRobotModel(beacon_positions, beacon_moments)
        m = self.model.n_coils
        self.mounting = mounting or Mounting.make()
        self.sensors = SensorArray(positions=np.zeros((m, 3)), noise_std=noise_std, bias=bias,
                                   sample_rate=sample_rate, saturation=saturation, dead_sensors=tuple(dead_channels),
                                   seed=seed)
        # the noise seed is a parameter of the Context (see set_noise_seed)
        self._seed_param = self.DeclareAbstractParameter(AbstractValue.Make(int(seed_entropy(seed))))
        self._body = int(body_index)
        self.offset = float(offset)
        self.n_sensors = m
        self._poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        init = _Sample(0, np.full(3 * m, np.nan), np.zeros(m), np.zeros(3 * m), np.full(6, np.nan))
        self._state = self.DeclareAbstractState(AbstractValue.Make(init))
        self.DeclarePeriodicUnrestrictedUpdateEvent(self.sensors.dt, self.offset, self._update)
        deps = {self.all_state_ticket()}
        get = lambda c: c.get_abstract_state(self._state).get_value()
        self.DeclareVectorOutputPort("readings", 3 * m, lambda c, o: o.SetFromVector(get(c).readings),
                                     prerequisites_of_calc=deps)
        self.DeclareVectorOutputPort("valid", m, lambda c, o: o.SetFromVector(get(c).valid), prerequisites_of_calc=deps)
        self.DeclareVectorOutputPort("actuator_field", 3 * m, lambda c, o: o.SetFromVector(np.zeros(3 * m)))
        self.DeclareVectorOutputPort("true_field", 3 * m, lambda c, o: o.SetFromVector(get(c).true_field),
                                     prerequisites_of_calc=deps)
        self.DeclareVectorOutputPort("sampled_pose", 6, lambda c, o: o.SetFromVector(get(c).pose),
                                     prerequisites_of_calc=deps)
        self.set_name(name)

    @property
    def period(self) -> float:
        return self.sensors.dt

    def noise_seed(self, context) -> int:
        """The sensor-noise seed of the run in ``context`` (a parameter; default ``seed``)."""
        return int(context.get_abstract_parameter(self._seed_param).get_value())

    def set_noise_seed(self, context, seed: int) -> None:
        """Set the sensor-noise seed of the run in ``context`` (this system's mutable context)."""
        if int(seed) < 0:
            raise ValueError(f"seed must be a non-negative int, got {seed}")
        context.get_mutable_abstract_parameter(self._seed_param).set_value(int(seed))

    def field_at(self, X_WB: RigidTransform) -> np.ndarray:
        """Noise-free readings (m, 3) T in the sensor frame for body pose ``X_WB``."""
        p, R = self.mounting.sensor_pose(X_WB)
        return self.model.measure(p, rotation_to_quaternion(R)).reshape(-1, 3)

    def _update(self, context, state):
        prev = context.get_abstract_state(self._state).get_value()
        X = self._poses.Eval(context)[self._body]
        try:
            b = self.field_at(X)
        except ValueError:  # the sensor at a beacon centre: no reading
            b = np.full((self.n_sensors, 3), np.nan)
        arr = copy.copy(self.sensors)  # a per-sample generator on a shallow copy: the system is not changed
        arr.rng = np.random.default_rng([self.noise_seed(context), prev.k])
        z, valid = arr.read(b)
        pose = np.concatenate([X.translation(), X.rotation().matrix() @ self.mounting.heading_B])
        state.get_mutable_abstract_state(self._state).set_value(
            _Sample(prev.k + 1, z.reshape(-1), valid.astype(float), b.reshape(-1), pose))


@dataclass(frozen=True)
class _Out(ImmutableState):
    poses: np.ndarray        # (6,) robot [p, heading]
    covariance: np.ndarray   # (36,) sensor tangent covariance
    nis: np.ndarray          # (2,)
    quaternion: np.ndarray   # (4,) robot R_WB
    exceed_run: int = 0      # consecutive samples with NIS above threshold
    stale_run: int = 0       # consecutive samples that used no reading (the stall event)


def _robot_out(mounting: Mounting, p_S, q_S, C6, nis, dof, run, stale=0) -> _Out:
    p, h, q = mounting.robot_pose(p_S, q_S)
    return _Out(np.concatenate([p, h]), np.asarray(C6, float).reshape(-1), np.array([nis, float(dof)]), q, run,
                stale)


class _SensorPoseBase(EstimatorBase):
    def _declare_sensor_outputs(self, state_value):
        self._state = self.DeclareAbstractState(AbstractValue.Make(state_value))
        if self._events:  # abstract state 1 (0 is the filter state)
            declare_event_state(self)
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._period, self._offset, self._update)
        deps = {self.all_state_ticket()}
        for port, size, attr in (("poses", 6, "poses"), ("covariance", 36, "covariance"), ("nis", 2, "nis"),
                                 ("quaternion", 4, "quaternion")):
            self.DeclareVectorOutputPort(
                port, size, lambda c, o, a=attr: o.SetFromVector(getattr(self._value(c).out, a)),
                prerequisites_of_calc=deps)


class SensorPoseEkfEstimator(_SensorPoseBase):
    """EKF of the sensor pose (state ``[p, v, q]``, eq. 42) giving the robot pose (module docstring).

    ``sensor``: an :class:`OnboardMagneticSensor` (beacons, noise, rate, mounting taken from it);
    prior ``x0`` (10,), ``P0`` (10, 10) of the *sensor* (e.g.
    :func:`~magdrake.models.tracking.ekf.sensor_pose_prior`); ``sigma_a`` m/s^2, ``sigma_omega``
    rad/s; other keywords as :class:`~magdrake.systems.estimators.DipoleEkfEstimator`.
    """

    def __init__(self, sensor: OnboardMagneticSensor, x0, P0, *, sigma_a, sigma_omega, noise_std=None,
                 sample_rate=None, offset=None, t0=0.0, nis_probability=0.999, nis_consecutive=3, events=True,
                 name="ekf"):
        super().__init__(sensor, noise_std=noise_std, sample_rate=sample_rate, offset=offset,
                         nis_probability=nis_probability, nis_consecutive=nis_consecutive, events=events, name=name)
        self._mounting = sensor.mounting
        mdl = sensor.model
        self._ekf = SensorPoseEkf(mdl.coil_positions, mdl.coil_moments, x0, P0, noise_std=self._noise_std,
                                  sigma_a=sigma_a, sigma_omega=sigma_omega, t0=t0, nis_probability=nis_probability)
        e = self._ekf
        self._declare_sensor_outputs(EkfState(e.x.copy(), e.P.copy(), e.t, self._outputs(e.x, e.P, np.nan, 0)))

    def _outputs(self, x, P, nis, dof, run=0, stale=0) -> _Out:
        from ..models.tracking.measurement import quaternion_rate_matrix

        # tangent covariance: dq = 1/2 C_s(q) dtheta  =>  dtheta = 2 C_s^T dq (C_s^T C_s = I3)
        C = quaternion_rate_matrix(x[6:] / np.linalg.norm(x[6:]))
        T = np.zeros((6, 7))
        T[:3, :3] = np.eye(3)
        T[3:, 3:] = 2.0 * C.T
        idx = [0, 1, 2, 6, 7, 8, 9]
        C6 = T @ P[np.ix_(idx, idx)] @ T.T
        return _robot_out(self._mounting, x[:3], x[6:], C6, nis, dof, run, stale)

    def _update(self, context, state):
        ekf_update(self, context, state)


@dataclass(frozen=True)
class _LmState(ImmutableState):
    last: Optional[LmResult]
    k: int
    out: _Out


class SensorPoseLmEstimator(_SensorPoseBase):
    """Per-sample Levenberg-Marquardt sensor pose, warm-started, giving the robot pose.

    ``initial_position`` (3,) m and ``initial_quaternion`` (4,) of the *sensor* and/or ``bounds``
    (multi-start box); other keywords as :class:`~magdrake.systems.estimators.DipoleLmEstimator`.
    Needs >= 6 usable rows (two beacons); otherwise the last estimate is held.
    """

    def __init__(self, sensor: OnboardMagneticSensor, *, initial_position=None, initial_quaternion=None,
                 bounds=None, noise_std=None, sample_rate=None, offset=None, n_starts=8, seed=0,
                 nis_probability=0.999, nis_consecutive=3, events=True, name="lm", **lm_options):
        super().__init__(sensor, noise_std=noise_std, sample_rate=sample_rate, offset=offset,
                         nis_probability=nis_probability, nis_consecutive=nis_consecutive, events=events, name=name)
        if initial_position is None and bounds is None:
            raise ValueError("SensorPoseLmEstimator needs initial_position/initial_quaternion or bounds")
        self._mounting = sensor.mounting
        self._seed = int(seed)
        mdl = sensor.model
        self._tracker = SensorPoseLmTracker(mdl.coil_positions, mdl.coil_moments, noise_std=self._noise_std,
                                            bounds=bounds, initial_position=initial_position,
                                            initial_quaternion=initial_quaternion, n_starts=n_starts, seed=self._seed,
                                            nis_probability=nis_probability, **lm_options)
        p0 = np.zeros(3) if initial_position is None else np.asarray(initial_position, float)
        q0 = np.array([1.0, 0, 0, 0]) if initial_quaternion is None else np.asarray(initial_quaternion, float)
        self._declare_sensor_outputs(_LmState(None, 0, _robot_out(self._mounting, p0, q0, np.full(36, np.nan),
                                                                   np.nan, 0, 0)))

    def _update(self, context, state):
        s, t, res = self._lm_solve(context, 6)  # 6-DoF pose: at least 6 usable rows
        events = self._event_writer(context, state)
        if res is None:  # hold the last estimate
            stale = self._stall_event(t, 0, s.out.stale_run, events)  # no update was made
            out = _Out(s.out.poses, s.out.covariance, np.array([np.nan, 0.0]), s.out.quaternion, 0, stale)
            state.get_mutable_abstract_state(self._state).set_value(_LmState(s.last, s.k + 1, out))
            return
        run = self._nis_event(t, res.nis, res.dof, res.nis_threshold, res.nis_exceeded, s.out.exceed_run, events)
        stale = self._stall_event(t, int(res.dof), s.out.stale_run, events)
        out = _robot_out(self._mounting, res.position, res.orientation, res.covariance, res.nis, res.dof, run, stale)
        state.get_mutable_abstract_state(self._state).set_value(_LmState(res, s.k + 1, out))

"""Magnet-pose estimators as LeafSystems: ``DipoleEkfEstimator`` and ``DipoleLmEstimator``.

Both wrap the pure-numpy trackers of :mod:`magdrake.models.tracking` (see ``docs/tracking.md``)
for a magnet of known moment magnitude on the robot and a stationary sensor array, and share
one port contract, so either (or a user's own estimator with the same ports) can replace
:class:`~magdrake.systems.robot_pose.RobotPoses` in front of the controllers.

At every update time ``t_k = offset + k / sample_rate`` (periodic unrestricted update; the
default offset lies just after the sensor sample, so the new readings are seen) the estimator
forms the background-corrected measurement and runs one step:

    z = readings - background          (use case II: known actuator fields removed)
    rows used: valid[i] = 1 and z finite (dead / NaN / saturated sensors are excluded)

* ``DipoleEkfEstimator``: :class:`~magdrake.models.tracking.ekf.DipoleEkf`, state
  ``[p, v, m_hat]`` (eq. 41), constant-velocity model (eqs. 43-49) with the actual period
  ``dt = t_k - t_{k-1}`` from the context times, corrected Algorithm 1; starts from the
  constructor's prior ``(x0, P0)`` at ``t0`` (never the true state).
* ``DipoleLmEstimator``: :class:`~magdrake.models.tracking.lm.DipoleLmTracker`, per-sample
  Levenberg-Marquardt warm-started from the last estimate (initial guess or multi-start in
  ``bounds`` when there is none; a bounded multi-start retry when the warm start fails).

Filter / warm-start state lives in the context (abstract state); the Python objects carry no
hidden state between steps.

Divergence events: when ``NIS > chi2.ppf(nis_probability, dof)`` for ``nis_consecutive``
consecutive samples, one "tracking" event is added to the estimator's event state (Context
state, :mod:`magdrake.systems.events`) per episode (re-armed when NIS falls below the threshold; at most one event per simulated second).
For a consistent estimator the false-alarm probability per sample is
``(1 - nis_probability)^nis_consecutive`` (1e-9 with the defaults).

Stall events: when the estimator makes no update for ``stall_time`` seconds in a row (default
0.5 s, at least 3 samples) because too few readings are usable (every sensor dead, NaN or
saturated: the EKF then only predicts; the LM needs 5 sensors and holds its last estimate),
one "tracking_stalled" event is added per episode.  The runner ends such a
run with status "estimator_stalled": its estimate no longer follows the robot.

Ports (identical for both)
--------------------------
Inputs:
  - ``readings``: 3n, T, sensor frames (``MagneticSensorArray.readings``).
  - ``valid``: n, 1.0 / 0.0 per sensor; if left unconnected every sensor counts as valid.
  - ``background``: 3n, T, sensor frames, subtracted before estimation (connect
    ``MagneticSensorArray.actuator_field``, or leave unconnected for zeros).
Outputs (held between updates; before the first update: the prior / initial guess):
  - ``poses``: 6, ``[p (m), m_hat]`` world frame, the ``RobotPoses`` format for one robot.
  - ``covariance``: 25, row-major (5, 5) covariance of the tangent pose ``[dp, delta]``
    (m, rad) with ``m_hat(delta) = normalize(m_hat + E delta)``, ``E = tangent_basis(m_hat)``.
  - ``pose_covariance``: 36, row-major (6, 6) covariance of ``[p, m_hat]`` (ambient
    coordinates, ``blkdiag(I, E) C blkdiag(I, E)^T``; rank 5).
  - ``nis``: 2, ``[NIS, dof]`` of the last update (``[NaN, 0]`` when no row was usable).
    EKF: ``NIS = nu^T S^-1 nu``, ``dof`` = used rows; LM: ``NIS = |r_w|^2``,
    ``dof`` = used rows - 5.
"""
from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import Optional

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from ..models.tracking.ekf import DipoleEkf
from ..models.tracking.lm import DipoleLmTracker, LmResult
from ..models.tracking.measurement import tangent_basis, valid_rows
from ..models.tracking.sensors import SensorArray
from .events import EventWriter, declare_event_state

__all__ = ["DipoleEkfEstimator", "DipoleLmEstimator", "tangent_to_pose_covariance"]

#: Default delay of the estimator update after the sensor sample, as a fraction of the period.
_DEFAULT_DELAY = 1e-4


def tangent_to_pose_covariance(C, direction) -> np.ndarray:
    """(6, 6) covariance of ``[p, m_hat]`` from the (5, 5) tangent covariance ``C`` of
    ``[dp, delta]``: ``T C T^T``, ``T = blkdiag(I_3, E)``, ``E = tangent_basis(direction)``."""
    T = np.zeros((6, 5))
    T[:3, :3] = np.eye(3)
    T[3:, 3:] = tangent_basis(np.asarray(direction, float))
    return T @ np.asarray(C, float) @ T.T


def _sensor_layout(sensors):
    """``(SensorArray, sensor offset or None)`` from a SensorArray or a MagneticSensorArray."""
    if isinstance(sensors, SensorArray):
        return sensors, None
    arr = getattr(sensors, "sensors", None)
    if isinstance(arr, SensorArray):
        return arr, float(sensors.offset)
    raise ValueError("sensors must be a SensorArray or a MagneticSensorArray, "
                     f"got {type(sensors).__name__}")


class ImmutableState:
    """Frozen state value: arrays are made read-only, so Drake's state clones may share it
    (``deepcopy`` returns the object itself, which saves a deep copy per update)."""

    def __post_init__(self):
        for v in self.__dict__.values():
            if isinstance(v, np.ndarray):
                v.setflags(write=False)

    def __deepcopy__(self, memo):
        return self


@dataclass(frozen=True)
class _Out(ImmutableState):
    poses: np.ndarray        # (6,)
    covariance: np.ndarray   # (25,)
    pose_cov: np.ndarray     # (36,)
    nis: np.ndarray          # (2,)
    exceed_run: int = 0      # consecutive samples with NIS above threshold
    stale_run: int = 0       # consecutive samples that used no reading


class EstimatorBase(LeafSystem):
    """Ports, timing, measurement assembly and NIS events shared by the estimators."""

    def __init__(self, sensors, *, noise_std, sample_rate, offset, nis_probability,
                 nis_consecutive, events, name, stall_time=0.5):
        super().__init__()
        arr, sensor_offset = _sensor_layout(sensors)
        self._array = arr
        n = arr.n_sensors
        self._n = n
        self._noise_std = arr.noise_std if noise_std is None else noise_std
        rate = arr.sample_rate if sample_rate is None else float(sample_rate)
        if not (np.isfinite(rate) and rate > 0):
            raise ValueError(f"sample_rate must be finite and > 0 (Hz), got {sample_rate}")
        self._period = 1.0 / rate
        if offset is None:
            offset = (sensor_offset or 0.0) + _DEFAULT_DELAY * self._period
        offset = float(offset)
        if not (np.isfinite(offset) and offset >= 0):
            raise ValueError(f"offset must be finite and >= 0 (s), got {offset}")
        self._offset = offset
        if not 0.0 < nis_probability < 1.0:
            raise ValueError(f"nis_probability must be in (0, 1), got {nis_probability}")
        self._nis_probability = float(nis_probability)
        if int(nis_consecutive) != nis_consecutive or nis_consecutive < 1:
            raise ValueError(f"nis_consecutive must be a positive integer, got {nis_consecutive}")
        self._nis_consecutive = int(nis_consecutive)
        if not (np.isfinite(stall_time) and stall_time > 0):
            raise ValueError(f"stall_time must be finite and > 0 (s), got {stall_time}")
        self._stall_samples = max(3, int(math.ceil(float(stall_time) * rate)))
        self._events = bool(events)  # NIS / stall events: Context state, declared after the filter state
        self._name = name
        self._readings = self.DeclareVectorInputPort("readings", 3 * n)
        self._valid = self.DeclareVectorInputPort("valid", n)
        self._background = self.DeclareVectorInputPort("background", 3 * n)

    def _declare_outputs(self, state_value):
        self._state = self.DeclareAbstractState(AbstractValue.Make(state_value))
        if self._events:  # abstract state 1 (0 is the filter state)
            declare_event_state(self)
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._period, self._offset, self._update)
        deps = {self.all_state_ticket()}
        for port, size, attr in (("poses", 6, "poses"), ("covariance", 25, "covariance"),
                                 ("pose_covariance", 36, "pose_cov"), ("nis", 2, "nis")):
            self.DeclareVectorOutputPort(
                port, size, lambda c, o, a=attr: o.SetFromVector(getattr(self._value(c).out, a)),
                prerequisites_of_calc=deps)

    # ------------------------------------------------------------------ accessors
    @property
    def period(self) -> float:
        """Update period (s)."""
        return self._period

    @property
    def offset(self) -> float:
        """Time of the first update (s)."""
        return self._offset

    @property
    def n_sensors(self) -> int:
        return self._n

    def _value(self, context):
        return context.get_abstract_state(self._state).get_value()

    # ------------------------------------------------------------------ shared step parts
    def _measurement(self, context):
        """Background-corrected readings (3n,) and the per-sensor validity mask (n,) bool."""
        z = np.array(self._readings.Eval(context), float)
        if self._background.HasValue(context):
            z = z - np.asarray(self._background.Eval(context), float)
        if self._valid.HasValue(context):
            mask = np.asarray(self._valid.Eval(context), float) > 0.5
        else:
            mask = np.ones(self._n, bool)
        return z, mask

    def _lm_solve(self, context, min_rows: int):
        """One warm-started LM solve for the sample at ``context`` (state s, time t, result):
        result None when fewer than ``min_rows`` sensors are usable or the solution is not finite
        (the caller then holds its last estimate).  The tracker's random generator is seeded by
        (seed, sample index), so a multi-start is reproducible."""
        s = self._value(context)
        z, mask = self._measurement(context)
        t = context.get_time()
        tr = copy.copy(self._tracker)  # a per-sample worker: the system's tracker is not changed
        tr.last = s.last
        tr.rng = np.random.default_rng([self._seed, s.k])
        res = tr.step(z, t, mask=mask) if int(valid_rows(z, mask).sum()) >= min_rows else None
        if res is not None and not (np.all(np.isfinite(res.position)) and np.all(np.isfinite(res.orientation))):
            res = None
        return s, t, res

    def _event_writer(self, context, state):
        """An :class:`~magdrake.systems.events.EventWriter` for this update (None without events)."""
        return EventWriter(self, context, state) if self._events else None

    def _nis_event(self, t, nis, dof, threshold, exceeded, prev_run, events) -> int:
        """Update the exceedance run length and raise one "tracking" event per episode
        (``events``: this update's :meth:`_event_writer`)."""
        run = prev_run + 1 if exceeded else 0
        if run == self._nis_consecutive and events is not None:
            events.add(
                t, "tracking",
                f"{self._name}: NIS {nis:.4g} above the chi-square threshold {threshold:.4g} "
                f"(dof {dof}, p = {self._nis_probability}) for {run} consecutive samples: "
                "the estimate is inconsistent with the readings (divergence, outlier or "
                "unmodelled field)", once_key=f"nis:{self._name}:{int(t)}")
        return run

    def _stall_event(self, t, used_rows: int, prev_run: int, events) -> int:
        """Update the run of samples that used no reading; one "tracking_stalled" event per episode."""
        run = prev_run + 1 if used_rows == 0 else 0
        if run == self._stall_samples and events is not None:
            events.add(
                t, "tracking_stalled",
                f"{self._name}: no usable sensor reading for {run} consecutive samples "
                f"({run * self._period:.3g} s): every sensor is dead, NaN or saturated, so the "
                "estimate no longer follows the robot", once_key=f"stall:{self._name}:{t:.9g}")
        return run


# ====================================================================================== EKF
_POSE_IX = np.ix_([0, 1, 2, 6, 7, 8], [0, 1, 2, 6, 7, 8])  # [p, m_hat] rows/columns of the EKF covariance


@dataclass(frozen=True)
class EkfState(ImmutableState):
    x: np.ndarray
    P: np.ndarray
    t: float
    out: _Out


class DipoleEkfEstimator(EstimatorBase):
    """EKF magnet-pose estimator (state ``[p, v, m_hat]``), see the module docstring.

    ``sensors``: a ``SensorArray`` or a ``MagneticSensorArray`` (layout, orientations, noise and
    rate taken from it); ``moment_magnitude`` A m^2; prior ``x0`` (9,), ``P0`` (9, 9) (e.g. from
    :func:`~magdrake.models.tracking.ekf.dipole_prior`) at time ``t0`` s; ``sigma_a`` m/s^2 and
    ``sigma_omega`` rad/s process noise (scalar or (3,)); ``noise_std`` T assumed sensor noise
    (default: the array's; must be > 0); ``sample_rate`` Hz (default: the array's);
    ``offset`` s (default: sensor offset + 1e-4 period); ``nis_probability``,
    ``nis_consecutive``, ``events`` (bool: keep NIS / stall events in the Context),
    ``name`` (used in event texts).
    """

    def __init__(self, sensors, moment_magnitude, x0, P0, *, sigma_a, sigma_omega, noise_std=None,
                 sample_rate=None, offset=None, t0=0.0, nis_probability=0.999, nis_consecutive=3,
                 events=True, name="ekf"):
        super().__init__(sensors, noise_std=noise_std, sample_rate=sample_rate, offset=offset,
                         nis_probability=nis_probability, nis_consecutive=nis_consecutive,
                         events=events, name=name)
        arr = self._array
        self._ekf = DipoleEkf(arr.positions, moment_magnitude, x0, P0,
                              sensor_orientations=arr.orientations, noise_std=self._noise_std,
                              sigma_a=sigma_a, sigma_omega=sigma_omega, t0=t0,
                              nis_probability=nis_probability)
        e = self._ekf
        self._declare_outputs(EkfState(e.x.copy(), e.P.copy(), e.t,
                                        self._outputs(e.x, e.P, np.nan, 0)))

    @staticmethod
    def _outputs(x, P, nis, dof, run=0, stale=0) -> _Out:
        pose_cov = P[_POSE_IX]
        T = np.zeros((6, 5))
        T[:3, :3] = np.eye(3)
        T[3:, 3:] = tangent_basis(x[6:])
        C = T.T @ pose_cov @ T
        return _Out(np.concatenate([x[:3], x[6:]]), C.reshape(-1), pose_cov.reshape(-1),
                    np.array([nis, float(dof)]), run, stale)

    def _update(self, context, state):
        ekf_update(self, context, state)


def ekf_update(system, context, state):
    """One EKF step of an estimator system (``_ekf``, ``_outputs``, an ``EkfState`` state):
    restore the filter from the context, predict to the context time, update, store."""
    s = system._value(context)
    z, mask = system._measurement(context)
    ekf = copy.copy(system._ekf)  # a per-sample worker: the system's filter is not changed
    ekf.x, ekf.P, ekf.t = s.x.copy(), s.P.copy(), s.t
    t = context.get_time()
    res = ekf.step(z, t, mask=mask)
    events = system._event_writer(context, state)
    run = system._nis_event(t, res.nis, res.dof, res.nis_threshold, res.nis_exceeded, s.out.exceed_run, events)
    stale = system._stall_event(t, int(res.dof), s.out.stale_run, events)
    out = system._outputs(ekf.x, ekf.P, res.nis, res.dof, run, stale)
    state.get_mutable_abstract_state(system._state).set_value(EkfState(ekf.x.copy(), ekf.P.copy(), ekf.t, out))


# ======================================================================================= LM
@dataclass(frozen=True)
class _LmState(ImmutableState):
    last: Optional[LmResult]
    k: int
    out: _Out


class DipoleLmEstimator(EstimatorBase):
    """Per-sample Levenberg-Marquardt magnet-pose estimator, see the module docstring.

    ``sensors``: a ``SensorArray`` or ``MagneticSensorArray``; ``moment_magnitude`` A m^2;
    ``initial_position`` (3,) m and ``initial_direction`` (3,) (first warm start) and/or
    ``bounds`` ``[[xmin, ymin, zmin], [xmax, ymax, zmax]]`` m (multi-start when there is no
    estimate yet, and the retry box when a warm start fails); ``n_starts``, ``start_method``
    ("random" | "grid"), ``seed`` (multi-start draws, sample ``k`` uses
    ``default_rng([seed, k])``), ``restart_on_failure``; ``noise_std``, ``sample_rate``,
    ``offset``, ``nis_probability``, ``nis_consecutive``, ``events``, ``name`` as for the EKF;
    ``lm_options``: ``max_iterations`` (50), ``ftol``, ``xtol``, ``gtol`` (1e-10), ``lambda0``.
    With fewer than 5 usable rows the last estimate is held and ``nis`` is ``[NaN, 0]``.
    """

    def __init__(self, sensors, moment_magnitude, *, initial_position=None, initial_direction=None,
                 bounds=None, noise_std=None, sample_rate=None, offset=None, n_starts=8,
                 start_method="random", seed=0, restart_on_failure=True, nis_probability=0.999,
                 nis_consecutive=3, events=True, name="lm", **lm_options):
        super().__init__(sensors, noise_std=noise_std, sample_rate=sample_rate, offset=offset,
                         nis_probability=nis_probability, nis_consecutive=nis_consecutive,
                         events=events, name=name)
        if initial_position is None and bounds is None:
            raise ValueError("DipoleLmEstimator needs initial_position/initial_direction or bounds")
        seed = int(seed)
        if seed < 0:
            raise ValueError(f"seed must be a non-negative int, got {seed}")
        self._seed = seed
        arr = self._array
        self._tracker = DipoleLmTracker(
            arr.positions, moment_magnitude, noise_std=self._noise_std,
            sensor_orientations=arr.orientations, bounds=bounds, initial_position=initial_position,
            initial_direction=initial_direction, n_starts=n_starts, start_method=start_method,
            seed=seed, restart_on_failure=restart_on_failure, nis_probability=nis_probability,
            **lm_options)
        if initial_position is not None:
            p0, m0 = self._tracker._initial
            pose0 = np.concatenate([p0, m0])
        else:
            b = np.asarray(bounds, float)
            pose0 = np.concatenate([0.5 * (b[0] + b[1]), [0.0, 0.0, 1.0]])
        nan5 = np.full((5, 5), np.nan)
        self._declare_outputs(_LmState(None, 0, _Out(pose0, nan5.reshape(-1), np.full(36, np.nan),
                                                     np.array([np.nan, 0.0]))))

    def _update(self, context, state):
        s, t, res = self._lm_solve(context, 5)  # 5-DoF pose: at least 5 usable sensors
        events = self._event_writer(context, state)
        if res is None:  # hold the last estimate
            stale = self._stall_event(t, 0, s.out.stale_run, events)  # no update was made
            out = _Out(s.out.poses, s.out.covariance, s.out.pose_cov, np.array([np.nan, 0.0]), 0, stale)
            state.get_mutable_abstract_state(self._state).set_value(_LmState(s.last, s.k + 1, out))
            return
        run = self._nis_event(t, res.nis, res.dof, res.nis_threshold, res.nis_exceeded, s.out.exceed_run, events)
        C = res.covariance
        out = _Out(res.pose, C.reshape(-1), tangent_to_pose_covariance(C, res.orientation).reshape(-1),
                   np.array([res.nis, float(res.dof)]), run, 0)
        state.get_mutable_abstract_state(self._state).set_value(_LmState(res, s.k + 1, out))

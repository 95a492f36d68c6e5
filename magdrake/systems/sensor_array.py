"""``MagneticSensorArray``: stationary tri-axis magnetometers sampling the total field (section IV).

At every sample time ``t_k = offset + k / sample_rate`` (periodic unrestricted update; readings
held between samples) the array evaluates the total world-frame field at its sensors,

    b_w,i = sum_robots B_dip(m_r, p_r; p_s,i) + sum_sources B_s(p_s,i; u_s, X_WS)   (eqs. 4, 9, 35)

(robot magnets as point dipoles of world moment ``m_r = R_WB m_B`` at ``p_r = X_WB p_BM``, like
:class:`~magdrake.systems.magnetic_wrench.MagneticWrench`; actuators through the same
:class:`~magdrake.systems.magnetic_wrench.SourceBinding` list and ``<source>_command`` ports),
and reads it through :class:`~magdrake.models.tracking.sensors.SensorArray`::

    z_i = clip(R_i b_w,i + bias_i + u_i, +/- saturation),  u_i ~ N(0, diag(sigma_i^2))   (eq. 51)

``R_i`` is the world -> sensor rotation.  Dead, non-finite or saturated sensors are flagged
invalid.  The known actuator contribution ``R_i sum_s B_s(p_s,i)`` (commanded currents, known
magnet poses; no noise, no bias) is output alongside, sampled at the same instant, so an
estimator can subtract it (the paper's use case II).

Noise is reproducible and a pure function of the context: sample ``k`` draws from
``np.random.default_rng([entropy, k])``, ``entropy`` fixed at construction from the array's
``seed`` (an int is used as is; a Generator gives one draw; None gives fresh OS entropy).  The
system works on a shallow copy of the array, so the caller's ``SensorArray.rng`` is untouched.

Ports
-----
Inputs:
  - ``body_poses``: the plant's ``body_poses`` output (list of RigidTransform).
  - ``<source>_command``: one vector port per current-driven source (size ``n_inputs``, A).
Outputs (held sample values; before the first sample: readings NaN, valid 0, fields 0):
  - ``readings``: 3n, T, sensor frames, ``[z_1x, z_1y, z_1z, z_2x, ...]``.
  - ``valid``: n, 1.0 (usable) / 0.0 (dead, NaN or saturated).
  - ``actuator_field``: 3n, T, sensor frames, the known actuator contribution.
  - ``true_field``: 3n, T, sensor frames, the noise-free total field (for tests and logs).
  - ``sampled_pose``: 6, the true ``[p (m), m_hat]`` of magnet ``tracked_magnet`` at the sample
    instant (NaN when none is named): the reference for the localisation error of an estimate
    made from that sample, free of the hold latency between samples.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem

from ..models.dipole import dipole_field
from ..models.field_sources import DipoleSource, LinearCurrentSource
from ..models.tracking.sensors import SensorArray
from .magnetic_wrench import declare_command_ports
from .magnetic_wrench import RobotMagnet, SourceBinding

__all__ = ["MagneticSensorArray"]


@dataclass(frozen=True)
class _Sample:
    """One held sample (immutable: read-only arrays; Drake's state clones share it)."""

    k: int                   # index of the next sample
    readings: np.ndarray     # (3n,)
    valid: np.ndarray        # (n,) float 1/0
    actuator: np.ndarray     # (3n,)
    true_field: np.ndarray   # (3n,)
    tracked: np.ndarray      # (6,) true [p, m_hat] of the tracked magnet at the sample (NaN: none)

    def __post_init__(self):
        for v in (self.readings, self.valid, self.actuator, self.true_field, self.tracked):
            v.setflags(write=False)

    def __deepcopy__(self, memo):
        return self


def seed_entropy(seed) -> int:
    """The int seed of a random parameter from an int >= 0, a numpy Generator or None (fresh entropy)."""
    if isinstance(seed, np.random.Generator):
        return int(seed.integers(0, 2**63 - 1))
    if seed is None:
        return int(np.random.SeedSequence().entropy)
    seed = int(seed)
    if seed < 0:
        raise ValueError(f"seed must be a non-negative int, a Generator or None, got {seed}")
    return seed


def _dipole_field_safe(m, p, points):
    """``dipole_field`` with NaN (instead of an error) at sensors that coincide with the dipole."""
    try:
        return dipole_field(m, p, points)
    except ValueError:
        out = np.full((points.shape[0], 3), np.nan)
        for i, x in enumerate(points):
            try:
                out[i] = dipole_field(m, p, x[None])[0]
            except ValueError:
                pass
        return out


class MagneticSensorArray(LeafSystem):
    """Stationary sensor array sampling robot magnets and actuators (see module docstring).

    ``sensors``: a :class:`SensorArray` (positions, orientations, noise, bias, sample rate,
    saturation, dead sensors, seed); ``magnets``: robot magnets to sense (``RobotMagnet``:
    ``body_index``, body-frame ``moment_B`` A m^2, ``p_BM`` m); ``sources``: the actuators'
    ``SourceBinding`` list (as given to ``MagneticWrench``); ``offset``: time of the first
    sample (s); the period is ``1 / sensors.sample_rate``.
    """

    def __init__(self, sensors: SensorArray, magnets: Sequence[RobotMagnet] = (),
                 sources: Sequence[SourceBinding] = (), *, offset: float = 0.0,
                 name: str = "sensor_array", tracked_magnet: int | None = None):
        super().__init__()
        if not isinstance(sensors, SensorArray):
            raise ValueError(f"sensors must be a magdrake.models.tracking.SensorArray, got {type(sensors).__name__}")
        offset = float(offset)
        if not (np.isfinite(offset) and offset >= 0):
            raise ValueError(f"offset must be finite and >= 0 (s), got {offset}")
        self._sensors = copy.copy(sensors)  # its rng is re-seeded per sample; the caller's is untouched
        self._magnets = list(magnets)
        self._sources = list(sources)
        for k, mag in enumerate(self._magnets):
            if np.asarray(mag.moment_B, float).shape != (3,):
                raise ValueError(f"magnets[{k}].moment_B must have shape (3,)")
        # Stationary sources seen by the stationary sensors: the per-ampere field at the sensors
        # (a current-driven source) or the field itself (a fixed magnet) is constant, computed
        # here once from the fixed geometry instead of at every sample (and without gradients).
        self._fixed = [self._fixed_field(sb, sensors.positions) for sb in self._sources]
        names = [sb.source.name for sb in self._sources]
        if len(set(names)) != len(names):
            raise ValueError(f"sources must have distinct names, got {names}")
        self._name = name
        if tracked_magnet is not None and not 0 <= int(tracked_magnet) < len(self._magnets):
            raise ValueError(f"tracked_magnet must index magnets (0..{len(self._magnets) - 1}), got {tracked_magnet}")
        self._tracked = None if tracked_magnet is None else int(tracked_magnet)
        # The noise seed is a parameter of the Context (a Monte Carlo sets it per run, see
        # set_noise_seed); each sample's generator is seeded by (seed, sample index).
        self._seed_param = self.DeclareAbstractParameter(AbstractValue.Make(int(seed_entropy(sensors.seed))))
        self._offset = offset
        self._period = sensors.dt
        n = sensors.n_sensors
        self._n = n
        self._body_poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self._command_ports = declare_command_ports(self, self._sources)
        init = _Sample(0, np.full(3 * n, np.nan), np.zeros(n), np.zeros(3 * n), np.zeros(3 * n), np.full(6, np.nan))
        self._state = self.DeclareAbstractState(AbstractValue.Make(init))
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._period, offset, self._update)
        deps = {self.all_state_ticket()}
        self.DeclareVectorOutputPort("readings", 3 * n, lambda c, o: o.SetFromVector(self._sample(c).readings),
                                     prerequisites_of_calc=deps)
        self.DeclareVectorOutputPort("valid", n, lambda c, o: o.SetFromVector(self._sample(c).valid),
                                     prerequisites_of_calc=deps)
        self.DeclareVectorOutputPort("actuator_field", 3 * n, lambda c, o: o.SetFromVector(self._sample(c).actuator),
                                     prerequisites_of_calc=deps)
        self.DeclareVectorOutputPort("true_field", 3 * n, lambda c, o: o.SetFromVector(self._sample(c).true_field),
                                     prerequisites_of_calc=deps)
        self.DeclareVectorOutputPort("sampled_pose", 6, lambda c, o: o.SetFromVector(self._sample(c).tracked),
                                     prerequisites_of_calc=deps)

    # ------------------------------------------------------------------ accessors
    @property
    def sensors(self) -> SensorArray:
        return self._sensors

    @property
    def n_sensors(self) -> int:
        return self._n

    @property
    def period(self) -> float:
        """Sample period (s)."""
        return self._period

    @property
    def offset(self) -> float:
        """Time of the first sample (s)."""
        return self._offset

    def noise_seed(self, context) -> int:
        """The sensor-noise seed of the run in ``context`` (a parameter; default the array's seed)."""
        return int(context.get_abstract_parameter(self._seed_param).get_value())

    def set_noise_seed(self, context, seed: int) -> None:
        """Set the sensor-noise seed of the run in ``context`` (this system's mutable context)."""
        seed = int(seed)
        if seed < 0:
            raise ValueError(f"seed must be a non-negative int, got {seed}")
        context.get_mutable_abstract_parameter(self._seed_param).set_value(seed)

    def get_command_input_port(self, source_name: str):
        """The ``<source>_command`` input port of a current-driven source."""
        if source_name not in self._command_ports:
            raise ValueError(f"source_name must be one of {sorted(self._command_ports)}, got {source_name!r}")
        return self._command_ports[source_name]

    def _sample(self, context) -> _Sample:
        return context.get_abstract_state(self._state).get_value()

    # ------------------------------------------------------------------ physics
    @staticmethod
    def _fixed_field(sb: SourceBinding, S: np.ndarray):
        """For a stationary source: a function ``u -> B (n, 3)`` at the sensors, built once; None
        for a body-carried source, or when a sensor sits at a source point (the per-sample
        path then reads NaN at that sensor)."""
        if sb.body_index is not None or getattr(sb.source, "moving", False):
            return None
        try:
            if isinstance(sb.source, LinearCurrentSource):
                return sb.source.fixed_point_field(S)
            if isinstance(sb.source, DipoleSource):
                b = np.array(sb.source.evaluate(S)[0], float)
                b.setflags(write=False)
                return lambda u, b=b: b
        except ValueError:
            return None
        return None

    def fields(self, poses, commands) -> tuple[np.ndarray, np.ndarray]:
        """World-frame ``(magnet field, actuator field)`` (n, 3) T at the sensors for body poses
        (list of RigidTransform) and source commands ``{name: u}``."""
        S = self._sensors.positions
        b_mag = np.zeros_like(S)
        for mag in self._magnets:
            X = poses[int(mag.body_index)]
            R = X.rotation().matrix()
            p = X.translation() + R @ np.asarray(mag.p_BM, float)
            b_mag += _dipole_field_safe(R @ np.asarray(mag.moment_B, float), p, S)
        b_act = np.zeros_like(S)
        for sb, fixed in zip(self._sources, self._fixed):
            u = commands.get(sb.source.name)
            if fixed is not None:
                b_act += fixed(u)
                continue
            R_WS, p_WS = sb.world_pose(poses)
            try:
                b, _ = sb.source.evaluate(S, u, R_WS, p_WS)
            except ValueError:  # a sensor at a point source: that sensor reads NaN
                b = np.full_like(S, np.nan)
                for i in range(S.shape[0]):
                    try:
                        b[i] = sb.source.evaluate(S[i:i + 1], u, R_WS, p_WS)[0][0]
                    except ValueError:
                        pass
            b_act += b
        return b_mag, b_act

    def _update(self, context, state):
        prev = self._sample(context)
        poses = self._body_poses.Eval(context)
        commands = {name: np.asarray(port.Eval(context), float) for name, port in self._command_ports.items()}
        b_mag, b_act = self.fields(poses, commands)
        arr = copy.copy(self._sensors)  # a per-sample generator on a shallow copy: the system is not changed
        arr.rng = np.random.default_rng([self.noise_seed(context), prev.k])
        z, valid = arr.read(b_mag + b_act)
        act_s = arr.to_sensor_frame(b_act)
        true_s = arr.to_sensor_frame(b_mag + b_act)
        tracked = np.full(6, np.nan)
        if self._tracked is not None:
            mag = self._magnets[self._tracked]
            X = poses[int(mag.body_index)]
            R = X.rotation().matrix()
            m_W = R @ np.asarray(mag.moment_B, float)
            tracked = np.concatenate([X.translation() + R @ np.asarray(mag.p_BM, float), m_W / np.linalg.norm(m_W)])
        state.get_mutable_abstract_state(self._state).set_value(_Sample(
            prev.k + 1, z.reshape(-1), valid.astype(float), act_s.reshape(-1), true_s.reshape(-1), tracked))

"""Stationary tri-axis magnetic sensor arrays (the "sensor" side of eqs. 35-36 and 51-52).

A :class:`SensorArray` turns the true world-frame field at its sensors into readings in the
sensor frames, with the paper's additive white Gaussian noise (eq. 51-52: per-sensor, per-axis
standard deviation), an optional constant bias, per-axis saturation and dead sensors, and a
validity mask that the estimators use to drop rows.

    z_i = clip(R_i b_w,i + bias_i + u_i, -b_sat, b_sat),  u_i ~ N(0, diag(sigma_i^2))  (eq. 51)

``R_i`` is the world -> sensor rotation (see :mod:`magdrake.models.tracking.measurement`).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional, Sequence, Union

import numpy as np

from .measurement import as_points, as_rotations, per_sensor_array

__all__ = ["SensorArray", "grid_positions", "ring_positions", "ring_orientations"]


def grid_positions(nx, ny, spacing, height=0.0, center=(0.0, 0.0)):
    """Planar ``nx`` x ``ny`` grid of sensor positions (nx*ny, 3) in m on the plane z = ``height``.

    Centred at ``center`` (x, y); ``spacing`` is a scalar or (dx, dy).  Row-major in x then y.
    """
    nx, ny = int(nx), int(ny)
    if nx < 1 or ny < 1:
        raise ValueError(f"nx and ny must be >= 1, got {nx}, {ny}")
    sp = np.broadcast_to(np.asarray(spacing, dtype=float), (2,))
    if np.any(~(sp > 0)):
        raise ValueError(f"spacing must be > 0 (m), got {spacing}")
    cx, cy = np.asarray(center, dtype=float).reshape(2)
    xs = cx + (np.arange(nx) - 0.5 * (nx - 1)) * sp[0]
    ys = cy + (np.arange(ny) - 0.5 * (ny - 1)) * sp[1]
    X, Y = np.meshgrid(xs, ys, indexing="xy")
    return np.column_stack([X.ravel(), Y.ravel(), np.full(X.size, float(height))])


def ring_positions(n, radius, height=0.0, center=(0.0, 0.0), phase=0.0):
    """``n`` sensor positions (n, 3) evenly spaced on a horizontal circle of ``radius`` m.

    Sensor k sits at angle ``phase + 2 pi k / n`` about ``center`` (x, y) at z = ``height``.
    """
    n = int(n)
    if n < 1 or not radius > 0:
        raise ValueError(f"n must be >= 1 and radius > 0 (m), got n={n}, radius={radius}")
    cx, cy = np.asarray(center, dtype=float).reshape(2)
    a = phase + 2.0 * np.pi * np.arange(n) / n
    return np.column_stack([cx + radius * np.cos(a), cy + radius * np.sin(a), np.full(n, float(height))])


def ring_orientations(n, phase=0.0):
    """World -> sensor rotations (n, 3, 3) for a ring whose sensor x axis points radially outward,
    y axis tangentially (counter-clockwise) and z axis up."""
    a = phase + 2.0 * np.pi * np.arange(int(n)) / int(n)
    c, s = np.cos(a), np.sin(a)
    R = np.zeros((len(a), 3, 3))
    # rows are the sensor axes in world coordinates
    R[:, 0, 0], R[:, 0, 1] = c, s
    R[:, 1, 0], R[:, 1, 1] = -s, c
    R[:, 2, 2] = 1.0
    return R


@dataclass
class SensorArray:
    """Array of ``n`` stationary tri-axis magnetometers.

    Fields (SI): ``positions`` (n, 3) m; ``orientations`` (n, 3, 3) world -> sensor rotations
    (default identity); ``noise_std`` T, scalar, (n,) or (n, 3) per axis; ``bias`` T in the sensor
    frame, scalar, (n,) or (n, 3) (default 0); ``sample_rate`` Hz; ``saturation`` T per axis
    (None = unlimited); ``dead_sensors`` indices that output NaN; ``seed`` int, None or a
    ``np.random.Generator`` (reproducible noise).
    """

    positions: np.ndarray
    orientations: Optional[np.ndarray] = None
    noise_std: Union[float, np.ndarray] = 0.0
    bias: Union[None, float, np.ndarray] = None
    sample_rate: float = 1000.0
    saturation: Optional[float] = None
    dead_sensors: Sequence[int] = ()
    seed: Union[None, int, np.random.Generator] = None
    rng: np.random.Generator = field(init=False, repr=False)

    def __post_init__(self):
        self.positions = as_points(self.positions, "positions")
        n = self.positions.shape[0]
        if n == 0:
            raise ValueError("positions must contain at least one sensor")
        self.orientations = as_rotations(self.orientations, n, "orientations")
        self.noise_std = per_sensor_array(self.noise_std, n, "noise_std")
        if not np.all(np.isfinite(self.noise_std)) or np.any(self.noise_std < 0):
            raise ValueError("noise_std must be finite and >= 0 (T)")
        self.bias = per_sensor_array(0.0 if self.bias is None else self.bias, n, "bias")
        if not np.all(np.isfinite(self.bias)):
            raise ValueError("bias must be finite (T)")
        if not (np.isfinite(self.sample_rate) and self.sample_rate > 0):
            raise ValueError(f"sample_rate must be finite and > 0 (Hz), got {self.sample_rate}")
        if self.saturation is not None and not self.saturation > 0:
            raise ValueError(f"saturation must be None or > 0 (T), got {self.saturation}")
        dead = np.asarray(list(self.dead_sensors), dtype=int).reshape(-1)
        if np.any((dead < 0) | (dead >= n)):
            raise ValueError(f"dead_sensors must be indices in [0, {n}), got {dead.tolist()}")
        self.dead_sensors = tuple(int(i) for i in dead)
        self.rng = (self.seed if isinstance(self.seed, np.random.Generator)
                    else np.random.default_rng(self.seed))

    # ---------------------------------------------------------------- layout constructors
    @classmethod
    def planar_grid(cls, nx, ny, spacing, height=0.0, center=(0.0, 0.0), **kwargs):
        """Grid array (see :func:`grid_positions`) with identity orientations."""
        return cls(positions=grid_positions(nx, ny, spacing, height, center), **kwargs)

    @classmethod
    def ring(cls, n, radius, height=0.0, center=(0.0, 0.0), radial_axes=False, phase=0.0, **kwargs):
        """Ring array (see :func:`ring_positions`); ``radial_axes`` uses :func:`ring_orientations`."""
        R = ring_orientations(n, phase) if radial_axes else None
        return cls(positions=ring_positions(n, radius, height, center, phase), orientations=R,
                   **kwargs)

    # ---------------------------------------------------------------- properties
    @property
    def n_sensors(self) -> int:
        return self.positions.shape[0]

    @property
    def dt(self) -> float:
        """Sample period 1/sample_rate in s."""
        return 1.0 / self.sample_rate

    @property
    def alive(self) -> np.ndarray:
        """(n,) bool, False for dead sensors."""
        a = np.ones(self.n_sensors, dtype=bool)
        a[list(self.dead_sensors)] = False
        return a

    def measurement_std(self) -> np.ndarray:
        """Per-row noise std (3n,) in T, the square root of the diagonal of U (eq. 52)."""
        return self.noise_std.reshape(-1).copy()

    def to_sensor_frame(self, field_world):
        """Rotate a world-frame field (n, 3) into the sensor frames: ``R_i b_w,i``."""
        b = np.asarray(field_world, dtype=float)
        if b.shape != (self.n_sensors, 3):
            raise ValueError(f"field_world must have shape ({self.n_sensors}, 3), got {b.shape}")
        return np.einsum("nij,nj->ni", self.orientations, b)

    # ---------------------------------------------------------------- sampling
    def read(self, true_field_world):
        """Simulated readings of the true world-frame field (n, 3) T.

        Returns ``(readings (n, 3) T in the sensor frames, valid (n,) bool)``.  Noise is drawn
        from ``self.rng`` (eq. 51).  A sensor is invalid when dead (its reading is NaN), when its
        input field is not finite (reading NaN) or when any axis saturates (|z| > saturation:
        that axis is clipped to +/- saturation and the sensor flagged).
        """
        z = self.to_sensor_frame(true_field_world)
        z = z + self.bias + self.noise_std * self.rng.standard_normal(z.shape)
        valid = np.all(np.isfinite(z), axis=1)
        if self.saturation is not None:
            with np.errstate(invalid="ignore"):
                sat = np.any(np.abs(z) > self.saturation, axis=1)
                z = np.where(np.isfinite(z), np.clip(z, -self.saturation, self.saturation), z)
            valid &= ~sat
        if self.dead_sensors:
            z[list(self.dead_sensors)] = np.nan
            valid[list(self.dead_sensors)] = False
        return z, valid

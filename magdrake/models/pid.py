"""Vector PID controller and unit-vector orientation error (paper eqs. 26 and 31).

Position loop (eq. 26):     f* = kp e_p + kd de_p/dt + ki int e_p dt,   e_p = p* - p.
Orientation loop (eq. 31):  tau* = kp e_m + kd de_m/dt + ki int e_m dt,
                            |e_m| = angle(m, m*),  e_m / |e_m| = unit(m x m*).

:class:`PID` adds what a sampled implementation needs: a first-order low-pass on the derivative
(time constant ``derivative_tau``; backward Euler: d_k = d_{k-1} + dt/(tau + dt) (raw_k - d_{k-1})),
the option to differentiate the measurement instead of the error (no derivative kick on setpoint
steps), integral anti-windup by clamping and by conditional integration (the integral is frozen
while the output is saturated and integrating would push it further into saturation), and an
output norm clamp.
"""
from __future__ import annotations

from typing import Optional

import numpy as np

__all__ = ["PID", "orientation_error"]


def _gain(value, dim, name):
    g = np.asarray(value, dtype=float)
    if g.ndim == 0:
        g = np.full(dim, float(g))
    if g.shape != (dim,):
        raise ValueError(f"{name} must be a scalar or have shape ({dim},), got {g.shape}")
    if not np.all(np.isfinite(g)):
        raise ValueError(f"{name} must be finite, got {g.tolist()}")
    return g


class PID:
    """PID on a vector error e (dim,) with per-axis or scalar gains.

    Parameters
    ----------
    kp, ki, kd : scalars or (dim,) arrays.
    dim : vector length (inferred from array gains if omitted; default 3).
    derivative_tau : time constant of the first-order derivative filter, s (0 = unfiltered).
    derivative_on : "error" (finite difference of e) or "measurement" (-(y_k - y_{k-1})/dt; pass
        ``measurement=`` to :meth:`update`).
    integral_limit : None, a scalar (clamp on the Euclidean norm of the integral state int e dt,
        direction preserved) or a (dim,) array (per-axis clamp |int e_i dt| <= limit_i).
    output_limit : None or a scalar bound on the Euclidean norm of the output (direction preserved).
    conditional_integration : freeze the integral while |u| > output_limit and u . (ki * e) > 0.

    The first update after construction or :meth:`reset` has no previous sample, so its
    finite-difference derivative is zero (no kick).
    """

    def __init__(self, kp, ki=0.0, kd=0.0, dim: Optional[int] = None, derivative_tau: float = 0.0,
                 derivative_on: str = "error", integral_limit=None, output_limit: Optional[float] = None,
                 conditional_integration: bool = True):
        if dim is None:
            sizes = {np.size(g) for g in (kp, ki, kd) if np.ndim(g) > 0}
            if len(sizes) > 1:
                raise ValueError(f"kp, ki, kd have inconsistent lengths {sorted(sizes)}")
            dim = sizes.pop() if sizes else 3
        self.dim = int(dim)
        self.kp = _gain(kp, self.dim, "kp")
        self.ki = _gain(ki, self.dim, "ki")
        self.kd = _gain(kd, self.dim, "kd")
        if not (np.isfinite(derivative_tau) and derivative_tau >= 0):
            raise ValueError(f"derivative_tau must be >= 0 (s), got {derivative_tau}")
        self.derivative_tau = float(derivative_tau)
        if derivative_on not in ("error", "measurement"):
            raise ValueError(f"derivative_on must be 'error' or 'measurement', got {derivative_on!r}")
        self.derivative_on = derivative_on
        if integral_limit is not None:
            lim = np.asarray(integral_limit, dtype=float)
            if lim.ndim == 0:
                lim = float(lim)
                if not lim >= 0:
                    raise ValueError(f"integral_limit must be >= 0, got {integral_limit}")
            else:
                lim = _gain(lim, self.dim, "integral_limit")
                if np.any(lim < 0):
                    raise ValueError(f"integral_limit must be >= 0, got {lim.tolist()}")
            integral_limit = lim
        self.integral_limit = integral_limit
        if output_limit is not None and not (np.isfinite(output_limit) and output_limit > 0):
            raise ValueError(f"output_limit must be > 0 or None, got {output_limit}")
        self.output_limit = None if output_limit is None else float(output_limit)
        self.conditional_integration = bool(conditional_integration)
        self.reset()

    def reset(self):
        """Zero the integral and derivative states and forget the previous sample."""
        self.integral = np.zeros(self.dim)
        self._prev = None
        self._d_filtered = np.zeros(self.dim)
        self.saturated = False
        self.integrating = True
        self.terms = (np.zeros(self.dim), np.zeros(self.dim), np.zeros(self.dim))
        self.output = np.zeros(self.dim)

    @property
    def state_size(self) -> int:
        """Length of :meth:`get_state`: integral (dim), previous sample (dim), has-previous flag
        (1), filtered derivative (dim)."""
        return 3 * self.dim + 1

    def get_state(self) -> np.ndarray:
        """The state that future updates depend on, as one vector (:attr:`state_size`): a copy,
        e.g. for a discrete state vector of a Drake system."""
        prev = np.zeros(self.dim) if self._prev is None else self._prev
        return np.concatenate([self.integral, prev, [0.0 if self._prev is None else 1.0], self._d_filtered])

    def set_state(self, x) -> None:
        """Restore the state from a :meth:`get_state` vector (the last step's diagnostics --
        ``terms``, ``output``, ``saturated`` -- are not part of it)."""
        x = np.asarray(x, dtype=float)
        n = self.dim
        if x.shape != (self.state_size,):
            raise ValueError(f"state must have shape ({self.state_size},), got {x.shape}")
        self.integral = x[:n].copy()
        self._prev = x[n:2 * n].copy() if x[2 * n] != 0.0 else None
        self._d_filtered = x[2 * n + 1:].copy()

    def _vec(self, x, name):
        v = np.asarray(x, dtype=float)
        if v.shape != (self.dim,):
            raise ValueError(f"{name} must have shape ({self.dim},), got {v.shape}")
        if not np.all(np.isfinite(v)):
            raise ValueError(f"{name} must be finite, got {v.tolist()}")
        return v

    def _clamp_integral(self, I):
        lim = self.integral_limit
        if lim is None:
            return I
        if isinstance(lim, float):
            n = np.linalg.norm(I)
            return I * (lim / n) if n > lim else I
        return np.clip(I, -lim, lim)

    def update(self, error, dt: float, error_rate=None, measurement=None):
        """Advance one sample of length dt > 0 and return the output u (dim,).

        u = kp e + ki I + kd d, with I = int e dt (backward rectangle: I_k = I_{k-1} + e_k dt) and
        d = error_rate if given (used unfiltered), else the filtered finite difference of e (or of
        -measurement). The P, I, D terms are kept in ``self.terms``; ``self.saturated`` and
        ``self.integrating`` describe the last step.
        """
        e = self._vec(error, "error")
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be > 0 (s), got {dt}")
        # derivative
        if error_rate is not None:
            d = self._vec(error_rate, "error_rate")
            if self.derivative_on == "measurement" and measurement is not None:
                self._prev = self._vec(measurement, "measurement")
            elif self.derivative_on == "error":
                self._prev = e
        else:
            if self.derivative_on == "measurement":
                if measurement is None:
                    raise ValueError("measurement is required when derivative_on='measurement' and no error_rate is given")
                y = self._vec(measurement, "measurement")
                raw = np.zeros(self.dim) if self._prev is None else -(y - self._prev) / dt
                self._prev = y
            else:
                raw = np.zeros(self.dim) if self._prev is None else (e - self._prev) / dt
                self._prev = e
            if self.derivative_tau > 0:
                self._d_filtered = self._d_filtered + dt / (self.derivative_tau + dt) * (raw - self._d_filtered)
            else:
                self._d_filtered = raw
            d = self._d_filtered
        P = self.kp * e
        D = self.kd * d
        I_new = self._clamp_integral(self.integral + e * dt)
        u = P + self.ki * I_new + D
        self.integrating = True
        if self.output_limit is not None and np.linalg.norm(u) > self.output_limit:
            if self.conditional_integration and float(u @ (self.ki * e)) > 0.0:
                I_new = self.integral  # freeze: integrating would deepen the saturation
                self.integrating = False
                u = P + self.ki * I_new + D
        self.integral = I_new
        self.terms = (P, self.ki * I_new, D)
        n = np.linalg.norm(u)
        self.saturated = self.output_limit is not None and n > self.output_limit
        if self.saturated:
            u = u * (self.output_limit / n)
        self.output = u
        return u

    __call__ = update


def orientation_error(m, m_des, fallback_axis=None):
    """Rotation vector that turns direction m onto m_des (eq. 31): angle(m, m_des) * unit(m x m_des).

    m, m_des : (3,) or (N, 3), any non-zero length (normalised here). Returns the same shape.
    angle = atan2(|m x m*|, m . m*) (accurate at 0 and 180 deg). Near 0 the vector tends to
    m x m* (angle/sin -> 1). When m and m_des are antiparallel the axis is undefined: the
    component of ``fallback_axis`` perpendicular to m is used if given (e.g. the previous error
    axis), otherwise the perpendicular to m closest to the coordinate axis least aligned with m.
    """
    a = np.asarray(m, dtype=float)
    b = np.asarray(m_des, dtype=float)
    single = a.ndim == 1
    a2, b2 = np.atleast_2d(a), np.atleast_2d(b)
    if a2.shape[-1] != 3 or b2.shape[-1] != 3 or a2.ndim != 2 or b2.ndim != 2:
        raise ValueError(f"m and m_des must have shape (3,) or (N, 3), got {a.shape} and {b.shape}")
    a2, b2 = np.broadcast_arrays(a2, b2)
    na = np.linalg.norm(a2, axis=1)
    nb = np.linalg.norm(b2, axis=1)
    if np.any(~np.isfinite(na)) or np.any(na == 0):
        raise ValueError("m must be finite and non-zero")
    if np.any(~np.isfinite(nb)) or np.any(nb == 0):
        raise ValueError("m_des must be finite and non-zero")
    u = a2 / na[:, None]
    v = b2 / nb[:, None]
    c = np.einsum("ij,ij->i", u, v)
    x = np.cross(u, v)
    s = np.linalg.norm(x, axis=1)
    ang = np.arctan2(s, c)
    # remove the rounding error along m (matters near 180 deg, where |m x m*| is tiny)
    x = x - np.einsum("ij,ij->i", x, u)[:, None] * u
    nx = np.linalg.norm(x, axis=1)
    x = x * np.divide(s, nx, out=np.zeros_like(s), where=nx > 0)[:, None]
    out = np.empty_like(u)
    ok = s > 1e-12
    out[ok] = (ang[ok] / s[ok])[:, None] * x[ok]
    small = (~ok) & (c > 0)
    out[small] = x[small]  # angle/sin(angle) = 1 + O(angle^2)
    anti = (~ok) & (c <= 0)
    if np.any(anti):
        ua = u[anti]
        if fallback_axis is not None:
            fa = np.broadcast_to(np.asarray(fallback_axis, dtype=float), u.shape)[anti]
            ax = fa - np.einsum("ij,ij->i", fa, ua)[:, None] * ua
        else:
            ax = np.zeros_like(ua)
        weak = np.linalg.norm(ax, axis=1) < 1e-9
        if np.any(weak):
            e = np.eye(3)[np.argmin(np.abs(ua[weak]), axis=1)]
            ax[weak] = e - np.einsum("ij,ij->i", e, ua[weak])[:, None] * ua[weak]
        ax /= np.linalg.norm(ax, axis=1, keepdims=True)
        out[anti] = ang[anti][:, None] * ax
    return out[0] if single and np.ndim(m_des) == 1 else out

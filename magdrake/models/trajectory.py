"""Desired-pose generators: constant-speed paths through waypoints (paper section II.B.1).

:class:`PathTrajectory` interpolates the waypoints with a B-spline over the chord-length parameter
(``scipy.interpolate.make_interp_spline``; degree 1 is the polyline and keeps corners exact) and
re-parameterises the curve by arc length, so that the desired point moves at the constant speed
``v``:  ``s(t) = v (t - t0)`` clamped to ``[0, L]``, ``p*(t) = c(u(s(t)))``,
``v*(t) = v c'(u) / |c'(u)|``.  Before ``start_time`` the first point is held and after the end the
last point is held, both with zero velocity (the reference player failed past the end).

Arc length of a spline of degree > 1 is computed as ``s(u) = int_0^u |c'(w)| dw`` with 3-point
Gauss-Legendre quadrature on a dense grid, and inverted with a cubic Hermite interpolant that uses
the exact slope ``du/ds = 1 / |c'(u)|`` (error O(h^4)). For degree 1 the chord-length parameter is
already proportional to arc length, so the map is exact.

Presets (:func:`square`, :func:`raster`, :func:`square_wave`) return a :class:`PathSpec` (waypoints,
headings, heading mode and degree 1) with a :meth:`PathSpec.trajectory` shortcut.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Union

import numpy as np

__all__ = ["PathTrajectory", "PathSpec", "square", "raster", "square_wave", "HEADING_MODES"]

HEADING_MODES = ("interpolate", "segment", "path_tangent")

# Gauss-Legendre nodes/weights on [0, 1] (3 points, exact for polynomials of degree 5).
_GL_X = 0.5 + 0.5 * np.array([-np.sqrt(0.6), 0.0, np.sqrt(0.6)])
_GL_W = 0.5 * np.array([5.0, 8.0, 5.0]) / 9.0


def _unit_rows(v, name):
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    if np.any(~np.isfinite(n)) or np.any(n <= 1e-300):
        bad = np.flatnonzero(~(np.isfinite(n[..., 0]) & (n[..., 0] > 1e-300)))
        raise ValueError(f"{name} must be finite non-zero vectors; rows {bad[:5].tolist()} are not")
    return v / n


def _slerp(a, b, w, fallback_axis=None):
    """Spherical interpolation between unit rows a and b (N, 3) with weights w (N,) in [0, 1].

    Antipodal pairs rotate about ``fallback_axis`` (N, 3) (projected perpendicular to ``a``) or
    about an arbitrary perpendicular axis.
    """
    c = np.clip(np.einsum("ij,ij->i", a, b), -1.0, 1.0)
    omega = np.arccos(c)
    s = np.sin(omega)
    out = np.empty_like(a)
    regular = s > 1e-9
    if np.any(regular):
        o, sr, wr = omega[regular], s[regular], w[regular]
        out[regular] = (np.sin((1 - wr) * o) / sr)[:, None] * a[regular] + (np.sin(wr * o) / sr)[:, None] * b[regular]
    same = (~regular) & (c > 0)
    out[same] = a[same]
    opposite = (~regular) & (c <= 0)
    if np.any(opposite):
        ao = a[opposite]
        if fallback_axis is not None:
            ax = fallback_axis[opposite]
        else:
            ax = np.zeros_like(ao)
        ax = ax - np.einsum("ij,ij->i", ax, ao)[:, None] * ao
        weak = np.linalg.norm(ax, axis=1) < 1e-9
        if np.any(weak):
            e = np.eye(3)[np.argmin(np.abs(ao[weak]), axis=1)]
            ax[weak] = e - np.einsum("ij,ij->i", e, ao[weak])[:, None] * ao[weak]
        ax /= np.linalg.norm(ax, axis=1, keepdims=True)
        ang = w[opposite] * np.pi
        out[opposite] = np.cos(ang)[:, None] * ao + np.sin(ang)[:, None] * ax
    return out


class PathTrajectory:
    """Constant-speed desired pose along a B-spline through waypoints.

    Parameters
    ----------
    waypoints : (K, 3) array, K >= 2, m. Consecutive duplicates are rejected.
    headings : None, (3,) or (K, 3). None -> heading follows the path tangent; (3,) -> constant
        heading; (K, 3) -> one heading per waypoint (normalised), used per ``heading_mode``.
    speed : path speed v > 0, m/s.
    start_time : time t0 at which the motion starts, s.
    degree : B-spline degree (1 = polyline with exact corners; reduced to K-1 if K <= degree).
    heading_mode : "interpolate" (slerp between waypoint headings, by arc length), "segment"
        (heading k held on segment k, i.e. between waypoints k and k+1; ``headings[K-1]`` is held
        after the end), or "path_tangent" (unit tangent of the path; ``headings`` must be None).
        Default: "path_tangent" if headings is None, else "interpolate".
    samples_per_segment : quadrature grid density for the arc-length table (degree > 1).
    """

    def __init__(self, waypoints, headings=None, speed=None, start_time: float = 0.0, degree: int = 3,
                 heading_mode: Optional[str] = None, samples_per_segment: int = 64):
        P = np.asarray(waypoints, dtype=float)
        if P.ndim != 2 or P.shape[1] != 3 or P.shape[0] < 2:
            raise ValueError(f"waypoints must have shape (K, 3) with K >= 2, got {P.shape}")
        if not np.all(np.isfinite(P)):
            raise ValueError("waypoints must be finite")
        if speed is None or not np.isfinite(speed) or float(speed) <= 0.0:
            raise ValueError(f"speed must be a positive finite number (m/s), got {speed}")
        if not np.isfinite(start_time):
            raise ValueError(f"start_time must be finite, got {start_time}")
        if int(degree) != degree or degree < 1:
            raise ValueError(f"degree must be an integer >= 1, got {degree}")
        chords = np.linalg.norm(np.diff(P, axis=0), axis=1)
        scale = max(float(np.max(np.abs(P))), 1e-300)
        dup = np.flatnonzero(chords <= 1e-12 * scale)
        if dup.size:
            raise ValueError(f"waypoints must not repeat consecutively: rows {dup.tolist()} equal their successors")
        K = P.shape[0]
        self.speed = float(speed)
        self.start_time = float(start_time)
        self.degree = int(min(degree, K - 1))
        self.waypoints = P
        # chord-length parameter u in [0, 1]
        u = np.concatenate([[0.0], np.cumsum(chords)])
        u /= u[-1]
        self._u_knots = u
        from scipy.interpolate import make_interp_spline  # here: importing it costs 0.4-0.8 s of start-up

        self._spline = make_interp_spline(u, P, k=self.degree)
        self._dspline = self._spline.derivative()
        self._build_arclength(samples_per_segment)

        # headings
        if heading_mode is None:
            heading_mode = "path_tangent" if headings is None else "interpolate"
        if heading_mode not in HEADING_MODES:
            raise ValueError(f"heading_mode must be one of {HEADING_MODES}, got {heading_mode!r}")
        self.heading_mode = heading_mode
        self._constant_heading = None
        self._headings = None
        if heading_mode == "path_tangent":
            if headings is not None:
                raise ValueError("headings must be None when heading_mode is 'path_tangent'")
        else:
            if headings is None:
                raise ValueError(f"headings are required for heading_mode {heading_mode!r}")
            H = np.asarray(headings, dtype=float)
            if H.shape == (3,):
                self._constant_heading = _unit_rows(H[None, :], "headings")[0]
            elif H.shape == (K, 3):
                self._headings = _unit_rows(H, "headings")
            else:
                raise ValueError(f"headings must have shape (3,) or ({K}, 3), got {H.shape}")

    # ------------------------------------------------------------------------------------------
    def _build_arclength(self, n):
        u = self._u_knots
        if self.degree == 1:
            self._s_knots = u * self._polyline_length()
            self.total_length = float(self._s_knots[-1])
            self._s_to_u = None
            return
        n = max(int(n), 4)
        grid = np.concatenate([np.linspace(u[i], u[i + 1], n + 1)[:-1] for i in range(len(u) - 1)] + [[1.0]])
        a, b = grid[:-1], grid[1:]
        nodes = a[:, None] + (b - a)[:, None] * _GL_X[None, :]
        speed = np.linalg.norm(self._dspline(nodes.ravel()), axis=1).reshape(nodes.shape)
        ds = (b - a) * (speed @ _GL_W)
        s = np.concatenate([[0.0], np.cumsum(ds)])
        self.total_length = float(s[-1])
        dsdu = np.linalg.norm(self._dspline(grid), axis=1)
        if np.min(dsdu) > 1e-9 * self.total_length:
            from scipy.interpolate import CubicHermiteSpline

            self._s_to_u = CubicHermiteSpline(s, grid, 1.0 / dsdu)
        else:  # a cusp (zero parametric speed) on the grid: fall back to linear inversion
            self._s_to_u = lambda x: np.interp(x, s, grid)
        self._s_knots = np.interp(u, grid, s)

    def _polyline_length(self):
        return float(np.sum(np.linalg.norm(np.diff(self.waypoints, axis=0), axis=1)))

    @property
    def duration(self) -> float:
        """Time to traverse the path, L / v, s."""
        return self.total_length / self.speed

    @property
    def end_time(self) -> float:
        """start_time + duration, s."""
        return self.start_time + self.duration

    @property
    def waypoint_arclengths(self):
        """Arc length s_k at each waypoint (K,), m."""
        return self._s_knots.copy()

    def _u_of_s(self, s):
        if self._s_to_u is None:
            return s / self.total_length
        return np.clip(self._s_to_u(s), 0.0, 1.0)

    def position_at_arclength(self, s):
        """Path point c(u(s)) for arc lengths s (N,) clamped to [0, L] -> (N, 3)."""
        s = np.clip(np.atleast_1d(np.asarray(s, dtype=float)), 0.0, self.total_length)
        return self._spline(self._u_of_s(s))

    def tangent_at_arclength(self, s):
        """Unit tangent at arc lengths s (N,) -> (N, 3) (right-sided at polyline corners)."""
        s = np.clip(np.atleast_1d(np.asarray(s, dtype=float)), 0.0, self.total_length)
        d = self._dspline(self._u_of_s(s))
        n = np.linalg.norm(d, axis=1, keepdims=True)
        return d / np.where(n > 0, n, 1.0)

    def _headings_at(self, s, tangent):
        N = s.shape[0]
        if self.heading_mode == "path_tangent":
            return tangent
        if self._constant_heading is not None:
            return np.broadcast_to(self._constant_heading, (N, 3)).copy()
        H, sk = self._headings, self._s_knots
        K = H.shape[0]
        if self.heading_mode == "segment":
            idx = np.searchsorted(sk, s, side="right") - 1
            idx = np.clip(idx, 0, K - 1)
            idx[s >= self.total_length] = K - 1
            return H[idx].copy()
        idx = np.clip(np.searchsorted(sk, s, side="right") - 1, 0, K - 2)
        w = np.clip((s - sk[idx]) / (sk[idx + 1] - sk[idx]), 0.0, 1.0)
        return _slerp(H[idx], H[idx + 1], w, fallback_axis=tangent)

    def evaluate(self, t):
        """Desired (position, velocity, heading) at time(s) t.

        Scalar t -> three (3,) arrays; array t of shape (N,) -> three (N, 3) arrays.
        p*(t) = c(u(s)), s = clip(v (t - t0), 0, L); v*(t) = v * unit tangent for t0 <= t < t0 + L/v,
        zero otherwise (hold at the first / last point).
        """
        t_arr = np.asarray(t, dtype=float)
        scalar = t_arr.ndim == 0
        tt = np.atleast_1d(t_arr).ravel()
        if not np.all(np.isfinite(tt)):
            raise ValueError("t must be finite")
        tau = tt - self.start_time
        s = np.clip(self.speed * tau, 0.0, self.total_length)
        moving = (tau >= 0.0) & (tau < self.duration)
        p = self.position_at_arclength(s)
        tangent = self.tangent_at_arclength(s)
        v = np.where(moving[:, None], self.speed * tangent, 0.0)
        h = self._headings_at(s, tangent)
        if scalar:
            return p[0], v[0], h[0]
        return p, v, h

    __call__ = evaluate


# ----------------------------------------------------------------------------------------------
# presets


@dataclass(frozen=True)
class PathSpec:
    """Waypoints with headings and interpolation settings, ready for :class:`PathTrajectory`."""

    waypoints: np.ndarray
    headings: Optional[np.ndarray]
    heading_mode: str
    degree: int = 1

    def trajectory(self, speed: float, start_time: float = 0.0, degree: Optional[int] = None) -> PathTrajectory:
        """PathTrajectory(waypoints, headings, speed, start_time, degree, heading_mode)."""
        return PathTrajectory(self.waypoints, self.headings, speed, start_time,
                              self.degree if degree is None else degree, self.heading_mode)


_PLANES = {"xy": (0, 1, 2), "yz": (1, 2, 0), "zx": (2, 0, 1), "xz": (0, 2, 1), "yx": (1, 0, 2), "zy": (2, 1, 0)}
_AXES = {"x": 0, "y": 1, "z": 2}


def _plane_basis(plane):
    """Orthonormal (e1, e2, n) with e1 x e2 = n for a plane name or a normal vector."""
    if isinstance(plane, str):
        key = plane.lower()
        if key not in _PLANES:
            raise ValueError(f"plane must be one of {sorted(_PLANES)} or a normal vector, got {plane!r}")
        i, j, _ = _PLANES[key]
        e1, e2 = np.eye(3)[i], np.eye(3)[j]
        return e1, e2, np.cross(e1, e2)
    n = np.asarray(plane, dtype=float)
    if n.shape != (3,) or not np.all(np.isfinite(n)) or np.linalg.norm(n) < 1e-12:
        raise ValueError(f"plane normal must be a finite non-zero (3,) vector, got {plane!r}")
    n = n / np.linalg.norm(n)
    ref = np.eye(3)[0] if abs(n[0]) < 0.9 else np.eye(3)[1]
    e1 = ref - (ref @ n) * n
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(n, e1), n


def _axis(a, name):
    if isinstance(a, str):
        if a.lower() not in _AXES:
            raise ValueError(f"{name} must be 'x', 'y', 'z' or a (3,) vector, got {a!r}")
        return np.eye(3)[_AXES[a.lower()]]
    v = np.asarray(a, dtype=float)
    if v.shape != (3,) or not np.all(np.isfinite(v)) or np.linalg.norm(v) < 1e-12:
        raise ValueError(f"{name} must be a finite non-zero (3,) vector, got {a!r}")
    return v / np.linalg.norm(v)


def _segment_headings(W):
    d = np.diff(W, axis=0)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return np.vstack([d, d[-1:]])  # hold the last segment's direction after the end


def _finish(W, heading_mode, heading):
    W = np.asarray(W, dtype=float)
    if heading is not None:
        h = _axis(heading, "heading")
        return PathSpec(W, h, "interpolate", 1)
    if heading_mode == "segment":
        return PathSpec(W, _segment_headings(W), "segment", 1)
    if heading_mode == "path_tangent":
        return PathSpec(W, None, "path_tangent", 1)
    raise ValueError(f"heading_mode must be 'segment' or 'path_tangent' (or give heading=), got {heading_mode!r}")


def square(center, side: float, plane: Union[str, np.ndarray] = "xy", start_corner: int = 0,
           clockwise: bool = False, heading_mode: str = "segment", heading=None) -> PathSpec:
    """Closed square loop of side ``side`` centred at ``center`` in ``plane``.

    Corners in counter-clockwise order about the plane normal n (e1 x e2 = n):
    0 = c + a(-e1 - e2), 1 = c + a(e1 - e2), 2 = c + a(e1 + e2), 3 = c + a(-e1 + e2), a = side/2.
    The loop starts at ``start_corner``, runs counter-clockwise (or clockwise) and returns to the
    start: 5 waypoints. heading_mode "segment": heading = direction of travel of each side (a 90 deg
    turn at each corner); "path_tangent"; or a fixed ``heading`` (3,).
    """
    c = np.asarray(center, dtype=float)
    if c.shape != (3,):
        raise ValueError(f"center must have shape (3,), got {c.shape}")
    if not side > 0:
        raise ValueError(f"side must be > 0, got {side}")
    if start_corner not in (0, 1, 2, 3):
        raise ValueError(f"start_corner must be 0, 1, 2 or 3, got {start_corner!r}")
    e1, e2, _ = _plane_basis(plane)
    a = 0.5 * side
    corners = [c + a * (-e1 - e2), c + a * (e1 - e2), c + a * (e1 + e2), c + a * (-e1 + e2)]
    step = -1 if clockwise else 1
    order = [(start_corner + step * k) % 4 for k in range(5)]
    return _finish([corners[k] for k in order], heading_mode, heading)


def raster(center, width: float, height: float, n_lines: int, plane: Union[str, np.ndarray] = "xy",
           heading_mode: str = "segment", heading=None) -> PathSpec:
    """Boustrophedon raster: ``n_lines`` lines of length ``width`` along e1, spread over ``height``
    along e2, joined alternately at the ends. Starts at c - width/2 e1 - height/2 e2.
    """
    c = np.asarray(center, dtype=float)
    if c.shape != (3,):
        raise ValueError(f"center must have shape (3,), got {c.shape}")
    if not (width > 0 and height > 0):
        raise ValueError(f"width and height must be > 0, got {width}, {height}")
    if int(n_lines) != n_lines or n_lines < 2:
        raise ValueError(f"n_lines must be an integer >= 2, got {n_lines}")
    e1, e2, _ = _plane_basis(plane)
    W = []
    for i in range(int(n_lines)):
        y = -0.5 * height + height * i / (n_lines - 1)
        xs = (-0.5 * width, 0.5 * width) if i % 2 == 0 else (0.5 * width, -0.5 * width)
        W += [c + xs[0] * e1 + y * e2, c + xs[1] * e1 + y * e2]
    return _finish(W, heading_mode, heading)


def square_wave(start, segment_length: float, n_periods: int, axis="x", lateral="y",
                amplitude: Optional[float] = None, heading_mode: str = "segment", heading=None) -> PathSpec:
    """Square wave advancing along ``axis``: each period goes +amplitude along ``lateral``,
    +segment_length along ``axis``, -amplitude along ``lateral``, +segment_length along ``axis``
    (four sides, a 90 deg turn at every vertex). amplitude defaults to segment_length.
    ``lateral`` is made perpendicular to ``axis``.
    """
    p = np.asarray(start, dtype=float)
    if p.shape != (3,):
        raise ValueError(f"start must have shape (3,), got {p.shape}")
    if not segment_length > 0:
        raise ValueError(f"segment_length must be > 0, got {segment_length}")
    if int(n_periods) != n_periods or n_periods < 1:
        raise ValueError(f"n_periods must be an integer >= 1, got {n_periods}")
    A = float(segment_length if amplitude is None else amplitude)
    if not A > 0:
        raise ValueError(f"amplitude must be > 0, got {amplitude}")
    ex = _axis(axis, "axis")
    ey = _axis(lateral, "lateral")
    ey = ey - (ey @ ex) * ex
    if np.linalg.norm(ey) < 1e-9:
        raise ValueError("lateral must not be parallel to axis")
    ey /= np.linalg.norm(ey)
    W = [p]
    for _ in range(int(n_periods)):
        for d in (A * ey, segment_length * ex, -A * ey, segment_length * ex):
            W.append(W[-1] + d)
    return _finish(W, heading_mode, heading)

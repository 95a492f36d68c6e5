"""Cramer-Rao lower bounds for magnetic pose tracking (design studies for section IV layouts).

For the Gaussian measurement model ``z = h(theta) + u``, ``u ~ N(0, U)`` (eqs. 51-52), the
Fisher information of the tangent pose parameters ``theta`` is (Kay, "Fundamentals of
Statistical Signal Processing: Estimation Theory", 1993, eq. 3.31)::

    F(theta) = J^T U^-1 J,   J = dh/dtheta,

and any unbiased estimator satisfies ``Cov(theta_hat) >= F^-1``.  Reported bounds:

* position RMS ``sqrt(trace([F^-1]_pp))`` in m (lower bound on sqrt(E|p_hat - p|^2));
* orientation RMS ``sqrt(trace([F^-1]_oo))`` converted to degrees, with the 2-parameter
  tangent of the unit moment direction (5-DoF, magnet on robot: the angle between the true and
  estimated axes) or the 3-parameter body rotation vector (6-DoF, sensor on robot: the rotation
  angle of the error).

Poses are vectorised: ``positions`` (K, 3) with one or K orientations.  Singular information
(unobservable pose, too few valid rows) gives ``inf`` bounds.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..models.tracking.measurement import (
    magnet_measurement_jacobian_tangent,
    per_row_std,
    sensor_measurement_jacobian_tangent,
    valid_rows,
)

__all__ = [
    "CrlbResult",
    "CrlbMap",
    "fisher_information",
    "crlb_from_fisher",
    "magnet_crlb",
    "sensor_pose_crlb",
    "magnet_crlb_map",
    "plot_crlb_map",
]

# Information matrices with a reciprocal condition number below this are treated as singular.
_RCOND_MIN = 1e-14


@dataclass(frozen=True)
class CrlbResult:
    """Bounds for K poses: ``fisher`` (K, p, p), ``covariance`` = F^-1 (K, p, p) (inf if singular),
    ``position_rms`` (K,) m, ``position_std`` (K, 3) m per axis, ``orientation_rms_deg`` (K,) deg,
    ``condition_number`` (K,) of F."""

    fisher: np.ndarray
    covariance: np.ndarray
    position_rms: np.ndarray
    position_std: np.ndarray
    orientation_rms_deg: np.ndarray
    condition_number: np.ndarray


def fisher_information(jacobian, noise_std_rows, rows=None):
    """``F = J^T diag(1/sigma^2) J`` for Jacobians (K, N, p) or (N, p), per-row std (N,) T and an
    optional boolean row mask (N,) (excluded rows contribute nothing)."""
    J = np.asarray(jacobian, dtype=float)
    s = np.asarray(noise_std_rows, dtype=float)
    if s.shape != J.shape[-2:-1]:
        raise ValueError(f"noise_std_rows must have shape ({J.shape[-2]},), got {s.shape}")
    w = 1.0 / s**2
    if rows is not None:
        w = w * np.asarray(rows, dtype=bool)
    return np.einsum("...ri,r,...rj->...ij", J, w, J)


def crlb_from_fisher(F, n_position=3):
    """Bounds from information matrices F (K, p, p) or (p, p); see :class:`CrlbResult`."""
    F = np.asarray(F, dtype=float)
    if F.ndim not in (2, 3) or F.shape[-1] != F.shape[-2]:
        raise ValueError(f"F must have shape (p, p) or (K, p, p), got {F.shape}")
    single = F.ndim == 2
    F3 = F[None] if single else F
    # symmetric scaling improves the inverse of the mixed-unit (m, rad) information
    d = np.sqrt(np.clip(np.einsum("kii->ki", F3), 1e-300, None))
    Fs = F3 / (d[:, :, None] * d[:, None, :])
    ev = np.linalg.eigvalsh(Fs)
    cond = np.where(ev[:, 0] > 0, ev[:, -1] / np.where(ev[:, 0] > 0, ev[:, 0], 1.0), np.inf)
    ok = np.isfinite(cond) & (cond < 1.0 / _RCOND_MIN) & np.all(np.isfinite(F3), axis=(1, 2))
    cov = np.full_like(F3, np.inf)
    if np.any(ok):
        cov[ok] = np.linalg.inv(Fs[ok]) / (d[ok][:, :, None] * d[ok][:, None, :])
    var_p = np.einsum("kii->ki", cov[:, :n_position, :n_position])
    var_o = np.einsum("kii->ki", cov[:, n_position:, n_position:])
    res = CrlbResult(
        fisher=F3, covariance=cov, position_rms=np.sqrt(var_p.sum(axis=1)),
        position_std=np.sqrt(var_p), orientation_rms_deg=np.degrees(np.sqrt(var_o.sum(axis=1))),
        condition_number=cond,
    )
    if single:
        res = CrlbResult(*(a[0] for a in (res.fisher, res.covariance, res.position_rms,
                                          res.position_std, res.orientation_rms_deg,
                                          res.condition_number)))
    return res


def magnet_crlb(positions, directions, moment_magnitude, sensor_positions, noise_std, *,
                sensor_orientations=None, mask=None) -> CrlbResult:
    """5-DoF CRLB of a magnet on the robot (eqs. 35-36) for K poses.

    ``positions`` (3,) or (K, 3) m, ``directions`` (3,) or (K, 3) unit, ``moment_magnitude``
    A m^2, ``sensor_positions`` (n, 3) m, ``noise_std`` T (scalar, (n,), (n, 3)),
    ``sensor_orientations`` (n, 3, 3) world -> sensor, ``mask`` (n,) True = sensor used.
    """
    S = np.asarray(sensor_positions, dtype=float)
    _, J, _ = magnet_measurement_jacobian_tangent(positions, directions, moment_magnitude, S,
                                                  sensor_orientations)
    rows = None if mask is None else valid_rows(np.zeros(3 * S.shape[0]), mask)
    return crlb_from_fisher(fisher_information(J, per_row_std(noise_std, S.shape[0]), rows))


def sensor_pose_crlb(positions, quaternions, coil_positions, coil_moments, noise_std, *,
                     mask=None) -> CrlbResult:
    """6-DoF CRLB of a sensor on the robot (eqs. 39-40) for K poses; ``noise_std`` T per coil
    reading (scalar, (m,), (m, 3)); ``mask`` (m,) True = coil used."""
    C = np.asarray(coil_positions, dtype=float)
    _, J = sensor_measurement_jacobian_tangent(positions, quaternions, C, coil_moments)
    rows = None if mask is None else valid_rows(np.zeros(3 * C.shape[0]), mask)
    return crlb_from_fisher(fisher_information(J, per_row_std(noise_std, C.shape[0]), rows))


@dataclass(frozen=True)
class CrlbMap:
    """CRLB over a plane: ``u`` (nu,), ``v`` (nv,) in-plane coordinates (m), ``offset`` (m) the
    fixed third coordinate, ``plane`` in {"xy", "xz", "yz"}, ``position_rms`` and
    ``orientation_rms_deg`` of shape (nv, nu), ``sensor_positions`` (n, 3)."""

    u: np.ndarray
    v: np.ndarray
    offset: float
    plane: str
    position_rms: np.ndarray
    orientation_rms_deg: np.ndarray
    sensor_positions: np.ndarray


_PLANES = {"xy": (0, 1, 2), "xz": (0, 2, 1), "yz": (1, 2, 0)}


def magnet_crlb_map(u, v, offset, direction, moment_magnitude, sensor_positions, noise_std, *,
                    plane="xy", sensor_orientations=None, mask=None) -> CrlbMap:
    """5-DoF CRLB on a grid of magnet positions in a plane (e.g. ``plane="xy"``: x = u, y = v,
    z = offset) with a fixed moment ``direction``; returns a :class:`CrlbMap`."""
    if plane not in _PLANES:
        raise ValueError(f"plane must be one of {sorted(_PLANES)}, got {plane!r}")
    iu, iv, io = _PLANES[plane]
    u = np.asarray(u, dtype=float).reshape(-1)
    v = np.asarray(v, dtype=float).reshape(-1)
    U, V = np.meshgrid(u, v, indexing="xy")
    P = np.zeros((U.size, 3))
    P[:, iu], P[:, iv], P[:, io] = U.ravel(), V.ravel(), float(offset)
    res = magnet_crlb(P, np.asarray(direction, dtype=float), moment_magnitude, sensor_positions,
                      noise_std, sensor_orientations=sensor_orientations, mask=mask)
    return CrlbMap(u=u, v=v, offset=float(offset), plane=plane,
                   position_rms=res.position_rms.reshape(U.shape),
                   orientation_rms_deg=res.orientation_rms_deg.reshape(U.shape),
                   sensor_positions=np.asarray(sensor_positions, dtype=float))


def plot_crlb_map(crlb_map: CrlbMap, quantity="position", *, ax=None, log_scale=True,
                  show_sensors=True):
    """Filled-contour plot of a :class:`CrlbMap`: ``quantity="position"`` (mm) or
    ``"orientation"`` (deg).  Returns the matplotlib Axes (axes labelled with units)."""
    import matplotlib.pyplot as plt
    from matplotlib import colors

    if quantity == "position":
        data, label = crlb_map.position_rms * 1e3, "CRLB position RMS (mm)"
    elif quantity == "orientation":
        data, label = crlb_map.orientation_rms_deg, "CRLB orientation RMS (deg)"
    else:
        raise ValueError(f"quantity must be 'position' or 'orientation', got {quantity!r}")
    if ax is None:
        _, ax = plt.subplots(figsize=(5.5, 4.5))
    finite = data[np.isfinite(data)]
    norm = None
    if log_scale and finite.size and finite.min() > 0:
        norm = colors.LogNorm(vmin=finite.min(), vmax=finite.max())
    cs = ax.pcolormesh(crlb_map.u * 1e3, crlb_map.v * 1e3, np.where(np.isfinite(data), data, np.nan),
                       shading="auto", norm=norm)
    ax.figure.colorbar(cs, ax=ax, label=label)
    a, b, c = crlb_map.plane[0], crlb_map.plane[1], "xyz".replace(crlb_map.plane[0], "").replace(crlb_map.plane[1], "")
    if show_sensors and crlb_map.sensor_positions.size:
        iu, iv, _ = _PLANES[crlb_map.plane]
        ax.plot(crlb_map.sensor_positions[:, iu] * 1e3, crlb_map.sensor_positions[:, iv] * 1e3,
                "k^", ms=5, label="sensors (projected)")
        ax.legend(loc="upper right", fontsize=8)
    ax.set_xlabel(f"{a} (mm)")
    ax.set_ylabel(f"{b} (mm)")
    ax.set_title(f"{label} at {c} = {crlb_map.offset * 1e3:.1f} mm")
    ax.set_aspect("equal")
    return ax

"""Soft-iron cores of electromagnets, from their dimensions: the moment gain and saturation of
``Electromagnet``'s core law (``magdrake.models.electromagnet``).

A core of radius a and length l inside a winding of N turns, mean radius R and length L:

* The winding's field at the core centre is H0 = N I / sqrt(L^2 + 4 R^2) (the centre field of a
  finite thin solenoid; L = 0 gives N I / (2 R), the flat loop's).
* The core, approximated by the prolate spheroid of the same length and diameter (axis ratio
  k = l / (2 a)), magnetises uniformly with the apparent susceptibility
  chi_a = chi / (1 + N_d chi), chi = mu_r - 1, N_d its axial demagnetising factor (Osborn 1945,
  eq. 2.5 below). For a long core chi_a -> 1 / N_d: the shape, not the iron, limits the gain.
* Its magnetisation saturates smoothly at M_s = J_s / mu0 (J_s the saturation polarisation,
  ~2.0 T for soft iron, 2.3 T for FeCo): M = M_s tanh(chi_a H0 / M_s); moment m_c = V M with the
  cylinder's volume V = pi a^2 l.

The total moment N I pi R^2 + m_c is ``Electromagnet``'s law I_eff(I) = I + (g - 1) I_sat
tanh(I / I_sat) (moment I_eff N pi R^2) with

    g - 1 = V chi_a / (pi R^2 sqrt(L^2 + 4 R^2)),    I_sat = M_s sqrt(L^2 + 4 R^2) / (chi_a N),

so that (g - 1) I_sat N pi R^2 = V M_s: no current gets more moment out of the core than its
saturated magnetisation. The spheroid's uniform magnetisation stands in for the cylinder's
non-uniform one; for the same aspect ratio its N_d is larger than a cylinder's magnetometric
factor (Chen, Brug and Goldfarb 1991), so the gain is, if anything, underestimated.

Osborn, J. A. (1945), Demagnetizing factors of the general ellipsoid, Phys. Rev. 67, 351-357:
prolate spheroid, k = c/a > 1:  N_d = (k arccosh(k) / sqrt(k^2 - 1) - 1) / (k^2 - 1);
oblate, k < 1:                  N_d = (1 - k arccos(k) / sqrt(1 - k^2)) / (1 - k^2);  sphere: 1/3.
"""
from __future__ import annotations

import math

import numpy as np

from .constants import MU0

__all__ = ["spheroid_demagnetizing_factor", "cored_coil_parameters", "core_saturation_moment"]

IRON_POLARIZATION_T = 2.0  # J_s = mu0 M_s of soft iron (T)


def spheroid_demagnetizing_factor(aspect):
    """Axial demagnetising factor N_d (dimensionless, 0..1) of a spheroid with axis ratio
    ``aspect`` = (polar semi-axis) / (equatorial semi-axis) > 0 (Osborn 1945); vectorised."""
    k = np.asarray(aspect, dtype=float)
    if not np.all(np.isfinite(k)) or np.any(k <= 0):
        raise ValueError(f"aspect must be finite and > 0, got {aspect!r}")
    out = np.full(k.shape, 1.0 / 3.0)
    near = np.abs(k - 1.0) < 1e-6
    # Series about the sphere: N_d = 1/3 - 4/15 (k - 1) + O((k - 1)^2) (derivative of the closed forms).
    out = np.where(near, 1.0 / 3.0 - 4.0 / 15.0 * (k - 1.0), out)
    pro = (k > 1.0) & ~near
    if np.any(pro):
        kp = k[pro]
        e = np.sqrt(kp**2 - 1.0)
        out[pro] = (kp * np.arccosh(kp) / e - 1.0) / (kp**2 - 1.0)
    obl = (k < 1.0) & ~near
    if np.any(obl):
        ko = k[obl]
        e = np.sqrt(1.0 - ko**2)
        out[obl] = (1.0 - ko * np.arccos(ko) / e) / (1.0 - ko**2)
    return out if out.ndim else float(out)


def _check(name, v, lo=0.0):
    if not (math.isfinite(v) and v > lo):
        raise ValueError(f"{name} must be finite and > {lo:g}, got {v!r}")


def cored_coil_parameters(radius: float, turns: float, length: float, core_radius: float, core_length: float,
                          polarization: float = IRON_POLARIZATION_T, permeability: float = 1000.0):
    """(core_gain, saturation_current (A)) of ``Electromagnet``'s core law for a soft-iron core of
    ``core_radius`` and ``core_length`` (m) inside a winding of mean ``radius``, ``turns`` and
    ``length`` (m); ``polarization`` J_s = mu0 M_s (T), ``permeability`` the iron's relative
    permeability mu_r (> 1). Formulas in the module docstring."""
    _check("radius", radius)
    _check("turns", turns)
    if not (math.isfinite(length) and length >= 0):
        raise ValueError(f"length must be >= 0 (m), got {length!r}")
    _check("core_radius", core_radius)
    _check("core_length", core_length)
    _check("polarization", polarization)
    _check("permeability", permeability, 1.0)
    if not core_radius < radius:
        raise ValueError(f"core_radius ({core_radius:g} m) must be smaller than the mean winding radius "
                         f"({radius:g} m): the core sits inside the winding")
    nd = spheroid_demagnetizing_factor(core_length / (2.0 * core_radius))
    chi = permeability - 1.0
    chi_a = chi / (1.0 + nd * chi)
    span = math.sqrt(length**2 + 4.0 * radius**2)  # H0 = N I / span
    volume = math.pi * core_radius**2 * core_length
    gain = 1.0 + volume * chi_a / (math.pi * radius**2 * span)
    m_s = polarization / MU0
    i_sat = m_s * span / (chi_a * turns)
    return float(gain), float(i_sat)


def core_saturation_moment(core_radius: float, core_length: float, polarization: float = IRON_POLARIZATION_T):
    """Largest moment (A m^2) a core can add: M_s V = (J_s / mu0) pi a^2 l."""
    return polarization / MU0 * math.pi * core_radius**2 * core_length

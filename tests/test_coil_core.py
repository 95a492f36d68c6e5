"""Soft-iron cores from their dimensions (models/coil_core.py) and coil clearance (models/coil_geometry.py).

Independent references: Osborn's ellipsoid integral evaluated with scipy quad; the slender-rod
asymptote of N_d; the winding's centre field from magpylib current loops; the saturation bound
M_s V of the core's magnetisation.
"""
from __future__ import annotations

import math

import magpylib as magpy
import numpy as np
import pytest
from scipy.integrate import quad

from magdrake.models.coil_core import (
    core_saturation_moment,
    cored_coil_parameters,
    spheroid_demagnetizing_factor,
)
from magdrake.models.coil_geometry import CoilBody, overlapping_pairs, penetration_depth
from magdrake.models.constants import MU0
from magdrake.models.electromagnet import Electromagnet


def osborn_integral(a, b, c):
    """N along c of the ellipsoid with semi-axes a, b, c: (abc/2) int ds / ((c^2+s) sqrt((a^2+s)(b^2+s)(c^2+s)))."""
    f = lambda s: 1.0 / ((c * c + s) * math.sqrt((a * a + s) * (b * b + s) * (c * c + s)))
    return 0.5 * a * b * c * quad(f, 0.0, math.inf, limit=200, epsabs=0, epsrel=1e-11)[0]


@pytest.mark.parametrize("k", [0.2, 0.5, 0.9, 0.9999, 1.0, 1.00001, 1.3, 2.0, 5.0, 20.0])
def test_demagnetizing_factor_matches_osborns_integral(k):
    assert spheroid_demagnetizing_factor(k) == pytest.approx(osborn_integral(1.0, 1.0, k), rel=1e-7, abs=1e-9)


def test_demagnetizing_factor_limits():
    assert spheroid_demagnetizing_factor(1.0) == pytest.approx(1.0 / 3.0, abs=1e-15)
    k = 1e4  # slender rod: N ~ (ln 2k - 1) / k^2
    assert spheroid_demagnetizing_factor(k) == pytest.approx((math.log(2 * k) - 1) / k**2, rel=1e-3)
    assert spheroid_demagnetizing_factor(1e-4) == pytest.approx(1.0, abs=2e-4)  # thin disk
    v = spheroid_demagnetizing_factor(np.array([0.5, 1.0, 3.0]))
    assert v.shape == (3,) and np.all(np.diff(v) < 0)
    with pytest.raises(ValueError, match="aspect"):
        spheroid_demagnetizing_factor(0.0)


def test_core_gain_is_the_core_moment_in_the_windings_centre_field():
    """Small signal: core moment = V chi_a H0, H0 the winding's centre field (magpylib loops)."""
    R, N, L, a, l, mu_r = 0.06, 1500, 0.2, 0.04, 0.25, 800.0
    gain, isat = cored_coil_parameters(R, N, L, a, l, permeability=mu_r)
    n = 400  # thin solenoid as n loops of N/n turns each, 1 A
    loops = [magpy.current.Circle(current=N / n, diameter=2 * R, position=(0, 0, z))
             for z in (np.arange(n) + 0.5) / n * L - L / 2]
    H0 = magpy.Collection(*loops).getB((0, 0, 0))[2] / MU0
    nd = spheroid_demagnetizing_factor(l / (2 * a))
    chi_a = (mu_r - 1) / (1 + nd * (mu_r - 1))
    core_per_ampere = math.pi * a * a * l * chi_a * H0
    assert (gain - 1.0) * N * math.pi * R * R == pytest.approx(core_per_ampere, rel=1e-4)
    # Saturation: the core adds at most M_s V, approached at large current.
    assert (gain - 1.0) * isat * N * math.pi * R * R == pytest.approx(core_saturation_moment(a, l), rel=1e-12)


@pytest.mark.parametrize("seed", range(5))
def test_no_current_gets_more_than_the_saturated_core(seed):
    rng = np.random.default_rng(seed)
    R = rng.uniform(0.02, 0.12)
    a = rng.uniform(0.2, 0.9) * R
    N, L, l = int(rng.integers(100, 3000)), rng.uniform(0.0, 0.4), rng.uniform(0.02, 0.5)
    gain, isat = cored_coil_parameters(R, N, L, a, l)
    coil = Electromagnet(center=np.zeros(3), axis=np.array([0, 0, 1.0]), radius=R, turns=N, length=L,
                         core="ferrous", core_gain=gain, saturation_current=isat)
    current = np.array([1.0, 10.0, 35.0, 100.0, 1e4])
    moment = coil.effective_current(current) * N * math.pi * R * R
    bound = current * N * math.pi * R * R + core_saturation_moment(a, l)
    assert np.all(moment <= bound * (1 + 1e-12))
    assert moment[-1] == pytest.approx(bound[-1], rel=1e-9)


def test_core_must_fit_the_winding():
    with pytest.raises(ValueError, match="core_radius"):
        cored_coil_parameters(0.05, 1000, 0.08, 0.05, 0.08)
    with pytest.raises(ValueError, match="permeability"):
        cored_coil_parameters(0.05, 1000, 0.08, 0.03, 0.08, permeability=1.0)


# ------------------------------------------------------------------------------------------------
# clearance
def test_penetration_depth_of_points():
    b = CoilBody(np.zeros(3), np.array([0, 0, 2.0]), 0.1, 0.2)
    d = penetration_depth(b, np.array([[0, 0, 0], [0.09, 0, 0], [0, 0, 0.095], [0.2, 0, 0]]))
    np.testing.assert_allclose(d, [0.1, 0.01, 0.005, -0.1], atol=1e-12)


def test_coaxial_bodies_overlap_by_their_shared_length():
    a = CoilBody(np.zeros(3), np.array([1.0, 0, 0]), 0.05, 0.1)
    touching_gap = CoilBody(np.array([0.101, 0, 0]), np.array([1.0, 0, 0]), 0.05, 0.1)
    assert overlapping_pairs([a, touching_gap], resolution=1e-3) == []
    over = CoilBody(np.array([0.094, 0, 0]), np.array([1.0, 0, 0]), 0.05, 0.1)
    (i, j, depth), = overlapping_pairs([a, over], resolution=1e-3)
    assert (i, j) == (0, 1) and depth == pytest.approx(0.006, abs=1.5e-3)


def test_crossed_and_nested_bodies_overlap_and_side_by_side_do_not():
    x = CoilBody(np.zeros(3), np.array([1.0, 0, 0]), 0.02, 0.3)
    y = CoilBody(np.zeros(3), np.array([0, 1.0, 0]), 0.02, 0.3)  # a cross: no vertex of either inside the other
    inner = CoilBody(np.array([0.01, 0, 0]), np.array([0, 0, 1.0]), 0.005, 0.01)
    apart = CoilBody(np.array([0, 0, 0.041]), np.array([1.0, 0, 0]), 0.02, 0.3)
    assert [p[:2] for p in overlapping_pairs([x, y, inner, apart], resolution=2e-3)] == [(0, 1), (0, 2), (1, 2)]


def test_array_with_intersecting_coils_is_rejected():
    from magdrake import scenario as sc
    from magdrake.builders.field_sources import make_current_source

    coil = dict(axis=[0, 0, 1.0], radius=0.05, turns=1000, length=0.1, core="ferrous", core_radius=0.03)
    arr = sc.ElectromagnetArray(name="em", coils=[sc.CoilConfig(name="a", center=[0, 0, 0], **coil),
                                                  sc.CoilConfig(name="b", center=[0.12, 0, 0], **coil)])
    with pytest.raises(ValueError, match=r"actuators\[0\]\.coils: coils 'a' and 'b' intersect"):
        make_current_source(arr, "actuators[0]")  # outer radius 2 R - a = 70 mm each, 120 mm apart
    arr.coils[1].center = [0.15, 0, 0]
    src = make_current_source(arr, "actuators[0]")
    gain, isat = cored_coil_parameters(0.05, 1000, 0.1, 0.03, 0.1)
    assert src.coils[0].core_gain == pytest.approx(gain) and src.coils[0].saturation_current == pytest.approx(isat)
    arr.coils[1].core_gain = 20.0
    with pytest.raises(ValueError, match=r"coils\[1\]: give either the core's dimensions"):
        make_current_source(arr, "actuators[0]")


def test_every_bundled_cored_coil_is_given_by_its_core():
    """No bundled scenario sets a bare core_gain: each ferrous core has dimensions, so its gain and
    saturation are bounded by its iron (M_s V)."""
    from magdrake import scenario as sc
    from magdrake.scenario_io import bundled_scenarios, load_scenario

    seen = 0
    for name in bundled_scenarios():
        for a in load_scenario(name).actuators:
            if isinstance(a, sc.ElectromagnetArray):
                for k in a.coils:
                    if k.core == "ferrous":
                        seen += 1
                        assert k.core_radius > 0 and k.core_gain == 1.0 and k.saturation_current == 0.0, (name, k.name)
    assert seen >= 3 + 6 + 8 + 8

"""Inverse of the cores' saturation law: Electromagnet.current_for_effective and
CoilSetSource.saturating / equivalent_limits / current_for_equivalent.

References: the tanh saturation law written out here, I_eff(I) = I + (g - 1) I_sat tanh(I / I_sat)
(magdrake/models/electromagnet.py module docstring), and the small-signal linear model
[b; g] = B_bar(p) u (paper eq. 9), which the inverted currents must reproduce exactly.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from magdrake.builders.field_sources import make_current_source
from magdrake.models.electromagnet import Electromagnet
from magdrake.scenario_io import load_scenario


def _tanh_law(i, gain, isat):
    """I_eff(I) = I + (g - 1) I_sat tanh(I / I_sat), written independently of the module."""
    return i + (gain - 1.0) * isat * np.tanh(i / isat)


def _coil(**kw):
    base = dict(center=np.zeros(3), axis=np.array([0.0, 0.0, 1.0]), radius=0.05, turns=100.0)
    base.update(kw)
    return Electromagnet(**base)


# A wide range of requests: zero, tiny, both signs, the knee, and far beyond saturation.
_EFFECTIVE = np.concatenate([[0.0, 1e-9, -1e-9, 1e-3, -1e-3],
                             np.linspace(-3000.0, 3000.0, 241),
                             [1e5, -1e5, 1e7, -1e7]])


@pytest.mark.parametrize("gain,isat", [(20.0, 60.0), (2.0, 1.0), (1000.0, 0.5), (1.0, 10.0)])
def test_current_for_effective_inverts_the_tanh_law(gain, isat):
    c = _coil(core="ferrous", core_gain=gain, saturation_current=isat)
    i = np.asarray(c.current_for_effective(_EFFECTIVE), dtype=float)
    assert i.shape == _EFFECTIVE.shape
    back = _tanh_law(i, gain, isat)
    np.testing.assert_allclose(back, _EFFECTIVE, rtol=1e-9, atol=1e-12 * max(1.0, isat))
    # and the module's own forward law agrees with the formula above
    np.testing.assert_allclose(c.effective_current(i), back, rtol=1e-14, atol=1e-12)
    # odd and monotone (I_eff' >= 1): the inverse is odd and strictly increasing
    np.testing.assert_allclose(c.current_for_effective(-_EFFECTIVE), -i, rtol=1e-12, atol=1e-12)
    order = np.argsort(_EFFECTIVE)
    assert np.all(np.diff(i[order]) >= 0)
    # beyond saturation the core adds only (g - 1) I_sat: I -> I_eff - (g - 1) I_sat
    big = np.abs(_EFFECTIVE) >= 1e5
    np.testing.assert_allclose(i[big], _EFFECTIVE[big] - np.sign(_EFFECTIVE[big]) * (gain - 1.0) * isat,
                               rtol=1e-12)


def test_current_for_effective_scalar():
    c = _coil(core="ferrous", core_gain=20.0, saturation_current=60.0)
    for e in (0.0, 35.0, -700.0, 1200.0):
        i = float(c.current_for_effective(e))
        assert _tanh_law(i, 20.0, 60.0) == pytest.approx(e, rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("kw", [dict(core="air"), dict(core="ferrous", core_gain=7.5)])
def test_linear_coil_inverts_exactly(kw):
    c = _coil(**kw)
    g = kw.get("core_gain", 1.0)
    i = np.asarray(c.current_for_effective(_EFFECTIVE))
    np.testing.assert_allclose(i, _EFFECTIVE / g, rtol=1e-15, atol=0)
    np.testing.assert_allclose(c.effective_current(i), _EFFECTIVE, rtol=1e-15, atol=1e-300)


# ---------------------------------------------------------------------------------------------
# CoilSetSource from the case II scenario (six cored coils given by their dimensions, limit 35 A)


@pytest.fixture(scope="module")
def scenario_array():
    return load_scenario("case2_aortic_six_coils").actuators[0]


@pytest.fixture(scope="module")
def saturating_source(scenario_array):
    return make_current_source(scenario_array, "actuators[0]")


@pytest.fixture(scope="module")
def air_source(scenario_array):
    coils = [dataclasses.replace(k, core="air", core_gain=1.0, saturation_current=0.0, core_radius=0.0) for k in scenario_array.coils]
    return make_current_source(dataclasses.replace(scenario_array, coils=coils), "actuators[0]")


def _points():
    # around the vessel (the scenario centres the arch on (0, 0.3, 0.97))
    rng = np.random.default_rng(7)
    return np.array([0.0, 0.3, 0.97]) + rng.uniform(-0.04, 0.04, size=(5, 3))


def test_saturating_flag(saturating_source, air_source):
    assert saturating_source.saturating is True
    assert air_source.saturating is False


def test_equivalent_limits(saturating_source, air_source, scenario_array):
    lim = np.array([k.current_limit for k in scenario_array.coils])
    eq = saturating_source.equivalent_limits()
    # c_j(I_max) = I_eff(I_max) / g = (I + (g - 1) I_sat tanh(I / I_sat)) / g, written out here
    expect = np.array([_tanh_law(k.current_limit, c.core_gain, c.saturation_current) / c.core_gain
                       for k, c in zip(scenario_array.coils, saturating_source.coils)])
    np.testing.assert_allclose(eq, expect, rtol=1e-12)
    assert np.all(eq < lim)
    np.testing.assert_array_equal(air_source.equivalent_limits(), np.asarray(air_source.limits, float))


def test_current_for_equivalent_inverts_current_law(saturating_source, air_source):
    rng = np.random.default_rng(11)
    lim_eq = saturating_source.equivalent_limits()
    for u in (np.zeros(6), rng.uniform(-1, 1, 6) * lim_eq, lim_eq, -lim_eq, 20 * rng.uniform(-1, 1, 6) * lim_eq):
        i = saturating_source.current_for_equivalent(u)
        np.testing.assert_allclose(saturating_source.current_law(i), u, rtol=1e-9, atol=1e-12)
        assert np.all(np.abs(i) >= np.abs(u) * (1 - 1e-12))  # a saturating core needs more current
    # at the equivalent limit the real current is the limit itself
    np.testing.assert_allclose(saturating_source.current_for_equivalent(lim_eq), saturating_source.limits,
                               rtol=1e-9)
    u = rng.uniform(-30, 30, 6)
    np.testing.assert_array_equal(air_source.current_for_equivalent(u), u)


def test_inverted_currents_deliver_the_small_signal_field(saturating_source):
    """The point of the feature: an allocation u_eq made on the small-signal matrix B_bar, sent
    through current_for_equivalent, gives exactly B_bar(p) u_eq in the real (saturating) coils."""
    src = saturating_source
    rng = np.random.default_rng(3)
    pts = _points()
    lim_eq = src.equivalent_limits()
    for u_eq in (rng.uniform(-1, 1, 6) * lim_eq, 0.99 * lim_eq * np.sign(rng.normal(size=6))):
        i = src.current_for_equivalent(u_eq)
        B, G = src.evaluate(pts, i)
        for k, p in enumerate(pts):
            bg = src.per_unit_actuation(p) @ u_eq
            scale_b = np.linalg.norm(bg[:3])
            scale_g = np.linalg.norm(bg[3:])
            np.testing.assert_allclose(B[k], bg[:3], rtol=0, atol=1e-9 * scale_b)
            g5 = G[k].reshape(9)[[0, 1, 2, 4, 5]]
            np.testing.assert_allclose(g5, bg[3:], rtol=0, atol=1e-9 * scale_g)
    # control (the test can fail): sending u_eq itself, every coil near its limit, falls short by
    # the saturation, c(I)/I ~ 0.92 at 31 A, i.e. by more than 5 %
    B_raw, _ = src.evaluate(pts, u_eq)
    bg0 = src.per_unit_actuation(pts[0]) @ u_eq
    assert np.linalg.norm(B_raw[0] - bg0[:3]) > 5e-2 * np.linalg.norm(bg0[:3])


def test_current_law_is_the_tanh_law_per_coil(saturating_source, air_source):
    """The vectorised current law: per coil I_eff(I) / g with the law written out here for the
    saturating cores, the identity for the others (mixed in one source)."""
    rng = np.random.default_rng(7)
    for src in (saturating_source, air_source):
        for _ in range(5):
            u = rng.uniform(-3, 3, src.n_inputs) * np.max(src.limits)
            ref = np.array([_tanh_law(x, c.core_gain, c.saturation_current) / c.core_gain
                            if c.saturation_current is not None else x for c, x in zip(src.coils, u)])
            np.testing.assert_allclose(src.current_law(u), ref, rtol=1e-15, atol=0)
    coils = list(saturating_source.coils)
    some_linear = type(saturating_source)("mixed", coils[:2] + [dataclasses.replace(coils[2], saturation_current=None)],
                                          saturating_source.limits[:3], ["a", "b", "c"])
    u = np.array([30.0, -7.0, 25.0])
    c0, c1 = coils[0], coils[1]
    np.testing.assert_allclose(some_linear.current_law(u),
                               [_tanh_law(30.0, c0.core_gain, c0.saturation_current) / c0.core_gain,
                                _tanh_law(-7.0, c1.core_gain, c1.saturation_current) / c1.core_gain, 25.0],
                               rtol=1e-15, atol=0)

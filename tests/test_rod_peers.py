"""The elastica reference of benchmarks/rod_peers.py against closed forms (issue 16, goal 4).

The benchmark scores magdrake and PyElastica against ``elastica_reference`` (scipy solve_bvp); here
that reference is checked against solutions that do not use solve_bvp: the circular arc of a pure
end moment, the tip-angle equation of a tip magnet (brentq), Euler-Bernoulli for small loads, and
the first integral of the large-deflection elastica under a dead tip force (quad + brentq).
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.optimize import brentq

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import rod_peers  # noqa: E402

L, EI = 0.12, 3.05e-7


def test_pure_end_moment_is_a_circular_arc():
    th = 1.5
    x, z, th_tip, _ = rod_peers.elastica_reference(L, EI, M=th * EI / L)
    R = L / th
    assert th_tip == pytest.approx(th, rel=1e-9)
    assert x == pytest.approx(R * math.sin(th), rel=1e-8)
    assert z == pytest.approx(R * (1.0 - math.cos(th)), rel=1e-8)


def test_tip_magnet_angle_solves_the_moment_equation():
    lam, phi = 3.0, math.pi / 2
    x, z, th_tip, _ = rod_peers.elastica_reference(L, EI, mB=lam * EI / L, phi=phi)
    th = brentq(lambda t: t - lam * math.sin(phi - t), 0.0, phi, xtol=1e-14)
    assert th_tip == pytest.approx(th, rel=1e-8)
    R = L / th
    assert math.hypot(x - R * math.sin(th), z - R * (1 - math.cos(th))) < 1e-8 * L


def test_small_tip_force_and_weight_match_euler_bernoulli():
    F = 1e-4 * EI / L**2  # F L^2 / EI = 1e-4: geometric nonlinearity ~1e-8
    _, z, _, _ = rod_peers.elastica_reference(L, EI, F=(0.0, -F), steps=1)
    assert -z == pytest.approx(F * L**3 / (3 * EI), rel=1e-6)
    q = 1e-4 * EI / L**3
    _, z, _, _ = rod_peers.elastica_reference(L, EI, q=q, steps=1)
    assert -z == pytest.approx(q * L**4 / (8 * EI), rel=1e-6)


def test_large_tip_force_matches_the_first_integral():
    # EI theta'' = -P cos(theta) (theta measured downward) integrates once to
    # EI theta'^2 / 2 = P (sin th0 - sin theta) with th0 the tip angle, so
    # sqrt(2 alpha) = int_0^th0 dtheta / sqrt(sin th0 - sin theta), alpha = P L^2 / EI, and
    # x_tip = L sqrt(2 sin th0 / alpha).
    alpha = rod_peers.FORCE_LOAD
    x, z, th_tip, _ = rod_peers.elastica_reference(L, EI, F=(0.0, -alpha * EI / L**2))

    def length_residual(th0):
        # theta = th0 (1 - u^2) removes the 1/sqrt singularity at the tip
        g = lambda u: 2 * th0 * u / math.sqrt(max(math.sin(th0) - math.sin(th0 * (1 - u * u)), 1e-300))
        return quad(g, 0.0, 1.0, epsabs=1e-13, epsrel=1e-12)[0] - math.sqrt(2 * alpha)

    th0 = brentq(length_residual, 0.1, 1.5, xtol=1e-13)
    assert -th_tip == pytest.approx(th0, rel=1e-7)
    assert x == pytest.approx(L * math.sqrt(2 * math.sin(th0) / alpha), rel=1e-7)
    assert z < -0.5 * L  # large deflection


def test_load_definitions():
    rod = rod_peers.Rod()
    assert rod.EI == pytest.approx(3.0e6 * math.pi * 0.6e-3**4 / 4)
    v = rod_peers.load_values(rod, "magnet")
    assert v["m"] * np.linalg.norm(v["B"]) * rod.L / rod.EI == pytest.approx(rod_peers.LAMBDA_MAGNET)
    assert v["B"][0] == 0.0 and v["B"][1] == 0.0  # 90 deg to the rod (+x)
    with pytest.raises(ValueError, match="load must be one of"):
        rod_peers.load_values(rod, "twist")

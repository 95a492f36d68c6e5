"""Pure-numpy rod model: section properties, discretisation, stiffness, magnets, validation."""
import math

import numpy as np
import pytest

from magdrake.models.rod import (
    Magnet,
    RodParameters,
    clamped_free_fundamental_frequency,
    hollow_cylinder_inertia,
    place_magnets,
    tip_magnet,
    tube_section,
)

# Paper Table I, validation I catheter: L 300 mm, OD 1.5 mm, ID 1.0 mm, E 120 MPa.
CATHETER = dict(length=0.3, outer_diameter=1.5e-3, inner_diameter=1.0e-3, youngs_modulus=120e6,
                density=1100.0)


def test_tube_section_hand_values():
    # Hand computation for the catheter tube, radii R = 0.75 mm, r = 0.5 mm.
    R, r = 0.75e-3, 0.5e-3
    A, I, J = tube_section(1.5e-3, 1.0e-3)
    assert A == pytest.approx(math.pi * (R**2 - r**2), rel=1e-14)
    assert I == pytest.approx(math.pi / 4 * (R**4 - r**4), rel=1e-14)
    assert J == pytest.approx(math.pi / 2 * (R**4 - r**4), rel=1e-14)
    assert I == pytest.approx(1.9941e-13, rel=1e-4)


def test_true_second_moment_not_reference_sixteenth():
    p = RodParameters(**CATHETER)
    # Reference pitfall: radius halved twice gives I/16.  Ours must be the tube's I.
    R, r = 0.75e-3, 0.5e-3
    I_true = math.pi / 4 * (R**4 - r**4)
    I_pitfall = math.pi / 4 * ((R / 2) ** 4 - (r / 2) ** 4)
    assert p.second_moment_of_area == pytest.approx(I_true, rel=1e-14)
    assert p.second_moment_of_area == pytest.approx(16 * I_pitfall, rel=1e-12)
    assert p.bending_rigidity == pytest.approx(120e6 * I_true, rel=1e-14)


def test_shear_modulus_and_torsion():
    p = RodParameters(**CATHETER, poisson_ratio=0.4)
    assert p.shear_modulus_value == pytest.approx(120e6 / 2.8, rel=1e-14)
    q = RodParameters(**CATHETER, shear_modulus=30e6)
    assert q.shear_modulus_value == 30e6
    assert q.torsional_rigidity == pytest.approx(30e6 * 2 * q.second_moment_of_area, rel=1e-14)


def test_discretisation_midpoint_layout():
    p = RodParameters(**CATHETER, n_segments=10)
    l = 0.03
    assert p.element_length == pytest.approx(l)
    assert p.num_bodies == 11
    np.testing.assert_allclose(p.joint_arc_lengths, (np.arange(10) + 0.5) * l, rtol=1e-14)
    np.testing.assert_allclose(p.body_lengths, [l / 2] + [l] * 9 + [l / 2], rtol=1e-12)
    assert p.body_lengths.sum() == pytest.approx(0.3, rel=1e-14)
    assert p.body_masses.sum() == pytest.approx(1100 * p.area * 0.3, rel=1e-12)
    assert p.bending_stiffness == pytest.approx(p.bending_rigidity / l, rel=1e-14)
    assert p.torsion_stiffness == pytest.approx(p.torsional_rigidity / l, rel=1e-14)


def test_segment_length_target_and_default():
    assert RodParameters(**CATHETER, segment_length=0.007).num_elements == 43  # ceil(42.86)
    assert RodParameters(**CATHETER, segment_length=0.0075).num_elements == 40
    assert RodParameters(**CATHETER, segment_length=1.0).num_elements == 2
    assert RodParameters(**CATHETER).num_elements == 20


def test_hollow_cylinder_inertia_against_integration():
    # Independent: integrate r^2 dm over a thick tube numerically (Gauss-Legendre in r, exact in z).
    m, D, d, h = 2e-3, 4e-3, 2e-3, 0.01
    Ixx, Iyy, Izz = hollow_cylinder_inertia(m, D, d, h)
    rho = m / (math.pi / 4 * (D**2 - d**2) * h)
    x, w = np.polynomial.legendre.leggauss(20)
    r = 0.5 * (D / 2 + d / 2) + 0.5 * (D / 2 - d / 2) * x
    dr_w = 0.5 * (D / 2 - d / 2) * w
    # Ixx = int rho r^2 (2 pi r h) dr ; Iyy = int rho (r^2/2 (2 pi r h)) dr + rho A h^3/12
    Ixx_num = np.sum(rho * r**2 * 2 * math.pi * r * h * dr_w)
    Iyy_num = np.sum(rho * 0.5 * r**2 * 2 * math.pi * r * h * dr_w) + m * h**2 / 12
    assert Ixx == pytest.approx(Ixx_num, rel=1e-12)
    assert Iyy == pytest.approx(Iyy_num, rel=1e-12)
    assert Izz == pytest.approx(Iyy_num, rel=1e-12)


def test_fundamental_frequency_and_damping_time():
    p = RodParameters(**CATHETER, damping_ratio=0.7)
    EI, mu, L = p.bending_rigidity, p.mass_per_length, 0.3
    # beta_1 L = 1.87510407 is the first root of 1 + cos x cosh x = 0: check that root here.
    from scipy.optimize import brentq
    root = brentq(lambda x: 1 + math.cos(x) * math.cosh(x), 1.0, 3.0, xtol=1e-14)
    w1 = root**2 * math.sqrt(EI / (mu * L**4))
    assert p.fundamental_frequency == pytest.approx(w1, rel=1e-12)
    assert clamped_free_fundamental_frequency(EI, mu, L) == pytest.approx(w1, rel=1e-12)
    assert p.damping_time_constant == pytest.approx(2 * 0.7 / w1, rel=1e-12)
    assert p.bending_damping == pytest.approx(2 * 0.7 / w1 * p.bending_stiffness, rel=1e-12)
    q = RodParameters(**CATHETER, damping_time=0.01)
    assert q.damping_time_constant == 0.01
    assert q.torsion_damping == pytest.approx(0.01 * q.torsion_stiffness)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(inner_diameter=1.5e-3), "inner_diameter"),
        (dict(inner_diameter=2.0e-3), "inner_diameter"),
        (dict(inner_diameter=-1e-4), "inner_diameter"),
        (dict(outer_diameter=0.0), "outer_diameter"),
        (dict(length=-0.1), "length"),
        (dict(length=float("nan")), "length"),
        (dict(youngs_modulus=0.0), "youngs_modulus"),
        (dict(density=-5.0), "density"),
        (dict(poisson_ratio=0.5), "poisson_ratio"),
        (dict(poisson_ratio=-1.0), "poisson_ratio"),
        (dict(shear_modulus=0.0), "shear_modulus"),
        (dict(n_segments=1), "n_segments"),
        (dict(n_segments=2.5), "n_segments"),
        (dict(segment_length=0.0), "segment_length"),
        (dict(n_segments=10, segment_length=0.01), "n_segments"),
        (dict(damping_ratio=-0.1), "damping_ratio"),
        (dict(damping_time=-1.0), "damping_time"),
    ],
)
def test_parameter_validation_names_field(kwargs, field):
    args = dict(CATHETER)
    args.update(kwargs)
    with pytest.raises(ValueError, match=field):
        RodParameters(**args)


def test_magnet_placement():
    p = RodParameters(**CATHETER, n_segments=10)  # joints at 15, 45, ..., 285 mm
    tip = tip_magnet(p, 0.025)
    np.testing.assert_array_equal(tip.moment, [0.025, 0.0, 0.0])
    mags = [tip, Magnet(0.0, (0, 0, 1e-3)), Magnet(0.1, (0, 2e-3, 0), mass=1e-4), Magnet(0.045, (1e-3, 0, 0))]
    pl = place_magnets(p, mags)
    assert [m.body_index for m in pl] == [10, 0, 3, 2]  # 0.1 is in [75, 105) mm; a joint goes distal
    np.testing.assert_allclose(pl[0].p_BM, [0.015, 0, 0], atol=1e-15)
    np.testing.assert_allclose(pl[2].p_BM, [0.1 - 0.075, 0, 0], atol=1e-15)
    np.testing.assert_allclose(pl[3].p_BM, [0.0, 0, 0], atol=1e-15)
    np.testing.assert_array_equal(pl[2].moment_B, [0, 2e-3, 0])


def test_magnet_validation():
    p = RodParameters(**CATHETER)
    with pytest.raises(ValueError, match="arc_length"):
        Magnet(-0.01, (1, 0, 0))
    with pytest.raises(ValueError, match="moment"):
        Magnet(0.1, (1, 0))
    with pytest.raises(ValueError, match="mass"):
        Magnet(0.1, (1, 0, 0), mass=-1.0)
    with pytest.raises(ValueError, match="arc_length"):
        place_magnets(p, [Magnet(0.31, (1, 0, 0))])
    with pytest.raises(ValueError, match="Magnet"):
        place_magnets(p, [(0.1, (1, 0, 0))])

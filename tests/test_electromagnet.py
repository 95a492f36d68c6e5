"""Electromagnet model and actuation matrix (eq. 9): loops, finite solenoid, dipole model, ferrous
core gain and saturation, linearisation."""
import magpylib as magpy
import numpy as np
import pytest
from scipy.constants import mu_0 as SCIPY_MU0
from scipy.spatial.transform import Rotation

from magdrake.models.constants import MU0
from magdrake.models.dipole import dipole_field, dipole_field_gradient
from magdrake.models.electromagnet import (
    Electromagnet,
    actuation_linearization,
    actuation_matrix,
    total_field,
    total_gradient,
)

RNG = np.random.default_rng(99)
MU0_RATIO = MU0 / SCIPY_MU0


def coil(**kw):
    base = dict(center=[0.01, -0.02, 0.03], axis=[0.2, 0.3, 1.0], radius=0.05, turns=100)
    base.update(kw)
    return Electromagnet(**base)


def test_single_layer_loop_coil_matches_magpylib():
    c = coil()
    pts = c.center + RNG.normal(scale=0.1, size=(200, 3))
    rot = Rotation.align_vectors([c.axis], [[0, 0, 1.0]])[0]
    ref = magpy.current.Circle(current=100 * 2.0, diameter=0.1, position=c.center, orientation=rot)
    Bm = ref.getB(pts) * MU0_RATIO
    B = c.field(pts, 2.0)
    assert (np.linalg.norm(B - Bm, axis=1) / np.linalg.norm(Bm, axis=1)).max() < 1e-9
    np.testing.assert_allclose(c.field_per_ampere(pts) * 2.0, B, rtol=1e-15)
    np.testing.assert_allclose(c.moment_per_ampere, 100 * np.pi * 0.05**2 * c.axis, rtol=1e-15)


def solenoid_axis_field(z, radius, length, turns):
    """Closed-form on-axis field per ampere of a uniform cylindrical current sheet."""
    n = turns / length
    zp, zm = z + length / 2, z - length / 2
    return MU0 * n / 2 * (zp / np.sqrt(radius**2 + zp**2) - zm / np.sqrt(radius**2 + zm**2))


def test_finite_length_stack_converges_to_solenoid_second_order():
    R, L, N = 0.05, 0.08, 200
    z = np.array([0.0, 0.02, 0.06, 0.1, 0.2])
    axis = np.array([0.0, 0.6, 0.8])
    pts = np.outer(z, axis)
    ref = solenoid_axis_field(z, R, L, N)
    errs = []
    for nl in (20, 40, 80):
        c = Electromagnet(center=[0, 0, 0], axis=axis, radius=R, turns=N, length=L, n_layers=nl)
        errs.append(np.abs(c.field_per_ampere(pts) @ axis / ref - 1).max())
    # midpoint rule: error ~ 1/n_layers^2
    assert 3.5 < errs[0] / errs[1] < 4.5 and 3.5 < errs[1] / errs[2] < 4.5
    assert errs[2] < 5e-5
    assert coil(length=0.08).n_layers == 10  # documented default


def test_dipole_model_and_far_field_agreement():
    c_loop = coil()
    c_dip = coil(model="dipole")
    dirs = RNG.normal(size=(30, 3))
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    pts = c_loop.center + 0.05 * 1e3 * dirs
    np.testing.assert_allclose(
        c_dip.field_per_ampere(pts), dipole_field(c_dip.moment_per_ampere, c_dip.center, pts), rtol=1e-15
    )
    np.testing.assert_allclose(
        c_dip.gradient_per_ampere(pts),
        dipole_field_gradient(c_dip.moment_per_ampere, c_dip.center, pts),
        rtol=1e-15,
    )
    Bl, Bd = c_loop.field_per_ampere(pts), c_dip.field_per_ampere(pts)
    assert (np.linalg.norm(Bl - Bd, axis=1) / np.linalg.norm(Bd, axis=1)).max() < 3e-6  # (R/r)^2 = 1e-6


def test_ferrous_gain_without_saturation_is_linear():
    air, fe = coil(), coil(core="ferrous", core_gain=4.0)
    pts = air.center + RNG.normal(scale=0.2, size=(20, 3))
    np.testing.assert_allclose(fe.field_per_ampere(pts), 4.0 * air.field_per_ampere(pts), rtol=1e-15)
    np.testing.assert_allclose(fe.field(pts, 3.0), 12.0 * air.field_per_ampere(pts), rtol=1e-15)
    np.testing.assert_allclose(fe.gradient(pts, -2.0), -8.0 * air.gradient_per_ampere(pts), rtol=1e-15)
    np.testing.assert_allclose(fe.moment_per_ampere, 4.0 * air.moment_per_ampere, rtol=1e-15)


def test_saturation_curve():
    g, isat = 5.0, 2.0
    air, fe = coil(), coil(core="ferrous", core_gain=g, saturation_current=isat)
    pts = air.center + np.array([[0.0, 0.0, 0.3], [0.1, 0.2, 0.0]])
    b_air = air.field_per_ampere(pts)
    for i in (-30.0, -1.0, 0.1, 2.0, 50.0):
        expected = i + (g - 1) * isat * np.tanh(i / isat)
        np.testing.assert_allclose(fe.field(pts, i), expected * b_air, rtol=1e-14)
    # small-signal slope -> core_gain; large-current slope -> 1 (core saturated)
    h = 1e-5
    slope0 = (fe.effective_current(h) - fe.effective_current(-h)) / (2 * h)
    slope_big = (fe.effective_current(100 + h) - fe.effective_current(100 - h)) / (2 * h)
    assert abs(slope0 - g) < 1e-8 and abs(slope_big - 1.0) < 1e-8
    for i in (-3.0, 0.0, 0.7, 4.0):
        fd = (fe.effective_current(i + h) - fe.effective_current(i - h)) / (2 * h)
        assert abs(fe.differential_gain(i) - fd) < 1e-8
    # saturation bounds the core contribution
    assert abs(fe.effective_current(1e3) - (1e3 + (g - 1) * isat)) < 1e-9
    # far into saturation (cosh(i / I_sat) would overflow): the gain is 1, with no warning
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        np.testing.assert_array_equal(fe.differential_gain(np.array([-1e4, 2e3, 1e6])), 1.0)
        assert fe.current_for_effective(1e4 + (g - 1) * isat) == pytest.approx(1e4, rel=1e-12)


def coil_array():
    # three-coil array of the reference scene files (radius 0.05 m, 100 turns)
    return [
        coil(center=[0, 0.16, 1.2034], axis=[0, 0.8666, -0.4991]),
        coil(center=[0.1312, 0.4012, 1.2034], axis=[-0.6247, -0.6247, -0.4685], core="ferrous", core_gain=3.0),
        coil(center=[-0.1312, 0.4012, 1.2034], axis=[0.6247, -0.6247, -0.4685], model="dipole"),
    ]


def test_actuation_matrix_columns_and_superposition():
    coils = coil_array()
    p = np.array([0.0, 0.3, 0.97])
    Bbar = actuation_matrix(coils, p)
    assert Bbar.shape == (8, 3)
    for j, c in enumerate(coils):
        b = c.field_per_ampere(p)[0]
        G = c.gradient_per_ampere(p)[0]
        np.testing.assert_allclose(Bbar[:3, j], b, rtol=1e-15)
        np.testing.assert_allclose(Bbar[3:, j], [G[0, 0], G[0, 1], G[0, 2], G[1, 1], G[1, 2]], rtol=1e-15)
    currents = np.array([3.0, -1.5, 2.0])
    bg = Bbar @ currents
    B = total_field(coils, p, currents)[0]
    G = total_gradient(coils, p, currents)[0]
    np.testing.assert_allclose(bg[:3], B, rtol=1e-13)
    np.testing.assert_allclose(bg[3:], [G[0, 0], G[0, 1], G[0, 2], G[1, 1], G[1, 2]], rtol=1e-12, atol=1e-14 * np.abs(G).max())
    # batched points
    P = np.array([p, p + 0.01])
    A = actuation_matrix(coils, P)
    assert A.shape == (2, 8, 3)
    np.testing.assert_allclose(A[0], Bbar, rtol=1e-15)


def test_linearization_with_saturating_core():
    coils = coil_array()
    coils[1] = coil(center=[0.1312, 0.4012, 1.2034], axis=[-0.6247, -0.6247, -0.4685],
                    core="ferrous", core_gain=3.0, saturation_current=2.0)
    p = np.array([0.0, 0.3, 0.97])
    currents = np.array([1.0, 3.0, -2.0])
    bg, J = actuation_linearization(coils, p, currents)

    def exact(i):
        B = total_field(coils, p, i)[0]
        G = total_gradient(coils, p, i)[0]
        return np.concatenate([B, [G[0, 0], G[0, 1], G[0, 2], G[1, 1], G[1, 2]]])

    np.testing.assert_allclose(bg, exact(currents), rtol=1e-12, atol=1e-15)
    h = 1e-4
    Jfd = np.stack([(exact(currents + h * e) - exact(currents - h * e)) / (2 * h) for e in np.eye(3)], axis=1)
    np.testing.assert_allclose(J, Jfd, rtol=1e-6, atol=1e-9 * np.abs(J).max())
    # at zero current the linearisation is the (small-signal) actuation matrix
    _, J0 = actuation_linearization(coils, p, np.zeros(3))
    np.testing.assert_allclose(J0, actuation_matrix(coils, p), rtol=1e-14)


@pytest.mark.parametrize(
    "kw, msg",
    [
        (dict(radius=0.0), "radius must be positive"),
        (dict(radius=-1.0), "radius must be positive"),
        (dict(turns=0), "turns must be positive"),
        (dict(axis=[0, 0, 0]), "axis must be a finite non-zero"),
        (dict(center=[np.nan, 0, 0]), "center must be a finite"),
        (dict(length=-0.1), "length must be >= 0"),
        (dict(core="steel"), "core must be one of"),
        (dict(model="fem"), "model must be one of"),
        (dict(core_gain=2.0), "must be 1 for an air core"),
        (dict(core="ferrous", core_gain=0.5), "must be >= 1 for a ferrous core"),
        (dict(saturation_current=1.0), "requires core='ferrous'"),
        (dict(core="ferrous", core_gain=2.0, saturation_current=0.0), "saturation_current must be positive"),
        (dict(n_layers=3), "requires length > 0"),
        (dict(length=0.1, n_layers=0), "n_layers must be a positive integer"),
    ],
)
def test_invalid_parameters_raise(kw, msg):
    with pytest.raises(ValueError, match=msg):
        coil(**kw)


def test_actuation_argument_errors():
    coils = coil_array()
    with pytest.raises(ValueError, match="at least one coil"):
        actuation_matrix([], [0, 0, 0])
    with pytest.raises(ValueError, match="currents must have shape"):
        total_field(coils, [0, 0, 0], [1.0, 2.0])
    with pytest.raises(ValueError, match="currents must be finite"):
        actuation_linearization(coils, [0, 0, 0], [1.0, np.nan, 0.0])
    with pytest.raises(ValueError, match="singular on the wire"):
        coils[0].field_per_ampere(coils[0].center + 0.05 * np.cross(coils[0].axis, [1.0, 0, 0]) / np.linalg.norm(np.cross(coils[0].axis, [1.0, 0, 0])))

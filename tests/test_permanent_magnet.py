"""Permanent magnet as a point dipole: m = B_r V / mu0 checked against magpylib's finite-size
magnets (exact for a sphere outside it; asymptotic for a cylinder)."""
import magpylib as magpy
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from magdrake.models.constants import MU0
from magdrake.models.dipole import dipole_field, dipole_field_gradient
from magdrake.models.permanent_magnet import (
    PermanentMagnet,
    cylinder_volume,
    moment_from_remanence,
    sphere_volume,
)

RNG = np.random.default_rng(5)
P0 = np.array([0.1, -0.05, 0.2])
AXIS = np.array([1.0, 2.0, -2.0]) / 3.0


def rel_err(a, b):
    return np.linalg.norm(a - b, axis=-1) / np.linalg.norm(b, axis=-1)


def test_uniform_sphere_external_field_is_exactly_its_dipole():
    br, r = 1.3, 0.01
    pm = PermanentMagnet.from_remanence(P0, br, sphere_volume(r), AXIS)
    sph = magpy.magnet.Sphere(polarization=br * AXIS, diameter=2 * r, position=P0)
    d = RNG.normal(size=(500, 3))
    pts = P0 + d / np.linalg.norm(d, axis=1)[:, None] * r * RNG.uniform(1.05, 30, (500, 1))
    # B = mu0 m / (4 pi r^3) (...) with m = B_r V / mu0: mu0 cancels, so no CODATA rescaling
    assert rel_err(pm.field(pts), sph.getB(pts)).max() < 1e-12


@pytest.mark.parametrize("aspect", [0.5, 1.0, 2.0])
def test_cylinder_far_field_tends_to_remanence_dipole(aspect):
    br, radius = 1.2, 0.005
    length = 2 * radius * aspect
    pm = PermanentMagnet.from_remanence(P0, br, cylinder_volume(radius, length), AXIS)
    rot = Rotation.align_vectors([AXIS], [[0.0, 0.0, 1.0]])[0]
    cyl = magpy.magnet.Cylinder(polarization=(0, 0, br), dimension=(2 * radius, length), position=P0, orientation=rot)
    size = max(2 * radius, length)
    d = RNG.normal(size=(200, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    errs = []
    for dist in (20 * size, 200 * size):
        errs.append(rel_err(pm.field(P0 + dist * d), cyl.getB(P0 + dist * d)).max())
    # leading correction is the octupole, O((size/distance)^2): 100x smaller at 10x distance
    assert errs[0] < 5e-3
    assert errs[1] < 5e-5
    assert errs[0] / errs[1] == pytest.approx(100, rel=0.05)


def test_constructors_and_methods():
    pm = PermanentMagnet.from_magnitude(P0, 350.0, 5 * AXIS)
    np.testing.assert_allclose(pm.moment, 350.0 * AXIS, rtol=1e-15)
    assert pm.magnitude == pytest.approx(350.0)
    pts = P0 + RNG.normal(scale=0.3, size=(10, 3))
    np.testing.assert_array_equal(pm.field(pts), dipole_field(pm.moment, P0, pts))
    np.testing.assert_array_equal(pm.gradient(pts), dipole_field_gradient(pm.moment, P0, pts))
    B, G = pm.field_and_gradient(pts)
    np.testing.assert_array_equal(B, pm.field(pts))
    np.testing.assert_array_equal(G, pm.gradient(pts))
    moved = pm.moved(position=[0, 0, 0], axis=[0, 0, -1])
    np.testing.assert_allclose(moved.moment, [0, 0, -350.0])
    np.testing.assert_array_equal(moved.position, [0, 0, 0])
    assert moment_from_remanence(1.0, 1e-6) == pytest.approx(1e-6 / MU0)
    assert cylinder_volume(0.01, 0.02) == pytest.approx(np.pi * 1e-4 * 0.02)
    assert sphere_volume(0.01) == pytest.approx(4 / 3 * np.pi * 1e-6)


def test_invalid_inputs():
    with pytest.raises(ValueError, match="axis must be a finite non-zero"):
        PermanentMagnet.from_magnitude(P0, 1.0, [0, 0, 0])
    with pytest.raises(ValueError, match="magnitude must be finite"):
        PermanentMagnet.from_magnitude(P0, np.nan, AXIS)
    with pytest.raises(ValueError, match="remanence must be positive"):
        PermanentMagnet.from_remanence(P0, -1.0, 1e-6, AXIS)
    with pytest.raises(ValueError, match="volume must be positive"):
        PermanentMagnet.from_remanence(P0, 1.0, 0.0, AXIS)
    with pytest.raises(ValueError, match="position must be a finite"):
        PermanentMagnet([np.nan, 0, 0], [0, 0, 1])
    with pytest.raises(ValueError, match="cylinder radius and length must be positive"):
        cylinder_volume(0.0, 1.0)
    with pytest.raises(ValueError, match="singular at the source"):
        PermanentMagnet(P0, AXIS).field(P0)

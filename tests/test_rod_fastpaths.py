"""The rod control's fast paths give the values of the general code they replace."""
import copy

import numpy as np

from magdrake.models.trajectory import PathTrajectory
from magdrake.systems.rod.directions import cross3
from magdrake.systems.rod.input_devices import _DeviceState
from magdrake.systems.rod.insertion_drive import _DriveState


def test_cross3_is_np_cross():
    rng = np.random.default_rng(0)
    for _ in range(2000):
        a, b = rng.normal(size=(2, 3)) * 10.0 ** rng.uniform(-8, 8, size=(2, 1))
        assert np.array_equal(cross3(a, b), np.cross(a, b))
    assert np.array_equal(cross3([1, 0, 0], [0, 1, 0]), [0.0, 0.0, 1.0])


def test_tangent_samples_equal_pointwise_tangents():
    """RodController samples the path tangents once on its arc-length grid: the same values as
    the per-tick ``tangent_at_arclength(s)`` it replaces."""
    rng = np.random.default_rng(1)
    path = PathTrajectory(np.cumsum(rng.normal(size=(10, 3)) * 0.05, axis=0), speed=0.01)
    s = np.linspace(0.0, path.total_length, 801)
    T = path.tangent_at_arclength(s)
    for k in range(0, len(s), 7):
        assert np.array_equal(T[k], path.tangent_at_arclength(s[k])[0])


def test_state_copies_are_independent():
    d = _DeviceState(np.arange(4.0), {"k": 1, "clicks": {"a": 2}})
    c = copy.deepcopy(d)
    assert c.command is not d.command and np.array_equal(c.command, d.command)
    assert c.memory == d.memory and c.memory["clicks"] is not d.memory["clicks"]
    e = copy.deepcopy(_DeviceState(np.zeros(4)))
    assert e.memory == {} and e.memory is not None
    s = _DriveState(0.1, 0.2, 0.5)
    assert copy.deepcopy(s) == s and copy.deepcopy(s) is not s


def test_orientation_error3_is_orientation_error():
    """The scalar single-pair form against models.pid.orientation_error (the same steps; equal
    to rounding, bitwise on the machines tried), including near-parallel, antiparallel and
    invalid input, which it hands to the general function."""
    import pytest

    from magdrake.models.pid import orientation_error
    from magdrake.systems.rod.directions import orientation_error3

    rng = np.random.default_rng(2)
    for k in range(5000):
        a, b = rng.normal(size=(2, 3)) * 10.0 ** rng.uniform(-3, 3, size=(2, 1))
        if k % 5 == 0:
            b = a + rng.normal(size=3) * 10.0 ** rng.uniform(-14, -4) * np.linalg.norm(a)
        if k % 97 == 0:
            b = -a
        e, f = orientation_error(a, b), orientation_error3(a, b)
        np.testing.assert_allclose(f, e, rtol=1e-14, atol=1e-300)
    np.testing.assert_allclose(orientation_error3([1, 0, 0], [0, 1, 0]), [0, 0, np.pi / 2], rtol=1e-15)
    with pytest.raises(ValueError):
        orientation_error3([0, 0, 0], [1, 0, 0])


def test_angle_deg_single_pair_matches_rows():
    from magdrake.systems.rod.directions import angle_deg

    rng = np.random.default_rng(4)
    A, B = rng.normal(size=(2, 500, 3))
    rows = angle_deg(A, B)
    one = np.array([angle_deg(a, b)[0] for a, b in zip(A, B)])
    np.testing.assert_allclose(one, rows, rtol=1e-14, atol=1e-12)
    np.testing.assert_allclose(angle_deg([1, 0, 0], [0, 1, 0]), [90.0], rtol=1e-15)
    assert angle_deg(np.array([1.0, 0, 0]), np.array([1.0, 0, 0])).shape == (1,)

"""Tests for magdrake.models.pid (vector PID, eqs. 26/31, and the unit-vector orientation error)."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from magdrake.models.pid import PID, orientation_error


def test_proportional_integral_derivative_terms():
    pid = PID(kp=[1.0, 2.0, 3.0], ki=0.5, kd=0.1)
    e = np.array([0.1, -0.2, 0.3])
    u = pid.update(e, 0.01)  # first sample: no derivative kick
    np.testing.assert_allclose(u, [1, 2, 3] * e + 0.5 * e * 0.01)
    for _ in range(9):
        u = pid.update(e, 0.01)
    np.testing.assert_allclose(pid.integral, 10 * 0.01 * e)
    np.testing.assert_allclose(u, [1, 2, 3] * e + 0.5 * 0.1 * e)
    # ramp error e = a t: derivative term kd * a (unfiltered)
    pid = PID(kp=0.0, kd=2.0)
    a = np.array([1.0, -2.0, 0.5])
    for k in range(5):
        u = pid.update(a * k * 0.1, 0.1)
    np.testing.assert_allclose(u, 2.0 * a, rtol=1e-12)
    # a supplied rate is used as is
    np.testing.assert_allclose(pid.update(np.zeros(3), 0.1, error_rate=[1.0, 0, 0]), [2.0, 0, 0])
    pid.reset()
    assert np.all(pid.integral == 0)
    np.testing.assert_allclose(pid.update(np.ones(3), 0.1), 0.0)  # no kick after reset


def test_derivative_filter_matches_first_order_lag():
    # ramp error: raw derivative = a from the 2nd sample on; the backward-Euler filter of
    # tau d' + d = raw gives d_k = a (1 - alpha^(k-1)), alpha = tau / (tau + dt)
    tau, dt, a = 0.05, 0.01, 3.0
    pid = PID(kp=0.0, kd=1.0, dim=1, derivative_tau=tau)
    alpha = tau / (tau + dt)
    out = [pid.update([a * k * dt], dt)[0] for k in range(40)]
    expected = [0.0] + [a * (1 - alpha**k) for k in range(1, 40)]
    np.testing.assert_allclose(out, expected, rtol=1e-12, atol=1e-15)
    # and it approaches the continuous lag a (1 - exp(-t/tau)) as dt -> 0
    dt2 = 1e-5
    pid = PID(kp=0.0, kd=1.0, dim=1, derivative_tau=tau)
    n = int(0.1 / dt2)
    for k in range(n + 1):
        d = pid.update([a * k * dt2], dt2)[0]
    assert d == pytest.approx(a * (1 - np.exp(-0.1 / tau)), rel=1e-3)


def test_derivative_on_measurement_has_no_setpoint_kick():
    pe = PID(kp=0.0, kd=1.0, derivative_on="error")
    pm = PID(kp=0.0, kd=1.0, derivative_on="measurement")
    y = np.zeros(3)
    for sp in (np.zeros(3), np.zeros(3), np.array([1.0, 0, 0])):  # setpoint step at the 3rd sample
        ue = pe.update(sp - y, 0.01)
        um = pm.update(sp - y, 0.01, measurement=y)
    np.testing.assert_allclose(ue, [100.0, 0, 0])
    np.testing.assert_allclose(um, 0.0)
    # moving measurement: -dy/dt
    np.testing.assert_allclose(pm.update(np.zeros(3), 0.01, measurement=[0.01, 0, 0]), [-1.0, 0, 0])
    with pytest.raises(ValueError, match="measurement"):
        pm.update(np.zeros(3), 0.01)


def test_output_clamp_and_anti_windup():
    # saturated from the start: conditional integration keeps the integral at zero
    pid = PID(kp=1.0, ki=10.0, output_limit=0.5)
    for _ in range(100):
        u = pid.update([2.0, 0.0, 0.0], 0.01)
    assert np.linalg.norm(u) == pytest.approx(0.5)
    assert pid.saturated and not pid.integrating
    np.testing.assert_array_equal(pid.integral, 0.0)
    # when the error reverses the output leaves saturation immediately (no wind-up to unwind)
    u = pid.update([-0.1, 0.0, 0.0], 0.01)
    assert u[0] < 0
    # without anti-windup the integral grows and the output stays stuck at +limit
    wind = PID(kp=1.0, ki=10.0, output_limit=0.5, conditional_integration=False)
    for _ in range(100):
        wind.update([2.0, 0.0, 0.0], 0.01)
    assert wind.update([-0.1, 0.0, 0.0], 0.01)[0] == pytest.approx(0.5)
    # norm clamp of the integral keeps its direction
    pid = PID(kp=0.0, ki=1.0, integral_limit=0.1)
    for _ in range(1000):
        pid.update([3.0, 4.0, 0.0], 0.01)
    np.testing.assert_allclose(pid.integral, [0.06, 0.08, 0.0])
    # per-axis clamp
    pid = PID(kp=0.0, ki=1.0, integral_limit=[0.1, 1.0, 1.0])
    for _ in range(100):
        pid.update([1.0, 1.0, 0.0], 0.01)
    np.testing.assert_allclose(pid.integral, [0.1, 1.0, 0.0])


def test_closed_loop_double_integrator_rejects_constant_disturbance():
    # m x'' = u + d; PID on e = x* - x with derivative from the measured velocity.
    # Steady state must be e = 0 (integral action); independent simulation by semi-implicit Euler.
    m, d, dt = 0.01, np.array([0.003, -0.002, 0.001]), 1e-3
    pid = PID(kp=0.4, ki=1.0, kd=0.05, integral_limit=1.0, output_limit=0.5)
    x, v = np.zeros(3), np.zeros(3)
    target = np.array([0.01, 0.02, -0.01])
    for _ in range(20000):
        u = pid.update(target - x, dt, error_rate=-v)
        v = v + dt * (u + d) / m
        x = x + dt * v
    np.testing.assert_allclose(x, target, atol=1e-6)
    np.testing.assert_allclose(pid.terms[1], -d, rtol=1e-3)  # the integral term cancels d


def test_validation():
    with pytest.raises(ValueError, match="kp"):
        PID(kp=[1.0, 2.0], dim=3)
    with pytest.raises(ValueError, match="inconsistent"):
        PID(kp=[1.0, 2.0], ki=[1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="dt"):
        PID(kp=1.0).update(np.zeros(3), 0.0)
    with pytest.raises(ValueError, match="error"):
        PID(kp=1.0).update(np.zeros(2), 0.1)
    with pytest.raises(ValueError, match="derivative_on"):
        PID(kp=1.0, derivative_on="setpoint")
    assert PID(kp=[1.0, 2.0]).dim == 2


# ---------------------------------------------------------------------------- orientation error

def _rotate(rotvec, v):
    return Rotation.from_rotvec(rotvec).apply(v)


def test_orientation_error_rotates_m_onto_target():
    rng = np.random.default_rng(0)
    m = rng.normal(size=(200, 3))
    md = rng.normal(size=(200, 3)) * 3.0
    e = orientation_error(m, md)
    mu = m / np.linalg.norm(m, axis=1, keepdims=True)
    mdu = md / np.linalg.norm(md, axis=1, keepdims=True)
    np.testing.assert_allclose(np.linalg.norm(e, axis=1), np.arccos(np.clip(np.sum(mu * mdu, 1), -1, 1)), atol=1e-7)
    np.testing.assert_allclose(np.sum(e * mu, 1), 0.0, atol=1e-12)  # axis normal to m and m*
    np.testing.assert_allclose(np.sum(e * mdu, 1), 0.0, atol=1e-12)
    np.testing.assert_allclose(_rotate(e, mu), mdu, atol=1e-12)
    # direction = unit(m x m*) (eq. 31)
    c = np.cross(mu, mdu)
    np.testing.assert_allclose(e / np.linalg.norm(e, axis=1, keepdims=True),
                               c / np.linalg.norm(c, axis=1, keepdims=True), atol=1e-10)
    # single vectors give a (3,) result
    assert orientation_error([1, 0, 0], [0, 1, 0]).shape == (3,)
    np.testing.assert_allclose(orientation_error([1, 0, 0], [0, 1, 0]), [0, 0, np.pi / 2])


@pytest.mark.parametrize("angle", [0.0, 1e-14, 1e-9, 1e-4, np.pi - 1e-4, np.pi - 1e-9, np.pi - 1e-13, np.pi])
def test_orientation_error_near_zero_and_pi(angle):
    m = np.array([0.3, -0.5, 0.8])
    m /= np.linalg.norm(m)
    axis = np.cross(m, [1.0, 0, 0])
    axis /= np.linalg.norm(axis)
    md = _rotate(angle * axis, m)
    e = orientation_error(m, md)
    assert np.all(np.isfinite(e))
    assert np.linalg.norm(e) == pytest.approx(angle, abs=1e-8)
    np.testing.assert_allclose(_rotate(e, m), md, atol=1e-8)
    assert abs(e @ m) < 1e-8


def test_orientation_error_antiparallel_uses_fallback_axis():
    e = orientation_error([0, 0, 1.0], [0, 0, -2.0], fallback_axis=[0, 1.0, 0.3])
    np.testing.assert_allclose(e, [0, np.pi, 0], atol=1e-15)
    e = orientation_error([0, 0, 1.0], [0, 0, -1.0])
    assert np.linalg.norm(e) == pytest.approx(np.pi) and abs(e[2]) < 1e-15
    with pytest.raises(ValueError, match="m_des"):
        orientation_error([1, 0, 0], [0, 0, 0])

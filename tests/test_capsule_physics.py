"""Physics validation of the capsule actuation loop (issue 3) against independent references.

Every expected value is computed here from a closed form, an ODE solved in the test, magpylib
or a conservation law -- never from magdrake:

1. Hover in a Maxwell gradient: I* = m g / (|m_r| k_g), k_g = (48/49) sqrt(3/7) mu0 N / R^2
   (textbook Maxwell constant); off balance, the vertical velocity follows the ODE
   m z'' = m_r dB_z/dz(z) - m g - c z' with the on-axis field of two loops
   B_z(z) = mu0 N I R^2 / (2 (R^2 + z^2)^(3/2)) (Jackson, Classical Electrodynamics, sec. 5.5).
2. Magnetic pendulum in a uniform field: I theta'' = -m B sin(theta), period
   T = 4 K(sin^2(theta0/2)) / omega0, omega0 = sqrt(m B / I) (small angle: 2 pi / omega0).
3. Dipole-dipole force and torque: f = -grad U, U = -m_r . B(p_r), tau = m_r x B, with B from
   magpylib's Dipole and grad U by central differences.
4. Energy: a free rigid body keeps its kinetic energy and angular momentum (exactly for a spin
   about a principal axis; a tumbling body drifts by the known first-order error of the
   discrete solver's explicit gyroscopic term); a magnetic pendulum keeps
   E = 1/2 m v^2 + 1/2 w.I w - m.B up to the bounded O(h omega) oscillation of a symplectic
   Euler step, with no secular drift.
5. Newton's third law for an arm-held magnet: the reaction on the magnet body is -f and
   tau_s = m_s x B_capsule(p_s), so that linear and angular momentum are conserved.

Discrete-solver facts used in the bounds (Drake's SAP step is semi-implicit (symplectic)
Euler, v+ = v + h M^-1 tau(q, v), q+ = q + h N(q) v+, with the applied forces and the
gyroscopic term evaluated explicitly at the start of the step):
  - harmonic oscillator: period shift -(omega h)^2 / 24, energy oscillation |dE|/E <= omega h / 2,
    conserved modified energy E + (h/2) tau.w (Hairer, Lubich, Wanner, Geometric Numerical
    Integration, 2nd ed., sec. IX.3);
  - explicit gyroscopic torque tau_g = -w x I w: KE gains (h^2/2) tau_g . I^-1 tau_g per step
    and |L|^2 gains h^2 |tau_g|^2 per step (expand the step; both vanish for a principal-axis spin).
"""
from __future__ import annotations

import textwrap

import magpylib
import numpy as np
import pandas as pd
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.math import SpatialVelocity
from pydrake.systems.analysis import Simulator
from scipy.constants import mu_0
from scipy.integrate import solve_ivp
from scipy.special import ellipk

from magdrake.builders import build_simulation, set_initial_conditions
from magdrake.runner import run_scenario
from magdrake.scenario_io import parse_scenario_text

G = 9.81                      # m/s^2, gravity magnitude used in the scenarios
CAPSULE_INERTIA = np.array([0.08e-6, 0.2e-6, 0.2e-6])  # kg m^2 (axisymmetric about body x)
CAPSULE_MASS = 5.16e-3        # kg
CAPSULE_MOMENT = 0.253        # A m^2


def _scenario(text: str, label: str):
    return parse_scenario_text(textwrap.dedent(text), label)


def _capsule_yaml(name="cap", *, mass=CAPSULE_MASS, moment=CAPSULE_MOMENT, axis=(1, 0, 0),
                  inertia=CAPSULE_INERTIA, rpy_deg=(0, 0, 0), position=(0, 0, 0), extra="") -> str:
    return (f"!CapsuleRobot {{name: {name}, mass: {float(mass)!r}, magnet_moment: {float(moment)!r}, "
            f"magnet_axis: {[float(a) for a in axis]}, inertia_diag: {[float(i) for i in inertia]}, "
            f"initial_pose: {{position: {[float(p) for p in position]}, rpy_deg: {[float(r) for r in rpy_deg]}}}"
            f"{', ' + extra if extra else ''}}}")


def _record(sim, duration, h, V0=None):
    """Step the diagram with our own Simulator and record the first robot's state after every step.

    Returns a dict of arrays: t (n+1,), p (n+1, 3), R (n+1, 3, 3), v, w (n+1, 3) world frame.
    """
    simulator = Simulator(sim.diagram)
    root = simulator.get_mutable_context()
    set_initial_conditions(sim, root)
    plant = sim.plant
    pc = plant.GetMyMutableContextFromRoot(root)
    body = next(iter(sim.robots.values())).body
    if V0 is not None:
        plant.SetFreeBodySpatialVelocity(pc, body, V0)
    simulator.Initialize()
    n = int(round(duration / h))
    t, p, R, v, w = [], [], [], [], []
    for k in range(n + 1):
        if k:
            simulator.AdvanceTo(k * h)
        X = plant.EvalBodyPoseInWorld(pc, body)
        V = plant.EvalBodySpatialVelocityInWorld(pc, body)
        t.append(root.get_time())
        p.append(X.translation())
        R.append(X.rotation().matrix())
        v.append(V.translational())
        w.append(V.rotational())
    return {k: np.array(a) for k, a in dict(t=t, p=p, R=R, v=v, w=w).items()}


def _kinetic_energy(rec, mass, inertia_diag):
    """1/2 m v^2 + 1/2 w . I_W w with I_W = R I_B R^T (rows of rec)."""
    IW = np.einsum("nij,j,nkj->nik", rec["R"], inertia_diag, rec["R"])
    rot = 0.5 * np.einsum("ni,nij,nj->n", rec["w"], IW, rec["w"])
    return 0.5 * mass * np.einsum("ni,ni->n", rec["v"], rec["v"]) + rot, IW


# =============================================================================================
# 1. Hover in a Maxwell gradient
# =============================================================================================
MAXWELL_R = 0.28   # m, z Maxwell pair radius
MAXWELL_N = 300    # turns per coil
HOVER_DRAG = 1e-3  # N s/m (time constant m / c = 5.2 s)


def _maxwell_constant(turns, radius):
    """Textbook centre gradient per ampere of a Maxwell pair: (48/49) sqrt(3/7) mu0 N / R^2."""
    return 48.0 / 49.0 * np.sqrt(3.0 / 7.0) * mu_0 * turns / radius**2


def _maxwell_on_axis_gradient(z, current, turns=MAXWELL_N, radius=MAXWELL_R):
    """dB_z/dz on the axis of two loops at z = +-sqrt(3)/2 R carrying +-I (closed form)."""
    d = np.sqrt(3.0) / 2.0 * radius
    c = mu_0 * turns * current * radius**2 / 2.0
    u1, u2 = z - d, z + d
    return c * (-3.0 * u1 * (radius**2 + u1**2) ** -2.5 + 3.0 * u2 * (radius**2 + u2**2) ** -2.5)


def _hover_scenario(current, duration):
    return _scenario(f"""
        name: maxwell_hover
        simulation: {{duration: {duration}, log_rate: 1000, gravity: [0, 0, {-G}]}}
        plant_config: {{time_step: 0.001}}
        robots:
        - {_capsule_yaml(axis=(0, 0, 1), extra=f"drag_linear: {HOVER_DRAG}")}
        actuators:
        - !HelmholtzMaxwellCoils
          name: hm
          helmholtz_radii: [0.375, 0.265, 0.170]
          maxwell_radii: [0.56, 0.385, {MAXWELL_R}]
          helmholtz_turns: [300, 300, 300]
          maxwell_turns: [300, 300, {MAXWELL_N}]
          current_limit: 200.0
          currents: [0, 0, 0, 0, 0, {float(current)!r}]
        """, "maxwell_hover")


def _hover_current():
    return CAPSULE_MASS * G / (CAPSULE_MOMENT * _maxwell_constant(MAXWELL_N, MAXWELL_R))


def test_maxwell_hover_current_balances_weight(tmp_path):
    I_star = _hover_current()
    assert 60.0 < I_star < 70.0  # 64.9 A for this pair (sanity of the test's own numbers)
    m = run_scenario(_hover_scenario(I_star, 1.0), tmp_path)
    assert m["status"] == "ok", m["message"]
    df = pd.read_csv(tmp_path / "timeseries.csv")
    assert df["time_s"].iloc[-1] == pytest.approx(1.0)
    weight = CAPSULE_MASS * G
    # At the centre the exact pair's gradient is the textbook constant: f_z = m g.
    assert df["cap.force_z_N"].iloc[0] == pytest.approx(weight, rel=1e-6)
    assert abs(df["cap.force_x_N"].iloc[0]) < 1e-12 and abs(df["cap.force_y_N"].iloc[0]) < 1e-12
    # Released at rest it stays put.  A relative force error eps would move it eps g t^2 / 2
    # (4.9 eps m at 1 s): |z| < 1e-5 m bounds eps to ~2e-6 (free fall: 4.9 m).
    assert np.abs(df["cap.z_m"]).max() < 1e-5
    assert np.abs(df["cap.vz_mps"]).max() < 2e-5
    assert np.abs(df[["cap.x_m", "cap.y_m"]].to_numpy()).max() < 1e-9
    assert df["cap.heading_z"].min() > 1 - 1e-12  # the moment stays vertical (B || m on the axis)


@pytest.mark.parametrize("factor", [1.1, 0.9])
def test_maxwell_off_balance_acceleration_matches_ode(tmp_path, factor):
    I = factor * _hover_current()
    duration = 0.2
    m = run_scenario(_hover_scenario(I, duration), tmp_path)
    assert m["status"] == "ok", m["message"]
    df = pd.read_csv(tmp_path / "timeseries.csv")
    t, vz = df["time_s"].to_numpy(), df["cap.vz_mps"].to_numpy()

    # Independent reference: the on-axis ODE with the closed-form loop gradient and linear drag.
    def rhs(_, y):
        z, v = y
        f = CAPSULE_MOMENT * _maxwell_on_axis_gradient(z, I) - CAPSULE_MASS * G - HOVER_DRAG * v
        return [v, f / CAPSULE_MASS]

    ref = solve_ivp(rhs, (0.0, duration), [0.0, 0.0], method="DOP853", rtol=1e-11, atol=1e-14, dense_output=True)
    z_ref, v_ref = ref.sol(t)
    # Sign: up at 1.1 I*, down at 0.9 I*.
    assert np.sign(vz[-1]) == np.sign(factor - 1.0) and np.sign(df["cap.z_m"].iloc[-1]) == np.sign(factor - 1.0)
    # Short-window mean acceleration vs (f_mag - m g) / m = (factor - 1) g at the centre, with
    # the drag's share of a uniform push: v(t) = a tau (1 - exp(-t/tau)), tau = m / c.
    k = np.searchsorted(t, 0.05 - 1e-9)
    a_meas = (vz[k] - vz[0]) / (t[k] - t[0])
    tau = CAPSULE_MASS / HOVER_DRAG
    assert a_meas == pytest.approx((factor - 1.0) * G * tau * (1 - np.exp(-t[k] / tau)) / t[k], rel=1e-3)
    # Velocity history vs the ODE (the explicit first-order step errs by ~h/(2 tau) ~ 1e-4).
    assert np.abs(vz - v_ref).max() < 1e-3 * np.abs(v_ref).max()
    assert np.abs(df["cap.z_m"].to_numpy() - z_ref).max() < 1e-2 * np.abs(z_ref).max()


# =============================================================================================
# 2. Small oscillations about a uniform field
# =============================================================================================
FIELD_CONSTANT = 8.9e-4  # T/A (Helmholtz x pair, paper Table III)
PENDULUM_CURRENT = 5.0   # A  -> B = 4.45 mT, omega0 = 75 rad/s, T0 = 84 ms


def _pendulum_scenario(amplitude_deg, duration, time_step=1e-3, log_rate=1000.0, current=PENDULUM_CURRENT):
    k = FIELD_CONSTANT
    return _scenario(f"""
        name: pendulum
        simulation: {{duration: {float(duration)!r}, log_rate: {log_rate}, gravity: [0, 0, 0]}}
        plant_config: {{time_step: {time_step}}}
        environment: {{anatomy: none}}
        robots:
        - {_capsule_yaml(rpy_deg=(0, 0, amplitude_deg))}
        actuators:
        - !HelmholtzMaxwellCoils
          name: hm
          helmholtz_constants: [{k}, {k}, {k}]
          maxwell_constants: [0.01, 0.01, 0.01]
          ideal_pairs: true
          currents: [{float(current)!r}, 0, 0, 0, 0, 0]
        """, "pendulum")


def _pendulum_omega0(current=PENDULUM_CURRENT):
    """omega0 = sqrt(m B / I_zz) with B = k_b I (the field constant we give)."""
    return np.sqrt(CAPSULE_MOMENT * FIELD_CONSTANT * current / CAPSULE_INERTIA[2])


def _zero_crossing_period(t, y):
    """Twice the mean spacing of the (linearly interpolated) sign changes of y(t)."""
    i = np.flatnonzero(np.sign(y[:-1]) * np.sign(y[1:]) < 0)
    tc = t[i] - y[i] * (t[i + 1] - t[i]) / (y[i + 1] - y[i])
    return 2.0 * np.mean(np.diff(tc)), len(tc)


@pytest.mark.parametrize("amplitude_deg", [3.0, 20.0])
def test_pendulum_period_in_uniform_field(tmp_path, amplitude_deg):
    w0 = _pendulum_omega0()
    T0 = 2 * np.pi / w0
    m = run_scenario(_pendulum_scenario(amplitude_deg, 10.2 * T0), tmp_path)
    assert m["status"] == "ok", m["message"]
    df = pd.read_csv(tmp_path / "timeseries.csv")
    # B at the capsule is the constant we gave (independent of the coil model).
    assert df["cap.field_x_T"].iloc[0] == pytest.approx(FIELD_CONSTANT * PENDULUM_CURRENT, rel=1e-9)
    # Planar motion: heading in the x-y plane, the capsule does not translate.
    assert np.abs(df["cap.heading_z"]).max() < 1e-9 and np.abs(df["cap.x_m"]).max() < 1e-9
    T, n = _zero_crossing_period(df["time_s"].to_numpy(), df["cap.heading_y"].to_numpy())
    assert n >= 19
    T_exact = 4.0 * ellipk(np.sin(np.radians(amplitude_deg) / 2) ** 2) / w0  # nonlinear pendulum
    # Brief's criterion: < 0.5 % against the small-angle period at 3 deg; at 20 deg the
    # amplitude shift (+0.76 %) is resolved, so compare with the exact period there.
    if amplitude_deg < 5:
        assert abs(T / T0 - 1) < 5e-3
    else:
        assert abs(T / T0 - 1) > 5e-3
    assert abs(T / T_exact - 1) < 5e-3
    # Tighter: the remaining error is the symplectic-Euler period shift -(w0 h)^2/24 = -2.3e-4.
    assert abs(T / T_exact - 1) < 1e-3


# =============================================================================================
# 3. Dipole-dipole force and torque vs magpylib
# =============================================================================================
SOURCES = [((0.0, 0.0, 0.12), (0.0, 0.0, 3.0)), ((0.09, -0.05, 0.0), (1.0, 2.0, -0.5))]


def _magpylib_field(dipoles, points):
    pts = np.atleast_2d(np.asarray(points, float))
    return sum(np.asarray(d.getB(pts)).reshape(-1, 3) for d in dipoles)


def _fd_force(dipoles, moment, point, step):
    """f = -grad U, U = -m . B(p): central differences of m . B_magpylib."""
    p = np.asarray(point, float)
    pts = np.concatenate([p + s * step * e for e in np.eye(3) for s in (1.0, -1.0)]).reshape(6, 3)
    mb = _magpylib_field(dipoles, pts) @ moment
    return (mb[0::2] - mb[1::2]) / (2 * step)


def test_dipole_dipole_force_and_torque_vs_magpylib(tmp_path):
    actuators = ", ".join(
        f"!FixedPermanentMagnet {{name: pm{i}, position: {list(p)}, moment: {list(m)}}}"
        for i, (p, m) in enumerate(SOURCES))
    s = _scenario(f"""
        name: dipoles
        simulation: {{duration: 0.01, gravity: [0, 0, 0]}}
        robots:
        - {_capsule_yaml()}
        actuators: [{actuators}]
        """, "dipoles")
    sim = build_simulation(s, tmp_path)
    ctx = sim.diagram.CreateDefaultContext()
    set_initial_conditions(sim, ctx)
    pc = sim.plant.GetMyMutableContextFromRoot(ctx)
    wc = sim.wrench.GetMyContextFromRoot(ctx)
    cap = sim.robots["cap"]
    dipoles = [magpylib.misc.Dipole(position=p, moment=m) for p, m in SOURCES]
    poses = [((0.0, 0.0, 0.0), (0, 0, 0)), ((0.02, 0.03, 0.05), (10, 20, 30)),
             ((-0.04, 0.01, -0.03), (-50, 5, 120)), ((0.05, -0.02, 0.04), (90, -60, 15))]
    worst = {"B": 0.0, "f": 0.0, "tau": 0.0}
    for pos, rpy in poses:
        X = RigidTransform(RollPitchYaw(np.radians(rpy)), np.asarray(pos, float))
        sim.plant.SetFreeBodyPose(pc, cap.body, X)
        m_W = X.rotation().matrix() @ cap.moment_B
        B_ref = _magpylib_field(dipoles, pos)[0]
        f_ref = _fd_force(dipoles, m_W, pos, step=1e-5)
        tau_ref = np.cross(m_W, B_ref)
        B = sim.wrench.GetOutputPort("magnet_field").Eval(wc)
        f = sim.wrench.GetOutputPort("magnet_force").Eval(wc)
        tau = sim.wrench.GetOutputPort("magnet_torque").Eval(wc)
        worst["B"] = max(worst["B"], np.linalg.norm(B - B_ref) / np.linalg.norm(B_ref))
        worst["f"] = max(worst["f"], np.linalg.norm(f - f_ref) / np.linalg.norm(f_ref))
        worst["tau"] = max(worst["tau"], np.linalg.norm(tau - tau_ref) / np.linalg.norm(tau_ref))
        # The wrench applied to the plant is the logged one, at the capsule's centre of mass.
        (F,) = [F for F in sim.wrench.GetOutputPort("spatial_forces").Eval(wc) if F.body_index == cap.body.index()]
        np.testing.assert_array_equal(F.p_BoBq_B, np.zeros(3))
        np.testing.assert_allclose(F.F_Bq_W.translational(), f, rtol=0, atol=1e-15)
        np.testing.assert_allclose(F.F_Bq_W.rotational(), tau, rtol=0, atol=1e-15)
    assert worst["B"] < 1e-9, worst
    assert worst["f"] < 1e-6, worst  # central-difference truncation ~(step/r)^2 ~ 1e-8
    assert worst["tau"] < 1e-9, worst


# =============================================================================================
# 4. Energy
# =============================================================================================
def _free_capsule_sim(tmp_path, rpy_deg, h):
    s = _scenario(f"""
        name: free_body
        simulation: {{duration: 2.0, log_rate: 10, gravity: [0, 0, 0]}}
        plant_config: {{time_step: {h}}}
        environment: {{anatomy: none}}
        robots:
        - {_capsule_yaml(rpy_deg=rpy_deg)}
        """, "free_body")
    return build_simulation(s, tmp_path)


def test_free_capsule_principal_spin_conserves_energy_exactly(tmp_path):
    h = 1e-3
    sim = _free_capsule_sim(tmp_path, (10, 20, 30), h)
    R0 = RollPitchYaw(np.radians([10, 20, 30])).ToRotationMatrix().matrix()
    w0 = 6.0 * R0[:, 2]  # spin about the body z principal axis: no gyroscopic torque
    v0 = np.array([0.01, -0.02, 0.005])
    rec = _record(sim, 2.0, h, SpatialVelocity(w0, v0))
    np.testing.assert_allclose(rec["w"][0], w0, atol=1e-15)
    KE, IW = _kinetic_energy(rec, CAPSULE_MASS, CAPSULE_INERTIA)
    L = np.einsum("nij,nj->ni", IW, rec["w"])
    assert np.abs(KE / KE[0] - 1).max() < 1e-9
    assert np.abs(L - L[0]).max() < 1e-9 * np.linalg.norm(L[0])
    assert np.abs(rec["v"] - v0).max() < 1e-15
    np.testing.assert_allclose(rec["p"][-1], v0 * 2.0, rtol=1e-9)


@pytest.mark.parametrize("w0_world, rpy_deg", [((3.0, 2.0, -1.0), (10, 20, 30)), ((8.0, -3.0, 4.0), (40, -20, 70))])
def test_free_capsule_tumbling_energy_drift_is_the_first_order_step_error(tmp_path, w0_world, rpy_deg):
    h = 1e-3
    duration = 2.0
    sim = _free_capsule_sim(tmp_path, rpy_deg, h)
    w0 = np.asarray(w0_world, float)
    v0 = np.array([0.01, -0.02, 0.005])
    rec = _record(sim, duration, h, SpatialVelocity(w0, v0))
    KE, IW = _kinetic_energy(rec, CAPSULE_MASS, CAPSULE_INERTIA)
    L = np.einsum("nij,nj->ni", IW, rec["w"])
    # Torque-free motion of an axisymmetric body keeps |tau_g| and tau_g . I^-1 tau_g constant,
    # so the explicit step's drift is linear in t with a rate fixed by the initial state.
    R0 = RollPitchYaw(np.radians(rpy_deg)).ToRotationMatrix().matrix()
    wB = R0.T @ w0
    tau_g = -np.cross(wB, CAPSULE_INERTIA * wB)
    dKE_pred = 0.5 * h * (tau_g @ (tau_g / CAPSULE_INERTIA)) * rec["t"]
    dL_pred = np.sqrt(np.linalg.norm(L[0]) ** 2 + h * (tau_g @ tau_g) * rec["t"]) - np.linalg.norm(L[0])
    dKE = KE - KE[0]
    dL = np.linalg.norm(L, axis=1) - np.linalg.norm(L[0])
    assert np.all(dKE >= -1e-15 * KE[0])  # monotone: the step only ever adds energy
    assert dKE[-1] == pytest.approx(dKE_pred[-1], rel=0.02)
    assert np.abs(dKE - dKE_pred).max() < 0.02 * dKE_pred[-1]
    assert dL[-1] == pytest.approx(dL_pred[-1], rel=0.02)
    # And the drift is small: O(h) -- 7e-5 and 1e-3 of KE over 2 s at h = 1 ms.
    assert dKE[-1] / KE[0] < 2e-3
    # Momentum direction: also an O(h t) error (< 0.1 deg here).
    cosang = (L @ L[0]) / (np.linalg.norm(L, axis=1) * np.linalg.norm(L[0]))
    assert np.degrees(np.arccos(np.clip(cosang, -1, 1))).max() < 0.1
    assert np.abs(rec["v"] - v0).max() < 1e-15


@pytest.mark.parametrize("current", [
    PENDULUM_CURRENT,                                 # omega0 = 75 rad/s: (omega0 h)/2 = 3.75 %
    pytest.param(0.2, marks=pytest.mark.slow),        # omega0 = 15 rad/s: 0.75 % (~15 s wall)
])
def test_pendulum_total_energy_bounded_without_drift(tmp_path, current):
    h = 1e-3
    w0 = _pendulum_omega0(current)
    T0 = 2 * np.pi / w0
    amp = 20.0
    periods = 20
    sim = build_simulation(_pendulum_scenario(amp, periods * T0, h, log_rate=10.0, current=current), tmp_path)
    # A slow drift (4 mm over the run) keeps the capsule in the central region of the pair.
    v0 = np.array([0.8, -0.6, 0.4]) * 4e-3 / (periods * T0)
    rec = _record(sim, periods * T0, h, SpatialVelocity(np.zeros(3), v0))
    B = np.array([FIELD_CONSTANT * current, 0.0, 0.0])
    m_W = np.einsum("nij,j->ni", rec["R"], sim.robots["cap"].moment_B)
    KE, _ = _kinetic_energy(rec, CAPSULE_MASS, CAPSULE_INERTIA)
    E = KE - m_W @ B
    E_osc = CAPSULE_MOMENT * B[0] * (1 - np.cos(np.radians(amp)))  # swing energy
    dE = np.abs(E - E[0]).max() / E_osc
    # Symplectic Euler: bounded oscillation of amplitude (omega0 h)/2 (no growth)...
    assert dE < 1.1 * 0.5 * w0 * h
    # ...and the modified energy E + (h/2) tau.w is conserved to O(h^2): no secular drift over
    # 20 periods (a drift of 1 % of E_osc would show 100 times above this bound).
    tau = np.cross(m_W, B)
    E_mod = E + 0.5 * h * np.einsum("ni,ni->n", tau, rec["w"])
    assert np.abs(E_mod - E_mod[0]).max() < 1e-4 * E_osc
    # The swing keeps its amplitude: the last period reaches the release angle again.
    k = int(round(T0 / h))
    ang = np.degrees(np.arctan2(m_W[:, 1], m_W[:, 0]))
    assert np.abs(ang[-k:]).max() == pytest.approx(amp, abs=0.2)


# =============================================================================================
# 5. Newton's third law for the arm-held magnet
# =============================================================================================
ARM_MOMENT = 20.0  # A m^2


def test_arm_magnet_reaction_conserves_momentum(tmp_path):
    s = _scenario(f"""
        name: arm_reaction
        simulation: {{duration: 0.01, gravity: [0, 0, {-G}]}}
        plant_config: {{time_step: 0.002}}
        robots:
        - {_capsule_yaml(name="capsule", mass=0.0086, moment=0.13)}
        actuators:
        - !RobotArmMagnet
          name: arm
          base_pose: {{position: [0.66, 0.109, -0.03], rpy_deg: [0, 0, 0]}}
          initial_joints_deg: [0, -60, 100, -130, -90, 0]
          magnet_moment: {ARM_MOMENT}
          magnet_offset: 0.03
          tool_axis: [0, 0, 1]
          moment_axis: [1, 0, 0]
          magnet_diameter: 0.03
          magnet_length: 0.03
        """, "arm_reaction")
    sim = build_simulation(s, tmp_path)
    ctx = sim.diagram.CreateDefaultContext()
    set_initial_conditions(sim, ctx)
    pc = sim.plant.GetMyMutableContextFromRoot(ctx)
    wc = sim.wrench.GetMyContextFromRoot(ctx)
    arm, cap = sim.arms["arm"], sim.robots["capsule"]
    X_WM = arm.magnet_pose(pc)
    p_s = X_WM.translation()
    m_s = X_WM.rotation().matrix() @ np.array([0.0, 0.0, ARM_MOMENT])  # frame M: z = moment axis
    source = [magpylib.misc.Dipole(position=p_s, moment=m_s)]
    offsets = [((0.02, 0.01, -0.09), (17, 11, 6)), ((0.0, 0.0, -0.07), (0, 0, 0)),
               ((-0.05, 0.04, -0.06), (0, 70, -40)), ((0.06, -0.03, -0.1), (120, 30, 200))]
    worst = {"newton3": 0.0, "ang_mom": 0.0, "f_src": 0.0, "tau_src": 0.0, "f_cap": 0.0}
    for dp, rpy in offsets:
        X = RigidTransform(RollPitchYaw(np.radians(rpy)), p_s + np.asarray(dp))
        sim.plant.SetFreeBodyPose(pc, cap.body, X)
        p_c = X.translation()
        m_c = X.rotation().matrix() @ cap.moment_B
        forces = sim.wrench.GetOutputPort("spatial_forces").Eval(wc)
        (Fc,) = [F for F in forces if F.body_index == cap.body.index()]
        (Fm,) = [F for F in forces if F.body_index == arm.magnet_body.index()]
        X_WB = sim.plant.EvalBodyPoseInWorld(pc, arm.magnet_body)
        q_m = X_WB @ Fm.p_BoBq_B  # application point of the reaction (world)
        q_c = sim.plant.EvalBodyPoseInWorld(pc, cap.body) @ Fc.p_BoBq_B
        f_c, t_c = Fc.F_Bq_W.translational(), Fc.F_Bq_W.rotational()
        f_m, t_m = Fm.F_Bq_W.translational(), Fm.F_Bq_W.rotational()
        fs = np.linalg.norm(f_c)
        worst["newton3"] = max(worst["newton3"], np.linalg.norm(f_c + f_m) / fs)
        # Total moment about the world origin vanishes (angular momentum conservation).
        total = t_c + np.cross(q_c, f_c) + t_m + np.cross(q_m, f_m)
        scale = np.linalg.norm(t_c) + np.linalg.norm(np.cross(q_c, f_c))
        worst["ang_mom"] = max(worst["ang_mom"], np.linalg.norm(total) / scale)
        # Independent reaction: the force and torque on the source dipole in the capsule's field.
        cap_dipole = [magpylib.misc.Dipole(position=p_c, moment=m_c)]
        f_src = _fd_force(cap_dipole, m_s, p_s, step=1e-5)
        tau_src = np.cross(m_s, _magpylib_field(cap_dipole, p_s)[0])
        # Reaction expressed about the magnet centre (where the source dipole sits).
        t_m_centre = t_m + np.cross(q_m - p_s, f_m)
        worst["f_src"] = max(worst["f_src"], np.linalg.norm(f_m - f_src) / np.linalg.norm(f_src))
        worst["tau_src"] = max(worst["tau_src"], np.linalg.norm(t_m_centre - tau_src) / np.linalg.norm(tau_src))
        # And the capsule side, with the arm magnet's world moment.
        f_cap = _fd_force(source, m_c, p_c, step=1e-5)
        worst["f_cap"] = max(worst["f_cap"], np.linalg.norm(f_c - f_cap) / np.linalg.norm(f_cap))
    assert worst["newton3"] < 1e-12, worst
    assert worst["ang_mom"] < 1e-10, worst
    assert worst["f_src"] < 1e-6, worst
    assert worst["tau_src"] < 1e-9, worst
    assert worst["f_cap"] < 1e-6, worst

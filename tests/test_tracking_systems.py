"""Drake tracking layer: ``MagneticSensorArray`` and the ``DipoleEkfEstimator`` /
``DipoleLmEstimator`` LeafSystems in a diagram with a MultibodyPlant.

Independent references: the true pose comes from the plant (a free magnet body, no gravity, moving
with a constant spatial velocity, read through ``RobotPoses``) and is checked against the closed
form ``p0 + v t``; readings are checked against magpylib (``Dipole`` for the robot magnet,
``Circle`` for a coil); accuracy is compared with the Cramer-Rao bound ``magnet_crlb`` evaluated
along the true path; consistency with chi-square quantiles.
"""
import types

import magpylib as magpy
import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.math import SpatialVelocity
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import SpatialInertia, UnitInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource
from scipy.spatial.transform import Rotation

from magdrake.builders.field_sources import CoilSetSource
from magdrake.analysis.crlb import magnet_crlb
from magdrake.models.electromagnet import Electromagnet
from magdrake.models.tracking import SensorArray, dipole_prior, grid_positions
from magdrake.systems.estimators import DipoleEkfEstimator, DipoleLmEstimator
from magdrake.systems.events import gather_events
from magdrake.systems.magnetic_wrench import RobotMagnet, SourceBinding
from magdrake.systems.robot_pose import RobotPoses
from magdrake.systems.sensor_array import MagneticSensorArray

MAG = 0.1                       # A m^2
SIGMA = 13e-9                   # T, the paper's sensor noise
RATE = 1000.0                   # Hz
D0 = np.array([0.2, 0.3, 0.9]) / np.linalg.norm([0.2, 0.3, 0.9])
P0 = np.array([-0.02, -0.01, 0.10])
V = np.array([0.10, 0.05, 0.0])      # m/s
W = np.array([0.5, 0.0, 1.0])        # rad/s (sphere inertia: torque-free rotation is steady)
COIL_CENTER = np.array([0.25, 0.0, 0.05])


def make_coil_source():
    coil = Electromagnet(center=COIL_CENTER, axis=[1.0, 0.0, 0.0], radius=0.02, turns=200, model="loop")
    return CoilSetSource("coils", [coil], limits=[35.0], input_names=["c0"])


def build(*, array, omega=W, velocity=V, coil_current=None, estimators=("ekf", "lm"),
          subtract=True, prior_offset=(0.005, -0.004, 0.003), prior_std=0.01, events=True,
          lm_kwargs=None, ekf_kwargs=None):
    """Diagram: plant (free magnet) -> sensor array -> estimators; RobotPoses for the truth."""
    b = DiagramBuilder()
    plant = b.AddSystem(MultibodyPlant(0.0))
    body = plant.AddRigidBody("magnet", SpatialInertia(0.01, np.zeros(3), UnitInertia.SolidSphere(0.005)))
    plant.mutable_gravity_field().set_gravity_vector(np.zeros(3))
    plant.Finalize()
    sources = []
    if coil_current is not None:
        sources = [SourceBinding(make_coil_source())]
    sa = b.AddSystem(MagneticSensorArray(array, [RobotMagnet("m", body.index(), MAG * D0)], sources))
    b.Connect(plant.get_body_poses_output_port(), sa.GetInputPort("body_poses"))
    if coil_current is not None:
        cur = b.AddSystem(ConstantVectorSource([coil_current]))
        b.Connect(cur.get_output_port(0), sa.GetInputPort("coils_command"))
    rp = b.AddSystem(RobotPoses([types.SimpleNamespace(body=body, moment_B=MAG * D0, p_BM=np.zeros(3))]))
    b.Connect(plant.get_body_poses_output_port(), rp.get_input_port(0))
    start_p = P0 + np.asarray(prior_offset)
    start_d = D0 + np.array([0.1, 0.0, 0.0])
    est = {}
    if "ekf" in estimators:
        x0, Pc = dipole_prior(start_p, start_d, position_std=prior_std, velocity_std=0.2, direction_std=0.2)
        kw = dict(sigma_a=1.0, sigma_omega=2.0, events=events, noise_std=SIGMA)
        kw.update(ekf_kwargs or {})
        est["ekf"] = b.AddSystem(DipoleEkfEstimator(sa, MAG, x0, Pc, **kw))
    if "lm" in estimators:
        kw = dict(initial_position=start_p, initial_direction=start_d, events=events, noise_std=SIGMA)
        kw.update(lm_kwargs or {})
        est["lm"] = b.AddSystem(DipoleLmEstimator(sa, MAG, **kw))
    for e in est.values():
        b.Connect(sa.GetOutputPort("readings"), e.GetInputPort("readings"))
        b.Connect(sa.GetOutputPort("valid"), e.GetInputPort("valid"))
        if subtract:
            b.Connect(sa.GetOutputPort("actuator_field"), e.GetInputPort("background"))
    diagram = b.Build()
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    pc = plant.GetMyMutableContextFromRoot(ctx)
    plant.SetFreeBodyPose(pc, body, RigidTransform(P0))
    plant.SetFreeBodySpatialVelocity(pc, body, SpatialVelocity(np.asarray(omega, float), np.asarray(velocity, float)))
    sim.Initialize()
    return types.SimpleNamespace(sim=sim, ctx=ctx, plant=plant, body=body, sa=sa, rp=rp, est=est)


def events_of(s):
    """The estimators' events of the run in ``s`` (Context state)."""
    return gather_events(s.sim.get_system(), s.ctx)


def out(system, port, ctx):
    return np.array(system.GetOutputPort(port).Eval(system.GetMyContextFromRoot(ctx)))


def run(s, n_samples, after_each=None):
    """Advance sample by sample; collect truth and every estimator's outputs just after each update."""
    T = 1.0 / RATE
    log = {"true": [], "t": [], "valid": []}
    for name in s.est:
        log[name] = []
        log[name + "_nis"] = []
    for k in range(n_samples):
        s.sim.AdvanceTo(k * T + 2e-7)   # sensor at k T, estimators at k T + 1e-7
        log["t"].append(s.ctx.get_time())
        log["true"].append(out(s.rp, "poses", s.ctx))
        log["valid"].append(out(s.sa, "valid", s.ctx))
        for name, e in s.est.items():
            log[name].append(out(e, "poses", s.ctx))
            log[name + "_nis"].append(out(e, "nis", s.ctx))
        if after_each is not None:
            after_each(k, s)
    return {k: np.array(v) for k, v in log.items()}


def position_errors(log, name):
    return np.linalg.norm(log[name][:, :3] - log["true"][:, :3], axis=1)


def angle_errors_deg(log, name):
    c = np.clip(np.sum(log[name][:, 3:] * log["true"][:, 3:], axis=1), -1.0, 1.0)
    return np.degrees(np.arccos(c))


def crlb_along(log, array, mask=None):
    r = magnet_crlb(log["true"][:, :3], log["true"][:, 3:], MAG, array.positions, SIGMA,
                    sensor_orientations=array.orientations, mask=mask)
    return np.sqrt(np.mean(r.position_rms**2)), np.sqrt(np.mean(r.orientation_rms_deg**2))


# ------------------------------------------------------------------------------------------ ports
def test_port_contract():
    arr = SensorArray.planar_grid(4, 4, 0.1, noise_std=SIGMA, sample_rate=RATE, seed=0)
    sa = MagneticSensorArray(arr, [RobotMagnet("m", 1, MAG * D0)], [SourceBinding(make_coil_source())])
    assert [sa.get_input_port(i).get_name() for i in range(sa.num_input_ports())] == ["body_poses", "coils_command"]
    assert sa.GetInputPort("coils_command").size() == 1
    assert {sa.get_output_port(i).get_name(): sa.get_output_port(i).size() for i in range(sa.num_output_ports())} == {
        "readings": 48, "valid": 16, "actuator_field": 48, "true_field": 48, "sampled_pose": 6}
    x0, P = dipole_prior(P0, D0, position_std=0.01, velocity_std=0.1, direction_std=0.1)
    systems = [DipoleEkfEstimator(sa, MAG, x0, P, sigma_a=1.0, sigma_omega=1.0),
               DipoleLmEstimator(arr, MAG, initial_position=P0, initial_direction=D0)]
    for e in systems:
        assert {e.get_input_port(i).get_name(): e.get_input_port(i).size() for i in range(e.num_input_ports())} == {
            "readings": 48, "valid": 16, "background": 48}
        assert {e.get_output_port(i).get_name(): e.get_output_port(i).size() for i in range(e.num_output_ports())} == {
            "poses": 6, "covariance": 25, "pose_covariance": 36, "nis": 2}
        assert e.period == pytest.approx(1e-3) and 0 < e.offset < 1e-5
    with pytest.raises(ValueError, match="initial_position"):
        DipoleLmEstimator(arr, MAG)
    with pytest.raises(ValueError, match="noise_std"):
        DipoleEkfEstimator(SensorArray.planar_grid(4, 4, 0.1), MAG, x0, P, sigma_a=1.0, sigma_omega=1.0)
    with pytest.raises(ValueError, match="source_name"):
        sa.get_command_input_port("nope")


# --------------------------------------------------------------------------------------- readings
def test_readings_match_magpylib_and_are_held():
    rng = np.random.default_rng(3)
    R = Rotation.random(16, random_state=rng).as_matrix()  # world -> sensor
    arr = SensorArray(grid_positions(4, 4, 0.1), orientations=R, noise_std=0.0, sample_rate=RATE)
    I = 4.0
    s = build(array=arr, coil_current=I, estimators=())
    s.sim.AdvanceTo(2.5e-3)  # last sample at t = 2 ms, pose then p(2 ms)
    t_s = 2e-3
    p = P0 + V * t_s
    m = Rotation.from_rotvec(W * t_s).apply(MAG * D0)
    # plant truth vs closed form
    X = s.plant.EvalBodyPoseInWorld(s.plant.GetMyContextFromRoot(s.ctx), s.body)
    assert np.allclose(X.translation(), P0 + V * 2.5e-3, atol=1e-12)
    b_mag = magpy.misc.Dipole(moment=m, position=p).getB(arr.positions)
    coil = magpy.current.Circle(current=200 * I, diameter=0.04, position=COIL_CENTER,
                                orientation=Rotation.from_rotvec([0.0, np.pi / 2, 0.0]))
    b_coil = coil.getB(arr.positions)
    want = np.einsum("nij,nj->ni", R, b_mag + b_coil).ravel()
    want_act = np.einsum("nij,nj->ni", R, b_coil).ravel()
    z = out(s.sa, "readings", s.ctx)
    assert np.abs(b_coil).max() > 1e-6  # the coil field matters (about 1 uT or more)
    assert np.allclose(z, want, rtol=1e-6, atol=1e-12)
    assert np.allclose(out(s.sa, "actuator_field", s.ctx), want_act, rtol=1e-6, atol=1e-13)
    assert np.array_equal(out(s.sa, "valid", s.ctx), np.ones(16))
    # held: the body keeps moving but the readings stay those of the 2 ms sample
    s.sim.AdvanceTo(2.9e-3)
    assert np.array_equal(out(s.sa, "readings", s.ctx), z)
    s.sim.AdvanceTo(3.05e-3)  # the 3 ms sample (events at t are handled when leaving t)
    assert not np.allclose(out(s.sa, "readings", s.ctx), z, rtol=1e-9, atol=0)


def test_noise_statistics_bias_and_reproducibility():
    bias = np.zeros((16, 3))
    bias[:, 2] = 50e-9
    arr = SensorArray.planar_grid(4, 4, 0.1, noise_std=SIGMA, bias=bias, sample_rate=RATE, seed=11)
    res = []
    for _ in range(2):
        s = build(array=arr, estimators=())
        noise = []
        for k in range(200):
            s.sim.AdvanceTo(k / RATE + 1e-7)
            noise.append(out(s.sa, "readings", s.ctx) - out(s.sa, "true_field", s.ctx))
        res.append(np.array(noise).reshape(200, 16, 3))
    assert np.array_equal(res[0], res[1])  # same seed, same context history -> same noise
    e = res[0] - bias
    # 9600 draws: the sample std of N(0, sigma) is within 3 % of sigma with overwhelming probability
    assert np.std(e) == pytest.approx(SIGMA, rel=0.03)
    assert np.abs(e.mean(axis=(0, 1))).max() < 4 * SIGMA / np.sqrt(3200)
    assert not np.allclose(e[0], e[1])  # samples differ


# ---------------------------------------------------------------------------------- estimation
def test_noise_free_recovery():
    arr = SensorArray.planar_grid(4, 4, 0.1, noise_std=0.0, sample_rate=RATE)
    # LM on a translating and rotating magnet: every sample is solved exactly
    s = build(array=arr, estimators=("lm",))
    log = run(s, 150)
    assert np.allclose(log["true"][:, :3], P0 + V * log["t"][:, None], atol=1e-10)
    assert position_errors(log, "lm").max() < 1e-6
    assert angle_errors_deg(log, "lm").max() < 1e-4
    # EKF: the constant-velocity model is exact for a translating magnet; from an offset prior
    # the error decays to below 1e-6 m
    s = build(array=arr, estimators=("ekf",), omega=np.zeros(3))
    log = run(s, 400)
    e = position_errors(log, "ekf")
    assert e[0] > 1e-4
    assert e[-100:].max() < 1e-6
    assert angle_errors_deg(log, "ekf")[-100:].max() < 1e-4
    # the filter's clock follows the context: dt = actual period, last update at 399 ms + offset
    est = s.est["ekf"]
    st = est.GetMyContextFromRoot(s.ctx).get_abstract_state(0).get_value()
    assert st.t == pytest.approx(0.399 + est.offset, abs=1e-12)
    # LM from multi-start in a box, no initial guess
    s = build(array=arr, estimators=("lm",),
              lm_kwargs=dict(initial_position=None, initial_direction=None,
                             bounds=[[-0.15, -0.15, 0.03], [0.15, 0.15, 0.25]]))
    log = run(s, 20)
    assert position_errors(log, "lm").max() < 1e-6


def test_tracking_accuracy_against_crlb():
    arr = SensorArray.planar_grid(4, 4, 0.1, noise_std=SIGMA, sample_rate=RATE, seed=5)
    s = build(array=arr)
    trace_p = []
    log = run(s, 600, after_each=lambda k, s: trace_p.append(
        np.trace(out(s.est["ekf"], "pose_covariance", s.ctx).reshape(6, 6)[:3, :3])))
    crlb_p, crlb_o = crlb_along(log, arr)
    assert 0.08e-3 < crlb_p < 0.3e-3  # the paper's tracking-error range at 13 nT
    lm_rms = np.sqrt(np.mean(position_errors(log, "lm") ** 2))
    lm_o = np.sqrt(np.mean(angle_errors_deg(log, "lm") ** 2))
    # single-shot LM is efficient: RMS at the per-sample bound (600 samples)
    assert 0.85 < lm_rms / crlb_p < 1.2
    assert 0.85 < lm_o / crlb_o < 1.2
    ekf_err = position_errors(log, "ekf")[100:]  # after the prior has been forgotten
    ekf_rms = np.sqrt(np.mean(ekf_err**2))
    # the EKF fuses samples with its motion model: at most the per-sample bound
    assert ekf_rms < 1.0 * crlb_p
    # ... and its reported covariance matches its actual error (errors are correlated in time,
    # hence the wide interval)
    assert 0.7 < ekf_rms / np.sqrt(np.mean(trace_p[100:])) < 1.3
    # consistency: NIS of the LM fit ~ chi2(43), of the EKF ~ chi2(48) on average
    nis_lm = log["lm_nis"]
    assert np.all(nis_lm[:, 1] == 43)
    assert 0.9 < nis_lm[:, 0].mean() / 43 < 1.1
    nis_ekf = log["ekf_nis"][100:]
    assert np.all(nis_ekf[:, 1] == 48)
    assert 0.85 < nis_ekf[:, 0].mean() / 48 < 1.15
    assert not [e for e in events_of(s) if e.kind == "tracking"]  # no false alarms
    # the reported LM covariance matches the CRLB at the last pose (Gauss-Newton information)
    C = out(s.est["lm"], "covariance", s.ctx).reshape(5, 5)
    last = magnet_crlb(log["true"][-1, :3], log["true"][-1, 3:], MAG, arr.positions, SIGMA)
    assert np.sqrt(np.trace(C[:3, :3])) == pytest.approx(last.position_rms, rel=0.05)
    Pc = out(s.est["ekf"], "pose_covariance", s.ctx).reshape(6, 6)
    assert np.allclose(Pc, Pc.T) and np.linalg.matrix_rank(Pc, tol=1e-16) == 5


def test_actuator_background_subtraction():
    arr = SensorArray.planar_grid(4, 4, 0.1, noise_std=SIGMA, sample_rate=RATE, seed=8)
    res, events = {}, []
    for subtract in (True, False):
        s = build(array=arr, coil_current=5.0, subtract=subtract, estimators=("lm",),
                  lm_kwargs=dict(name=f"lm_sub{int(subtract)}"))
        res[subtract] = run(s, 300)
        events += events_of(s)
    log = res[True]
    crlb_p, _ = crlb_along(log, arr)
    rms_sub = np.sqrt(np.mean(position_errors(log, "lm") ** 2))
    assert 0.8 < rms_sub / crlb_p < 1.25
    # without subtraction the coil's microtesla field biases the fit far beyond the bound
    e_raw = position_errors(res[False], "lm")
    assert np.median(e_raw) > 10 * crlb_p
    assert np.median(res[False]["lm_nis"][:, 0]) > 10 * 43
    kinds = [(e.kind, e.detail.split(":")[0]) for e in events]
    assert ("tracking", "lm_sub0") in kinds and ("tracking", "lm_sub1") not in kinds


def test_dead_saturated_and_nan_sensors_are_excluded():
    # sensor 5 dead; the saturation limit makes the sensor nearest the magnet (index 5 or 6..)
    # saturate at some point on the path
    S = grid_positions(4, 4, 0.1)
    near = int(np.argmin(np.linalg.norm(S - P0, axis=1)))
    dead = 0 if near != 0 else 1
    b_near = np.abs(magpy.misc.Dipole(moment=MAG * D0, position=P0).getB(S[near])).max()
    arr = SensorArray(S, noise_std=SIGMA, sample_rate=RATE, seed=2, dead_sensors=[dead],
                      saturation=0.9 * b_near)
    s = build(array=arr)
    log = run(s, 50)
    v = log["valid"][0]
    assert v[dead] == 0 and v[near] == 0 and v.sum() == 14
    assert np.all(np.isnan(out(s.sa, "readings", s.ctx)[3 * dead:3 * dead + 3]))
    k_used = log["valid"].sum(axis=1) * 3
    assert np.array_equal(log["ekf_nis"][:, 1], k_used)
    assert np.array_equal(log["lm_nis"][:, 1], k_used - 5)
    for name in ("lm", "ekf"):
        assert np.all(np.isfinite(log[name]))
        assert position_errors(log, name)[10:].max() < 2e-3
    # a NaN reading that is not flagged by `valid` is excluded too (row-wise), noise-free readings
    b = DiagramBuilder()
    p, m = np.array([0.01, 0.02, 0.09]), np.array([0.0, 0.6, 0.8])
    z = magpy.misc.Dipole(moment=MAG * m, position=p).getB(S).ravel()
    z[4] = np.nan
    src = b.AddSystem(ConstantVectorSource(z))
    arr0 = SensorArray(S, noise_std=SIGMA, sample_rate=RATE)
    x0, P = dipole_prior(p + 0.003, [0.1, 0.5, 0.8], position_std=0.01, velocity_std=0.01, direction_std=0.2)
    ekf = b.AddSystem(DipoleEkfEstimator(arr0, MAG, x0, P, sigma_a=0.1, sigma_omega=0.1))
    lm = b.AddSystem(DipoleLmEstimator(arr0, MAG, initial_position=p + 0.003, initial_direction=[0.1, 0.5, 0.8]))
    for e in (ekf, lm):  # valid and background left unconnected: all valid, no background
        b.Connect(src.get_output_port(0), e.GetInputPort("readings"))
    sim = Simulator(b.Build())
    sim.AdvanceTo(0.3)
    ctx = sim.get_context()
    assert out(ekf, "nis", ctx)[1] == 47 and out(lm, "nis", ctx)[1] == 42
    for e in (ekf, lm):
        pose = out(e, "poses", ctx)
        assert np.linalg.norm(pose[:3] - p) < 1e-6 and np.linalg.norm(pose[3:] - m) < 1e-5
    # every sensor invalid: the estimators hold / predict without crashing
    b = DiagramBuilder()
    src = b.AddSystem(ConstantVectorSource(np.full(48, np.nan)))
    lm = b.AddSystem(DipoleLmEstimator(arr0, MAG, initial_position=p, initial_direction=m))
    ekf = b.AddSystem(DipoleEkfEstimator(arr0, MAG, x0, P, sigma_a=0.1, sigma_omega=0.1))
    for e in (ekf, lm):
        b.Connect(src.get_output_port(0), e.GetInputPort("readings"))
    sim = Simulator(b.Build())
    sim.AdvanceTo(0.01)
    ctx = sim.get_context()
    assert np.allclose(out(lm, "poses", ctx), np.concatenate([p, m]))
    assert np.isnan(out(lm, "nis", ctx)[0]) and out(lm, "nis", ctx)[1] == 0
    assert np.isnan(out(ekf, "nis", ctx)[0]) and np.all(np.isfinite(out(ekf, "poses", ctx)))


def test_nis_event_on_jump_and_on_overconfident_prior():
    arr = SensorArray.planar_grid(4, 4, 0.1, noise_std=SIGMA, sample_rate=RATE, seed=4)
    t_jump = 0.2

    def jump(k, s):
        if k == int(t_jump * RATE) - 1:  # the magnet is displaced by 15 mm between two samples
            pc = s.plant.GetMyMutableContextFromRoot(s.ctx)
            X = s.plant.EvalBodyPoseInWorld(pc, s.body)
            s.plant.SetFreeBodyPose(pc, s.body, RigidTransform(X.rotation(), X.translation() + [0.015, 0.0, 0.0]))

    s = build(array=arr, estimators=("ekf",), ekf_kwargs=dict(sigma_a=0.5, sigma_omega=1.0))
    log = run(s, 260, after_each=jump)
    ev = [e for e in events_of(s) if e.kind == "tracking"]
    assert len(ev) >= 1
    assert t_jump <= ev[0].time < t_jump + 0.01  # raised right after the jump, never before
    assert "NIS" in ev[0].detail and "ekf" in ev[0].detail
    assert log["ekf_nis"][int(t_jump * RATE), 0] > 10 * 48
    # overconfident wrong prior: 20 mm off with 0.1 mm standard deviation
    s = build(array=arr, estimators=("ekf",), prior_offset=(0.02, 0.0, 0.0), prior_std=1e-4)
    run(s, 20)
    ev = [e for e in events_of(s) if e.kind == "tracking"]
    assert len(ev) == 1 and ev[0].time < 5e-3


def test_sampled_pose_is_the_tracked_magnet_at_the_sample_instant():
    """``sampled_pose`` holds the true magnet pose of the last sample, the reference of the
    localisation error (an estimate is made from that sample, not from the current state)."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantValueSource
    from pydrake.common.value import AbstractValue
    from pydrake.math import RigidTransform, RollPitchYaw

    arr = SensorArray.planar_grid(2, 2, 0.05, -0.1, noise_std=1e-9, sample_rate=100.0, seed=3)
    X = RigidTransform(RollPitchYaw(0.2, 0.1, -0.3), [0.01, 0.02, 0.03])
    mag = RobotMagnet("m", 1, np.array([0.0, 0.0, 0.2]), np.array([0.001, 0.0, 0.0]))
    b = DiagramBuilder()
    sa = b.AddSystem(MagneticSensorArray(arr, magnets=[mag], tracked_magnet=0))
    src = b.AddSystem(ConstantValueSource(AbstractValue.Make([RigidTransform(), X])))
    b.Connect(src.get_output_port(), sa.GetInputPort("body_poses"))
    sim = Simulator(b.Build())
    ctx = sa.GetMyContextFromRoot(sim.get_mutable_context())
    assert np.all(np.isnan(sa.GetOutputPort("sampled_pose").Eval(ctx)))
    sim.AdvanceTo(0.005)
    v = sa.GetOutputPort("sampled_pose").Eval(ctx)
    R = X.rotation().matrix()
    np.testing.assert_allclose(v[:3], X.translation() + R @ [0.001, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(v[3:], R[:, 2], atol=1e-15)
    with pytest.raises(ValueError, match="tracked_magnet"):
        MagneticSensorArray(arr, magnets=[mag], tracked_magnet=1)


def test_stationary_sources_at_the_sensors_are_precomputed_and_exact():
    """Fixed coils (a saturating core included) and a fixed magnet: the sensor array's actuator
    field, from per-ampere fields computed once at construction, equals the sources' own
    per-call evaluation to the last bit and magpylib for the magnet; a sensor on a point source
    still reads NaN."""
    from magdrake.models.field_sources import DipoleSource

    sat = Electromagnet(center=[-0.2, 0.05, 0.04], axis=[0.0, 1.0, 0.0], radius=0.02, turns=300,
                        core="ferrous", core_gain=5.0, saturation_current=8.0, model="loop")
    coils = CoilSetSource("coils", [make_coil_source().coils[0], sat], limits=[35.0, 35.0], input_names=["c0", "c1"])
    magnet = DipoleSource(name="pm", moment_S=np.array([0.0, 0.3, 1.0]), position=np.array([0.05, -0.3, 0.02]))
    arr = SensorArray(grid_positions(3, 3, 0.1), noise_std=0.0, sample_rate=RATE)
    sa = MagneticSensorArray(arr, [], [SourceBinding(coils), SourceBinding(magnet)])
    for u in ([3.0, -12.0], [0.0, 20.0], [-7.5, 1.0]):
        _, b_act = sa.fields([RigidTransform()], {"coils": np.array(u)})
        want = coils.evaluate(arr.positions, np.array(u))[0] + magnet.evaluate(arr.positions)[0]
        assert np.array_equal(b_act, want)
    b_pm = magpy.misc.Dipole(moment=magnet.moment_S, position=magnet.position).getB(arr.positions)
    _, b0 = sa.fields([RigidTransform()], {"coils": np.zeros(2)})
    assert np.allclose(b0, b_pm, rtol=1e-9, atol=0)
    on_source = DipoleSource(name="pm2", position=arr.positions[4])
    sa2 = MagneticSensorArray(arr, [], [SourceBinding(on_source)])
    _, b = sa2.fields([RigidTransform()], {})
    assert np.all(np.isnan(b[4])) and np.all(np.isfinite(np.delete(b, 4, axis=0)))

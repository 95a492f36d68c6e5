"""Use case II (paper section V.B): magnetic tracking of a catheter tip closing the loop.

References are independent of the code under test: the tracking errors are recomputed here from
the logged true magnet pose and estimate; the true magnet pose is checked against the tip
geometry (the tip magnet sits at the distal end, its moment along the tip heading); the
override is checked against the formula of its docstring evaluated here; the closed loop is
shown to read the estimate by comparing, inside one diagram context, the controller's input
with the estimator's output and with the true tip state.
"""
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from magdrake.builders.field_sources import make_current_source
from magdrake.runner import run_scenario
from magdrake.scenario_io import load_scenario, parse_scenario_text
from magdrake.systems import rod as rcs
from magdrake.systems.rod import TipStateOverride

SCENARIOS = Path(__file__).resolve().parents[1] / "magdrake" / "scenarios"

# A 200 mm catheter (case II tube) straight along +x in the eight-coil array's workspace, no
# gravity, held still (no controller) or steered along a short waypoint path; 4x4 sensors 8 cm
# below, 13 nT; EKF on the tip magnet.
ROD = """
name: rod_tracking
simulation: {{duration: {duration}, control_rate: 200.0, log_rate: 100.0, gravity: [0, 0, 0]}}
plant_config: {{time_step: 0.005}}
robots:
- !ContinuumRobot
  name: cath
  length: 0.2
  outer_diameter: 1.6e-3
  inner_diameter: 0.9e-3
  youngs_modulus: 160.0e6
  n_segments: 8
  tip_magnet_moment: 0.04
  entry_pose: {{position: [-0.22, 0.3, 0.97]}}
actuators:
- !ElectromagnetArray
  name: coils
  coils:
{coils}
sensors:
- {{name: s, layout: grid, nx: 4, ny: 4, spacing: 0.04, center: [0.0, 0.3, 0.89], noise_std: 13.0e-9,
   sample_rate: 200.0}}
estimator:
  kind: ekf
  robot: cath
{estimator}
rod_control:
{rod_control}
"""
EIGHT = [([-0.17, 0.30, 1.15], [1, 0, 0]), ([0.17, 0.30, 1.15], [-1, 0, 0]), ([0, 0.13, 1.15], [0, 1, 0]),
         ([0, 0.47, 1.15], [0, -1, 0]), ([0.1012, 0.4012, 1.2034], [-0.6247, -0.6247, -0.4685]),
         ([-0.1012, 0.4012, 1.2034], [0.6247, -0.6247, -0.4685]),
         ([-0.1012, 0.1988, 1.2034], [0.6247, 0.6247, -0.4685]),
         ([0.1012, 0.1988, 1.2034], [-0.6247, 0.6247, -0.4685])]
COIL = ("  - {{name: c{k}, center: {c}, axis: {a}, radius: 0.05, turns: 1000, length: 0.08, core: ferrous, "
        "core_gain: 20.0, current_limit: 35.0}}\n")
AUTO = """  kind: autonomous
  steering: heading
  force: lateral
  path: waypoints
  waypoints: [[-0.02, 0.3, 0.97], [0.0, 0.3, 0.97], [0.02, 0.303, 0.97], [0.04, 0.01, 0.97]]
  insertion_speed: 0.035
  introducer_length: 0.18
  field_magnitude: 0.02
  kp: 2.0e-3
  ki: 2.0e-3
  lateral_kp: 2.0
  force_scale: 5.0e-3
"""


def rod_scenario(duration=0.3, estimator="  close_loop: true\n", rod_control="  kind: none\n"):
    coils = "".join(COIL.format(k=k, c=c, a=a) for k, (c, a) in enumerate(EIGHT))
    text = ROD.format(duration=duration, coils=coils, estimator=estimator, rod_control=rod_control)
    return parse_scenario_text(text, "rod_tracking")


# ------------------------------------------------------------------------------------------------
# TipStateOverride
# ------------------------------------------------------------------------------------------------
def test_tip_state_override_keeps_only_the_insertion_of_the_truth():
    rng = np.random.default_rng(1)
    ov = TipStateOverride(0.04, tip_offset=0.003, polarity=-1.0)
    est = np.concatenate([[0.01, 0.3, 0.97], [0.0, 0.6, 0.8]])
    outs = []
    for _ in range(3):
        x = rng.normal(size=13)  # a different "true" state each time, same q
        x[6] = 0.123
        outs.append(ov.state(x, est))
    assert all(np.array_equal(outs[0], o) for o in outs[1:])  # nothing but q is read from the truth
    h = -np.array([0.0, 0.6, 0.8])
    expected = np.concatenate([est[:3] + 0.003 * h, h, [0.123], est[:3], 0.04 * np.array([0.0, 0.6, 0.8])])
    np.testing.assert_allclose(outs[0], expected, rtol=0, atol=1e-15)
    with pytest.raises(ValueError, match="moment_magnitude"):
        TipStateOverride(0.0)
    with pytest.raises(ValueError, match="tip_offset"):
        TipStateOverride(0.04, tip_offset=-1.0)


# ------------------------------------------------------------------------------------------------
# Controller pieces used by the case II scenarios (closed forms computed here)
# ------------------------------------------------------------------------------------------------
class _NullBackend:
    kind = "coils"

    def initial(self):
        return {}

    def declare_outputs(self, system, state):
        pass


def _arch_path(R=0.035, straight=0.05):
    """A straight run along +y then a semicircle of radius R turning to -x, -y (plane z = 0)."""
    from magdrake.models.trajectory import PathTrajectory

    ys = np.linspace(0.0, straight, 26)
    phi = np.linspace(0.0, math.pi, 181)[1:]
    arc = np.stack([-R + R * np.cos(phi), straight + R * np.sin(phi), 0 * phi], axis=1)
    pts = np.vstack([np.stack([0 * ys, ys, 0 * ys], axis=1), arc])
    return PathTrajectory(pts, None, 0.035, 0.0, 3, "path_tangent")


def _controller(path, **kw):
    args = dict(period=0.005, offset=0.0, steering="heading", force="lateral", field_magnitude=0.035,
                initial_direction=[0, 1, 0], gains=(0.0, 0.0, 0.0), max_torque=1.0, lateral_gains=(0.0, 0.0, 0.0),
                path=path, torque_as_field=True)
    args.update(kw)
    return rcs.RodController(_NullBackend(), **args)


def test_feed_forward_torques_are_the_end_moments_of_the_arc():
    EI = 4.63e-5
    R, L0 = 0.035, 0.05
    path = _arch_path(R, L0)
    c = _controller(path, bending_stiffness=EI)
    apex = np.array([-R, L0 + R, 0.0])
    # Curvature feed-forward: E I / R about the arc's binormal t x t' (+z for this left turn).
    tau = c.curvature_torque(apex)
    np.testing.assert_allclose(tau, [0, 0, EI / R], rtol=2e-3, atol=1e-12)
    assert np.linalg.norm(c.curvature_torque(np.array([0.0, 0.02, 0.0]))) < 1e-9  # straight run
    # Uniform bending: free length q ending at the apex turns by (q - 0) / R inside the arc ...
    u = _controller(path, bending_stiffness=EI, feedforward="uniform_bending")
    q = 0.5 * math.pi * R * 0.5  # a quarter of the arc's length behind the apex: all on the arc
    np.testing.assert_allclose(u.uniform_bending_torque(apex, q), [0, 0, EI / R], rtol=5e-3)
    # ... and by 90 deg over q = 20 mm of straight run + the quarter arc: E I (pi/2) / q.
    q = 0.02 + 0.5 * math.pi * R
    np.testing.assert_allclose(u.uniform_bending_torque(apex, q), [0, 0, EI * 0.5 * math.pi / q], rtol=5e-3)
    # At the end of the semicircle (a 180 deg turn) the bending axis stays defined.
    end = np.array([-2 * R, L0, 0.0])
    np.testing.assert_allclose(u.uniform_bending_torque(end, math.pi * R), [0, 0, EI / R], rtol=5e-3)


def test_torque_as_least_field_on_the_stable_side():
    c = _controller(_arch_path(), force="none", parallel_field=0.005)
    rng = np.random.default_rng(4)
    for _ in range(5):
        m = rng.normal(size=3) * 0.04
        tau = np.cross(m, rng.normal(size=3)) * 1e-2  # normal to m
        b = c.perpendicular_field_for_torque(tau, m)
        np.testing.assert_allclose(np.cross(m, b), tau, rtol=1e-12, atol=1e-18)
        assert b @ m / np.linalg.norm(m) == pytest.approx(0.005, rel=1e-12)
        # least field: the part normal to m has |tau| / |m|
        bp = b - (b @ m) * m / (m @ m)
        assert np.linalg.norm(bp) == pytest.approx(np.linalg.norm(tau) / np.linalg.norm(m), rel=1e-12)


def test_lookahead_aims_the_heading_back_at_the_path():
    from magdrake.models.pid import orientation_error

    path = _arch_path()
    c = _controller(path, gains=(1.0, 0.0, 0.0), lookahead=0.02, force="none", torque_as_field=False)
    state = c.CreateDefaultContext().get_abstract_state(0).get_value()
    x = np.zeros(rcs.TIP_STATE_SIZE)
    x[0:3] = [0.004, 0.02, 0.0]                # 4 mm to +x of the straight run
    x[3:6] = [0, 1, 0]
    x[10:13] = [0, 0.04, 0]
    d, y = c.targets_for(state, np.array([0.0, 0, 1, 0]), x)
    np.testing.assert_allclose(d, [0, 1, 0])   # the logged desired heading is the tangent
    aim = np.array([-0.004 / 0.02, 1.0, 0.0])
    aim /= np.linalg.norm(aim)
    np.testing.assert_allclose(y[:3], orientation_error(np.array([0, 1.0, 0]), aim), atol=1e-9)  # kp = 1


def test_statics_table_heading_is_what_the_heading_pid_steers_to():
    """With a tip-heading column in the statics table, the orientation PID aims at the table's
    rod-shape direction (the weak-array compromise), while the logged desired heading stays the
    path tangent."""
    from magdrake.models.pid import orientation_error

    path = _arch_path()
    q = np.array([0.0, 0.1])
    h = np.array([[0, 1.0, 0], [1.0, 1.0, 0] / np.sqrt(2)])
    table = (q, np.zeros((2, 3)), np.zeros((2, 3)), h)
    c = _controller(path, gains=(1.0, 0.0, 0.0), force="none", torque_as_field=False, feedforward="statics",
                    statics_table=table)
    state = c.CreateDefaultContext().get_abstract_state(0).get_value()
    x = np.zeros(rcs.TIP_STATE_SIZE)
    x[0:3] = [0.0, 0.02, 0.0]
    x[3:6] = [0, 1, 0]
    x[6] = 0.05  # insertion: halfway between the two rows
    x[10:13] = [0, 0.04, 0]
    d, y = c.targets_for(state, np.array([0.0, 0, 1, 0]), x)
    np.testing.assert_allclose(d, [0, 1, 0])
    aim = (h[0] + h[1]) / 2
    aim /= np.linalg.norm(aim)
    np.testing.assert_allclose(y[:3], orientation_error(np.array([0, 1.0, 0]), aim), atol=1e-12)
    with pytest.raises(ValueError, match="tip heading"):
        _controller(path, feedforward="statics", statics_table=(q, np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((3, 3))))


# ------------------------------------------------------------------------------------------------
# Estimator on the rod's tip magnet
# ------------------------------------------------------------------------------------------------
def test_estimator_recovers_the_rod_tip_magnet(tmp_path):
    m = run_scenario(rod_scenario(0.3, "  close_loop: false\n"), tmp_path)
    assert m["status"] == "ok", m["message"]
    tr = m["robots"]["cath"]["tracking"]
    df = pd.read_csv(tmp_path / "timeseries.csv")
    pm = df[[f"cath.magnet_{c}_m" for c in "xyz"]].values
    dm = df[[f"cath.magnet_dir_{c}" for c in "xyz"]].values
    # The tip magnet is at the distal end, its moment along the tip heading (rod geometry).
    np.testing.assert_allclose(pm, df[[f"cath.tip_{c}_m" for c in "xyz"]].values, atol=1e-9)
    np.testing.assert_allclose(dm, df[[f"cath.tip_heading_{c}" for c in "xyz"]].values, atol=1e-9)
    np.testing.assert_allclose(pm[0], [-0.02, 0.3, 0.97], atol=1e-9)
    est = df[[f"cath.estimated_{c}_m" for c in "xyz"]].values
    est_d = df[[f"cath.estimated_heading_{c}" for c in "xyz"]].values
    err = np.linalg.norm(est - pm, axis=1)
    ang = np.degrees(np.arctan2(np.linalg.norm(np.cross(est_d, dm), axis=1), np.sum(est_d * dm, axis=1)))
    lt = tr["at_log_time"]                    # against the truth at the log time
    assert lt["position_rms_m"] == pytest.approx(math.sqrt(np.mean(err**2)), rel=1e-5)  # CSV precision
    assert lt["position_max_m"] == pytest.approx(err.max(), rel=1e-5)
    assert lt["orientation_rms_deg"] == pytest.approx(math.sqrt(np.mean(ang**2)), rel=1e-4)
    # main figures: against the true magnet pose at each sample instant (the sensor's sampled pose)
    ps = df[[f"cath.sampled_{c}_m" for c in "xyz"]].values
    ok = np.all(np.isfinite(ps), axis=1)
    es = np.linalg.norm(est[ok] - ps[ok], axis=1)
    assert tr["position_rms_m"] == pytest.approx(math.sqrt(np.mean(es**2)), rel=1e-5)
    assert tr["closed_loop"] is False
    # 13 nT, 16 sensors 8 cm below a 0.04 A m^2 magnet: sub-millimetre, sub-degree tracking.
    assert tr["position_max_m"] < 1e-3 and tr["orientation_max_deg"] < 1.0
    assert not [e for e in m["events"] if e["kind"] == "tracking"]


def test_estimator_robot_must_exist(tmp_path):
    from magdrake.builders import BuildError, build_simulation

    s = rod_scenario(0.1, "  close_loop: false\n")
    s.estimator.robot = "nope"
    with pytest.raises(BuildError, match="estimator.robot: 'nope'"):
        build_simulation(s, tmp_path)


def _controller_inputs(sim, t_end):
    """(controller tip_state input, true tip state, estimate) at t_end in one context."""
    from pydrake.systems.analysis import Simulator

    from magdrake.builders import set_initial_conditions

    simulator = Simulator(sim.diagram)
    root = simulator.get_mutable_context()
    set_initial_conditions(sim, root)
    simulator.AdvanceTo(t_end)
    w = sim.handles["rods"]
    ctrl, tip = w.controller, w.tip_state
    x_in = ctrl.GetInputPort("tip_state").Eval(ctrl.GetMyContextFromRoot(root))
    x_true = tip.get_output_port().Eval(tip.GetMyContextFromRoot(root))
    est_sys = sim.diagram.GetSubsystemByName("estimator_cath")
    est = est_sys.GetOutputPort("poses").Eval(est_sys.GetMyContextFromRoot(root))
    sim.logger.close()
    return np.array(x_in), np.array(x_true), np.array(est)


def test_closed_loop_controller_reads_the_estimate_never_the_truth(tmp_path):
    from magdrake.builders import build_simulation

    # A prior 4 mm off with a small std: the estimate stays visibly biased for a while.
    biased = "  close_loop: true\n  prior_position: [-0.02, 0.304, 0.97]\n  prior_position_std: 1.0e-4\n"
    for d in ("closed", "open"):
        (tmp_path / d).mkdir()
    sim = build_simulation(rod_scenario(0.2, biased, AUTO), tmp_path / "closed")
    assert sim.handles["rods"].tip_override is not None
    x_in, x_true, est = _controller_inputs(sim, 0.05)
    ov = sim.handles["rods"].tip_override
    np.testing.assert_allclose(x_in, ov.state(x_true, est), rtol=0, atol=0)  # derived from the estimate
    assert x_in[6] == x_true[6]                                           # q: the drive encoder
    assert np.linalg.norm(x_in[0:3] - x_true[0:3]) > 5e-4                 # not the true tip
    np.testing.assert_allclose(x_in[7:10], est[0:3], atol=0)
    # Open loop (close_loop false): the controller reads the true tip state.
    sim2 = build_simulation(rod_scenario(0.2, biased.replace("true", "false"), AUTO), tmp_path / "open")
    assert sim2.handles["rods"].tip_override is None
    x_in2, x_true2, _ = _controller_inputs(sim2, 0.05)
    np.testing.assert_allclose(x_in2, x_true2, atol=0)


def test_closed_loop_without_background_subtraction_differs(tmp_path):
    """The coils' fields left in the readings corrupt the estimate, and so the closed-loop run."""
    good = run_scenario(rod_scenario(0.25, "  close_loop: true\n", AUTO), tmp_path / "sub")
    bad = run_scenario(rod_scenario(0.25, "  close_loop: true\n  subtract_actuators: false\n", AUTO),
                       tmp_path / "nosub")
    assert good["status"] == "ok" and bad["status"] == "ok"
    g, b = good["robots"]["cath"]["tracking"], bad["robots"]["cath"]["tracking"]
    assert g["position_rms_m"] < 1e-3
    assert b["position_rms_m"] > 5 * g["position_rms_m"]
    a = pd.read_csv(tmp_path / "sub" / "timeseries.csv")
    b = pd.read_csv(tmp_path / "nosub" / "timeseries.csv")
    cols = [c for c in a.columns if c.startswith("coils.") and c.endswith("_A")]
    assert np.max(np.abs(a[cols].values - b[cols].values)) > 0.1  # amperes: the controller acted on it


# ------------------------------------------------------------------------------------------------
# The bundled case II scenarios
# ------------------------------------------------------------------------------------------------
NAMES = ["case2_aortic_three_coils", "case2_aortic_six_coils", "case2_aortic_eight_coils"]


@pytest.mark.parametrize("name", NAMES)
def test_case2_scenarios_load_with_plausible_coils(name):
    s = load_scenario(SCENARIOS / f"{name}.yaml")
    coils = s.actuators[0].coils
    assert len(coils) == {"three": 3, "six": 6, "eight": 8}[name.split("_")[2]]
    for c in coils:
        assert c.core == "ferrous" and c.current_limit <= 35.0 and c.turns >= 100
        # The core is given by its dimensions, so its gain and saturation are physical
        # (models/coil_core.py), and the winding (core surface to 2 R - a) carries at most
        # 10 A/mm^2 at the limit (water-cooled).
        assert 0 < c.core_radius < c.radius and c.core_length in (0.0, c.length) and c.length > 0
        section = (2 * c.radius - 2 * c.core_radius) * c.length
        assert c.turns * c.current_limit / section <= 10e6
    src = make_current_source(s.actuators[0], "actuators[0]")  # the coil bodies do not intersect
    assert len(src.coils) == len(coils)
    r = s.robots[0]
    assert (r.length, r.outer_diameter, r.inner_diameter, r.youngs_modulus, r.tip_magnet_moment) == \
        (1.0, 1.6e-3, 0.9e-3, 160e6, 0.04)
    assert s.environment.friction == 0.01 and s.environment.contact_distance == 0.001
    assert s.simulation.control_rate == 200.0 and s.rod_control.insertion_speed == 0.035
    assert s.sensors[0].noise_std == 13e-9 and s.estimator.subtract_actuators and s.estimator.close_loop
    assert s.rod_control.force == "lateral"  # the three-coil case falls back (actuation rank)


def test_three_coils_report_the_actuation_rank(tmp_path):
    from magdrake.builders import build_simulation

    sim = build_simulation(load_scenario(SCENARIOS / "case2_aortic_three_coils.yaml"), tmp_path)
    rank = [e for e in sim.events.events if e.kind == "actuation_rank"]
    assert len(rank) == 1 and "lateral position control is not possible" in rank[0].detail
    assert "force" not in sim.handles["rods"].mode
    sim.logger.close()


def test_eight_coil_scenario_runs_a_short_stretch(tmp_path):
    s = load_scenario(SCENARIOS / "case2_aortic_eight_coils.yaml")
    s.simulation.duration = 0.1
    m = run_scenario(s, tmp_path)
    assert m["status"] == "ok", m["message"]
    r = m["robots"]["catheter"]
    assert "force" in r["allocation_mode"]
    assert r["tracking"]["closed_loop"] and r["tracking"]["position_rms_m"] < 1e-3
    assert r["max_insertion_m"] == pytest.approx(0.035 * 0.1, abs=1e-3)
    # The build reports that these coils cannot give the arch its field (test below for the bound).
    auth = [e for e in m["events"] if e["kind"] == "authority"]
    assert len(auth) == 1 and "needs 33." in auth[0]["detail"] and "at most 2" in auth[0]["detail"]


def test_field_authority_shortfall_on_an_arc():
    """E I kappa / |m| on the semicircle of radius R against the sum of the coils' field magnitudes
    (one dipole coil, magpylib as the reference field)."""
    import magpylib as magpy

    from magdrake.models.electromagnet import Electromagnet
    from magdrake.builders.rod_feedforward import field_authority_shortfall

    R, EI, m = 0.035, 4.63e-5, 0.04
    path = _arch_path(R, 0.05)

    from magdrake.builders.field_sources import CoilSetSource

    def Src(limit):
        coil = Electromagnet(center=np.array([0.0, 0.0, 0.3]), axis=np.array([0, 0, -1.0]), radius=0.05, turns=1000,
                             model="dipole")
        return CoilSetSource("em", [coil], [limit], ["c0"])

    assert field_authority_shortfall(Src(1e6), path, EI, m) is None
    s, need, bound = field_authority_shortfall(Src(10.0), path, EI, m)
    assert need == pytest.approx(EI / R / m, rel=0.02) and 0.05 < s < path.total_length
    p = path.position_at_arclength(np.array([s]))[0]
    dip = magpy.misc.Dipole(moment=(0, 0, -10.0 * 1000 * math.pi * 0.05**2), position=(0, 0, 0.3))
    assert bound == pytest.approx(np.linalg.norm(dip.getB(p)), rel=1e-9)


def test_eight_coil_layout_cannot_give_the_arch_its_field():
    """At the reference's eight-coil centres, the strongest cored coils that fit cannot produce the
    33 mT (EI / (R m), R = 35 mm) a tip magnet of 0.04 A m^2 needs to bend this tube to the arch:
    |B| <= sum_j |B_j(I_max)| (triangle inequality) is below it all along the arch, whatever the
    currents (here over the whole centerline, descending aorta to root).  The six-coil ring's
    bound is several times that."""
    from magdrake.builders.rods import centerline_to_target, geometry_anatomy

    r = load_scenario(SCENARIOS / "case2_aortic_six_coils.yaml").robots[0]
    assert r.youngs_modulus == 160e6
    EI = 160e6 * math.pi / 64 * (r.outer_diameter**4 - r.inner_diameter**4)
    needed = EI / 0.035 / r.tip_magnet_moment
    assert needed == pytest.approx(0.033, rel=0.01)
    anatomy, X_WA = geometry_anatomy(load_scenario(SCENARIOS / "case2_aortic_six_coils.yaml"))
    arch = centerline_to_target(anatomy, "aortic_root", X_WA)[::4]
    bound = {}
    for name in ("case2_aortic_eight_coils", "case2_aortic_six_coils"):
        src = make_current_source(load_scenario(SCENARIOS / f"{name}.yaml").actuators[0], "actuators[0]")
        bound[name] = max(sum(np.linalg.norm(c.field(p[None], lim)[0]) for c, lim in zip(src.coils, src.limits))
                          for p in arch)
    assert bound["case2_aortic_eight_coils"] < 0.85 * needed
    assert bound["case2_aortic_six_coils"] > 4 * needed


@pytest.mark.slow
def test_case2_outcome_three_versus_six_coils(tmp_path):
    """Three coils (orientation only) deviate more and lean on the wall longer than six coils
    (orientation + lateral control); tracking stays sub-millimetre in both (13 nT)."""
    out = {}
    for name in ("case2_aortic_three_coils", "case2_aortic_six_coils"):
        m = run_scenario(load_scenario(SCENARIOS / f"{name}.yaml"), tmp_path / name)
        assert m["status"] == "ok", m["message"]
        out[name] = m
    three, six = (out[n]["robots"]["catheter"] for n in ("case2_aortic_three_coils", "case2_aortic_six_coils"))
    assert any(e["kind"] == "actuation_rank" for e in out["case2_aortic_three_coils"]["events"])
    assert not any(e["kind"] == "actuation_rank" for e in out["case2_aortic_six_coils"]["events"])
    assert three["path_completed"] and six["path_completed"]
    assert six["lateral_error_rms_m"] < 0.6 * three["lateral_error_rms_m"]
    assert six["lateral_error_max_m"] < three["lateral_error_max_m"]
    assert three["contact_time_s"] > 0.5 and six["contact_time_s"] == 0.0
    for r in (three, six):
        assert r["tracking"]["closed_loop"] and r["tracking"]["position_rms_m"] < 1e-3
        assert r["tracking"]["orientation_rms_deg"] < 1.0


def test_statics_feed_forward_and_axial_pull_enter_the_force_row():
    """feedforward 'statics': the table's (F, tau) at the insertion q, linearly interpolated,
    are added to the PID rows; axial_gain pulls along the path tangent by k (s_cmd - s_tip)."""
    path = _arch_path()
    q = np.array([0.0, 0.01, 0.02])
    F = np.array([[0, 0, 0], [1e-3, 0, 0], [3e-3, 0, 0]], float)
    tau = np.array([[0, 0, 0], [0, 0, 1e-3], [0, 0, 2e-3]], float)
    c = _controller(path, feedforward="statics", statics_table=(q, F, tau), torque_as_field=False,
                    axial_gain=0.5, path_q_ref=-0.005, max_force=1.0)
    f, t = c.statics_wrench(0.015)  # halfway between the 10 and 20 mm rows
    np.testing.assert_allclose(f, [2e-3, 0, 0], rtol=1e-12)
    np.testing.assert_allclose(t, [0, 0, 1.5e-3], rtol=1e-12)
    np.testing.assert_allclose(c.statics_wrench(0.5)[0], F[-1])  # held beyond the table
    state = c.CreateDefaultContext().get_abstract_state(0).get_value()
    x = np.zeros(rcs.TIP_STATE_SIZE)
    x[0:3] = [0.0, 0.01, 0.0]                # on the straight run at arc length 10 mm
    x[3:6] = [0, 1, 0]
    x[6] = 0.015                             # commanded arc length q - q_ref = 20 mm: 10 mm behind
    x[10:13] = [0, 0.04, 0]
    _, y = c.targets_for(state, np.array([0.0, 0, 1, 0]), x)
    np.testing.assert_allclose(y[:3], [0, 0, 1.5e-3], atol=1e-12)               # torque row: feed-forward
    np.testing.assert_allclose(y[3:], [2e-3, 0.5 * 0.010, 0], atol=2e-6)        # force row: ff + pull along +y
    with pytest.raises(ValueError, match="statics_table"):
        _controller(path, feedforward="statics")


def test_sheath_clamps_the_rod_at_the_introducer_exit(tmp_path):
    """With an introducer and environment.sheath, every joint behind the introducer's exit is
    locked (straight in the guide) and every joint past it is free; inserting moves the boundary."""
    from pydrake.systems.analysis import Simulator

    from magdrake.builders import build_simulation, set_initial_conditions

    s = load_scenario(SCENARIOS / "case2_aortic_six_coils.yaml", ["simulation.duration=0.6"])
    sim = build_simulation(s, tmp_path)
    env = sim.handles["environment"]
    (sheath,) = env.sheaths
    from magdrake.plant.capsule import pose_to_transform

    r = s.robots[0]
    X = pose_to_transform(r.entry_pose)
    exit_point = X @ np.array([r.length, 0.0, 0.0])
    np.testing.assert_allclose(sheath.point, exit_point, atol=1e-12)
    assert sheath.margin == 0.0
    simulator = Simulator(sim.diagram)
    ctx = simulator.get_mutable_context()
    set_initial_conditions(sim, ctx)
    pc = sim.plant.GetMyMutableContextFromRoot(ctx)

    def depths():
        return np.array([(j.frame_on_parent().CalcPoseInWorld(pc).translation() - exit_point) @ sheath.direction
                         for j, _, _ in sheath.pairs])

    d0 = depths()
    np.testing.assert_array_equal(sheath.locked(pc), d0 < 0)
    assert sheath.locked(pc).sum() >= 95   # 100 joints, tip at the exit: all but the distal ones locked
    simulator.Initialize()
    t = 0.0
    while t < 0.6 - 1e-9:
        t = min(t + env.max_chunk, 0.6)
        simulator.AdvanceTo(t)
        env.between_chunks(pc)
    d1 = depths()
    assert not np.any(sheath.locked(pc) & (d1 >= 0))        # nothing past the exit stays locked
    assert sheath.locked(pc).sum() < np.count_nonzero(d0 < 0)    # the insertion unlocked some
    assert env.max_chunk <= 0.25 * 0.01 / 0.035 + 1e-12      # a quarter segment of insertion per chunk


@pytest.mark.slow
def test_case2_six_coils_follow_the_centerline_without_wall_contact(tmp_path):
    """The use case II outcome (paper Fig. 9 e-f): with six coils, orientation + lateral control
    keeps the tip within the paper's 2.21 mm RMS of the centerline, with no wall contact at all,
    while the EKF closes the loop at 13 nT."""
    m = run_scenario(load_scenario(SCENARIOS / "case2_aortic_six_coils.yaml"), tmp_path / "six")
    assert m["status"] == "ok", m["message"]
    r = m["robots"]["catheter"]
    assert r["path_completed"]
    assert r["lateral_error_rms_m"] <= 2.21e-3
    assert r["collision_count"] == 0 and r["max_contact_force_N"] == 0.0
    assert r["tracking"]["closed_loop"] and r["tracking"]["position_rms_m"] < 0.22e-3
    assert r["tracking"]["orientation_rms_deg"] < 0.17
    assert not any(e["kind"] == "authority" for e in m["events"])

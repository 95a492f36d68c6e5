"""UR5 description (urdf/ur5.urdf), its DH kinematics and the add_ur5 plant builder.

Independent references: the published UR5 standard-DH parameter list (typed here again, not
imported), a hand-derived geometric closed form of the flange position/approach vector, the
published link masses, and the commanded joint targets of the PD loop.
"""
from __future__ import annotations

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.multibody.tree import JointActuatorIndex, RevoluteJoint
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from magdrake.models.ur5_kinematics import UR5_DH, dh_forward_kinematics
from magdrake.plant.arm import UR5_URDF_PATH, MagnetMount, add_ur5

# Published UR5 standard DH parameters (Universal Robots), m and rad.
D1, A2, A3, D4, D5, D6 = 0.089159, -0.425, -0.39225, 0.10915, 0.09465, 0.0823
JOINTS = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint",
          "wrist_1_joint", "wrist_2_joint", "wrist_3_joint"]
LINK_MASSES = {"shoulder_link": 3.7, "upper_arm_link": 8.393, "forearm_link": 2.275,
               "wrist_1_link": 1.219, "wrist_2_link": 1.219, "wrist_3_link": 0.1879}
# Published centres of mass, each in its DH frame i (UR "parameters for calculations of
# kinematics and dynamics"); the URDF link frame i is DH frame i-1 rotated by q_i, so the
# expected URDF value is (a_i, 0, d_i) + Rx(alpha_i) c_i.
COM_DH = [(0, -0.02561, 0.00193), (0.2125, 0, 0.11336), (0.15, 0, 0.0265),
          (0, -0.0018, 0.01634), (0, 0.0018, 0.01634), (0, 0, -0.001159)]
DH_ROWS = [(D1, 0, np.pi / 2), (0, A2, 0), (0, A3, 0), (D4, 0, np.pi / 2), (D5, 0, -np.pi / 2),
           (D6, 0, 0)]
EFFORT = [150.0, 150.0, 150.0, 28.0, 28.0, 28.0]


def closed_form_flange(q):
    """Flange position and approach (z) axis of the UR5, derived geometrically: joints 2-4
    move in the plane spanned by x1 = (c1, s1, 0), y1 = (0, 0, 1) with normal z1 = (s1, -c1, 0)."""
    c1, s1 = np.cos(q[0]), np.sin(q[0])
    t2, t23, t234 = q[1], q[1] + q[2], q[1] + q[2] + q[3]
    x1, y1, z1 = np.array([c1, s1, 0.0]), np.array([0.0, 0.0, 1.0]), np.array([s1, -c1, 0.0])
    z4 = np.sin(t234) * x1 - np.cos(t234) * y1
    z6 = -np.sin(q[4]) * (np.cos(t234) * x1 + np.sin(t234) * y1) + np.cos(q[4]) * z1
    p = (np.array([0.0, 0.0, D1]) + A2 * (np.cos(t2) * x1 + np.sin(t2) * y1)
         + A3 * (np.cos(t23) * x1 + np.sin(t23) * y1) + D4 * z1 + D5 * z4 + D6 * z6)
    return p, z6


def make_plant(time_step=1e-3, **kwargs):
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, time_step)
    handle = add_ur5(plant, **kwargs)
    return builder, plant, handle


# ----------------------------------------------------------------------------- DH module


def test_dh_table_matches_published_parameters():
    expected = np.array([[D1, 0, np.pi / 2], [0, A2, 0], [0, A3, 0],
                         [D4, 0, np.pi / 2], [D5, 0, -np.pi / 2], [D6, 0, 0]])
    np.testing.assert_array_equal(UR5_DH, expected)


def test_dh_fk_matches_geometric_closed_form():
    # Known zero pose: (a2 + a3, -(d4 + d6), d1 - d5).
    T0 = dh_forward_kinematics(np.zeros(6))
    np.testing.assert_allclose(T0[:3, 3], [A2 + A3, -(D4 + D6), D1 - D5], atol=1e-15)
    rng = np.random.default_rng(7)
    Q = rng.uniform(-2 * np.pi, 2 * np.pi, (50, 6))
    T = dh_forward_kinematics(Q)
    assert T.shape == (50, 4, 4)
    for q, Tk in zip(Q, T):
        p, z = closed_form_flange(q)
        np.testing.assert_allclose(Tk[:3, 3], p, atol=1e-14)
        np.testing.assert_allclose(Tk[:3, 2], z, atol=1e-14)
        np.testing.assert_allclose(Tk[:3, :3].T @ Tk[:3, :3], np.eye(3), atol=1e-14)
        np.testing.assert_array_equal(dh_forward_kinematics(q), Tk)


@pytest.mark.parametrize("bad", [np.zeros(5), np.zeros((3, 7)), np.full(6, np.nan)])
def test_dh_fk_rejects_bad_q(bad):
    with pytest.raises(ValueError, match="q must"):
        dh_forward_kinematics(bad)


# ----------------------------------------------------------------------------- URDF


def test_urdf_parses_strictly_with_actuated_revolute_joints_and_limits():
    plant = MultibodyPlant(1e-3)
    parser = Parser(plant)
    parser.SetStrictParsing()  # any parser warning becomes an error
    (instance,) = parser.AddModels(str(UR5_URDF_PATH))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base_link"))
    plant.Finalize()
    assert plant.num_positions() == 6 and plant.num_velocities() == 6
    assert plant.num_actuators() == 6
    for k, name in enumerate(JOINTS):
        joint = plant.GetJointByName(name, instance)
        assert isinstance(joint, RevoluteJoint)
        np.testing.assert_array_equal(joint.revolute_axis(), [0, 0, 1])
        assert joint.position_lower_limits()[0] == pytest.approx(-2 * np.pi, abs=1e-12)
        assert joint.position_upper_limits()[0] == pytest.approx(2 * np.pi, abs=1e-12)
        assert joint.velocity_upper_limits()[0] == pytest.approx(np.deg2rad(180.0), abs=1e-12)
        assert joint.velocity_lower_limits()[0] == pytest.approx(-np.deg2rad(180.0), abs=1e-12)
        actuator = plant.get_joint_actuator(JointActuatorIndex(k))
        assert actuator.joint().name() == name
        assert actuator.effort_limit() == EFFORT[k]
    plant.GetFrameByName("tool0", instance)


def test_inertias_valid_masses_and_coms_published():
    plant = MultibodyPlant(1e-3)
    (instance,) = Parser(plant).AddModels(str(UR5_URDF_PATH))
    plant.Finalize()
    for (name, mass), c, (d, a, alpha) in zip(LINK_MASSES.items(), COM_DH, DH_ROWS):
        body = plant.GetBodyByName(name, instance)
        M = body.default_spatial_inertia()
        assert M.get_mass() == pytest.approx(mass, rel=1e-12)
        ca, sa = np.cos(alpha), np.sin(alpha)
        Rx = np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])
        np.testing.assert_allclose(M.get_com(), np.array([a, 0, d]) + Rx @ np.array(c),
                                   atol=1e-9)
        assert M.IsPhysicallyValid()
        I = M.Shift(M.get_com()).CalcRotationalInertia().CopyToFullMatrix3()
        np.testing.assert_allclose(I, I.T, atol=1e-15)
        ev = np.linalg.eigvalsh(I)
        assert np.all(ev > 0), (name, ev)
        assert ev[0] + ev[1] >= ev[2], (name, ev)  # triangle inequality of principal moments


# ----------------------------------------------------------------------------- FK vs DH


def test_drake_fk_equals_dh_fk_200_random_configurations():
    X_WB = RigidTransform(RollPitchYaw(0.1, -0.2, 0.3), [-0.5, 0.2, 0.745])
    _, plant, arm = make_plant(X_WBase=X_WB)
    plant.Finalize()
    ctx = plant.CreateDefaultContext()
    rng = np.random.default_rng(20240601)
    Q = rng.uniform(-2 * np.pi, 2 * np.pi, (200, 6))
    T_ref = dh_forward_kinematics(Q)
    worst = worst_w = 0.0
    for q, T in zip(Q, T_ref):
        arm.set_positions(ctx, q)
        X_BT = plant.CalcRelativeTransform(ctx, arm.base_frame, arm.tool0).GetAsMatrix4()
        worst = max(worst, np.abs(X_BT - T).max())
        X_WT = arm.tool0_pose(ctx).GetAsMatrix4()
        worst_w = max(worst_w, np.abs(X_WT - X_WB.GetAsMatrix4() @ T).max())
    assert worst < 1e-12
    assert worst_w < 1e-12


# ----------------------------------------------------------------------------- builder


def test_two_arms_in_one_plant():
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, 1e-3)
    X_R = RigidTransform([0.0, 1.0, 0.0])
    left = add_ur5(plant, name="left", magnet=True)
    right = add_ur5(plant, name="right", X_WBase=X_R, magnet=True)
    with pytest.raises(ValueError, match="already a model instance"):
        add_ur5(plant, name="left")
    plant.Finalize()
    assert plant.GetModelInstanceName(left.model_instance) == "left"
    assert plant.GetModelInstanceName(right.model_instance) == "right"
    assert plant.num_positions() == 12 and plant.num_actuators() == 12
    assert plant.get_desired_state_input_port(right.model_instance).size() == 12
    ctx = plant.CreateDefaultContext()
    qL, qR = np.array([0.1, -1.0, 1.2, -0.3, 0.5, 0.2]), np.array([-0.4, -0.7, 0.9, 0.1, -0.6, 1.0])
    left.set_positions(ctx, qL)
    right.set_positions(ctx, qR)
    np.testing.assert_allclose(left.tool0_pose(ctx).GetAsMatrix4(), dh_forward_kinematics(qL),
                               atol=1e-12)
    np.testing.assert_allclose(right.tool0_pose(ctx).GetAsMatrix4(),
                               X_R.GetAsMatrix4() @ dh_forward_kinematics(qR), atol=1e-12)
    np.testing.assert_array_equal(right.get_positions(ctx), qR)


def test_builder_argument_errors(tmp_path):
    continuous = MultibodyPlant(0.0)
    with pytest.raises(ValueError, match="discrete plant"):
        add_ur5(continuous)
    add_ur5(continuous, position_control=False)  # torque-only arm is fine
    with pytest.raises(FileNotFoundError, match="urdf_path"):
        add_ur5(MultibodyPlant(1e-3), urdf_path=tmp_path / "missing.urdf")
    with pytest.raises(ValueError, match="kp"):
        add_ur5(MultibodyPlant(1e-3), kp=np.ones(5))
    with pytest.raises(ValueError, match="tool_axis"):
        MagnetMount(tool_axis=(0, 0, 0))
    with pytest.raises(ValueError, match="diameter"):
        MagnetMount(diameter=-0.05)


def test_magnet_pose_is_tool0_times_offset():
    tilted = (0.0, 1.0, 1.0)
    cases = [MagnetMount(), MagnetMount(offset=0.1, tool_axis=(0, 0, 1), moment_axis=tilted)]
    for mount in cases:
        _, plant, arm = make_plant(magnet=mount)
        plant.Finalize()
        ctx = plant.CreateDefaultContext()
        rng = np.random.default_rng(3)
        axis = np.asarray(mount.tool_axis, float) / np.linalg.norm(mount.tool_axis)
        m_axis = axis if mount.moment_axis is None else np.asarray(tilted) / np.sqrt(2.0)
        for q in rng.uniform(-np.pi, np.pi, (20, 6)):
            arm.set_positions(ctx, q)
            T = dh_forward_kinematics(q)
            X_WM = arm.magnet_pose(ctx)
            np.testing.assert_allclose(X_WM.translation(), T[:3, :3] @ (mount.offset * axis)
                                       + T[:3, 3], atol=1e-12)
            np.testing.assert_allclose(X_WM.rotation().matrix()[:, 2], T[:3, :3] @ m_axis,
                                       atol=1e-12)
            X_WT = arm.tool0_pose(ctx)
            np.testing.assert_allclose((X_WT @ arm.X_TM).GetAsMatrix4(), X_WM.GetAsMatrix4(),
                                       atol=1e-12)
    # Default magnet: 50 mm x 50 mm NdFeB (7500 kg/m^3) cylinder.
    _, plant, arm = make_plant(magnet=True)
    assert arm.magnet_body.default_mass() == pytest.approx(7500 * np.pi * 0.025**2 * 0.05,
                                                           rel=1e-12)


# ----------------------------------------------------------------------------- PD control


def simulate_step(q0, qd, *, feedforward=True, T=0.5, mass=1.0):
    """Hold [qd, 0] on the desired-state port from rest at q0; returns times and q(t)."""
    builder, plant, arm = make_plant(magnet=MagnetMount(mass=mass))
    plant.Finalize()
    ctx0 = plant.CreateDefaultContext()
    arm.set_positions(ctx0, qd)
    u_ff = arm.gravity_feedforward(ctx0) if feedforward else np.zeros(6)
    qd_src = builder.AddSystem(ConstantVectorSource(np.concatenate([qd, np.zeros(6)])))
    builder.Connect(qd_src.get_output_port(), arm.desired_state_input_port())
    ff_src = builder.AddSystem(ConstantVectorSource(u_ff))
    builder.Connect(ff_src.get_output_port(), arm.actuation_input_port())
    sim = Simulator(builder.Build())
    pctx = plant.GetMyMutableContextFromRoot(sim.get_mutable_context())
    arm.set_positions(pctx, q0)
    ts = np.arange(0.0, T + 1e-9, 0.005)
    Q = []
    for t in ts:
        sim.AdvanceTo(t)
        Q.append(arm.get_positions(pctx))
    return ts, np.array(Q), plant, arm, pctx


def test_position_control_tracks_step_with_magnet():
    q0 = np.array([0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0.0])
    dq = np.array([0.05, -0.04, 0.03, -0.05, 0.06, -0.03])  # distinct: checks port ordering
    ts, Q, *_ = simulate_step(q0, q0 + dq)
    assert np.abs(Q[-1] - (q0 + dq)).max() < 1e-3


def test_single_joint_step_settles_in_02s_without_overshoot():
    q0 = np.array([0.0, -0.3, 0.4, -0.5, 0.6, 0.0])  # arm near horizontal: heavy shoulder load
    step = 0.02
    ts, Q, *_ = simulate_step(q0, q0 + step * np.eye(6)[1])
    e = Q[:, 1] - (q0[1] + step)
    assert abs(e[ts.searchsorted(0.2)]) < 0.02 * step
    assert e.max() < 0.01 * step  # no overshoot beyond 1 % of the step


def test_pd_without_feedforward_sags_by_gravity_over_kp():
    # Static equilibrium of u = Kp (q_d - q): Kp (q_d - q) = -tau_g(q).
    q0 = np.array([0.0, -0.3, 0.4, -0.5, 0.6, 0.0])
    ts, Q, plant, arm, pctx = simulate_step(q0, q0, feedforward=False, T=1.0)
    tau_g = plant.CalcGravityGeneralizedForces(pctx)
    expected = q0 + np.array([tau_g[j.velocity_start()] for j in arm.joints]) / arm.kp
    np.testing.assert_allclose(Q[-1], expected, atol=2e-6)
    assert abs(Q[-1, 1] - q0[1]) > 1e-3  # the sag is real, hence the feed-forward

"""A UR5 arm in a MultibodyPlant, optionally carrying an actuating permanent magnet.

The arm is loaded from ``urdf/ur5.urdf`` (standard-DH link frames, see urdf/README.md), welded
to the world at ``X_WBase`` and driven by Drake's PD-controlled joint actuators: for a discrete
plant each actuator applies (Drake, JointActuator / PdControllerGains)

    u = clamp(Kp (q_d - q) + Kd (v_d - v) + u_ff, -effort_limit, effort_limit),

implicitly in the discrete solver, with [q_d, v_d] on the model instance's desired-state input
port and u_ff on its actuation input port (zero when unconnected). The PD does not cancel
gravity: a static error tau_g / Kp remains (about 5 mrad at the shoulder with the default
gains) unless u_ff = ``UR5Handle.gravity_feedforward(...)`` is supplied.

The magnet frame M has its origin at the magnet centre, ``offset`` metres beyond the flange
along ``tool_axis`` (tool0 frame), and its z axis along the magnetic moment: X_TM =
[R(moment_axis -> z), offset * tool_axis]. Default offset 0.08089 m along tool x is the
reference simulator's use-case-I mount (shared/reference notes).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.geometry import Cylinder
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.parsing import Parser
from pydrake.multibody.tree import PdControllerGains, SpatialInertia

from ..models.ur5_kinematics import UR5_JOINT_NAMES
from ..models.vectors import unit_vector

__all__ = [
    "UR5_URDF_PATH",
    "UR5_DEFAULT_KP",
    "UR5_DEFAULT_KD",
    "NDFEB_DENSITY",
    "MagnetMount",
    "UR5Handle",
    "add_ur5",
    "ur5_urdf_path",
]

# urdf/ lives at the repository top level, two levels above this package directory.
UR5_URDF_PATH = Path(__file__).resolve().parents[2] / "urdf" / "ur5.urdf"

# Default joint PD gains (N m/rad, N m s/rad), Kp_i = I_i wn_i^2 and Kd_i = 2 zeta_i I_i wn_i,
# i.e. a decoupled second-order loop per joint. I_i: the largest mass-matrix diagonal M_ii over
# 2000 random configurations with a 1 kg, 50 x 50 mm magnet 0.08089 m beyond the flange
# (4.63, 4.55, 1.05, 0.056, 0.0174, 0.0070 kg m^2), rounded up. At smaller inertia each loop is
# more damped (slow pole ~ Kp/Kd). The light wrists get higher wn and zeta = 1.5 so that the
# inertial coupling from the heavy joints does not make them overshoot.
# Measured step response (dt = 1e-3, 1 kg magnet, gravity feed-forward; urdf/README.md):
# 2 % settling <= 0.165 s on every joint, no overshoot for single-joint steps.
_DESIGN_INERTIA = np.array([4.7, 4.6, 1.1, 0.06, 0.02, 0.008])
_DESIGN_WN = np.array([50.0, 50.0, 60.0, 150.0, 200.0, 250.0])
_DESIGN_ZETA = np.array([1.0, 1.0, 1.2, 1.5, 1.5, 1.5])
UR5_DEFAULT_KP = _DESIGN_INERTIA * _DESIGN_WN**2
UR5_DEFAULT_KD = 2.0 * _DESIGN_ZETA * _DESIGN_INERTIA * _DESIGN_WN
UR5_DEFAULT_KP.setflags(write=False)
UR5_DEFAULT_KD.setflags(write=False)

# Actuator names given by the <transmission> elements of urdf/ur5.urdf, in joint order (this is
# also their JointActuatorIndex order, hence the desired-state port order).
_ACTUATOR_NAMES = tuple(j.replace("_joint", "_motor") for j in UR5_JOINT_NAMES)

# Sintered NdFeB, kg/m^3 (typical datasheet value 7.4-7.6 g/cm^3).
NDFEB_DENSITY = 7500.0


def ur5_urdf_path() -> Path:
    """Path of urdf/ur5.urdf; FileNotFoundError if the repository's urdf/ folder is absent."""
    if not UR5_URDF_PATH.is_file():
        raise FileNotFoundError(
            f"UR5 description not found at {UR5_URDF_PATH}: magdrake expects the repository's "
            "top-level urdf/ folder next to the magdrake package (an installed wheel does not "
            "ship it); pass urdf_path= to add_ur5 to use another copy"
        )
    return UR5_URDF_PATH


@dataclass(frozen=True)
class MagnetMount:
    """An axially magnetised cylindrical permanent magnet mounted on the UR5 flange (tool0).

    offset: distance (m) from the flange origin to the magnet centre along ``tool_axis``.
    tool_axis: direction of the offset in the tool0 frame (normalised).
    moment_axis: moment direction in the tool0 frame (normalised); None = ``tool_axis``.
        The magnet frame's z axis and the cylinder axis lie along it.
    diameter, length: cylinder size (m). mass: kg; None = NDFEB_DENSITY * volume.
    """

    offset: float = 0.08089
    tool_axis: tuple = (1.0, 0.0, 0.0)
    moment_axis: tuple | None = None
    diameter: float = 0.05
    length: float = 0.05
    mass: float | None = None
    name: str = "magnet"

    def __post_init__(self):
        if not np.isfinite(self.offset):
            raise ValueError(f"MagnetMount.offset must be finite (m), got {self.offset!r}")
        unit_vector(self.tool_axis, "MagnetMount.tool_axis", tol=1e-12)
        if self.moment_axis is not None:
            unit_vector(self.moment_axis, "MagnetMount.moment_axis", tol=1e-12)
        for fname in ("diameter", "length"):
            val = getattr(self, fname)
            if not (np.isfinite(val) and val > 0):
                raise ValueError(f"MagnetMount.{fname} must be a positive length (m), got {val!r}")
        if self.mass is not None and not (np.isfinite(self.mass) and self.mass > 0):
            raise ValueError(f"MagnetMount.mass must be positive (kg) or None, got {self.mass!r}")
        if not self.name:
            raise ValueError("MagnetMount.name must be a non-empty string")

    @property
    def mass_kg(self) -> float:
        """Mass used for the body: ``mass``, or NdFeB density x pi (d/2)^2 L."""
        if self.mass is not None:
            return float(self.mass)
        return NDFEB_DENSITY * np.pi * (0.5 * self.diameter) ** 2 * self.length

    def X_TM(self) -> RigidTransform:
        """Pose of the magnet frame M in tool0: z_M = moment axis, origin offset * tool_axis."""
        t = unit_vector(self.tool_axis, "MagnetMount.tool_axis", tol=1e-12)
        m = t if self.moment_axis is None else unit_vector(self.moment_axis, "MagnetMount.moment_axis", tol=1e-12)
        return RigidTransform(RotationMatrix.MakeFromOneVector(m, 2), self.offset * t)


@dataclass(frozen=True)
class UR5Handle:
    """What ``add_ur5`` added. Joint/actuator tuples are in UR5_JOINT_NAMES order, which is the
    model instance's actuator order (desired-state port = [q_d (6), v_d (6)])."""

    plant: object
    name: str
    model_instance: object           # ModelInstanceIndex
    joints: tuple                    # 6 RevoluteJoint
    actuators: tuple                 # 6 JointActuator
    base_frame: object               # Frame base_link (DH frame 0)
    tool0: object                    # Frame tool0 (flange, DH frame 6)
    X_WBase: RigidTransform
    kp: np.ndarray | None            # PD gains, None when not position controlled
    kd: np.ndarray | None
    magnet: MagnetMount | None = None
    magnet_body: object | None = None  # RigidBody, frame M (z = moment axis)
    X_TM: RigidTransform | None = None
    moment_axis_M: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))

    def get_positions(self, context) -> np.ndarray:
        """Joint angles q (6,) in rad from a plant context."""
        return np.array([j.get_angle(context) for j in self.joints])

    def set_positions(self, context, q) -> None:
        """Set joint angles q (6,) in a plant context (velocities untouched)."""
        q = np.asarray(q, dtype=float)
        if q.shape != (6,):
            raise ValueError(f"q must have shape (6,), got {q.shape}")
        for j, qi in zip(self.joints, q):
            j.set_angle(context, qi)

    def desired_state_input_port(self):
        """Plant input port taking [q_d, v_d] (12,) for this arm's PD-controlled actuators."""
        return self.plant.get_desired_state_input_port(self.model_instance)

    def actuation_input_port(self):
        """Plant input port for this arm's feed-forward torques u_ff (6,), N m."""
        return self.plant.get_actuation_input_port(self.model_instance)

    def state_output_port(self):
        """Plant output port with this arm's state [q, v] (12,)."""
        return self.plant.get_state_output_port(self.model_instance)

    def tool0_pose(self, context) -> RigidTransform:
        """X_W,tool0 from a plant context."""
        return self.tool0.CalcPoseInWorld(context)

    def magnet_pose(self, context) -> RigidTransform:
        """X_WM of the magnet frame (z = moment direction); ValueError without a magnet."""
        if self.magnet_body is None:
            raise ValueError(f"arm {self.name!r} has no magnet mounted")
        return self.plant.EvalBodyPoseInWorld(context, self.magnet_body)

    def gravity_feedforward(self, context) -> np.ndarray:
        """Actuator torques (6,) cancelling gravity at the context's configuration:
        u_ff,k = -tau_g[dof of joint k], tau_g = plant.CalcGravityGeneralizedForces (which, for
        a serial arm welded to the world, depends on this arm's joints and payload only)."""
        tau_g = self.plant.CalcGravityGeneralizedForces(context)
        return np.array([-tau_g[j.velocity_start()] for j in self.joints])


def _gains(value, default, what: str, allow_zero: bool) -> np.ndarray:
    g = np.array(default if value is None else value, dtype=float)
    if g.shape == ():
        g = np.full(6, float(g))
    if g.shape != (6,) or not np.all(np.isfinite(g)):
        raise ValueError(f"{what} must be a finite scalar or shape (6,), got {np.shape(value)}")
    if np.any(g < 0) or (not allow_zero and np.any(g == 0)):
        raise ValueError(f"{what} must be {'non-negative' if allow_zero else 'positive'}, got {g}")
    return g


def add_ur5(
    plant,
    *,
    name: str = "ur5",
    X_WBase: RigidTransform = RigidTransform(),
    magnet: MagnetMount | bool | None = None,
    position_control: bool = True,
    kp=None,
    kd=None,
    urdf_path=None,
) -> UR5Handle:
    """Add a UR5 named ``name`` (its model instance), base_link welded to the world at X_WBase.

    magnet: a MagnetMount (True = MagnetMount()) to weld a magnet body, named
        ``magnet.name`` in this model instance, to tool0 at ``MagnetMount.X_TM()``.
    position_control: give the six actuators PD gains kp, kd (default UR5_DEFAULT_KP/KD;
        scalar or (6,)); requires a discrete plant. False leaves pure torque actuators.
    Must be called before ``plant.Finalize()``; several arms may share a plant (distinct names).
    """
    if plant.is_finalized():
        raise ValueError("plant must not be finalized: call add_ur5 before plant.Finalize()")
    if not isinstance(name, str) or not name:
        raise ValueError(f"name must be a non-empty string, got {name!r}")
    if plant.HasModelInstanceNamed(name):
        raise ValueError(f"name {name!r} is already a model instance in this plant; pick another")
    if not isinstance(X_WBase, RigidTransform):
        raise ValueError(f"X_WBase must be a pydrake RigidTransform, got {type(X_WBase).__name__}")
    if magnet is True:
        magnet = MagnetMount()
    elif magnet is False:
        magnet = None
    if magnet is not None and not isinstance(magnet, MagnetMount):
        raise ValueError(f"magnet must be a MagnetMount, True/False or None, got {magnet!r}")
    if position_control:
        if not plant.time_step() > 0:
            raise ValueError(
                "position_control=True needs a discrete plant (time_step > 0): Drake's "
                "PD-controlled actuators are discrete-only; use position_control=False"
            )
        kp_arr = _gains(kp, UR5_DEFAULT_KP, "kp", allow_zero=False)
        kd_arr = _gains(kd, UR5_DEFAULT_KD, "kd", allow_zero=True)
    else:
        if kp is not None or kd is not None:
            raise ValueError("kp/kd given but position_control=False")
        kp_arr = kd_arr = None

    path = Path(urdf_path) if urdf_path is not None else ur5_urdf_path()
    if not path.is_file():
        raise FileNotFoundError(f"urdf_path {str(path)!r} is not a file")
    parser = Parser(plant)
    parser.SetAutoRenaming(True)  # a second "ur5" parses as "ur5(1)" before being renamed
    (instance,) = parser.AddModels(str(path))
    plant.RenameModelInstance(instance, name)

    base = plant.GetFrameByName("base_link", instance)
    plant.WeldFrames(plant.world_frame(), base, X_WBase)
    joints = tuple(plant.GetJointByName(j, instance) for j in UR5_JOINT_NAMES)
    actuators = tuple(plant.GetJointActuatorByName(a, instance) for a in _ACTUATOR_NAMES)
    for a, j in zip(actuators, joints):
        if a.joint().index() != j.index():
            raise RuntimeError(f"actuator {a.name()!r} does not drive {j.name()!r}; check {path}")
    if [int(a.index()) for a in actuators] != sorted(int(a.index()) for a in actuators):
        raise RuntimeError(f"actuators in {path} are not declared in joint order")
    if position_control:
        for a, p, d in zip(actuators, kp_arr, kd_arr):
            a.set_controller_gains(PdControllerGains(p=p, d=d))
    tool0 = plant.GetFrameByName("tool0", instance)

    magnet_body = X_TM = None
    if magnet is not None:
        radius = 0.5 * magnet.diameter
        M_MMo = SpatialInertia.SolidCylinderWithMass(
            magnet.mass_kg, radius, magnet.length, np.array([0.0, 0.0, 1.0]))
        magnet_body = plant.AddRigidBody(magnet.name, instance, M_MMo)
        if plant.geometry_source_is_registered():
            # North half (+z, along the moment) red, south half blue.
            half = Cylinder(radius, 0.5 * magnet.length)
            for sign, label, rgba in ((1.0, "north", [0.8, 0.15, 0.15, 1.0]),
                                      (-1.0, "south", [0.15, 0.3, 0.8, 1.0])):
                plant.RegisterVisualGeometry(
                    magnet_body, RigidTransform([0.0, 0.0, sign * 0.25 * magnet.length]), half,
                    f"{magnet.name}_{label}", np.array(rgba))
        X_TM = magnet.X_TM()
        plant.WeldFrames(tool0, magnet_body.body_frame(), X_TM)

    return UR5Handle(
        plant=plant, name=name, model_instance=instance, joints=joints, actuators=actuators,
        base_frame=base, tool0=tool0, X_WBase=X_WBase, kp=kp_arr, kd=kd_arr, magnet=magnet,
        magnet_body=magnet_body, X_TM=X_TM,
    )

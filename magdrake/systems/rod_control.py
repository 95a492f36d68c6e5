"""Continuum-robot control (paper section III.C.2): input devices, command files, insertion drive,
tip state, steering + actuator allocation, logged signals.

Signal flow (one controlled rod)::

    CommandSource ("command", 4) --+--> InsertionDrive --> plant desired_state (rod instance)
       ^ (tip_state: operator,     |
       |  path follower)           +--> RodController --> coil currents | arm desired states
    RodTipState <-- plant body_poses         ^ tip_state
         |                                   |
         +--> TipStateOverride (magnetic tracking closing the loop: q from the drive, the
              pose from the estimator's [p_m, m_hat]) --+

Command vector (every input device): ``u = [insertion, d_x, d_y, d_z]``.  ``insertion`` is a
speed (m/s, ``insertion_mode = "velocity"``) or a position of the insertion coordinate (m,
``"position"``); ``d`` is the commanded field direction at the tip (``direction_kind =
"field"``) or the desired tip heading (``"heading"``), any non-zero length.  A new input device
(joystick, haptic device) is a :class:`CommandSource` subclass implementing
``_next_command``; nothing else changes.

Command files (CSV, :func:`read_command_file`): header ``time_s,insertion_m_per_s|insertion_m,
field_x,field_y,field_z`` (or ``heading_x,...``), one row per change, first row at t = 0, times
strictly increasing; the command is held (zero-order hold) from a row's time to the next row.
Every device records the commands it produced at the control ticks in this format
(:class:`CommandRecorder`, 17 significant digits), so replaying a recorded file reproduces the
run exactly: the replay device outputs, at every tick, the very value recorded at that tick.

Timing.  All control systems update by periodic unrestricted events at the control period T:
the device at offset 0, the insertion drive and the controller one plant step later (they read
the device's new command), so a command sampled at tick t_k acts from t_k + dt on.  Everything
is deterministic: same inputs, same run.

Steering (``RodController``), per control tick, with the tip magnet m (along the tip heading h)
at p:
  * field steering (open loop, paper validation I and use case I): b* = B_ref d / |d|, the
    desired heading is d;
  * heading steering: e = angle(h, d) unit(h x d) (eq. 31, ``models.pid.orientation_error``),
    tau* = PID(e), projected normal to m (tau = m x b has no component along m) and clamped;
  * force rows: none (force uncontrolled, "the magnetic force is not controlled" - paper), zero
    (f* = 0, validation I), or lateral: f* = PID(e_lat), e_lat = the part of (c - p) normal to
    the path tangent at the closest path point c.
Allocation: coils -> bounded least squares currents (``ElectromagnetAllocator``, eq. 34 for
"torque"); arm-held magnet -> damped least-squares joint steps through the arm Jacobian
(``PermanentMagnetAllocator``, eq. 33 for "torque"), ramped over the period as in
``PermanentMagnetAllocation``.
"""
from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem

from ..models.dipole import dipole_field_and_gradient
from ..models.field_ops import force_matrix, gradient_to_g5
from ..models.pid import PID, orientation_error
from ..models.rod_commands import (DIRECTION_COLUMNS, INSERTION_COLUMNS, CommandFileError, CommandTable,
                                   command_file_header, command_file_row, read_command_file,
                                   resolve_command_file, write_command_file)
from ..models.vectors import unit_vector

__all__ = [
    "COMMAND_SIZE",
    "TIP_STATE_SIZE",
    "CommandFileError",
    "CommandTable",
    "read_command_file",
    "write_command_file",
    "resolve_command_file",
    "CommandRecorder",
    "CommandSource",
    "ReplayCommandSource",
    "KeyboardCommandSource",
    "OperatorCommandSource",
    "PathFollowingSource",
    "InsertionDrive",
    "RodTipState",
    "TipStateOverride",
    "RodController",
    "CurrentBackend",
    "ArmBackend",
    "RodSignals",
    "RodSignalSpec",
    "bend_direction",
    "angle_deg",
]

COMMAND_SIZE = 4
#: tip_state layout: tip position (3), tip heading (3), insertion coordinate q (1), controlled
#: magnet position (3) and world moment (3).
TIP_STATE_SIZE = 13


def angle_deg(a, b) -> np.ndarray:
    """Angle between row vectors a and b (N, 3) or (3,), degrees, atan2(|a x b|, a . b)."""
    a = np.atleast_2d(np.asarray(a, float))
    b = np.atleast_2d(np.asarray(b, float))
    c = np.einsum("ij,ij->i", a, b)
    s = np.linalg.norm(np.cross(a, b), axis=1)
    return np.degrees(np.arctan2(s, c))


def bend_direction(axis, bend_deg: float, plane_deg: float, basis=None) -> np.ndarray:
    """Unit direction at ``bend_deg`` from ``axis`` in the plane at ``plane_deg`` about it.

    d = cos(b) e0 + sin(b) (cos(p) e1 + sin(p) e2), with e0 = axis and (e1, e2) ``basis`` (two
    unit vectors normal to the axis; default: any right-handed pair).  Negative b bends the
    other way (bidirectional bending).
    """
    e0 = unit_vector(axis, "axis", dim=3, tol=1e-12)
    if basis is None:
        helper = np.eye(3)[int(np.argmin(np.abs(e0)))]
        e1 = unit_vector(np.cross(e0, np.cross(helper, e0)), "basis", dim=3, tol=1e-12)
        e2 = np.cross(e0, e1)
    else:
        e1, e2 = (np.asarray(b, float) for b in basis)
    b, p = math.radians(bend_deg), math.radians(plane_deg)
    return math.cos(b) * e0 + math.sin(b) * (math.cos(p) * e1 + math.sin(p) * e2)


class CommandRecorder:
    """Appends the commands a device produced to a CSV, one row per change (and the first)."""

    def __init__(self, path: str | Path, insertion_mode: str, direction_kind: str):
        self.path = Path(path)
        self._file = open(self.path, "w", buffering=1)
        self._file.write(command_file_header(insertion_mode, direction_kind) + "\n")
        self._last = None
        self.rows = 0

    def record(self, t: float, u) -> None:
        u = np.asarray(u, float)
        if self._file is None or (self._last is not None and np.array_equal(u, self._last)):
            return
        self._file.write(command_file_row(t, u) + "\n")
        self._last = u.copy()
        self.rows += 1

    def close(self):
        if self._file is not None:
            self._file.close()
            self._file = None


# =============================================================================================
# Input devices
# =============================================================================================
@dataclass
class _DeviceState:
    command: np.ndarray
    memory: dict = field(default_factory=dict)


class CommandSource(LeafSystem):
    """Base class of input devices: a periodic update produces the command vector (port ``command``).

    Subclasses implement ``_next_command(context, t, memory) -> (4,)``; ``memory`` is a dict kept
    in the context's abstract state (deep-copied per update), so a device is deterministic and
    restartable.  Each produced command is passed to the optional :class:`CommandRecorder`.
    """

    def __init__(self, period: float, insertion_mode: str, direction_kind: str, initial_command,
                 *, recorder: CommandRecorder | None = None, offset: float = 0.0, memory: dict | None = None):
        super().__init__()
        if insertion_mode not in ("velocity", "position"):
            raise ValueError(f"insertion_mode must be 'velocity' or 'position', got {insertion_mode!r}")
        if direction_kind not in DIRECTION_COLUMNS:
            raise ValueError(f"direction_kind must be 'field' or 'heading', got {direction_kind!r}")
        self.period = float(period)
        self.insertion_mode = insertion_mode
        self.direction_kind = direction_kind
        self.recorder = recorder
        u0 = np.asarray(initial_command, float)
        if u0.shape != (COMMAND_SIZE,):
            raise ValueError(f"initial_command must have {COMMAND_SIZE} values, got {u0.shape}")
        self._state = self.DeclareAbstractState(AbstractValue.Make(_DeviceState(u0.copy(), dict(memory or {}))))
        self.DeclarePeriodicUnrestrictedUpdateEvent(self.period, offset, self._update)
        self.DeclareVectorOutputPort("command", COMMAND_SIZE, self._calc,
                                     prerequisites_of_calc={self.all_state_ticket()})

    def _calc(self, context, output):
        output.SetFromVector(context.get_abstract_state(self._state).get_value().command)

    def _update(self, context, state):
        s = copy.deepcopy(context.get_abstract_state(self._state).get_value())
        t = context.get_time()
        u = np.asarray(self._next_command(context, t, s.memory), float).reshape(COMMAND_SIZE)
        s.command = u
        if self.recorder is not None:
            self.recorder.record(t, u)
        state.get_mutable_abstract_state(self._state).set_value(s)

    def _next_command(self, context, t: float, memory: dict) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError


class ReplayCommandSource(CommandSource):
    """Replays a :class:`CommandTable` (zero-order hold at the control ticks).

    ``initial_command`` is the output before the first tick (default: the first row); give the
    recording device's initial command for a log identical to the recorded run's at t = 0.
    """

    def __init__(self, table: CommandTable, period: float, *, initial_command=None, recorder=None,
                 offset: float = 0.0):
        self.table = table
        u0 = table.at(0.0) if initial_command is None else initial_command
        super().__init__(period, table.insertion_mode, table.direction_kind, u0, recorder=recorder, offset=offset)

    def _next_command(self, context, t, memory):
        return self.table.at(t)


class KeyboardCommandSource(CommandSource):
    """Meshcat keyboard and sliders (velocity insertion, field or heading direction).

    Buttons (key codes): "Advance (W)" KeyW, "Stop (X)" KeyX, "Retract (S)" KeyS set the insertion
    to +speed, 0, -speed.  Sliders: "Insertion speed (mm/s)" (keys Z/C), "Bend angle (deg)"
    (keys A/D, -180..180: bidirectional bending away from the reference axis) and "Bend plane
    (deg)" (keys Q/E, the plane about the axis).  The direction is
    ``bend_direction(axis, bend, plane, basis)``.  Controls already in the Meshcat (an earlier run
    in the same session) are reused; only clicks after construction count.  Works with any object
    offering Meshcat's AddButton/GetButtonClicks/AddSlider/GetSliderValue.
    """

    BUTTONS = (("Advance (W)", "KeyW", 1.0), ("Stop (X)", "KeyX", 0.0), ("Retract (S)", "KeyS", -1.0))
    SPEED = "Insertion speed (mm/s)"
    BEND = "Bend angle (deg)"
    PLANE = "Bend plane (deg)"

    def __init__(self, meshcat, period: float, axis, basis, *, speed: float, max_speed: float,
                 angle_step_deg: float = 5.0, direction_kind: str = "field", initial_bend_deg: float = 0.0,
                 initial_command=None, recorder=None, offset: float = 0.0):
        self.meshcat = meshcat
        self.axis = unit_vector(axis, "axis", dim=3, tol=1e-12)
        self.basis = basis
        buttons = set(meshcat.GetButtonNames()) if hasattr(meshcat, "GetButtonNames") else set()
        sliders = set(meshcat.GetSliderNames()) if hasattr(meshcat, "GetSliderNames") else set()
        clicks = {}
        for name, key, _ in self.BUTTONS:
            if name not in buttons:  # an existing control (an earlier run in this session) is reused
                meshcat.AddButton(name, key)
            clicks[name] = int(meshcat.GetButtonClicks(name))  # only clicks from now on count
        vmax_mm = 1e3 * float(max_speed)
        for name, lo, hi, step, value, keys in (
                (self.SPEED, 0.0, vmax_mm, 1.0, min(1e3 * float(speed), vmax_mm), ("KeyZ", "KeyC")),
                (self.BEND, -180.0, 180.0, float(angle_step_deg), float(initial_bend_deg), ("KeyA", "KeyD")),
                (self.PLANE, -180.0, 180.0, float(angle_step_deg), 0.0, ("KeyQ", "KeyE"))):
            if name not in sliders:
                meshcat.AddSlider(name, lo, hi, step, value, *keys)
        d0 = bend_direction(self.axis, initial_bend_deg, 0.0, basis)
        memory = {"clicks": clicks, "mode": 0.0}
        u0 = np.concatenate([[0.0], d0]) if initial_command is None else initial_command
        super().__init__(period, "velocity", direction_kind, u0, recorder=recorder, offset=offset, memory=memory)

    def _next_command(self, context, t, memory):
        mc = self.meshcat
        for name, _, mode in self.BUTTONS:
            n = int(mc.GetButtonClicks(name))
            if n > memory["clicks"][name]:
                memory["mode"] = mode
            memory["clicks"][name] = n
        v = 1e-3 * float(mc.GetSliderValue(self.SPEED)) * memory["mode"]
        d = bend_direction(self.axis, float(mc.GetSliderValue(self.BEND)), float(mc.GetSliderValue(self.PLANE)),
                           self.basis)
        return np.concatenate([[v], d])


class OperatorCommandSource(CommandSource):
    """A scripted teleoperator that aims the tip at targets, one after the other (field steering).

    It watches the true tip (input ``tip_state``) as a user watches the screen.  Per target:
    advance at ``speed`` while commanding the field ahead of the tip towards the target,
    d = cos(a) h + sin(a) w (h tip heading, w the unit normal to h towards the target,
    a = min(90 deg, 3 angle(h, target - tip)): up to the deviation of maximum torque); when the
    tip is within ``radius`` it dwells, else it gives the target up once the tip has passed its
    depth along ``axis`` by ``radius``, reached ``max_insertion``, or after ``timeout``; then it
    retracts with a straight field (d = axis) to ``home`` and dwells before the next target.
    Reached targets and give-ups go to ``events``.
    """

    def __init__(self, period: float, targets: Sequence[tuple[str, np.ndarray]], axis, *, speed: float,
                 retract_speed: float, home: float, radius: float, max_insertion: float, timeout: float,
                 dwell: float, events=None, initial_command=None, recorder=None, offset: float = 0.0):
        self.targets = [(n, np.asarray(p, float)) for n, p in targets]
        if not self.targets:
            raise ValueError("the operator needs at least one target")
        self.axis = unit_vector(axis, "axis", dim=3, tol=1e-12)
        self.speed, self.retract_speed = float(speed), float(retract_speed)
        self.home, self.radius = float(home), float(radius)
        self.max_insertion, self.timeout, self.dwell = float(max_insertion), float(timeout), float(dwell)
        self.events = events
        memory = {"k": 0, "phase": "advance", "since": 0.0}
        u0 = np.concatenate([[0.0], self.axis]) if initial_command is None else initial_command
        super().__init__(period, "velocity", "field", u0, recorder=recorder, offset=offset, memory=memory)
        self._tip = self.DeclareVectorInputPort("tip_state", TIP_STATE_SIZE)

    def _event(self, t, text):
        if self.events is not None:
            self.events.add(t, "operator", text)

    def _next_command(self, context, t, mem):
        x = self._tip.Eval(context)
        p, h, q = x[0:3], x[3:6] / np.linalg.norm(x[3:6]), float(x[6])
        straight = np.concatenate([[0.0], self.axis])
        if mem["phase"] == "done":
            return straight
        name, target = self.targets[mem["k"]]
        if mem["phase"] == "advance":
            r = target - p
            dist = float(np.linalg.norm(r))
            if dist <= self.radius:
                mem.update(phase="dwell_target", since=t)
                self._event(t, f"reached {name} (tip {1e3 * dist:.2f} mm from it)")
            elif ((p - target) @ self.axis > self.radius or q >= self.max_insertion - 1e-6
                  or t - mem["since"] > self.timeout):
                mem.update(phase="retract", since=t)
                self._event(t, f"gave {name} up (tip {1e3 * dist:.1f} mm from it)")
            else:
                u = r / dist
                w = u - (u @ h) * h
                nw = np.linalg.norm(w)
                if nw < 1e-9:
                    return np.concatenate([[self.speed], h])
                a = min(math.pi / 2, 3.0 * math.atan2(nw, u @ h))
                return np.concatenate([[self.speed], math.cos(a) * h + math.sin(a) * w / nw])
        if mem["phase"] == "dwell_target":
            if t - mem["since"] >= self.dwell:
                mem.update(phase="retract", since=t)
            else:
                return np.concatenate([[0.0], self._last_direction(context)])
        if mem["phase"] == "retract":
            if q <= self.home + 1e-4:
                mem.update(phase="dwell_home", since=t)
            else:
                return np.concatenate([[-self.retract_speed], self.axis])
        if mem["phase"] == "dwell_home":
            if t - mem["since"] >= self.dwell:
                if mem["k"] + 1 >= len(self.targets):
                    mem.update(phase="done", since=t)
                else:
                    mem.update(k=mem["k"] + 1, phase="advance", since=t)
            return straight
        return straight

    def _last_direction(self, context):
        return context.get_abstract_state(self._state).get_value().command[1:4]


class PathFollowingSource(CommandSource):
    """Autonomous command: constant insertion speed, desired heading = path tangent at the tip.

    The tip's arc length along the path is s = q - q_ref (q the insertion coordinate; q_ref the
    insertion at which the straight rod's tip is at the path start).  Output [v, t(s)] with
    v = ``speed`` until s reaches the path length, then 0 (heading held at the end tangent).
    """

    def __init__(self, path, q_ref: float, speed: float, period: float, *, initial_direction=None, recorder=None,
                 offset: float = 0.0):
        self.path = path
        self.q_ref = float(q_ref)
        self.speed = float(speed)
        d0 = path.tangent_at_arclength(0.0)[0] if initial_direction is None else unit_vector(initial_direction, dim=3, tol=1e-12)
        super().__init__(period, "velocity", "heading", np.concatenate([[0.0], d0]), recorder=recorder,
                         offset=offset)
        self._tip = self.DeclareVectorInputPort("tip_state", TIP_STATE_SIZE)

    def _next_command(self, context, t, memory):
        q = float(self._tip.Eval(context)[6])
        s = q - self.q_ref
        v = self.speed if s < self.path.total_length else 0.0
        return np.concatenate([[v], self.path.tangent_at_arclength(max(s, 0.0))[0]])


# =============================================================================================
# Insertion drive and tip state
# =============================================================================================
@dataclass
class _DriveState:
    q_prev: float
    q_next: float
    t0: float


class InsertionDrive(LeafSystem):
    """Desired state of a rod's PD actuators: insertion ramp from the command, rest shape elsewhere.

    At each tick t_k (period T): velocity mode q_{k+1} = clip(q_k + clip(u, +-v_max) T, q_min,
    q_max); position mode q_{k+1} = q_k + clip(clip(u, q_min, q_max) - q_k, +-v_max T).  Between
    ticks q_d(t) = q_k + (q_{k+1} - q_k)(t - t_k)/T with the velocity feed-forward
    v_d = (q_{k+1} - q_k)/T, so the PD (plant/continuum_robot.py) tracks a continuous ramp.
    Elastic joints get q_d = v_d = 0 (straight rest shape).  Output ``desired_state`` (2 n_u).
    """

    def __init__(self, plant, handle, *, period: float, offset: float, mode: str, max_speed: float,
                 q_min: float, q_max: float, q0: float):
        super().__init__()
        from ..plant.continuum_robot import desired_state

        if handle.insertion_joint is None:
            raise ValueError(f"rod '{handle.name}' has a fixed base: nothing to drive")
        if mode not in ("velocity", "position"):
            raise ValueError(f"mode must be 'velocity' or 'position', got {mode!r}")
        self._mode, self._T = mode, float(period)
        self._vmax, self._qmin, self._qmax = float(max_speed), float(q_min), float(q_max)
        base = desired_state(plant, handle)
        n = base.size // 2
        probe = desired_state(plant, handle, insertion_position=1.0, insertion_velocity=2.0)
        self._iq = int(np.flatnonzero(probe[:n] == 1.0)[0])
        self._iv = n + int(np.flatnonzero(probe[n:] == 2.0)[0])
        self._base = base
        q0 = float(np.clip(q0, self._qmin, self._qmax))
        self._state = self.DeclareAbstractState(AbstractValue.Make(_DriveState(q0, q0, 0.0)))
        self._command = self.DeclareVectorInputPort("command", COMMAND_SIZE)
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._T, offset, self._update)
        self.DeclareVectorOutputPort("desired_state", base.size, self._calc,
                                     prerequisites_of_calc={self.all_state_ticket(), self.time_ticket()})

    def ramp(self, context):
        s = context.get_abstract_state(self._state).get_value()
        w = min(max((context.get_time() - s.t0) / self._T, 0.0), 1.0)
        dq = s.q_next - s.q_prev
        return s.q_prev + w * dq, (dq / self._T if w < 1.0 else 0.0)

    def _calc(self, context, output):
        q, v = self.ramp(context)
        x = self._base.copy()
        x[self._iq], x[self._iv] = q, v
        output.SetFromVector(x)

    def _update(self, context, state):
        u = float(self._command.Eval(context)[0])
        q, _ = self.ramp(context)
        if self._mode == "velocity":
            q_next = q + float(np.clip(u, -self._vmax, self._vmax)) * self._T
        else:
            target = float(np.clip(u, self._qmin, self._qmax))
            q_next = q + float(np.clip(target - q, -self._vmax * self._T, self._vmax * self._T))
        q_next = float(np.clip(q_next, self._qmin, self._qmax))
        state.get_mutable_abstract_state(self._state).set_value(_DriveState(q, q_next, context.get_time()))


class _TipGeometry:
    """Tip pose, insertion coordinate and one magnet from a list of body poses (pure helper)."""

    def __init__(self, handle, magnet=None):
        self._tip_body = int(handle.tip_body.index())
        self._p_BT = np.array([float(handle.params.body_lengths[-1]), 0.0, 0.0])
        self._base = int(handle.bodies[0].index())
        self._pE = handle.X_WEntry.translation().copy()
        self._xE = handle.X_WEntry.rotation().matrix()[:, 0].copy()
        self._mag = None if magnet is None else (int(magnet.body.index()), np.asarray(magnet.p_BM, float),
                                                 np.asarray(magnet.moment_B, float))

    def state(self, poses) -> np.ndarray:
        X = poses[self._tip_body]
        R = X.rotation().matrix()
        p = X.translation() + R @ self._p_BT
        q = float((poses[self._base].translation() - self._pE) @ self._xE)
        if self._mag is None:
            pm, mm = p, np.zeros(3)
        else:
            b, p_BM, m_B = self._mag
            Xm = poses[b]
            Rm = Xm.rotation().matrix()
            pm, mm = Xm.translation() + Rm @ p_BM, Rm @ m_B
        return np.concatenate([p, R[:, 0], [q], pm, mm])


class RodTipState(LeafSystem):
    """Tip pose, insertion coordinate and the controlled magnet, from the plant's body poses.

    Output ``tip_state`` (13): p_tip (3, m), tip heading h = x axis of the tip frame (3),
    q = (p_B0 - p_E) . x_E (m, the insertion coordinate), magnet position (3, m) and moment
    (3, A m^2, world).  With no magnet the last six entries are the tip position and zero.
    """

    def __init__(self, handle, magnet=None):
        super().__init__()
        self._geometry = _TipGeometry(handle, magnet)
        self._poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self.DeclareVectorOutputPort("tip_state", TIP_STATE_SIZE,
                                     lambda c, o: o.SetFromVector(self._geometry.state(self._poses.Eval(c))))


class TipStateOverride(LeafSystem):
    """The rod's ``tip_state`` with the pose part replaced by a magnetic-tracking estimate.

    Inputs ``tip_state`` (13, from :class:`RodTipState`) and ``estimate`` (6, ``[p_m, m_hat]``:
    the estimator's ``poses`` output for the controlled magnet).  Output ``tip_state`` (13):

        q       = q of the input (the insertion coordinate is the drive encoder's, not tracked),
        h       = s m_hat            (s = +1 if the magnet's moment points along the body x axis, else -1),
        p_tip   = p_m + d h          (d = arc length from the magnet to the tip: the known
                                      magnet offset, the tip straight beyond the magnet),
        p_mag   = p_m,   m = |m| m_hat.

    Nothing else of the input is used: the controller never sees the true tip pose.
    """

    def __init__(self, moment_magnitude: float, *, tip_offset: float = 0.0, polarity: float = 1.0):
        super().__init__()
        m = float(moment_magnitude)
        if not (math.isfinite(m) and m > 0):
            raise ValueError(f"moment_magnitude must be a positive number (A m^2), got {moment_magnitude!r}")
        d = float(tip_offset)
        if not (math.isfinite(d) and d >= 0):
            raise ValueError(f"tip_offset must be a finite distance >= 0 (m), got {tip_offset!r}")
        self.moment, self.tip_offset = m, d
        self.polarity = 1.0 if polarity >= 0 else -1.0
        self._tip = self.DeclareVectorInputPort("tip_state", TIP_STATE_SIZE)
        self._est = self.DeclareVectorInputPort("estimate", 6)
        self.DeclareVectorOutputPort("tip_state", TIP_STATE_SIZE, self._calc)

    def state(self, x, estimate) -> np.ndarray:
        """The overridden 13-vector from a true state ``x`` (only q = x[6] is used) and an estimate."""
        e = np.asarray(estimate, float)
        p_m = e[0:3]
        n = float(np.linalg.norm(e[3:6]))
        m_hat = e[3:6] / n if n > 0 else np.array([1.0, 0.0, 0.0])
        h = self.polarity * m_hat
        return np.concatenate([p_m + self.tip_offset * h, h, [float(x[6])], p_m, self.moment * m_hat])

    def _calc(self, context, output):
        output.SetFromVector(self.state(self._tip.Eval(context), self._est.Eval(context)))


# =============================================================================================
# Steering and allocation
# =============================================================================================
class CurrentBackend:
    """Coil currents for the rod targets: ``ElectromagnetAllocator`` (bounded, eq. 34 generalised).

    With saturating cores (``source.saturating``) the allocation is solved in small-signal-
    equivalent currents c_j(i_j) within c_j(I_max) (the allocator must be built with
    ``source.equivalent_limits()``) and the coils get i_j = c_j^-1(.), so the field they make is
    the one the allocation asked for, not the linear model's 10 % more at the limit."""

    kind = "coils"

    def __init__(self, source, allocator, name: str):
        self.source, self.allocator, self.name = source, allocator, name
        self.n = source.n_inputs
        self._invert = bool(getattr(source, "saturating", False))

    def initial(self):
        return {"currents": np.zeros(self.n)}

    def declare_outputs(self, system, state_index):
        system.DeclareVectorOutputPort(
            "currents", self.n,
            lambda c, o: o.SetFromVector(c.get_abstract_state(state_index).get_value().backend["currents"]),
            prerequisites_of_calc={system.all_state_ticket()})

    def solve(self, memory, targets, p_m, m_m, t, period, events):
        # per-ampere [b; g] from one vectorised evaluation (the same matrix as actuation_matrix)
        per_unit = getattr(self.source, "per_unit_actuation", None)
        B_bar = per_unit(p_m) if per_unit is not None else self.source.actuation_matrix(p_m)
        res = self.allocator.solve(B_bar, m_m, targets)
        I = res.currents
        bg = B_bar @ I
        b, g = bg[:3], bg[3:]
        f = force_matrix(m_m) @ g
        memory["currents"] = self.source.current_for_equivalent(I) if self._invert else I
        if events is not None:
            if res.saturated_indices:
                names = [self.source.input_names[j] for j in res.saturated_indices]
                events.add(t, "saturation", f"{self.name}: currents at their limits for {names} (unconstrained "
                           f"request {res.peak_current_ratio:.3g}x the limit)", once_key=f"rodsat:{self.name}:{int(t)}")
            if res.rank < res.task_dof:
                events.add(t, "actuation_rank", f"{self.name}: actuation matrix rank {res.rank} < {res.task_dof} "
                           f"independent targets ({self.allocator.mode})", once_key=f"rodrank:{self.name}")
        return np.array([res.rank, np.linalg.norm(b), np.linalg.norm(f), np.linalg.norm(np.cross(m_m, b)),
                         res.weighted_relative_residual])


class ArmBackend:
    """Arm joint commands for the rod targets: ``PermanentMagnetAllocator`` steps (eq. 33 / 27-30).

    Each tick takes ``iterations`` damped least-squares steps from the last command and ramps the
    arm's desired state [q_d, v_d] from the previous command to the new one over the period.
    """

    kind = "arms"

    def __init__(self, kinematics, allocator, q0, iterations: int = 1):
        self.kin, self.allocator = kinematics, allocator
        self.q0 = np.asarray(q0, float).copy()
        self.iterations = int(iterations)
        self.arms = list(kinematics.arms)

    def initial(self):
        return {"q_prev": self.q0.copy(), "q_cmd": self.q0.copy(), "t0": 0.0}

    def declare_outputs(self, system, state_index):
        for k, a in enumerate(self.arms):
            system.DeclareVectorOutputPort(
                f"{a.name}_desired_state", 12,
                lambda c, o, k=k: o.SetFromVector(self._desired(c.get_abstract_state(state_index).get_value(),
                                                                c.get_time(), k, system.period)),
                prerequisites_of_calc={system.all_state_ticket(), system.time_ticket()})

    @staticmethod
    def _ramp(mem, t, period):
        w = min(max((t - mem["t0"]) / period, 0.0), 1.0)
        dq = mem["q_cmd"] - mem["q_prev"]
        return mem["q_prev"] + w * dq, (dq / period if w < 1.0 else np.zeros_like(dq))

    def _desired(self, s, t, k, period):
        q, v = self._ramp(s.backend, t, period)
        return np.concatenate([q[6 * k:6 * k + 6], v[6 * k:6 * k + 6]])

    def solve(self, memory, targets, p_m, m_m, t, period, events):
        q = memory["q_cmd"].copy()
        res = None
        for _ in range(self.iterations):
            p_a, m_a, J = self.kin(q)
            res = self.allocator.step(q, p_a, m_a, J, p_m[None], m_m[None], targets[None], period)
            q = res.q_new
        q_now, _ = self._ramp(memory, t, period)
        memory.update(q_prev=q_now, q_cmd=q, t0=t)
        if events is not None:
            for k in np.flatnonzero(res.arm_singular):
                arm = self.arms[k].name
                events.add(t, "singularity", f"arm '{arm}' near a singular configuration: manipulability "
                           f"{res.manipulability[k]:.3g} < {self.allocator.manipulability_threshold:.3g}",
                           once_key=f"rodsing:{arm}:{int(t)}")
            for j in res.joint_limits_hit:
                events.add(t, "joint_limit", f"rod allocation clipped joint {j} at its limit",
                           once_key=f"rodjl:{j}:{int(t)}")
        p_a, m_a, _ = self.kin(q)
        b, G = np.zeros(3), np.zeros((3, 3))
        for pa, ma in zip(p_a, m_a):
            bk, Gk = dipole_field_and_gradient(ma, pa, p_m[None])
            b, G = b + bk[0], G + Gk[0]
        f = G.T @ m_m
        return np.array([res.sigma_min, np.linalg.norm(b), np.linalg.norm(f), np.linalg.norm(np.cross(m_m, b)),
                         res.weighted_error_norm])


@dataclass
class _CtrlState:
    pid: object
    lateral: object
    targets: np.ndarray
    desired: np.ndarray
    diagnostics: np.ndarray
    backend: dict


class RodController(LeafSystem):
    """Steering law + allocation for one rod (module docstring).

    Parameters: ``backend`` (:class:`CurrentBackend` / :class:`ArmBackend`), ``steering``
    ("field" / "heading"), ``force`` ("none" / "zero" / "lateral"), ``field_magnitude`` (T),
    orientation PID ``gains`` (kp, ki, kd) with ``max_torque``, lateral ``lateral_gains`` with
    ``max_force`` and ``path`` (a ``PathTrajectory``; needed for "lateral"); ``bending_stiffness``
    EI > 0 adds the path-curvature feed-forward torque EI t x t' (:meth:`curvature_torque`);
    ``lookahead`` l_a > 0 steers the heading PID to unit(d + e_lat / l_a) instead of d (e_lat the
    lateral error to the closest path point: the tip aims back at the path; the logged desired
    heading stays d, the path tangent). ``feedforward`` "statics" adds the tabled tip wrench of
    ``statics_table`` (q, F, tau[, tip heading]) at the insertion; with the heading column the
    heading PID aims at the table's tip direction instead of d (:meth:`statics_heading`).
    Inputs ``command`` (4), ``tip_state`` (13).  Outputs ``desired_heading`` (3), ``targets``
    (3 or 6: the allocation rows), ``diagnostics`` (5: rank (coils) or smallest singular value
    of the weighted task Jacobian (arm), model |b| (T), |f| (N), |tau| (N m) at the magnet, and
    the allocation residual), plus the backend's ports.
    """

    DIAGNOSTICS = ("alloc_rank", "model_field_T", "model_force_N", "model_torque_Nm", "alloc_residual")

    def __init__(self, backend, *, period: float, offset: float, steering: str, force: str,
                 field_magnitude: float, initial_direction, gains=(2e-4, 4e-4, 0.0), max_torque: float = 1e-3,
                 lateral_gains=(0.05, 0.0, 0.0), max_force: float = 2e-3, path=None, events=None,
                 torque_as_field: bool = False, bending_stiffness: float = 0.0, parallel_field: float = 0.0,
                 lookahead: float = 0.0, feedforward: str = "curvature", statics_table=None,
                 axial_gain: float = 0.0, path_q_ref: float = 0.0):
        super().__init__()
        if steering not in ("field", "heading"):
            raise ValueError(f"steering must be 'field' or 'heading', got {steering!r}")
        if force not in ("none", "zero", "lateral"):
            raise ValueError(f"force must be 'none', 'zero' or 'lateral', got {force!r}")
        if force == "lateral" and path is None:
            raise ValueError("force 'lateral' needs a path")
        self.backend, self.period = backend, float(period)
        self.steering, self.force, self.bmag = steering, force, float(field_magnitude)
        self.events = events
        self.path = path
        self.torque_as_field = bool(torque_as_field) and steering == "heading"
        self.bending_stiffness = float(bending_stiffness)
        self.max_torque = float(max_torque)
        if feedforward not in ("curvature", "uniform_bending", "statics"):
            raise ValueError(f"feedforward must be 'curvature', 'uniform_bending' or 'statics', got {feedforward!r}")
        if feedforward == "statics" and statics_table is None:
            raise ValueError("feedforward 'statics' needs statics_table (free lengths, tip forces, tip torques)")
        self.feedforward = feedforward
        self._statics = None
        self._statics_heading = None
        if statics_table is not None:
            q, F, tau, *rest = (np.asarray(a, float) for a in statics_table)
            heading = rest[0] if rest else None
            if (q.ndim != 1 or F.shape != (len(q), 3) or tau.shape != (len(q), 3) or np.any(np.diff(q) <= 0)
                    or len(rest) > 1 or (heading is not None and heading.shape != (len(q), 3))):
                raise ValueError("statics_table must be (q (n,) increasing, F (n, 3), tau (n, 3)[, tip heading (n, 3)])")
            self._statics = (q, F, tau)
            self._statics_heading = heading
        self.lookahead = float(lookahead)
        if not (math.isfinite(self.lookahead) and self.lookahead >= 0) or (self.lookahead > 0 and path is None):
            raise ValueError(f"lookahead must be >= 0 (m) and needs a path, got {lookahead!r}")
        self.parallel_field = float(parallel_field)
        if not (math.isfinite(self.parallel_field) and self.parallel_field >= 0):
            raise ValueError(f"parallel_field must be >= 0 (T), got {parallel_field!r}")
        if self.bending_stiffness < 0 or (self.bending_stiffness > 0 and path is None):
            raise ValueError("bending_stiffness (curvature feed-forward) must be >= 0 and needs a path")
        first = "field" if steering == "field" or self.torque_as_field else "torque"
        self.mode = first + ("" if force == "none" else "_force")
        self.rows = 3 if force == "none" else 6
        if path is not None:
            n = max(int(math.ceil(path.total_length / 5e-4)), 2)
            self._s_grid = np.linspace(0.0, path.total_length, n + 1)
            self._p_grid = path.position_at_arclength(self._s_grid)
        kp, ki, kd = gains
        pid = PID(kp, ki, kd, dim=3, derivative_tau=2.0 * self.period, output_limit=max_torque,
                  integral_limit=max_torque / ki if ki > 0 else None)
        lkp, lki, lkd = lateral_gains
        self.max_force = float(max_force)
        self.axial_gain, self.path_q_ref = float(axial_gain), float(path_q_ref)
        if not (math.isfinite(self.axial_gain) and self.axial_gain >= 0):
            raise ValueError(f"axial_gain must be >= 0 (N/m), got {axial_gain!r}")
        lat = PID(lkp, lki, lkd, dim=3, derivative_tau=2.0 * self.period, output_limit=max_force,
                  integral_limit=max_force / lki if lki > 0 else None)
        d0 = unit_vector(initial_direction, "initial_direction", dim=3, tol=1e-12)
        init = _CtrlState(pid, lat, np.zeros(self.rows), d0, np.zeros(5), backend.initial())
        self._state = self.DeclareAbstractState(AbstractValue.Make(init))
        self._command = self.DeclareVectorInputPort("command", COMMAND_SIZE)
        self._tip = self.DeclareVectorInputPort("tip_state", TIP_STATE_SIZE)
        self.DeclarePeriodicUnrestrictedUpdateEvent(self.period, offset, self._update)
        get = lambda c: c.get_abstract_state(self._state).get_value()
        self.DeclareVectorOutputPort("desired_heading", 3, lambda c, o: o.SetFromVector(get(c).desired),
                                     prerequisites_of_calc={self.all_state_ticket()})
        self.DeclareVectorOutputPort("targets", self.rows, lambda c, o: o.SetFromVector(get(c).targets),
                                     prerequisites_of_calc={self.all_state_ticket()})
        self.DeclareVectorOutputPort("diagnostics", 5, lambda c, o: o.SetFromVector(get(c).diagnostics),
                                     prerequisites_of_calc={self.all_state_ticket()})
        backend.declare_outputs(self, self._state)

    def field_for_torque(self, tau, m):
        """Field of magnitude B_ref whose torque on m is tau, on the stable side of m.

        b = B_ref (cos(a) m^ + sin(a) (t^ x m^)), sin(a) = min(1, |tau| / (|m| B_ref)), so that
        m x b = |m| B_ref sin(a) t^ = tau (saturated at a = 90 deg, the maximum torque).  A pure
        torque target (eq. 33) is also met by a field *anti*-parallel to m, an unstable
        equilibrium into which a permanent magnet's allocation can drift (the tip then flips).
        """
        nm, nt = np.linalg.norm(m), np.linalg.norm(tau)
        mh = m / nm
        if nt <= 1e-300:
            return self.bmag * mh
        a = math.asin(min(1.0, nt / (nm * self.bmag)))
        return self.bmag * (math.cos(a) * mh + math.sin(a) * np.cross(tau / nt, mh))

    def perpendicular_field_for_torque(self, tau, m):
        """b = B_par m^ + (tau x m) / |m|^2: the least field whose torque on m is tau (m x b = tau
        for tau normal to m), plus a fixed component ``parallel_field`` along m that keeps the
        magnet on the stable side (a field anti-parallel to m is an unstable equilibrium)."""
        nm = np.linalg.norm(m)
        return self.parallel_field * m / nm + np.cross(tau, m) / nm**2

    def uniform_bending_torque(self, p, q, q_min: float = 1e-3, ds: float = 2e-3):
        """Feed-forward tip torque that bends the free length q uniformly by the path's turning
        over the last q of arc length before the tip's closest path point s: a clamped rod under
        an end moment tau is an arc of curvature tau / EI, so tau_ff = EI K / q with
        K = int_{s-q}^{s} t x t' ds' (the turning angle times the bending axis, summed as
        t_i x t_{i+1} over ds samples; well defined at a 180 deg turn)."""
        _, _, s = self.closest_path_point(p)
        q = max(float(q), q_min)
        s0 = max(s - q, 0.0)
        n = max(int(math.ceil((s - s0) / ds)), 1)
        T = self.path.tangent_at_arclength(np.linspace(s0, s, n + 1))
        K = np.sum(np.cross(T[:-1], T[1:]), axis=0)
        return self.bending_stiffness * K / q

    def curvature_torque(self, p, ds: float = 2e-3):
        """Feed-forward tip torque tau_ff = EI t x dt/ds at the path point closest to p: the end
        moment that bends the tip to the path's curvature (Euler-Bernoulli M = EI kappa, with
        kappa b = t x t'); central difference over +-ds."""
        _, tan, s = self.closest_path_point(p)
        L = self.path.total_length
        s0, s1 = max(s - ds, 0.0), min(s + ds, L)
        if s1 - s0 <= 0:
            return np.zeros(3)
        t0, t1 = self.path.tangent_at_arclength(np.array([s0, s1]))
        return self.bending_stiffness * np.cross(tan, (t1 - t0) / (s1 - s0))

    def statics_wrench(self, q):
        """(F, tau) of the quasi-static feed-forward table at insertion q (linear interpolation,
        held beyond its ends): the tip wrench that holds the rod's free length on the path
        (:func:`magdrake.models.rod_statics.tip_wrench_table`)."""
        qs, F, tau = self._statics
        f = np.array([np.interp(q, qs, F[:, k]) for k in range(3)])
        t = np.array([np.interp(q, qs, tau[:, k]) for k in range(3)])
        return f, t

    def statics_heading(self, q):
        """Unit tip direction of the feed-forward table's rod shape at insertion q (interpolated)."""
        qs, H = self._statics[0], self._statics_heading
        return unit_vector(np.array([np.interp(q, qs, H[:, k]) for k in range(3)]), "statics heading", dim=3, tol=1e-12)

    def closest_path_point(self, p):
        """(point, unit tangent, arc length) of the path sample closest to p."""
        k = int(np.argmin(np.einsum("ij,ij->i", self._p_grid - p, self._p_grid - p)))
        s = self._s_grid[k]
        return self._p_grid[k], self.path.tangent_at_arclength(s)[0], s

    def targets_for(self, s: _CtrlState, u, x):
        """Allocation rows for command u and tip state x (updates the PID states in s)."""
        d = u[1:4]
        nd = np.linalg.norm(d)
        d = d / nd if nd > 1e-12 else s.desired
        h = x[3:6] / np.linalg.norm(x[3:6])
        m = x[10:13]
        if self.steering == "field":
            first = self.bmag * d
        else:
            aim = d
            if self.feedforward == "statics" and self._statics_heading is not None:
                # Steer to the tip direction of the feed-forward's rod shape (the path tangent for
                # the exact wrench; off it where a weak array's compromise trades heading for force).
                aim = self.statics_heading(float(x[6]))
            if self.lookahead > 0:
                # Path guidance: aim at the path, a look-ahead distance ahead (d + e_lat / l_a).
                c, tan, _ = self.closest_path_point(x[0:3])
                e = c - x[0:3]
                aim = unit_vector(d + (e - (e @ tan) * tan) / self.lookahead, "aimed heading", dim=3, tol=1e-12)
            tau = s.pid.update(orientation_error(h, aim), self.period)
            if self.feedforward == "statics":
                tau = tau + self.statics_wrench(float(x[6]))[1]
            elif self.bending_stiffness > 0:
                tau = tau + (self.uniform_bending_torque(x[0:3], float(x[6])) if self.feedforward == "uniform_bending"
                             else self.curvature_torque(x[0:3]))
            if self.feedforward == "statics" or self.bending_stiffness > 0:
                nt = float(np.linalg.norm(tau))
                if nt > self.max_torque:  # feed-forward + PID within the torque clamp
                    tau = tau * (self.max_torque / nt)
            mh = m / np.linalg.norm(m) if np.linalg.norm(m) > 0 else h
            first = tau - (tau @ mh) * mh
            if self.torque_as_field:
                first = (self.perpendicular_field_for_torque(first, m) if self.parallel_field > 0
                         else self.field_for_torque(first, m))
        rows = [first]
        if self.force == "zero":
            rows.append(np.zeros(3))
        elif self.force == "lateral":
            c, tan, s_tip = self.closest_path_point(x[0:3])
            e = c - x[0:3]
            f = s.lateral.update(e - (e @ tan) * tan, self.period)
            if self.axial_gain > 0:
                # Pull along the path on the tip's lag behind its commanded arc length q - q_ref.
                if s_tip >= self.path.total_length or s_tip <= 0.0:  # past an end: along its tangent line
                    s_tip -= float(e @ tan)
                s_cmd = min(max(float(x[6]) - self.path_q_ref, 0.0), self.path.total_length)
                f = f + self.axial_gain * (s_cmd - s_tip) * tan
            if self.feedforward == "statics":
                f = f + self.statics_wrench(float(x[6]))[0]
                nf = float(np.linalg.norm(f))
                if nf > self.max_force:  # feed-forward + PID within the force clamp
                    f = f * (self.max_force / nf)
            rows.append(f)
        return d, np.concatenate(rows)

    def _update(self, context, state):
        s = copy.deepcopy(context.get_abstract_state(self._state).get_value())
        u = self._command.Eval(context)
        x = self._tip.Eval(context)
        s.desired, s.targets = self.targets_for(s, u, x)
        t = context.get_time()
        s.diagnostics = self.backend.solve(s.backend, s.targets, x[7:10], x[10:13], t, self.period, self.events)
        state.get_mutable_abstract_state(self._state).set_value(s)


# =============================================================================================
# Logged signals
# =============================================================================================
@dataclass
class RodSignalSpec:
    """One rod's logging: name, handle, index of its controlled magnet in the wrench (or None),
    bending reference direction, and whether desired-heading / command inputs are connected."""

    name: str
    handle: object
    magnet_index: int | None
    reference: np.ndarray
    controlled: bool = False
    insertion_mode: str = "velocity"
    magnet: object = None  # MagnetAttachment whose true pose is logged (a tracked rod), or None


class RodSignals(LeafSystem):
    """Per-rod logged signals (all world frame, SI units in the column names).

    Per rod ``<n>``: tip position ``<n>.tip_{x,y,z}_m``, tip heading ``<n>.tip_heading_{x,y,z}``,
    desired heading ``<n>.desired_heading_{x,y,z}`` (NaN when not controlled), field magnitude at
    the tip magnet ``<n>.tip_field_T``, deviation angle between the field and the tip heading
    ``<n>.deviation_deg``, bending angle between the tip heading and the reference direction
    ``<n>.bending_deg``, insertion coordinate ``<n>.insertion_m``; for the controlled rod also
    the command ``<n>.cmd_insertion_m_per_s`` (or ``_m``) and ``<n>.cmd_dir_{x,y,z}``; for a
    tracked rod (spec ``magnet``) the true pose of that magnet ``<n>.magnet_{x,y,z}_m`` and its
    moment direction ``<n>.magnet_dir_{x,y,z}`` (the reference of the tracking errors).
    Inputs: ``body_poses``, ``magnet_field`` (3M, the wrench's), and per controlled rod
    ``desired_heading_<n>`` (3) and ``command_<n>`` (4).
    """

    def __init__(self, specs: Sequence[RodSignalSpec], n_magnets: int):
        super().__init__()
        self._specs = list(specs)
        self._tips = [_TipGeometry(sp.handle, sp.magnet) for sp in self._specs]
        self._poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self._field = self.DeclareVectorInputPort("magnet_field", 3 * n_magnets)
        self._desired, self._command = {}, {}
        cols = []
        for sp in self._specs:
            n = sp.name
            cols += [f"{n}.tip_{c}_m" for c in "xyz"] + [f"{n}.tip_heading_{c}" for c in "xyz"]
            cols += [f"{n}.desired_heading_{c}" for c in "xyz"]
            cols += [f"{n}.tip_field_T", f"{n}.deviation_deg", f"{n}.bending_deg", f"{n}.insertion_m"]
            if sp.magnet is not None:
                cols += [f"{n}.magnet_{c}_m" for c in "xyz"] + [f"{n}.magnet_dir_{c}" for c in "xyz"]
            if sp.controlled:
                self._desired[n] = self.DeclareVectorInputPort(f"desired_heading_{n}", 3)
                self._command[n] = self.DeclareVectorInputPort(f"command_{n}", COMMAND_SIZE)
                unit = "m_per_s" if sp.insertion_mode == "velocity" else "m"
                cols += [f"{n}.cmd_insertion_{unit}"] + [f"{n}.cmd_dir_{c}" for c in "xyz"]
        self.columns = cols
        self.DeclareVectorOutputPort("signals", len(cols), self._calc)

    def _calc(self, context, output):
        poses = self._poses.Eval(context)
        B_all = np.asarray(self._field.Eval(context)).reshape(-1, 3)
        out = []
        for sp, tip in zip(self._specs, self._tips):
            x = tip.state(poses)
            p, h, q = x[0:3], x[3:6], x[6]
            d = self._desired[sp.name].Eval(context) if sp.controlled else np.full(3, np.nan)
            if sp.magnet_index is not None:
                B = B_all[sp.magnet_index]
                nb = float(np.linalg.norm(B))
                dev = float(angle_deg(h, B)[0]) if nb > 0 else math.nan
            else:
                nb, dev = math.nan, math.nan
            bend = float(angle_deg(h, sp.reference)[0])
            out += [*p, *h, *d, nb, dev, bend, q]
            if sp.magnet is not None:
                out += [*x[7:10], *(x[10:13] / np.linalg.norm(x[10:13]))]
            if sp.controlled:
                out += list(self._command[sp.name].Eval(context))
        output.SetFromVector(np.asarray(out, float))

"""Input devices of the rod control: the :class:`CommandSource` base and its devices.

Every device outputs the command vector ``u = [insertion, d_x, d_y, d_z]`` (port ``command``,
4) from a periodic unrestricted update at the control period (offset 0): a command file replay,
the Meshcat keyboard, a scripted operator, a path follower.  A new input device (joystick,
haptic device) is a :class:`CommandSource` subclass implementing ``_next_command``; its produced
commands are recorded by a :class:`~magdrake.systems.rod.recorder.CommandRecorder` connected to
its ``command`` port.  All device state (the command, the device's memory, the operator's events)
is in the Context.
"""
from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from ...models.rod_commands import DIRECTION_COLUMNS, CommandTable
from ...models.vectors import unit_vector
from ..events import EventWriter, declare_event_state
from .directions import bend_direction
from .ports import COMMAND_SIZE, TIP_STATE_SIZE

__all__ = ["CommandSource", "ReplayCommandSource", "KeyboardCommandSource", "OperatorCommandSource",
           "PathFollowingSource"]


@dataclass
class _DeviceState:
    command: np.ndarray
    memory: dict = field(default_factory=dict)

    def __deepcopy__(self, memo):  # without the generic dataclass reconstruction (every update)
        return _DeviceState(self.command.copy(), copy.deepcopy(self.memory, memo) if self.memory else {})


class CommandSource(LeafSystem):
    """Base class of input devices: a periodic update produces the command vector (port ``command``).

    Subclasses implement ``_next_command(context, t, memory) -> (4,)``; ``memory`` is a dict kept
    in the context's abstract state (deep-copied per update), so a device is deterministic and
    restartable.  Output ``command`` (4: insertion m/s or m, direction); ``period`` and
    ``offset`` (s) are the tick times, which a ``CommandRecorder`` of the device shares.
    """

    def __init__(self, period: float, insertion_mode: str, direction_kind: str, initial_command,
                 *, offset: float = 0.0, memory: dict | None = None):
        super().__init__()
        if insertion_mode not in ("velocity", "position"):
            raise ValueError(f"insertion_mode must be 'velocity' or 'position', got {insertion_mode!r}")
        if direction_kind not in DIRECTION_COLUMNS:
            raise ValueError(f"direction_kind must be 'field' or 'heading', got {direction_kind!r}")
        self.period = float(period)
        self.offset = float(offset)
        self.insertion_mode = insertion_mode
        self.direction_kind = direction_kind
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
        # ``state`` is Drake's copy of the context's state: its value is changed in place (no
        # second deep copy of the context's value)
        s = state.get_mutable_abstract_state(self._state).get_mutable_value()
        t = context.get_time()
        u = np.asarray(self._next_command(context, t, s.memory), float).reshape(COMMAND_SIZE)
        s.command = u
        self._after_update(context, state)

    def _after_update(self, context, state) -> None:
        """Hook for subclasses: more state changes of the same update (e.g. events)."""

    def _flush_memory_events(self, context, state, kind: str) -> None:
        """Move the ``(t, text)`` pairs a step left in ``memory["events"]`` into the event state
        (as events of ``kind``, when the device declared one: ``self.events``)."""
        mem = state.get_abstract_state(self._state).get_value().memory
        if mem["events"]:
            if getattr(self, "events", False):
                writer = EventWriter(self, context, state)
                for t, text in mem["events"]:
                    writer.add(t, kind, text)
            mem["events"] = ()

    def _next_command(self, context, t: float, memory: dict) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError


class ReplayCommandSource(CommandSource):
    """Replays a :class:`CommandTable` (zero-order hold at the control ticks).

    ``initial_command`` is the output before the first tick (default: the first row); give the
    recording device's initial command for a log identical to the recorded run's at t = 0.
    """

    def __init__(self, table: CommandTable, period: float, *, initial_command=None, offset: float = 0.0):
        self.table = table
        u0 = table.at(0.0) if initial_command is None else initial_command
        super().__init__(period, table.insertion_mode, table.direction_kind, u0, offset=offset)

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
                 initial_command=None, offset: float = 0.0):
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
        super().__init__(period, "velocity", direction_kind, u0, offset=offset, memory=memory)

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
    Reached targets and give-ups are "operator" events (Context state, :mod:`magdrake.systems.events`;
    ``events`` False: none).
    """

    def __init__(self, period: float, targets: Sequence[tuple[str, np.ndarray]], axis, *, speed: float,
                 retract_speed: float, home: float, radius: float, max_insertion: float, timeout: float,
                 dwell: float, events: bool = True, initial_command=None, offset: float = 0.0):
        self.targets = [(n, np.asarray(p, float)) for n, p in targets]
        if not self.targets:
            raise ValueError("the operator needs at least one target")
        self.axis = unit_vector(axis, "axis", dim=3, tol=1e-12)
        self.speed, self.retract_speed = float(speed), float(retract_speed)
        self.home, self.radius = float(home), float(radius)
        self.max_insertion, self.timeout, self.dwell = float(max_insertion), float(timeout), float(dwell)
        self.events = bool(events)
        memory = {"k": 0, "phase": "advance", "since": 0.0, "events": ()}
        u0 = np.concatenate([[0.0], self.axis]) if initial_command is None else initial_command
        super().__init__(period, "velocity", "field", u0, offset=offset, memory=memory)
        self._tip = self.DeclareVectorInputPort("tip_state", TIP_STATE_SIZE)
        if self.events:
            declare_event_state(self)

    def _event(self, memory, t, text):
        memory["events"] = memory["events"] + ((t, text),)  # added to the event state after the step

    def _after_update(self, context, state):
        self._flush_memory_events(context, state, "operator")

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
                self._event(mem, t, f"reached {name} (tip {1e3 * dist:.2f} mm from it)")
            elif ((p - target) @ self.axis > self.radius or q >= self.max_insertion - 1e-6
                  or t - mem["since"] > self.timeout):
                mem.update(phase="retract", since=t)
                self._event(mem, t, f"gave {name} up (tip {1e3 * dist:.1f} mm from it)")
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

    def __init__(self, path, q_ref: float, speed: float, period: float, *, initial_direction=None,
                 offset: float = 0.0):
        self.path = path
        self.q_ref = float(q_ref)
        self.speed = float(speed)
        d0 = path.tangent_at_arclength(0.0)[0] if initial_direction is None else unit_vector(initial_direction, dim=3, tol=1e-12)
        super().__init__(period, "velocity", "heading", np.concatenate([[0.0], d0]), offset=offset)
        self._tip = self.DeclareVectorInputPort("tip_state", TIP_STATE_SIZE)

    def _next_command(self, context, t, memory):
        q = float(self._tip.Eval(context)[6])
        s = q - self.q_ref
        v = self.speed if s < self.path.total_length else 0.0
        return np.concatenate([[v], self.path.tangent_at_arclength(max(s, 0.0))[0]])

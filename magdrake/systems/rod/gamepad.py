"""A gamepad as the rod's input device, through Meshcat's gamepad support in the browser.

Meshcat's page reads the first connected gamepad with the browser's Gamepad API (the "standard"
mapping, https://w3c.github.io/gamepad/#remapping) and sends its axes and buttons to the server;
``Meshcat.GetGamepad()`` returns the last state (``index`` None until the user presses a button in
the Meshcat window).  :func:`gamepad_command` maps a state to the rod's command:

* left stick, vertical (axis 1, pushed away = -1): insertion speed, ``-axis1 * max_speed`` (m/s);
* right stick (axes 2, 3): the bend, its tilt giving the bend angle (``|r| * max_bend_deg``) and its
  direction the bend plane (``atan2(-axis3, axis2)``, deg): the stick points where the tip turns;
* B (button 1) held: stop (speed 0), whatever the stick says;
* inside ``deadzone`` (of the stick's travel) a stick counts as centred.

:class:`GamepadCommandSource` samples it at the control ticks (a :class:`CommandSource`: its
memory is Context state); with no gamepad (``index`` None) it stops the insertion and holds the
last direction.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from ...models.vectors import unit_vector
from .directions import bend_direction
from .input_devices import CommandSource

__all__ = ["gamepad_command", "GamepadCommandSource", "STANDARD_AXES", "STOP_BUTTON"]

#: Axes of the standard mapping used: left stick x, y, right stick x, y (each -1..1, y down-positive).
STANDARD_AXES = ("left_x", "left_y", "right_x", "right_y")
#: The standard mapping's right-cluster button "B" (index 1): stop.
STOP_BUTTON = 1


def _dead(v: float, deadzone: float) -> float:
    """0 inside the deadzone, then linear from 0 at the deadzone to +-1 at full travel."""
    a = abs(v)
    if a <= deadzone:
        return 0.0
    return math.copysign(min(1.0, (a - deadzone) / (1.0 - deadzone)), v)


def gamepad_command(axes: Sequence[float], buttons: Sequence[float], *, max_speed: float,
                    max_bend_deg: float, deadzone: float = 0.1) -> tuple[float, float, float]:
    """``(insertion speed m/s, bend angle deg, bend plane deg)`` of a gamepad state (see the module
    docstring).  Missing axes or buttons count as centred / released."""
    if not 0.0 <= deadzone < 1.0:
        raise ValueError(f"gamepad deadzone: expected 0 <= deadzone < 1, got {deadzone}")
    ax = [float(a) if a is not None and math.isfinite(float(a)) else 0.0 for a in list(axes)[:4]]
    ax += [0.0] * (4 - len(ax))
    stop = len(buttons) > STOP_BUTTON and float(buttons[STOP_BUTTON]) > 0.5
    v = 0.0 if stop else 0.0 - _dead(ax[1], deadzone) * float(max_speed)
    rx, ry = ax[2], ax[3]
    r = math.hypot(rx, ry)
    tilt = _dead(min(r, 1.0), deadzone)
    if tilt == 0.0:
        return v, 0.0, 0.0
    return v, tilt * float(max_bend_deg), math.degrees(math.atan2(0.0 - ry, rx))  # 0.0 - ry: no -0.0


class GamepadCommandSource(CommandSource):
    """Meshcat's gamepad (velocity insertion, field or heading direction): see the module docstring.

    ``meshcat``: any object with ``GetGamepad()`` returning ``index``, ``axes`` and
    ``button_values``.  ``axis`` and ``basis``: the reference axis of the bend and the two unit
    vectors normal to it (as for the keyboard; ``bend_direction``).  The last gamepad state read is
    in the device memory (Context state), for the record.
    """

    def __init__(self, meshcat, period: float, axis, basis, *, max_speed: float, max_bend_deg: float = 90.0,
                 deadzone: float = 0.1, direction_kind: str = "field", initial_command=None, offset: float = 0.0):
        if not (max_speed > 0 and math.isfinite(max_speed)):
            raise ValueError(f"gamepad max_speed: expected > 0 (m/s), got {max_speed}")
        if not 0.0 < max_bend_deg <= 180.0:
            raise ValueError(f"gamepad max_bend_deg: expected 0 < angle <= 180 deg, got {max_bend_deg}")
        self.meshcat = meshcat
        self.axis = unit_vector(axis, "axis", dim=3, tol=1e-12)
        self.basis = basis
        self.max_speed, self.max_bend_deg, self.deadzone = float(max_speed), float(max_bend_deg), float(deadzone)
        gamepad_command((), (), max_speed=self.max_speed, max_bend_deg=self.max_bend_deg, deadzone=self.deadzone)
        u0 = np.concatenate([[0.0], self.axis]) if initial_command is None else initial_command
        super().__init__(period, "velocity", direction_kind, u0, offset=offset,
                         memory={"connected": False, "axes": (), "buttons": (),
                                 "direction": tuple(float(x) for x in np.asarray(u0, float)[1:4])})

    def _next_command(self, context, t, memory):
        g = self.meshcat.GetGamepad()
        if g.index is None:  # no gamepad (yet): stop, hold the direction
            memory.update(connected=False)
            return np.concatenate([[0.0], memory["direction"]])
        axes, buttons = tuple(float(a) for a in g.axes), tuple(float(b) for b in g.button_values)
        memory.update(connected=True, axes=axes, buttons=buttons)
        v, bend, plane = gamepad_command(axes, buttons, max_speed=self.max_speed, max_bend_deg=self.max_bend_deg,
                                         deadzone=self.deadzone)
        d = bend_direction(self.axis, bend, plane, self.basis)
        memory["direction"] = tuple(float(x) for x in d)
        return np.concatenate([[v], d])

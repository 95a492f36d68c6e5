"""Continuum-robot control (paper section III.C.2): input devices, command recording, insertion
drive, tip state, steering + actuator allocation, logged signals; one module per concept:

  ``ports`` (port sizes), ``directions`` (angles, bend directions), ``input_devices``
  (:class:`CommandSource` and its devices), ``recorder`` (:class:`CommandRecorder`),
  ``insertion_drive``, ``tip_state``, ``allocation_backends`` (coils, arms), ``controller``
  (:class:`RodController`), ``signals`` (:class:`RodSignals`); the command-file format is in
  :mod:`magdrake.models.rod_commands`.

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
``_next_command``; nothing else changes (``gamepad``: :class:`GamepadCommandSource`, Meshcat's
gamepad support).

Command files (CSV, :func:`read_command_file`): header ``time_s,insertion_m_per_s|insertion_m,
field_x,field_y,field_z`` (or ``heading_x,...``), one row per change, first row at t = 0, times
strictly increasing; the command is held (zero-order hold) from a row's time to the next row.
A :class:`CommandRecorder` connected to a device records the commands it produced at the
control ticks in this format (17 significant digits), so replaying a recorded file reproduces
the run exactly: the replay device outputs, at every tick, the very value recorded at that tick.

Run-time state (device memory, drive ramp, PID and allocation states, recorded commands, events)
is Context state: a Simulator whose context is reset runs again identically.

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
from ...models.rod_commands import (CommandFileError, CommandTable, read_command_file, resolve_command_file,
                                    write_command_file)
from .allocation_backends import ArmBackend, CurrentBackend
from .controller import RodController
from .directions import angle_deg, bend_direction
from .gamepad import GamepadCommandSource, gamepad_command
from .input_devices import (CommandSource, KeyboardCommandSource, OperatorCommandSource, PathFollowingSource,
                            ReplayCommandSource)
from .insertion_drive import InsertionDrive
from .navigator import NavigatorCommandSource, make_navigator
from .ports import COMMAND_SIZE, TIP_STATE_SIZE
from .recorder import CommandRecorder
from .signals import RodSignals, RodSignalSpec
from .tip_state import RodTipState, TipGeometry, TipStateOverride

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
    "GamepadCommandSource",
    "gamepad_command",
    "OperatorCommandSource",
    "PathFollowingSource",
    "NavigatorCommandSource",
    "make_navigator",
    "InsertionDrive",
    "RodTipState",
    "TipGeometry",
    "TipStateOverride",
    "RodController",
    "CurrentBackend",
    "ArmBackend",
    "RodSignals",
    "RodSignalSpec",
    "bend_direction",
    "angle_deg",
]

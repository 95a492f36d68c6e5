"""Port layouts shared by the rod-control systems."""

__all__ = ["COMMAND_SIZE", "TIP_STATE_SIZE"]

#: command vector of every input device: [insertion (m/s or m), d_x, d_y, d_z] (``rod`` package docstring)
COMMAND_SIZE = 4
#: tip_state layout: tip position (3), tip heading (3), insertion coordinate q (1), controlled
#: magnet position (3) and world moment (3).
TIP_STATE_SIZE = 13

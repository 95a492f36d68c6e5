"""The scenario's ``sensors`` (magnetometer arrays) and ``estimator`` (magnetic tracking; config layer)."""

from dataclasses import dataclass
from typing import List

from .config_fields import ANGLE_DEG, DIRECTION, NAME, OFFSET, POSITION
from .config_fields import config_field as _f

__all__ = ['SensorArrayConfig', 'EstimatorConfig']

@dataclass
class SensorArrayConfig:
    """Tri-axis magnetometers: stationary (a planar grid, or explicit positions) measuring the
    robot's magnet, or one sensor on the robot (``on_robot``) measuring stationary beacon coils
    excited one after another (paper eqs. 37-40)."""

    name: str = _f("sensors", "", "sensor array name", **NAME)
    layout: str = _f("grid", "", "sensor placement", choices=["grid", "points", "on_robot"])
    nx: int = _f(4, "", "grid sensors along x (nx ny at most 1000)", min=1, max=1000,
                 why="at most 1000 sensors in an array")
    ny: int = _f(4, "", "grid sensors along y", min=1, max=1000, why="at most 1000 sensors in an array")
    spacing: float = _f(0.03, "m", "grid pitch", gt=0.0, min=1e-4, max=1.0, why="from 0.1 mm to 1 m")
    center: List[float] = _f([0.0, 0.0, -0.07], "m", "grid centre (the grid lies in a horizontal plane)", length=3,
                             **POSITION)
    positions: list[list[float]] = _f([], "m", "sensor positions (layout 'points')", max_items=1000, **POSITION)
    noise_std: float = _f(13e-9, "T", "per-axis Gaussian noise standard deviation", min=0.0, max=0.01,
                          why="magnetometers have nT-uT noise")
    bias: float = _f(0.0, "T", "constant per-axis bias", min=0.0, max=0.01, why="Earth's field is 50 uT")
    sample_rate: float = _f(200.0, "Hz", "sampling rate (at most 1 / plant_config.time_step)", gt=0.0, min=0.01, max=1e5,
                            why="no faster than the plant step")
    saturation: float = _f(0.0, "T", "per-axis measurement range (0: none)", min=0.0, max=100.0,
                           why="magnetometer ranges are mT to a few T")
    dead_sensors: List[int] = _f([], "", "indices of sensors (on_robot: beacon channels) that read NaN; "
                                 "at least one must read", max_items=1000, min=0, max=999,
                                 why="indices into the array (at most 1000 sensors)")
    # layout 'on_robot'
    mount_offset: List[float] = _f([0.0, 0.0, 0.0], "m", "sensor position in the robot body frame (on_robot)",
                                   length=3, **OFFSET)
    mount_rpy_deg: List[float] = _f([0.0, 0.0, 0.0], "deg", "sensor orientation in the robot body (on_robot)",
                                    length=3, **ANGLE_DEG)
    beacon_positions: list[list[float]] = _f([], "m", "stationary beacon coil centres in world (on_robot)",
                                             max_items=1000, **POSITION)
    beacon_axes: list[list[float]] = _f([], "", "beacon coil axes in world, one per beacon (on_robot)",
                                        max_items=1000, **DIRECTION)
    beacon_moment: float = _f(1.0, "A*m^2", "beacon dipole moment while excited: N I pi r^2 (on_robot)", gt=0.0,
                              min=1e-6, max=1e4, why="small beacon coils give ~0.01-10 A m^2")

    def validate(self):
        out = []
        if self.layout == "points" and not self.positions:
            out.append("positions: layout 'points' needs at least one sensor position")
        if self.layout != "on_robot":
            return out
        if len(self.beacon_positions) < 2:
            out.append(f"beacon_positions: layout 'on_robot' needs at least 2 beacons (6-DoF pose from 3 per "
                       f"beacon), got {len(self.beacon_positions)}")
        if len(self.beacon_axes) != len(self.beacon_positions):
            out.append(f"beacon_axes: expected one axis per beacon ({len(self.beacon_positions)}), "
                       f"got {len(self.beacon_axes)}")
        for j, v in enumerate(self.beacon_positions):
            if len(v) != 3:
                out.append(f"beacon_positions[{j}]: expected 3 values (m), got {len(v)}")
        for j, v in enumerate(self.beacon_axes):
            if len(v) != 3 or not sum(x * x for x in v) > 0:
                out.append(f"beacon_axes[{j}]: expected a non-zero 3-vector, got {v}")
        return out


@dataclass
class EstimatorConfig:
    """Magnetic pose estimation of one robot's magnet (paper section IV)."""

    kind: str = _f("none", "", "pose estimator", choices=["none", "ekf", "lm"])
    robot: str = _f("", "", "tracked robot ('' = the first robot)", max_len=64)
    sensors: str = _f("", "", "sensor array name ('' = the first)", max_len=64)
    subtract_actuators: bool = _f(True, "", "subtract the known actuator fields before estimation")
    close_loop: bool = _f(True, "", "feed the estimate to the controller instead of the true pose")
    sigma_a: float = _f(0.5, "m/s^2", "EKF process noise: unmodelled acceleration", gt=0.0, min=1e-9, max=1e4,
                        why="a process noise, typically 0.1-10 m/s^2")
    sigma_omega: float = _f(2.0, "rad/s", "EKF process noise: unmodelled angular rate", gt=0.0, min=1e-9, max=1e4,
                            why="a process noise, typically 1-20 rad/s")
    prior_position: List[float] = _f([], "m", "prior position (default: the robot's initial position)",
                                     max_items=3, **POSITION)
    prior_direction: List[float] = _f([], "", "prior moment direction (default: from the initial pose)",
                                      max_items=3, **DIRECTION)
    prior_position_std: float = _f(0.002, "m", "prior position standard deviation", gt=0.0, min=1e-9, max=10.0,
                                   why="from 1 nm to the 10 m room")
    prior_direction_std_deg: float = _f(5.0, "deg", "prior direction standard deviation", gt=0.0, min=1e-6,
                                        max=360.0, why="at most one turn")

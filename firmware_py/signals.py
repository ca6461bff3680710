"""Typed, preallocated slots between the bus adapter and the control step.

Real-time safe: each object is created once at start-up and then filled in place. Conventions
(axes, signs, units) are in docs/conventions.md. All wheel values here are already converted
by the adapter: wheel relative to chassis, wheel-forward positive, SI units.
"""

from __future__ import annotations

import math
import sys
from typing import Final

# Fault bits carried in the controller's status and returned by the control step.
FAULT_NONE = 0
FAULT_NONFINITE_INPUT = 1 << 0  # NaN/inf in a measurement or command
FAULT_NONFINITE_OUTPUT = 1 << 1  # the law produced NaN/inf (torque forced to 0)
FAULT_FALL = 1 << 2  # |pitch| beyond the fall limit
FAULT_IMU_TIMEOUT = 1 << 3
FAULT_IMU_ERRORS = 1 << 4  # counter/CRC/status errors beyond the budget
FAULT_ENCODER_TIMEOUT = 1 << 5
FAULT_DRIVE_ERROR = 1 << 6
FAULT_HEARTBEAT_LOST = 1 << 7
FAULT_RIDER_LOST = 1 << 8  # rider command lost/stale/corrupt: controlled stop, keep balancing
FAULT_SATURATED = 1 << 9  # torque was clipped this cycle (informational)
# Status bits (informational, never a reason for torque off by themselves).
FAULT_RIDER_WARNING = 1 << 10  # DEGRADED: slowing to a stop, a handlebar display warns the rider
FAULT_PREDICTED = 1 << 11  # this cycle ran on a prediction (a sample missing, late or rejected)
FAULT_TIMING = 1 << 12  # a timing anomaly (late, skewed, duplicated, counter seen) this cycle
FAULT_IMPLAUSIBLE = 1 << 13  # an implausible measurement was dropped this cycle
FAULT_RX_ERROR = 1 << 14  # the bus interface raised on receive (counted, the loop goes on)
FAULT_INTERNAL = 1 << 15  # the controller itself failed (an exception): FAULT, torque 0, IDLE


def fault_names() -> dict[int, str]:
    """Every FAULT_* bit of this module, by value, named as in the DBC's FAULT_CODE table but in
    lower case ("fall", "imu_timeout"); FAULT_NONE left out. Not real-time (reflection)."""
    module = sys.modules[__name__]  # a compiled build keeps its globals in the module too
    return dict(sorted(
        (value, name[len("FAULT_"):].lower())
        for name, value in vars(module).items()
        if name.startswith("FAULT_") and isinstance(value, int) and value != FAULT_NONE
    ))


# The slots of Measurements, by name (a compiled build's classes have no __slots__ attribute).
MEASUREMENT_FIELDS: Final = (
    "accel_x_m_s2",
    "accel_y_m_s2",
    "accel_z_m_s2",
    "gyro_x_rad_s",
    "gyro_y_rad_s",
    "gyro_z_rad_s",
    "left_rel_angle_rad",
    "left_rel_rate_rad_s",
    "right_rel_angle_rad",
    "right_rel_rate_rad_s",
)


class Measurements:
    """One sensor sample as the control step sees it."""

    __slots__ = MEASUREMENT_FIELDS

    def __init__(self) -> None:
        # IMU, ISO 8855 sensor axes (x forward, y left, z up), specific force.
        self.gyro_x_rad_s = 0.0
        self.gyro_y_rad_s = 0.0
        self.gyro_z_rad_s = 0.0
        self.accel_x_m_s2 = 0.0
        self.accel_y_m_s2 = 0.0
        self.accel_z_m_s2 = 9.80665
        # Encoders: wheel relative to chassis, wheel-forward positive.
        self.left_rel_angle_rad = 0.0
        self.right_rel_angle_rad = 0.0
        self.left_rel_rate_rad_s = 0.0
        self.right_rel_rate_rad_s = 0.0

    def all_finite(self) -> bool:
        """True when every slot is a finite number (real-time safe, no allocation)."""
        return (
            math.isfinite(self.gyro_x_rad_s)
            and math.isfinite(self.gyro_y_rad_s)
            and math.isfinite(self.gyro_z_rad_s)
            and math.isfinite(self.accel_x_m_s2)
            and math.isfinite(self.accel_y_m_s2)
            and math.isfinite(self.accel_z_m_s2)
            and math.isfinite(self.left_rel_angle_rad)
            and math.isfinite(self.right_rel_angle_rad)
            and math.isfinite(self.left_rel_rate_rad_s)
            and math.isfinite(self.right_rel_rate_rad_s)
        )


class SupersededSamples:
    """IMU samples a newer one replaced before any cycle read them (two or more complete in
    one period: a late cycle, or jitter on the bus): how many, and the mean of their specific
    force (x, z; m/s², ISO 8855 sensor axes). The tilt filter gives each its accelerometer
    pull, so that no real sample's pull is lost (firmware_py/control/estimator.py), on a cycle
    with both encoders real (firmware_py/app.py says why). Filled by
    firmware_py.imu_reader.ImuReader, read by the control step; ``n`` = 0: none."""

    __slots__ = ("accel_x_m_s2", "accel_z_m_s2", "n")

    def __init__(self) -> None:
        self.n = 0
        self.accel_x_m_s2 = 0.0
        self.accel_z_m_s2 = 0.0


class Commands:
    """The rider's commands."""

    __slots__ = ("speed_cmd_m_s", "yaw_ref_rad")

    def __init__(self) -> None:
        self.speed_cmd_m_s = 0.0
        # Yaw reference in the state convention (turning right positive), same origin as the
        # estimator's integrated yaw (heading at release from the stand).
        self.yaw_ref_rad = 0.0


class TorqueOutput:
    """What one control step produces: wheel torques (N·m, wheel-forward positive)."""

    __slots__ = ("fault", "torque_left_nm", "torque_right_nm")

    def __init__(self) -> None:
        self.torque_left_nm = 0.0
        self.torque_right_nm = 0.0
        self.fault = FAULT_NONE

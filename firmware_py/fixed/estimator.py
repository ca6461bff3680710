"""State estimator in Q8.24: the float estimator's equations (firmware_py.control.estimator)
with table sin/cos/atan2 and saturating integer arithmetic.

Every state (pitch, pitch rate, speed, yaw, yaw rate, filtered v̇ and ω̇_p) is Q8.24, so the
yaw angle saturates at ±128 rad (20 turns from release; docs/fixed_point.md). The filter
coefficients dt/(τ + dt) are computed with one integer division per cycle, so a varying dt is
handled exactly as in the float estimator; with ``sample_period_s`` the accelerometer's pull of
one sample, T/(τ + T), is computed once here (the float twin's rule).
"""

from __future__ import annotations

from firmware_py.control.config import ControlConfig
from firmware_py.control.estimator import MAX_SUPERSEDED_PULL, check_sample_period
from firmware_py.fixed.qmath import (
    FRAC24,
    ONE24,
    add,
    atan2_24,
    check_fits,
    cos24,
    div,
    mul24,
    sin24,
    sub,
)


class FixedStateEstimator:
    """Complementary tilt filter, wheel/gyro speed, blended yaw; all values Q8.24."""

    def __init__(self, config: ControlConfig, sample_period_s: float | None = None) -> None:
        c = config
        self.radius = check_fits("wheel_radius_m", c.wheel_radius_m, FRAC24)
        self.half_radius = check_fits("wheel_radius_m", 0.5 * c.wheel_radius_m, FRAC24)
        self.radius_over_track = check_fits(
            "track_width_m", c.wheel_radius_m / c.track_width_m, FRAC24
        )
        self.mount_z = check_fits("imu_mount_z_m", c.imu_mount_z_m, FRAC24)
        self.mount_x = check_fits("imu_mount_x_m", c.imu_mount_x_m, FRAC24)
        self.tau_tilt = check_fits("tilt_time_constant_s", c.tilt_time_constant_s, FRAC24)
        self.max_filter_dt = check_fits("filter_max_dt_s", c.filter_max_dt_s, FRAC24)
        self.tau_accel = check_fits(
            "accel_filter_time_constant_s", c.accel_filter_time_constant_s, FRAC24
        )
        self.gyro_weight = check_fits("yaw_gyro_weight", c.yaw_gyro_weight, FRAC24)
        self.gyro_saturation = check_fits("gyro_saturation_rad_s", c.gyro_saturation_rad_s,
                                          FRAC24)
        period = check_sample_period(sample_period_s)
        # One sample's pull (None: the cycle's, from its dt; the float twin's rule).
        self.sample_pull: int | None = None
        if period is not None:
            step = check_fits("sample_period_s", period, FRAC24)
            self.sample_pull = div(step, add(self.tau_tilt, step), FRAC24)
        self.reset()

    def reset(self) -> None:
        """Forget everything; the next update re-initialises the tilt from the accelerometer."""
        self.pitch = 0
        self.pitch_rate = 0
        self.speed = 0
        self.yaw = 0
        self.yaw_rate = 0
        self.accel = 0
        self.pitch_acc = 0
        self.initialised = False
        self._last_speed = 0
        self._last_rate = 0

    def update(self, gyro_x: int, gyro_y: int, gyro_z: int, accel_x: int, accel_z: int,
               left_rate: int, right_rate: int, dt: int, accel_valid: bool = True,
               superseded_n: int = 0, superseded_accel_x: int = 0,
               superseded_accel_z: int = 0) -> None:
        """Advance by one sample; every argument in Q8.24 (rad/s, m/s², s), dt > 0.
        ``accel_valid`` False: the accelerometer does not pull the tilt (float twin).
        ``superseded_n`` > 0: that many real samples arrived before this one unread, with
        that mean specific force; each pulls as one sample, up to MAX_SUPERSEDED_PULL
        (float twin)."""
        rate = gyro_y
        speed = add(mul24(add(left_rate, right_rate), self.half_radius), mul24(rate, self.radius))
        if not self.initialised:
            self.pitch = atan2_24(-accel_x, accel_z)
            self._last_speed = speed
            self._last_rate = rate
            self.initialised = True
        fdt = dt if dt < self.max_filter_dt else self.max_filter_dt  # one sample's step at most
        alpha_d = div(fdt, add(self.tau_accel, fdt), FRAC24)
        dv = div(sub(speed, self._last_speed), dt, FRAC24)
        self.accel = add(self.accel, mul24(sub(dv, self.accel), alpha_d))
        dw = div(sub(rate, self._last_rate), dt, FRAC24)
        self.pitch_acc = add(self.pitch_acc, mul24(sub(dw, self.pitch_acc), alpha_d))
        self._last_speed = speed
        self._last_rate = rate
        th = self.pitch
        s = sin24(th)
        co = cos24(th)
        a = self.accel
        wdot = self.pitch_acc
        rate_sq = mul24(rate, rate)
        fx = sub(accel_x, sub(add(mul24(a, co), mul24(wdot, self.mount_z)),
                              mul24(rate_sq, self.mount_x)))
        fz = sub(accel_z, sub(sub(mul24(a, s), mul24(rate_sq, self.mount_z)),
                              mul24(wdot, self.mount_x)))
        th_acc = atan2_24(-fx, fz)
        pull_k = self.sample_pull
        if pull_k is None:
            pull_k = div(fdt, add(self.tau_tilt, fdt), FRAC24)
        k = pull_k if accel_valid else 0
        th_pred = add(th, mul24(rate, dt))
        pull = mul24(sub(th_acc, th_pred), k)
        if accel_valid and 0 < superseded_n <= MAX_SUPERSEDED_PULL:
            fxs = sub(superseded_accel_x, sub(add(mul24(a, co), mul24(wdot, self.mount_z)),
                                              mul24(rate_sq, self.mount_x)))
            fzs = sub(superseded_accel_z, sub(sub(mul24(a, s), mul24(rate_sq, self.mount_z)),
                                              mul24(wdot, self.mount_x)))
            pull = add(pull, mul24(sub(atan2_24(-fxs, fzs), th_pred), k * superseded_n))
        self.pitch = add(th_pred, pull)
        self.pitch_rate = rate
        self.speed = speed
        th = self.pitch
        yaw_gyro = sub(mul24(gyro_x, sin24(th)), mul24(gyro_z, cos24(th)))
        yaw_odo = mul24(sub(left_rate, right_rate), self.radius_over_track)
        w = self.gyro_weight
        sat = self.gyro_saturation
        if not (-sat < gyro_z < sat and -sat < gyro_x < sat):
            w = 0  # a clipped gyro reading would drag the yaw estimate: odometry only
        self.yaw_rate = add(mul24(yaw_gyro, w), mul24(yaw_odo, ONE24 - w))
        self.yaw = add(self.yaw, mul24(self.yaw_rate, dt))

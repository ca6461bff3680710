"""State estimator from what the bus carries (the one place where ISO sensor axes become state).

Inputs (firmware_py.signals.Measurements): ISO 8855 gyro (x fwd, y left, z up) and specific
force, wheel angles/rates relative to the chassis (wheel-forward positive).

Axis mapping (docs/conventions.md; chassis pitched by θ_p about the axle):
    ω_p = gyro_y;   ω_y = gyro_x·sin θ_p − gyro_z·cos θ_p   (turning right positive)
    accel_x = a·cos θ + h·ω̇_p − x_m·ω_p² − g·sin θ,  accel_z = a·sin θ − x_m·ω̇_p − h·ω_p² + g·cos θ
where a is the forward acceleration of the axle and (x_m, h) the IMU mount (forward, up) from
the axle. The accelerometer is corrected by the estimated a (filtered derivative of the wheel
speed) and ω̇_p (filtered derivative of the gyro), then the tilt is
θ_acc = atan2(−f_x, f_z) and fused with the integrated gyro in a complementary filter
(crossover time constant tilt_time_constant_s). The derivative filters step by the cycle's dt up
to filter_max_dt_s: after a host stall the cycle's dt is the stall (the gyro and yaw integrate
it), but its one sample weighs as one sample (a 35 ms stall gave one sample 17 times the pull
and moved the pitch estimate by 0.8°, docs/safety.md, "Controller stall"). The accelerometer's
pull is one sample's: with ``sample_period_s`` (the sensor's period; the firmware passes it)
every real sample pulls by T/(τ + T) however long the cycle that brought it, so that
θ_acc's error, which cancels over consecutive samples, is summed with equal weights when the
cycles are not periodic (a sample-triggered cycle under late samples: docs/safety.md, "Speed
tracking under IMU loss"); without it, by the cycle's dt up to filter_max_dt_s.

Speed: v = R·(ω_L,rel + ω_R,rel)/2 + R·ω_p. Yaw rate: a weighted blend of the gyro and the
odometry R·(ω_L,rel − ω_R,rel)/D (the pitch rate cancels in the difference; odometry alone
while the gyro reads at its range limit); yaw is its
integral from release, yaw error = yaw − yaw_ref.
"""

from __future__ import annotations

import math

from firmware_py.control.config import ControlConfig
from firmware_py.signals import Measurements, SupersededSamples

# Superseded samples pulled (firmware_py.signals.SupersededSamples): up to two, what jitter
# within a period and a cycle up to two periods late leave. More is a stall's backlog, after
# which the derivative filters stepped once for many samples and this cycle's corrections are
# not those of the samples' own times: then only the newest pulls, as one sample.
MAX_SUPERSEDED_PULL = 2


def check_sample_period(sample_period_s: float | None) -> float | None:
    """``sample_period_s`` as given: None, or finite and > 0 (ValueError otherwise)."""
    if sample_period_s is None:
        return None
    if isinstance(sample_period_s, bool) or not (
            isinstance(sample_period_s, (int, float)) and math.isfinite(sample_period_s)
            and sample_period_s > 0.0):
        raise ValueError(f"sample_period_s must be finite and > 0, got {sample_period_s!r}")
    return float(sample_period_s)


class StateEstimator:
    """Complementary tilt filter, wheel/gyro speed, blended yaw; allocation-free update()."""

    def __init__(self, config: ControlConfig, sample_period_s: float | None = None) -> None:
        self.cfg = config
        self.sample_period_s = check_sample_period(sample_period_s)
        self.reset()

    def reset(self) -> None:
        """Forget everything; the next update re-initialises the tilt from the accelerometer."""
        self.pitch_rad = 0.0
        self.pitch_rate_rad_s = 0.0
        self.speed_m_s = 0.0
        self.yaw_rad = 0.0
        self.yaw_rate_rad_s = 0.0
        self.accel_m_s2 = 0.0
        self.pitch_acc_rad_s2 = 0.0
        self.accel_tilt_rad = 0.0  # θ_acc of the last sample (what the accelerometer says)
        self.initialised = False
        self._last_speed = 0.0
        self._last_rate = 0.0

    def update(self, m: Measurements, dt_s: float, accel_valid: bool = True,
               superseded: SupersededSamples | None = None) -> None:
        """Advance the estimate by one sample (inputs already checked finite).

        ``accel_valid`` False (a predicted IMU sample, firmware_py/predictor.py): the tilt
        is the integrated gyro alone, the accelerometer does not pull it. ``superseded``
        (with ``accel_valid``): real samples that arrived since the last cycle before this
        one; each pulls as one sample, with its mean specific force and this cycle's
        corrections."""
        c = self.cfg
        r = c.wheel_radius_m
        rate = m.gyro_y_rad_s
        speed = r * 0.5 * (m.left_rel_rate_rad_s + m.right_rel_rate_rad_s) + r * rate
        if not self.initialised:
            self.pitch_rad = math.atan2(-m.accel_x_m_s2, m.accel_z_m_s2)
            self._last_speed = speed
            self._last_rate = rate
            self.initialised = True
        # Filtered derivatives for the accelerometer correction (one sample's step at most).
        fdt = dt_s if dt_s < c.filter_max_dt_s else c.filter_max_dt_s
        alpha_d = fdt / (c.accel_filter_time_constant_s + fdt)
        self.accel_m_s2 += alpha_d * ((speed - self._last_speed) / dt_s - self.accel_m_s2)
        self.pitch_acc_rad_s2 += alpha_d * ((rate - self._last_rate) / dt_s
                                            - self.pitch_acc_rad_s2)
        self._last_speed = speed
        self._last_rate = rate
        th = self.pitch_rad
        s = math.sin(th)
        co = math.cos(th)
        h = c.imu_mount_z_m
        xm = c.imu_mount_x_m
        a = self.accel_m_s2
        wdot = self.pitch_acc_rad_s2
        fx = m.accel_x_m_s2 - (a * co + h * wdot - xm * rate * rate)
        fz = m.accel_z_m_s2 - (a * s - h * rate * rate - xm * wdot)
        th_acc = math.atan2(-fx, fz)
        self.accel_tilt_rad = th_acc
        # Complementary filter: gyro integration, accelerometer pull with time constant tau.
        pdt = fdt if self.sample_period_s is None else self.sample_period_s
        k = pdt / (c.tilt_time_constant_s + pdt) if accel_valid else 0.0
        th_pred = th + rate * dt_s
        pull = k * (th_acc - th_pred)
        if accel_valid and superseded is not None and 0 < superseded.n <= MAX_SUPERSEDED_PULL:
            # Every real sample's pull, not only the newest's: summed over consecutive samples
            # θ_acc's error (the chassis's real acceleration) cancels, and a dropped term
            # would leave a slow pitch error (docs/safety.md, "Speed tracking under IMU loss").
            fx = superseded.accel_x_m_s2 - (a * co + h * wdot - xm * rate * rate)
            fz = superseded.accel_z_m_s2 - (a * s - h * rate * rate - xm * wdot)
            pull += superseded.n * k * (math.atan2(-fx, fz) - th_pred)
        self.pitch_rad = th_pred + pull
        self.pitch_rate_rad_s = rate
        self.speed_m_s = speed
        th = self.pitch_rad
        yaw_gyro = m.gyro_x_rad_s * math.sin(th) - m.gyro_z_rad_s * math.cos(th)
        yaw_odo = r * (m.left_rel_rate_rad_s - m.right_rel_rate_rad_s) / c.track_width_m
        w = c.yaw_gyro_weight
        sat = c.gyro_saturation_rad_s
        if not (-sat < m.gyro_z_rad_s < sat and -sat < m.gyro_x_rad_s < sat):
            w = 0.0  # a clipped gyro reading would drag the yaw estimate: odometry only
        self.yaw_rate_rad_s = w * yaw_gyro + (1.0 - w) * yaw_odo
        self.yaw_rad += self.yaw_rate_rad_s * dt_s

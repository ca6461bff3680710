"""The wheel/IMU agreement check in Q8.24: firmware_py.agreement.AgreementCheck's test (read its
docstring for the kinematics and the bound) on the predictor's converted integers.

Each wheel and the gyro imply the axle's speed change since the last sample where all three
agreed; a wheel whose residual exceeds what ±50 N·m can do in the elapsed time, plus the noise
allowance, is dropped (both at once: the IMU). It only decides drop bits, but it runs on the
same values as the rest of the ride-through path, so a C port keeps it in fixed point too:

* rates, residuals, the bound and the noise allowance are Q8.24 (rad/s); the bound's slope
  a_max/R (154 rad/s² on the default config, beyond Q8.24's ±128) is Q16.16, so
  ``mul16(elapsed, slope)`` gives a Q8.24 rate;
* time is the elapsed time since the reference sample (Q8.24 s, the sum of the cycles' dt,
  saturating at 128 s, where the bound is already beyond any rate), not an absolute clock;
* ``max_ratio`` (a statistic for the campaign and the docs) is kept as a Q8.24 ratio and read
  as a float.

Same counters (``left``, ``right``, ``imu``, ``total``, ``counts()``) and ``reset`` as the float
check. Real-time safe after construction: ``check`` allocates nothing of ours.
"""

from __future__ import annotations

from firmware_py.agreement import AgreementCounters
from firmware_py.fixed.qmath import (
    FRAC16,
    FRAC24,
    ONE24,
    Q_MAX,
    add,
    check_fits,
    cos24,
    div,
    mul16,
    mul24,
    sin24,
    sub,
    to_q,
)

_INV24 = 1.0 / ONE24


class FixedAgreementCheck(AgreementCounters):
    """Wheels against the IMU, per cycle, in Q8.24 (see the module docstring)."""

    def __init__(self, radius_m: float, track_width_m: float, max_accel_m_s2: float,
                 noise_rad_s: float = 0.3, resync_after: int = 5) -> None:
        if not (radius_m > 0.0 and track_width_m > 0.0 and max_accel_m_s2 > 0.0
                and noise_rad_s >= 0.0 and resync_after >= 1):
            raise ValueError("FixedAgreementCheck: radius, track and acceleration must be > 0, "
                             "noise >= 0, resync_after >= 1")
        self.radius_m = radius_m
        self.max_rate_change_rad_s2 = max_accel_m_s2 / radius_m  # of v/R, as the float check
        self.noise_rad_s = noise_rad_s
        self.resync_after = resync_after
        self.half_track_over_r = check_fits("track_width_m", 0.5 * track_width_m / radius_m,
                                            FRAC24)
        if not self.max_rate_change_rad_s2 < Q_MAX / (1 << FRAC16):
            raise ValueError(f"FixedAgreementCheck: the bound's slope a_max/R = "
                             f"{self.max_rate_change_rad_s2:.6g} rad/s² does not fit Q15.16 "
                             f"(< 32768); check the nominal model and wheel_radius_m")
        self.slope = to_q(self.max_rate_change_rad_s2, FRAC16)
        self.noise = to_q(noise_rad_s, FRAC24)
        self.left = 0
        self.right = 0
        self.imu = 0
        self.max_ratio_q = 0  # largest |residual|/bound seen, Q8.24
        self._run = 0
        self._have = False
        self._elapsed = 0  # since the reference sample, Q8.24 s
        self._wl = 0
        self._wr = 0
        self._wp = 0
        self._r = 0

    @property
    def max_ratio(self) -> float:
        """Largest |residual|/bound seen while all agreed (the float check's statistic)."""
        return self.max_ratio_q * _INV24


    def check(self, gyro_x: int, gyro_y: int, gyro_z: int, left_rate: int, right_rate: int,
              imu_new: bool, left_new: bool, right_new: bool, pitch: int, dt: int) -> int:
        """DROP_* bits of the measurements that disagree (0 when all agree or not all new);
        every value Q8.24 (rad/s, rad, s), ``dt`` this cycle's period."""
        self._elapsed = add(self._elapsed, dt)
        if not (imu_new and left_new and right_new):
            return 0
        r = sub(mul24(gyro_x, sin24(pitch)), mul24(gyro_z, cos24(pitch)))
        if self._have and self._run < self.resync_after:
            bound = add(mul16(self._elapsed, self.slope), self.noise)
            dwp = sub(gyro_y, self._wp)
            dr = mul24(sub(r, self._r), self.half_track_over_r)
            res_l = sub(add(sub(left_rate, self._wl), dwp), dr)
            res_r = add(add(sub(right_rate, self._wr), dwp), dr)
            bad_l = res_l > bound or res_l < -bound
            bad_r = res_r > bound or res_r < -bound
            if not (bad_l or bad_r):
                abs_l = res_l if res_l >= 0 else -res_l
                abs_r = res_r if res_r >= 0 else -res_r
                worst = abs_l if abs_l > abs_r else abs_r
                if worst > mul24(bound, self.max_ratio_q):
                    self.max_ratio_q = div(worst, bound, FRAC24)
            drop = self._judge(bad_l, bad_r)
            if drop:
                return drop
        self._run = 0
        self._have = True
        self._elapsed = 0
        self._wl = left_rate
        self._wr = right_rate
        self._wp = gyro_y
        self._r = r
        return 0

"""Agreement between the two wheels and the IMU (a plausibility check across sensors).

Kinematics (no slip; ω_rel the wheel rate relative to the chassis, r the yaw rate turning right
positive, D the track, R the wheel radius, ω_p the pitch rate):
    ω_L,rel = (v + r·D/2)/R − ω_p,   ω_R,rel = (v − r·D/2)/R − ω_p,
so between two samples each wheel and the IMU (gyro: ω_p and r) imply the axle's speed change:
    Δv/R = Δω_L,rel + Δω_p − (D/2R)·Δr = Δω_R,rel + Δω_p + (D/2R)·Δr.
Physics bounds |Δv| by what ±50 N·m can do: |v̇| ≤ |B2|·C_θ,max + |A23|·sin θ_fall
(nominal model, firmware_py/predictor.py; 0.1466·100 + 32.34·0.5 = 30.8 m/s² on the default
config), so each wheel must satisfy |Δv/R| ≤ a_max·Δt/R + ``noise_rad_s`` (0.31 rad/s per
2 ms period plus the noise allowance). A wheel that breaks it alone is dropped for this cycle
(``left``/``right``); both at once point at their common term, the IMU's gyro (``imu``). A
dropped measurement is a missing sample (the ride-through predicts it). The reference is the
last sample where all three agreed; after ``resync_after`` disagreements in a row the next
sample is taken as the new reference (a lasting offset, e.g. slip, is not a spike).

Real-time safe after construction: ``check`` allocates nothing.
"""

from __future__ import annotations

import math

from firmware_py.signals import Measurements

DROP_IMU = 1
DROP_LEFT = 2
DROP_RIGHT = 4


def max_axle_accel_m_s2(a23: float, b2: float, torque_total_nm: float,
                        fall_limit_rad: float) -> float:
    """|v̇| the torque and a chassis at the fall limit can give (nominal model)."""
    return abs(b2) * torque_total_nm + abs(a23) * math.sin(fall_limit_rad)


class AgreementCounters:
    """The per-source counters and the reference state both twins of the check share."""

    left: int
    right: int
    imu: int
    _have: bool
    _run: int

    def reset(self) -> None:
        """Forget the reference (the next sample where all three are new becomes it)."""
        self._have = False
        self._run = 0

    def _judge(self, bad_left: bool, bad_right: bool) -> int:
        """Count a disagreement by its source (both wheels against the IMU: the IMU) and
        lengthen the run that ends in a resync; the DROP_* bits, 0 when both agree."""
        if bad_left and bad_right:
            self.imu += 1
            drop = DROP_IMU
        elif bad_left:
            self.left += 1
            drop = DROP_LEFT
        elif bad_right:
            self.right += 1
            drop = DROP_RIGHT
        else:
            return 0
        self._run += 1
        return drop

    @property
    def total(self) -> int:
        """Disagreements of every source."""
        return self.left + self.right + self.imu

    def counts(self) -> dict[str, int]:
        """The counters by name (for statistics; allocates)."""
        return {"agreement_left": self.left, "agreement_right": self.right,
                "agreement_imu": self.imu}


class AgreementCheck(AgreementCounters):
    """Wheels against the IMU, per cycle (see the module docstring)."""

    def __init__(self, radius_m: float, track_width_m: float, max_accel_m_s2: float,
                 noise_rad_s: float = 0.3, resync_after: int = 5) -> None:
        if not (radius_m > 0.0 and track_width_m > 0.0 and max_accel_m_s2 > 0.0
                and noise_rad_s >= 0.0 and resync_after >= 1):
            raise ValueError("AgreementCheck: radius, track and acceleration must be > 0, "
                             "noise >= 0, resync_after >= 1")
        self.radius_m = radius_m
        self.half_track_over_r = 0.5 * track_width_m / radius_m
        self.max_rate_change_rad_s2 = max_accel_m_s2 / radius_m  # of v/R
        self.noise_rad_s = noise_rad_s
        self.resync_after = resync_after
        self.left = 0  # counted by name: the left wheel disagreed
        self.right = 0
        self.imu = 0
        self.max_ratio = 0.0  # largest |residual|/bound seen (for the campaign and the docs)
        self._run = 0
        self._have = False
        self._t_s = 0.0
        self._wl = 0.0
        self._wr = 0.0
        self._wp = 0.0
        self._r = 0.0


    def check(self, m: Measurements, imu_new: bool, left_new: bool, right_new: bool,
              pitch_rad: float, now_s: float) -> int:
        """DROP_* bits of the measurements that disagree (0 when all agree or not all new)."""
        if not (imu_new and left_new and right_new):
            return 0
        wl = m.left_rel_rate_rad_s
        wr = m.right_rel_rate_rad_s
        wp = m.gyro_y_rad_s
        r = m.gyro_x_rad_s * math.sin(pitch_rad) - m.gyro_z_rad_s * math.cos(pitch_rad)
        if self._have and self._run < self.resync_after:
            bound = self.max_rate_change_rad_s2 * (now_s - self._t_s) + self.noise_rad_s
            dwp = wp - self._wp
            dr = self.half_track_over_r * (r - self._r)
            res_l = wl - self._wl + dwp - dr
            res_r = wr - self._wr + dwp + dr
            bad_l = res_l > bound or res_l < -bound
            bad_r = res_r > bound or res_r < -bound
            worst = (abs(res_l) if abs(res_l) > abs(res_r) else abs(res_r)) / bound
            if worst > self.max_ratio and not (bad_l or bad_r):
                self.max_ratio = worst
            drop = self._judge(bad_l, bad_r)
            if drop:
                return drop
        self._run = 0
        self._have = True
        self._t_s = now_s
        self._wl = wl
        self._wr = wr
        self._wp = wp
        self._r = r
        return 0

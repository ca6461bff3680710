"""Ride-through in Q-format: firmware_py.predictor.SamplePredictor's cycle (read its docstring
for the model, the paths of ``fill`` and the disturbance learning) in saturating integers.

``FixedSamplePredictor(config, period_s)`` is a drop-in replacement (``reset``, ``start``,
``fill``, ``learn``; ``agreement``, ``started``, ``carried``, ``carried_samples``,
``learnt_rate``, ``learnt_speed``, ``max_learn_span_cycles``, and the state as floats:
``pitch_rad``, ``pitch_rate_rad_s``, ``speed_m_s``, ``torque_nm``, ``dist_pitch_rad_s2``,
``dist_speed_m_s2``). The fixed backend's app builds it
(firmware_py.fixed.select.make_predictor).

Formats (firmware_py.fixed.qmath): pitch [rad], rates [rad/s], speed [m/s], the learnt
disturbances [rad/s², m/s²], the model's accelerations, dt, the late-sample age, the wheel
rates' half difference, the converted sensor values and the constants A43, B4, A23, B2, 1/R,
R/D, the IMU mount, g, 1/τ_sync, τ_d and the Kalman gain are Q8.24; the torque C_θ (the sum of
the wheel torques, ±100 N·m) and the history ring's torques Q16.16, so B·C_θ is
``mul16(B, C_θ)``, a Q8.24 acceleration. sin/cos are qmath's tables (≤ 6·10⁻⁶).

The boundary, where a C port reads its frames: ``fill`` reads the float ``Measurements`` slots
once (round to nearest, saturate; NaN reads as 0, the step itself refuses the sample), and the
synthesized values are written back as floats (exact: a Q8.24 value is a float; the fixed step
converts them back to the same integers). ``learn`` and ``start`` convert the step's float
outputs (exactly the fixed step's Q8.24 values) and the applied torque. The wheel angle slots
stay in their bus format (ODrive's Pos_Estimate is a float): a missing wheel's angle advances
by the Q8.24 increment rate·dt, added as a float (neither control step reads the angle, and an
angle in Q8.24 would saturate after 20 turns). Constants are computed once at construction with
the float predictor's own functions (``nominal_model``, ``wheel_rate_kalman_gain``, numpy) and
converted with a range check.

Two operations differ in form from the float code and are algebraically equal: the
disturbance update β·(Δ/dt) with β = dt/(τ_d + dt) is one division Δ/(τ_d + dt) (one rounding
instead of three), and /τ_sync is a multiply by 1/τ_sync. The carried-forward cycle count is
(age + period/2) / period in integers.

Real-time safe after construction: ``fill``/``learn`` create no objects of ours (the history
ring is two preallocated int lists); in CPython each integer operation makes a temporary int,
as in the fixed control step (docs/fixed_point.md).
"""

from __future__ import annotations

import math

from firmware_py.agreement import DROP_IMU, DROP_LEFT, DROP_RIGHT, max_axle_accel_m_s2
from firmware_py.control.config import ControlConfig
from firmware_py.fixed.agreement import FixedAgreementCheck
from firmware_py.fixed.qmath import (
    FRAC24,
    ONE16,
    ONE24,
    Q_MAX,
    Q_MIN,
    add,
    check_fits,
    cos24,
    div,
    mul16,
    mul24,
    sin24,
    sub,
)
from firmware_py.predictor import (
    G_STANDARD,
    check_history_cycles,
    max_learn_span_cycles,
    nominal_model,
    wheel_rate_kalman_gain,
)
from firmware_py.signals import Measurements

_SCALE24 = float(ONE24)
_SCALE16 = float(ONE16)
_INV24 = 1.0 / ONE24
_INV16 = 1.0 / ONE16


def _q(x: float, scale: float) -> int:
    """Boundary conversion float → Q: round to nearest, saturate (NaN → 0)."""
    y = x * scale
    if y >= Q_MAX:
        return Q_MAX
    if y <= Q_MIN:
        return Q_MIN
    if y != y:
        return 0
    return math.floor(y + 0.5)


def _const(name: str, value: float) -> int:
    """A constant derived at construction, in Q8.24; one that does not fit is refused."""
    if not abs(value) < Q_MAX * _INV24:
        raise ValueError(f"FixedSamplePredictor: {name} = {value} does not fit Q8.24 "
                         f"(|x| < 128) in the fixed backend")
    return _q(value, _SCALE24)


class FixedSamplePredictor:
    """Fills the slots of a missing sample with a prediction, in Q-format (module docstring)."""

    def __init__(self, config: ControlConfig, period_s: float,
                 disturbance_time_constant_s: float = 0.5,
                 sync_time_constant_s: float = 0.02, history_cycles: int = 128) -> None:
        check_history_cycles(history_cycles)
        if not sync_time_constant_s > 0.0:
            raise ValueError(f"sync_time_constant_s must be > 0, got {sync_time_constant_s!r}")
        c = config
        self.cfg = c
        self.period_s = period_s
        self.history_cycles = history_cycles
        self._hist_pitch = [0] * history_cycles  # θ̂_k after cycle k, Q8.24 (ring)
        self._hist_torque = [0] * history_cycles  # C_θ from cycle k on, Q16.16
        self._hist_i = 0
        self._hist_n = 0
        # The float model and gain (construction only), kept for reading, then in Q8.24.
        self.a43, self.b4, self.a23, self.b2 = nominal_model(c)
        self.radius_m = c.wheel_radius_m
        self.gain = wheel_rate_kalman_gain(self.a43, self.a23, self.radius_m, period_s)
        self.disturbance_time_constant_s = disturbance_time_constant_s
        self.max_learn_span_cycles = max_learn_span_cycles(disturbance_time_constant_s,
                                                           period_s)
        self.sync_time_constant_s = sync_time_constant_s
        self.q_a43 = _const("A43 = -ref_torque_per_lean_nm_rad·B4", self.a43)
        self.q_b4 = _const("B4 = 1/ref_torque_per_pitch_accel_nm_s2_rad", self.b4)
        self.q_a23 = _const("A23 = ref_accel_per_lean_m_s2_rad + A43·B2/B4", self.a23)
        self.q_b2 = _const("B2 = -ref_flat_rate_gain_m_rad·B4", self.b2)
        self.q_gain = (_const("K_theta", self.gain[0]), _const("K_omega", self.gain[1]),
                       _const("K_v", self.gain[2]))
        self.q_inv_r = check_fits("wheel_radius_m", 1.0 / c.wheel_radius_m, FRAC24)
        self.q_r_over_track = check_fits("track_width_m", c.wheel_radius_m / c.track_width_m,
                                         FRAC24)
        self.q_mount_z = check_fits("imu_mount_z_m", c.imu_mount_z_m, FRAC24)
        self.q_mount_x = check_fits("imu_mount_x_m", c.imu_mount_x_m, FRAC24)
        self.q_g = _const("g", G_STANDARD)
        self.q_period = _const("period_s", period_s)
        self.q_inv_sync = _const("1/sync_time_constant_s", 1.0 / sync_time_constant_s)
        self.q_tau_d = _const("disturbance_time_constant_s", disturbance_time_constant_s)
        if self.q_period <= 0:
            raise ValueError(f"period_s must be at least one Q8.24 LSB, got {period_s!r}")
        self.agreement = FixedAgreementCheck(
            c.wheel_radius_m, c.track_width_m,
            max_axle_accel_m_s2(self.a23, self.b2, 2.0 * c.torque_limit_nm, c.fall_limit_rad))
        self.reset()

    # ---------------------------------------------------------------- the state, as floats
    @property
    def pitch_rad(self) -> float:
        """The filter's pitch."""
        return self.pitch * _INV24

    @property
    def pitch_rate_rad_s(self) -> float:
        """The filter's pitch rate."""
        return self.pitch_rate * _INV24

    @property
    def speed_m_s(self) -> float:
        """The filter's speed."""
        return self.speed * _INV24

    @property
    def torque_nm(self) -> float:
        """C_θ applied last cycle (sum of the wheel torques)."""
        return self.torque * _INV16

    @property
    def dist_pitch_rad_s2(self) -> float:
        """The learnt disturbance on the pitch acceleration."""
        return self.dist_pitch * _INV24

    @property
    def dist_speed_m_s2(self) -> float:
        """The learnt disturbance on the axle acceleration."""
        return self.dist_speed * _INV24

    def reset(self) -> None:
        """Forget the state and the learnt disturbance."""
        self.pitch = 0
        self.pitch_rate = 0
        self.speed = 0
        self.torque = 0
        self.dist_pitch = 0
        self.dist_speed = 0
        self._pred_pitch = 0
        self._pred_rate = 0
        self._pred_speed = 0
        self._est_pitch = 0
        self._half_diff = 0
        self._gyro_x = 0
        self._gyro_z = 0
        # This cycle's converted sample (the frame a C port reads), Q8.24.
        self._gx = 0
        self._gy = 0
        self._gz = 0
        self._ax = 0
        self._az = 0
        self.started = False
        self._rate_span = -1  # model steps since the last real rate (speed); -1: no chain
        self._speed_span = -1
        self.learnt_rate = False
        self.learnt_speed = False
        self.carried = False
        self.carried_samples = 0
        self.carried_cycles = 0  # this cycle's sample: carried over so many cycles
        self._hist_n = 0
        self.imu_used = False  # this cycle: new and passed the agreement check (fill)
        self.encoders_used = False
        self.rate_predicted = False  # this cycle's pitch rate is the prediction (fill)
        self.agreement.reset()

    def start(self, pitch_rad: float, pitch_rate_rad_s: float, speed_m_s: float) -> None:
        """Take the estimator's state as the starting point (at release)."""
        self.pitch = _q(pitch_rad, _SCALE24)
        self.pitch_rate = _q(pitch_rate_rad_s, _SCALE24)
        self.speed = _q(speed_m_s, _SCALE24)
        self._est_pitch = self.pitch
        self.started = True
        self._rate_span = -1
        self._speed_span = -1

    def fill(self, m: Measurements, imu_new: bool, left_new: bool, right_new: bool,
             dt_s: float, imu_lost: bool = False, imu_sample_age_s: float = 0.0,
             pitch_rate_held: bool = False) -> bool:
        """Predict one period; write synthesized values into the missing slots of ``m``
        (SamplePredictor.fill). Returns True when anything was synthesized."""
        dt = _q(dt_s, _SCALE24)
        self._gx = _q(m.gyro_x_rad_s, _SCALE24)
        self._gy = _q(m.gyro_y_rad_s, _SCALE24)
        self._gz = _q(m.gyro_z_rad_s, _SCALE24)
        self._ax = _q(m.accel_x_m_s2, _SCALE24)
        self._az = _q(m.accel_z_m_s2, _SCALE24)
        wl = _q(m.left_rel_rate_rad_s, _SCALE24)
        wr = _q(m.right_rel_rate_rad_s, _SCALE24)
        drop = self.agreement.check(self._gx, self._gy, self._gz, wl, wr, imu_new, left_new,
                                    right_new, self.pitch, dt)
        if drop:
            imu_new = imu_new and not drop & DROP_IMU
            left_new = left_new and not drop & DROP_LEFT
            right_new = right_new and not drop & DROP_RIGHT
        self.imu_used = imu_new
        self.encoders_used = left_new and right_new
        self.rate_predicted = imu_new and pitch_rate_held
        self.carried = False
        self.carried_cycles = 0
        if imu_new:
            age = _q(imu_sample_age_s, _SCALE24)
            if age + age >= self.q_period:
                self._carry_forward(m, age)
        th = self.pitch
        u = self.torque
        acc_w = add(add(mul24(self.q_a43, th), mul16(self.q_b4, u)), self.dist_pitch)
        acc_v = add(add(mul24(self.q_a23, th), mul16(self.q_b2, u)), self.dist_speed)
        w_pred = add(self.pitch_rate, mul24(acc_w, dt))
        th_pred = add(th, mul24(w_pred, dt))
        v_pred = add(self.speed, mul24(acc_v, dt))
        if self.rate_predicted:
            self._gy = w_pred
            m.gyro_y_rad_s = w_pred * _INV24
        enc_new = left_new and right_new
        if imu_new:
            self._gyro_x = self._gx
            self._gyro_z = self._gz
            if enc_new:
                self._half_diff = (wl - wr + 1) >> 1
                self._pred_pitch = th_pred
                self._pred_rate = w_pred
                self._pred_speed = v_pred
                return self.rate_predicted
        inv_r = self.q_inv_r
        if not imu_new:
            if enc_new and imu_lost:
                # Steady-state Kalman correction on the mean relative wheel rate.
                y = (wl + wr + 1) >> 1
                nu = sub(y, sub(mul24(v_pred, inv_r), w_pred))
                k = self.q_gain
                th_pred = add(th_pred, mul24(k[0], nu))
                w_pred = add(w_pred, mul24(k[1], nu))
                v_pred = add(v_pred, mul24(k[2], nu))
                self._rate_span = -1  # corrected: not learnt from (SamplePredictor)
                self._speed_span = -1
            est = self._est_pitch
            pull = sub(sub(th_pred, est), mul24(w_pred, dt))
            rate = add(w_pred, mul24(pull, self.q_inv_sync))
            self._synth_imu(m, add(est, mul24(rate, dt)), rate, acc_v, acc_w, enc_new, wl, wr)
        self._pred_pitch = th_pred
        self._pred_rate = w_pred
        self._pred_speed = v_pred
        if not enc_new:
            mean = sub(mul24(v_pred, inv_r), self._gy)
            hd = self._half_diff
            if not left_new and not right_new:
                left = add(mean, hd)
                right = sub(mean, hd)
            elif left_new:
                left = wl
                right = sub(sub(left, hd), hd)
            else:
                right = wr
                left = add(add(right, hd), hd)
            if not left_new:
                m.left_rel_rate_rad_s = left * _INV24
                m.left_rel_angle_rad += mul24(left, dt) * _INV24
            if not right_new:
                m.right_rel_rate_rad_s = right * _INV24
                m.right_rel_angle_rad += mul24(right, dt) * _INV24
        return True

    def _carry_forward(self, m: Measurements, age: int) -> None:
        """Bring a late IMU sample to now: the model over its age with the torques applied."""
        period = self.q_period
        n = (age + (period >> 1)) // period
        if n > self._hist_n:
            n = self._hist_n
        if n <= 0:
            return
        size = self.history_cycles
        hp = self._hist_pitch
        ht = self._hist_torque
        a43 = self.q_a43
        b4 = self.q_b4
        d = self.dist_pitch
        rate = self._gy
        dpitch = 0
        i = self._hist_i - n
        if i < 0:
            i += size
        k = 0
        while k < n:
            rate = add(rate, mul24(add(add(mul24(a43, hp[i]), mul16(b4, ht[i])), d), period))
            dpitch = add(dpitch, mul24(rate, period))
            i += 1
            if i == size:
                i = 0
            k += 1
        self._gy = rate
        m.gyro_y_rad_s = rate * _INV24
        c = cos24(dpitch)
        s = sin24(dpitch)
        ax = self._ax
        az = self._az
        self._ax = sub(mul24(ax, c), mul24(az, s))
        self._az = add(mul24(az, c), mul24(ax, s))
        m.accel_x_m_s2 = self._ax * _INV24
        m.accel_z_m_s2 = self._az * _INV24
        self.carried = True
        self.carried_samples += 1
        self.carried_cycles = n

    def _synth_imu(self, m: Measurements, pitch: int, rate: int, acc_v: int, acc_w: int,
                   enc_new: bool, wl: int, wr: int) -> None:
        s = sin24(pitch)
        co = cos24(pitch)
        h = self.q_mount_z
        xm = self.q_mount_x
        g = self.q_g
        rate_sq = mul24(rate, rate)
        self._gy = rate
        m.gyro_y_rad_s = rate * _INV24
        # Specific force of a chassis at this pitch (the estimator's model, inverted).
        ax = sub(sub(add(mul24(acc_v, co), mul24(h, acc_w)), mul24(xm, rate_sq)), mul24(g, s))
        az = add(sub(sub(mul24(acc_v, s), mul24(h, rate_sq)), mul24(xm, acc_w)), mul24(g, co))
        m.accel_x_m_s2 = ax * _INV24
        m.accel_z_m_s2 = az * _INV24
        if enc_new:
            yaw_odo = mul24(sub(wl, wr), self.q_r_over_track)
            m.gyro_x_rad_s = 0.0
            m.gyro_z_rad_s = -div(yaw_odo, co, FRAC24) * _INV24
        else:
            m.gyro_x_rad_s = self._gyro_x * _INV24
            m.gyro_z_rad_s = self._gyro_z * _INV24

    def learn(self, torque_nm: float, pitch_rad: float, pitch_rate_rad_s: float,
              speed_m_s: float, imu_real: bool, enc_real: bool, dt_s: float) -> None:
        """After the step (SamplePredictor.learn): the step's estimate becomes the state while
        the IMU is real; its residual against the prediction from the last real measurement
        updates the disturbance (d_v: with both sensors real)."""
        imu_real = imu_real and self.imu_used
        enc_real = enc_real and self.encoders_used
        u = _q(torque_nm, _SCALE16)
        th = _q(pitch_rad, _SCALE24)
        size = self.history_cycles
        i = self._hist_i
        self._hist_pitch[i] = th
        self._hist_torque[i] = u
        i += 1
        self._hist_i = 0 if i == size else i
        if self._hist_n < size:
            self._hist_n += 1
        # Against the prediction from the last real measurement (SamplePredictor.learn).
        limit = self.max_learn_span_cycles
        # A chain past the limit (or none) stays as it is until the next real measurement.
        rate_span = self._rate_span + 1 if 0 <= self._rate_span <= limit else self._rate_span
        speed_span = self._speed_span + 1 if 0 <= self._speed_span <= limit else self._speed_span
        both = imu_real and enc_real
        rate_real = imu_real and not self.rate_predicted
        self.learnt_rate = rate_real and 0 < rate_span <= limit
        self.learnt_speed = both and 0 < speed_span <= limit
        if self.learnt_rate or self.learnt_speed:
            # β·(Δ/dt) = Δ/(τ_d + dt): one division.
            den = add(self.q_tau_d, _q(dt_s, _SCALE24))
            if self.learnt_rate:
                rate = _q(pitch_rate_rad_s, _SCALE24)
                self.dist_pitch = add(self.dist_pitch,
                                      div(sub(rate, self._pred_rate), den, FRAC24))
            if self.learnt_speed:
                speed = _q(speed_m_s, _SCALE24)
                self.dist_speed = add(self.dist_speed,
                                      div(sub(speed, self._pred_speed), den, FRAC24))
        self._rate_span = 0 if rate_real else rate_span
        self._speed_span = 0 if both else speed_span
        self.torque = u
        self._est_pitch = th
        if imu_real:
            self.pitch = th
            self.pitch_rate = _q(pitch_rate_rad_s, _SCALE24)
            self.speed = _q(speed_m_s, _SCALE24) if enc_real else self._pred_speed
        else:
            self.pitch = self._pred_pitch
            self.pitch_rate = self._pred_rate
            self.speed = self._pred_speed

"""Ride-through: a missing, late or rejected sample is replaced by a prediction, every cycle.

The float backend's predictor: it works on the float ``Measurements`` slots before the control
step reads them; neither estimator changes. The fixed backend runs its Q-format twin,
firmware_py/fixed/predictor.py (the same cycle in Q8.24/Q16.16, with the agreement check's twin
firmware_py/fixed/agreement.py), chosen beside the step by firmware_py/fixed/select.py.

The model is the nominal linearisation the reference feed-forward already uses (ControlConfig:
B4 = 1/ref_torque_per_pitch_accel, A43 = −ref_torque_per_lean·B4, B2 = −κ·B4,
A23 = k_a + A43·B2/B4), with C_θ the wheel-torque sum applied last cycle and a disturbance
(d_ω, d_v: what the model misses, e.g. an unknown load or friction) learnt while both sensors
are present::

    ω⁻ = ω + dt·(A43·θ + B4·C_θ + d_ω);   θ⁻ = θ + dt·ω⁻;   v⁻ = v + dt·(A23·θ + B2·C_θ + d_v)

* IMU missing within its interval: the prediction alone (the encoders' rates are used as
  they are). IMU lost beyond it, encoders present: a steady-state Kalman filter on the one
  measurement left, the mean wheel rate relative to the chassis y = v/R − ω_p (pitch is
  observable from it and the known torque), corrects (θ⁻, ω⁻, v⁻).
* IMU missing either way: the synthesized sample brings the estimator onto the predicted
  pitch, gyro_y = ω̂ + (θ̂ − θ_est − ω̂·dt)/sync_time_constant_s, and the step is told the sample
  is predicted (``accel_valid`` False: its tilt filter integrates the gyro only, so the
  synthesized accelerometer, consistent with the pitch, is not used); yaw rate from odometry.
* IMU present without its pitch rate (a partial sample whose TX3 frame was lost,
  firmware_py/imu_reader.py): the pitch rate is ω⁻, the rest of the sample as measured (its x
  specific force gives the tilt filter its pull); ``rate_predicted``, and d_ω is not learnt
  from that cycle.
* encoders missing, IMU present: the wheel rates follow from v⁻ and the measured gyro (one wheel
  present: the other from it and the last wheel-speed difference).
* both missing: pure prediction (the interval of docs/safety.md bounds how long).
* IMU present but late (a delayed or skewed sample, its age known from MSG_CNT,
  firmware_py/imu_reader.py): the measurement is carried forward to now with the model and the
  torques applied since (a ring of the last ``history_cycles`` pitch estimates and torques):
  gyro_y += Σ dt·(A43·θ̂_k + B4·C_θ,k + d_ω) over the n cycles of its age, and the specific
  force is rotated by the pitch change over them, so the step sees a present sample
  (docs/safety.md, "Late samples").

The disturbance is learnt from each real measurement against the prediction from the last real
one, however many predicted cycles lie between (d_ω from the gyro, d_v from the speed, which
needs both sensors): that residual is the sum of the one-step residuals it spans, so the
updates telescope as they do with no gap, and a gap or a late sample adds no noise of its own.
Learning only from two real samples in a row had left the differentiated speed's noise
(about 5 m/s² a cycle, cancelling from one cycle to the next) uncancelled at every gap: with
20 % of the IMU samples lost the learnt d_v wandered by ±0.2 m/s², and the value it had when
the encoders were lost drifted the speed by 0.33 m/s in 6 s (docs/safety.md, "Timing with the
encoders lost"). A span longer than ``max_learn_span_cycles`` or one the wheel-rate Kalman
filter corrected is not learnt: the next real measurement starts a new one.

Before any of this, the wheels and the IMU are checked against each other
(firmware_py/agreement.py): a measurement that disagrees is treated as missing this cycle.

Real-time safe after construction: ``fill``/``learn`` allocate nothing.
"""

from __future__ import annotations

import math

from firmware_py.agreement import (
    DROP_IMU,
    DROP_LEFT,
    DROP_RIGHT,
    AgreementCheck,
    max_axle_accel_m_s2,
)
from firmware_py.control.config import ControlConfig
from firmware_py.signals import Measurements

G_STANDARD = 9.80665


def nominal_model(c: ControlConfig) -> tuple[float, float, float, float]:
    """(A43 [1/s²], B4 [1/(N·m·s²)], A23 [m/s² per rad], B2 [m/s² per N·m]) from the config."""
    if c.ref_torque_per_pitch_accel_nm_s2_rad == 0.0:
        raise ValueError("control.ref_torque_per_pitch_accel_nm_s2_rad: the predictor needs "
                         "the nominal model (1/B4), got 0")
    b4 = 1.0 / c.ref_torque_per_pitch_accel_nm_s2_rad
    a43 = -c.ref_torque_per_lean_nm_rad * b4
    b2 = -c.ref_flat_rate_gain_m_rad * b4
    a23 = c.ref_accel_per_lean_m_s2_rad + a43 * b2 / b4
    return a43, b4, a23, b2


def wheel_rate_kalman_gain(a43: float, a23: float, radius_m: float, dt_s: float,
                           accel_noise: float = 0.005, rate_noise_rad_s: float = 0.05
                           ) -> tuple[float, float, float]:
    """Steady-state Kalman gain K (θ, ω, v) for y = v/R − ω on the discrete nominal model
    (x̂ = x⁻ + K·(y − H·x⁻)).

    Process noise: ``accel_noise`` (rad/s² on ω, m/s² on v, white over one period: what the
    learnt disturbance leaves of the model error); measurement noise ``rate_noise_rad_s`` (the
    drive's velocity estimate). With the defaults the observer's poles are about −6.2, −5.7
    and −0.68 1/s: slow on purpose; faster observers made the FWNN law saturate and fall
    (the figures and their command: docs/safety.md, "IMU lost for good"). The Riccati
    equation is solved once at construction by the structured doubling algorithm (numpy; not
    real-time).
    """
    import numpy as np

    f = np.array([[1.0 + dt_s * dt_s * a43, dt_s, 0.0], [dt_s * a43, 1.0, 0.0],
                  [dt_s * a23, 0.0, 1.0]])
    h = np.array([[0.0, -1.0, 1.0 / radius_m]])
    q = np.diag([1e-12, (accel_noise * dt_s) ** 2, (accel_noise * dt_s) ** 2])
    r = rate_noise_rad_s ** 2
    # SDA for P = F P Fᵀ − F P Hᵀ (H P Hᵀ + r)⁻¹ H P Fᵀ + Q (the a-priori covariance).
    a_k = f.T.copy()
    g_k = h.T @ h / r
    h_k = q.copy()
    eye = np.eye(3)
    for _ in range(60):
        w = np.linalg.solve(eye + g_k @ h_k, eye)
        a_next = a_k @ w @ a_k
        g_k = g_k + a_k @ w @ g_k @ a_k.T
        h_next = h_k + a_k.T @ h_k @ w @ a_k
        done = np.max(np.abs(h_next - h_k)) <= 1e-15 * max(1.0, float(np.max(np.abs(h_next))))
        a_k, h_k = a_next, h_next
        if done:
            break
    p = h_k
    k = p @ h.T / (float((h @ p @ h.T)[0, 0]) + r)
    return float(k[0, 0]), float(k[1, 0]), float(k[2, 0])


def max_learn_span_cycles(disturbance_time_constant_s: float, period_s: float) -> int:
    """The longest chain of predicted cycles a residual is learnt across (both backends): a
    gap learnt at once moves d by β·span times its mean residual, at most half of it."""
    return max(1, int(0.5 * disturbance_time_constant_s / period_s))


def check_history_cycles(history_cycles: int) -> None:
    """Refuse a late-sample history ring of a size outside [1, 100000] (both backends)."""
    if not 1 <= history_cycles <= 100_000:
        raise ValueError(f"history_cycles must be in [1, 100000], got {history_cycles!r}")


class SamplePredictor:
    """Fills the slots of a missing sample with a prediction (see the module docstring)."""

    def __init__(self, config: ControlConfig, period_s: float,
                 disturbance_time_constant_s: float = 0.5,
                 sync_time_constant_s: float = 0.02, history_cycles: int = 128) -> None:
        check_history_cycles(history_cycles)
        self.cfg = config
        self.period_s = period_s
        self.history_cycles = history_cycles
        self._hist_pitch = [0.0] * history_cycles  # θ̂_k after cycle k (ring)
        self._hist_torque = [0.0] * history_cycles  # C_θ applied from cycle k on
        self._hist_i = 0  # the slot of the next cycle
        self._hist_n = 0  # cycles held so far (≤ history_cycles)
        self.a43, self.b4, self.a23, self.b2 = nominal_model(config)
        self.agreement = AgreementCheck(
            config.wheel_radius_m, config.track_width_m,
            max_axle_accel_m_s2(self.a23, self.b2, 2.0 * config.torque_limit_nm,
                                config.fall_limit_rad))
        self.radius_m = config.wheel_radius_m
        self.gain = wheel_rate_kalman_gain(self.a43, self.a23, self.radius_m, period_s)
        self.disturbance_time_constant_s = disturbance_time_constant_s
        self.sync_time_constant_s = sync_time_constant_s
        self.max_learn_span_cycles = max_learn_span_cycles(disturbance_time_constant_s,
                                                           period_s)
        self.reset()

    def reset(self) -> None:
        """Forget the state and the learnt disturbance."""
        self.pitch_rad = 0.0
        self.pitch_rate_rad_s = 0.0
        self.speed_m_s = 0.0
        self.torque_nm = 0.0  # C_θ applied last cycle (sum of the wheel torques)
        self.dist_pitch_rad_s2 = 0.0
        self.dist_speed_m_s2 = 0.0
        self._pred_pitch = 0.0
        self._pred_rate = 0.0
        self._pred_speed = 0.0
        self._est_pitch = 0.0  # the step's pitch after the last cycle
        self._half_diff = 0.0  # (ω_L − ω_R)/2 of the last real encoder pair
        self._gyro_x = 0.0
        self._gyro_z = 0.0
        self.started = False
        # Model steps since the rate (speed) was last a real measurement; -1: no chain to
        # learn from (before the first real one, after a Kalman correction).
        self._rate_span = -1
        self._speed_span = -1
        self.learnt_rate = False  # this cycle updated d_ω (d_v)
        self.learnt_speed = False
        self.carried = False  # this cycle's IMU sample was late and carried forward
        self.carried_samples = 0
        self.carried_cycles = 0  # this cycle's sample: carried over so many cycles
        self._hist_n = 0
        self._clock_s = 0.0  # sum of the cycles' dt (the agreement check's time)
        self.imu_used = False  # this cycle: new and passed the agreement check (fill)
        self.encoders_used = False
        self.rate_predicted = False  # this cycle's pitch rate is the prediction (fill)
        self.agreement.reset()

    def start(self, pitch_rad: float, pitch_rate_rad_s: float, speed_m_s: float) -> None:
        """Take the estimator's state as the starting point (at release)."""
        self.pitch_rad = pitch_rad
        self.pitch_rate_rad_s = pitch_rate_rad_s
        self.speed_m_s = speed_m_s
        self._est_pitch = pitch_rad
        self.started = True
        self._rate_span = -1
        self._speed_span = -1

    def fill(self, m: Measurements, imu_new: bool, left_new: bool, right_new: bool,
             dt_s: float, imu_lost: bool = False, imu_sample_age_s: float = 0.0,
             pitch_rate_held: bool = False) -> bool:
        """Predict one period; write synthesized values into the missing slots of ``m``.

        ``imu_lost``: the IMU is gone beyond its ride-through interval; only then does the
        wheel-rate Kalman filter correct the prediction (measured: within the interval the
        learnt-disturbance prediction alone is better, docs/safety.md). ``imu_sample_age_s``:
        the new IMU sample's age (the reader's ``sample_age_s``); half a period or more and it
        is carried forward (module docstring). ``pitch_rate_held``: the new IMU sample lacked its
        TX3 frame (firmware_py/imu_reader.py, "Partial samples"); its pitch rate is then this
        prediction's. Returns True when anything was synthesized (the cycle runs on a
        prediction, in part or in full).
        """
        self._clock_s += dt_s
        drop = self.agreement.check(m, imu_new, left_new, right_new, self.pitch_rad,
                                    self._clock_s)
        if drop:
            imu_new = imu_new and not drop & DROP_IMU
            left_new = left_new and not drop & DROP_LEFT
            right_new = right_new and not drop & DROP_RIGHT
        self.imu_used = imu_new
        self.encoders_used = left_new and right_new
        self.rate_predicted = imu_new and pitch_rate_held
        self.carried = False
        self.carried_cycles = 0
        if imu_new and imu_sample_age_s >= 0.5 * self.period_s:
            self._carry_forward(m, imu_sample_age_s)
        th = self.pitch_rad
        u = self.torque_nm
        acc_w = self.a43 * th + self.b4 * u + self.dist_pitch_rad_s2
        acc_v = self.a23 * th + self.b2 * u + self.dist_speed_m_s2
        w_pred = self.pitch_rate_rad_s + dt_s * acc_w
        th_pred = th + dt_s * w_pred
        v_pred = self.speed_m_s + dt_s * acc_v
        if self.rate_predicted:
            m.gyro_y_rad_s = w_pred
        enc_new = left_new and right_new
        if imu_new:
            self._gyro_x = m.gyro_x_rad_s
            self._gyro_z = m.gyro_z_rad_s
            if enc_new:
                self._half_diff = 0.5 * (m.left_rel_rate_rad_s - m.right_rel_rate_rad_s)
                self._pred_pitch = th_pred
                self._pred_rate = w_pred
                self._pred_speed = v_pred
                return self.rate_predicted
        inv_r = 1.0 / self.radius_m
        if not imu_new:
            if enc_new and imu_lost:
                # Steady-state Kalman correction on the mean relative wheel rate.
                y = 0.5 * (m.left_rel_rate_rad_s + m.right_rel_rate_rad_s)
                nu = y - (v_pred * inv_r - w_pred)
                k = self.gain
                th_pred += k[0] * nu
                w_pred += k[1] * nu
                v_pred += k[2] * nu
                self._rate_span = -1  # no longer the model's prediction: not learnt from
                self._speed_span = -1
            # The estimator integrates the synthesized gyro: the filter's rate plus a pull of
            # the estimator's pitch onto the filter's within sync_time_constant_s.
            est = self._est_pitch
            rate = w_pred + (th_pred - est - w_pred * dt_s) / self.sync_time_constant_s
            self._synth_imu(m, est + rate * dt_s, rate, acc_v, acc_w, enc_new)
        self._pred_pitch = th_pred
        self._pred_rate = w_pred
        self._pred_speed = v_pred
        rate = m.gyro_y_rad_s
        if not enc_new:
            mean = v_pred * inv_r - rate
            hd = self._half_diff
            if not left_new and not right_new:
                left = mean + hd
                right = mean - hd
            elif left_new:
                left = m.left_rel_rate_rad_s
                right = left - 2.0 * hd
            else:
                right = m.right_rel_rate_rad_s
                left = right + 2.0 * hd
            if not left_new:
                m.left_rel_rate_rad_s = left
                m.left_rel_angle_rad += left * dt_s
            if not right_new:
                m.right_rel_rate_rad_s = right
                m.right_rel_angle_rad += right * dt_s
        return True

    def _carry_forward(self, m: Measurements, age_s: float) -> None:
        """Bring a late IMU sample to now: the model over its age with the torques applied."""
        n = int(age_s / self.period_s + 0.5)
        if n > self._hist_n:
            n = self._hist_n
        if n <= 0:
            return
        dt = self.period_s
        size = self.history_cycles
        hp = self._hist_pitch
        ht = self._hist_torque
        a43 = self.a43
        b4 = self.b4
        d = self.dist_pitch_rad_s2
        rate = m.gyro_y_rad_s
        dpitch = 0.0
        i = self._hist_i - n
        if i < 0:
            i += size
        k = 0
        while k < n:
            rate += dt * (a43 * hp[i] + b4 * ht[i] + d)
            dpitch += dt * rate
            i += 1
            if i == size:
                i = 0
            k += 1
        m.gyro_y_rad_s = rate
        # The specific force of the chassis pitched dpitch further (gravity's direction).
        c = math.cos(dpitch)
        s = math.sin(dpitch)
        ax = m.accel_x_m_s2
        az = m.accel_z_m_s2
        m.accel_x_m_s2 = ax * c - az * s
        m.accel_z_m_s2 = az * c + ax * s
        self.carried = True
        self.carried_samples += 1
        self.carried_cycles = n

    def _synth_imu(self, m: Measurements, pitch: float, rate: float, acc_v: float,
                   acc_w: float, enc_new: bool) -> None:
        c = self.cfg
        s = math.sin(pitch)
        co = math.cos(pitch)
        h = c.imu_mount_z_m
        xm = c.imu_mount_x_m
        m.gyro_y_rad_s = rate
        # Specific force of a chassis at this pitch (estimator's model, inverted): the tilt
        # filter's accelerometer angle then equals the predicted pitch.
        m.accel_x_m_s2 = acc_v * co + h * acc_w - xm * rate * rate - G_STANDARD * s
        m.accel_z_m_s2 = acc_v * s - h * rate * rate - xm * acc_w + G_STANDARD * co
        if enc_new:
            yaw_odo = (self.radius_m * (m.left_rel_rate_rad_s - m.right_rel_rate_rad_s)
                       / c.track_width_m)
            m.gyro_x_rad_s = 0.0
            m.gyro_z_rad_s = -yaw_odo / co
        else:
            m.gyro_x_rad_s = self._gyro_x
            m.gyro_z_rad_s = self._gyro_z

    def learn(self, torque_nm: float, pitch_rad: float, pitch_rate_rad_s: float,
              speed_m_s: float, imu_real: bool, enc_real: bool, dt_s: float) -> None:
        """After the step: with the IMU real, the step's estimate is the new state and its
        residual against the prediction from the last real measurement updates the
        disturbance, low-pass (module docstring); without it the filter keeps its own state.
        A measurement the agreement check dropped this cycle counts as not real, and a pitch
        rate that was the prediction (``rate_predicted``) is not learnt from."""
        imu_real = imu_real and self.imu_used
        enc_real = enc_real and self.encoders_used
        size = self.history_cycles
        i = self._hist_i
        self._hist_pitch[i] = pitch_rad
        self._hist_torque[i] = torque_nm
        i += 1
        self._hist_i = 0 if i == size else i
        if self._hist_n < size:
            self._hist_n += 1
        # This cycle's prediction is one more model step of each chain. A carried sample
        # stands for now: its residual covers the measured samples since the last real one
        # (the carry adds the model steps the prediction added for the cycles it spans), so
        # the sum over a run still telescopes, whatever the carry lengths.
        limit = self.max_learn_span_cycles
        # A chain past the limit (or none) stays as it is until the next real measurement.
        rate_span = self._rate_span + 1 if 0 <= self._rate_span <= limit else self._rate_span
        speed_span = self._speed_span + 1 if 0 <= self._speed_span <= limit else self._speed_span
        both = imu_real and enc_real
        beta = dt_s / (self.disturbance_time_constant_s + dt_s)
        rate_real = imu_real and not self.rate_predicted
        self.learnt_rate = rate_real and 0 < rate_span <= limit
        if self.learnt_rate:
            self.dist_pitch_rad_s2 += beta * ((pitch_rate_rad_s - self._pred_rate) / dt_s)
        self.learnt_speed = both and 0 < speed_span <= limit
        if self.learnt_speed:
            self.dist_speed_m_s2 += beta * ((speed_m_s - self._pred_speed) / dt_s)
        self._rate_span = 0 if rate_real else rate_span
        self._speed_span = 0 if both else speed_span
        self.torque_nm = torque_nm
        self._est_pitch = pitch_rad
        if imu_real:
            self.pitch_rad = pitch_rad
            self.pitch_rate_rad_s = pitch_rate_rad_s
            self.speed_m_s = speed_m_s if enc_real else self._pred_speed
        else:
            self.pitch_rad = self._pred_pitch
            self.pitch_rate_rad_s = self._pred_rate
            self.speed_m_s = self._pred_speed

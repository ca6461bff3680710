"""The benchmark's reference: a plain numpy transcription of the paper's control laws.

What someone would write from the paper's equations with numpy, without the firmware's
preallocation discipline: the FWNN of eq 9 on arrays (W: n, c and ω: n×m), the analytic
derivatives of eq 19, the adaptation laws of eqs 25/44 with projection, the posture/speed law
(eqs 28, 30, 34) and yaw law (eqs 11, 13) with the same boundary layer, dead zone and
speed-integral hold as firmware_py.control, the same complementary-filter estimator and the
mixer of eq 5, and the same feasible speed reference. It
uses the same ControlConfig, so it computes the same torques (to rounding) as the float
backend — tests/test_bench.py checks that — and the timing comparison is like for like.

Only for benchmarking: it allocates arrays every cycle, which is exactly the point.
"""

from __future__ import annotations

import numpy as np

from firmware_py.control.config import ControlConfig
from firmware_py.control.fwnn import WaveletNetwork
from firmware_py.signals import Commands, Measurements, TorqueOutput


class NumpyFwnn:
    """f̂(x) = W·φ(x), φ_j = Π_i (1 − z²)·exp(−z²), z = ω ⊙ (x − c)."""

    def __init__(self, n_inputs: int, config: ControlConfig, input_range: tuple[float, ...],
                 seed: int) -> None:
        c = config
        init = WaveletNetwork(
            n_inputs, c.n_nodes, input_range, seed=seed, center_spread=c.init_center_spread,
            center_bound=c.center_bound, dilation_min=c.dilation_min,
            dilation_max=c.dilation_max, weight_bound=c.weight_bound_nm,
        )
        self.W = np.array(init.weights)
        self.c = np.array(init.centers)
        self.w = np.array(init.dilations)
        self.c_lo = np.array(init.c_min)
        self.c_hi = np.array(init.c_max)
        self.w_lo = np.array(init.w_min)
        self.w_hi = np.array(init.w_max)
        self.W_max = init.weight_bound
        self.phi = np.zeros(c.n_nodes)
        self.A = np.zeros_like(self.c)  # ∂φ/∂c
        self.B = np.zeros_like(self.c)  # ∂φ/∂ω

    def evaluate(self, x: np.ndarray) -> float:
        d = x[None, :] - self.c
        z = self.w * d
        q = z * z
        e = np.exp(-q)
        mu = (1.0 - q) * e
        dmu = -2.0 * z * e * (2.0 - q)
        m = mu.shape[1]
        others = np.empty_like(mu)
        for i in range(m):
            others[:, i] = np.prod(np.delete(mu, i, axis=1), axis=1)
        self.phi = np.prod(mu, axis=1)
        g = dmu * others
        self.A = -self.w * g
        self.B = d * g
        return float(self.W @ self.phi)

    def adapt(self, e: float, dt: float, r_w: float, r_c: float, r_o: float) -> None:
        W_old = self.W.copy()
        self.c = np.clip(self.c + r_c * dt * e * W_old[:, None] * self.A, self.c_lo, self.c_hi)
        self.w = np.clip(self.w + r_o * dt * e * W_old[:, None] * self.B, self.w_lo, self.w_hi)
        self.W = np.clip(W_old + r_w * dt * e * self.phi, -self.W_max, self.W_max)


def _dead_zone(s: float, width: float) -> float:
    return float(np.sign(s) * max(abs(s) - width, 0.0))


class NumpyReferenceStep:
    """The whole control step (estimator, posture and yaw laws, mixer) written with numpy."""

    def __init__(self, config: ControlConfig | None = None) -> None:
        self.cfg = config if config is not None else ControlConfig()
        c = self.cfg
        self.posture = NumpyFwnn(4, c, c.posture_input_range, c.init_seed)
        self.yaw_net = NumpyFwnn(2, c, c.yaw_input_range, c.init_seed + 1)
        self.g_p = 0.0
        self.g_y = 0.0
        self.integral = 0.0
        self.state = np.zeros(5)  # pitch, speed, yaw, v̇, ω̇_p
        self.last = np.zeros(2)  # speed, pitch rate
        self.started = False
        self.v_ref = 0.0
        self.ramp = 0.0
        self.flat = np.zeros(3)  # p*, ṗ*, p̈* of the feasible reference
        self.cycles = 0

    def update(self, m: Measurements, cmd: Commands, dt: float, out: TorqueOutput) -> None:
        c = self.cfg
        gyro = np.array([m.gyro_x_rad_s, m.gyro_y_rad_s, m.gyro_z_rad_s])
        acc = np.array([m.accel_x_m_s2, m.accel_z_m_s2])
        wheels = np.array([m.left_rel_rate_rad_s, m.right_rel_rate_rad_s])
        r = c.wheel_radius_m
        rate = gyro[1]
        speed = r * wheels.mean() + r * rate
        if not self.started:
            self.state[0] = np.arctan2(-acc[0], acc[1])
            self.last[:] = (speed, rate)
            self.started = True
        alpha = dt / (c.accel_filter_time_constant_s + dt)
        deriv = (np.array([speed, rate]) - self.last) / dt
        self.state[3:5] += alpha * (deriv - self.state[3:5])
        self.last[:] = (speed, rate)
        th = self.state[0]
        a, wdot = self.state[3], self.state[4]
        h, xm = c.imu_mount_z_m, c.imu_mount_x_m
        f = acc - np.array([a * np.cos(th) + h * wdot - xm * rate**2,
                            a * np.sin(th) - h * rate**2 - xm * wdot])
        k = dt / (c.tilt_time_constant_s + dt)
        pred = th + rate * dt
        th = pred + k * (np.arctan2(-f[0], f[1]) - pred)
        self.state[0] = th
        w = c.yaw_gyro_weight if np.all(np.abs(gyro[[0, 2]]) < c.gyro_saturation_rad_s) else 0.0
        yaw_rate = (w * (gyro[0] * np.sin(th) - gyro[2] * np.cos(th))
                    + (1.0 - w) * r * (wheels[0] - wheels[1]) / c.track_width_m)
        self.state[2] += yaw_rate * dt
        # Speed reference and posture law (eqs 28, 30, 34, 44).
        target = np.clip(cmd.speed_cmd_m_s, -c.speed_cmd_limit_m_s, c.speed_cmd_limit_m_s)
        if self.cycles == 0 and c.ref_start_from_state:  # bumpless start at the estimated state
            k_a = c.ref_accel_per_lean_m_s2_rad
            self.ramp = speed
            self.flat[:] = (speed + c.ref_flat_rate_gain_m_rad * rate, k_a * th, k_a * rate)
        self.cycles += 1
        self.ramp += np.clip(target - self.ramp, -c.accel_limit_m_s2 * dt, c.accel_limit_m_s2 * dt)
        w_f = c.ref_filter_rad_s
        if w_f > 0.0:  # flat output p*, ṗ*, p̈* through (s/w + 1)⁻³ (explicit Euler)
            p, pd, pdd = self.flat
            jerk = w_f**3 * (self.ramp - p) - 3 * w_f**2 * pd - 3 * w_f * pdd
            self.flat += dt * np.array([pd, pdd, jerk])
            th_ref, w_ref = self.flat[1:] / c.ref_accel_per_lean_m_s2_rad
            wdot_ref = float(jerk) / c.ref_accel_per_lean_m_s2_rad
            self.v_ref = self.flat[0] - c.ref_flat_rate_gain_m_rad * w_ref
            moving = (self.ramp != target
                      or abs(target - self.flat[0]) > c.ref_settled_m_s)
        else:
            th_ref = w_ref = wdot_ref = 0.0
            self.v_ref = self.ramp
            moving = self.ramp != target
        v_e = speed - self.v_ref
        hold = (c.hold_integral_while_ramping and moving
                and abs(v_e) <= c.ramp_integral_threshold_m_s)  # anti-windup during a ramp
        if not hold:
            self.integral = np.clip(self.integral + v_e * dt, -c.speed_integral_limit_m,
                                    c.speed_integral_limit_m)
        S = (c.r1 * (rate - w_ref + c.kp2 * (th - th_ref))
             + c.r2 * (v_e + c.speed_integral_gain * self.integral))
        f_hat = self.posture.evaluate(np.array([th, rate, speed, self.v_ref]))
        phi_b = c.posture_boundary_layer
        c_p = f_hat + (self.g_p + c.k5_nm) * np.clip(S / phi_b, -1, 1) + c.k6_nm_s_rad * S
        c_p += (c.ref_torque_per_lean_nm_rad * th_ref  # the reference's feed-forward
                + c.ref_torque_per_pitch_accel_nm_s2_rad * wdot_ref)
        e = _dead_zone(S, c.adapt_dead_zone * phi_b)
        self.posture.adapt(e, dt, c.posture_rate_w, c.posture_rate_c, c.posture_rate_omega)
        self.g_p = min(self.g_p + dt * c.posture_rate_g * abs(e), c.g_bound_nm)
        # Yaw law (eqs 11, 13, 25).
        yaw_err = self.state[2] - cmd.yaw_ref_rad
        w_lim = c.yaw_rate_limit_rad_s
        s_y = yaw_rate + np.clip(c.ky * yaw_err, -w_lim, w_lim)
        f6 = self.yaw_net.evaluate(np.array([yaw_err, yaw_rate]))
        phi_y = c.yaw_boundary_layer
        c_y = -f6 - (c.k1_nm + self.g_y) * np.clip(s_y / phi_y, -1, 1) - c.k2_nm_s_rad * s_y
        e = _dead_zone(s_y, c.adapt_dead_zone * phi_y)
        self.yaw_net.adapt(e, dt, c.yaw_rate_w, c.yaw_rate_c, c.yaw_rate_omega)
        self.g_y = min(self.g_y + dt * c.yaw_rate_g * abs(e), c.g_bound_nm)
        # Mixer (eq 5) with balance priority.
        t = c.torque_limit_nm
        c_p = float(np.clip(c_p, -2 * t, 2 * t))
        room = 2 * t - abs(c_p)
        c_y = float(np.clip(c_y, -room, room))
        wheel = np.clip(0.5 * np.array([c_p + c_y, c_p - c_y]), -t, t)
        out.torque_left_nm = float(wheel[0])
        out.torque_right_nm = float(wheel[1])
        out.fault = 0

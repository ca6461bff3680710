"""Posture/speed and yaw sliding laws (FWNN or FBFN) and the LQR baseline in Q-format.

The equations are those of firmware_py.control.laws (read its docstring); here signals,
surfaces and gains below 128 are Q8.24, torques, weights, ĝ, torque gains and adaptation rates
Q16.16. sat(S/Φ) multiplies by the precomputed 1/Φ (Q16.16) instead of dividing.
"""

from __future__ import annotations

from firmware_py.control.config import ControlConfig
from firmware_py.fixed.network import FixedWaveletNetwork
from firmware_py.fixed.qmath import (
    FRAC16,
    FRAC24,
    ONE24,
    add,
    check_fits,
    clamp,
    mul16,
    mul24,
    sub,
)


def _sat_unit(x: int) -> int:
    return -ONE24 if x < -ONE24 else (ONE24 if x > ONE24 else x)


def _dead_zone(s: int, width: int) -> int:
    if s > width:
        return s - width
    if s < -width:
        return s + width
    return 0


class FixedPostureLaw:
    """C_θ [Q16.16] from pitch, pitch rate, speed, speed reference [Q8.24]."""

    def __init__(self, config: ControlConfig, basis: str) -> None:
        c = config
        self.net = FixedWaveletNetwork(
            4, c.n_nodes, c.posture_input_range, basis=basis, seed=c.init_seed,
            center_spread=c.init_center_spread, center_bound=c.center_bound,
            dilation_min=c.dilation_min, dilation_max=c.dilation_max,
            weight_bound=c.weight_bound_nm,
        )
        self.r1 = check_fits("r1", c.r1, FRAC24)
        self.r2 = check_fits("r2", c.r2, FRAC24)
        self.kp2 = check_fits("kp2", c.kp2, FRAC24)
        self.k_i = check_fits("speed_integral_gain", c.speed_integral_gain, FRAC24)
        self.int_limit = check_fits("speed_integral_limit_m", c.speed_integral_limit_m, FRAC24)
        self.k5 = check_fits("k5_nm", c.k5_nm, FRAC16)
        self.k6 = check_fits("k6_nm_s_rad", c.k6_nm_s_rad, FRAC16)
        self.inv_phi = check_fits("posture_boundary_layer", 1.0 / c.posture_boundary_layer,
                                  FRAC16)
        self.dead = check_fits("adapt_dead_zone", c.adapt_dead_zone * c.posture_boundary_layer,
                               FRAC24)
        self.rate_w = check_fits("posture_rate_w", c.posture_rate_w, FRAC16)
        self.rate_c = check_fits("posture_rate_c", c.posture_rate_c, FRAC16)
        self.rate_omega = check_fits("posture_rate_omega", c.posture_rate_omega, FRAC16)
        self.rate_g = check_fits("posture_rate_g", c.posture_rate_g, FRAC16)
        self.g_bound = check_fits("g_bound_nm", c.g_bound_nm, FRAC16)
        self._x = [0, 0, 0, 0]
        self.g_hat = 0
        self.speed_integral = 0
        self.surface = 0
        self.f_hat = 0

    def reset(self) -> None:
        """Initial parameters and zero integral."""
        self.net.reset()
        self.g_hat = 0
        self.speed_integral = 0
        self.surface = 0
        self.f_hat = 0

    def update(self, pitch: int, pitch_rate: int, speed: int, speed_ref: int, dt: int,
               adapt: bool = True, integrate: bool = True, pitch_ref: int = 0,
               pitch_rate_ref: int = 0) -> int:
        """C_θ for one cycle; adapts the network and ĝ unless adapt is False; the speed
        integral holds while integrate is False (reference still ramping); pitch_ref and
        pitch_rate_ref are the reference trajectory's lean and lean rate."""
        v_e = sub(speed, speed_ref)
        lim = self.int_limit
        if integrate:
            self.speed_integral = clamp(add(self.speed_integral, mul24(v_e, dt)), -lim, lim)
        s1 = add(sub(pitch_rate, pitch_rate_ref), mul24(sub(pitch, pitch_ref), self.kp2))
        s2 = add(v_e, mul24(self.speed_integral, self.k_i))
        s = add(mul24(s1, self.r1), mul24(s2, self.r2))
        self.surface = s
        x = self._x
        x[0] = pitch
        x[1] = pitch_rate
        x[2] = speed
        x[3] = speed_ref
        f_hat = self.net.evaluate(x)
        self.f_hat = f_hat
        sat_s = _sat_unit(mul16(s, self.inv_phi))
        torque = add(add(f_hat, mul24(add(self.g_hat, self.k5), sat_s)), mul24(self.k6, s))
        if adapt:
            e = _dead_zone(s, self.dead)  # −sgn(Δ)·S, Δ < 0
            self.net.adapt(e, dt, self.rate_w, self.rate_c, self.rate_omega)
            e_abs = e if e >= 0 else -e
            g = add(self.g_hat, mul24(mul24(self.rate_g, e_abs), dt))
            self.g_hat = g if g < self.g_bound else self.g_bound
        return torque


class FixedYawLaw:
    """C_y [Q16.16] from yaw error and yaw rate [Q8.24]."""

    def __init__(self, config: ControlConfig, basis: str) -> None:
        c = config
        self.net = FixedWaveletNetwork(
            2, c.n_nodes, c.yaw_input_range, basis=basis, seed=c.init_seed + 1,
            center_spread=c.init_center_spread, center_bound=c.center_bound,
            dilation_min=c.dilation_min, dilation_max=c.dilation_max,
            weight_bound=c.weight_bound_nm,
        )
        self.ky = check_fits("ky", c.ky, FRAC24)
        self.rate_limit = check_fits("yaw_rate_limit_rad_s", c.yaw_rate_limit_rad_s, FRAC24)
        self.k1 = check_fits("k1_nm", c.k1_nm, FRAC16)
        self.k2 = check_fits("k2_nm_s_rad", c.k2_nm_s_rad, FRAC16)
        self.inv_phi = check_fits("yaw_boundary_layer", 1.0 / c.yaw_boundary_layer, FRAC16)
        self.dead = check_fits("adapt_dead_zone", c.adapt_dead_zone * c.yaw_boundary_layer,
                               FRAC24)
        self.rate_w = check_fits("yaw_rate_w", c.yaw_rate_w, FRAC16)
        self.rate_c = check_fits("yaw_rate_c", c.yaw_rate_c, FRAC16)
        self.rate_omega = check_fits("yaw_rate_omega", c.yaw_rate_omega, FRAC16)
        self.rate_g = check_fits("yaw_rate_g", c.yaw_rate_g, FRAC16)
        self.g_bound = check_fits("g_bound_nm", c.g_bound_nm, FRAC16)
        self._x = [0, 0]
        self.g_hat = 0
        self.surface = 0

    def reset(self) -> None:
        """Initial parameters."""
        self.net.reset()
        self.g_hat = 0
        self.surface = 0

    def update(self, yaw_err: int, yaw_rate: int, dt: int, adapt: bool = True) -> int:
        """C_y for one cycle."""
        lim = self.rate_limit
        s = add(yaw_rate, clamp(mul24(yaw_err, self.ky), -lim, lim))
        self.surface = s
        x = self._x
        x[0] = yaw_err
        x[1] = yaw_rate
        f_hat = self.net.evaluate(x)
        sat_s = _sat_unit(mul16(s, self.inv_phi))
        torque = sub(sub(-f_hat, mul24(add(self.k1, self.g_hat), sat_s)), mul24(self.k2, s))
        if adapt:
            e = _dead_zone(s, self.dead)  # B6·s_y, B6 > 0
            self.net.adapt(e, dt, self.rate_w, self.rate_c, self.rate_omega)
            e_abs = e if e >= 0 else -e
            g = add(self.g_hat, mul24(mul24(self.rate_g, e_abs), dt))
            self.g_hat = g if g < self.g_bound else self.g_bound
        return torque


class FixedLqrPostureLaw:
    """C_θ = −K·[∫v_e, v_e, θ_p, ω_p], gains Q16.16."""

    def __init__(self, config: ControlConfig) -> None:
        c = config
        self.k = [check_fits("lqr_posture_gains", g, FRAC16) for g in c.lqr_posture_gains]
        self.int_limit = check_fits("speed_integral_limit_m", c.speed_integral_limit_m, FRAC24)
        self.speed_integral = 0

    def reset(self) -> None:
        """Zero integral."""
        self.speed_integral = 0

    def update(self, pitch: int, pitch_rate: int, speed: int, speed_ref: int, dt: int,
               adapt: bool = True, integrate: bool = True, pitch_ref: int = 0,
               pitch_rate_ref: int = 0) -> int:
        """C_θ for one cycle (adapt is ignored; integral held while not integrate; pitch
        references as for FixedPostureLaw)."""
        k = self.k
        v_e = sub(speed, speed_ref)
        lim = self.int_limit
        if integrate:
            self.speed_integral = clamp(add(self.speed_integral, mul24(v_e, dt)), -lim, lim)
        acc = add(add(mul24(k[0], self.speed_integral), mul24(k[1], v_e)),
                  add(mul24(k[2], sub(pitch, pitch_ref)), mul24(k[3], sub(pitch_rate,
                                                                          pitch_rate_ref))))
        return -acc


class FixedLqrYawLaw:
    """C_y = −K_y·[θ_y,e, ω_y], gains Q16.16."""

    def __init__(self, config: ControlConfig) -> None:
        self.k = [check_fits("lqr_yaw_gains", g, FRAC16) for g in config.lqr_yaw_gains]

    def reset(self) -> None:
        """Stateless."""

    def update(self, yaw_err: int, yaw_rate: int, dt: int, adapt: bool = True) -> int:
        """C_y for one cycle."""
        k = self.k
        return -add(mul24(k[0], yaw_err), mul24(k[1], yaw_rate))

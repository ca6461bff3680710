"""The control laws: adaptive sliding posture/speed and yaw laws (FWNN or FBFN), and LQR.

Posture and speed (paper eqs 28, 30, 34, 44; deviations in docs/control.md):
    η1 = ω_p + k_p2·θ_p,  S1 = η1,  S2 = v_e + k_I·∫v_e dt,  S = r1·S1 + r2·S2
    C_θ = f̂(θ_p, ω_p, v, v*) − ĝ_p·sgn(Δ·S) + K5·sat(S/Φ) + K6·S
With Δ = r1·B4 + r2·B2 < 0 (only its sign is used), −ĝ_p·sgn(Δ·S) = +ĝ_p·sat(S/Φ), and the
adaptation (eq 44) Ẇ = −r_W·φ·Δ·S becomes Ẇ = r_W'·φ·S with r_W' = r_W·|Δ|.

Yaw (eqs 11, 13, 25):
    s_y = ω_y + sat(K_y·θ_y,e, ±ω_lim),  C_y = −f̂6(θ_y,e, ω_y) − (k1 + ĝ_y)·sat(s_y/Φ_y) − k2·s_y
with Ẇ_y = r_Wy'·φ_y·s_y (B6 > 0 folded into the rate).

Both adapt on the dead-zoned surface (zero inside a fraction of the boundary layer), so sensor
noise inside the layer cannot make the parameters drift; ĝ is kept in [0, g_bound].

LQR: C_θ = −K_p·[∫v_e, v_e, θ_p, ω_p], C_y = −K_y·[θ_y,e, ω_y] with gains from the config.
All classes preallocate in __init__; update() is allocation-free scalar arithmetic.
"""

from __future__ import annotations

from firmware_py.control.config import ControlConfig
from firmware_py.control.fwnn import WaveletNetwork


def _sat(x: float) -> float:
    return -1.0 if x < -1.0 else (1.0 if x > 1.0 else x)


def _dead_zone(s: float, width: float) -> float:
    if s > width:
        return s - width
    if s < -width:
        return s + width
    return 0.0


class PostureLaw:
    """Adaptive sliding posture-and-speed law with a 4-input network (FWNN or FBFN)."""

    def __init__(self, config: ControlConfig, basis: str) -> None:
        c = config
        self.cfg = c
        self.net = WaveletNetwork(
            4, c.n_nodes, c.posture_input_range, basis=basis, seed=c.init_seed,
            center_spread=c.init_center_spread, center_bound=c.center_bound,
            dilation_min=c.dilation_min, dilation_max=c.dilation_max,
            weight_bound=c.weight_bound_nm,
        )
        self._x = [0.0, 0.0, 0.0, 0.0]
        self.g_hat = 0.0
        self.speed_integral_m = 0.0
        self.surface = 0.0
        self.f_hat = 0.0

    def reset(self) -> None:
        """Initial parameters and zero integral."""
        self.net.reset()
        self.g_hat = 0.0
        self.speed_integral_m = 0.0
        self.surface = 0.0
        self.f_hat = 0.0

    def update(self, pitch_rad: float, pitch_rate_rad_s: float, speed_m_s: float,
               speed_ref_m_s: float, dt_s: float, adapt: bool = True,
               integrate: bool = True, pitch_ref_rad: float = 0.0,
               pitch_rate_ref_rad_s: float = 0.0) -> float:
        """C_θ [N·m] for one cycle; adapts the network and ĝ unless adapt is False; the speed
        integral holds while integrate is False (reference still ramping); the pitch references
        are the reference trajectory's lean and lean rate beyond the static lean."""
        c = self.cfg
        v_e = speed_m_s - speed_ref_m_s
        z = self.speed_integral_m + (v_e * dt_s if integrate else 0.0)
        lim = c.speed_integral_limit_m
        self.speed_integral_m = -lim if z < -lim else (lim if z > lim else z)
        s = c.r1 * (pitch_rate_rad_s - pitch_rate_ref_rad_s + c.kp2 * (pitch_rad - pitch_ref_rad)
                    ) + c.r2 * (
            v_e + c.speed_integral_gain * self.speed_integral_m
        )
        self.surface = s
        x = self._x
        x[0] = pitch_rad
        x[1] = pitch_rate_rad_s
        x[2] = speed_m_s
        x[3] = speed_ref_m_s
        phi_b = c.posture_boundary_layer
        e = _dead_zone(s, c.adapt_dead_zone * phi_b) if adapt else 0.0  # −sgn(Δ)·S, Δ < 0
        # f̂ at the present parameters, then their adaptation step (one pass, fwnn.py).
        f_hat = self.net.evaluate_adapt(x, e, dt_s, c.posture_rate_w, c.posture_rate_c,
                                        c.posture_rate_omega)
        self.f_hat = f_hat
        torque = f_hat + (self.g_hat + c.k5_nm) * _sat(s / phi_b) + c.k6_nm_s_rad * s
        if adapt:
            g = self.g_hat + dt_s * c.posture_rate_g * abs(e)
            self.g_hat = g if g < c.g_bound_nm else c.g_bound_nm
        return torque


class YawLaw:
    """Adaptive sliding yaw law with a 2-input network (FWNN or FBFN)."""

    def __init__(self, config: ControlConfig, basis: str) -> None:
        c = config
        self.cfg = c
        self.net = WaveletNetwork(
            2, c.n_nodes, c.yaw_input_range, basis=basis, seed=c.init_seed + 1,
            center_spread=c.init_center_spread, center_bound=c.center_bound,
            dilation_min=c.dilation_min, dilation_max=c.dilation_max,
            weight_bound=c.weight_bound_nm,
        )
        self._x = [0.0, 0.0]
        self.g_hat = 0.0
        self.surface = 0.0

    def reset(self) -> None:
        """Initial parameters."""
        self.net.reset()
        self.g_hat = 0.0
        self.surface = 0.0

    def update(self, yaw_err_rad: float, yaw_rate_rad_s: float, dt_s: float,
               adapt: bool = True) -> float:
        """C_y [N·m] for one cycle."""
        c = self.cfg
        u = c.ky * yaw_err_rad
        lim = c.yaw_rate_limit_rad_s
        s = yaw_rate_rad_s + (-lim if u < -lim else (lim if u > lim else u))
        self.surface = s
        x = self._x
        x[0] = yaw_err_rad
        x[1] = yaw_rate_rad_s
        phi_b = c.yaw_boundary_layer
        e = _dead_zone(s, c.adapt_dead_zone * phi_b) if adapt else 0.0  # B6·s_y, B6 > 0
        f_hat = self.net.evaluate_adapt(x, e, dt_s, c.yaw_rate_w, c.yaw_rate_c,
                                        c.yaw_rate_omega)
        torque = -f_hat - (c.k1_nm + self.g_hat) * _sat(s / phi_b) - c.k2_nm_s_rad * s
        if adapt:
            g = self.g_hat + dt_s * c.yaw_rate_g * abs(e)
            self.g_hat = g if g < c.g_bound_nm else c.g_bound_nm
        return torque


class LqrPostureLaw:
    """C_θ = −K·[∫v_e, v_e, θ_p, ω_p] (gains designed on the linearisation)."""

    def __init__(self, config: ControlConfig) -> None:
        self.cfg = config
        self.speed_integral_m = 0.0

    def reset(self) -> None:
        """Zero integral."""
        self.speed_integral_m = 0.0

    def update(self, pitch_rad: float, pitch_rate_rad_s: float, speed_m_s: float,
               speed_ref_m_s: float, dt_s: float, adapt: bool = True,
               integrate: bool = True, pitch_ref_rad: float = 0.0,
               pitch_rate_ref_rad_s: float = 0.0) -> float:
        """C_θ [N·m] for one cycle (adapt is ignored; integral held while not integrate;
        pitch references as for PostureLaw)."""
        c = self.cfg
        k = c.lqr_posture_gains
        v_e = speed_m_s - speed_ref_m_s
        z = self.speed_integral_m + (v_e * dt_s if integrate else 0.0)
        lim = c.speed_integral_limit_m
        self.speed_integral_m = -lim if z < -lim else (lim if z > lim else z)
        return -(k[0] * self.speed_integral_m + k[1] * v_e + k[2] * (pitch_rad - pitch_ref_rad)
                 + k[3] * (pitch_rate_rad_s - pitch_rate_ref_rad_s))


class LqrYawLaw:
    """C_y = −K_y·[θ_y,e, ω_y]."""

    def __init__(self, config: ControlConfig) -> None:
        self.cfg = config

    def reset(self) -> None:
        """Stateless."""

    def update(self, yaw_err_rad: float, yaw_rate_rad_s: float, dt_s: float,
               adapt: bool = True) -> float:
        """C_y [N·m] for one cycle."""
        k = self.cfg.lqr_yaw_gains
        return -(k[0] * yaw_err_rad + k[1] * yaw_rate_rad_s)

"""Nonlinear, coupled 3-D dynamics of the two-wheeled vehicle (derivation: docs/physics.md).

API:
    Vehicle(params: VehicleParams, pitch_stop_rad: float | None = 1.4)
    Vehicle.state                  list of 8 floats, conventions order:
                                   [x_m, v_m_s, pitch_rad, pitch_rate_rad_s, yaw_rad,
                                    yaw_rate_rad_s, wheel_left_rad, wheel_right_rad]
                                   (absolute wheel angles; the wheel rates are not separate
                                   states: φ̇_L,R = (v ± ω_y·D/2)/R, see wheel_rates_rad_s())
    Vehicle.set_state(x_m=0, v_m_s=0, pitch_rad=0, pitch_rate_rad_s=0, yaw_rad=0,
                      yaw_rate_rad_s=0, wheel_left_rad=None, wheel_right_rad=None) -> None
    Vehicle.set_disturbance(left_wheel_nm, right_wheel_nm, chassis_nm) -> None
    Vehicle.step(torque_left_nm, torque_right_nm, dt_s, substeps=4) -> None   (RK4, in place)
    Vehicle.accelerations() -> (v̇ [m/s²], ω̇_p [rad/s²], ω̇_y [rad/s²]) at the current state
                                   and the inputs of the last step (also the attributes
                                   v_dot_m_s2, pitch_acc_rad_s2, yaw_acc_rad_s2)
    Vehicle.evaluate_rates(v_m_s, pitch_rad, pitch_rate_rad_s, yaw_rate_rad_s,
                           torque_left_nm, torque_right_nm) -> (v̇, ω̇_p, ω̇_y)
    Vehicle.wheel_rel_angles_rad() -> (φ_L − θ_p, φ_R − θ_p)
    Vehicle.wheel_rates_rad_s() -> (φ̇_L, φ̇_R), Vehicle.energy_j() -> float
    Vehicle.fallen                 True once the chassis reached pitch_stop_rad

Model: three generalized speeds (v, ω_p, ω_y) under rolling without slip; with s = sin θ_p,
c = cos θ_p and the constants of MassProperties,

    m11·v̇ + m12·c·ω̇_p = (C_θ + f_dRL + f_dRR)/R − 2(b+b_a)·v/R² + 2·b_a·ω_p/R
                        + m12·s·(ω_p² + ω_y²)
    m12·c·v̇ + jp·ω̇_p  = m12·g·s − C_θ + f_dP + 2·b_a·v/R − 2·b_a·ω_p + k_yaw·s·c·ω_y²
    I_y(θ_p)·ω̇_y      = (C_y + f_dRL − f_dRR)·D/(2R) − (b+b_a)·D²·ω_y/(2R²)
                        − 2·k_yaw·s·c·ω_p·ω_y − m12·s·v·ω_y,     I_y = yaw0 + k_yaw·s²

The 2×2 block is solved in closed form; the derivative is plain-float code (no numpy, no
allocation beyond float temporaries). When |θ_p| reaches pitch_stop_rad the chassis lies on the
ground: pitch is held there and its rate set to zero (inelastic stop), so a fall stays finite.
"""

from __future__ import annotations

import math
from typing import Final

from plant_emulator.params import MassProperties, VehicleParams

STATE_NAMES: tuple[str, ...] = (
    "x_m",
    "v_m_s",
    "pitch_rad",
    "pitch_rate_rad_s",
    "yaw_rad",
    "yaw_rate_rad_s",
    "wheel_left_rad",
    "wheel_right_rad",
)
# Named indices of Vehicle.state (tests/test_plant.py checks them against STATE_NAMES).
X_M: Final = 0
V_M_S: Final = 1
PITCH_RAD: Final = 2
PITCH_RATE_RAD_S: Final = 3
YAW_RAD: Final = 4
YAW_RATE_RAD_S: Final = 5
WHEEL_LEFT_RAD: Final = 6
WHEEL_RIGHT_RAD: Final = 7


class Vehicle:
    """The plant: state, inputs (wheel torques, disturbances), fixed-step RK4 integration."""

    def __init__(self, params: VehicleParams, pitch_stop_rad: float | None = 1.4) -> None:
        if not isinstance(params, VehicleParams):
            raise TypeError("Vehicle needs a VehicleParams")
        if pitch_stop_rad is not None and not 0.0 < pitch_stop_rad <= math.pi:
            raise ValueError(f"pitch_stop_rad must be in (0, π], got {pitch_stop_rad!r}")
        self.params = params
        self.mass = MassProperties.from_params(params)
        mp = self.mass
        r = params.wheel_radius_m
        d = params.track_width_m
        b = params.ground_friction
        ba = params.axle_friction
        self._m11 = mp.m11
        self._m12 = mp.m12
        self._jp = mp.jp
        self._yaw0 = mp.yaw0
        self._kyaw = mp.k_yaw
        self._m12g = mp.m12 * params.gravity_m_s2
        self._inv_r = 1.0 / r
        self._half_d_over_r = 0.5 * d / r
        self._half_d = 0.5 * d
        self._fv = 2.0 * (b + ba) / (r * r)  # forward viscous coefficient
        self._fvp = 2.0 * ba / r  # axle friction: pitch rate into forward, v into pitch
        self._fp = 2.0 * ba  # axle friction on the pitch rate
        self._fy = (b + ba) * d * d / (2.0 * r * r)  # yaw viscous coefficient
        self._pitch_stop = math.inf if pitch_stop_rad is None else float(pitch_stop_rad)
        self.state: list[float] = [0.0] * 8
        self.fallen = False
        self._dist_l = 0.0
        self._dist_r = 0.0
        self._dist_p = 0.0
        self._tq_l = 0.0
        self._tq_r = 0.0
        self.v_dot_m_s2 = 0.0
        self.pitch_acc_rad_s2 = 0.0
        self.yaw_acc_rad_s2 = 0.0

    # ------------------------------------------------------------------ inputs and state
    def set_state(
        self,
        x_m: float = 0.0,
        v_m_s: float = 0.0,
        pitch_rad: float = 0.0,
        pitch_rate_rad_s: float = 0.0,
        yaw_rad: float = 0.0,
        yaw_rate_rad_s: float = 0.0,
        wheel_left_rad: float | None = None,
        wheel_right_rad: float | None = None,
    ) -> None:
        """Set the state; the wheel angles default to the rolled distance (x/R ± yaw·D/2R)."""
        values = (x_m, v_m_s, pitch_rad, pitch_rate_rad_s, yaw_rad, yaw_rate_rad_s)
        for name, value in zip(STATE_NAMES, values, strict=False):
            if not math.isfinite(value):
                raise ValueError(f"set_state: {name} must be finite, got {value!r}")
        if abs(pitch_rad) > self._pitch_stop:
            raise ValueError(f"set_state: |pitch_rad| beyond the pitch stop {self._pitch_stop}")
        inv_r = self._inv_r
        hd = self._half_d_over_r
        wl = x_m * inv_r + yaw_rad * hd if wheel_left_rad is None else wheel_left_rad
        wr = x_m * inv_r - yaw_rad * hd if wheel_right_rad is None else wheel_right_rad
        if not (math.isfinite(wl) and math.isfinite(wr)):
            raise ValueError("set_state: wheel angles must be finite")
        s = self.state
        s[X_M] = float(x_m)
        s[V_M_S] = float(v_m_s)
        s[PITCH_RAD] = float(pitch_rad)
        s[PITCH_RATE_RAD_S] = float(pitch_rate_rad_s)
        s[YAW_RAD] = float(yaw_rad)
        s[YAW_RATE_RAD_S] = float(yaw_rate_rad_s)
        s[WHEEL_LEFT_RAD] = float(wl)
        s[WHEEL_RIGHT_RAD] = float(wr)
        self.fallen = False
        self._update_accelerations()

    def set_disturbance(
        self, left_wheel_nm: float, right_wheel_nm: float, chassis_nm: float
    ) -> None:
        """Physical disturbances f_dRL, f_dRR (external torques on the wheels about the axle,
        wheel-forward positive, e.g. slope or rolling resistance) and f_dP (external torque on
        the chassis about the axle, forward-lean positive, e.g. the rider or wind)."""
        for name, value in (
            ("left_wheel_nm", left_wheel_nm),
            ("right_wheel_nm", right_wheel_nm),
            ("chassis_nm", chassis_nm),
        ):
            if not math.isfinite(value):
                raise ValueError(f"set_disturbance: {name} must be finite, got {value!r}")
        self._dist_l = float(left_wheel_nm)
        self._dist_r = float(right_wheel_nm)
        self._dist_p = float(chassis_nm)

    # ------------------------------------------------------------------ equations of motion
    def _rates(self, v: float, th: float, wp: float, wy: float) -> tuple[float, float, float]:
        """(v̇, ω̇_p, ω̇_y) for the held inputs; plain floats only."""
        s = math.sin(th)
        c = math.cos(th)
        m12 = self._m12
        ctheta = self._tq_l + self._tq_r
        fl = self._dist_l
        fr = self._dist_r
        wy2 = wy * wy
        qv = (
            (ctheta + fl + fr) * self._inv_r
            - self._fv * v
            + self._fvp * wp
            + m12 * s * (wp * wp + wy2)
        )
        qp = (
            self._m12g * s
            - ctheta
            + self._dist_p
            + self._fvp * v
            - self._fp * wp
            + self._kyaw * s * c * wy2
        )
        mc = m12 * c
        det = self._m11 * self._jp - mc * mc
        vd = (self._jp * qv - mc * qp) / det
        wpd = (self._m11 * qp - mc * qv) / det
        qy = (
            (self._tq_l - self._tq_r + fl - fr) * self._half_d_over_r
            - self._fy * wy
            - (2.0 * self._kyaw * c * wp + m12 * v) * s * wy
        )
        wyd = qy / (self._yaw0 + self._kyaw * s * s)
        return vd, wpd, wyd

    def evaluate_rates(
        self,
        v_m_s: float,
        pitch_rad: float,
        pitch_rate_rad_s: float,
        yaw_rate_rad_s: float,
        torque_left_nm: float,
        torque_right_nm: float,
    ) -> tuple[float, float, float]:
        """(v̇, ω̇_p, ω̇_y) at an arbitrary point with the given torques held from now on and the
        current disturbances; the state is not touched (for Jacobians and checks)."""
        self._tq_l = float(torque_left_nm)
        self._tq_r = float(torque_right_nm)
        return self._rates(v_m_s, pitch_rad, pitch_rate_rad_s, yaw_rate_rad_s)

    def step(
        self, torque_left_nm: float, torque_right_nm: float, dt_s: float, substeps: int = 4
    ) -> None:
        """Advance by dt_s with the wheel torques held (zero-order hold), `substeps` RK4 steps."""
        if not (math.isfinite(torque_left_nm) and math.isfinite(torque_right_nm)):
            raise ValueError("Vehicle.step: wheel torques must be finite")
        if not (dt_s > 0.0 and math.isfinite(dt_s)):
            raise ValueError(f"Vehicle.step: dt_s must be > 0, got {dt_s!r}")
        if substeps < 1:
            raise ValueError(f"Vehicle.step: substeps must be >= 1, got {substeps!r}")
        self._tq_l = float(torque_left_nm)
        self._tq_r = float(torque_right_nm)
        h = dt_s / substeps
        h2 = 0.5 * h
        h6 = h / 6.0
        rates = self._rates
        st = self.state
        x = st[X_M]
        v = st[V_M_S]
        th = st[PITCH_RAD]
        wp = st[PITCH_RATE_RAD_S]
        yaw = st[YAW_RAD]
        wy = st[YAW_RATE_RAD_S]
        pl = st[WHEEL_LEFT_RAD]
        pr = st[WHEEL_RIGHT_RAD]
        stop = self._pitch_stop
        inv_r = self._inv_r
        hd = self._half_d
        for _ in range(substeps):
            a1, b1, c1 = rates(v, th, wp, wy)
            v2 = v + h2 * a1
            wp2 = wp + h2 * b1
            wy2 = wy + h2 * c1
            a2, b2, c2 = rates(v2, th + h2 * wp, wp2, wy2)
            v3 = v + h2 * a2
            wp3 = wp + h2 * b2
            wy3 = wy + h2 * c2
            a3, b3, c3 = rates(v3, th + h2 * wp2, wp3, wy3)
            v4 = v + h * a3
            wp4 = wp + h * b3
            wy4 = wy + h * c3
            a4, b4, c4 = rates(v4, th + h * wp3, wp4, wy4)
            dv = h6 * (v + 2.0 * (v2 + v3) + v4)  # ∫v dt
            dy = h6 * (wy + 2.0 * (wy2 + wy3) + wy4)  # ∫ω_y dt
            x += dv
            th += h6 * (wp + 2.0 * (wp2 + wp3) + wp4)
            yaw += dy
            pl += (dv + hd * dy) * inv_r
            pr += (dv - hd * dy) * inv_r
            v += h6 * (a1 + 2.0 * (a2 + a3) + a4)
            wp += h6 * (b1 + 2.0 * (b2 + b3) + b4)
            wy += h6 * (c1 + 2.0 * (c2 + c3) + c4)
            if th >= stop or th <= -stop:
                th = stop if th > 0.0 else -stop
                if wp * th > 0.0:
                    wp = 0.0
                self.fallen = True
        st[X_M] = x
        st[V_M_S] = v
        st[PITCH_RAD] = th
        st[PITCH_RATE_RAD_S] = wp
        st[YAW_RAD] = yaw
        st[YAW_RATE_RAD_S] = wy
        st[WHEEL_LEFT_RAD] = pl
        st[WHEEL_RIGHT_RAD] = pr
        self._update_accelerations()

    def _update_accelerations(self) -> None:
        st = self.state
        self.v_dot_m_s2, self.pitch_acc_rad_s2, self.yaw_acc_rad_s2 = self._rates(
            st[V_M_S], st[PITCH_RAD], st[PITCH_RATE_RAD_S], st[YAW_RATE_RAD_S]
        )

    # ------------------------------------------------------------------ read-outs
    def accelerations(self) -> tuple[float, float, float]:
        """(v̇ [m/s²], ω̇_p [rad/s²], ω̇_y [rad/s²]) at the current state and held inputs."""
        return self.v_dot_m_s2, self.pitch_acc_rad_s2, self.yaw_acc_rad_s2

    def wheel_rates_rad_s(self) -> tuple[float, float]:
        """Absolute wheel spin rates (φ̇_L, φ̇_R) from rolling without slip."""
        v = self.state[V_M_S]
        wy = self.state[YAW_RATE_RAD_S]
        return (v + self._half_d * wy) * self._inv_r, (v - self._half_d * wy) * self._inv_r

    def wheel_rel_angles_rad(self) -> tuple[float, float]:
        """Wheel angles relative to the chassis (φ − θ_p), what the motor encoders see."""
        st = self.state
        return st[WHEEL_LEFT_RAD] - st[PITCH_RAD], st[WHEEL_RIGHT_RAD] - st[PITCH_RAD]

    def energy_j(self) -> float:
        """Kinetic + potential energy [J] (potential zero with the chassis CG at axle height)."""
        st = self.state
        v = st[V_M_S]
        th = st[PITCH_RAD]
        wp = st[PITCH_RATE_RAD_S]
        wy = st[YAW_RATE_RAD_S]
        s = math.sin(th)
        c = math.cos(th)
        kinetic = 0.5 * (
            self._m11 * v * v
            + 2.0 * self._m12 * c * v * wp
            + self._jp * wp * wp
            + (self._yaw0 + self._kyaw * s * s) * wy * wy
        )
        return kinetic + self._m12g * c

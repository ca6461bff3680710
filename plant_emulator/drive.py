"""One wheel drive as an ODrive axis (firmware 0.5.6, torque control) sees it: current loop,
torque limit and the motor encoder with the ODrive PLL velocity estimator.

API:
    DriveParams(time_constant_s=1e-3, torque_constant_nm_per_a=0.8, current_limit_a=62.5,
                counts_per_rev=8192, gear_ratio=1.0, direction=+1,
                pll_bandwidth_rad_s=1000.0, pll_rate_hz=8000.0,
                vel_limit_turns_s=math.inf, vel_gain_nm_per_turn_s=1/6)
    DriveModel(params: DriveParams)
    DriveModel.command(motor_torque_nm) -> None        ODrive Input_Torque (motor side)
    DriveModel.set_current_limit_a(a) -> None          Set_Limits current limit
    DriveModel.set_vel_limit_turns_s(v) -> None        Set_Limits velocity limit
    DriveModel.enabled                                 False = IDLE: no current, no torque
    DriveModel.update(dt_s) -> float                   applied WHEEL torque [N·m], wheel-forward
                                                       positive (direction · gear · motor torque),
                                                       the mean over dt_s
    DriveModel.reset_encoder(wheel_rel_angle_rad) -> None
    DriveModel.measure(wheel_rel_angle_rad, dt_s) -> None
        fills count, pos_estimate_turns, vel_estimate_turns_s (motor side, as ODrive reports:
        direction · gear · (φ − θ_p)/2π, quantised to counts_per_rev, PLL-estimated velocity)
    DriveModel.torque_estimate_nm, DriveModel.iq_measured_a  (motor side, for Get_Torques/Get_Iq)
    wheel_to_motor_torque_nm(), motor_to_wheel_torque_nm(), motor_turns_to_wheel_rad()
        the adapter's conversions (direction and gear), pure functions

Current loop: first-order lag i̇ = (i_cmd − i)/τ, integrated exactly; i_cmd = motor torque / K_t
clamped to ±current_limit (so the torque limit is current_limit × K_t, 50 N·m by default). As
in ODrive torque mode with enable_torque_mode_vel_limit, the torque is also clamped to
±vel_gain·(±vel_limit − vel_estimate) when a finite velocity limit is set.

Encoder PLL (ODrive Encoder::update): at pll_rate_hz, pos += T·vel; δ = count − ⌊pos⌋;
pos += T·kp·δ; vel += T·ki·δ; vel snaps to 0 when |vel| < ½·T·ki; kp = 2·bandwidth,
ki = kp²/4. Between two measure() calls the wheel angle is interpolated linearly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

TWO_PI = 2.0 * math.pi


def wheel_to_motor_torque_nm(wheel_nm: float, direction: int, gear_ratio: float) -> float:
    """The motor torque setpoint (ODrive Input_Torque) for a wheel torque: the controller
    adapter's conversion, wheel torque = direction · gear · motor torque (docs/conventions.md)."""
    return wheel_nm * (1.0 / (direction * gear_ratio))


def motor_to_wheel_torque_nm(motor_nm: float, direction: int, gear_ratio: float) -> float:
    """The wheel torque [N·m, wheel-forward positive] of a motor torque."""
    return motor_nm * (direction * gear_ratio)


def motor_turns_to_wheel_rad(turns: float, direction: int, gear_ratio: float) -> float:
    """A wheel angle (rate) relative to the chassis [rad, rad/s] from an encoder reading in
    motor turns (turns/s), as ODrive reports it: 2π · turns / (direction · gear)."""
    return turns * (TWO_PI / (direction * gear_ratio))


@dataclass
class DriveParams:
    """Parameters of one drive (ODrive axis + hub motor)."""

    time_constant_s: float = 1e-3
    torque_constant_nm_per_a: float = 0.8
    current_limit_a: float = 62.5
    counts_per_rev: int = 8192
    gear_ratio: float = 1.0
    direction: int = 1
    pll_bandwidth_rad_s: float = 1000.0
    pll_rate_hz: float = 8000.0
    vel_limit_turns_s: float = math.inf
    vel_gain_nm_per_turn_s: float = 1.0 / 6.0

    def __post_init__(self) -> None:
        for name in (
            "time_constant_s",
            "torque_constant_nm_per_a",
            "gear_ratio",
            "pll_bandwidth_rad_s",
            "pll_rate_hz",
            "vel_gain_nm_per_turn_s",
        ):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0.0):
                raise ValueError(f"DriveParams.{name} must be a finite number > 0, got {value!r}")
        if not (self.current_limit_a >= 0.0 and math.isfinite(self.current_limit_a)):
            raise ValueError(
                f"DriveParams.current_limit_a must be >= 0, got {self.current_limit_a!r}"
            )
        if not (isinstance(self.counts_per_rev, int) and self.counts_per_rev > 0):
            raise ValueError(
                f"DriveParams.counts_per_rev must be an int > 0, got {self.counts_per_rev!r}"
            )
        if self.direction not in (1, -1):
            raise ValueError(f"DriveParams.direction must be +1 or -1, got {self.direction!r}")
        if not self.vel_limit_turns_s > 0.0:
            raise ValueError(
                f"DriveParams.vel_limit_turns_s must be > 0, got {self.vel_limit_turns_s!r}"
            )


class DriveModel:
    """Current loop, torque limit, encoder and PLL of one axis; no allocation per call."""

    def __init__(self, params: DriveParams | None = None) -> None:
        self.params = params if params is not None else DriveParams()
        p = self.params
        self.enabled = True
        self.current_limit_a = float(p.current_limit_a)
        self.vel_limit_turns_s = float(p.vel_limit_turns_s)
        self._kt = float(p.torque_constant_nm_per_a)
        self._tau = float(p.time_constant_s)
        self._wheel_per_motor = p.direction * p.gear_ratio
        self._motor_per_wheel_turns = p.direction * p.gear_ratio / TWO_PI
        self._cpr = p.counts_per_rev
        self._pll_dt = 1.0 / p.pll_rate_hz
        kp = 2.0 * p.pll_bandwidth_rad_s
        self._kp = kp
        self._ki = 0.25 * kp * kp
        self.torque_command_nm = 0.0
        self.iq_setpoint_a = 0.0
        self.iq_measured_a = 0.0
        self.torque_estimate_nm = 0.0
        self.wheel_torque_nm = 0.0
        self.count = 0
        self.pos_estimate_turns = 0.0
        self.vel_estimate_turns_s = 0.0
        self._pos_counts = 0.0
        self._vel_counts = 0.0
        self._last_motor_turns = 0.0
        self._count_offset = 0  # Set_Linear_Count: count = floor(turns·cpr) + offset

    # ------------------------------------------------------------------ commands
    def command(self, motor_torque_nm: float) -> None:
        """Set the motor torque setpoint (ODrive Input_Torque) [N·m]."""
        if not math.isfinite(motor_torque_nm):
            raise ValueError(f"DriveModel.command: torque must be finite, got {motor_torque_nm!r}")
        self.torque_command_nm = float(motor_torque_nm)

    def set_current_limit_a(self, a: float) -> None:
        """Set the current limit (ODrive Set_Limits Current_Limit) [A]."""
        if not (math.isfinite(a) and a >= 0.0):
            raise ValueError(f"DriveModel.set_current_limit_a: need a finite value >= 0, got {a!r}")
        self.current_limit_a = float(a)

    def set_vel_limit_turns_s(self, v: float) -> None:
        """Set the velocity limit (ODrive Set_Limits Velocity_Limit) [turns/s], inf = none."""
        if not v > 0.0:
            raise ValueError(f"DriveModel.set_vel_limit_turns_s: need a value > 0, got {v!r}")
        self.vel_limit_turns_s = float(v)

    # ------------------------------------------------------------------ current loop
    def update(self, dt_s: float) -> float:
        """Advance the current loop by dt_s; return the mean applied wheel torque [N·m]."""
        if not (dt_s > 0.0 and math.isfinite(dt_s)):
            raise ValueError(f"DriveModel.update: dt_s must be > 0, got {dt_s!r}")
        if not self.enabled:
            self.iq_setpoint_a = 0.0
            self.iq_measured_a = 0.0
            self.torque_estimate_nm = 0.0
            self.wheel_torque_nm = 0.0
            return 0.0
        torque = self.torque_command_nm
        vlim = self.vel_limit_turns_s
        if vlim != math.inf:
            gain = self.params.vel_gain_nm_per_turn_s
            vel = self.vel_estimate_turns_s
            t_max = gain * (vlim - vel)
            t_min = gain * (-vlim - vel)
            torque = t_max if torque > t_max else (t_min if torque < t_min else torque)
        ilim = self.current_limit_a
        i_cmd = torque / self._kt
        i_cmd = ilim if i_cmd > ilim else (-ilim if i_cmd < -ilim else i_cmd)
        self.iq_setpoint_a = i_cmd
        i0 = self.iq_measured_a
        ratio = dt_s / self._tau
        decay = math.exp(-ratio)
        i_mean = i_cmd + (i0 - i_cmd) * (1.0 - decay) / ratio
        self.iq_measured_a = i_cmd + (i0 - i_cmd) * decay
        self.torque_estimate_nm = self._kt * self.iq_measured_a
        self.wheel_torque_nm = self._wheel_per_motor * self._kt * self.iq_measured_a
        return self._wheel_per_motor * self._kt * i_mean

    # ------------------------------------------------------------------ encoder
    def reset_encoder(self, wheel_rel_angle_rad: float) -> None:
        """Start the PLL locked on the given wheel-relative angle, at zero velocity."""
        if not math.isfinite(wheel_rel_angle_rad):
            raise ValueError("DriveModel.reset_encoder: angle must be finite")
        turns = self._motor_per_wheel_turns * wheel_rel_angle_rad
        self._last_motor_turns = turns
        self._count_offset = 0
        self.count = math.floor(turns * self._cpr)
        self._pos_counts = float(self.count)
        self._vel_counts = 0.0
        self.pos_estimate_turns = self._pos_counts / self._cpr
        self.vel_estimate_turns_s = 0.0

    def measure(self, wheel_rel_angle_rad: float, dt_s: float) -> None:
        """Feed the wheel angle relative to the chassis at the end of dt_s; run the PLL."""
        if not (math.isfinite(wheel_rel_angle_rad) and dt_s > 0.0 and math.isfinite(dt_s)):
            raise ValueError("DriveModel.measure: need a finite angle and dt_s > 0")
        cpr = self._cpr
        turns_end = self._motor_per_wheel_turns * wheel_rel_angle_rad
        turns_start = self._last_motor_turns
        n = max(1, round(dt_s / self._pll_dt))
        t = dt_s / n
        kp_t = self._kp * t
        ki_t = self._ki * t
        snap = 0.5 * ki_t
        pos = self._pos_counts
        vel = self._vel_counts
        step_turns = (turns_end - turns_start) / n
        count = self.count
        offset = self._count_offset
        for k in range(1, n + 1):
            count = math.floor((turns_start + k * step_turns) * cpr) + offset
            pos += t * vel
            delta = count - math.floor(pos)
            pos += kp_t * delta
            vel += ki_t * delta
            if -snap < vel < snap:
                vel = 0.0
        self.count = count
        self._pos_counts = pos
        self._vel_counts = vel
        self._last_motor_turns = turns_end
        self.pos_estimate_turns = pos / cpr
        self.vel_estimate_turns_s = vel / cpr

    @property
    def count_in_cpr(self) -> int:
        """The encoder count within one motor revolution, 0 .. counts_per_rev - 1."""
        return self.count % self._cpr

    def set_linear_count(self, count: int) -> None:
        """ODrive Encoder::set_linear_count: shadow count and position estimate := ``count``."""
        self._count_offset += count - self.count
        self.count = count
        self._pos_counts = float(count)
        self.pos_estimate_turns = self._pos_counts / self._cpr

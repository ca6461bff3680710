"""Controller configuration: gains, rates, bounds, limits, geometry (defaults = docs/control.md).

``ControlConfig`` is a flat frozen dataclass; ``ControlConfig.from_mapping(table)`` builds one
from a TOML table (unknown keys, wrong types and out-of-range values raise ValueError naming the
key). Nothing here depends on the plant: the LQR baseline's gains are numbers that the
orchestration computes from the linearisation (etwrv/runners/lqr_design.py) and passes in.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from enum import StrEnum
from typing import Any


class Controller(StrEnum):
    """The control laws (docs/control.md): the FWNN sliding-mode pair, its fixed-basis twin, the
    LQR baseline."""

    FWNN = "fwnn"
    FBFN = "fbfn"
    LQR = "lqr"


CONTROLLERS: tuple[str, ...] = tuple(c.value for c in Controller)


@dataclass(frozen=True)
class ControlConfig:
    """All settings of the control step (SI units; names carry them)."""

    # Geometry (the controller's only plant knowledge) and IMU mount (ISO axes, from the axle).
    wheel_radius_m: float = 0.2
    track_width_m: float = 0.6
    imu_mount_x_m: float = 0.0
    imu_mount_z_m: float = 0.3
    # Limits: the one owner (firmware_py.app_config.AppConfig copies them into SafetyConfig).
    torque_limit_nm: float = 50.0  # per wheel
    fall_limit_rad: float = math.radians(30.0)
    speed_cmd_limit_m_s: float = 3.0
    accel_limit_m_s2: float = 0.32  # speed-reference shaping (all controllers)
    # Feasible reference (control.md §4): the flat output p = v + κ·ω_p follows the rate-limited
    # command through a critically damped third-order filter (bandwidth below); θ*, ω*_p and v*
    # follow from it through the nominal model (k_a, κ). 0 = plain ramp, θ* = ω* = 0.
    ref_filter_rad_s: float = 5.0
    ref_accel_per_lean_m_s2_rad: float = 8.04  # k_a: ṗ = k_a·(θ_p − θ_static)
    ref_flat_rate_gain_m_rad: float = 1.129  # κ = −B2/B4
    ref_settled_m_s: float = 0.01  # the reference counts as moving until |target − p*| ≤ this
    # C_θ feed-forward of the reference, the nominal model's equivalent control
    # ΔC_θ = (ω̇* − A43·θ*)/B4: −A43/B4 per rad of θ*, 1/B4 per rad/s² of ω̇* (0, 0 = none).
    ref_torque_per_lean_nm_rad: float = 275.4
    ref_torque_per_pitch_accel_nm_s2_rad: float = -7.70
    ref_start_from_state: int = 1  # 1: the reference starts at the estimated state (bumpless)
    hold_integral_while_ramping: int = 1  # 1: ∫v_e held while v* ramps (anti-windup), 0: never
    ramp_integral_threshold_m_s: float = 0.03  # ... unless |v − v*| exceeds this
    # Estimator.
    tilt_time_constant_s: float = 0.8  # complementary filter crossover
    accel_filter_time_constant_s: float = 0.03  # v̇ and ω̇_p used to correct the accelerometer
    # One sample moves those filters and the accelerometer's pull by at most this step (two
    # 500 Hz periods: a real-time cycle's normal jitter is within it, a stall's cycle is not):
    # a cycle late by a host stall brings one sample, not a stall's worth.
    filter_max_dt_s: float = 0.004
    yaw_gyro_weight: float = 0.5  # yaw rate = w·gyro + (1 − w)·odometry
    gyro_saturation_rad_s: float = 2.79  # 160 °/s: at or beyond, the gyro is not trusted for yaw
    # Posture and speed sliding law (eqs 28, 30, 34; with the integral speed error, control.md).
    r1: float = 1.0
    r2: float = 0.680
    kp2: float = 2.991
    speed_integral_gain: float = 1.258  # S2 = v_e + k_I·∫v_e
    speed_integral_limit_m: float = 2.0
    k5_nm: float = 2.0
    k6_nm_s_rad: float = 1115.0
    posture_boundary_layer: float = 0.1  # Φ of sat(S/Φ), rad/s
    # Yaw sliding law (eqs 11, 13).
    ky: float = 7.0  # the paper: 5 (docs/control.md §4, §7)
    yaw_rate_limit_rad_s: float = 1.8  # s_y = ω_y + sat(K_y·θ_y,e, ±this): inside the gyro range
    k1_nm: float = 1.0
    k2_nm_s_rad: float = 40.0
    yaw_boundary_layer: float = 0.05
    # Adaptation (|Δ| and B6 folded into the rates), dead zone = fraction of the boundary layer.
    posture_rate_w: float = 400.0
    posture_rate_c: float = 2.0
    posture_rate_omega: float = 2.0
    posture_rate_g: float = 20.0
    yaw_rate_w: float = 200.0
    yaw_rate_c: float = 2.0
    yaw_rate_omega: float = 2.0
    yaw_rate_g: float = 10.0
    adapt_dead_zone: float = 0.5
    # Network size, initialisation and bounds (Assumption 1 as a box, control.md).
    n_nodes: int = 5
    init_seed: int = 7
    init_center_spread: float = 0.1  # × input range
    weight_bound_nm: float = 100.0
    g_bound_nm: float = 20.0
    center_bound: float = 1.5  # × input range
    dilation_min: float = 0.2  # × 1/range
    dilation_max: float = 5.0  # × 1/range
    posture_input_range: tuple[float, float, float, float] = (0.2, 1.0, 1.5, 1.5)
    yaw_input_range: tuple[float, float] = (1.0, 2.0)
    # LQR baseline: C_θ = −K_p·[∫v_e, v_e, θ_p, ω_p], C_y = −K_y·[θ_y,e, ω_y]. Defaults: etwrv
    # lqr_design.lqr_gains() for the Table I vehicle + 20 kg, b = 0.03 (the runner recomputes them
    # for each scenario's plant and passes them in).
    lqr_posture_gains: tuple[float, float, float, float] = (-2000.0, -1806.33, -6703.44, -2428.54)
    lqr_yaw_gains: tuple[float, float] = (133.33, 38.73)

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            values = value if isinstance(value, tuple) else (value,)
            for item in values:
                if isinstance(item, bool) or not isinstance(item, int | float):
                    raise ValueError(f"ControlConfig.{f.name}: must be a number, got {item!r}")
                if not math.isfinite(item):
                    raise ValueError(f"ControlConfig.{f.name}: must be finite, got {item!r}")
        positive = (
            "wheel_radius_m", "track_width_m", "torque_limit_nm", "fall_limit_rad",
            "tilt_time_constant_s", "accel_filter_time_constant_s", "r1", "kp2",
            "posture_boundary_layer", "yaw_boundary_layer", "ky", "k6_nm_s_rad",
            "k2_nm_s_rad", "weight_bound_nm", "center_bound", "dilation_min", "dilation_max",
            "accel_limit_m_s2", "speed_cmd_limit_m_s", "gyro_saturation_rad_s",
            "yaw_rate_limit_rad_s", "ref_accel_per_lean_m_s2_rad", "filter_max_dt_s",
        )
        for name in positive:
            if getattr(self, name) <= 0.0:
                raise ValueError(f"ControlConfig.{name}: must be > 0, got {getattr(self, name)}")
        non_negative = (
            "r2", "speed_integral_gain", "speed_integral_limit_m", "k5_nm", "k1_nm",
            "posture_rate_w", "posture_rate_c", "posture_rate_omega", "posture_rate_g",
            "yaw_rate_w", "yaw_rate_c", "yaw_rate_omega", "yaw_rate_g", "g_bound_nm",
            "init_center_spread", "adapt_dead_zone", "ramp_integral_threshold_m_s",
            "ref_filter_rad_s", "ref_flat_rate_gain_m_rad", "ref_settled_m_s",
        )
        for name in non_negative:
            if getattr(self, name) < 0.0:
                raise ValueError(f"ControlConfig.{name}: must be >= 0, got {getattr(self, name)}")
        for name in ("hold_integral_while_ramping", "ref_start_from_state"):
            if getattr(self, name) not in (0, 1):
                raise ValueError(f"ControlConfig.{name}: must be 0 or 1")
        if not 0.0 <= self.yaw_gyro_weight <= 1.0:
            raise ValueError("ControlConfig.yaw_gyro_weight: must be in [0, 1]")
        if not 1 <= self.n_nodes <= 64 or not isinstance(self.n_nodes, int):
            raise ValueError("ControlConfig.n_nodes: must be an integer in [1, 64]")
        if self.dilation_min >= self.dilation_max:
            raise ValueError("ControlConfig.dilation_min: must be < dilation_max")
        for name in ("posture_input_range", "yaw_input_range"):
            if any(x <= 0.0 for x in getattr(self, name)):
                raise ValueError(f"ControlConfig.{name}: every range must be > 0")

    @classmethod
    def from_mapping(cls, table: Mapping[str, Any]) -> ControlConfig:
        """Build from a TOML-style table; errors name the key."""
        fields = {f.name: f for f in dataclasses.fields(cls)}
        kwargs: dict[str, Any] = {}
        for key, value in table.items():
            if key not in fields:
                raise ValueError(f"control.{key}: unknown setting")
            default = getattr(cls(), key)
            if isinstance(default, tuple):
                if not isinstance(value, list | tuple) or len(value) != len(default):
                    raise ValueError(f"control.{key}: must be an array of {len(default)} numbers")
                value = tuple(value)
            elif isinstance(default, int) and not isinstance(default, bool):
                if isinstance(value, bool) or not isinstance(value, int):
                    raise ValueError(f"control.{key}: must be an integer, got {value!r}")
            elif isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"control.{key}: must be a number, got {value!r}")
            kwargs[key] = value
        try:
            return cls(**kwargs)
        except ValueError as exc:
            raise ValueError(str(exc).replace("ControlConfig.", "control.")) from exc

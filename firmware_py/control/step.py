"""The control step: measurements + commands + dt → wheel torques, once per cycle.

``ControlStep(config, controller, sample_period_s)`` with controller "fwnn" (the paper's method),
"fbfn" (ref [12]: Gaussian basis, otherwise identical) or "lqr" (gains from the config);
``sample_period_s``, the IMU's period, makes each real sample pull the tilt filter as one sample
whatever the cycle's dt (firmware_py.control.estimator). ``update()`` is real-time
safe: no allocation, no I/O, no clock. Order of one cycle:

1. any non-finite input (or dt ≤ 0) → torque 0, FAULT_NONFINITE_INPUT, no state change;
2. estimator update (docs/control.md); |θ̂_p| beyond the fall limit → torque 0, FAULT_FALL
   (latched until reset(): a fallen vehicle must not spin its wheels);
3. speed-reference shaping: v* follows the rider command at ≤ accel_limit_m_s2 (the feasible
   reference of docs/control.md §4, started at the estimated state on the first cycle); while
   v* ramps the speed-error integral is held (anti-windup) unless |v − v*| >
   ramp_integral_threshold_m_s (an unlearned disturbance must still be integrated away);
4. posture law → C_θ plus the reference's torque feed-forward, yaw law → C_y;
5. mixer (eq 5) with balance priority: C_θ limited to ±2·T_max, C_y to the headroom left,
   C_L = (C_θ + C_y)/2, C_R = (C_θ − C_y)/2, so |C_L|, |C_R| ≤ T_max; FAULT_SATURATED when a
   limit acted; a non-finite result → torque 0, FAULT_NONFINITE_OUTPUT, laws reset.
"""

from __future__ import annotations

import math

from firmware_py.control.config import CONTROLLERS, ControlConfig
from firmware_py.control.estimator import StateEstimator
from firmware_py.control.laws import LqrPostureLaw, LqrYawLaw, PostureLaw, YawLaw
from firmware_py.signals import (
    FAULT_FALL,
    FAULT_NONE,
    FAULT_NONFINITE_INPUT,
    FAULT_NONFINITE_OUTPUT,
    FAULT_SATURATED,
    Commands,
    Measurements,
    SupersededSamples,
    TorqueOutput,
)


class ControlStep:
    """One controller instance: estimator, both laws, mixer, limits, fault bits."""

    def __init__(self, config: ControlConfig | None = None, controller: str = "fwnn",
                 sample_period_s: float | None = None) -> None:
        if controller not in CONTROLLERS:
            raise ValueError(f"controller must be one of {CONTROLLERS}, got {controller!r}")
        self.config = config if config is not None else ControlConfig()
        self.controller = controller
        self.estimator = StateEstimator(self.config, sample_period_s)
        self.posture: PostureLaw | LqrPostureLaw
        self.yaw: YawLaw | LqrYawLaw
        if controller == "lqr":
            self.posture = LqrPostureLaw(self.config)
            self.yaw = LqrYawLaw(self.config)
        else:
            basis = "mexican_hat" if controller == "fwnn" else "gaussian"
            self.posture = PostureLaw(self.config, basis)
            self.yaw = YawLaw(self.config, basis)
        self._clear_references()

    # Read-only estimates for the status frame.
    @property
    def pitch_rad(self) -> float:
        """Estimated pitch (forward lean positive)."""
        return self.estimator.pitch_rad

    @property
    def pitch_rate_rad_s(self) -> float:
        """Estimated pitch rate."""
        return self.estimator.pitch_rate_rad_s

    @property
    def speed_m_s(self) -> float:
        """Estimated forward speed."""
        return self.estimator.speed_m_s

    @property
    def yaw_rad(self) -> float:
        """Estimated yaw since release (turning right positive)."""
        return self.estimator.yaw_rad

    def reset(self) -> None:
        """Back to the start-up state (estimator, adaptation, integrals, latched fall)."""
        self.estimator.reset()
        self.posture.reset()
        self.yaw.reset()
        self._clear_references()

    def _clear_references(self) -> None:
        """Zero the shaped references, the last torques, the fault bits and the cycle count."""
        self.speed_ref_m_s = 0.0
        self.ramp_ref_m_s = 0.0
        self.flat_ref_m_s = 0.0
        self.flat_rate_ref_m_s2 = 0.0
        self.accel_ref_m_s3 = 0.0
        self.pitch_ref_rad = 0.0
        self.pitch_rate_ref_rad_s = 0.0
        self.pitch_accel_ref_rad_s2 = 0.0
        self.yaw_err_rad = 0.0
        self.torque_pitch_nm = 0.0
        self.torque_yaw_nm = 0.0
        self.fault = FAULT_NONE
        self.fallen = False
        self.cycles = 0

    def observe(self, meas: Measurements, dt_s: float) -> None:
        """Estimator-only cycle while the vehicle is held on its stand (no torque, no
        adaptation): lets the tilt filter converge before release. Non-finite input is ignored."""
        if meas.all_finite() and math.isfinite(dt_s) and dt_s > 0.0:
            self.estimator.update(meas, dt_s)
            self.estimator.yaw_rad = 0.0

    def _shape_reference(self, target: float, dt_s: float) -> bool:
        """Advance the reference one cycle; True while it is still moving.

        r → target at ≤ accel_limit (rate limit). Plain mode (ref_filter = 0): v* = r,
        θ* = ω* = 0. Otherwise the flat output p* (p = v + κ·ω_p has no non-minimum-phase
        response: ṗ = k_a·(θ − θ_static)) follows r through (s/w + 1)⁻³, so p*, ṗ*, p̈* are
        continuous and |ṗ*| ≤ accel_limit without overshoot; then θ* = ṗ*/k_a, ω* = p̈*/k_a,
        ω̇* = p⃛*/k_a (for the torque feed-forward) and v* = p* − κ·ω* (the wheel motion that
        the lean changes need)."""
        c = self.config
        step = c.accel_limit_m_s2 * dt_s
        delta = target - self.ramp_ref_m_s
        delta = -step if delta < -step else (step if delta > step else delta)
        r = self.ramp_ref_m_s + delta
        self.ramp_ref_m_s = r
        w = c.ref_filter_rad_s
        if w <= 0.0:
            self.speed_ref_m_s = r
            return r != target
        # p⃛ = w³·(r − p) − 3w²·ṗ − 3w·p̈, nested so that no factor exceeds w (fixed point)
        jerk = w * (w * (w * (r - self.flat_ref_m_s) - 3.0 * self.flat_rate_ref_m_s2)
                    - 3.0 * self.accel_ref_m_s3)
        self.flat_ref_m_s += self.flat_rate_ref_m_s2 * dt_s
        self.flat_rate_ref_m_s2 += self.accel_ref_m_s3 * dt_s
        self.accel_ref_m_s3 += jerk * dt_s
        inv_ka = 1.0 / c.ref_accel_per_lean_m_s2_rad
        self.pitch_ref_rad = self.flat_rate_ref_m_s2 * inv_ka
        self.pitch_rate_ref_rad_s = self.accel_ref_m_s3 * inv_ka
        self.pitch_accel_ref_rad_s2 = jerk * inv_ka
        self.speed_ref_m_s = self.flat_ref_m_s - c.ref_flat_rate_gain_m_rad * (
            self.pitch_rate_ref_rad_s)
        gap = target - self.flat_ref_m_s
        return r != target or gap > c.ref_settled_m_s or gap < -c.ref_settled_m_s

    def _start_reference_from_state(self) -> None:
        """Bumpless start (first cycle after reset): the shaped reference begins at the
        estimated state, v* = r = v̂ (p* = v̂ + κ·ω̂_p), θ* = θ̂_p, ω* = ω̂_p, instead of at rest
        and upright, so a release away from upright is not a step in S."""
        c = self.config
        est = self.estimator
        ka = c.ref_accel_per_lean_m_s2_rad
        self.ramp_ref_m_s = est.speed_m_s
        self.flat_ref_m_s = est.speed_m_s + c.ref_flat_rate_gain_m_rad * est.pitch_rate_rad_s
        self.flat_rate_ref_m_s2 = ka * est.pitch_rad
        self.accel_ref_m_s3 = ka * est.pitch_rate_rad_s

    @staticmethod
    def _zero(out: TorqueOutput, fault: int) -> None:
        out.torque_left_nm = 0.0
        out.torque_right_nm = 0.0
        out.fault = fault

    def update(self, meas: Measurements, cmd: Commands, dt_s: float, out: TorqueOutput,
               accel_valid: bool = True, superseded: SupersededSamples | None = None) -> None:
        """One control cycle; fills `out` (finite, within ±torque_limit_nm, fault bits).
        ``accel_valid`` False: the IMU sample is a prediction (no accelerometer pull).
        ``superseded``: real samples this one replaced unread (their pull is applied too)."""
        if not (
            meas.all_finite()
            and math.isfinite(cmd.speed_cmd_m_s)
            and math.isfinite(cmd.yaw_ref_rad)
            and math.isfinite(dt_s)
            and dt_s > 0.0
        ):
            self.fault = FAULT_NONFINITE_INPUT | (FAULT_FALL if self.fallen else 0)
            self._zero(out, self.fault)
            return
        c = self.config
        est = self.estimator
        est.update(meas, dt_s, accel_valid, superseded)
        self.cycles += 1
        if self.fallen or abs(est.pitch_rad) > c.fall_limit_rad:
            self.fallen = True
            self.fault = FAULT_FALL
            self._zero(out, self.fault)
            return
        # Speed reference shaping, the same for every controller.
        lim = c.speed_cmd_limit_m_s
        target = cmd.speed_cmd_m_s
        target = -lim if target < -lim else (lim if target > lim else target)
        if self.cycles == 1 and c.ref_start_from_state:
            self._start_reference_from_state()
        ramping = self._shape_reference(target, dt_s)
        self.yaw_err_rad = est.yaw_rad - cmd.yaw_ref_rad
        far = abs(est.speed_m_s - self.speed_ref_m_s) > c.ramp_integral_threshold_m_s
        integrate = not (c.hold_integral_while_ramping and ramping and not far)
        c_pitch = self.posture.update(
            est.pitch_rad, est.pitch_rate_rad_s, est.speed_m_s, self.speed_ref_m_s, dt_s,
            integrate=integrate, pitch_ref_rad=self.pitch_ref_rad,
            pitch_rate_ref_rad_s=self.pitch_rate_ref_rad_s,
        )
        # Torque feed-forward of the reference (nominal model, the same for every controller).
        c_pitch += (c.ref_torque_per_lean_nm_rad * self.pitch_ref_rad
                    + c.ref_torque_per_pitch_accel_nm_s2_rad * self.pitch_accel_ref_rad_s2)
        c_yaw = self.yaw.update(self.yaw_err_rad, est.yaw_rate_rad_s, dt_s)
        fault = FAULT_NONE
        if not (math.isfinite(c_pitch) and math.isfinite(c_yaw)):
            self.posture.reset()
            self.yaw.reset()
            self.fault = FAULT_NONFINITE_OUTPUT
            self._zero(out, self.fault)
            return
        t_max = c.torque_limit_nm
        total = 2.0 * t_max
        if c_pitch > total or c_pitch < -total:
            c_pitch = total if c_pitch > 0.0 else -total
            fault = FAULT_SATURATED
        room = total - abs(c_pitch)
        if c_yaw > room or c_yaw < -room:
            c_yaw = room if c_yaw > 0.0 else -room
            fault = FAULT_SATURATED
        self.torque_pitch_nm = c_pitch
        self.torque_yaw_nm = c_yaw
        left = 0.5 * (c_pitch + c_yaw)
        right = 0.5 * (c_pitch - c_yaw)
        # Rounding can put a wheel a few ulp over the limit: clamp once more.
        out.torque_left_nm = t_max if left > t_max else (-t_max if left < -t_max else left)
        out.torque_right_nm = t_max if right > t_max else (-t_max if right < -t_max else right)
        self.fault = fault
        out.fault = fault

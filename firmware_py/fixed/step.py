"""The control step in Q-format: same interface and cycle as firmware_py.control.step.ControlStep.

``FixedControlStep(config, controller)`` is a drop-in replacement (``update``, ``observe``,
``reset``, ``pitch_rad``/``speed_m_s``/``yaw_rad``, ``fault``, ``fallen``, ``cycles``). The
only floating-point operations are at the boundary, where a C port would read its bus frames
and write its torque command: the float slots of Measurements/Commands are checked finite and
converted once to Q8.24 (rounded, saturated), and the two wheel torques are converted from
Q16.16 back to float for TorqueOutput. Everything in between is integer arithmetic
(firmware_py.fixed.qmath). Cycle order and fault bits are those of ControlStep; an integer
law cannot produce NaN, so FAULT_NONFINITE_OUTPUT never occurs here.
"""

from __future__ import annotations

import math

from firmware_py.control.config import CONTROLLERS, ControlConfig
from firmware_py.fixed.estimator import FixedStateEstimator
from firmware_py.fixed.laws import FixedLqrPostureLaw, FixedLqrYawLaw, FixedPostureLaw, FixedYawLaw
from firmware_py.fixed.qmath import (
    FRAC16,
    FRAC24,
    ONE16,
    ONE24,
    Q_MAX,
    Q_MIN,
    add,
    check_fits,
    clamp,
    mul24,
    sub,
)
from firmware_py.signals import (
    FAULT_FALL,
    FAULT_NONE,
    FAULT_NONFINITE_INPUT,
    FAULT_SATURATED,
    Commands,
    Measurements,
    SupersededSamples,
    TorqueOutput,
)

_SCALE24 = float(ONE24)
_INV16 = 1.0 / ONE16
_INV24 = 1.0 / ONE24
_THREE24 = 3 * ONE24


def _q24(x: float) -> int:
    """Boundary conversion float → Q8.24 (x finite): round to nearest, saturate."""
    y = x * _SCALE24
    if y >= Q_MAX:
        return Q_MAX
    if y <= Q_MIN:
        return Q_MIN
    return math.floor(y + 0.5)


class FixedControlStep:
    """One controller instance in Q-format: estimator, both laws, mixer, limits, fault bits."""

    backend = "fixed"

    def __init__(self, config: ControlConfig | None = None, controller: str = "fwnn",
                 sample_period_s: float | None = None) -> None:
        if controller not in CONTROLLERS:
            raise ValueError(f"controller must be one of {CONTROLLERS}, got {controller!r}")
        self.config = config if config is not None else ControlConfig()
        self.controller = controller
        c = self.config
        self.estimator = FixedStateEstimator(c, sample_period_s)
        self.posture: FixedPostureLaw | FixedLqrPostureLaw
        self.yaw: FixedYawLaw | FixedLqrYawLaw
        if controller == "lqr":
            self.posture = FixedLqrPostureLaw(c)
            self.yaw = FixedLqrYawLaw(c)
        else:
            basis = "mexican_hat" if controller == "fwnn" else "gaussian"
            self.posture = FixedPostureLaw(c, basis)
            self.yaw = FixedYawLaw(c, basis)
        self.t_max = check_fits("torque_limit_nm", c.torque_limit_nm, FRAC16)
        check_fits("torque_limit_nm", 2.0 * c.torque_limit_nm, FRAC16)
        self.fall_limit = check_fits("fall_limit_rad", c.fall_limit_rad, FRAC24)
        self.speed_cmd_limit = check_fits("speed_cmd_limit_m_s", c.speed_cmd_limit_m_s, FRAC24)
        self.accel_limit = check_fits("accel_limit_m_s2", c.accel_limit_m_s2, FRAC24)
        self.ref_w = check_fits("ref_filter_rad_s", c.ref_filter_rad_s, FRAC24)
        self.inv_ka = check_fits("ref_accel_per_lean_m_s2_rad",
                                 1.0 / c.ref_accel_per_lean_m_s2_rad, FRAC24)
        self.kappa = check_fits("ref_flat_rate_gain_m_rad", c.ref_flat_rate_gain_m_rad, FRAC24)
        self.ka = check_fits("ref_accel_per_lean_m_s2_rad", c.ref_accel_per_lean_m_s2_rad,
                             FRAC24)
        # Feed-forward gains in Q16.16 (N·m per unit of the Q8.24 reference): torque Q16.16.
        self.ff_lean = check_fits("ref_torque_per_lean_nm_rad", c.ref_torque_per_lean_nm_rad,
                                  FRAC16)
        self.ff_accel = check_fits("ref_torque_per_pitch_accel_nm_s2_rad",
                                   c.ref_torque_per_pitch_accel_nm_s2_rad, FRAC16)
        self.start_from_state = bool(c.ref_start_from_state)
        self.ref_settled = check_fits("ref_settled_m_s", c.ref_settled_m_s, FRAC24)
        self.hold_integral = bool(c.hold_integral_while_ramping)
        self.ramp_threshold = check_fits("ramp_integral_threshold_m_s",
                                         c.ramp_integral_threshold_m_s, FRAC24)
        self._clear_references()

    @property
    def pitch_rad(self) -> float:
        """Estimated pitch (forward lean positive)."""
        return self.estimator.pitch * _INV24

    @property
    def pitch_rate_rad_s(self) -> float:
        """Estimated pitch rate."""
        return self.estimator.pitch_rate * _INV24

    @property
    def speed_m_s(self) -> float:
        """Estimated forward speed."""
        return self.estimator.speed * _INV24

    @property
    def yaw_rad(self) -> float:
        """Estimated yaw since release (turning right positive)."""
        return self.estimator.yaw * _INV24

    @property
    def speed_ref_m_s(self) -> float:
        """Shaped speed reference."""
        return self.speed_ref * _INV24

    @property
    def torque_pitch_nm(self) -> float:
        """Last C_θ after the mixer's limits."""
        return self.torque_pitch * _INV16

    @property
    def torque_yaw_nm(self) -> float:
        """Last C_y after the mixer's limits."""
        return self.torque_yaw * _INV16

    def reset(self) -> None:
        """Back to the start-up state (estimator, adaptation, integrals, latched fall)."""
        self.estimator.reset()
        self.posture.reset()
        self.yaw.reset()
        self._clear_references()

    def _clear_references(self) -> None:
        """Zero the shaped references, the last torques, the fault bits and the cycle count."""
        self.speed_ref = 0
        self.ramp_ref = 0
        self.flat_ref = 0
        self.flat_rate_ref = 0
        self.accel_ref = 0
        self.pitch_ref = 0
        self.pitch_rate_ref = 0
        self.pitch_accel_ref = 0
        self.yaw_err = 0
        self.torque_pitch = 0
        self.torque_yaw = 0
        self.fault = FAULT_NONE
        self.fallen = False
        self.cycles = 0

    def _estimate(self, m: Measurements, dt: int, accel_valid: bool = True,
                  superseded: SupersededSamples | None = None) -> None:
        n = sx = sz = 0
        if superseded is not None and accel_valid and superseded.n:
            n = superseded.n  # the estimator pulls up to MAX_SUPERSEDED_PULL of them
            sx = _q24(superseded.accel_x_m_s2)
            sz = _q24(superseded.accel_z_m_s2)
        self.estimator.update(
            _q24(m.gyro_x_rad_s), _q24(m.gyro_y_rad_s), _q24(m.gyro_z_rad_s),
            _q24(m.accel_x_m_s2), _q24(m.accel_z_m_s2),
            _q24(m.left_rel_rate_rad_s), _q24(m.right_rel_rate_rad_s), dt, accel_valid,
            n, sx, sz,
        )

    def observe(self, meas: Measurements, dt_s: float) -> None:
        """Estimator-only cycle on the stand (no torque, no adaptation)."""
        if meas.all_finite() and math.isfinite(dt_s) and dt_s > 0.0:
            dt = _q24(dt_s)
            if dt > 0:
                self._estimate(meas, dt)
                self.estimator.yaw = 0

    def _shape_reference(self, target: int, dt: int) -> bool:
        """ControlStep._shape_reference in Q8.24: rate limit, then the flat output through
        (s/w + 1)⁻³ (explicit Euler, nested so that no factor exceeds w) and θ*, ω*, v*."""
        step = mul24(self.accel_limit, dt)
        # |ramp_ref| ≤ lim after the clamp: the sum cannot overflow.
        r = self.ramp_ref + clamp(sub(target, self.ramp_ref), -step, step)
        self.ramp_ref = r
        w = self.ref_w
        if w <= 0:
            self.speed_ref = r
            return r != target
        inner = sub(mul24(w, sub(r, self.flat_ref)), mul24(_THREE24, self.flat_rate_ref))
        jerk = mul24(w, sub(mul24(w, inner), mul24(_THREE24, self.accel_ref)))
        self.flat_ref = add(self.flat_ref, mul24(self.flat_rate_ref, dt))
        self.flat_rate_ref = add(self.flat_rate_ref, mul24(self.accel_ref, dt))
        self.accel_ref = add(self.accel_ref, mul24(jerk, dt))
        self.pitch_ref = mul24(self.flat_rate_ref, self.inv_ka)
        self.pitch_rate_ref = mul24(self.accel_ref, self.inv_ka)
        self.pitch_accel_ref = mul24(jerk, self.inv_ka)
        self.speed_ref = sub(self.flat_ref, mul24(self.kappa, self.pitch_rate_ref))
        gap = sub(target, self.flat_ref)
        return r != target or gap > self.ref_settled or gap < -self.ref_settled

    def _start_reference_from_state(self) -> None:
        """ControlStep._start_reference_from_state in Q8.24 (bumpless start)."""
        est = self.estimator
        self.ramp_ref = est.speed
        self.flat_ref = add(est.speed, mul24(self.kappa, est.pitch_rate))
        self.flat_rate_ref = mul24(self.ka, est.pitch)
        self.accel_ref = mul24(self.ka, est.pitch_rate)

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
        isf = math.isfinite
        if not (meas.all_finite() and isf(cmd.speed_cmd_m_s) and isf(cmd.yaw_ref_rad)
                and isf(dt_s) and dt_s > 0.0):
            self.fault = FAULT_NONFINITE_INPUT | (FAULT_FALL if self.fallen else 0)
            self._zero(out, self.fault)
            return
        dt = _q24(dt_s)
        if dt <= 0:  # below one LSB (6e-8 s): not a usable period
            self.fault = FAULT_NONFINITE_INPUT | (FAULT_FALL if self.fallen else 0)
            self._zero(out, self.fault)
            return
        est = self.estimator
        self._estimate(meas, dt, accel_valid, superseded)
        self.cycles += 1
        pitch = est.pitch
        if self.fallen or pitch > self.fall_limit or pitch < -self.fall_limit:
            self.fallen = True
            self.fault = FAULT_FALL
            self._zero(out, self.fault)
            return
        lim = self.speed_cmd_limit
        target = clamp(_q24(cmd.speed_cmd_m_s), -lim, lim)
        if self.cycles == 1 and self.start_from_state:
            self._start_reference_from_state()
        ramping = self._shape_reference(target, dt)
        self.yaw_err = sub(est.yaw, _q24(cmd.yaw_ref_rad))
        v_err = sub(est.speed, self.speed_ref)
        far = v_err > self.ramp_threshold or v_err < -self.ramp_threshold
        integrate = not (self.hold_integral and ramping and not far)
        c_pitch = self.posture.update(pitch, est.pitch_rate, est.speed, self.speed_ref, dt,
                                      integrate=integrate, pitch_ref=self.pitch_ref,
                                      pitch_rate_ref=self.pitch_rate_ref)
        c_pitch = add(c_pitch, add(mul24(self.ff_lean, self.pitch_ref),
                                   mul24(self.ff_accel, self.pitch_accel_ref)))
        c_yaw = self.yaw.update(self.yaw_err, est.yaw_rate, dt)
        fault = FAULT_NONE
        t_max = self.t_max
        total = 2 * t_max
        if c_pitch > total or c_pitch < -total:
            c_pitch = total if c_pitch > 0 else -total
            fault = FAULT_SATURATED
        room = total - (c_pitch if c_pitch >= 0 else -c_pitch)
        if c_yaw > room or c_yaw < -room:
            c_yaw = room if c_yaw > 0 else -room
            fault = FAULT_SATURATED
        self.torque_pitch = c_pitch
        self.torque_yaw = c_yaw
        # |c_pitch| + |c_yaw| ≤ 2·t_max < 2^31, so the sums cannot overflow; >> 1 halves.
        left = clamp((c_pitch + c_yaw) >> 1, -t_max, t_max)
        right = clamp((c_pitch - c_yaw) >> 1, -t_max, t_max)
        out.torque_left_nm = left * _INV16
        out.torque_right_nm = right * _INV16
        self.fault = fault
        out.fault = fault

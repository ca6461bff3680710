"""The controller's life cycle and graded fault reactions (the fault table is in docs/safety.md).

``INIT → ARMING → RUNNING``; from RUNNING a lost rider command goes to ``STOPPING`` (keep
balancing, ramp the speed command to 0) and back when the rider returns. A sensor missing for
less than its fault-tolerant interval is ridden through (the cycle runs on a prediction, see
firmware_py/predictor.py) and changes no state. Beyond it, or with IMU errors beyond the
budget, the state is ``DEGRADED``: keep balancing on what is left, ramp to standstill, warn the
rider (FAULT_RIDER_WARNING), hold upright at standstill until the rider disables or
``degraded_hold_s`` passed (shorter with the encoders lost, :attr:`SafetyMonitor.hold_s`: the
speed is then predicted and creeps in proportion to the speed of the loss, docs/safety.md),
then SAFE. The rider's disable (a valid RIDER_CMD with
ENABLE = 0) in any balancing state: ramp the speed command to 0 (RUNNING → STOPPING), and at
standstill (the low-passed speed estimate below ``standstill_speed_m_s`` with the command at
0) SAFE without a fault bit; never while moving. Torque off only when balancing is impossible
or lost: ``SAFE`` (both sensors beyond their interval, a fall, a non-finite estimate, a stop
request, the rider's disable at standstill) or ``FAULT`` (a drive in error or silent, a
non-finite control output, a failed bring-up). DEGRADED, SAFE and FAULT latch: only a restart
(a human) leaves them.

Real-time safe: :meth:`SafetyMonitor.update` allocates nothing and never raises on bad numbers.
The monitor does no I/O; the application acts on :attr:`SafetyMonitor.state`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from etwrv_can.ids import LifeState  # the CTRL_STATUS.STATE table, shared with the emulator
from firmware_py.signals import (
    FAULT_DRIVE_ERROR,
    FAULT_ENCODER_TIMEOUT,
    FAULT_FALL,
    FAULT_HEARTBEAT_LOST,
    FAULT_IMU_ERRORS,
    FAULT_IMU_TIMEOUT,
    FAULT_INTERNAL,
    FAULT_NONE,
    FAULT_NONFINITE_INPUT,
    FAULT_NONFINITE_OUTPUT,
    FAULT_RIDER_LOST,
    FAULT_RIDER_WARNING,
    Commands,
    Measurements,
)

# Bits whose reaction is FAULT (the rest of the torque-off bits give SAFE).
_FAULT_STATE_BITS = (
    FAULT_NONFINITE_OUTPUT | FAULT_DRIVE_ERROR | FAULT_HEARTBEAT_LOST | FAULT_INTERNAL
)


@dataclass(frozen=True)
class SafetyConfig:
    """Thresholds of the fault table; every field is checked on construction.

    The sensor intervals come from the physics of docs/safety.md ("Fault-tolerant time
    intervals"): open-loop prediction error with the unstable pole 5.6 1/s (τ 0.18 s) stays
    under 1° of pitch for 0.23 s with a 0.5 rad/s² model error; 0.2 s is the IMU interval.
    """

    # Ride-through intervals: a sensor missing this long is ridden through on the prediction.
    imu_ride_through_s: float = 0.2
    encoder_ride_through_s: float = 0.2
    # IMU errors (CRC, DLC, status, range): a leaky bucket; a 10-frame burst fits, then DEGRADED.
    imu_error_budget: float = 20.0
    imu_error_leak_per_cycle: float = 0.1
    stop_decel_m_s2: float = 0.5
    # Standstill: |v| below this (the speed estimate low-passed with the next field) with the
    # speed command at 0. The rider's disable acts only there (docs/safety.md: 0.05 m/s).
    standstill_speed_m_s: float = 0.05
    standstill_time_constant_s: float = 0.25
    # DEGRADED: at standstill hold upright this long, or until the rider disables (RIDER_CMD
    # ENABLE = 0), then SAFE (torque 0, IDLE). With the encoders lost the speed is predicted
    # and creeps by the friction the model learnt at the speed of the loss v_loss:
    # f_v·v_loss/m11, ≤ 0.0146 1/s·v_loss at Table I's friction b = 0.05 (docs/safety.md); the
    # hold is then cut to encoder_creep_m_s / (encoder_creep_per_speed_1_s·|v_loss|) (5.1 s
    # from 0.8 m/s; lost at standstill: no creep, degraded_hold_s).
    degraded_hold_s: float = 30.0
    encoder_creep_m_s: float = 0.06
    encoder_creep_per_speed_1_s: float = 0.0146
    arming_timeout_s: float = 5.0

    def __post_init__(self) -> None:
        checks = (
            ("imu_ride_through_s", 0.0 < self.imu_ride_through_s < 10.0),
            ("encoder_ride_through_s", 0.0 < self.encoder_ride_through_s < 10.0),
            ("imu_error_budget", self.imu_error_budget >= 0.0),
            ("imu_error_leak_per_cycle", self.imu_error_leak_per_cycle >= 0.0),
            ("stop_decel_m_s2", 0.0 < self.stop_decel_m_s2 < 100.0),
            ("standstill_speed_m_s", 0.0 < self.standstill_speed_m_s < 10.0),
            ("standstill_time_constant_s", 0.0 <= self.standstill_time_constant_s < 10.0),
            ("degraded_hold_s", 0.0 <= self.degraded_hold_s < 3600.0),
            ("encoder_creep_m_s", 0.0 < self.encoder_creep_m_s < 10.0),
            ("encoder_creep_per_speed_1_s", 0.0 <= self.encoder_creep_per_speed_1_s < 10.0),
            ("arming_timeout_s", 0.0 < self.arming_timeout_s < 600.0),
        )
        for name, ok in checks:
            value = getattr(self, name)
            if not (ok and math.isfinite(float(value))):
                raise ValueError(f"SafetyConfig.{name}: invalid value {value!r}")


def saturate_torque_nm(torque_nm: float, limit_nm: float) -> float:
    """The final clamp before encoding: non-finite → 0, otherwise clipped to ±limit_nm."""
    if not math.isfinite(torque_nm):
        return 0.0
    if torque_nm > limit_nm:
        return limit_nm
    if torque_nm < -limit_nm:
        return -limit_nm
    return torque_nm


class SafetyMonitor:
    """Decides, once per cycle, whether torque may flow and which speed command to use.

    Call :meth:`begin_arming`, then :meth:`armed` once both drives are in closed loop, then
    :meth:`update` every cycle. :attr:`cmd_out` is the command the control step must use: the
    rider's command in RUNNING, a ramp to 0 (holding the last yaw reference) in STOPPING and
    DEGRADED. :attr:`fault` accumulates every fault bit seen; :attr:`cause` is the first bit
    that took the torque away (or, in DEGRADED, that degraded the ride).
    """

    def __init__(self, config: SafetyConfig, period_s: float, fall_limit_rad: float) -> None:
        if not (0.0 < period_s < 10.0):
            raise ValueError(f"period_s must be in (0, 10) s, got {period_s!r}")
        if not (0.0 < fall_limit_rad < math.pi / 2):  # NaN fails too
            raise ValueError(f"fall_limit_rad must be in (0, pi/2), got {fall_limit_rad!r}")
        self.config = config
        self.fall_limit_rad = float(fall_limit_rad)  # ControlConfig's (the limits' one owner)
        self.period_s = float(period_s)
        self.state = LifeState.INIT
        self.fault = FAULT_NONE
        self.cause = FAULT_NONE
        self.cycle_entered = -1  # cycle at which the current state was entered
        self.cmd_out = Commands()
        self.imu_error_level = 0.0
        self.standstill_s = 0.0  # DEGRADED: time held at standstill so far
        self.hold_s = config.degraded_hold_s  # DEGRADED: the hold in effect (see the config)
        self._encoder_hold_set = False
        self.speed_lp_m_s = 0.0  # the speed estimate, low-passed (standstill detection)
        self._speed_alpha = self.period_s / (config.standstill_time_constant_s + self.period_s)
        self._imu_errors_seen = 0
        self._arming_started_s = 0.0
        self._ramp_step_m_s = config.stop_decel_m_s2 * self.period_s

    @property
    def torque_allowed(self) -> bool:
        """True in RUNNING, STOPPING and DEGRADED: the control step's torque goes to the drives."""
        s = self.state
        return s == LifeState.RUNNING or s == LifeState.STOPPING or s == LifeState.DEGRADED

    @property
    def latched(self) -> bool:
        """True in SAFE and FAULT (torque 0, axes IDLE, until restart)."""
        return self.state == LifeState.SAFE or self.state == LifeState.FAULT

    def begin_arming(self, now_s: float, cycle: int = 0) -> None:
        """INIT → ARMING (drive bring-up starts now)."""
        if self.state == LifeState.INIT:
            self.state = LifeState.ARMING
            self.cycle_entered = cycle
            self._arming_started_s = now_s

    def armed(self, cycle: int) -> None:
        """ARMING → RUNNING (both axes confirmed in closed loop)."""
        if self.state == LifeState.ARMING:
            self.state = LifeState.RUNNING
            self.cycle_entered = cycle
            self.speed_lp_m_s = 0.0

    def check_arming(self, now_s: float, cycle: int) -> None:
        """ARMING → FAULT when bring-up took longer than ``arming_timeout_s``."""
        if (
            self.state == LifeState.ARMING
            and now_s - self._arming_started_s > self.config.arming_timeout_s
        ):
            self.trip(FAULT_NONE, cycle, to_fault=True)

    def trip(self, bits: int, cycle: int, to_fault: bool = False) -> None:
        """Latch SAFE (or FAULT) now, recording ``bits``; a latched state is never left."""
        self.fault |= bits
        if self.latched:
            return
        if bits or self.state != LifeState.DEGRADED:
            self.cause = bits  # (a DEGRADED hold that ends keeps the sensor's cause)
        self.state = LifeState.FAULT if (to_fault or bits & _FAULT_STATE_BITS) else LifeState.SAFE
        self.cycle_entered = cycle

    def degrade(self, bits: int, cycle: int) -> None:
        """RUNNING/STOPPING → DEGRADED (keep balancing, stop, warn); recorded in ``fault``."""
        self.fault |= bits | FAULT_RIDER_WARNING
        if self.torque_allowed and self.state != LifeState.DEGRADED:
            self.state = LifeState.DEGRADED
            self.cause = bits
            self.cycle_entered = cycle
            self.standstill_s = 0.0
        if bits & FAULT_ENCODER_TIMEOUT and self.state == LifeState.DEGRADED:
            self._encoder_hold(abs(self.speed_lp_m_s))

    def _encoder_hold(self, speed_at_loss_m_s: float) -> None:
        """Cut the hold to the time the predicted speed's creep stays within its bound."""
        c = self.config
        if self._encoder_hold_set:
            return
        self._encoder_hold_set = True  # once, at the loss
        creep = c.encoder_creep_per_speed_1_s * speed_at_loss_m_s
        if creep * c.degraded_hold_s > c.encoder_creep_m_s:
            self.hold_s = c.encoder_creep_m_s / creep

    def request_stop(self, cycle: int) -> None:
        """An orderly stop (SIGTERM/SIGINT, end of run): SAFE without a fault bit."""
        self.trip(FAULT_NONE, cycle)

    def update(
        self,
        cycle: int,
        imu_age_s: float,
        encoder_age_s: float,
        imu_errors_total: int,
        drive_faults: int,
        meas: Measurements,
        pitch_rad: float,
        rider_ok: bool,
        cmd: Commands,
        speed_m_s: float = 0.0,
        rider_disabled: bool = False,
    ) -> LifeState:
        """Run the fault table for one cycle and return the state to act on.

        ``imu_age_s`` / ``encoder_age_s``: time since the newest valid IMU sample / encoder
        estimates of both axes (0 = new this cycle). ``imu_errors_total``: the IMU reader's
        running count of sensor errors (CRC, DLC, status, range; timing anomalies are not
        errors). ``drive_faults``: FAULT_DRIVE_ERROR and/or FAULT_HEARTBEAT_LOST as the drive
        clients report them. ``pitch_rad``, ``speed_m_s``: the estimates. ``rider_ok``: the
        rider command is fresh and valid; ``cmd`` is that command; ``rider_disabled``: a valid
        command with ENABLE = 0 (the rider's disable: SAFE at standstill, a ramp to it first).
        """
        if self.state == LifeState.INIT or self.latched:
            return self.state
        config = self.config
        # IMU errors: a leaky bucket, so sporadic errors are tolerated and a burst is not.
        new_errors = imu_errors_total - self._imu_errors_seen
        self._imu_errors_seen = imu_errors_total
        level = self.imu_error_level
        if new_errors > 0:
            level += new_errors
        else:
            level -= config.imu_error_leak_per_cycle
            if level < 0.0:
                level = 0.0
        self.imu_error_level = level
        if self.state == LifeState.ARMING:
            # On the stand: only the drives can fail; sensors are checked once released.
            if drive_faults:
                self.trip(drive_faults, cycle, to_fault=True)
            return self.state
        imu_lost = imu_age_s > config.imu_ride_through_s
        enc_lost = encoder_age_s > config.encoder_ride_through_s
        bits = drive_faults
        if imu_lost and enc_lost:
            bits |= FAULT_IMU_TIMEOUT | FAULT_ENCODER_TIMEOUT  # nothing left to balance on
        if not meas.all_finite() or not math.isfinite(pitch_rad):
            bits |= FAULT_NONFINITE_INPUT
        elif abs(pitch_rad) > self.fall_limit_rad:
            bits |= FAULT_FALL
        if bits:
            self.trip(bits, cycle)
            return self.state
        degrade = FAULT_NONE
        if imu_lost:
            degrade |= FAULT_IMU_TIMEOUT
        if enc_lost:
            degrade |= FAULT_ENCODER_TIMEOUT
        if level > config.imu_error_budget:
            degrade |= FAULT_IMU_ERRORS
        if degrade:
            self.degrade(degrade, cycle)
        if math.isfinite(speed_m_s):
            self.speed_lp_m_s += self._speed_alpha * (speed_m_s - self.speed_lp_m_s)
        if self.state == LifeState.DEGRADED:
            self._stop_and_hold(cycle, rider_disabled)
            return self.state
        self._rider(cycle, rider_ok, cmd, rider_disabled)
        return self.state

    @property
    def at_standstill(self) -> bool:
        """The speed command is 0 and the low-passed speed estimate below the threshold."""
        return (self.cmd_out.speed_cmd_m_s == 0.0
                and abs(self.speed_lp_m_s) < self.config.standstill_speed_m_s)

    def output_fault(self, cycle: int) -> None:
        """The control step produced a non-finite torque: FAULT."""
        self.trip(FAULT_NONFINITE_OUTPUT, cycle, to_fault=True)

    def _ramp_to_zero(self) -> None:
        out = self.cmd_out
        speed = out.speed_cmd_m_s
        step = self._ramp_step_m_s
        if speed > step:
            out.speed_cmd_m_s = speed - step
        elif speed < -step:
            out.speed_cmd_m_s = speed + step
        else:
            out.speed_cmd_m_s = 0.0

    def _stop_and_hold(self, cycle: int, rider_disabled: bool) -> None:
        """DEGRADED: ramp to 0, then hold upright until the rider disables or the hold ends."""
        self._ramp_to_zero()
        if not self.at_standstill:
            self.standstill_s = 0.0
            return
        self.standstill_s += self.period_s
        if rider_disabled or self.standstill_s >= self.hold_s:
            self.trip(FAULT_NONE, cycle)  # SAFE at standstill; the cause stays the sensor's

    def _rider(self, cycle: int, rider_ok: bool, cmd: Commands, rider_disabled: bool) -> None:
        out = self.cmd_out
        if rider_disabled:
            # The rider's disable: stop first (STOPPING, no fault bit), torque off at standstill.
            if self.state == LifeState.RUNNING:
                self.state = LifeState.STOPPING
                self.cycle_entered = cycle
            self._ramp_to_zero()
            if self.at_standstill:
                self.trip(FAULT_NONE, cycle)
            return
        if rider_ok and math.isfinite(cmd.speed_cmd_m_s) and math.isfinite(cmd.yaw_ref_rad):
            if self.state == LifeState.STOPPING:
                self.state = LifeState.RUNNING
                self.cycle_entered = cycle
            out.speed_cmd_m_s = cmd.speed_cmd_m_s
            out.yaw_ref_rad = cmd.yaw_ref_rad
            return
        if self.state == LifeState.RUNNING:
            self.state = LifeState.STOPPING
            self.cycle_entered = cycle
            self.fault |= FAULT_RIDER_LOST
        # Controlled stop: ramp the speed command to 0, hold the last yaw reference.
        self._ramp_to_zero()

"""The controller's life cycle and fault reactions (the fault table is in docs/safety.md).

``INIT → ARMING → RUNNING``; from RUNNING a lost rider command goes to ``STOPPING`` (keep
balancing, ramp the speed command to 0) and back when the rider returns; anything that makes
balancing impossible goes to ``SAFE`` (a sensor lost, a fall, a non-finite measurement, a stop
request) or ``FAULT`` (a drive error or lost heartbeat, IMU errors beyond the budget, a
non-finite control output, a failed bring-up). SAFE and FAULT latch: torque 0, axes IDLE, the
fault code on the bus, until the process restarts.

Real-time safe: :meth:`SafetyMonitor.update` allocates nothing and never raises on bad numbers.
The monitor does no I/O; the application acts on :attr:`SafetyMonitor.state`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

from firmware_py.signals import (
    FAULT_DRIVE_ERROR,
    FAULT_ENCODER_TIMEOUT,
    FAULT_FALL,
    FAULT_HEARTBEAT_LOST,
    FAULT_IMU_ERRORS,
    FAULT_IMU_TIMEOUT,
    FAULT_NONE,
    FAULT_NONFINITE_INPUT,
    FAULT_NONFINITE_OUTPUT,
    FAULT_RIDER_LOST,
    Commands,
    Measurements,
)


class LifeState(IntEnum):
    """The controller's life-cycle states; the numbers are the DBC's CTRL_STATUS.STATE table."""

    INIT = 0
    ARMING = 1
    RUNNING = 2
    SAFE = 3
    FAULT = 4
    STOPPING = 5


# Bits whose reaction is FAULT (the rest of the torque-off bits give SAFE).
_FAULT_STATE_BITS = (
    FAULT_IMU_ERRORS | FAULT_NONFINITE_OUTPUT | FAULT_DRIVE_ERROR | FAULT_HEARTBEAT_LOST
)


@dataclass(frozen=True)
class SafetyConfig:
    """Thresholds of the fault table; every field is checked on construction."""

    sensor_timeout_cycles: int = 3
    imu_error_budget: float = 5.0
    imu_error_leak_per_cycle: float = 0.1
    fall_limit_rad: float = math.radians(30.0)
    torque_limit_nm: float = 50.0
    stop_decel_m_s2: float = 0.5
    arming_timeout_s: float = 5.0

    def __post_init__(self) -> None:
        checks = (
            ("sensor_timeout_cycles", self.sensor_timeout_cycles >= 1),
            ("imu_error_budget", self.imu_error_budget >= 0.0),
            ("imu_error_leak_per_cycle", self.imu_error_leak_per_cycle >= 0.0),
            ("fall_limit_rad", 0.0 < self.fall_limit_rad < math.pi / 2),
            ("torque_limit_nm", 0.0 < self.torque_limit_nm < 1e4),
            ("stop_decel_m_s2", 0.0 < self.stop_decel_m_s2 < 100.0),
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
    rider's command while it is valid, a ramp to 0 (holding the last yaw reference) while it is
    not. :attr:`fault` accumulates every fault bit seen; :attr:`cause` is the first bit that
    took the torque away.
    """

    def __init__(self, config: SafetyConfig, period_s: float) -> None:
        if not (0.0 < period_s < 10.0):
            raise ValueError(f"period_s must be in (0, 10) s, got {period_s!r}")
        self.config = config
        self.period_s = float(period_s)
        self.state = LifeState.INIT
        self.fault = FAULT_NONE
        self.cause = FAULT_NONE
        self.cycle_entered = -1  # cycle at which the current state was entered
        self.cmd_out = Commands()
        self.imu_error_level = 0.0
        self._imu_errors_seen = 0
        self._arming_started_s = 0.0
        self._ramp_step_m_s = config.stop_decel_m_s2 * self.period_s

    @property
    def torque_allowed(self) -> bool:
        """True in RUNNING and STOPPING: the control step's torque may go to the drives."""
        return self.state == LifeState.RUNNING or self.state == LifeState.STOPPING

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
        self.cause = bits
        self.state = LifeState.FAULT if (to_fault or bits & _FAULT_STATE_BITS) else LifeState.SAFE
        self.cycle_entered = cycle

    def request_stop(self, cycle: int) -> None:
        """An orderly stop (SIGTERM/SIGINT, end of run): SAFE without a fault bit."""
        self.trip(FAULT_NONE, cycle)

    def update(
        self,
        cycle: int,
        imu_age_cycles: int,
        encoder_age_cycles: int,
        imu_errors_total: int,
        drive_faults: int,
        meas: Measurements,
        pitch_rad: float,
        rider_ok: bool,
        cmd: Commands,
    ) -> LifeState:
        """Run the fault table for one cycle and return the state to act on.

        ``imu_age_cycles`` / ``encoder_age_cycles``: cycles since the newest complete IMU sample /
        encoder estimates of both axes (0 = new this cycle). ``imu_errors_total``: the IMU
        reader's running count of rejected frames. ``drive_faults``: FAULT_DRIVE_ERROR and/or
        FAULT_HEARTBEAT_LOST as the drive clients report them. ``pitch_rad``: the estimator's
        pitch. ``rider_ok``: the rider command is fresh and valid; ``cmd`` is that command.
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
        bits = drive_faults
        if level > config.imu_error_budget:
            bits |= FAULT_IMU_ERRORS
        if imu_age_cycles >= config.sensor_timeout_cycles:
            bits |= FAULT_IMU_TIMEOUT
        if encoder_age_cycles >= config.sensor_timeout_cycles:
            bits |= FAULT_ENCODER_TIMEOUT
        if not meas.all_finite() or not math.isfinite(pitch_rad):
            bits |= FAULT_NONFINITE_INPUT
        elif abs(pitch_rad) > config.fall_limit_rad:
            bits |= FAULT_FALL
        if bits:
            self.trip(bits, cycle)
            return self.state
        self._rider(cycle, rider_ok, cmd)
        return self.state

    def output_fault(self, cycle: int) -> None:
        """The control step produced a non-finite torque: FAULT."""
        self.trip(FAULT_NONFINITE_OUTPUT, cycle, to_fault=True)

    def _rider(self, cycle: int, rider_ok: bool, cmd: Commands) -> None:
        out = self.cmd_out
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
        speed = out.speed_cmd_m_s
        step = self._ramp_step_m_s
        if speed > step:
            out.speed_cmd_m_s = speed - step
        elif speed < -step:
            out.speed_cmd_m_s = speed + step
        else:
            out.speed_cmd_m_s = 0.0

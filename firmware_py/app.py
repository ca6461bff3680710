"""The controller firmware: bus adapters + safety + control step, driven by the fixed-step loop.

One cycle (``ControllerApp.on_cycle``), real-time safe (nothing of ours allocated per cycle), in
ros2_control's three steps: ``read`` (firmware_py/hw.py: the newest sample of each source,
its age, the drives' watchdogs), ``update`` (here: safety, predictor, control step) and
``write`` (here, through hw.py: torques, status, acknowledgements):

1. read: both drive clients ``poll`` (bring-up, heartbeat watchdog);
2. ARMING: both axes confirmed in closed loop → RUNNING in this same cycle;
3. the safety monitor runs the fault table (sample ages, IMU rejections, drive faults, NaN,
   fall) and gives the command to use (the rider's, or a ramp to 0 when it is lost);
4. RUNNING/STOPPING: the control step → wheel torques → final clamp → Set_Input_Torque ×2;
5. entering SAFE/FAULT: torque 0 and IDLE to both axes, CTRL_STATUS at once;
6. CTRL_STATUS at its rate; one row of the controller trace.
7. sync trigger only: a cycle that did not send the control law's torque pair, and the first
   one that did, end with CTRL_STATUS (CYCLE_CNT = the cycle): the lockstep emulator's
   acknowledgement that its sample has been used (frames after it belong to the next sample).

Triggers: ``timer`` starts a cycle when the IMU's sample is complete (TX1-TX3 of one MSG_CNT;
the encoders' newest estimates are used as they are), the timer being the deadline (no sample
by then: a predicted cycle); ``sync`` (lockstep) runs one
cycle per SIM_SYNC marker, whatever frames of that sample arrived (before the first marker:
per complete sample), and a missing marker for ``sync_timeout_s`` of wall time means the
emulator is gone (SAFE).

Time: with the ``timer`` trigger the adapters see ``time.monotonic``; with ``sync`` (lockstep,
the emulator is the clock) they see the sample clock ``cycles × period``, so heartbeat and rider
timeouts are in simulated time and a lockstep run is deterministic.
"""

from __future__ import annotations

import logging
import math
import sys
import time
from typing import Any

import can
import numpy as np

from etwrv_can.frameio import FrameIO
from etwrv_can.ids import LifeState
from firmware_py.app_config import TRACE_COLUMNS, AppConfig, fill_trace_row
from firmware_py.app_stats import app_stats
from firmware_py.fixed.select import make_control_step, make_predictor
from firmware_py.flush import GIL_SWITCH_INTERVAL_S, Flusher
from firmware_py.hw import ControllerHardware
from firmware_py.loop import TRIGGER_SYNC, TRIGGER_TIMER, FixedStepLoop
from firmware_py.safety import SafetyMonitor, saturate_torque_nm
from firmware_py.signals import (
    FAULT_FALL,
    FAULT_IMPLAUSIBLE,
    FAULT_INTERNAL,
    FAULT_NONE,
    FAULT_NONFINITE_INPUT,
    FAULT_NONFINITE_OUTPUT,
    FAULT_PREDICTED,
    TorqueOutput,
)
from firmware_py.tiltback import TiltBack

__all__ = ["TRACE_COLUMNS", "AppConfig", "ControllerApp"]

LOG = logging.getLogger(__name__)

_TRACE_CHUNK = 30_000  # rows per block (60 s at 500 Hz); a new block is the only allocation
# Timer trigger: the step's dt is the measured time since the last cycle, clamped to
# [_DT_MIN_PERIODS, _DT_MAX_PERIODS] periods (a 50 ms stall integrates 50 ms, not 2 ms).
_DT_MIN_PERIODS = 0.25
_DT_MAX_PERIODS = 50.0


class ControllerApp:
    """The wired-up firmware; ``run()`` blocks until stopped and returns the exit code."""

    def __init__(self, bus: FrameIO, config: AppConfig) -> None:
        self.bus = bus
        self.config = config
        self.period_s = 1.0 / config.rate_hz
        self.sync = config.trigger == TRIGGER_SYNC
        self.hw = hw = ControllerHardware(bus, config)
        # The hardware side's objects, by the names the tests and the stats read.
        self.meas, self.rider_cmd = hw.meas, hw.rider_cmd
        self.left, self.right, self.imu, self.rider = hw.left, hw.right, hw.imu, hw.rider
        self.out = TorqueOutput()
        # The IMU's period is the control period (hw.py reads it so): one sample, one pull.
        self.step = make_control_step(config.control, config.controller, config.backend,
                                      self.period_s)
        self.safety = SafetyMonitor(config.safety, self.period_s,
                                    config.control.fall_limit_rad)
        self.torque_limit_nm = config.control.torque_limit_nm  # the owner (AppConfig)
        self._status_every = max(1, round(config.rate_hz / config.status_rate_hz))
        self.loop = FixedStepLoop(
            recv=hw.recv, on_frame=self.on_frame, on_cycle=self.on_cycle,
            period_s=self.period_s, trigger=config.trigger, sample_ready=self.sample_ready,
            sync_timeout_s=config.sync_timeout_s, on_wait=self.announce,
            sample_triggered=config.trigger == TRIGGER_TIMER and config.sample_triggered,
        )
        self.predictor = make_predictor(config.control, self.period_s, config.backend)
        self.tiltback = TiltBack(config.tiltback, config.control.speed_cmd_limit_m_s,
                                 2.0 * self.torque_limit_nm)
        self._last_cycle_mono_s = math.nan
        self.predicted_cycles = 0
        self._agreement_seen = 0
        self.last_sample_cycle = -1
        self._virtual_s = 0.0
        # Lockstep: SIM_SYNC markers (one cycle per marker once the first one is heard).
        self.sync_markers = 0
        self._sync_used = 0
        self.sync_lost = False
        # The update step's result: the limited torque pair to write, when the law gave one.
        self._torque_left_nm = 0.0
        self._torque_right_nm = 0.0
        # Outcome.
        self.shutdown_done = False
        self._law_acked = False  # sync: the first cycle with the law's torques was acknowledged
        self.latched_cycle = -1
        self._latched_mono_s = math.inf
        self._start_mono_s = 0.0
        self.stop_requested = False
        # Status bits of the cycles since the last CTRL_STATUS (predicted, timing anomaly,
        # implausible, ...): OR-ed per cycle, cleared when sent, so that a one-cycle event is on
        # the bus even though CTRL_STATUS goes out every 5th cycle.
        self.status_bits = FAULT_NONE
        # Trace and latency (preallocated blocks).
        self._blocks: list[np.ndarray] = [np.zeros((_TRACE_CHUNK, len(TRACE_COLUMNS)))]
        self._row = 0

    @property
    def rx_errors(self) -> int:
        """Exceptions from bus.recv (counted; the loop goes on)."""
        return self.hw.rx_errors

    @property
    def tx_errors(self) -> int:
        """CTRL_STATUS sends refused by the bus."""
        return self.hw.tx_errors

    def implausible_total(self) -> int:
        """Measurements dropped by a plausibility check, all sources (real-time safe)."""
        return self.hw.implausible_total() + self.predictor.agreement.total

    def _now(self, mono_s: float) -> float:
        return self._virtual_s if self.sync else mono_s

    # ------------------------------------------------------------------ trigger
    def on_frame(self, msg: can.Message, mono_s: float) -> None:
        """Dispatch one received frame to its adapter (real-time safe)."""
        if self.hw.on_frame(msg, mono_s, self._now(mono_s)) and self.sync:
            self.sync_markers += 1
            if self.sync_markers == 1 and self.loop.stats.cycles:
                # The first marker closes the sample whose cycle already ran when it was
                # complete (before markers were known): used, not a second cycle.
                self._sync_used = 1

    def sample_ready(self) -> bool:
        """Time for a cycle: with the sync trigger once SIM_SYNC is heard, a marker not yet
        used (whatever frames of that sample arrived); otherwise a complete IMU sample newer
        than the last cycle's (the encoders do not hold the cycle back)."""
        if self.sync_markers:
            return self.sync_markers != self._sync_used
        return self.hw.sample_complete()

    def _cycle_dt(self, mono_s: float, cycle: int) -> float:
        """The step's dt; lockstep: the marker bookkeeping and the sample clock."""
        if self.sync:
            # A cycle without its marker (or sample) is the loop's sync timeout: the emulator
            # is gone (wall time), not a sensor gap.
            self.sync_lost = not self.sample_ready()
            self._sync_used = self.sync_markers
            self._virtual_s = (cycle + 1) * self.period_s
            dt = self.period_s
        else:
            last = self._last_cycle_mono_s
            dt = self.period_s if last != last else mono_s - last
            lo = _DT_MIN_PERIODS * self.period_s
            hi = _DT_MAX_PERIODS * self.period_s
            dt = lo if dt < lo else (hi if dt > hi else dt)
        self._last_cycle_mono_s = mono_s
        return dt

    # ------------------------------------------------------------------ one cycle
    def on_cycle(self, mono_s: float, cycle: int) -> None:
        """One control cycle: read, update, write (see the module docstring)."""
        dt = self._cycle_dt(mono_s, cycle)
        now = self._now(mono_s)
        hw = self.hw
        lost = self.sync and self.sync_lost
        hw.read(now, cycle, lost)
        if hw.imu_new and not lost:  # a lost cycle's partial sample is not used
            self.last_sample_cycle = cycle
        law_torques = self.update(now, dt, cycle)
        self.write(now, mono_s, cycle, law_torques)
        if self.config.record_trace:
            self._record(mono_s, cycle)
        if self._should_exit(mono_s):
            self.loop.request_stop()

    def update(self, now: float, dt: float, cycle: int) -> bool:
        """The update step: life state, safety, tilt-back, predictor, control law. True when
        the law's torque pair (limited, in ``_torque_*_nm``) is to be written; sets
        ``status_bits``. No I/O of its own (the drive clients' bring-up is the read step's)."""
        hw, safety = self.hw, self.safety
        left, right, imu_new = hw.left, hw.right, hw.imu_new
        if self.stop_requested and not safety.latched:
            safety.request_stop(cycle)
        state = safety.state
        if state == LifeState.INIT:
            safety.begin_arming(now, cycle)
        elif state == LifeState.ARMING:
            if imu_new:
                self.step.observe(self.meas, dt)  # on the stand: estimator only
            safety.check_arming(now, cycle)
            if left.running and right.running:
                safety.armed(cycle)
                hw.restart_ages(now)
                step = self.step
                self.predictor.start(step.pitch_rad, step.pitch_rate_rad_s, step.speed_m_s)
        imu_age = hw.imu_age_s
        drive_faults = left.fault_bits | right.fault_bits
        rider = self.rider
        rider_fresh = now - rider.stamp_s <= rider.timeout_s
        safety.update(cycle, imu_age, hw.enc_age_s, hw.imu.errors_total, drive_faults,
                      self.meas, self.step.pitch_rad, rider.enable and rider_fresh,
                      self.rider_cmd, self.step.speed_m_s, rider_fresh and not rider.enable)
        out = self.out
        law_torques = False
        status = hw.diag_bits
        agreement = self.predictor.agreement.total  # the wheel/IMU check drops samples too
        if agreement != self._agreement_seen:
            self._agreement_seen = agreement
            status |= FAULT_IMPLAUSIBLE
        if safety.torque_allowed:
            if self.tiltback.update(self.step.torque_pitch_nm, self.step.speed_m_s, dt):
                self.tiltback.apply(safety.cmd_out)  # CTRL_STATUS.TILTBACK tells the rider
            predictor = self.predictor
            imu_lost = imu_age > self.config.safety.imu_ride_through_s
            left_new, right_new = hw.left_new, hw.right_new
            if predictor.fill(self.meas, imu_new, left_new, right_new, dt, imu_lost,
                              hw.imu.sample_age_s, hw.imu.pitch_rate_held):
                self.predicted_cycles += 1
                status |= FAULT_PREDICTED
            # Superseded IMU samples pull the tilt filter only beside both encoders: their pull
            # restores the cancellation of the accelerometer's error against the measured
            # wheel acceleration; without it (the encoders lost: the model's acceleration in
            # the correction) the extra pull raised the held speed (docs/safety.md). Only
            # when the cycle's IMU sample and both wheels passed the agreement check.
            superseded = (hw.imu.superseded if predictor.imu_used and predictor.encoders_used
                          else None)
            self.step.update(self.meas, safety.cmd_out, dt, out, imu_new, superseded)
            fault = out.fault
            tl = out.torque_left_nm
            tr = out.torque_right_nm
            applied = 0.0
            if fault & FAULT_NONFINITE_OUTPUT or not (math.isfinite(tl) and math.isfinite(tr)):
                safety.output_fault(cycle)
            elif fault & (FAULT_FALL | FAULT_NONFINITE_INPUT):
                safety.trip(fault & (FAULT_FALL | FAULT_NONFINITE_INPUT), cycle)
            else:
                tl = self._torque_left_nm = saturate_torque_nm(tl, self.torque_limit_nm)
                tr = self._torque_right_nm = saturate_torque_nm(tr, self.torque_limit_nm)
                applied = tl + tr
                law_torques = True
            step = self.step
            predictor.learn(applied, step.pitch_rad, step.pitch_rate_rad_s, step.speed_m_s,
                            imu_new, left_new and right_new, dt)
        else:
            out.torque_left_nm = 0.0
            out.torque_right_nm = 0.0
        self.status_bits |= status  # held until CTRL_STATUS carries them (100 Hz, not every cycle)
        return law_torques

    def write(self, now: float, mono_s: float, cycle: int, law_torques: bool) -> None:
        """The write step: the law's torques, the safe state's torque 0 and IDLE, CTRL_STATUS
        at its rate and as the lockstep acknowledgement (module docstring, 7.)."""
        if law_torques:
            self.hw.write_torques(self._torque_left_nm, self._torque_right_nm)
        if self.safety.latched and not self.shutdown_done:
            self._enter_safe(now, mono_s, cycle)  # ends with CTRL_STATUS
        elif cycle % self._status_every == 0:
            self.send_status(cycle)
        elif self.sync and not (law_torques and self._law_acked):
            self.send_status(cycle)  # the lockstep acknowledgement
        if law_torques:
            self._law_acked = True

    def _enter_safe(self, now: float, mono_s: float, cycle: int) -> None:
        self.hw.shutdown(now)
        self.shutdown_done = True
        self.latched_cycle = cycle
        self._latched_mono_s = mono_s
        self.send_status(cycle)
        LOG.log(  # an orderly stop (no cause) is news, not a warning; a fault is
            logging.WARNING if self.safety.cause else logging.INFO,
            "%s at cycle %d: cause 0x%03x, faults 0x%03x; torque 0 and IDLE sent",
            self.safety.state.name, cycle, self.safety.cause, self.safety.fault,
        )

    def _should_exit(self, mono_s: float) -> bool:
        cfg = self.config
        if cfg.exit_on_safe and self.shutdown_done:
            return mono_s - self._latched_mono_s >= cfg.exit_grace_s
        if self.stop_requested and self.shutdown_done:
            return True
        return cfg.max_runtime_s is not None and mono_s - self._start_mono_s >= cfg.max_runtime_s

    def announce(self, mono_s: float) -> None:
        """Sync trigger, before the first sample: CTRL_STATUS (INIT, cycle 0) says the
        controller is on the bus and listening; a lockstep emulator starts its clock on it."""
        self.send_status(0)

    def send_status(self, cycle: int) -> None:
        """Send CTRL_STATUS (state, faults, counters, estimates); never raises."""
        self.hw.write_status(
            int(self.safety.state), self.safety.fault | self.out.fault | self.status_bits, cycle,
            min(self.loop.stats.overruns, 255), self.step.pitch_rad, self.step.speed_m_s,
            self.tiltback.active,
        )
        self.status_bits = FAULT_NONE  # sent: a one-cycle event is on the bus once

    def _record(self, mono_s: float, cycle: int) -> None:
        block = self._blocks[-1]
        i = self._row
        if i == block.shape[0]:
            block = np.zeros((_TRACE_CHUNK, len(TRACE_COLUMNS)))
            self._blocks.append(block)
            i = self._row = 0
        latency = math.nan
        age = math.nan  # the IMU sample of this cycle: arrival - measurement (imu_reader.py)
        if self.hw.imu_cycle == cycle:
            age = self.hw.imu.sample_age_s
            if self.safety.torque_allowed:
                latency = time.monotonic() - self.hw.sample_mono_s
        step, out = self.step, self.out
        fill_trace_row(block[i], mono_s, cycle, int(self.safety.state), step.pitch_rad,
                       step.speed_m_s, step.yaw_rad, self.safety.fault | out.fault,
                       out.torque_left_nm, out.torque_right_nm, latency, age)
        self._row = i + 1

    # ------------------------------------------------------------------ run and results
    def trace(self) -> np.ndarray:
        """The recorded rows (not real-time safe)."""
        full = self._blocks[:-1]
        return np.vstack([*full, self._blocks[-1][: self._row]])

    def request_stop(self) -> None:
        """Orderly stop from a signal handler: SAFE, torque 0, IDLE, then the loop returns."""
        self.stop_requested = True
        if self.safety.state in (LifeState.INIT, LifeState.ARMING):
            self.loop.request_stop()
        elif self.sync:
            self.loop.request_cycle()  # SAFE now, not after the sync timeout

    def run(self) -> int:
        """Run until stopped; return 0 (orderly) or 3 (ended by a fault)."""
        self._start_mono_s = time.monotonic()
        cfg = self.config
        flusher = None
        switch_interval_s = sys.getswitchinterval()
        if cfg.stats_path is not None or cfg.trace_path is not None:
            flusher = Flusher(self, cfg.stats_path, cfg.trace_path, cfg.flush_interval_s)
            flusher.start()
            sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)  # the cycle waits that long at most
        try:
            self.loop.run()
        except Exception:
            # The controller itself failed: say so on the bus (FAULT, INTERNAL) and in the log.
            LOG.exception("controller failed at cycle %d; torque 0 and IDLE follow",
                          self.loop.stats.cycles)
            self.safety.trip(FAULT_INTERNAL, self.loop.stats.cycles, to_fault=True)
        finally:
            if not self.shutdown_done:
                now = self._now(time.monotonic())
                self.safety.request_stop(self.loop.stats.cycles)
                self._enter_safe(now, time.monotonic(), self.loop.stats.cycles)
            sys.setswitchinterval(switch_interval_s)
            if flusher is not None:
                flusher.stop()
        return 0 if self.safety.cause == 0 else 3

    def stats(self) -> dict[str, Any]:
        """Counters and latencies for the stats file (not real-time safe)."""
        return app_stats(self)

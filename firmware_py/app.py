"""The controller firmware: bus adapters + safety + control step, driven by the fixed-step loop.

One cycle (``ControllerApp.on_cycle``), real-time safe (nothing of ours allocated per cycle):

1. both drive clients ``poll`` (bring-up, heartbeat watchdog);
2. ARMING: both axes confirmed in closed loop → RUNNING in this same cycle;
3. the safety monitor runs the fault table (sample ages, IMU rejections, drive faults, NaN,
   fall) and gives the command to use (the rider's, or a ramp to 0 when it is lost);
4. RUNNING/STOPPING: the control step → wheel torques → final clamp → Set_Input_Torque ×2;
5. entering SAFE/FAULT: torque 0 and IDLE to both axes, CTRL_STATUS at once;
6. CTRL_STATUS at its rate; one row of the controller trace.
7. sync trigger only: a cycle that did not send the control law's torque pair, and the first
   one that did, end with CTRL_STATUS (CYCLE_CNT = the cycle): the lockstep emulator's
   acknowledgement that its sample has been used (frames after it belong to the next sample).

Triggers: ``timer`` starts a cycle when the complete sample (IMU and both encoders) arrives, the
timer being the deadline (no sample by then: a predicted cycle); ``sync`` (lockstep) runs one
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
import time
from typing import Any

import can
import numpy as np

from etwrv_can.codec import Codec
from etwrv_can.link import IMU_IDS, RIDER_CMD_ID, SIM_SYNC_ID
from firmware_py.app_config import TRACE_COLUMNS, AppConfig
from firmware_py.app_stats import app_stats
from firmware_py.fixed.select import make_control_step
from firmware_py.flush import Flusher
from firmware_py.imu_reader import ImuReader
from firmware_py.loop import TRIGGER_SYNC, TRIGGER_TIMER, FixedStepLoop
from firmware_py.odrive_client import OdriveClient, OdriveClientConfig
from firmware_py.predictor import SamplePredictor
from firmware_py.rider_reader import RiderReader
from firmware_py.safety import LifeState, SafetyMonitor, saturate_torque_nm
from firmware_py.signals import (
    FAULT_FALL,
    FAULT_IMPLAUSIBLE,
    FAULT_INTERNAL,
    FAULT_NONE,
    FAULT_NONFINITE_INPUT,
    FAULT_NONFINITE_OUTPUT,
    FAULT_PREDICTED,
    FAULT_RX_ERROR,
    FAULT_TIMING,
    Commands,
    Measurements,
    TorqueOutput,
)
from firmware_py.status_tx import StatusTx
from firmware_py.tiltback import TiltBack

LOG = logging.getLogger(__name__)

_TRACE_CHUNK = 30_000  # rows per block (60 s at 500 Hz); a new block is the only allocation
# Timer trigger: the step's dt is the measured time since the last cycle, clamped to
# [_DT_MIN_PERIODS, _DT_MAX_PERIODS] periods (a 50 ms stall integrates 50 ms, not 2 ms).
_DT_MIN_PERIODS = 0.25
_DT_MAX_PERIODS = 50.0


class ControllerApp:
    """The wired-up firmware; ``run()`` blocks until stopped and returns the exit code."""

    def __init__(self, bus: can.BusABC, config: AppConfig) -> None:
        self.bus = bus
        self.config = config
        self.period_s = 1.0 / config.rate_hz
        self.sync = config.trigger == TRIGGER_SYNC
        codec = Codec()
        self.meas = Measurements()
        self.rider_cmd = Commands()
        self.out = TorqueOutput()
        send = bus.send
        self.left = OdriveClient(codec, OdriveClientConfig(
            node_id=config.left_node, side="left", direction=config.left_direction,
            velocity_limit_turns_s=config.vel_limit_turns_s), self.meas, send)
        self.right = OdriveClient(codec, OdriveClientConfig(
            node_id=config.right_node, side="right", direction=config.right_direction,
            velocity_limit_turns_s=config.vel_limit_turns_s), self.meas, send)
        self.imu = ImuReader(codec, self.meas, sample_period_s=self.period_s,  # sample-triggered
                             max_age_s=config.safety.imu_ride_through_s)
        self.rider = RiderReader(codec, self.rider_cmd)
        self.step = make_control_step(config.control, config.controller, config.backend)
        self.safety = SafetyMonitor(config.safety, self.period_s)
        self.torque_limit_nm = min(config.safety.torque_limit_nm, config.control.torque_limit_nm)
        self._status = StatusTx(codec)
        self._status_every = max(1, round(config.rate_hz / config.status_rate_hz))
        self.rx_errors = 0  # exceptions from bus.recv (counted; the loop goes on)
        self._rx_errors_seen = 0
        self._rx_log_s = -math.inf
        self._implausible_seen = 0
        self.loop = FixedStepLoop(
            recv=self._recv, on_frame=self.on_frame, on_cycle=self.on_cycle,
            period_s=self.period_s, trigger=config.trigger, sample_ready=self.sample_ready,
            sync_timeout_s=config.sync_timeout_s, on_wait=self.announce,
            sample_triggered=config.trigger == TRIGGER_TIMER and config.sample_triggered,
        )
        self.predictor = SamplePredictor(config.control, self.period_s)
        self.tiltback = TiltBack(config.tiltback, config.control.speed_cmd_limit_m_s,
                                 2.0 * self.torque_limit_nm)
        # Sample bookkeeping (sequence numbers seen, time of the newest valid sample).
        self._imu_seen = 0
        self._enc_seen_l = 0
        self._enc_seen_r = 0
        self._imu_cycle = 0
        self._imu_time_s = 0.0
        self._enc_time_l_s = 0.0
        self._enc_time_r_s = 0.0
        self._last_cycle_mono_s = math.nan
        self._timing_seen = 0
        self.predicted_cycles = 0
        self.last_sample_cycle = -1
        self._sample_mono_s = math.nan
        self._virtual_s = 0.0
        # Lockstep: SIM_SYNC markers (one cycle per marker once the first one is heard).
        self.sync_markers = 0
        self._sync_used = 0
        self.sync_lost = False
        # Outcome.
        self.shutdown_done = False
        self._law_acked = False  # sync: the first cycle with the law's torques was acknowledged
        self.latched_cycle = -1
        self._latched_mono_s = math.inf
        self._start_mono_s = 0.0
        self.stop_requested = False
        self.tx_errors = 0
        self.status_bits = FAULT_NONE  # per-cycle status bits (predicted, timing anomaly)
        # Trace and latency (preallocated blocks).
        self._blocks: list[np.ndarray] = [np.zeros((_TRACE_CHUNK, len(TRACE_COLUMNS)))]
        self._row = 0

    # ------------------------------------------------------------------ receive
    def _recv(self, timeout_s: float) -> can.Message | None:
        """``bus.recv`` that never raises: an interface exception (e.g. a malformed datagram)
        is counted in ``rx_errors``, logged at most once a second, and the loop goes on."""
        try:
            return self.bus.recv(timeout_s)
        except Exception as exc:  # the interface's own failure, whatever its type
            self.rx_errors += 1
            now = time.monotonic()
            if now - self._rx_log_s >= 1.0:
                self._rx_log_s = now
                LOG.warning("receive failed (%d so far), going on: %s: %s", self.rx_errors,
                            exc.__class__.__name__, exc)
            return None

    def implausible_total(self) -> int:
        """Measurements dropped by a plausibility check, all sources (real-time safe)."""
        left, right = self.left, self.right
        return (self.imu.implausible + left.implausible + right.implausible
                + left.rx_nonfinite + right.rx_nonfinite + left.hb_implausible
                + right.hb_implausible + self.predictor.agreement.total)

    def _now(self, mono_s: float) -> float:
        return self._virtual_s if self.sync else mono_s

    def on_frame(self, msg: can.Message, mono_s: float) -> None:
        """Dispatch one received frame to its adapter (real-time safe)."""
        aid = msg.arbitration_id
        now = self._now(mono_s)
        if aid in IMU_IDS:
            self.imu.on_frame(msg, now)
            if self.imu.sample_seq != self._imu_seen:
                self._sample_mono_s = mono_s
        elif aid == RIDER_CMD_ID:
            self.rider.on_frame(msg, now)
        elif aid == SIM_SYNC_ID:
            if self.sync and not msg.is_remote_frame:
                self.sync_markers += 1
                if self.sync_markers == 1 and self.loop.stats.cycles:
                    # The first marker closes the sample whose cycle already ran when it was
                    # complete (before markers were known): used, not a second cycle.
                    self._sync_used = 1
        elif not self.left.on_frame(msg, now):
            self.right.on_frame(msg, now)

    def sample_ready(self) -> bool:
        """Time for a cycle: with the sync trigger once SIM_SYNC is heard, a marker not yet
        used (whatever frames of that sample arrived); otherwise a complete sensor sample (IMU
        and both encoders) newer than the last cycle's."""
        if self.sync_markers:
            return self.sync_markers != self._sync_used
        return (
            self.imu.sample_seq != self._imu_seen
            and self.left.encoder_seq != self._enc_seen_l
            and self.right.encoder_seq != self._enc_seen_r
        )

    # ------------------------------------------------------------------ one cycle
    def on_cycle(self, mono_s: float, cycle: int) -> None:
        """One control cycle (see the module docstring)."""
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
        now = self._now(mono_s)
        left, right, safety, imu = self.left, self.right, self.safety, self.imu
        # New samples this cycle, and the time of the newest of each source.
        imu_new = imu.sample_seq != self._imu_seen
        left_new = left.encoder_seq != self._enc_seen_l
        right_new = right.encoder_seq != self._enc_seen_r
        if imu_new:
            self._imu_seen = imu.sample_seq
            self._imu_cycle = cycle
            self._imu_time_s = now
            self.last_sample_cycle = cycle
        if left_new:
            self._enc_seen_l = left.encoder_seq
            self._enc_time_l_s = now
        if right_new:
            self._enc_seen_r = right.encoder_seq
            self._enc_time_r_s = now
        imu_age = now - self._imu_time_s + imu.sample_age_s  # a late sample's age counts
        enc_age = now - min(self._enc_time_l_s, self._enc_time_r_s)
        if self.sync and self.sync_lost:
            imu_age = enc_age = math.inf
        left.poll(now)
        right.poll(now)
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
                self._imu_time_s = self._enc_time_l_s = self._enc_time_r_s = now
                imu_age = enc_age = 0.0
                step = self.step
                self.predictor.start(step.pitch_rad, step.pitch_rate_rad_s, step.speed_m_s)
        drive_faults = left.fault_bits | right.fault_bits
        rider = self.rider
        rider_fresh = now - rider.stamp_s <= rider.timeout_s
        safety.update(cycle, imu_age, enc_age, imu.errors_total, drive_faults, self.meas,
                      self.step.pitch_rad, rider.enable and rider_fresh, self.rider_cmd,
                      self.step.speed_m_s, rider_fresh and not rider.enable)
        out = self.out
        law_torques = False
        status = FAULT_NONE
        timing = imu.timing_total
        if timing != self._timing_seen:
            self._timing_seen = timing
            status |= FAULT_TIMING
        implausible = self.implausible_total()
        if implausible != self._implausible_seen:
            self._implausible_seen = implausible
            status |= FAULT_IMPLAUSIBLE
        if self.rx_errors != self._rx_errors_seen:
            self._rx_errors_seen = self.rx_errors
            status |= FAULT_RX_ERROR
        if safety.torque_allowed:
            if self.tiltback.update(self.step.torque_pitch_nm, self.step.speed_m_s, dt):
                self.tiltback.apply(safety.cmd_out)  # CTRL_STATUS.TILTBACK tells the rider
            predictor = self.predictor
            imu_lost = imu_age > self.config.safety.imu_ride_through_s
            if predictor.fill(self.meas, imu_new, left_new, right_new, dt, imu_lost,
                              imu.sample_age_s):
                self.predicted_cycles += 1
                status |= FAULT_PREDICTED
            self.step.update(self.meas, safety.cmd_out, dt, out, imu_new)
            fault = out.fault
            tl = out.torque_left_nm
            tr = out.torque_right_nm
            applied = 0.0
            if fault & FAULT_NONFINITE_OUTPUT or not (math.isfinite(tl) and math.isfinite(tr)):
                safety.output_fault(cycle)
            elif fault & (FAULT_FALL | FAULT_NONFINITE_INPUT):
                safety.trip(fault & (FAULT_FALL | FAULT_NONFINITE_INPUT), cycle)
            else:
                tl = saturate_torque_nm(tl, self.torque_limit_nm)
                tr = saturate_torque_nm(tr, self.torque_limit_nm)
                left.set_torque(tl)
                right.set_torque(tr)
                applied = tl + tr
                law_torques = True
            step = self.step
            predictor.learn(applied, step.pitch_rad, step.pitch_rate_rad_s, step.speed_m_s,
                            imu_new, left_new and right_new, dt)
        else:
            out.torque_left_nm = 0.0
            out.torque_right_nm = 0.0
        self.status_bits = status
        if safety.latched and not self.shutdown_done:
            self._enter_safe(now, mono_s, cycle)  # ends with CTRL_STATUS
        elif cycle % self._status_every == 0:
            self.send_status(cycle)
        elif self.sync and not (law_torques and self._law_acked):
            self.send_status(cycle)  # the lockstep acknowledgement (module docstring, 7.)
        if law_torques:
            self._law_acked = True
        if self.config.record_trace:
            self._record(mono_s, cycle)
        if self._should_exit(mono_s):
            self.loop.request_stop()

    def _enter_safe(self, now: float, mono_s: float, cycle: int) -> None:
        self.left.shutdown(now)
        self.right.shutdown(now)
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
        msg = self._status.encode(
            int(self.safety.state), self.safety.fault | self.out.fault | self.status_bits, cycle,
            min(self.loop.stats.overruns, 255), self.step.pitch_rad, self.step.speed_m_s,
            self.tiltback.active,
        )
        try:
            self.bus.send(msg)
        except can.CanError:
            self.tx_errors += 1

    def _record(self, mono_s: float, cycle: int) -> None:
        block = self._blocks[-1]
        i = self._row
        if i == block.shape[0]:
            block = np.zeros((_TRACE_CHUNK, len(TRACE_COLUMNS)))
            self._blocks.append(block)
            i = self._row = 0
        latency = math.nan
        if self.safety.torque_allowed and self._imu_cycle == cycle:
            latency = time.monotonic() - self._sample_mono_s
        row = block[i]
        row[0] = mono_s
        row[1] = cycle
        row[2] = int(self.safety.state)
        row[3] = self.step.pitch_rad
        row[4] = self.step.speed_m_s
        row[5] = self.step.yaw_rad
        row[6] = self.safety.fault | self.out.fault
        row[7] = self.out.torque_left_nm
        row[8] = self.out.torque_right_nm
        row[9] = latency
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

    def run(self) -> int:
        """Run until stopped; return 0 (orderly) or 3 (ended by a fault)."""
        self._start_mono_s = time.monotonic()
        cfg = self.config
        flusher = None
        if cfg.stats_path is not None or cfg.trace_path is not None:
            flusher = Flusher(self, cfg.stats_path, cfg.trace_path, cfg.flush_interval_s)
            flusher.start()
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
            if flusher is not None:
                flusher.stop()
        return 0 if self.safety.cause == 0 else 3

    def stats(self) -> dict[str, Any]:
        """Counters and latencies for the stats file (not real-time safe)."""
        return app_stats(self)

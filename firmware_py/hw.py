"""The controller's hardware side, as ros2_control's hardware interface: ``read`` turns received
frames into Measurements (IMU, encoders, rider, drive watchdogs) and ``write`` turns torques and
the status into frames. The app (firmware_py/app.py) does the update step between the two.

Real-time safe after construction: every method below but ``__init__`` creates nothing of
ours per call (tests/test_allocation.py). Frames go through a ``FrameIO`` (send/recv only), so
a ``can.BusABC``, a virtual bus or a test's fake all fit.

Receive: ``on_frame`` dispatches each frame to its reader/client as it arrives (the loop calls
it); ``read`` then takes, once per cycle, which sources have a new sample, the age of the
newest of each (IMU, the older of the two encoders), the drives' heartbeat watchdogs and
bring-up (``OdriveClient.poll``), and the cycle's diagnostic status bits (a timing anomaly, an
implausible measurement dropped, a receive error: each set once per new event).
"""

from __future__ import annotations

import logging
import math
import time

import can

from etwrv_can.codec import Codec
from etwrv_can.frameio import FrameIO
from etwrv_can.ids import IMU_IDS, RIDER_CMD_ID, SIM_SYNC_ID
from firmware_py.app_config import AppConfig
from firmware_py.imu_reader import ImuReader
from firmware_py.loop import Trigger
from firmware_py.odrive_client import OdriveClient, OdriveClientConfig
from firmware_py.rider_reader import RiderReader
from firmware_py.signals import (
    FAULT_IMPLAUSIBLE,
    FAULT_NONE,
    FAULT_RX_ERROR,
    FAULT_TIMING,
    Commands,
    Measurements,
)
from firmware_py.status_tx import StatusTx

LOG = logging.getLogger(__name__)


class ControllerHardware:
    """The protocol ends of the controller (two ODrive axes, the IMU, the rider, the status)."""

    def __init__(self, io: FrameIO, config: AppConfig) -> None:
        self.io = io
        codec = Codec()
        self.meas = Measurements()
        self.rider_cmd = Commands()
        send = io.send
        self.left = OdriveClient(codec, OdriveClientConfig(
            node_id=config.left_node, side="left", direction=config.left_direction,
            velocity_limit_turns_s=config.vel_limit_turns_s), self.meas, send)
        self.right = OdriveClient(codec, OdriveClientConfig(
            node_id=config.right_node, side="right", direction=config.right_direction,
            velocity_limit_turns_s=config.vel_limit_turns_s), self.meas, send)
        # Kernel receive stamps as arrivals on the real-time clock only (lockstep's clock is
        # the sample clock: a wall-clock lag means nothing there).
        self.imu = ImuReader(codec, self.meas, sample_period_s=1.0 / config.rate_hz,
                             max_age_s=config.safety.imu_ride_through_s,
                             receive_stamps=config.trigger == Trigger.TIMER)
        self.rider = RiderReader(codec, self.rider_cmd)
        self._status = StatusTx(codec)
        self.rx_errors = 0  # exceptions from io.recv (counted; the loop goes on)
        self.tx_errors = 0  # CTRL_STATUS sends refused (the clients count their own)
        self._rx_log_s = -math.inf
        # Sample bookkeeping (sequence numbers seen, time of the newest valid sample).
        self._imu_seen = 0
        self._enc_seen_l = 0
        self._enc_seen_r = 0
        self._imu_time_s = 0.0
        self._enc_time_l_s = 0.0
        self._enc_time_r_s = 0.0
        self.imu_cycle = 0  # the cycle that took the newest IMU sample
        self.sample_mono_s = math.nan  # arrival (monotonic) of the newest IMU sample
        self._imu_frame_mono_s = math.nan  # of the newest IMU frame
        # Diagnostic counters already reported.
        self._timing_seen = 0
        self._implausible_seen = 0
        self._rx_errors_seen = 0
        # What read() found this cycle.
        self.imu_new = False
        self.left_new = False
        self.right_new = False
        self.imu_age_s = 0.0
        self.enc_age_s = 0.0
        self.diag_bits = FAULT_NONE

    # ------------------------------------------------------------------ receive
    def recv(self, timeout_s: float) -> can.Message | None:
        """``io.recv`` that never raises: an interface exception (e.g. a malformed datagram)
        is counted in ``rx_errors``, logged at most once a second, and the loop goes on."""
        try:
            return self.io.recv(timeout_s)
        except Exception as exc:  # the interface's own failure, whatever its type
            self.rx_errors += 1
            now = time.monotonic()
            if now - self._rx_log_s >= 1.0:
                self._rx_log_s = now
                LOG.warning("receive failed (%d so far), going on: %s: %s", self.rx_errors,
                            exc.__class__.__name__, exc)
            return None

    def on_frame(self, msg: can.Message, mono_s: float, now_s: float) -> bool:
        """Dispatch one received frame to its reader or client; True for a SIM_SYNC marker
        (a data frame), which is the trigger's business, not a sensor's."""
        aid = msg.arbitration_id
        if aid in IMU_IDS:
            self.imu.on_frame(msg, now_s)
            self._imu_frame_mono_s = mono_s
            if self.imu.sample_seq != self._imu_seen:
                self.sample_mono_s = mono_s
        elif aid == RIDER_CMD_ID:
            self.rider.on_frame(msg, now_s)
        elif aid == SIM_SYNC_ID:
            return not msg.is_remote_frame
        elif not self.left.on_frame(msg, now_s):
            self.right.on_frame(msg, now_s)
        return False

    def sample_complete(self) -> bool:
        """A complete IMU sample newer than the last read's: the sensor is the clock. The
        encoders are taken as they are, their newest estimates (a drive's estimate is sent
        on the drive's own clock; a missing one is the predictor's business, not a reason
        to hold the cycle back and age the IMU sample that is there)."""
        return self.imu.sample_seq != self._imu_seen

    def implausible_total(self) -> int:
        """Measurements dropped by a plausibility check, all sources."""
        left, right = self.left, self.right
        return (self.imu.implausible + left.implausible + right.implausible
                + left.rx_nonfinite + right.rx_nonfinite + left.hb_implausible
                + right.hb_implausible)

    def read(self, now_s: float, cycle: int, lost: bool) -> None:
        """Take this cycle's sample: new-sample flags, ages (``lost``: the emulator is gone in
        lockstep, every age infinite), the drives' watchdogs and bring-up, diagnostic bits."""
        imu, left, right = self.imu, self.left, self.right
        if imu.sample_seq == self._imu_seen and imu.take_partial(now_s):
            self.sample_mono_s = self._imu_frame_mono_s  # its newest frame, near enough
        self.imu_new = imu_new = imu.sample_seq != self._imu_seen
        self.left_new = left_new = left.encoder_seq != self._enc_seen_l
        self.right_new = right_new = right.encoder_seq != self._enc_seen_r
        if imu_new:
            imu.mark_read()
            self._imu_seen = imu.sample_seq
            self.imu_cycle = cycle
            self._imu_time_s = now_s
        if left_new:
            self._enc_seen_l = left.encoder_seq
            self._enc_time_l_s = now_s
        if right_new:
            self._enc_seen_r = right.encoder_seq
            self._enc_time_r_s = now_s
        if lost:
            self.imu_age_s = self.enc_age_s = math.inf
        else:
            self.imu_age_s = now_s - self._imu_time_s + imu.sample_age_s  # a late sample's age
            self.enc_age_s = now_s - min(self._enc_time_l_s, self._enc_time_r_s)
        left.poll(now_s)
        right.poll(now_s)
        bits = FAULT_NONE
        timing = imu.timing_total
        if timing != self._timing_seen:
            self._timing_seen = timing
            bits |= FAULT_TIMING
        implausible = self.implausible_total()
        if implausible != self._implausible_seen:
            self._implausible_seen = implausible
            bits |= FAULT_IMPLAUSIBLE
        if self.rx_errors != self._rx_errors_seen:
            self._rx_errors_seen = self.rx_errors
            bits |= FAULT_RX_ERROR
        self.diag_bits = bits

    def restart_ages(self, now_s: float) -> None:
        """Every source counts as just sampled (the release from the stand)."""
        self._imu_time_s = self._enc_time_l_s = self._enc_time_r_s = now_s
        self.imu_age_s = self.enc_age_s = 0.0

    # ------------------------------------------------------------------ transmit
    def write_torques(self, left_nm: float, right_nm: float) -> None:
        """Set_Input_Torque to both axes (wheel torques, already limited)."""
        self.left.set_torque(left_nm)
        self.right.set_torque(right_nm)

    def write_status(self, state: int, fault_bits: int, cycle: int, overruns: int,
                     pitch_rad: float, speed_m_s: float, tiltback: bool) -> None:
        """Send CTRL_STATUS; never raises (a refused send is counted in ``tx_errors``)."""
        msg = self._status.encode(state, fault_bits, cycle, overruns, pitch_rad, speed_m_s,
                                  tiltback)
        try:
            self.io.send(msg)
        except can.CanError:
            self.tx_errors += 1

    def shutdown(self, now_s: float) -> None:
        """Torque 0 and IDLE to both axes."""
        self.left.shutdown(now_s)
        self.right.shutdown(now_s)

"""Frames the emulator publishes besides the drives: IMU (MM7.10 layout), rider command, truth.

Each builder owns its FrameCodecs (reused messages); ``send_*`` fills the slots, encodes, puts
the CRC-8/SAE-J1850 over bytes 0..6 into byte 7 and sends. Real-time safe after construction.
IMU signal mapping (docs/conventions.md): YAW_RATE = ISO z rate, ROLL_RATE = x, PITCH_RATE = y
[°/s]; AY, AX, AZ specific force [g]; the three frames of one sample share MSG_CNT.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import can

from etwrv_can.codec import Codec, FrameCodec
from etwrv_can.crc import crc8_sae_j1850
from plant_emulator.imu import ImuModel

G = 9.80665
RAD_TO_DEG = 180.0 / math.pi


class SensorTx:
    """Builds and sends IMU, rider-command and plant-truth frames."""

    def __init__(self, codec: Codec, send: Callable[[can.Message], None]) -> None:
        self._send_fn = send
        self._tx1 = codec.frame("IMU_TX1")
        self._tx2 = codec.frame("IMU_TX2")
        self._tx3 = codec.frame("IMU_TX3")
        self._rider = codec.frame("RIDER_CMD")
        self._truth = codec.frame("PLANT_TRUTH")
        self._tx1.values.TEMPERATURE = 25
        self.imu_counter = 0
        self.rider_counter = 0
        self.truth_counter = 0
        self.tx_errors = 0

    def _send_crc(self, fc: FrameCodec) -> None:
        msg = fc.encode()
        data = msg.data
        data[7] = crc8_sae_j1850(data)
        try:
            self._send_fn(msg)
        except can.CanError:
            self.tx_errors += 1

    def send_imu(self, imu: ImuModel) -> None:
        """One IMU sample: TX1, TX2, TX3 (TX3 completes the sample)."""
        cnt = self.imu_counter
        v1 = self._tx1.values
        v1.YAW_RATE = imu.gyro_z_rad_s * RAD_TO_DEG
        v1.AY = imu.accel_y_m_s2 / G
        v1.MSG_CNT = cnt
        self._send_crc(self._tx1)
        v2 = self._tx2.values
        v2.ROLL_RATE = imu.gyro_x_rad_s * RAD_TO_DEG
        v2.AX = imu.accel_x_m_s2 / G
        v2.MSG_CNT = cnt
        self._send_crc(self._tx2)
        v3 = self._tx3.values
        v3.PITCH_RATE = imu.gyro_y_rad_s * RAD_TO_DEG
        v3.AZ = imu.accel_z_m_s2 / G
        v3.MSG_CNT = cnt
        self._send_crc(self._tx3)
        self.imu_counter = (cnt + 1) & 0xF

    def send_rider(self, speed_cmd_m_s: float, yaw_ref_rad: float, enable: bool = True) -> None:
        """One rider command with its alive counter."""
        v = self._rider.values
        v.SPEED_CMD = speed_cmd_m_s
        v.YAW_REF = yaw_ref_rad
        v.ENABLE = 1 if enable else 0
        v.ALIVE_CNT = self.rider_counter
        self._send_crc(self._rider)
        self.rider_counter = (self.rider_counter + 1) & 0xF

    def send_truth(self, pitch_rad: float, speed_m_s: float, yaw_rad: float) -> None:
        """One plant-truth frame (monitoring only; the controller never subscribes)."""
        v = self._truth.values
        v.TRUE_PITCH = pitch_rad
        v.TRUE_SPEED = speed_m_s
        v.TRUE_YAW = yaw_rad
        v.SAMPLE_CNT = self.truth_counter
        msg = self._truth.encode()
        try:
            self._send_fn(msg)
        except can.CanError:
            self.tx_errors += 1
        self.truth_counter = (self.truth_counter + 1) & 0xFF

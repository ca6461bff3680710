"""IMU end on the emulator side: one sample -> the three Bosch MM7.10-layout frames. I/O-free.

``ImuTx.encode(sample)`` fills TX1 (yaw rate, AY, temperature), TX2 (roll rate, AX) and TX3
(pitch rate, hardware index, AZ) with one shared MSG_CNT (0..15, +1 per sample) and the
CRC-8/SAE-J1850 over bytes 0..6 in byte 7, and returns the same preallocated tuple of three
reused ``can.Message`` objects every time. Units in: rad/s and m/s² in ISO 8855 sensor axes
(``plant_emulator.imu.ImuModel`` attributes); on the bus: °/s and g. Values beyond the frame
range saturate (the codec), NaN goes out as 0 with the status nibble set to FAULT.

``rate_status`` / ``accel_status`` (0 = OK) are written into every frame's status nibbles, so a
scenario can inject a sensor fault. Real-time safe after construction.
"""

from __future__ import annotations

import math
from typing import Protocol

import can

from etwrv_can.codec import Codec
from etwrv_can.crc import crc8_sae_j1850

G_STANDARD = 9.80665
DEG_PER_RAD = 180.0 / math.pi
STATUS_OK = 0
STATUS_FAULT = 15


class ImuSample(Protocol):
    """What an IMU sample offers (``ImuModel`` and ``firmware_py.signals.Measurements`` do)."""

    gyro_x_rad_s: float
    gyro_y_rad_s: float
    gyro_z_rad_s: float
    accel_x_m_s2: float
    accel_y_m_s2: float
    accel_z_m_s2: float


class ImuTx:
    """Builds the three IMU frames of one sample (see the module docstring)."""

    def __init__(self, codec: Codec, temperature_c: float = 25.0, hw_index: int = 0) -> None:
        self._tx1 = codec.frame("IMU_TX1")
        self._tx2 = codec.frame("IMU_TX2")
        self._tx3 = codec.frame("IMU_TX3")
        self.messages: tuple[can.Message, can.Message, can.Message] = (
            self._tx1.message, self._tx2.message, self._tx3.message)
        self.temperature_c = temperature_c
        self.hw_index = hw_index
        self.rate_status = STATUS_OK
        self.accel_status = STATUS_OK
        self.counter = 0  # MSG_CNT of the next sample
        self.samples_sent = 0

    @staticmethod
    def _finish(fc_data: bytearray) -> None:
        fc_data[7] = crc8_sae_j1850(fc_data)

    def encode(self, sample: ImuSample) -> tuple[can.Message, can.Message, can.Message]:
        """Fill the three frames from ``sample``; MSG_CNT advances by one. Real-time safe."""
        cnt = self.counter
        rate_stat = self.rate_status
        acc_stat = self.accel_status
        gx, gy, gz = sample.gyro_x_rad_s, sample.gyro_y_rad_s, sample.gyro_z_rad_s
        ax, ay, az = sample.accel_x_m_s2, sample.accel_y_m_s2, sample.accel_z_m_s2
        v1 = self._tx1.values
        v1.YAW_RATE = gz * DEG_PER_RAD
        v1.YAW_RATE_STAT = rate_stat if gz == gz else STATUS_FAULT
        v1.AY = ay / G_STANDARD
        v1.AY_STAT = acc_stat if ay == ay else STATUS_FAULT
        v1.MSG_CNT = cnt
        v2 = self._tx2.values
        v2.ROLL_RATE = gx * DEG_PER_RAD
        v2.ROLL_RATE_STAT = rate_stat if gx == gx else STATUS_FAULT
        v2.AX = ax / G_STANDARD
        v2.AX_STAT = acc_stat if ax == ax else STATUS_FAULT
        v2.MSG_CNT = cnt
        v3 = self._tx3.values
        v3.PITCH_RATE = gy * DEG_PER_RAD
        v3.PITCH_RATE_STAT = rate_stat if gy == gy else STATUS_FAULT
        v3.AZ = az / G_STANDARD
        v3.AZ_STAT = acc_stat if az == az else STATUS_FAULT
        v3.MSG_CNT = cnt
        v1.TEMPERATURE = self.temperature_c
        v3.HW_INDEX = self.hw_index
        self._finish(self._tx1.encode().data)  # CRC signal slot stays 0, byte 7 = CRC
        self._finish(self._tx2.encode().data)
        self._finish(self._tx3.encode().data)
        self.counter = (cnt + 1) & 0xF
        self.samples_sent += 1
        return self.messages

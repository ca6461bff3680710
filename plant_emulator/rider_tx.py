"""Emulator-side builders of the rider command and the plant-truth debug frame. I/O-free.

``RiderTx.encode(speed_cmd_m_s, yaw_ref_rad, enable)`` -> the reused RIDER_CMD frame with its
alive counter (0..15, +1 per frame) and CRC-8/SAE-J1850 over bytes 0..6 in byte 7.
``TruthTx.encode(pitch_rad, speed_m_s, yaw_rad)`` -> the reused PLANT_TRUTH frame (sample
counter modulo 256). Values saturate to the DBC ranges (NaN -> 0). Real-time safe.
"""

from __future__ import annotations

import can

from etwrv_can.codec import Codec
from etwrv_can.crc import crc8_sae_j1850


class RiderTx:
    """Rider command frames (speed in m/s, yaw reference in rad, turning right positive)."""

    def __init__(self, codec: Codec) -> None:
        self._fc = codec.frame("RIDER_CMD")
        self.alive = 0  # ALIVE_CNT of the next frame
        self.frames_sent = 0

    def encode(self, speed_cmd_m_s: float, yaw_ref_rad: float, enable: bool) -> can.Message:
        """Fill the frame; the alive counter advances by one. Real-time safe."""
        v = self._fc.values
        v.SPEED_CMD = speed_cmd_m_s
        v.YAW_REF = yaw_ref_rad
        v.ENABLE = 1 if enable else 0
        v.ALIVE_CNT = self.alive
        v.CRC = 0
        msg = self._fc.encode()
        data = msg.data
        data[7] = crc8_sae_j1850(data)
        self.alive = (self.alive + 1) & 0xF
        self.frames_sent += 1
        return msg


class TruthTx:
    """Plant-truth debug frames for tests and monitoring (never read by the controller)."""

    def __init__(self, codec: Codec) -> None:
        self._fc = codec.frame("PLANT_TRUTH")
        self.counter = 0

    def encode(self, pitch_rad: float, speed_m_s: float, yaw_rad: float) -> can.Message:
        """Fill the frame (pitch forward positive, yaw right positive). Real-time safe."""
        v = self._fc.values
        v.TRUE_PITCH = pitch_rad
        v.TRUE_SPEED = speed_m_s
        v.TRUE_YAW = yaw_rad
        v.SAMPLE_CNT = self.counter
        self.counter = (self.counter + 1) & 0xFF
        return self._fc.encode()

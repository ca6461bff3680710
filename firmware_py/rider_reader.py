"""Rider command end on the controller side: validate RIDER_CMD frames into ``Commands``.
I/O-free; never raises on bad input.

Checks, each failure counted by name and the frame dropped: ``bad_dlc``, ``bad_crc``
(CRC-8/SAE-J1850 over bytes 0..6 != byte 7), ``out_of_range`` (speed outside ±10 m/s, the DBC
range), ``bad_counter`` (ALIVE_CNT repeated: a frozen sender). A jump in the alive counter is
accepted and counted in ``missed_frames``. A valid frame fills ``Commands`` (speed_cmd_m_s,
yaw_ref_rad; state convention, turning right positive), ``enable`` and ``stamp_s``.

``rider_ok(now_s)`` is what the safety logic reads: a valid frame within ``timeout_s`` and
ENABLE = 1. Real-time safe after construction.
"""

from __future__ import annotations

import math

import can

from etwrv_can.codec import Codec
from etwrv_can.crc import crc8_sae_j1850
from etwrv_can.ids import RIDER_CMD_ID
from firmware_py.signals import Commands

REJECTIONS = ("bad_dlc", "bad_crc", "out_of_range", "bad_counter")


class RiderReader:
    """Validates rider commands (see the module docstring)."""

    def __init__(self, codec: Codec, cmd: Commands, timeout_s: float = 0.1) -> None:
        if not (math.isfinite(timeout_s) and timeout_s > 0.0):
            raise ValueError(f"timeout_s must be finite and > 0, got {timeout_s!r}")
        self._fc = codec.frame("RIDER_CMD")
        if self._fc.arbitration_id != RIDER_CMD_ID:
            raise ValueError(f"RIDER_CMD: DBC ID {self._fc.arbitration_id:#x} != {RIDER_CMD_ID:#x}")
        self._cmd = cmd
        self.timeout_s = timeout_s
        self.bad_dlc = 0
        self.bad_crc = 0
        self.out_of_range = 0
        self.bad_counter = 0
        self.missed_frames = 0
        self.remote = 0
        self.frames_ok = 0
        self.enable = False
        self.stamp_s = -math.inf
        self.last_alive = -1

    @property
    def errors_total(self) -> int:
        """Sum of all rejections."""
        return self.bad_dlc + self.bad_crc + self.out_of_range + self.bad_counter

    def rejections(self) -> dict[str, int]:
        """The rejection counters by name (for statistics; allocates, not for the hot path)."""
        return {name: getattr(self, name) for name in REJECTIONS}

    def rider_ok(self, now_s: float) -> bool:
        """A valid command arrived within ``timeout_s`` and the rider enables riding."""
        return self.enable and now_s - self.stamp_s <= self.timeout_s

    def ok(self, now_s: float) -> bool:
        """Same as :meth:`rider_ok` (the name firmware_py.app reads)."""
        return self.rider_ok(now_s)

    def on_frame(self, msg: can.Message, now_s: float) -> bool:
        """Take a frame; True when it carried the rider command ID (accepted or rejected)."""
        if msg.is_error_frame or msg.is_extended_id or msg.arbitration_id != RIDER_CMD_ID:
            return False
        if msg.is_remote_frame:
            self.remote += 1
            return True
        data = msg.data
        fc = self._fc
        if not fc.decode(data):
            self.bad_dlc += 1
            return True
        if crc8_sae_j1850(data) != data[7]:
            self.bad_crc += 1
            return True
        if not fc.in_range():
            self.out_of_range += 1
            return True
        v = fc.values
        alive = v.ALIVE_CNT
        if alive == self.last_alive:
            self.bad_counter += 1
            return True
        if self.last_alive >= 0:
            self.missed_frames += (alive - self.last_alive - 1) & 0xF
        self.last_alive = alive
        self._cmd.speed_cmd_m_s = v.SPEED_CMD
        self._cmd.yaw_ref_rad = v.YAW_REF
        self.enable = bool(v.ENABLE)
        self.stamp_s = now_s
        self.frames_ok += 1
        return True

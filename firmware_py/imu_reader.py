"""IMU end on the controller side: validate the three MM7.10-layout frames and assemble one
sample into ``Measurements``. I/O-free; never raises on bad input.

Checks per frame, in this order, each failure counted by name and the frame dropped:
``bad_dlc`` (length != 8), ``bad_crc`` (CRC-8/SAE-J1850 over bytes 0..6 != byte 7),
``bad_status`` (a status nibble != 0), ``out_of_range`` (a raw value outside the DBC range, e.g.
0xFFFF "not available"). Then across frames: the three frames of one sample must carry the same
MSG_CNT; a frame with another counter while a sample is partly assembled abandons that sample
(``bad_counter``), as does a repeated frame of the same counter. A completed sample is
``stale`` when its frames arrived more than ``max_skew_s`` apart or when its MSG_CNT equals the
last accepted one (a frozen sensor). Only a complete, valid sample reaches ``Measurements``
(rad/s, m/s², ISO 8855 axes exactly as on the bus); ``sample_seq`` then increments and
``sample_stamp_s`` is the arrival time of its last frame. Counter jumps are counted as
``missed_samples`` (informational). Remote frames on IMU IDs are counted in ``remote`` and
ignored.

Real-time safe after construction: ``on_frame`` allocates nothing of ours.
"""

from __future__ import annotations

import math

import can

from etwrv_can.codec import Codec
from etwrv_can.crc import crc8_sae_j1850
from firmware_py.signals import Measurements

G_STANDARD = 9.80665
RAD_PER_DEG = math.pi / 180.0
IMU_TX1_ID, IMU_TX2_ID, IMU_TX3_ID = 0x174, 0x178, 0x17C
REJECTIONS = ("bad_dlc", "bad_crc", "bad_status", "out_of_range", "bad_counter", "stale")


class ImuReader:
    """Assembles IMU samples from TX1/TX2/TX3 (see the module docstring)."""

    def __init__(self, codec: Codec, meas: Measurements, max_skew_s: float = 0.0015) -> None:
        if not (math.isfinite(max_skew_s) and max_skew_s > 0.0):
            raise ValueError(f"max_skew_s must be finite and > 0, got {max_skew_s!r}")
        self._meas = meas
        self.max_skew_s = max_skew_s
        self._fc = (codec.frame("IMU_TX1"), codec.frame("IMU_TX2"), codec.frame("IMU_TX3"))
        for fc, fid in zip(self._fc, (IMU_TX1_ID, IMU_TX2_ID, IMU_TX3_ID), strict=True):
            if fc.arbitration_id != fid:
                raise ValueError(f"{fc.layout.name}: DBC ID {fc.arbitration_id:#x} != {fid:#x}")
        # Rejections (REJECTIONS) and informational counters.
        self.bad_dlc = 0
        self.bad_crc = 0
        self.bad_status = 0
        self.out_of_range = 0
        self.bad_counter = 0
        self.stale = 0
        self.missed_samples = 0
        self.remote = 0
        self.frames_ok = 0
        # Sample being assembled.
        self._have = 0
        self._cnt = -1
        self._first_s = 0.0
        self._rate = [0.0, 0.0, 0.0]  # yaw (z), roll (x), pitch (y) in rad/s, frame order
        self._acc = [0.0, 0.0, 0.0]  # ay, ax, az in m/s²
        # Last accepted sample.
        self.sample_seq = 0
        self.sample_stamp_s = -math.inf
        self.last_counter = -1
        self.temperature_c = math.nan
        self.hw_index = -1

    @property
    def errors_total(self) -> int:
        """Sum of all rejections (what the safety logic budgets)."""
        return (self.bad_dlc + self.bad_crc + self.bad_status + self.out_of_range
                + self.bad_counter + self.stale)

    @property
    def rejected(self) -> int:
        """Same as ``errors_total`` (the name firmware_py.app reads)."""
        return self.errors_total

    @property
    def samples(self) -> int:
        """Same as ``sample_seq``: complete samples accepted so far."""
        return self.sample_seq

    def rejections(self) -> dict[str, int]:
        """The rejection counters by name (for statistics; allocates, not for the hot path)."""
        return {name: getattr(self, name) for name in REJECTIONS}

    def on_frame(self, msg: can.Message, now_s: float) -> bool:
        """Take a frame; True when it carried an IMU ID (accepted or rejected)."""
        if msg.is_error_frame or msg.is_extended_id:
            return False
        arb = msg.arbitration_id
        if arb == IMU_TX1_ID:
            index = 0
        elif arb == IMU_TX2_ID:
            index = 1
        elif arb == IMU_TX3_ID:
            index = 2
        else:
            return False
        if msg.is_remote_frame:
            self.remote += 1
            return True
        data = msg.data
        fc = self._fc[index]
        if not fc.decode(data):  # checks the length (8) first
            self.bad_dlc += 1
            return True
        if crc8_sae_j1850(data) != data[7]:
            self.bad_crc += 1
            return True
        v = fc.values
        if index == 0:
            rate, rate_stat, acc, acc_stat = v.YAW_RATE, v.YAW_RATE_STAT, v.AY, v.AY_STAT
        elif index == 1:
            rate, rate_stat, acc, acc_stat = v.ROLL_RATE, v.ROLL_RATE_STAT, v.AX, v.AX_STAT
        else:
            rate, rate_stat, acc, acc_stat = v.PITCH_RATE, v.PITCH_RATE_STAT, v.AZ, v.AZ_STAT
        if rate_stat or acc_stat:
            self.bad_status += 1
            return True
        if not fc.in_range():
            self.out_of_range += 1
            return True
        self.frames_ok += 1
        self._assemble(index, v.MSG_CNT, rate, acc, now_s)
        if index == 0:
            self.temperature_c = v.TEMPERATURE
        elif index == 2:
            self.hw_index = v.HW_INDEX
        return True

    def _assemble(self, index: int, cnt: int, rate_deg_s: float, acc_g: float,
                  now_s: float) -> None:
        bit = 1 << index
        if self._have and (cnt != self._cnt or self._have & bit):
            self.bad_counter += 1  # the partly assembled sample is abandoned
            self._have = 0
        if not self._have:
            self._cnt = cnt
            self._first_s = now_s
        self._have |= bit
        self._rate[index] = rate_deg_s * RAD_PER_DEG
        self._acc[index] = acc_g * G_STANDARD
        if self._have != 0b111:
            return
        self._have = 0
        if now_s - self._first_s > self.max_skew_s or cnt == self.last_counter:
            self.stale += 1
            return
        if self.last_counter >= 0:
            self.missed_samples += (cnt - self.last_counter - 1) & 0xF
        self.last_counter = cnt
        m = self._meas
        m.gyro_z_rad_s = self._rate[0]
        m.gyro_x_rad_s = self._rate[1]
        m.gyro_y_rad_s = self._rate[2]
        m.accel_y_m_s2 = self._acc[0]
        m.accel_x_m_s2 = self._acc[1]
        m.accel_z_m_s2 = self._acc[2]
        self.sample_seq += 1
        self.sample_stamp_s = now_s

"""Receive side of the IMU (MM7.10 layout) and the rider command, for the controller process.

``ImuRx.on_frame`` takes TX1, TX2, TX3; a sample is complete when all three carry the same
MSG_CNT, a good CRC-8/SAE-J1850 over bytes 0..6, the right DLC and status nibbles 0 (OK); each
problem is a counted rejection (``rejected`` and a named counter), never an exception. On
completion the six Measurements IMU slots are filled (rad/s, m/s², ISO sensor axes) and
``samples`` increments. ``RiderRx`` checks CRC, DLC and the alive counter (+1 per frame) and says
``ok(now_s)`` while the newest valid command is younger than ``timeout_s``; ENABLE = 0 gives a
speed command of 0. Real-time safe after construction.
"""

from __future__ import annotations

import math

import can

from etwrv_can.codec import Codec
from etwrv_can.crc import crc8_sae_j1850
from firmware_py.signals import Commands, Measurements

G = 9.80665
DEG_TO_RAD = math.pi / 180.0


class ImuRx:
    """Assembles one IMU sample from the three frames (see the module docstring)."""

    def __init__(self, codec: Codec, meas: Measurements) -> None:
        self._meas = meas
        self._tx = (codec.frame("IMU_TX1"), codec.frame("IMU_TX2"), codec.frame("IMU_TX3"))
        self._ids = tuple(fc.arbitration_id for fc in self._tx)
        self._cnt = [-1, -1, -1]
        self.samples = 0
        self.rejected = 0
        self.bad_dlc = 0
        self.bad_crc = 0
        self.bad_status = 0
        self.bad_counter = 0
        self.last_sample_s = -math.inf

    def on_frame(self, msg: can.Message, now_s: float) -> bool:
        """Take one frame; True when it completed a sample."""
        try:
            i = self._ids.index(msg.arbitration_id)
        except ValueError:
            return False
        data = msg.data
        if msg.is_remote_frame or len(data) != 8:
            self.bad_dlc += 1
            self.rejected += 1
            return False
        if crc8_sae_j1850(data) != data[7]:
            self.bad_crc += 1
            self.rejected += 1
            return False
        fc = self._tx[i]
        fc.decode(data)
        v = fc.values
        if i == 0:
            ok = v.YAW_RATE_STAT == 0 and v.AY_STAT == 0
        elif i == 1:
            ok = v.ROLL_RATE_STAT == 0 and v.AX_STAT == 0
        else:
            ok = v.PITCH_RATE_STAT == 0 and v.AZ_STAT == 0
        if not ok:
            self.bad_status += 1
            self.rejected += 1
            self._cnt[i] = -1
            return False
        self._cnt[i] = v.MSG_CNT
        if i != 2:
            return False
        c = self._cnt
        if not (c[0] == c[1] == c[2]):
            self.bad_counter += 1
            self.rejected += 1
            return False
        v1 = self._tx[0].values
        v2 = self._tx[1].values
        m = self._meas
        m.gyro_z_rad_s = v1.YAW_RATE * DEG_TO_RAD
        m.accel_y_m_s2 = v1.AY * G
        m.gyro_x_rad_s = v2.ROLL_RATE * DEG_TO_RAD
        m.accel_x_m_s2 = v2.AX * G
        m.gyro_y_rad_s = v.PITCH_RATE * DEG_TO_RAD
        m.accel_z_m_s2 = v.AZ * G
        c[0] = c[1] = c[2] = -1
        self.samples += 1
        self.last_sample_s = now_s
        return True


class RiderRx:
    """The rider command with alive-counter, CRC and freshness checks."""

    def __init__(self, codec: Codec, cmd: Commands, timeout_s: float = 0.1) -> None:
        self._cmd = cmd
        self._fc = codec.frame("RIDER_CMD")
        self._id = self._fc.arbitration_id
        self.timeout_s = timeout_s
        self._last_cnt = -1
        self.last_valid_s = -math.inf
        self.frames = 0
        self.rejected = 0

    def on_frame(self, msg: can.Message, now_s: float) -> bool:
        """Take one frame; True when it was a valid rider command."""
        if msg.arbitration_id != self._id:
            return False
        data = msg.data
        if msg.is_remote_frame or len(data) != 8 or crc8_sae_j1850(data) != data[7]:
            self.rejected += 1
            return False
        fc = self._fc
        fc.decode(data)
        v = fc.values
        cnt = v.ALIVE_CNT
        fresh_counter = self._last_cnt < 0 or cnt == (self._last_cnt + 1) & 0xF
        self._last_cnt = cnt
        if not fresh_counter:
            self.rejected += 1
            return False
        speed = v.SPEED_CMD if v.ENABLE else 0.0
        if not (math.isfinite(speed) and math.isfinite(v.YAW_REF)):
            self.rejected += 1
            return False
        self._cmd.speed_cmd_m_s = speed
        self._cmd.yaw_ref_rad = v.YAW_REF
        self.last_valid_s = now_s
        self.frames += 1
        return True

    def ok(self, now_s: float) -> bool:
        """A valid command younger than timeout_s."""
        return now_s - self.last_valid_s <= self.timeout_s

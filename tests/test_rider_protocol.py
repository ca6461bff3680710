"""Rider command (RiderTx -> RiderReader), controller status and plant-truth frames."""

from __future__ import annotations

import math
from typing import Any

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from etwrv_can.codec import Codec
from etwrv_can.crc import crc8_sae_j1850
from firmware_py.rider_reader import REJECTIONS, RiderReader
from firmware_py.signals import FAULT_FALL, FAULT_RIDER_LOST, Commands
from firmware_py.status_tx import StatusTx
from plant_emulator.rider_tx import RiderTx, TruthTx

CODEC = Codec()


def _as_dict(decoded: object) -> dict[str, Any]:
    """cantools' decode result as the dict it is for a plain message."""
    assert isinstance(decoded, dict)
    return decoded


def copy(msg: can.Message) -> can.Message:
    return can.Message(arbitration_id=msg.arbitration_id, data=bytes(msg.data),
                       is_extended_id=False, dlc=msg.dlc)


class Pair:
    def __init__(self) -> None:
        self.tx = RiderTx(CODEC)
        self.cmd = Commands()
        self.rx = RiderReader(CODEC, self.cmd, timeout_s=0.1)

    def others(self, *zero: str) -> None:
        for name in REJECTIONS:
            if name not in zero:
                assert getattr(self.rx, name) == 0, name


@settings(max_examples=200, deadline=None)
@given(speed=st.floats(-10.0, 10.0), yaw=st.floats(-800.0, 800.0), enable=st.booleans())
def test_round_trip(speed: float, yaw: float, enable: bool) -> None:
    p = Pair()
    assert p.rx.on_frame(copy(p.tx.encode(speed, yaw, enable)), 1.0)
    assert p.rx.frames_ok == 1 and p.rx.errors_total == 0
    assert p.cmd.speed_cmd_m_s == pytest.approx(speed, abs=0.0005 + 1e-12)
    assert p.cmd.yaw_ref_rad == pytest.approx(yaw, abs=0.00005 + 1e-9)
    assert p.rx.rider_ok(1.05) is enable and p.rx.ok(1.05) is enable
    assert not p.rx.rider_ok(1.2)  # stale after the timeout


def test_alive_counter_and_crc_on_the_wire() -> None:
    p = Pair()
    db = CODEC.database.get_message_by_name("RIDER_CMD")
    for k in range(20):
        m = p.tx.encode(1.0, 0.0, True)
        d = _as_dict(db.decode(bytes(m.data)))
        assert d["ALIVE_CNT"] == k & 0xF and d["CRC"] == crc8_sae_j1850(m.data)


def test_repeated_alive_counter_rejected() -> None:
    p = Pair()
    m = copy(p.tx.encode(1.0, 0.0, True))
    assert p.rx.on_frame(m, 0.0)
    assert p.rx.on_frame(m, 0.02)
    assert p.rx.bad_counter == 1 and p.rx.frames_ok == 1 and p.rx.stamp_s == 0.0
    p.others("bad_counter")


def test_skipped_frames_counted_and_accepted() -> None:
    p = Pair()
    p.rx.on_frame(copy(p.tx.encode(1.0, 0.0, True)), 0.0)
    p.tx.encode(1.0, 0.0, True)
    p.rx.on_frame(copy(p.tx.encode(2.0, 0.0, True)), 0.04)
    assert p.rx.missed_frames == 1 and p.cmd.speed_cmd_m_s == pytest.approx(2.0)


def test_bad_crc_and_dlc() -> None:
    p = Pair()
    m = copy(p.tx.encode(1.0, 0.5, True))
    bad = bytearray(m.data)
    bad[2] ^= 0x40
    p.rx.on_frame(can.Message(arbitration_id=0x1A0, data=bad, is_extended_id=False), 0.0)
    p.rx.on_frame(can.Message(arbitration_id=0x1A0, data=bytes(m.data[:6]),
                              is_extended_id=False), 0.0)
    assert (p.rx.bad_crc, p.rx.bad_dlc, p.rx.frames_ok) == (1, 1, 0)
    assert p.cmd.speed_cmd_m_s == 0.0 and not p.rx.rider_ok(0.0)
    p.others("bad_crc", "bad_dlc")


def test_out_of_range_speed_rejected() -> None:
    p = Pair()
    data = bytearray(8)
    data[0:2] = (20000).to_bytes(2, "little")  # 20 m/s, beyond the ±10 m/s range
    data[7] = crc8_sae_j1850(data)
    p.rx.on_frame(can.Message(arbitration_id=0x1A0, data=data, is_extended_id=False), 0.0)
    assert p.rx.out_of_range == 1 and p.rx.frames_ok == 0
    p.others("out_of_range")


def test_sender_saturates_and_handles_nan() -> None:
    p = Pair()
    p.rx.on_frame(copy(p.tx.encode(math.inf, math.nan, True)), 0.0)
    assert p.cmd.speed_cmd_m_s == pytest.approx(10.0) and p.cmd.yaw_ref_rad == 0.0


def test_foreign_error_and_remote_frames() -> None:
    p = Pair()
    assert not p.rx.on_frame(can.Message(is_error_frame=True), 0.0)
    assert not p.rx.on_frame(can.Message(arbitration_id=0x1A1, data=bytes(8),
                                         is_extended_id=False), 0.0)
    assert p.rx.on_frame(can.Message(arbitration_id=0x1A0, is_remote_frame=True,
                                     is_extended_id=False), 0.0)
    assert p.rx.remote == 1 and p.rx.errors_total == 0


@settings(max_examples=300, deadline=None)
@given(frames=st.lists(st.binary(min_size=0, max_size=8), max_size=10))
def test_random_frames_never_raise(frames: list[bytes]) -> None:
    p = Pair()
    for data in frames:
        p.rx.on_frame(can.Message(arbitration_id=0x1A0, data=data, is_extended_id=False), 0.0)
    assert math.isfinite(p.cmd.speed_cmd_m_s) and abs(p.cmd.speed_cmd_m_s) <= 10.0


def test_status_frame() -> None:
    tx = StatusTx(CODEC)
    db = CODEC.database.get_message_by_name("CTRL_STATUS")
    m = tx.encode(5, FAULT_RIDER_LOST | FAULT_FALL, 4096 + 7, 300, 0.1234, -1.5)
    d = _as_dict(db.decode(bytes(m.data), decode_choices=False))
    assert d["STATE"] == 5 and d["FAULT_CODE"] == FAULT_RIDER_LOST | FAULT_FALL
    assert d["CYCLE_CNT"] == 7 and d["OVERRUN_CNT"] == 127  # saturated (7 bits)
    assert d["TILTBACK"] == 0
    assert d["EST_PITCH"] == pytest.approx(0.123) and d["EST_SPEED"] == pytest.approx(-1.5)
    m = tx.encode(2, 0, 1, 0, math.nan, 1e9)
    d = _as_dict(db.decode(bytes(m.data), decode_choices=False))
    assert d["EST_PITCH"] == 0.0 and d["EST_SPEED"] == pytest.approx(20.47)
    assert m.arbitration_id == 0x300


def test_truth_frame() -> None:
    tx = TruthTx(CODEC)
    db = CODEC.database.get_message_by_name("PLANT_TRUTH")
    for k in range(3):
        m = tx.encode(-0.05, 2.5, 12.3456)
        d = _as_dict(db.decode(bytes(m.data)))
        assert d["SAMPLE_CNT"] == k
    assert d["TRUE_PITCH"] == pytest.approx(-0.05) and d["TRUE_SPEED"] == pytest.approx(2.5)
    assert d["TRUE_YAW"] == pytest.approx(12.3456)

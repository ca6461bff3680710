"""IMU frames: emulator ImuTx -> controller ImuReader; every rejection counted by name."""

from __future__ import annotations

import math
import tracemalloc
import uuid
from typing import Any

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from etwrv_can.codec import Codec
from etwrv_can.crc import crc8_sae_j1850
from etwrv_can.link import controller_filters
from firmware_py.imu_reader import REJECTIONS, ImuReader
from firmware_py.signals import Measurements
from plant_emulator.imu_tx import ImuTx

CODEC = Codec()
G = 9.80665
RATE_LSB = math.radians(0.005)
ACC_LSB = 0.000127465 * G


def _as_dict(decoded: object) -> dict[str, Any]:
    """cantools' decode result as the dict it is for a plain message."""
    assert isinstance(decoded, dict)
    return decoded


def sample(gx: float = 0.0, gy: float = 0.0, gz: float = 0.0, ax: float = 0.0, ay: float = 0.0,
           az: float = G) -> Measurements:
    m = Measurements()
    m.gyro_x_rad_s, m.gyro_y_rad_s, m.gyro_z_rad_s = gx, gy, gz
    m.accel_x_m_s2, m.accel_y_m_s2, m.accel_z_m_s2 = ax, ay, az
    return m


def copy(msg: can.Message) -> can.Message:
    return can.Message(arbitration_id=msg.arbitration_id, data=bytes(msg.data),
                       is_extended_id=False, dlc=msg.dlc)


class Pair:
    def __init__(self) -> None:
        self.tx = ImuTx(CODEC)
        self.meas = Measurements()
        self.rx = ImuReader(CODEC, self.meas)
        self.t = 0.0

    def frames(self, s: Measurements) -> list[can.Message]:
        return [copy(m) for m in self.tx.encode(s)]

    def feed(self, frames: list[can.Message], dt_s: float = 0.0001) -> None:
        for f in frames:
            self.t += dt_s
            self.rx.on_frame(f, self.t)

    def others(self, *zero: str) -> None:
        for name in REJECTIONS:
            if name not in zero:
                assert getattr(self.rx, name) == 0, name


rates = st.floats(-2.8, 2.8)  # within ±163.8 °/s
accels = st.floats(-40.0, 40.0)  # within ±4.17 g


@settings(max_examples=200, deadline=None)
@given(gx=rates, gy=rates, gz=rates, ax=accels, ay=accels, az=accels)
def test_round_trip_iso_axes(gx: float, gy: float, gz: float, ax: float, ay: float,
                             az: float) -> None:
    p = Pair()
    p.feed(p.frames(sample(gx, gy, gz, ax, ay, az)))
    assert p.rx.sample_seq == 1 and p.rx.errors_total == 0
    m = p.meas
    for got, want in ((m.gyro_x_rad_s, gx), (m.gyro_y_rad_s, gy), (m.gyro_z_rad_s, gz)):
        assert abs(got - want) <= 0.5 * RATE_LSB + 1e-12
    for got, want in ((m.accel_x_m_s2, ax), (m.accel_y_m_s2, ay), (m.accel_z_m_s2, az)):
        assert abs(got - want) <= 0.5 * ACC_LSB + 1e-9


def test_frames_carry_shared_counter_and_crc() -> None:
    p = Pair()
    for k in range(20):
        msgs = p.frames(sample(gy=0.1))
        cnts = []
        for m, name in zip(msgs, ("IMU_TX1", "IMU_TX2", "IMU_TX3"), strict=True):
            d = _as_dict(CODEC.database.get_message_by_name(name).decode(bytes(m.data)))
            cnts.append(d["MSG_CNT"])
            assert d["CRC"] == crc8_sae_j1850(m.data)
        assert cnts == [k & 0xF] * 3
    d3 = _as_dict(CODEC.database.get_message_by_name("IMU_TX3").decode(bytes(msgs[2].data)))
    assert d3["PITCH_RATE"] == pytest.approx(math.degrees(0.1), abs=0.005)  # gyro_y -> TX3
    assert d3["AZ"] == pytest.approx(1.0, abs=0.0002)  # level at rest: +1 g


def test_reordered_frames_are_assembled_by_counter_and_duplicates_ignored() -> None:
    p = Pair()
    a = p.frames(sample(gy=0.1))
    b = p.frames(sample(gy=0.2))
    p.feed([a[0], b[1], b[2], a[2], b[0], a[1]])  # two samples interleaved (jitter)
    # b completes first and is the newest; a completes after it and is older: not used.
    assert p.rx.sample_seq == 1 and p.meas.gyro_y_rad_s == pytest.approx(0.2, abs=1e-4)
    assert p.rx.late == 1 and p.rx.errors_total == 0
    c = p.frames(sample(gy=0.3))
    p.feed([c[0], c[0], c[1], c[1], c[2], c[2]])  # every frame duplicated
    assert p.rx.sample_seq == 2 and p.meas.gyro_y_rad_s == pytest.approx(0.3, abs=1e-4)
    assert p.rx.duplicate == 2 and p.rx.repeated_counter == 1  # c[2] again after completion
    assert p.rx.timing_total == 4 and p.rx.errors_total == 0
    d = p.frames(sample(gy=0.3))
    e = p.frames(sample(gy=0.3))
    p.feed([d[0], e[0], e[1], e[2]])  # d never completes (TX2, TX3 lost)
    assert p.rx.sample_seq == 3  # e is the newest and complete
    p.others()


def test_abandoned_partial_sample_is_a_timing_anomaly() -> None:
    p = Pair()
    f = [p.frames(sample()) for _ in range(5)]  # counters 0..4: slots 0,1,2,3,0
    p.feed([f[0][0]])  # a partial sample in slot 0 ...
    p.feed([f[4][0], f[4][1], f[4][2]])  # ... pushed out by counter 4 (same slot)
    assert p.rx.abandoned == 1 and p.rx.sample_seq == 1 and p.rx.errors_total == 0


def test_bad_crc() -> None:
    p = Pair()
    f = p.frames(sample())
    f[1].data = bytearray(f[1].data)
    f[1].data[0] ^= 0x01
    p.feed(f)
    assert p.rx.bad_crc == 1 and p.rx.sample_seq == 0
    p.others("bad_crc")


def test_skewed_sample_is_used_and_frozen_counter_is_not() -> None:
    p = Pair()
    f = p.frames(sample(gy=0.1))
    p.feed(f[:2])
    p.t += 0.003  # TX3 arrives 3 ms after TX1 (jitter): late, but one sample
    p.feed(f[2:])
    assert p.rx.skewed == 1 and p.rx.sample_seq == 1 and p.rx.errors_total == 0
    g = p.frames(sample())
    p.feed(g)
    assert p.rx.sample_seq == 2
    for _ in range(25):  # the same MSG_CNT again and again (a frozen sensor, 50 ms)
        p.t += 0.002
        p.feed(g)
    assert p.rx.repeated_counter == 75 and p.rx.sample_seq == 2 and p.rx.errors_total == 0
    p.feed(p.frames(sample()))  # the sensor recovers
    assert p.rx.sample_seq == 3
    p.others()


def test_counter_after_a_long_gap_is_new_whatever_its_value() -> None:
    p = Pair()
    p.feed(p.frames(sample()))  # counter 0
    for _ in range(10):
        p.frames(sample())  # counters 1..10 lost (a 20 ms gap)
    p.t += 0.02
    p.feed(p.frames(sample()))  # counter 11: 11 "ahead" of 0 reads as behind mod 16
    assert p.rx.sample_seq == 2 and p.rx.late == 0


def test_wrong_dlc() -> None:
    p = Pair()
    f = p.frames(sample())
    f[0] = can.Message(arbitration_id=0x174, data=bytes(f[0].data[:7]), is_extended_id=False)
    p.feed(f)
    assert p.rx.bad_dlc == 1 and p.rx.sample_seq == 0
    p.others("bad_dlc")


def test_out_of_range_raw_value() -> None:
    p = Pair()
    f = p.frames(sample())
    data = bytearray(f[2].data)
    data[0:2] = b"\xff\xff"  # PITCH_RATE raw 0xFFFF: signal not available
    data[7] = crc8_sae_j1850(data)
    f[2] = can.Message(arbitration_id=0x17C, data=data, is_extended_id=False)
    p.feed(f)
    assert p.rx.out_of_range == 1 and p.rx.sample_seq == 0
    p.others("out_of_range")


def test_bad_status_and_nan_input() -> None:
    p = Pair()
    p.tx.rate_status = 2
    p.feed(p.frames(sample()))
    assert p.rx.bad_status == 3
    p.tx.rate_status = 0
    p.feed(p.frames(sample(gx=math.nan)))  # the sender flags NaN as FAULT
    assert p.rx.bad_status == 4 and p.rx.sample_seq == 0
    p.others("bad_status")


def test_missed_samples_counted_not_rejected() -> None:
    p = Pair()
    p.feed(p.frames(sample()))
    p.frames(sample())
    p.frames(sample())  # two samples lost on the way
    p.feed(p.frames(sample()))
    assert p.rx.sample_seq == 2 and p.rx.missed_samples == 2 and p.rx.errors_total == 0
    assert p.rx.samples == 2 and p.rx.rejected == 0


def test_foreign_error_and_remote_frames() -> None:
    p = Pair()
    assert not p.rx.on_frame(can.Message(is_error_frame=True), 0.0)
    assert not p.rx.on_frame(can.Message(arbitration_id=0x175, data=bytes(8),
                                         is_extended_id=False), 0.0)
    assert not p.rx.on_frame(can.Message(arbitration_id=0x174, data=bytes(8),
                                         is_extended_id=True), 0.0)
    assert p.rx.on_frame(can.Message(arbitration_id=0x178, is_remote_frame=True,
                                     is_extended_id=False, dlc=8), 0.0)
    assert p.rx.remote == 1 and p.rx.errors_total == 0


@settings(max_examples=300, deadline=None)
@given(frames=st.lists(st.tuples(st.sampled_from([0x174, 0x178, 0x17C]),
                                 st.binary(min_size=0, max_size=8)), max_size=12))
def test_random_frames_never_raise(frames: list[tuple[int, bytes]]) -> None:
    p = Pair()
    for arb, data in frames:
        p.rx.on_frame(can.Message(arbitration_id=arb, data=data, is_extended_id=False), p.t)
    assert all(math.isfinite(x) for x in (p.meas.gyro_x_rad_s, p.meas.accel_z_m_s2))
    assert p.rx.sample_seq <= len(frames) // 3


def test_reader_allocates_nothing_of_ours() -> None:
    p = Pair()
    batches = [p.frames(sample(gy=0.01 * k)) for k in range(16)]
    for _ in range(5):
        for b in batches:
            p.feed(b)
    tracemalloc.start()
    s0 = tracemalloc.take_snapshot()
    for _ in range(200):
        for b in batches:
            p.feed(b)
    s1 = tracemalloc.take_snapshot()
    tracemalloc.stop()
    grown = sum(s.size_diff for s in s1.compare_to(s0, "filename")
                if ("imu_reader" in str(s.traceback) or "codec" in str(s.traceback))
                and s.size_diff > 0)
    assert grown < 1024
    assert p.rx.sample_seq == 16 * 205 and p.rx.errors_total == 0


def test_over_the_virtual_bus() -> None:
    ch = f"imu-{uuid.uuid4().hex}"
    host = can.Bus(interface="virtual", channel=ch, can_filters=controller_filters([0, 1]))
    emu = can.Bus(interface="virtual", channel=ch)
    try:
        p = Pair()
        for k in range(10):
            for m in p.tx.encode(sample(gz=0.01 * k)):
                emu.send(m)
        emu.send(can.Message(arbitration_id=0x7F0, data=bytes(8), is_extended_id=False))
        while (got := host.recv(timeout=0.0)) is not None:
            assert got.arbitration_id != 0x7F0  # filtered out: not for the controller
            p.rx.on_frame(got, 0.0)
        assert p.rx.sample_seq == 10 and p.rx.errors_total == 0
        assert p.meas.gyro_z_rad_s == pytest.approx(0.09, abs=RATE_LSB)
    finally:
        host.shutdown()
        emu.shutdown()


def test_implausible_pitch_rate_step_is_a_missing_sample() -> None:
    p = Pair()
    p.feed(p.frames(sample(gy=0.1)))
    p.t += 0.002
    p.feed(p.frames(sample(gy=2.5)))  # +2.4 rad/s in 2 ms: 1200 rad/s², not a chassis
    assert p.rx.implausible == 1 and p.rx.sample_seq == 1 and p.rx.errors_total == 0
    assert p.meas.gyro_y_rad_s == pytest.approx(0.1, abs=1e-4)
    p.t += 0.002
    p.feed(p.frames(sample(gy=0.15)))  # plausible again
    assert p.rx.sample_seq == 2
    for _ in range(6):  # a real step persists: the allowed change grows with the time since
        p.t += 0.002   # the last accepted sample (200 rad/s² x 10 ms > 1.85 rad/s): taken
        p.feed(p.frames(sample(gy=2.0)))
    assert p.rx.implausible == 1 + 3 and p.meas.gyro_y_rad_s == pytest.approx(2.0, abs=1e-4)

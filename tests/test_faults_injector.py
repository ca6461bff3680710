"""The fault schema and the emulator's injector alone: one test per kind, deterministic, no bus.

A fake emulator publishes samples the way plant_emulator/app.py does (encoder estimates of both
axes, IMU TX1-TX3, a heartbeat every 50 samples, the rider command every 10) through
``FaultInjector.on_send`` and ``end_sample``; what comes out is checked frame by frame.
"""

from __future__ import annotations

import math
from typing import Any

import can
import pytest

from etwrv_can.codec import Codec
from etwrv_can.crc import crc8_sae_j1850
from etwrv_can.dbc import load_database
from etwrv_can.link import IMU_IDS, RIDER_CMD_ID
from plant_emulator.fault_injector import FaultInjector
from plant_emulator.faults import FaultSpec, parse_fault_option, parse_faults
from plant_emulator.imu_tx import ImuTx
from plant_emulator.rider_tx import RiderTx

DT_S = 0.002
ENC = (0x009, 0x029)
HB = (0x001, 0x021)
DB = load_database()


class _Plant:
    def __init__(self) -> None:
        self.calls: list[tuple[str, Any]] = []

    def fail_axis(self, side: int, axis_error: int) -> None:
        self.calls.append(("fail", (side, axis_error)))

    def set_axis_dead(self, side: int, dead: bool) -> None:
        self.calls.append(("dead", (side, dead)))

    def set_push_nm(self, pitch_moment_nm: float) -> None:
        self.calls.append(("push", pitch_moment_nm))

    def add_load_kg(self, mass_kg: float) -> None:
        self.calls.append(("load", mass_kg))


class _Sample:
    """Sample k's frames, as the emulator builds them (real layouts, real CRCs)."""

    def __init__(self) -> None:
        codec = Codec()
        self.enc = [codec.odrive("Get_Encoder_Estimates", n) for n in (0, 1)]
        self.hb = [codec.odrive("Heartbeat", n) for n in (0, 1)]
        self.imu = ImuTx(codec)
        self.rider = RiderTx(codec)

    def frames(self, k: int) -> list[can.Message]:
        out: list[can.Message] = []
        if k % 50 == 0:
            for hb in self.hb:
                hb.values.Axis_State = 8
                out.append(hb.encode())
        for enc in self.enc:
            enc.values.Pos_Estimate = float(k)  # marks the sample
            enc.values.Vel_Estimate = 1.0
            out.append(enc.encode())

        class _Imu:
            gyro_x_rad_s = gyro_y_rad_s = gyro_z_rad_s = 0.01 * (k % 7)
            accel_x_m_s2 = accel_y_m_s2 = 0.0
            accel_z_m_s2 = 9.81

        out.extend(self.imu.encode(_Imu()))
        if k % 10 == 0:
            out.append(self.rider.encode(0.8, 0.0, True))
        return out


def run(specs: list[str], samples: int = 200, lockstep: bool = True,
        raw: list[bytes] | None = None) -> tuple[list[list[can.Message]], _Plant, FaultInjector]:
    """Play ``samples`` samples through an injector; the frames that went out, per sample."""
    plant = _Plant()
    sent: list[list[can.Message]] = []
    current: list[can.Message] = []

    def send(msg: can.Message) -> None:  # the bus copies what it sends, so do we
        current.append(can.Message(arbitration_id=msg.arbitration_id, data=bytes(msg.data),
                                   dlc=msg.dlc, is_extended_id=False, check=False))

    inj = FaultInjector([parse_fault_option(s) for s in specs], DT_S, (0, 1), send, plant,
                        lockstep=lockstep, send_raw=None if raw is None else raw.append)
    source = _Sample()
    for k in range(samples):
        current = []
        inj.begin_sample(k, k * DT_S, 0.0)
        for msg in source.frames(k):
            if inj.intercepting:
                inj.on_send(msg, 0.0)
            else:
                send(msg)
        inj.end_sample(0.0)
        sent.append(current)
    return sent, plant, inj


def ids(frames: list[can.Message]) -> list[int]:
    return [m.arbitration_id for m in frames]


def imu_count(frames: list[can.Message]) -> int:
    return sum(1 for m in frames if m.arbitration_id in IMU_IDS)


def crc_ok(msg: can.Message) -> bool:
    return len(msg.data) == 8 and crc8_sae_j1850(msg.data) == msg.data[7]


def pos(msg: can.Message) -> float:
    return float(DB.decode_message(msg.arbitration_id, bytes(msg.data))["Pos_Estimate"])


# ---------------------------------------------------------------------- schema
def test_parse_round_trip_and_defaults() -> None:
    items = [
        {"kind": "gap", "target": "imu", "start_s": 1.0, "duration_s": 0.1},
        {"kind": "loss", "start_s": 1.0, "duration_s": 2.0, "magnitude": 5, "seed": 3},
        {"kind": "corrupt", "target": "imu", "start_s": 1.0, "magnitude": 3},
        {"kind": "drive_dead", "target": "axis_right", "start_s": 2.0},
        {"kind": "flood", "target": "bus", "start_s": 1.0, "duration_s": 1.0,
         "magnitude": 2000, "id": 0},
    ]
    specs = parse_faults(items)
    assert specs[0].magnitude == pytest.approx(100.0) and specs[0].unit == "ms"
    assert specs[1].target == "imu" and specs[1].param("per") == "frame"
    assert specs[3].duration_s is None and specs[3].end_s == math.inf
    assert parse_faults([s.to_document() for s in specs]) == specs
    assert parse_fault_option("gap:target=imu,start_s=1,duration_s=0.1") == specs[0]
    assert parse_fault_option("flood:target=bus,start_s=1,duration_s=1,magnitude=2000,"
                              "id=0x000") == specs[4]


@pytest.mark.parametrize(("items", "message"), [
    ([{"kind": "gap", "start_s": 1, "duration_s": -1}],
     "faults[0].duration_s: must be >= 0 (got -1)"),
    ([{"kind": "gap"}, {"kind": "gapp"}], "faults[1].kind: must be one of"),
    ([{"kind": "gap", "target": "wheel"}], "faults[0].target: gap acts on"),
    ([{"kind": "gap", "magnitud": 3}], "faults[0].magnitud: unknown key for kind gap"),
    ([{"kind": "loss", "magnitude": 120}], "faults[0].magnitude: a loss is 0..100"),
    ([{"kind": "loss"}], "faults[0].magnitude: missing"),
    ([{"kind": "corrupt", "target": "encoders"}], "faults[0].mode: encoders frames carry no"),
    ([{"kind": "stall", "start_s": 1}], "faults[0].duration_s: stall needs a duration"),
    ([{"kind": "rider", "mode": "slow"}], "faults[0].mode: must be one of stop, freeze"),
    ({"kind": "gap"}, "faults: must be an array of tables"),
])
def test_parse_errors_name_the_key_path(items: object, message: str) -> None:
    with pytest.raises(ValueError) as err:
        parse_faults(items, "faults")
    assert str(err.value).startswith(message), str(err.value)


def test_option_errors_name_the_option() -> None:
    with pytest.raises(ValueError, match="--fault 'gap:imu': 'imu' is not key=value"):
        parse_fault_option("gap:imu")


# ---------------------------------------------------------------------- kinds
def test_no_fault_leaves_the_send_path_alone() -> None:
    sent, _, inj = run([], samples=5)
    assert not inj.intercepting and [len(s) for s in sent] == [8, 5, 5, 5, 5]


def test_gap_drops_the_target_frames_in_the_window_and_logs_it() -> None:
    sent, _, inj = run(["gap:target=imu,start_s=0.01,duration_s=0.01"], samples=20)
    assert [imu_count(s) for s in sent] == [3] * 5 + [0] * 5 + [3] * 10
    assert all(ids(s).count(ENC[0]) == 1 for s in sent)
    assert [(e["event"], e["sample"]) for e in inj.events] == [("start", 5), ("end", 10)]
    assert inj.summary()[0]["frames_affected"] == 15


def test_permanent_gap_of_one_encoder() -> None:
    sent, _, _ = run(["gap:target=encoder_right,start_s=0.1"], samples=100)
    assert all(ENC[1] not in ids(s) for s in sent[50:]) and all(ENC[1] in ids(s)
                                                                  for s in sent[:50])


def test_loss_is_seeded_and_near_its_rate() -> None:
    spec = "loss:target=imu,start_s=0,duration_s=10,magnitude=20,seed={}"
    a, _, _ = run([spec.format(1)], samples=1000)
    b, _, _ = run([spec.format(1)], samples=1000)
    c, _, _ = run([spec.format(2)], samples=1000)
    kept = [imu_count(s) for s in a]
    assert kept == [imu_count(s) for s in b] and kept != [imu_count(s) for s in c]
    assert 0.17 < 1.0 - sum(kept) / 3000 < 0.23


def test_loss_per_sample_drops_whole_samples() -> None:
    sent, _, _ = run(["loss:target=imu,start_s=0,duration_s=10,magnitude=50,per=sample"])
    assert {imu_count(s) for s in sent} == {0, 3}


def test_delay_by_whole_samples_keeps_the_order() -> None:
    sent, _, _ = run(["delay:target=encoder_left,start_s=0.1,duration_s=0.1,magnitude=4"])
    # Sample 60's frame (held 4 ms = 2 periods) goes out in sample 62, after 62's own frames.
    assert [pos(m) for m in sent[62] if m.arbitration_id == ENC[0]] == [60.0]
    assert ENC[0] not in ids(sent[50]) and ENC[0] not in ids(sent[51])
    # After the window the held frames go first: a new frame queues behind them (order kept).
    assert [pos(m) for m in sent[100] if m.arbitration_id == ENC[0]] == [98.0]
    assert [pos(m) for m in sent[101] if m.arbitration_id == ENC[0]] == [99.0, 100.0, 101.0]
    assert [pos(m) for m in sent[102] if m.arbitration_id == ENC[0]] == [102.0]


def test_delay_shorter_than_a_period_moves_the_frame_behind_its_sample() -> None:
    sent, _, _ = run(["delay:target=encoders,start_s=0.1,duration_s=0.1,magnitude=1"])
    assert ids(sent[60])[-2:] == list(ENC) and ids(sent[60])[:3] == list(IMU_IDS)


def test_jitter_keeps_the_order_and_bounds_the_hold() -> None:
    sent, _, _ = run(["jitter:target=encoder_left,start_s=0,duration_s=10,magnitude=3,seed=4"],
                     samples=300)
    order = [(k, pos(m)) for k, s in enumerate(sent) for m in s if m.arbitration_id == ENC[0]]
    assert [p for _, p in order] == [float(k) for k in range(len(order))]
    assert len(order) >= 298
    assert all(k - p <= 2 for k, p in order) and any(k > p for k, p in order)


def test_reorder_lets_frames_overtake() -> None:
    sent, _, _ = run(["reorder:target=imu,start_s=0,duration_s=10,magnitude=3,seed=1"])
    flat = [m.arbitration_id for s in sent for m in s if m.arbitration_id in IMU_IDS]
    natural = list(IMU_IDS) * (len(flat) // 3)
    assert len(flat) >= 597 and flat != natural[:len(flat)]


def test_skew_spreads_the_three_imu_frames() -> None:
    sent, _, _ = run(["skew:target=imu,start_s=0.1,duration_s=0.002,magnitude=4"])
    assert ids(sent[50]).count(IMU_IDS[0]) == 1 and IMU_IDS[1] not in ids(sent[50])
    assert ids(sent[51]).count(IMU_IDS[1]) == 2  # sample 50's TX2 (2 ms late), then 51's own
    # Sample 50's TX3 (4 ms late) goes out in 52; 51's and 52's queue behind it (order kept).
    assert IMU_IDS[2] not in ids(sent[51]) and ids(sent[52]).count(IMU_IDS[2]) == 3
    assert ids(sent[53]).count(IMU_IDS[2]) == 1


@pytest.mark.parametrize("mode", ["crc", "dlc"])
def test_corrupt_burst_of_n_frames(mode: str) -> None:
    sent, _, _ = run([f"corrupt:target=imu,start_s=0.1,magnitude=3,mode={mode}"])
    frames = [m for s in sent[50:] for m in s if m.arbitration_id in IMU_IDS]
    assert [crc_ok(m) for m in frames[:4]] == [False, False, False, True]
    assert all(crc_ok(m) for m in frames[3:])
    if mode == "dlc":
        assert [len(m.data) for m in frames[:4]] == [7, 7, 7, 8]


@pytest.mark.parametrize(("kind", "value"), [("nan", "nan"), ("nan", "inf"),
                                             ("spike", "1000")])
def test_signal_faults_set_vel_estimate(kind: str, value: str) -> None:
    sent, _, _ = run([f"{kind}:target=encoder_left,start_s=0.1,value={value}"])
    vel = [DB.decode_message(m.arbitration_id, bytes(m.data))["Vel_Estimate"]
           for s in sent[49:53] for m in s if m.arbitration_id == ENC[0]]
    assert vel[0] == 1.0 and vel[2:] == [1.0, 1.0]
    assert (math.isnan(vel[1]) if value == "nan" else vel[1] == float(value))


def test_spike_on_an_imu_signal_keeps_a_valid_crc() -> None:
    sent, _, _ = run(["spike:target=imu,start_s=0.1,signal=PITCH_RATE,value=100"])
    tx3 = next(m for m in sent[50] if m.arbitration_id == IMU_IDS[2])
    assert crc_ok(tx3)
    assert DB.decode_message(tx3.arbitration_id, bytes(tx3.data))["PITCH_RATE"] == \
        pytest.approx(100.0, abs=0.01)


def test_freeze_repeats_the_last_imu_frames() -> None:
    sent, _, _ = run(["freeze:target=imu,start_s=0.1,duration_s=0.01"])
    before = [bytes(m.data) for m in sent[49] if m.arbitration_id in IMU_IDS]
    for s in sent[50:55]:
        assert [bytes(m.data) for m in s if m.arbitration_id in IMU_IDS] == before
    assert [bytes(m.data) for m in sent[55] if m.arbitration_id in IMU_IDS] != before


def test_duplicate_sends_every_frame_twice() -> None:
    sent, _, _ = run(["duplicate:target=all,start_s=0.1,duration_s=0.004"])
    assert len(sent[51]) == 2 * len(sent[49]) and len(sent[52]) == len(sent[49])


@pytest.mark.parametrize("mode", ["dlc_mismatch", "garbage"])
def test_malformed(mode: str) -> None:
    raw: list[bytes] = []
    sent, _, _ = run([f"malformed:target=bus,start_s=0.1,mode={mode}"], raw=raw)
    odd = [m for s in sent for m in s if m.dlc != len(m.data)]
    if mode == "dlc_mismatch":
        assert len(odd) == 1 and odd[0].dlc == 8 and len(odd[0].data) == 7 and not raw
    else:
        assert not odd and len(raw) == 1


def test_spoofed_heartbeat_carries_an_error_in_closed_loop() -> None:
    sent, _, _ = run(["spoof:target=heartbeat_right,start_s=0.1"])
    spoofed = [m for m in sent[50] if m.arbitration_id == HB[1]]
    hb = DB.decode_message(HB[1], bytes(spoofed[-1].data), decode_choices=False)
    assert hb["Axis_Error"] == 0x40 and hb["Axis_State"] == 8
    assert sum(ids(s).count(HB[1]) for s in sent) == 4 + 1  # 4 real ones, one spoofed


def test_plant_kinds_call_the_plant() -> None:
    sent, plant, _ = run([
        "drive_error:target=axis_left,start_s=0.1,axis_error=0x100",
        "drive_dead:target=axis_right,start_s=0.2,duration_s=0.1",
        "push:target=vehicle,start_s=0.1,duration_s=0.05,magnitude=30",
        "load:target=vehicle,start_s=0.3,magnitude=40"], samples=200)
    assert plant.calls == [("fail", (0, 0x100)), ("push", 30.0), ("push", 0.0),
                           ("dead", (1, True)), ("dead", (1, False)), ("load", 40.0)]
    assert all(ENC[1] not in ids(s) and HB[1] not in ids(s) for s in sent[100:150])
    assert ENC[1] in ids(sent[150])


def test_flood_at_its_rate() -> None:
    sent, _, _ = run(["flood:target=bus,start_s=0.1,duration_s=0.1,magnitude=1500,id=0"])
    assert sum(ids(s).count(0) for s in sent) == 150  # 1500 /s for 0.1 s
    assert ids(sent[50]).count(0) in (3, 2)


@pytest.mark.parametrize("mode", ["stop", "freeze", "corrupt"])
def test_rider(mode: str) -> None:
    sent, _, _ = run([f"rider:target=rider,start_s=0.1,duration_s=0.1,mode={mode}"])
    window = [m for s in sent[50:100] for m in s if m.arbitration_id == RIDER_CMD_ID]
    before = next(m for m in sent[40] if m.arbitration_id == RIDER_CMD_ID)
    if mode == "stop":
        assert window == []
    elif mode == "freeze":
        assert len(window) == 5 and all(bytes(m.data) == bytes(before.data) for m in window)
    else:
        assert len(window) == 5 and not any(crc_ok(m) for m in window)
    after = next(m for m in sent[100] if m.arbitration_id == RIDER_CMD_ID)
    assert crc_ok(after)


def test_rider_disable_sends_valid_frames_with_enable_0() -> None:
    sent, _, _ = run(["rider:target=rider,start_s=0.1,duration_s=0.1,mode=disable"])
    window = [m for s in sent[50:100] for m in s if m.arbitration_id == RIDER_CMD_ID]
    decoded = [DB.decode_message(RIDER_CMD_ID, bytes(m.data)) for m in window]
    assert len(window) == 5 and all(crc_ok(m) for m in window)
    assert [d["ENABLE"] for d in decoded] == [0] * 5
    assert [d["ALIVE_CNT"] for d in decoded] == [5, 6, 7, 8, 9]  # the counter goes on
    assert all(d["SPEED_CMD"] == pytest.approx(0.8) for d in decoded)
    after = next(m for m in sent[100] if m.arbitration_id == RIDER_CMD_ID)
    assert DB.decode_message(RIDER_CMD_ID, bytes(after.data))["ENABLE"] == 1


def test_a_stand_fault_opens_before_the_release() -> None:
    plant = _Plant()
    faults = [parse_fault_option("drive_dead:target=axis_right,stand=1"),
              parse_fault_option("drive_error:target=axis_left,start_s=0")]
    inj = FaultInjector(faults, DT_S, (0, 1), lambda m: None, plant, lockstep=True)
    inj.begin_sample(0, None, 0.0)  # on the stand: only the stand fault
    assert plant.calls == [("dead", (1, True))]
    assert [(e["event"], e["t_s"], e["sample"]) for e in inj.events] == [("start", None, 0)]
    inj.begin_sample(1, None, 0.0)
    inj.begin_sample(2, 0.0, 0.0)  # released
    assert plant.calls == [("dead", (1, True)), ("fail", (0, 0x40))]


def test_realtime_holds_by_monotonic_time() -> None:
    plant = _Plant()
    out: list[can.Message] = []
    inj = FaultInjector([FaultSpec("delay", "imu", 0.0, None, 3.0, "ms")], DT_S, (0, 1),
                        out.append, plant, lockstep=False)
    inj.begin_sample(0, 0.0, 10.0)
    msg = can.Message(arbitration_id=IMU_IDS[0], data=bytes(8), is_extended_id=False)
    inj.on_send(msg, 10.0)
    assert out == [] and inj.next_release_mono_s == pytest.approx(10.003)
    inj.release_due(10.002)
    assert out == []
    inj.release_due(10.0031)
    assert len(out) == 1 and inj.next_release_mono_s == math.inf

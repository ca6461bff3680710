"""Late IMU samples (issue 16, a delayed sample is a timing anomaly): the reader knows a sample's
age from MSG_CNT and the sensor period, the predictor carries it forward to now with the model
and the torques applied since, and a delayed stream is ridden through at bus level (lockstep
rig, fig3 riding)."""

from __future__ import annotations

import math

import can
import numpy as np
import pytest
from lockstep_rig import RunResult, run_lockstep

from etwrv_can.codec import Codec
from firmware_py.control.config import ControlConfig
from firmware_py.imu_reader import ImuReader
from firmware_py.predictor import SamplePredictor
from firmware_py.signals import Measurements
from plant_emulator.imu_tx import ImuTx

CODEC = Codec()
PERIOD_S = 0.002
G = 9.80665


def _frames(tx: ImuTx, gyro_y: float) -> list[can.Message]:
    m = Measurements()
    m.gyro_y_rad_s = gyro_y
    m.accel_z_m_s2 = G
    return [can.Message(arbitration_id=f.arbitration_id, data=bytes(f.data),
                        is_extended_id=False) for f in tx.encode(m)]


def _reader(max_age_s: float = 0.2) -> tuple[ImuReader, ImuTx]:
    return ImuReader(CODEC, Measurements(), sample_period_s=PERIOD_S,
                     max_age_s=max_age_s), ImuTx(CODEC)


def _feed(rx: ImuReader, frames: list[can.Message], t_s: float) -> None:
    for f in frames:
        rx.on_frame(f, t_s)


def test_on_time_stream_has_age_zero_and_a_delayed_one_its_delay() -> None:
    rx, tx = _reader()
    k = 0
    for k in range(20):
        _feed(rx, _frames(tx, 0.0), k * PERIOD_S)
        assert rx.sample_age_s == pytest.approx(0.0, abs=1e-9)
    # From here every sample is held 10 periods (20 ms): nothing for 10 periods, then the
    # samples come on in order, each 20 ms old.
    held = [_frames(tx, 0.0) for _ in range(30)]
    for j, frames in enumerate(held):
        _feed(rx, frames, (k + 1 + j + 10) * PERIOD_S)
        assert rx.sample_age_s == pytest.approx(10 * PERIOD_S, rel=0.01), j
    assert rx.aged == 30 and rx.too_old == 0 and rx.errors_total == 0
    assert rx.timing()["aged"] == 30


def test_a_gap_with_lost_samples_is_not_mistaken_for_a_delay() -> None:
    rx, tx = _reader()
    for k in range(5):
        _feed(rx, _frames(tx, 0.0), k * PERIOD_S)
    for _ in range(20):
        _frames(tx, 0.0)  # 20 samples lost (more than the 16 the counter can tell apart)
    _feed(rx, _frames(tx, 0.0), 25 * PERIOD_S)
    assert rx.sample_age_s == pytest.approx(0.0, abs=1e-9)
    assert rx.missed_samples == 20 - 16  # the counter's own (informational) view
    assert rx.aged == 0


def test_a_stall_of_the_reader_keeps_the_newest_sample_fresh() -> None:
    """The controller's own lateness: 25 queued samples read at once; the newest is now."""
    rx, tx = _reader()
    _feed(rx, _frames(tx, 0.0), 0.0)
    for _ in range(25):
        _feed(rx, _frames(tx, 0.0), 25 * PERIOD_S)
    assert rx.sample_age_s == pytest.approx(0.0, abs=1e-9)


def _stamped(tx: ImuTx, wall_s: float) -> list[can.Message]:
    frames = _frames(tx, 0.0)
    for f in frames:
        f.timestamp = wall_s
    return frames


WALL0_S = 1.8e9  # the receive stamps' clock (time.time) at our monotonic 0


@pytest.mark.parametrize("stamps", [True, False])
def test_a_backlog_read_in_a_burst_is_timed_by_its_receive_stamps(stamps: bool) -> None:
    """Start-up: 140 samples queued while the process got ready, read in one burst 0.28 s on,
    the socket full so that the next 15 were dropped, then the stream on time. On the read
    time alone the burst anchors the age at the read, the 16-sample jump after it aliases,
    and every later sample looks 30 ms old for good (measured in real time: 2.4-8 ms for a
    whole run); on the kernel's receive stamps the stream is on time again at once."""
    now = [0.0]
    rx = ImuReader(CODEC, Measurements(), sample_period_s=PERIOD_S, max_age_s=0.2,
                   receive_stamps=stamps, wall_clock=lambda: WALL0_S + now[0],
                   clock=lambda: now[0])
    tx = ImuTx(CODEC)
    latency_s = 1e-4
    now[0] = 0.28
    for k in range(140):
        for f in _stamped(tx, WALL0_S + k * PERIOD_S + latency_s):
            rx.on_frame(f, now[0])
    for _ in range(15):
        tx.encode(Measurements())  # dropped by the full socket
    for k in range(155, 400):
        now[0] = k * PERIOD_S + latency_s
        for f in _stamped(tx, WALL0_S + now[0]):
            rx.on_frame(f, now[0])
    if stamps:
        assert rx.sample_age_s == pytest.approx(0.0, abs=1e-6)
        assert rx.too_old == 40 and rx.aged == 100  # the backlog: older than 0.2 s, or aged
    else:
        assert rx.sample_age_s == pytest.approx(15 * PERIOD_S, abs=2 * latency_s)


def test_a_preemption_after_the_hand_over_does_not_date_a_frame_early() -> None:
    """The loop reads its clock when recv returns and hands the frame over; a process
    preempted before the reader looks at the stamp (beside a CPU hog: 4-7 ms) read the wall
    clock that much later, dated the sample that much too early, and, since the age estimate
    never runs ahead of an arrival, every later on-time sample looked 4.4 ms old for the rest
    of the run (real time, 4 of 10 runs beside a hog: all carried forward). The stamp is put
    on our clock with both clocks read back to back."""
    clock = [0.0]  # the true time: our monotonic clock; the wall clock is WALL0_S ahead
    rx = ImuReader(CODEC, Measurements(), sample_period_s=PERIOD_S, max_age_s=0.2,
                   receive_stamps=True, wall_clock=lambda: WALL0_S + clock[0],
                   clock=lambda: clock[0])
    tx = ImuTx(CODEC)
    latency_s = 1e-4
    for k in range(200):
        sent_s = k * PERIOD_S
        handed_over_s = sent_s + latency_s
        frames = _stamped(tx, WALL0_S + sent_s)
        for i, f in enumerate(frames):
            clock[0] = handed_over_s
            if k == 100 and i == len(frames) - 1:
                clock[0] += 0.0044  # preempted between the hand-over and the reader
            rx.on_frame(f, handed_over_s)
        if k > 100:
            assert rx.sample_age_s == pytest.approx(latency_s, abs=1e-6), k
    assert rx.aged == 0


def test_a_moved_sensor_time_base_is_re_anchored_and_a_delay_is_not() -> None:
    """A paused sensor (the emulator pauses plant and sensor after a stall over 20 ms): 47.6 ms
    of silence, then the next counter on a new time base. No whole number of periods fits, so
    the reader re-anchors (``regrid``) instead of taking 16 lost samples and a 15.6 ms delay
    for every later sample. A delay's onset (22 ms of silence, the next counter, then every
    sample 20 ms late) fits one period and stays a delay."""
    rx, tx = _reader()
    t = 0.0
    for k in range(10):
        t = k * PERIOD_S
        _feed(rx, _frames(tx, 0.0), t)
    t += 0.0496
    for _ in range(50):
        _feed(rx, _frames(tx, 0.0), t)
        assert rx.sample_age_s == pytest.approx(0.0, abs=1e-9)
        t += PERIOD_S
    assert rx.regrid == 1 and rx.aged == 0 and rx.timing()["regrid"] == 1
    t += 0.020
    for _ in range(30):
        _feed(rx, _frames(tx, 0.0), t)
        t += PERIOD_S
    assert rx.sample_age_s == pytest.approx(0.020, abs=5e-5)  # less the 200 ppm creep
    assert rx.regrid == 1 and rx.aged == 30


def test_a_sample_older_than_the_bound_is_not_used() -> None:
    rx, tx = _reader(max_age_s=0.015)  # 7.5 periods
    _feed(rx, _frames(tx, 0.0), 0.0)
    _feed(rx, _frames(tx, 0.0), 11 * PERIOD_S)  # 10 periods old
    assert rx.too_old == 1 and rx.sample_seq == 1


def test_carry_forward_integrates_the_model_over_the_age() -> None:
    cfg = ControlConfig()
    p = SamplePredictor(cfg, PERIOD_S)
    p.start(0.0, 0.0, 0.0)
    pitch, torque = 0.02, 30.0
    for _ in range(10):  # ten on-time cycles at a constant pitch estimate and torque
        m0 = Measurements()
        m0.accel_z_m_s2 = G
        assert not p.fill(m0, True, True, True, PERIOD_S, False, 0.0)
        p.learn(torque, pitch, 0.0, 0.0, True, True, PERIOD_S)
    m = Measurements()
    m.gyro_y_rad_s = 0.1
    m.accel_z_m_s2 = G
    assert not p.fill(m, True, True, True, PERIOD_S, False, 4 * PERIOD_S)
    acc = p.a43 * pitch + p.b4 * torque + p.dist_pitch_rad_s2
    assert p.carried and m.gyro_y_rad_s == pytest.approx(0.1 + 4 * PERIOD_S * acc)
    dpitch = sum(PERIOD_S * (0.1 + (i + 1) * PERIOD_S * acc) for i in range(4))
    assert math.atan2(-m.accel_x_m_s2, m.accel_z_m_s2) == pytest.approx(dpitch)
    dist = p.dist_pitch_rad_s2
    pred_rate = p._pred_rate
    p.learn(torque, pitch, m.gyro_y_rad_s, 0.0, True, True, PERIOD_S)
    # A carried sample's residual (against the prediction from the last real sample) is
    # learnt like any other: d_ω moves by β·residual/dt.
    beta = PERIOD_S / (p.disturbance_time_constant_s + PERIOD_S)
    assert p.learnt_rate and p.learnt_speed
    assert p.dist_pitch_rad_s2 == pytest.approx(
        dist + beta * (m.gyro_y_rad_s - pred_rate) / PERIOD_S)
    m2 = Measurements()
    m2.gyro_y_rad_s = 0.1
    p.fill(m2, True, True, True, PERIOD_S, False, 0.0)
    assert not p.carried and m2.gyro_y_rad_s == 0.1  # an on-time sample is untouched


START_S = 3.0  # riding at 0.8 m/s


@pytest.fixture(scope="module")
def baseline() -> RunResult:
    return run_lockstep(duration_s=6.0)


def _window_max_pitch_deg(run: RunResult) -> float:
    w = (run.t_s >= START_S) & (run.t_s <= START_S + 2.5)
    return float(np.degrees(np.max(np.abs(run.pitch_rad[w]))))


@pytest.mark.parametrize("delay_ms", [4, 20, 30])
def test_a_delayed_imu_stream_is_ridden_through(delay_ms: int, baseline: RunResult) -> None:
    run = run_lockstep(faults=(f"delay:target=imu,start_s={START_S},duration_s=2.0,"
                               f"magnitude={delay_ms}",), duration_s=6.0)
    assert run.states_seen() == {"RUNNING"}  # no torque cut, no degradation
    assert run.ctrl.safety.fault == 0 and run.ctrl.imu.errors_total == 0
    assert run.ctrl.imu.aged >= 990 and run.ctrl.predictor.carried_samples >= 990
    assert _window_max_pitch_deg(run) <= _window_max_pitch_deg(baseline) + 1.0
    assert np.all(np.isfinite(run.torque_nm)) and np.max(np.abs(run.torque_nm)) <= 50.0
    assert abs(run.speed_m_s[-1] - baseline.speed_m_s[-1]) < 0.1


@pytest.mark.parametrize("backend", ["float", "fixed"])
def test_a_constant_delay_still_teaches_the_predictor_its_disturbance(backend: str) -> None:
    """A constant transport delay (a USB-CAN adapter, a gateway) makes every sample late, so
    every one is carried forward. Learning only from on-time samples froze the disturbance at
    its value at the delay's onset for the rest of the run (0.127 against 0.338 m/s² learnt
    without the delay); a carried sample's residual against the prediction from the last
    real one is the measured samples' own residuals, late, and is learnt
    (firmware_py/predictor.py)."""
    seen: dict[str, float] = {}

    def observe(emu, ctrl) -> None:  # type: ignore[no-untyped-def]
        p = ctrl.predictor
        seen["dv"], seen["dw"] = float(p.dist_speed_m_s2), float(p.dist_pitch_rad_s2)
        if abs(emu.sim.t_s - 0.5) < 1e-3:
            seen["dv_onset"] = seen["dv"]

    on_time = run_lockstep(duration_s=3.0, backend=backend, on_cycle=observe)
    learnt = dict(seen)
    late = run_lockstep(faults=("delay:target=imu,start_s=0.5,duration_s=10,magnitude=4",),
                        duration_s=3.0, backend=backend, on_cycle=observe)
    assert late.ctrl.predictor.carried_samples >= 1200  # every sample from the onset on
    assert on_time.ctrl.predictor.carried_samples == 0
    assert abs(learnt["dv"] - learnt["dv_onset"]) > 0.1  # there is something to learn
    assert abs(seen["dv"] - learnt["dv"]) < 0.02 and abs(seen["dw"] - learnt["dw"]) < 0.02

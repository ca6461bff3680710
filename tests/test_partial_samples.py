"""An IMU sample that has its TX2 frame is still the tilt filter's sample.

TX2 carries the x specific force (the accelerometer's tilt axis) and the roll rate; TX1 the yaw
rate and the y specific force, TX3 the pitch rate and the z specific force (about g cos θ).
With frames lost independently with p, a whole sample is lost with 1 - (1 - p)^3 and its TX2
with p: at 5 %, 14 % against 5 %; at 20 %, 49 % against 20 %. A cycle at its deadline without a
complete sample takes such a partial one (ImuReader.take_partial): the missing frames' values
are the last sample's, and a missing pitch rate is the predictor's (SamplePredictor.fill,
``pitch_rate_held``). Every cycle that does so is a real accelerometer pull instead of a
predicted cycle (docs/safety.md, "Speed tracking under IMU loss").
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
from pathlib import Path

import can
import numpy as np
import pytest

from etwrv_can.codec import Codec
from firmware_py.app_stats import app_stats
from firmware_py.imu_reader import ImuReader
from firmware_py.signals import Measurements
from plant_emulator.imu_tx import ImuTx

sys.path.insert(0, str(Path(__file__).resolve().parent))
from lockstep_rig import run_lockstep
from test_imu_protocol import Pair, copy, sample

from etwrv.faults.matrix import case_scenario, load_matrix

G = 9.80665
CODEC = Codec()


def _first(p: Pair) -> None:
    """One complete sample (yaw rate 0.4 rad/s, ay 1.5 m/s²), read by a cycle."""
    p.feed(p.frames(sample(gz=0.4, ay=1.5, gy=0.1, ax=0.2)))
    assert p.rx.sample_seq == 1
    p.rx.mark_read()


def test_a_sample_without_tx1_is_taken_with_the_last_yaw_rate() -> None:
    p = Pair()
    _first(p)
    f = p.frames(sample(gz=-0.9, ay=-2.0, gy=0.3, gx=0.05, ax=-0.7, az=9.5))
    p.feed([f[1], f[2]])  # TX1 lost
    assert p.rx.sample_seq == 1  # not complete: not taken on the frames alone
    assert p.rx.take_partial(p.t + 0.0005)
    m = p.meas
    assert p.rx.sample_seq == 2 and p.rx.partial_samples == 1
    assert m.gyro_y_rad_s == pytest.approx(0.3, abs=1e-4)  # TX3: real
    assert m.accel_z_m_s2 == pytest.approx(9.5, abs=2e-3)
    assert m.accel_x_m_s2 == pytest.approx(-0.7, abs=2e-3)  # TX2: real
    assert m.gyro_x_rad_s == pytest.approx(0.05, abs=1e-4)
    assert m.gyro_z_rad_s == pytest.approx(0.4, abs=1e-4)  # TX1: the last sample's
    assert not p.rx.pitch_rate_held
    assert m.accel_y_m_s2 == pytest.approx(1.5, abs=2e-3)
    assert p.rx.missed_samples == 0 and p.rx.errors_total == 0 and p.rx.timing_total == 0
    p.rx.mark_read()
    p.feed([f[0]])  # its TX1 after all: a late frame, not a frozen counter
    assert p.rx.late == 1 and p.rx.repeated_counter == 0 and p.rx.sample_seq == 2
    assert not p.rx.take_partial(p.t)  # nothing pending
    g = p.frames(sample(gz=0.2, gy=0.25))
    p.feed(g)  # the next whole sample as usual
    assert p.rx.sample_seq == 3 and p.meas.gyro_z_rad_s == pytest.approx(0.2, abs=1e-4)
    p.feed([g[2]])  # a real frozen counter is still that
    assert p.rx.repeated_counter == 1


def test_a_sample_without_tx3_is_taken_with_its_pitch_rate_marked_held() -> None:
    p = Pair()
    _first(p)
    f = p.frames(sample(gz=-0.9, gy=0.3, ax=-0.7, az=9.5))
    p.feed([f[0], f[1]])  # TX3 lost
    assert p.rx.take_partial(p.t) and p.rx.pitch_rate_held
    m = p.meas
    assert m.accel_x_m_s2 == pytest.approx(-0.7, abs=2e-3)  # TX2: real
    assert m.gyro_z_rad_s == pytest.approx(-0.9, abs=1e-4)  # TX1: real
    assert m.gyro_y_rad_s == pytest.approx(0.1, abs=1e-4)  # TX3: the last sample's
    assert m.accel_z_m_s2 == pytest.approx(G, abs=2e-3)
    p.rx.mark_read()
    p.feed([f[2]])  # the lost TX3 after all
    assert p.rx.late == 1 and p.rx.repeated_counter == 0
    p.feed(p.frames(sample(gy=0.2)))
    assert p.rx.sample_seq == 3 and not p.rx.pitch_rate_held


def test_no_partial_sample_without_tx2() -> None:
    for kept in ((0, 2), (0,), (2,)):
        p = Pair()
        _first(p)
        f = p.frames(sample(gy=0.3))
        p.feed([f[i] for i in kept])
        assert not p.rx.take_partial(p.t) and p.rx.sample_seq == 1, kept
    p = Pair()
    _first(p)
    p.feed([p.frames(sample(ax=0.5))[1]])  # TX2 alone: taken, both others held
    assert p.rx.take_partial(p.t) and p.rx.pitch_rate_held
    assert p.meas.accel_x_m_s2 == pytest.approx(0.5, abs=2e-3)
    assert p.meas.gyro_z_rad_s == pytest.approx(0.4, abs=1e-4)


def test_no_partial_sample_over_an_unread_one_or_before_the_first() -> None:
    p = Pair()
    f = p.frames(sample(gy=0.3))
    p.feed([f[1], f[2]])
    assert not p.rx.take_partial(p.t)  # no sample yet to hold TX1's values from
    p = Pair()
    _first(p)
    p.feed(p.frames(sample(gy=0.2)))  # a whole sample no cycle has read yet
    f = p.frames(sample(gy=0.3))
    p.feed([f[1], f[2]])
    assert not p.rx.take_partial(p.t)  # the cycle reads the whole one
    assert p.rx.sample_seq == 2 and p.meas.gyro_y_rad_s == pytest.approx(0.2, abs=1e-4)


def test_the_newest_partial_sample_is_taken_and_a_stale_one_never() -> None:
    p = Pair()
    _first(p)
    a = p.frames(sample(gy=0.2))
    b = p.frames(sample(gy=0.3))
    p.feed([a[1], a[2], b[1], b[2]])  # two samples without TX1
    assert p.rx.take_partial(p.t)
    assert p.meas.gyro_y_rad_s == pytest.approx(0.3, abs=1e-4) and p.rx.missed_samples == 1
    p.rx.mark_read()
    c = p.frames(sample(gy=0.1))
    p.feed([c[1], c[2]])
    assert not p.rx.take_partial(p.t + 0.5)  # older than the counter window: ambiguous


def test_a_partial_sample_is_as_old_as_its_frames_not_the_read() -> None:
    """Its age is that of a sample its newest frame completed: read a period later (a lockstep
    cycle reads at the next marker), it is not an aged sample to carry forward."""
    meas = Measurements()
    rx = ImuReader(CODEC, meas, sample_period_s=0.002)
    tx = ImuTx(CODEC)
    for f in tx.encode(sample(gy=0.1)):
        rx.on_frame(copy(f), 0.0001)
    rx.mark_read()
    f = [copy(x) for x in tx.encode(sample(gy=0.2))]
    rx.on_frame(f[0], 0.0021)
    rx.on_frame(f[1], 0.0022)  # TX3 lost
    assert rx.take_partial(0.0040)
    assert rx.aged == 0 and rx.sample_age_s < 0.0005 and rx.sample_stamp_s == 0.0022


def test_a_late_frame_of_a_partial_sample_holds_partial_samples_off() -> None:
    p = Pair()
    _first(p)
    f = p.frames(sample(gy=0.3, az=9.0))
    p.feed([f[0], f[1]])
    assert p.rx.take_partial(p.t)
    p.rx.mark_read()
    p.feed([f[2]])  # late, not lost: its values are the next ones held
    assert p.rx.late == 1
    g = p.frames(sample(gy=0.9))
    p.feed([g[0], g[1]])
    assert not p.rx.take_partial(p.t + 0.005)  # within partial_holdoff_s
    p.t += 0.1
    h = p.frames(sample(gy=0.9))
    p.feed([h[0], h[1]])
    assert p.rx.take_partial(p.t)  # after it
    assert p.meas.gyro_y_rad_s == pytest.approx(0.3, abs=1e-4)  # the late TX3's, held
    assert p.meas.accel_z_m_s2 == pytest.approx(9.0, abs=2e-3)


def test_a_skewed_stream_is_read_as_whole_samples_not_partial_ones() -> None:
    """The campaign's skew (TX2 one period late, TX3 two): a cycle each period, a partial
    sample only where no whole one came. Only the first cycles of the skew take one; from
    its late TX3 on, every cycle has a whole (older, carried-forward) sample."""
    meas = Measurements()
    rx = ImuReader(CODEC, meas, sample_period_s=0.002, counter_window_s=0.008)
    tx = ImuTx(CODEC)
    period = 0.002
    frames: list[tuple[float, can.Message]] = []
    for k in range(400):
        skew = (0.0, period, 2 * period) if k >= 20 else (0.0, 0.0, 0.0)
        for i, f in enumerate(tx.encode(sample(gy=0.1 * math.sin(0.05 * k)))):
            frames.append((k * period + 0.0001 * (i + 1) + skew[i], copy(f)))
    frames.sort(key=lambda x: x[0])
    j = 0
    whole = 0
    for k in range(1, 400):
        now = k * period + 0.001
        while j < len(frames) and frames[j][0] <= now:
            rx.on_frame(frames[j][1], frames[j][0])
            j += 1
        if rx.sample_seq == rx._read_seq:
            rx.take_partial(now)
        elif k > 60:
            whole += 1
        rx.mark_read()
    assert 0 < rx.partial_samples <= 2 and rx.late >= 1
    assert whole >= 330  # every cycle from the holdoff's end on
    assert rx.skewed > 300 and rx.errors_total == 0


def _loss_runs(partial: bool, monkeypatch: pytest.MonkeyPatch
               ) -> tuple[float, int, int, int]:
    """Standing, 5 % of IMU frames lost (the campaign's case), seeds 3-6: the mean speed RMS
    error from the onset (mm/s), the predicted cycles, the partial samples taken and the
    cycles whose pitch rate was the prediction (a partial sample without TX3)."""
    case = next(c for c in load_matrix() if c.name == "loss-imu-5pct-standing")
    (spec,) = case.faults
    if not partial:
        monkeypatch.setattr(ImuReader, "take_partial", lambda self, now_s: False)
    rms = []
    predicted = taken = 0
    rate_predicted = [0]

    def on_cycle(emu, ctrl) -> None:  # type: ignore[no-untyped-def]
        rate_predicted[0] += ctrl.predictor.rate_predicted

    for seed in (3, 4, 5, 6):
        scenario = dataclasses.replace(case_scenario(case), seed=seed)
        fault = (f"{spec.kind}:target={spec.target},start_s={spec.start_s},"
                 f"duration_s={spec.duration_s},magnitude={spec.magnitude},seed={seed}")
        run = run_lockstep(faults=(fault,), duration_s=scenario.duration_s, scenario=scenario,
                           on_cycle=on_cycle)
        w = run.t_s >= case.onset_s
        rms.append(float(np.sqrt(np.mean(run.speed_m_s[w] ** 2))) * 1e3)
        predicted += run.ctrl.predicted_cycles
        taken += run.ctrl.hw.imu.partial_samples
        stats = app_stats(run.ctrl)
        assert stats["imu_partial"] == run.ctrl.hw.imu.partial_samples
        assert stats["imu_rejected"] == 0  # lost frames are not sensor errors
    return float(np.mean(rms)), predicted, taken, rate_predicted[0]


@pytest.mark.skipif(os.environ.get("ETWRV_EXPECT_NATIVE") == "1",
                    reason="replaces ImuReader.take_partial, which a compiled class does not "
                           "allow; the compiled reader's own partial samples are the unit tests'")
def test_frame_loss_costs_less_speed_with_partial_samples(monkeypatch: pytest.MonkeyPatch
                                                          ) -> None:
    """Measured on the lockstep rig (both loops in one process, deterministic): 7.02 mm/s
    without partial samples (551 predicted cycles), 5.28 with them (371: 375 taken, 195 of
    them without TX3, their pitch rate the prediction)."""
    with_partial, predicted, taken, held = _loss_runs(True, monkeypatch)
    without, predicted_without, taken_without, held_without = _loss_runs(False, monkeypatch)
    assert taken_without == held_without == 0 and taken > 100 and 0 < held < taken
    # Each partial sample taken is one predicted cycle less, unless its pitch rate was the
    # prediction (a cycle predicted in part).
    assert predicted == predicted_without - taken + held
    assert np.isfinite(with_partial) and with_partial < 0.95 * without


def test_a_held_pitch_rate_is_the_prediction_in_both_backends() -> None:
    """A partial sample without TX3: both predictors put their ω⁻ in the gyro slot, call the
    cycle (partly) predicted and learn no d_ω from it; the rest of the sample is untouched."""
    from test_fixed_predictor import CFG, SPIKE_CYCLE, P, _measure, _truth

    from firmware_py.fixed.predictor import FixedSamplePredictor
    from firmware_py.predictor import SamplePredictor
    from firmware_py.signals import MEASUREMENT_FIELDS, Measurements

    fp, qp = SamplePredictor(CFG, P), FixedSamplePredictor(CFG, P)
    pitch0, rate0, speed0, *_ = _truth(0)
    fp.start(pitch0, rate0, speed0)
    qp.start(pitch0, rate0, speed0)
    held_cycles = 0
    assert SPIKE_CYCLE >= 400  # the agreement check drops nothing here
    for i in range(1, 400):
        held = i > 100 and i % 3 == 0
        ma, mb, m0 = Measurements(), Measurements(), Measurements()
        for m in (ma, mb, m0):
            _measure(i, m)
        dist_before = (fp.dist_pitch_rad_s2, qp.dist_pitch_rad_s2)
        ra = fp.fill(ma, True, True, True, P, False, 0.0, held)
        rb = qp.fill(mb, True, True, True, P, False, 0.0, held)
        assert ra == rb == held and fp.rate_predicted == qp.rate_predicted == held, i
        for f in MEASUREMENT_FIELDS:
            if held and f == "gyro_y_rad_s":
                assert ma.gyro_y_rad_s == fp._pred_rate
                assert abs(ma.gyro_y_rad_s - mb.gyro_y_rad_s) < 1e-5, i
                assert abs(ma.gyro_y_rad_s - m0.gyro_y_rad_s) < 0.05, i  # ω⁻ tracks the ride
            else:
                assert getattr(ma, f) == getattr(m0, f) and abs(getattr(mb, f)
                                                                 - getattr(m0, f)) < 1e-6, f
        pitch, rate, speed, *_, torque = _truth(i)
        if held:
            rate = ma.gyro_y_rad_s
        fp.learn(torque, pitch, rate, speed, True, True, P)
        qp.learn(torque, pitch, rate, speed, True, True, P)
        assert fp.learnt_rate == qp.learnt_rate
        if held:
            held_cycles += 1
            assert not fp.learnt_rate
            assert (fp.dist_pitch_rad_s2, qp.dist_pitch_rad_s2) == dist_before
        elif i > 101 and (i - 1) % 3 == 0:
            assert fp.learnt_rate  # the next real rate learns across the held one
        assert abs(fp.pitch_rate_rad_s - qp.pitch_rate_rad_s * 1.0) < 1e-5
    assert held_cycles > 90

"""An IMU sample that lost only its TX1 frame is still the pitch channel's sample.

TX1 carries the yaw rate and the y specific force; the tilt filter and the balance law need the
pitch rate (TX3) and the x and z specific force (TX2, TX3). With frames lost independently
with p, a whole sample is lost with 1 - (1 - p)^3 and the pitch channel's frames with
1 - (1 - p)^2: at 5 %, 14 % against 10 %; at 20 %, 49 % against 36 %. A cycle at its deadline
without a complete sample takes such a partial one (ImuReader.take_partial); every cycle that
does is a real accelerometer pull instead of a predicted cycle (docs/safety.md, "Speed tracking
under IMU loss").
"""

from __future__ import annotations

import dataclasses
import os
import sys
from pathlib import Path

import numpy as np
import pytest

from firmware_py.imu_reader import ImuReader

sys.path.insert(0, str(Path(__file__).resolve().parent))
from lockstep_rig import run_lockstep
from test_imu_protocol import Pair, sample

from etwrv.faults.matrix import case_scenario, load_matrix

G = 9.80665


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


def test_no_partial_sample_without_tx2_or_tx3() -> None:
    for lost in (1, 2):
        p = Pair()
        _first(p)
        f = p.frames(sample(gy=0.3))
        p.feed([x for i, x in enumerate(f) if i != lost])
        assert not p.rx.take_partial(p.t) and p.rx.sample_seq == 1, lost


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


def _loss_runs(partial: bool, monkeypatch: pytest.MonkeyPatch) -> tuple[float, int, int]:
    """Standing, 5 % of IMU frames lost (the campaign's case), seeds 3-6: the mean speed RMS
    error from the onset (mm/s), the predicted cycles and the partial samples taken."""
    case = next(c for c in load_matrix() if c.name == "loss-imu-5pct-standing")
    (spec,) = case.faults
    if not partial:
        monkeypatch.setattr(ImuReader, "take_partial", lambda self, now_s: False)
    rms = []
    predicted = taken = 0
    for seed in (3, 4, 5, 6):
        scenario = dataclasses.replace(case_scenario(case), seed=seed)
        fault = (f"{spec.kind}:target={spec.target},start_s={spec.start_s},"
                 f"duration_s={spec.duration_s},magnitude={spec.magnitude},seed={seed}")
        run = run_lockstep(faults=(fault,), duration_s=scenario.duration_s, scenario=scenario)
        w = run.t_s >= case.onset_s
        rms.append(float(np.sqrt(np.mean(run.speed_m_s[w] ** 2))) * 1e3)
        predicted += run.ctrl.predicted_cycles
        taken += run.ctrl.hw.imu.partial_samples
    return float(np.mean(rms)), predicted, taken


@pytest.mark.skipif(os.environ.get("ETWRV_EXPECT_NATIVE") == "1",
                    reason="replaces ImuReader.take_partial, which a compiled class does not "
                           "allow; the compiled reader's own partial samples are the unit tests'")
def test_frame_loss_costs_less_speed_with_partial_samples(monkeypatch: pytest.MonkeyPatch
                                                          ) -> None:
    """Measured on the lockstep rig (both loops in one process, deterministic): 7.02 mm/s
    without partial samples (551 predicted cycles), 5.76 with them (371; 180 taken)."""
    with_partial, predicted, taken = _loss_runs(True, monkeypatch)
    without, predicted_without, taken_without = _loss_runs(False, monkeypatch)
    assert taken_without == 0 and taken > 100
    # Each partial sample taken is one predicted cycle less.
    assert predicted == predicted_without - taken
    assert np.isfinite(with_partial) and with_partial < 0.95 * without

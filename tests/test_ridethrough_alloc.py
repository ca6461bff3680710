"""The ride-through's per-cycle work allocates nothing of ours: the predictor (prediction, a late
sample carried forward, the wheel/IMU agreement check) and the IMU reader's age, measured with
etwrv.bench.alloc.net_blocks as tests/test_allocation.py does for the control step."""

from __future__ import annotations

import math

import can
import pytest

from etwrv.bench.alloc import net_blocks
from etwrv_can.codec import Codec
from firmware_py.control.config import ControlConfig
from firmware_py.imu_reader import ImuReader
from firmware_py.predictor import SamplePredictor
from firmware_py.signals import Measurements
from plant_emulator.imu_tx import ImuTx

PERIOD_S = 0.002


@pytest.mark.slow
def test_predictor_fill_and_learn_allocate_nothing_of_ours() -> None:
    p = SamplePredictor(ControlConfig(), PERIOD_S)
    m = Measurements()
    k = [0]

    def one() -> None:
        i = k[0]
        k[0] = i + 1 if i < 96 else 0
        m.gyro_y_rad_s = 0.1 * math.sin(0.2 * i)
        m.accel_z_m_s2 = 9.8
        m.left_rel_rate_rad_s = 4.0 + (2.0 if i == 50 else 0.0)  # one disagreeing wheel
        m.right_rel_rate_rad_s = 4.0
        imu_new = i % 7 != 0  # missing, on time and late samples in turn
        age = 4 * PERIOD_S if i % 3 == 0 else 0.0
        p.fill(m, imu_new, i % 11 != 0, True, PERIOD_S, i % 29 == 0, age)
        p.learn(10.0 * math.cos(0.1 * i), 0.01 * math.sin(0.1 * i), m.gyro_y_rad_s, 0.5,
                imu_new, i % 11 != 0, PERIOD_S)

    def rewind() -> None:
        k[0] = 0

    assert net_blocks(one, 20_000, warmup=500, reset=rewind, roots=[p, m, p.agreement]) == 0
    assert p.carried_samples > 0 and p.agreement.left > 0  # the branches ran


@pytest.mark.slow
def test_imu_reader_age_allocates_nothing_of_ours() -> None:
    codec = Codec()
    meas = Measurements()
    rx = ImuReader(codec, meas, sample_period_s=PERIOD_S, max_age_s=0.2)
    tx = ImuTx(codec)
    frames = []
    for _ in range(16):  # one counter cycle of frames, prebuilt
        frames.append([can.Message(arbitration_id=f.arbitration_id, data=bytes(f.data),
                                   is_extended_id=False) for f in tx.encode(Measurements())])
    k = [0]
    t = [0.0]

    def one() -> None:
        i = k[0]
        k[0] = i + 1
        t[0] += PERIOD_S * (3.0 if i % 50 == 0 else 1.0)  # now and then a late sample
        for f in frames[i & 15]:
            rx.on_frame(f, t[0])

    assert net_blocks(one, 20_000, warmup=500, roots=[rx, meas]) == 0
    assert rx.aged > 0 and rx.sample_seq > 0

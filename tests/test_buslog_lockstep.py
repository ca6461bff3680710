"""Lockstep bus.log in scenario time: sample k at k x period, each frame at its sample's time.

The sample finding is checked frame by frame, then on a real (short) lockstep run read back with
python-can's LogReader. Realtime logs keep wall time (BusRecorder without a period).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import can
import pytest

from etwrv.analysis.buslog import BusRecorder
from etwrv.runners.twoprocess import run_two_process
from etwrv_can.link import CTRL_STATUS_ID, IMU_IDS, RIDER_CMD_ID
from plant_emulator.scenario import load_scenario

PERIOD = 0.002
HB0, EST0, EST1, TQ0, TQ1 = 0x001, 0x009, 0x029, 0x00E, 0x02E


def _recorder(tmp_path: Path) -> BusRecorder:
    bus = can.Bus(interface="virtual", channel=f"buslog-{tmp_path.name}")
    rec = BusRecorder(bus, tmp_path / "unused.log", sample_period_s=PERIOD)
    rec.close_bus()
    return rec


def test_frames_take_their_samples_time(tmp_path: Path) -> None:
    rec = _recorder(tmp_path)
    tx1, tx2, tx3 = IMU_IDS
    # (arbitration id, expected sample): controller heartbeats before sample 0, sample 0 with a
    # heartbeat, sample 1 without, sample 2 with a rebooting axis (one estimate), sample 3 with
    # no estimate at all (opened by TX1); the controller's frames after each TX3.
    seq = [(HB0, 0), (HB0, 0), (CTRL_STATUS_ID, 0),
           (HB0, 0), (EST0, 0), (EST1, 0), (tx1, 0), (tx2, 0), (tx3, 0), (RIDER_CMD_ID, 0),
           (CTRL_STATUS_ID, 0),
           (EST0, 1), (EST1, 1), (tx1, 1), (tx2, 1), (tx3, 1), (TQ0, 1), (TQ1, 1),
           (EST0, 2), (tx1, 2), (tx2, 2), (tx3, 2), (TQ0, 2), (0x023, 2), (TQ1, 2),
           (tx1, 3), (tx2, 3), (tx3, 3), (CTRL_STATUS_ID, 3)]
    got = [rec.stamp(aid) for aid, _ in seq]
    assert got == [k * PERIOD for _, k in seq]


def test_period_must_be_positive(tmp_path: Path) -> None:
    bus = can.Bus(interface="virtual", channel=f"buslog-bad-{tmp_path.name}")
    try:
        with pytest.raises(ValueError, match="sample_period_s"):
            BusRecorder(bus, tmp_path / "x.log", sample_period_s=0.0)
    finally:
        bus.shutdown()


@pytest.mark.slow
def test_lockstep_log_replays_in_scenario_time(tmp_path: Path) -> None:
    scenario = dataclasses.replace(load_scenario("fig4"), duration_s=2.0)
    period = 1.0 / scenario.control_rate_hz
    run_two_process(scenario, "lockstep", out_dir=tmp_path, progress=False, write_plot=False,
                    timeout_s=120.0)
    with can.LogReader(str(tmp_path / "bus.log")) as reader:
        frames = [(m.timestamp, m.arbitration_id) for m in reader]
    stamps = [t for t, _ in frames]
    assert stamps == sorted(stamps)  # monotonic
    tx3 = [t for t, aid in frames if aid == IMU_IDS[-1]]
    # Sample n's TX3 at n x period exactly (to the log's microseconds), one per sample.
    assert tx3 == pytest.approx([n * period for n in range(len(tx3))], abs=2e-6)
    # Every controller torque frame carries the time of the sample it answers (the last TX3).
    last_tx3 = -1.0
    for t, aid in frames:
        if aid == IMU_IDS[-1]:
            last_tx3 = t
        elif aid in (TQ0, TQ1):
            assert t == pytest.approx(last_tx3, abs=2e-6)
    # The span is the simulated time (stand + 2 s scenario), not the wall time of the run.
    assert stamps[-1] - stamps[0] == pytest.approx((len(tx3) - 1) * period, abs=2e-6)
    assert stamps[-1] >= scenario.duration_s

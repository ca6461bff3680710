"""The pieces of the two-process run, without subprocesses: traces, bus
metrics, and the orchestrator's clear errors (the frames are the CAN layer's, tested there)."""

from __future__ import annotations

from pathlib import Path

import can
import numpy as np
import pytest

from etwrv.analysis.busmetrics import bus_metrics
from etwrv.analysis.trace import COLUMNS
from etwrv.runners.busconfig import TwoProcessError
from etwrv.runners.runfiles import fault_names, join_traces
from etwrv.runners.twoprocess import run_two_process
from etwrv_can.busload import frame_bits
from firmware_py.signals import FAULT_FALL, FAULT_SATURATED
from plant_emulator.plant_sim import TRACE_COLUMNS
from plant_emulator.scenario import load_scenario


def test_emulator_trace_columns_are_the_trace_columns_plus_time() -> None:
    assert (*COLUMNS, "mono_s") == TRACE_COLUMNS


def test_join_takes_the_first_controller_cycle_after_each_sample(tmp_path: Path) -> None:
    emu = tmp_path / "emu.csv"
    rows = np.zeros((4, len(TRACE_COLUMNS)))
    rows[:, 0] = [0.0, 0.002, 0.004, 0.006]
    rows[:, -1] = [10.0, 10.1, 10.2, 10.3]
    np.savetxt(emu, rows, delimiter=",", header=",".join(TRACE_COLUMNS), comments="")
    ctrl = tmp_path / "ctrl.csv"
    header = "mono_s,est_pitch_rad,est_speed_m_s,est_yaw_rad,fault"
    data = np.array([[9.9, 9, 9, 9, 0], [10.05, 1, 1, 1, 0], [10.15, 2, 2, 2, FAULT_SATURATED],
                     [10.25, 3, 3, 3, 0], [10.35, 4, 4, 4, FAULT_FALL]])
    np.savetxt(ctrl, data, delimiter=",", header=header, comments="")
    trace = join_traces(emu, ctrl)
    assert list(trace["est_pitch_rad"]) == [1, 2, 3, 4]
    assert fault_names(trace) == ["fall"]  # SATURATED is informational


def test_bus_metrics_on_a_known_log(tmp_path: Path) -> None:
    log = tmp_path / "bus.log"
    writer = can.Logger(str(log))
    t = 100.0
    for _ in range(50):
        for aid, dt in ((0x009, 0.0), (0x029, 0.00001), (0x174, 0.00002), (0x178, 0.00003),
                        (0x17C, 0.00004), (0x00E, 0.00020), (0x02E, 0.00030)):
            writer.on_message_received(can.Message(timestamp=t + dt, arbitration_id=aid,
                                                   data=bytes(8), is_extended_id=False))
        t += 0.002
    writer.stop()
    m = bus_metrics(log, control_rate_hz=500.0)
    assert m["sensor_samples"] == 50
    assert m["torque_frames_per_s_at_control_rate"] == {"left": 500.0, "right": 500.0}
    assert m["sensor_to_torque_latency_us"]["p50"] == pytest.approx(260.0, abs=1.0)
    bits_8 = frame_bits(8, worst_case=True)
    assert m["bus_bits_per_s_at_control_rate"] == pytest.approx(7 * 500 * bits_8)
    assert "0x00E Axis0_Set_Input_Torque" in m["frames_by_id"]


def test_bus_metrics_count_torque_and_load_from_the_release(tmp_path: Path) -> None:
    """Samples on the stand (no torque due yet) do not dilute the torque rate or the load."""
    log = tmp_path / "bus.log"
    writer = can.Logger(str(log))
    t = 100.0
    for k in range(80):
        frames = [(0x009, 0.0), (0x029, 0.00001), (0x174, 0.00002), (0x178, 0.00003),
                  (0x17C, 0.00004)]
        if k >= 30:  # released: both torques answer every sample
            frames += [(0x00E, 0.00020), (0x02E, 0.00030)]
        for aid, dt in frames:
            writer.on_message_received(can.Message(timestamp=t + dt, arbitration_id=aid,
                                                   data=bytes(8), is_extended_id=False))
        t += 0.002
    writer.stop()
    m = bus_metrics(log, control_rate_hz=500.0)
    assert m["sensor_samples"] == 80
    assert m["released_samples"] == 50
    assert m["torque_frames_per_s_at_control_rate"] == {"left": 500.0, "right": 500.0}
    bits_8 = frame_bits(8, worst_case=True)
    assert m["bus_bits_per_s_at_control_rate"] == pytest.approx(7 * 500 * bits_8)


def test_a_bus_that_cannot_be_opened_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(TwoProcessError, match="cannot open the CAN bus"):
        run_two_process(load_scenario("fig4"), out_dir=tmp_path,
                        bus_config={"interface": "no_such_interface", "channel": "x"})


def test_a_controller_that_dies_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(TwoProcessError, match="controller exited"):
        run_two_process(load_scenario("fig4"), out_dir=tmp_path,
                        controller_args=("--sensor-timeout-cycles", "0"), timeout_s=60.0)


def test_bus_log_format_follows_the_extension(tmp_path: Path) -> None:
    """`etwrv run --bus-log bus.asc`: python-can picks the writer by extension, and reads it."""
    from etwrv.cli import main

    assert main(["run", "fig4", "--mode", "lockstep", "--out", str(tmp_path),
                 "--bus-log", "bus.asc", "--json"]) == 0
    log = tmp_path / "bus.asc"
    assert log.read_text(encoding="ascii", errors="replace").startswith("date ")
    with can.LogReader(str(log)) as reader:
        torque_ids = {msg.arbitration_id for msg in reader if msg.arbitration_id in (0x00E, 0x02E)}
    assert torque_ids == {0x00E, 0x02E}

#!/usr/bin/env python3
"""Replay recorded real-time runs into the controller's estimator and measure its late cycles.

    python tools/stall_replay.py RUN_FOLDER ... [--cap-s 0.004] [--min-gap-ms 10]

A real-time run folder of `etwrv run`/`etwrv faults` holds the bus log (every frame with its
kernel timestamp), the controller's trace (every cycle's monotonic start) and the emulator's
trace (the plant's truth). This tool feeds a fresh controller the sensor frames each recorded
cycle had received, at that cycle's time (open loop: its torques are not the plant's, but its
estimator sees the recorded sensors and the recorded cycle times), and at every RUNNING cycle
that came ``--min-gap-ms`` or more after the one before (the host stalled the controller)
compares the estimator's pitch change over that cycle with the plant's. ``--cap-s`` replaces
``ControlConfig.filter_max_dt_s`` (1.0: no cap, the estimator before the cap existed).

The frames of a cycle are those with a kernel timestamp before the cycle's start; the offset
between the bus log's clock and the trace's is the smallest gap between a cycle's start and
its own left torque frame on the bus (matched by value). Folders without a bus log, or whose
controller never ran 100 cycles, are skipped and counted.
"""

from __future__ import annotations

import argparse
import dataclasses
import struct
import sys
from pathlib import Path

import can
import numpy as np

from etwrv_can.ids import odrive_id
from etwrv_can.odrive import Cmd
from firmware_py.__main__ import ride_through_args
from firmware_py.app import AppConfig, ControllerApp
from firmware_py.control.config import ControlConfig, Controller
from firmware_py.fixed.select import Backend
from firmware_py.loop import TRIGGER_TIMER
from firmware_py.safety import LifeState, SafetyConfig

LEFT_TORQUE_ID = odrive_id(0, Cmd.SET_INPUT_TORQUE)


class _Sent:
    """The replayed controller's bus: remembers the IDs it sends (its own frames are not fed
    back to it), receives nothing."""

    def __init__(self) -> None:
        self.ids: set[int] = set()

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.ids.add(msg.arbitration_id)

    def recv(self, timeout: float | None = None) -> None:
        return None


def _offset_s(trace: np.ndarray, frames: list[can.Message]) -> float:
    """Bus-log clock minus the trace's clock (the smallest cycle-start-to-send gap)."""
    sent = [(f.timestamp, struct.unpack("<f", bytes(f.data[:4]))[0]) for f in frames
            if f.arbitration_id == LEFT_TORQUE_ID]
    j = 0
    gaps = []
    for i in range(len(trace)):
        want = np.float32(trace["torque_left_nm"][i])
        for k in range(j, min(j + 12, len(sent))):
            if np.float32(sent[k][1]) == want:
                gaps.append(sent[k][0] - trace["mono_s"][i])
                j = k + 1
                break
    if not gaps:
        raise ValueError("no torque frame of the trace found in the bus log")
    return float(min(gaps))


def stall_errors_deg(folder: Path, cap_s: float, min_gap_s: float) -> list[tuple[float, float]]:
    """(cycle gap in ms, estimated minus true pitch change in degrees) per late RUNNING cycle."""
    trace = np.genfromtxt(folder / "controller_trace.csv", delimiter=",", names=True)
    plant = np.genfromtxt(folder / "emulator_trace.csv", delimiter=",", names=True)
    frames = list(can.LogReader(str(folder / "bus.log")))
    if trace.size < 100:
        return []
    gap = np.diff(trace["mono_s"])
    late = np.nonzero(gap >= min_gap_s)[0] + 1
    late = late[trace["state"][late] == LifeState.RUNNING]
    if not late.size:
        return []
    offset = _offset_s(trace, frames) - 30e-6
    bus = _Sent()
    control = dataclasses.replace(ControlConfig(), filter_max_dt_s=cap_s)
    app = ControllerApp(bus, AppConfig(
        rate_hz=500.0, trigger=TRIGGER_TIMER, controller=Controller.FWNN, backend=Backend.FLOAT,
        control=control, safety=SafetyConfig(**ride_through_args(None, 500.0))))
    pitch = np.zeros(int(late.max()) + 1)
    k = 0
    for i in range(pitch.size):
        start = float(trace["mono_s"][i])
        while k < len(frames) and frames[k].timestamp - offset < start:
            frame = frames[k]
            k += 1
            if frame.arbitration_id not in bus.ids and frame.arbitration_id != LEFT_TORQUE_ID:
                app.on_frame(frame, frame.timestamp - offset)
        app.on_cycle(start, i)
        pitch[i] = app.step.pitch_rad  # the float backend: the estimator's pitch
    truth = np.interp(trace["mono_s"], plant["mono_s"], plant["pitch_rad"])
    return [(float(gap[i - 1] * 1e3), float(np.degrees((pitch[i] - pitch[i - 1])
                                                       - (truth[i] - truth[i - 1]))))
            for i in late]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("folders", nargs="+", type=Path)
    p.add_argument("--cap-s", type=float, default=ControlConfig().filter_max_dt_s)
    p.add_argument("--min-gap-ms", type=float, default=10.0)
    args = p.parse_args(argv)
    if not args.cap_s > 0.0:
        print(f"stall_replay: --cap-s must be > 0 (got {args.cap_s})", file=sys.stderr)
        return 2
    rows: list[tuple[float, float]] = []
    skipped = 0
    for folder in args.folders:
        if not (folder / "bus.log").is_file() or not (folder / "controller_trace.csv").is_file():
            skipped += 1
            continue
        try:
            rows += stall_errors_deg(folder, args.cap_s, args.min_gap_ms * 1e-3)
        except ValueError:
            skipped += 1
    print(f"{len(args.folders) - skipped} runs, {skipped} skipped, cap {args.cap_s:g} s: ", end="")
    if not rows:
        print("no late cycle")
        return 0
    a = np.array(rows)
    err = np.abs(a[:, 1])
    print(f"{len(a)} late cycles ({args.min_gap_ms:g}-{a[:, 0].max():.0f} ms after the one "
          f"before): |estimated - true pitch change| median {np.median(err):.3f}°, p90 "
          f"{np.percentile(err, 90):.3f}°, max {err.max():.3f}°")
    return 0


if __name__ == "__main__":
    sys.exit(main())

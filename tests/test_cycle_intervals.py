"""tools/cycle_intervals.py recovers known cycle intervals from a synthetic run folder."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from tool_module import load_tool

CASE = "jitter-imu-3ms-riding"


def _run(folder: Path) -> None:
    """Cycles every 2 ms, except in the fault window (3-5 s, plant time), where they alternate
    a 3 ms deadline cycle without a sample and a 1 ms one with it. The plant's clock runs 10 s
    behind the controller's monotonic clock, so the window is mapped, not assumed."""
    case = folder / CASE
    case.mkdir(parents=True)
    (case / "faults.json").write_text(json.dumps({"faults": [
        {"kind": "jitter", "target": "imu", "start_s": 3.0, "duration_s": 2.0,
         "magnitude": 3.0}]}))
    t_plant = np.arange(0.0, 7.0, 0.001)
    with (case / "emulator_trace.csv").open("w") as fh:
        fh.write("t_s,mono_s\n")
        for t in t_plant:
            fh.write(f"{t:.6f},{t + 10.0:.6f}\n")
    mono, ages = [], []
    t = 0.0
    toggle = False
    while t < 7.0:
        mono.append(t + 10.0)
        if 3.0 < t < 5.0:
            toggle = not toggle
            ages.append("nan" if toggle else "0.001")
            t += 0.003 if toggle else 0.001
        else:
            ages.append("0.0002")
            t += 0.002
    with (case / "controller_trace.csv").open("w") as fh:
        fh.write("mono_s,imu_age_s\n")
        for m, a in zip(mono, ages, strict=True):
            fh.write(f"{m:.6f},{a}\n")


def test_the_window_s_intervals_and_the_cycles_without_a_sample(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    tool = load_tool("cycle_intervals")
    _run(tmp_path / "a")
    _run(tmp_path / "b")
    assert tool.main([CASE, str(tmp_path / "a"), str(tmp_path / "b")]) == 0
    out = capsys.readouterr().out
    # From 3.2 s: each cycle with a sample comes 3 ms after a deadline cycle without one.
    assert f"{CASE}, 2 runs, " in out
    assert "p1 3.00, p5 3.00, p50 3.00, p95 3.00, p99 3.00 ms, coefficient of variation 0.00" \
        in out
    assert "(50 % of the window's)" in out


def test_bad_arguments_and_a_run_without_a_fault(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    tool = load_tool("cycle_intervals")
    assert tool.main([]) == 2
    assert "usage:" in capsys.readouterr().err
    (tmp_path / "r" / CASE).mkdir(parents=True)
    (tmp_path / "r" / CASE / "faults.json").write_text(json.dumps({"faults": []}))
    assert tool.main([CASE, str(tmp_path / "r")]) == 1
    assert "no fault in faults.json" in capsys.readouterr().err
    assert tool.main([CASE, str(tmp_path / "missing")]) == 1

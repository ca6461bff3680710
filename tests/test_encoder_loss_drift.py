"""tools/encoder_loss_drift.py recovers a known drift from synthetic run folders."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from tool_module import load_tool

G_M_S2 = 9.81


def _run(folder: Path, offset_rad: float, rise_rad: float) -> None:
    """A run whose speed estimate drifts at g x (late pitch error - offset) after a loss at 3 s:
    the pitch estimate's error is ``offset_rad`` before the loss and rises by ``rise_rad``."""
    case = folder / "gap-encoders-permanent-riding"
    case.mkdir(parents=True)
    (case / "faults.json").write_text(json.dumps({"faults": [{"kind": "gap",
                                                               "start_s": 3.0}]}))
    t = np.arange(0.0, 9.0, 0.002)
    mono = 1000.0 + t
    err = np.where(t < 3.0, offset_rad, offset_rad + rise_rad)
    speed = np.full_like(t, 0.2)
    speed_err = np.where(t < 3.0, 0.0, G_M_S2 * rise_rad * (t - 3.0))
    pitch = np.full_like(t, 0.01)
    with (case / "emulator_trace.csv").open("w") as fh:
        fh.write("t_s,mono_s,pitch_rad,speed_m_s\n")
        for row in zip(t, mono, pitch, speed, strict=True):
            fh.write(",".join(f"{v:.9f}" for v in row) + "\n")
    with (case / "controller_trace.csv").open("w") as fh:
        fh.write("mono_s,est_pitch_rad,est_speed_m_s\n")
        for row in zip(mono, pitch - err, speed - speed_err, strict=True):
            fh.write(",".join(f"{v:.9f}" for v in row) + "\n")


def test_the_fit_recovers_g_and_the_learnt_offset(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    tool = load_tool("encoder_loss_drift")
    offset = np.radians(0.2)
    for i, rise_deg in enumerate((0.0, 0.05, 0.1, 0.15), start=1):
        _run(tmp_path / "set" / f"run{i}", offset, np.radians(rise_deg))
    (tmp_path / "set" / "run5").mkdir()  # a run that left no traces is reported, not fitted
    assert tool.main([f"s={tmp_path / 'set'}"]) == 0
    out = capsys.readouterr().out
    assert "s run5: no traces" in out
    assert "s run4: pitch error before +0.2000 deg, late +0.3500 deg" in out
    fit = out.strip().splitlines()[-1]
    assert fit.startswith("fit over 4 runs: rate = 9.81 m/s^2 per rad x (late pitch error - "
                          "0.200 deg), correlation 1.000"), fit


def test_bad_arguments_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    tool = load_tool("encoder_loss_drift")
    assert tool.main([]) == 2
    assert tool.main(["no-equals-sign"]) == 2
    assert "usage:" in capsys.readouterr().err

"""The firmware process runs the fixed-point backend when configured (`--backend fixed`)."""

from __future__ import annotations

from pathlib import Path

import pytest

from etwrv.runners.twoprocess import run_two_process
from plant_emulator.scenario import load_scenario


@pytest.mark.slow
def test_fig4_lockstep_with_the_fixed_backend_in_the_firmware_process(tmp_path: Path) -> None:
    m = run_two_process(load_scenario("fig4"), mode="lockstep", out_dir=tmp_path,
                        backend="fixed", write_plot=False)
    assert m["processes"]["controller"]["backend"] == "fixed"
    assert m["balanced"] is True and m["faults"] == []
    assert m["yaw_settle_s"] is not None and m["yaw_settle_s"] <= 2.0
    assert m["max_abs_pitch_deg"] <= 10.0
    assert m["max_abs_torque_nm"] <= 50.0
    assert m["speed_rms_err_m_s"] <= 0.03

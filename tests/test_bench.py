"""`etwrv bench`: JSON shape and sanity (never timing), the numpy reference computes the same law,
and the bus-load computation and its 80 % guard."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from typing import Any

import pytest

from etwrv.bench.reference import NumpyReferenceStep
from etwrv.bench.suite import DT_S, input_stream
from etwrv_can.busguard import (
    BusLoadError,
    check_bus_load,
    configured_bus_load,
    configured_frames,
)
from etwrv_can.busload import frame_bits
from firmware_py.control.config import ControlConfig
from firmware_py.control.step import ControlStep
from firmware_py.signals import Commands, Measurements, TorqueOutput

KEYS: dict[str, Any] = {
    "native_modules": list,
    "step_us": {"float": {"median", "p99"}, "fixed": {"median", "p99"},
                "reference": {"median", "p99"}},
    "step_speedup_vs_reference": None,
    "allocations_per_step": None,
    "codec_us_per_frame": {"ours", "cantools"},
    "lockstep": {"cycles_per_s", "x_realtime", "ratio_to_echo"},
    "realtime": {"rate_hz": None, "deadline_miss_rate": None,
                 "jitter_us": {"p50", "p99", "p999"}, "latency_us": {"p50", "p99"},
                 "sample_trigger_latency_us": {"p50", "p99"},
                 "sample_trigger_split_us": {"bus": {"p50", "p99"}, "ours": {"p50", "p99"}},
                 "receive_floor_us": {"p50", "p99"},
                 "naive_jitter_us": {"p50", "p99", "p999"}},
    "bus_load": {"500k", "1M"},
}


def _check_shape(obj: Any, spec: Any, path: str = "") -> None:
    if spec is list:  # module names
        assert isinstance(obj, list) and all(isinstance(x, str) for x in obj), path
        return
    if spec is None:
        assert isinstance(obj, int | float) and not isinstance(obj, bool), path
        assert math.isfinite(obj), path
        return
    assert isinstance(obj, dict), path
    names = set(spec) if isinstance(spec, set) else set(spec.keys())
    assert set(obj) == names, (path, set(obj) ^ names)
    for key in names:
        _check_shape(obj[key], None if isinstance(spec, set) else spec[key], f"{path}.{key}")


@pytest.mark.slow
def test_bench_json_shape_and_sanity() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "etwrv", "bench", "--realtime-s", "1", "--scale", "0.05",
         "--json"],
        capture_output=True, text=True, timeout=300, check=False,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    _check_shape(result, KEYS)
    # The build the numbers belong to: pure Python, or tools/build-native's compiled modules
    # (the native tier sets ETWRV_EXPECT_NATIVE=1; a stale .so in a checkout fails here).
    if os.environ.get("ETWRV_EXPECT_NATIVE") == "1":
        assert "firmware_py.control.fwnn" in result["native_modules"]
        assert "plant_emulator.dynamics" in result["native_modules"]
    else:
        assert result["native_modules"] == []
    for backend in ("float", "fixed", "reference"):
        s = result["step_us"][backend]
        assert 0.0 < s["median"] <= s["p99"]
    assert result["step_speedup_vs_reference"] > 0.0
    assert result["allocations_per_step"] >= 0.0
    assert result["codec_us_per_frame"]["ours"] > 0.0
    assert result["codec_us_per_frame"]["cantools"] > 0.0
    lock = result["lockstep"]
    assert lock["cycles_per_s"] > 0.0 and lock["ratio_to_echo"] > 0.0
    assert lock["x_realtime"] == pytest.approx(lock["cycles_per_s"] / 500.0)
    rt = result["realtime"]
    assert rt["rate_hz"] == 500.0 and 0.0 <= rt["deadline_miss_rate"] <= 1.0
    for key in ("jitter_us", "naive_jitter_us"):
        j = rt[key]
        assert 0.0 <= j["p50"] <= j["p99"] <= j["p999"]
    for lat in (rt["latency_us"], rt["sample_trigger_latency_us"], rt["receive_floor_us"],
                rt["sample_trigger_split_us"]["bus"], rt["sample_trigger_split_us"]["ours"]):
        assert 0.0 < lat["p50"] <= lat["p99"]
    # The split adds up: each part's median is at most the whole's p99.
    whole = rt["sample_trigger_latency_us"]
    for part in rt["sample_trigger_split_us"].values():
        assert part["p50"] <= whole["p99"]
    assert 0.0 < result["bus_load"]["1M"] < result["bus_load"]["500k"]
    assert result["bus_load"]["500k"] == pytest.approx(2 * result["bus_load"]["1M"])


def test_reference_computes_the_float_law() -> None:
    """Like for like: the numpy transcription gives the float backend's torques (to rounding,
    until the rounding differences meet a switching branch of the saturated synthetic run)."""
    cfg = ControlConfig()
    ours, ref = ControlStep(cfg, "fwnn"), NumpyReferenceStep(cfg)
    m, c, oa, ob = Measurements(), Commands(), TorqueOutput(), TorqueOutput()
    rows = input_stream()
    for k in range(1500):
        r = rows[k % len(rows)]
        (m.gyro_x_rad_s, m.gyro_y_rad_s, m.gyro_z_rad_s, m.accel_x_m_s2, m.accel_z_m_s2,
         m.left_rel_rate_rad_s, m.right_rel_rate_rad_s, c.speed_cmd_m_s) = r
        ours.update(m, c, DT_S, oa)
        ref.update(m, c, DT_S, ob)
        if k < 600:
            assert abs(oa.torque_left_nm - ob.torque_left_nm) <= 1e-6, k
            assert abs(oa.torque_right_nm - ob.torque_right_nm) <= 1e-6, k
        assert math.isfinite(ob.torque_left_nm) and abs(ob.torque_left_nm) <= 50.0


def test_bus_load_from_the_dbc_frame_set() -> None:
    frames = configured_frames(500.0)
    per_s = sum(rate for _, rate, _ in frames)
    assert per_s == pytest.approx(3690.0)  # docs/can.md "Bus budget"
    worst = sum(rate * frame_bits(dlc, worst_case=True) for _, rate, dlc in frames)
    assert configured_bus_load(500.0, 1e6) == pytest.approx(worst / 1e6)
    assert configured_bus_load(500.0, 1e6) == pytest.approx(0.49815)  # the issue's ≤ 50 %
    assert configured_bus_load(500.0, 1e6, worst_case=False) == pytest.approx(0.40959)
    assert configured_bus_load(250.0, 1e6) < configured_bus_load(500.0, 1e6)


def test_guard_refuses_over_80_percent_unless_forced(capsys: pytest.CaptureFixture[str]) -> None:
    assert check_bus_load(500.0, 1_000_000.0) == pytest.approx(configured_bus_load(500.0, 1e6))
    with pytest.raises(BusLoadError, match="exceeds 80%"):
        check_bus_load(500.0, 500_000.0)
    assert check_bus_load(500.0, 500_000.0, force=True) > 0.8
    assert "forced" in capsys.readouterr().err
    with pytest.raises(ValueError):
        configured_frames(0.0)


def test_run_command_applies_the_guard(monkeypatch: pytest.MonkeyPatch) -> None:
    from etwrv.cli import main

    monkeypatch.setenv("CAN_BITRATE", "500000")
    assert main(["run", "fig4", "--mode", "lockstep"]) == 2  # refused before any process starts
    assert main(["bench", "--realtime-s", "1"]) == 2


def test_app_work_measures_both_sides_of_a_running_closed_loop() -> None:
    """The lockstep share of our code (etwrv.bench.appwork): both apps back to back, the
    vehicle released and the controller RUNNING; too few samples to get there is refused."""
    from etwrv.bench.appwork import app_work_us

    work = app_work_us("fig4", samples=200, warmup=300)
    assert set(work) == {"emulator", "controller", "sum"}
    assert work["emulator"] > 0.0 and work["controller"] > 0.0
    assert work["sum"] == pytest.approx(work["emulator"] + work["controller"])
    with pytest.raises(RuntimeError, match="did not run"):
        app_work_us("fig4", samples=5, warmup=0)  # still on the stand: nothing to measure

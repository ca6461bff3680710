"""Every row of the fault table of docs/safety.md is a lockstep campaign case, run at bus level.

The rows are parsed from docs/safety.md (nothing here lists them a second time); their cases
are the ``row`` keys of etwrv/faults/default.toml. ``etwrv faults --quick`` runs exactly one case
per row (plus the no-fault riding case, the baseline of the pitch margins) through the real
command line: both processes, a udp_multicast bus of each case's own, the bus recorder. Each
row's result is then checked here against the run's own record (the states and their times,
the fault bits, the plant's truth, the torque frames of the bus log), not only by the
campaign's verdict.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from etwrv.faults.analyse import TORQUE_LIMIT_NM, elapsed_ms, safety_failed
from etwrv.faults.matrix import Case, load_matrix
from etwrv.faults.report import safety_rows
from etwrv.runners.runfiles import read_table

ROOT = Path(__file__).resolve().parent.parent
ROWS = safety_rows((ROOT / "docs" / "safety.md").read_text(encoding="utf-8"))
_BUS_ENV = ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG")
KEEP_BALANCING = ("none", "ride_through", "ride_or_degraded", "balanced", "controlled_stop",
                  "degraded_stop", "degraded", "tiltback")
CUTS = ("torque_off", "fall_safe", "orderly_stop")


def row_key(row: str) -> str:
    """A row's name: its first cell up to " (" (the bits in parentheses may change)."""
    return row.split(" (")[0].strip()


def _own_bus_env() -> dict[str, str]:
    """The environment without a configured bus: every case on a bus of its own."""
    return {k: v for k, v in os.environ.items() if k not in _BUS_ENV}


def test_the_fault_table_is_parsed() -> None:
    assert len(ROWS) >= 15, ROWS
    keys = [row_key(r) for r in ROWS]
    assert len(set(keys)) == len(keys), "two rows of the fault table share a name"
    assert "drive error" in keys and "IMU lost" in keys


def test_every_safety_row_has_cases_and_exactly_one_quick_case() -> None:
    cases = load_matrix()
    keys = {row_key(r) for r in ROWS}
    for row in ROWS:
        mine = [c for c in cases if row_key(row) in c.rows]
        assert mine, (f"docs/safety.md row {row!r} has no case: add a [[case]] with row = "
                      f"{row_key(row)!r} to etwrv/faults/default.toml")
        quick = [c.name for c in mine if c.quick]
        assert len(quick) == 1, f"row {row!r}: quick cases {quick} (one is the row's)"
    for c in cases:  # a row name that is not in the table is a typo, unless marked as such
        assert all(x in keys or x.startswith("(") for x in c.rows), (c.name, c.rows)
        if c.quick:
            assert set(c.rows) <= keys or c.kind == "none", c.name
        if set(c.rows) & keys and c.quick:
            bounded = c.expect in (*CUTS, "degraded", "tiltback") or c.states
            assert c.bound_ms is not None or not bounded, f"{c.name}: a reaction with no bound"


def _quick_cases() -> dict[str, Case]:
    return {c.name: c for c in load_matrix() if c.quick}


def _first(states: list[dict[str, Any]], names: tuple[str, ...], from_s: float) -> float | None:
    return next((s["t_s"] for s in states if s["state"] in names and s["t_s"] >= from_s - 1e-3),
                None)


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, Any]]:
    """``etwrv faults --quick --jobs 2`` through the command line, once for this module."""
    out = tmp_path_factory.mktemp("quick") / "camp"
    proc = subprocess.run(
        [sys.executable, "-m", "etwrv", "faults", "--quick", "--jobs", "2", "--no-plots",
         "--out", str(out), "--json"],
        capture_output=True, text=True, timeout=1800, env=_own_bus_env(), cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    brief = json.loads(proc.stdout.strip().splitlines()[-1])
    doc = json.loads((out / "faults.json").read_text())
    full = doc["results"]
    print(f"\netwrv faults --quick --jobs 2: {len(full)} cases, {doc['header']['wall_s']:.0f} s "
          "wall", file=sys.stderr)
    assert [r["case"] for r in brief] == [r["case"] for r in full]
    assert {r["case"] for r in full} == set(_quick_cases())
    return {r["case"]: r for r in full}


@pytest.mark.slow
@pytest.mark.parametrize("row", ROWS, ids=row_key)
def test_quick_case_meets_its_row(row: str, quick_run: dict[str, dict[str, Any]]) -> None:
    case = next(c for c in _quick_cases().values() if row_key(row) in c.rows)
    r = quick_run[case.name]
    reasons = r["reasons"]
    assert r["valid"], f"{case.name}: {reasons}"
    # The bus: torque frames seen, none non-finite, none beyond the limit, none but zero after
    # the cut (counted from the bus log by the campaign; re-checked here key by key).
    bus = r["bus"]
    assert not bus.get("missing"), case.name
    if case.bound_from == "start":  # bring-up never armed: no torque but zero on the bus
        assert bus["max_abs_torque_nm"] == 0.0, (case.name, bus)
    else:
        assert bus["torque_frames"] > 0, case.name
    assert bus["nonfinite"] == 0 and bus["over_limit"] == 0, (case.name, bus)
    assert bus["after_latch_nonzero"] == 0, (case.name, bus)
    assert bus["max_abs_torque_nm"] <= TORQUE_LIMIT_NM + 1e-3, (case.name, bus)
    expect = r["expect"]
    states = r["states"]
    onset = r["onset_s"]
    after = [s["state"] for s in states if s["t_s"] >= onset - 1e-3]
    if expect in KEEP_BALANCING:  # the row keeps the vehicle up: no cut, balanced to the end
        assert r["torque_cut_at_s"] is None and r["balanced"] is True, (case.name, reasons)
        assert not set(after) & {"SAFE", "FAULT"}, (case.name, after)
    if expect == "ride_through":
        assert set(after) <= {"RUNNING"}, (case.name, after)
    if expect == "fall_safe":
        assert r["balanced"] is False and r["fell_at_s"] is not None, case.name
    # The fault was felt: the bits the row names were seen after the onset.
    assert set(case.bits) <= set(r["fault_bits_after_onset"]), (case.name, r[
        "fault_bits_after_onset"])
    assert not set(case.no_bits) & set(r["fault_bits_after_onset"]), case.name
    # The reaction and its bound, from the recorded state changes.
    ref = {"onset": onset, "start": 0.0, "fall": r["fell_at_s"],
           "last": r["last_fault_start_s"]}[case.bound_from]
    if case.states:
        seen = iter(after)
        assert all(name in seen for name in case.states), (case.name, after, case.states)
    if case.bound_ms is not None:
        assert ref is not None, case.name
        if expect == "tiltback":
            at = r["first_bit_t_s"].get("tiltback")
        elif expect == "orderly_stop":  # the controller's cycles after the signal, its trace
            kill = next(e["mono_s"] for e in r["process_faults"] if e["event"] == "start")
            trace = read_table(Path(r["folder"]) / "controller_trace.csv")
            before = trace["state"][trace["mono_s"] <= kill]  # SAFE 3, FAULT 4
            after_kill = trace["state"][trace["mono_s"] > kill]
            if len(before) >= 2 and before[-1] >= 3.0 > before[-2]:
                cycles = 1  # the cycle in flight when the signal came (stamped before it)
            else:
                assert (after_kill >= 3.0).any(), (case.name, "no SAFE/FAULT after the signal")
                cycles = int(np.argmax(after_kill >= 3.0)) + 1
            assert cycles == r["signal_to_stop_cycles"], (case.name, cycles,
                                                          r["signal_to_stop_cycles"])
            at = ref + cycles * 0.002
        elif case.states or expect == "degraded":
            at = _first(states, case.states or ("DEGRADED",), ref)
        else:
            at = _first(states, ("SAFE", "FAULT"), ref)
        assert at is not None, (case.name, states)
        # In ms to the nanosecond, as the campaign judges it: two cycles after a signal at
        # 2.012 s are 4 ms, not (2.012 + 0.004 - 2.012)·1e3 = 4.0000000000000036.
        assert elapsed_ms(ref, at) <= case.bound_ms, (case.name, at, ref, case.bound_ms)
    if expect in CUTS:
        cut = next(s for s in states if s["state"] in ("SAFE", "FAULT") and s["t_s"] >= onset)
        if expect == "orderly_stop":
            assert cut["state"] == "SAFE" and r["controller_exit_early"] == 0, case.name
        if case.bound_from != "start" and case.target != "emulator":  # drives IDLE too
            idle_ref, idle_ms = (cut["t_s"], 4.0) if expect == "orderly_stop" else (
                ref, case.bound_ms)  # an orderly stop: with its SAFE
            assert all(x is not None and elapsed_ms(idle_ref, x) <= idle_ms + 2.0
                       for x in r["drives_idle_at_s"]), (case.name, r["drives_idle_at_s"])
    if case.saturates:
        assert bus["at_limit"] > 0, (case.name, bus)
    # The campaign's own verdict agrees, except for a performance bar (the speed-RMS ratio
    # of the loss and jitter cases): one draw of a few-mm/s error against the quick subset's
    # one no-fault run, judged where the campaign judges it (over seeds, docs/safety.md;
    # `etwrv faults --strict` and CI's real-time gate do not fail on it either). Reported.
    assert not safety_failed(r), f"{case.name}: {reasons}"
    if not r["pass"]:
        warnings.warn(f"{case.name}: a performance bar only: {reasons}", stacklevel=1)


def test_parallel_cases_on_a_configured_bus_are_refused(tmp_path: Path) -> None:
    """`etwrv run`'s bus rule: a bus named by CAN_INTERFACE is shared by every case."""
    env = {**_own_bus_env(), "CAN_INTERFACE": "socketcan", "CAN_CHANNEL": "vcan0"}
    proc = subprocess.run(
        [sys.executable, "-m", "etwrv", "faults", "--quick", "--jobs", "2", "--out",
         str(tmp_path / "x")], capture_output=True, text=True, timeout=120, env=env, cwd=ROOT)
    assert proc.returncode == 2, proc.stderr
    line = proc.stderr.strip()
    assert len(line.splitlines()) == 1 and "Traceback" not in line
    assert "socketcan vcan0" in line and "--jobs 1" in line and "unset CAN_INTERFACE" in line
    assert not (tmp_path / "x").exists()


def test_the_campaign_bus_follows_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    from etwrv.commands.faults import shared_bus

    for key in _BUS_ENV:
        monkeypatch.delenv(key, raising=False)
    monkeypatch.setenv("HOME", "/nonexistent")  # no ~/can.conf
    monkeypatch.chdir(ROOT / "tests")  # no ./can.conf
    assert shared_bus(None, None) == (None, os.cpu_count() or 1)
    assert shared_bus(3, None) == (None, 3)
    monkeypatch.setenv("CAN_INTERFACE", "udp_multicast")
    monkeypatch.setenv("CAN_CHANNEL", "239.1.2.3")
    bus, jobs = shared_bus(None, None)  # one case at a time on it
    assert jobs == 1 and bus is not None and bus["interface"] == "udp_multicast"
    assert bus["channel"] == "239.1.2.3"
    with pytest.raises(ValueError, match="--jobs 1"):
        shared_bus(None, "tcp://127.0.0.1:8786")
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    with pytest.raises(OSError, match="cannot join"):
        shared_bus(1, None)

"""`etwrv faults`: the matrix as data, and a short lockstep campaign over the bus (both processes).

The campaign reports whatever the controller does; these tests check that what it reports is
what happened (the verdict follows from the recorded run, the bus and the plant), and they
assert the rows whose bar today's firmware already has to meet: a drive error cuts the torque
within the heartbeat bound, and no torque frame is ever non-finite or beyond the limit.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from etwrv.faults.analyse import CASE_KEYS
from etwrv.faults.matrix import (
    EXPECTATIONS,
    MatrixError,
    case_scenario,
    load_matrix,
    parse_matrix,
)
from etwrv.runners.runfiles import read_table
from plant_emulator.faults import KINDS
from plant_emulator.scenario import load_scenario

SHORT = """
[campaign]
scenario = "fig3"
onset_s = 1.01
after_s = 1.0

[[case]]
kind = "none"
expect = "none"
riding = false
after_s = 1.5            # covers the gap case's window (the baseline of its pitch margin)

[[case]]
kind = "gap"
target = "imu"
magnitudes = [20]
riding = false
expect = "ride_through"
pitch_margin_deg = 1.0

[[case]]
kind = "drive_error"
target = "axis_left"
riding = false
expect = "torque_off"
bound_ms = 102
"""


def test_shipped_matrix_covers_every_kind_at_its_magnitudes() -> None:
    cases = load_matrix()
    kinds = {c.kind for c in cases}
    assert kinds == {*KINDS, "none"}
    names = [c.name for c in cases]
    assert len(names) == len(set(names))
    gaps = {c.magnitude for c in cases if c.kind == "gap" and c.target == "imu"}
    assert {4.0, 10.0, 20.0, 50.0, 100.0, 200.0, 500.0, None} <= gaps
    assert {c.magnitude for c in cases if c.kind == "loss"} == {1.0, 5.0, 20.0}
    assert {c.magnitude for c in cases if c.kind == "corrupt" and c.faults[0].param(
        "mode") == "crc"} >= {1.0, 3.0, 10.0, 100.0}
    assert {c.riding for c in cases if c.kind == "gap"} == {False, True}
    assert all(c.expect in EXPECTATIONS for c in cases)
    assert "gap-imu-100ms-riding" in names and "gap-imu-permanent-riding" in names
    assert any(c.quick for c in cases)


def test_matrix_errors_name_the_key_path() -> None:
    with pytest.raises(MatrixError, match=r"x.toml: case\[0\].expect: one of"):
        parse_matrix({"case": [{"kind": "gap", "expect": "maybe"}]}, "x.toml")
    with pytest.raises(MatrixError, match=r"case\[0\].magnitude: missing"):
        parse_matrix({"case": [{"kind": "loss", "expect": "ride_through"}]})
    with pytest.raises(MatrixError, match=r"case\[0\].colour: unknown key"):
        parse_matrix({"case": [{"kind": "gap", "expect": "none", "colour": 1}]})


def test_bad_matrix_file_is_one_line_and_exit_2(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('[[case]]\nkind = "gap"\nexpect = "sometimes"\n')
    out = subprocess.run([sys.executable, "-m", "etwrv", "faults", str(bad)],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2
    assert out.stderr.startswith("etwrv faults: error:") and "Traceback" not in out.stderr
    assert "case[0].expect" in out.stderr


@pytest.mark.slow
def test_short_lockstep_campaign_reports_what_happened(tmp_path: Path) -> None:
    matrix = tmp_path / "short.toml"
    matrix.write_text(SHORT)
    out = subprocess.run(
        [sys.executable, "-m", "etwrv", "faults", str(matrix), "--jobs", "2", "--out",
         str(tmp_path / "camp"), "--json"], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    brief = json.loads(out.stdout.strip().splitlines()[-1])
    assert [r["case"] for r in brief] == ["none-standing", "gap-imu-20ms-standing",
                                         "drive_error-axis_left-standing"]
    assert all(set(r) == set(CASE_KEYS) for r in brief)
    assert out.stderr.count("] ") >= 3  # a progress line per case
    full = json.loads((tmp_path / "camp" / "faults.json").read_text())["results"]
    md = (tmp_path / "camp" / "faults.md").read_text()
    for r in full:
        assert r["case"] in md
        assert r["bad_torque_frames"] == 0 and r["bus"]["torque_frames"] > 500
        assert r["pass"] == (not r["reasons"])
        # The outcome is the plant's: max |pitch| from the emulator's own trace.
        emu = read_table(Path(r["folder"]) / "emulator_trace.csv")
        assert r["max_abs_pitch_deg"] == pytest.approx(
            float(abs(emu["pitch_rad"]).max()) * 57.29577951308232, abs=1e-3)
        assert r["controller_exit_early"] is None
        if not r["pass"]:
            assert (tmp_path / "camp" / "failed" / f"{r['case']}.png").is_file()
    none, gap, drive = full
    assert none["pass"] and none["observed_state"] == "RUNNING" and none["balanced"]
    # The gap was injected where and as long as asked, and logged with its time.
    events = [(e["event"], e["t_s"]) for e in gap["fault_events"]]
    assert events == [("start", pytest.approx(1.01)), ("end", pytest.approx(1.03))]
    assert "gap imu 20 ms" in (Path(gap["folder"]) / "faults.log").read_text()
    if gap["observed_state"] in ("SAFE", "FAULT"):  # reported as failing, never skipped
        assert not gap["pass"] and gap["reaction_ms"] is not None
    # The drive-error row holds: FAULT within one heartbeat period (+1 cycle), drives IDLE.
    assert drive["observed_state"] == "FAULT" and drive["pass"], drive["reasons"]
    assert 0.0 <= drive["reaction_ms"] <= 102.0
    assert "drive_error" in drive["fault_bits_after_onset"]
    assert all(x is not None and x - 1.01 <= 0.104 for x in drive["drives_idle_at_s"])
    assert drive["bus"]["after_latch_nonzero"] == 0


@pytest.mark.parametrize(("args", "message"), [
    (["--fault", "gap:imu"], "--fault 'gap:imu': 'imu' is not key=value"),
    (["--fault", "gapp:target=imu"], ".kind: must be one of"),
    (["--mode", "inprocess", "--fault", "gap:target=imu,start_s=1,duration_s=0.1"],
     "faults need --mode lockstep or realtime"),
])
def test_run_fault_option_errors_are_one_line(args: list[str], message: str) -> None:
    out = subprocess.run([sys.executable, "-m", "etwrv", "run", "fig3", *args],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2, out.stderr
    assert message in out.stderr and "Traceback" not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1


@pytest.mark.slow
def test_dask_gives_the_results_of_jobs(tmp_path: Path) -> None:
    """--dask on a LocalCluster with two workers: the same lockstep results as --jobs."""
    distributed = pytest.importorskip("distributed", reason="the cluster extra is not installed")
    from etwrv.commands.faults import run_cases
    from etwrv.faults.report import brief

    cases = list(parse_matrix(__import__("tomllib").loads(SHORT)))[:2]
    local = run_cases(cases, "lockstep", tmp_path / "jobs", jobs=2, progress=None)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        remote = run_cases(cases, "lockstep", tmp_path / "dask", progress=None,
                           dask_address=cluster.scheduler_address)
    assert [brief(r) for r in remote] == [brief(r) for r in local]
    assert [r["folder"] for r in remote] == [str(tmp_path / "dask" / c.name) for c in cases]


def _torque_off_result(states: list[tuple[str, float]]) -> dict[str, object]:
    """A drive_dead result as analyse_case leaves it, with the given (state, t_s) changes."""
    return {
        "bad_torque_frames": 0, "controller_exit_early": None, "emulator_exit": 0,
        "bus": {}, "mode": "lockstep", "onset_s": 3.01, "balanced": False, "fell_at_s": 3.7,
        "states": [{"state": name, "t_s": t} for name, t in states],
        "observed_state": states[1][0] if len(states) > 1 else states[0][0],
        "reaction_ms": None, "final_state": states[-1][0], "final_speed_m_s": 0.0,
        "drives_idle_at_s": [3.348, 3.01], "torque_cut_at_s": None,
        "first_bit_t_s": {"heartbeat_lost": 3.348}, "last_fault_start_s": 3.01,
        "flood_frames_sent": 0,
    }


def test_torque_off_is_judged_on_the_cut_not_the_first_state_change() -> None:
    """A dead drive: its estimates stop first (DEGRADED after the 0.2 s encoder interval), its
    heartbeat timeout then gives FAULT; the row's bound is on the torque cut (352 ms)."""
    from etwrv.faults.analyse import verdict

    case = next(c for c in load_matrix() if c.name == "drive_dead-axis_right-permanent-riding")
    assert case.bound_ms == 352
    ok = _torque_off_result([("RUNNING", 0.0), ("DEGRADED", 3.208), ("FAULT", 3.348)])
    assert verdict(case, ok, True, 3.01) == []
    late = _torque_off_result([("RUNNING", 0.0), ("DEGRADED", 3.208), ("FAULT", 3.45)])
    assert any("> bound 352 ms" in reason for reason in verdict(case, late, True, 3.01))
    unfelt = {**ok, "first_bit_t_s": {}}  # FAULT without the row's bit: not this row's reaction
    assert any("heartbeat_lost" in reason for reason in verdict(case, unfelt, True, 3.01))
    never = _torque_off_result([("RUNNING", 0.0), ("DEGRADED", 3.208)])
    assert any("no SAFE/FAULT" in reason for reason in verdict(case, never, False, 3.01))


def _trace(folder: Path, speed_error_m_s: float, end_s: float = 6.0) -> None:
    """An emulator trace riding at 0.8 m/s with a square-wave speed error of the given size
    (its RMS is that size) and a 2° pitch."""
    folder.mkdir()
    lines = ["t_s,speed_cmd_m_s,speed_m_s,pitch_rad"]
    for k in range(round(end_s / 0.002) + 1):
        err = speed_error_m_s if k % 2 else -speed_error_m_s
        lines.append(f"{k * 0.002:.3f},0.8,{0.8 + err},0.0349")
    (folder / "emulator_trace.csv").write_text("\n".join(lines) + "\n")


def test_speed_rms_is_judged_against_the_no_fault_case(tmp_path: Path) -> None:
    """The loss and jitter bar: the RMS speed error after the onset at most 1.5x the no-fault
    case's over the same window, from the plant traces of both; a too short baseline fails."""
    from etwrv.faults.analyse import apply_baselines, safety_failed, speed_rms_error_m_s

    cases = {c.name: c for c in load_matrix()}
    assert cases["loss-imu-20pct-riding"].speed_rms_ratio == 1.5
    assert cases["jitter-imu-3ms-riding"].speed_rms_ratio == 1.5
    _trace(tmp_path / "base", 0.02)
    _trace(tmp_path / "short", 0.02, end_s=4.0)
    for name, err in (("ok", 0.029), ("bad", 0.031)):
        _trace(tmp_path / name, err)
    assert speed_rms_error_m_s(read_table(tmp_path / "ok" / "emulator_trace.csv"), 3.0,
                               6.0) == pytest.approx(0.029)

    def result(name: str, ratio: float | None = 1.5) -> dict[str, object]:
        err = 0.029 if name == "ok" else 0.031
        return {"case": name, "kind": "loss", "riding": True, "pitch_margin_deg": None,
                "speed_rms_ratio": ratio, "max_abs_pitch_after_onset_deg": 2.0,
                "speed_rms_error_after_onset_m_s": err, "onset_s": 3.01, "duration_s": 6.0,
                "reasons": [], "pass": True, "folder": str(tmp_path / name)}

    base = {"case": "none-riding", "kind": "none", "riding": True, "pass": True,
            "folder": str(tmp_path / "base")}
    ok, bad, unjudged = result("ok"), result("bad"), result("bad", ratio=None)
    apply_baselines([base, ok, bad, unjudged])
    assert ok["pass"] and ok["speed_rms_vs_baseline"] == pytest.approx(1.45)
    assert ok["baseline_speed_rms_error_m_s"] == pytest.approx(0.02)
    assert not bad["pass"] and "at most 1.5x" in str(bad["reasons"])
    # A performance bar: the case fails, `--strict` and CI's gate do not (safety_failed).
    assert bad["performance_reasons"] == bad["reasons"] and not safety_failed(bad)
    assert safety_failed({**bad, "reasons": [*bad["reasons"], "torque cut at 3.2 s"]})
    assert not safety_failed(ok)
    assert unjudged["pass"] and not unjudged["reasons"]
    short = {**base, "folder": str(tmp_path / "short")}
    again = result("ok")
    apply_baselines([short, again])
    assert not again["pass"] and "does not cover" in str(again["reasons"])
    alone = result("ok")
    apply_baselines([alone])
    assert not alone["pass"] and "compare the speed" in str(alone["reasons"])


def test_speed_rms_baseline_is_the_mean_of_the_no_fault_seeds(tmp_path: Path) -> None:
    """The no-fault case's ``seeds`` replicas (named -seedN, not quick) are the speed bar's
    baseline: the mean RMS of the passing ones that cover the window; the pitch margin stays
    on the scenario's own seed."""
    from etwrv.faults.analyse import apply_baselines

    cases = {c.name: c for c in load_matrix()}
    replicas = [c for c in cases.values() if c.kind == "none" and c.riding]
    assert [c.seed for c in replicas] == [None, 4, 5, 6, 7, 8]
    assert [c.name for c in replicas][:2] == ["none-riding", "none-riding-seed4"]
    assert not any(c.quick for c in replicas[1:])
    assert case_scenario(replicas[1]).seed == 4
    assert case_scenario(replicas[0]).seed == load_scenario("fig3").seed == 3
    for bad in ([1, 1], [-1], ["3"], 3, [True]):
        with pytest.raises(MatrixError, match=r"case\[0\]\.seeds: must be an array"):
            parse_matrix({"case": [{"kind": "none", "expect": "none", "seeds": bad}]})

    for name, err in (("s3", 0.02), ("s4", 0.04), ("s5", 0.30), ("fault", 0.044)):
        _trace(tmp_path / name, err)
    _trace(tmp_path / "short", 0.01, end_s=4.0)

    def none(name: str, seed: int | None, passed: bool = True) -> dict[str, object]:
        return {"case": name, "kind": "none", "riding": True, "seed": seed, "pass": passed,
                "folder": str(tmp_path / name)}

    fault = {"case": "loss", "kind": "loss", "riding": True, "pitch_margin_deg": 1.0,
             "speed_rms_ratio": 1.5, "max_abs_pitch_after_onset_deg": 2.0,
             "speed_rms_error_after_onset_m_s": 0.044, "onset_s": 3.01, "duration_s": 6.0,
             "reasons": [], "pass": True, "folder": str(tmp_path / "fault")}
    # s5 failed (its error is not a baseline), short does not cover the window.
    apply_baselines([none("s3", None), none("s4", 4), none("s5", 5, passed=False),
                     none("short", 6), fault])
    assert fault["baseline_speed_rms_error_m_s"] == pytest.approx(0.03)
    assert set(fault["baseline_speed_rms_by_case"]) == {"s3", "s4"}  # type: ignore[arg-type]
    assert fault["speed_rms_vs_baseline"] == pytest.approx(0.044 / 0.03, abs=1e-3)
    assert fault["pass"], fault["reasons"]  # 1.47x the mean; 2.2x seed 3's alone
    assert fault["baseline_max_abs_pitch_deg"] == pytest.approx(2.0)  # from s3 (0.0349 rad)
    worse = {**fault, "speed_rms_error_after_onset_m_s": 0.046, "reasons": [], "pass": True}
    apply_baselines([none("s3", None), none("s4", 4), worse])
    assert not worse["pass"] and "the mean of 2 no-fault runs" in str(worse["reasons"])


def test_a_bound_is_met_at_exactly_its_value() -> None:
    """An orderly stop two controller cycles after its signal is 4 ms, within its 4 ms bound;
    in floating point (3.0 + 2·0.002 − 3.0)·1e3 is 4.0000000000000036, and the campaign
    judged kill-controller-TERM-standing over its bound (lockstep, 2026-12-17)."""
    from etwrv.faults.analyse import elapsed_ms

    for ref in (0.0, 2.01, 3.0, 4.002, 12345.678):
        assert elapsed_ms(ref, ref + 2 * 0.002) == 4.0
        assert elapsed_ms(ref, ref + 0.2021) > 202.0


@pytest.mark.parametrize(("states", "expected"), [
    ((2, 2, 2, 3, 3), 1),  # the next cycle after the signal stopped
    ((2, 2, 3), 1),        # the cycle in flight (stamped before the signal) stopped, then exit
    ((2, 2, 2, 2, 4), 2),  # FAULT two cycles after the signal
    ((2, 2, 2, 2, 2), None),
])
def test_cycles_to_stop_counts_the_cycle_the_signal_landed_in(
        tmp_path: Path, states: tuple[int, ...], expected: int | None) -> None:
    """Rows are stamped with their cycle's start: with the signal at 10.0045 s the third row
    (10.004 s) is the cycle in flight. Its SAFE was counted as never reached (2026-12-25,
    tests/test_safety_rows.py in CI: SAFE stamped 0.1 ms before the signal, no row after)."""
    from etwrv.faults.analyse import cycles_to_stop

    rows = "".join(f"{10.0 + 0.002 * i:.4f},{i},{s}\n" for i, s in enumerate(states))
    (tmp_path / "controller_trace.csv").write_text("mono_s,cycle,state\n" + rows)
    assert cycles_to_stop(tmp_path, 10.0045) == expected

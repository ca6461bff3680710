"""tools/faults_gate.py: CI fails a real-time case only when it failed in every run."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

TOOL = Path(__file__).resolve().parent.parent / "tools" / "faults_gate.py"


def _run_folder(root: Path, name: str, passes: dict[str, bool]) -> Path:
    folder = root / name
    folder.mkdir()
    results = [{"case": c, "pass": ok, "reasons": [] if ok else [f"{c} fell"]}
               for c, ok in passes.items()]
    (folder / "faults.json").write_text(json.dumps({"header": {}, "results": results}))
    return folder


def _gate(*folders: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, str(TOOL), *map(str, folders)],
                          capture_output=True, text=True, timeout=60)


def test_a_case_failing_in_every_run_fails_the_gate(tmp_path: Path) -> None:
    one = _run_folder(tmp_path, "1", {"none-riding": True, "loss-imu-20pct-riding": False,
                                      "gap-imu-10ms-riding": False})
    two = _run_folder(tmp_path, "2", {"none-riding": True, "loss-imu-20pct-riding": False,
                                      "gap-imu-10ms-riding": True})
    out = _gate(one, two)
    assert out.returncode == 1, out.stdout
    assert "1 of 3 cases failed in all 2 runs: loss-imu-20pct-riding" in out.stdout
    assert "gap-imu-10ms-riding: failed in run 1 of 2: gap-imu-10ms-riding fell" in out.stdout


def test_a_failure_in_one_run_only_is_reported_not_fatal(tmp_path: Path) -> None:
    one = _run_folder(tmp_path, "1", {"none-riding": True, "stall-controller-50ms": False})
    two = _run_folder(tmp_path, "2", {"none-riding": True, "stall-controller-50ms": True})
    out = _gate(one, two)
    assert out.returncode == 0, out.stdout
    assert "(1 failed in some)" in out.stdout and "stall-controller-50ms: failed in run 1" \
        in out.stdout


def test_a_performance_bar_alone_is_reported_not_fatal(tmp_path: Path) -> None:
    reason = "RMS speed error after the onset 0.008 m/s vs 0.005 m/s without the fault"
    runs = []
    for name in ("1", "2"):
        folder = tmp_path / name
        folder.mkdir()
        results = [{"case": "loss-imu-20pct-riding", "pass": False, "reasons": [reason],
                    "performance_reasons": [reason]}]
        (folder / "faults.json").write_text(json.dumps({"header": {}, "results": results}))
        runs.append(folder)
    out = _gate(*runs)
    assert out.returncode == 0, out.stdout
    assert "failed in run 1, 2 of 2" in out.stdout and "performance bar only" in out.stdout
    # The summary says so too, not "none failed in all runs" alone.
    assert ("none of 1 cases failed a safety bar in all 2 runs (1 failed in some; 1 failed in "
            "all of them on a performance bar alone: loss-imu-20pct-riding)") in out.stdout


def test_unreadable_or_unlike_runs_are_exit_2(tmp_path: Path) -> None:
    one = _run_folder(tmp_path, "1", {"none-riding": True})
    other = _run_folder(tmp_path, "2", {"gap-imu-10ms-riding": True})
    out = _gate(one, other)
    assert out.returncode == 2 and "same cases" in out.stderr
    missing = _gate(one, tmp_path / "nowhere")
    assert missing.returncode == 2 and "run `etwrv faults" in missing.stderr
    assert "Traceback" not in missing.stderr

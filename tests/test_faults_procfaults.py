"""The process faults (stall, hog, kill) against a stand-in process, on a clock the test drives."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

from etwrv.faults.procfaults import ProcessFaults
from plant_emulator.faults import parse_fault_option

SLEEPER = [sys.executable, "-c", "import time\nfor _ in range(600):\n    time.sleep(0.05)\n"]


def _state(pid: int) -> str:
    return Path(f"/proc/{pid}/stat").read_text().split(") ")[1][0]


class _Clock:
    """Scenario time under the test's control (None: not released yet)."""

    def __init__(self) -> None:
        self.t: float | None = None

    def __call__(self) -> float | None:
        return self.t


def _wait(cond, limit_s: float = 10.0) -> bool:  # type: ignore[no-untyped-def]
    end = time.monotonic() + limit_s
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.005)
    return False


def test_stall_stops_and_resumes_the_process_on_the_scenario_clock() -> None:
    proc = subprocess.Popen(SLEEPER)
    clock = _Clock()
    faults = ProcessFaults([parse_fault_option("stall:start_s=1.0,duration_s=0.3"),
                            parse_fault_option("gap:target=imu,start_s=0.5,duration_s=1")],
                           {"controller": proc.pid}, clock)
    try:
        faults.start()
        time.sleep(0.05)
        assert faults.events == [] and _state(proc.pid) != "T"  # not released: nothing
        clock.t = 0.99
        time.sleep(0.05)
        assert faults.events == []
        clock.t = 1.0
        assert _wait(lambda: _state(proc.pid) == "T")  # stopped
        assert _wait(lambda: len(faults.events) == 2)  # ... and resumed
        assert _state(proc.pid) != "T" and proc.poll() is None
        assert [(e["event"], e["kind"], e["t_s"]) for e in faults.events] == [
            ("start", "stall", 1.0), ("end", "stall", 1.0)]
    finally:
        faults.stop()
        proc.kill()
        proc.wait()


def test_kill_and_hog() -> None:
    proc = subprocess.Popen(SLEEPER)
    clock = _Clock()
    clock.t = 5.0
    faults = ProcessFaults([parse_fault_option("kill:target=controller,start_s=2"),
                            parse_fault_option("hog:start_s=3,duration_s=0.2,workers=2")],
                           {"controller": proc.pid, "emulator": -1}, clock)
    faults.start()
    assert proc.wait(timeout=10) == -9
    assert _wait(lambda: len(faults.events) == 2)
    # The start is logged, then the workers are spawned: wait for them, not only for the log.
    assert _wait(lambda: len(faults._hogs) == 2)
    hogs = list(faults._hogs)
    for hog in hogs:  # each ends by itself after its duration
        assert hog.wait(timeout=30) == 0
    faults.stop()
    assert [e["kind"] for e in faults.events] == ["kill", "hog"]


def test_never_signals_pid_zero() -> None:
    clock = _Clock()
    clock.t = 1.0
    faults = ProcessFaults([parse_fault_option("kill:target=emulator,start_s=0")],
                           {"controller": 0}, clock)
    faults.start()
    faults.join(timeout=5)
    assert faults.events[0]["event"] == "no such process"
    faults.stop()


def test_kill_with_term_is_an_orderly_stop_request() -> None:
    """``signal = "TERM"``: the process gets SIGTERM (its handler runs), not SIGKILL."""
    handler = ("import signal, sys, time\n"
               "signal.signal(signal.SIGTERM, lambda *a: sys.exit(7))\n"
               "print('ready', flush=True)\n"
               "for _ in range(600):\n    time.sleep(0.05)\n")
    proc = subprocess.Popen([sys.executable, "-c", handler], stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
    clock = _Clock()
    clock.t = 1.0
    faults = ProcessFaults([parse_fault_option("kill:target=controller,start_s=0.5,signal=TERM")],
                           {"controller": proc.pid}, clock)
    faults.start()
    assert proc.wait(timeout=10) == 7  # its own exit code: the handler ran
    faults.stop()
    assert [(e["event"], e["kind"]) for e in faults.events] == [("start", "kill")]

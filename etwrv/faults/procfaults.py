"""Faults that need a process, played by etwrv (not the emulator): stall, hog, kill.

* ``stall``: SIGSTOP of the controller process, SIGCONT ``duration_s`` later;
* ``hog``: one busy-looping Python process per core (``workers``, 0 = ``os.cpu_count()``), each
  ending itself after ``duration_s`` (and killed at the end of the run at the latest);
* ``kill``: SIGKILL of the controller or the emulator (``signal = "TERM"`` or ``"INT"``: the
  orderly stop a supervisor asks for).

The schedule is the scenario's: ``start_s`` after the release. :class:`ProcessFaults` is a thread
that learns the scenario time from a callable (the runner derives it from the emulator's release
line and, in lockstep, the SIM_SYNC count) and logs every action with both clocks in
:attr:`ProcessFaults.events`. In lockstep a stall is invisible by construction (the emulator
waits for the controller, up to ``--lockstep-timeout-s``); the campaign still runs it.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

from plant_emulator.faults import FaultSpec

_HOG = "import time\nend = time.monotonic() + {d}\nwhile time.monotonic() < end:\n    pass\n"
# A stall is timed by a helper process of its own: in etwrv's process the bus recorder thread
# holds the GIL, and a 20 ms wait there lasted 55-70 ms on a loaded host.
_STALLER = """
import os, signal, sys, time
try:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(60))
except (OSError, AttributeError):
    pass
pid, duration_s = int(sys.argv[1]), float(sys.argv[2])
sys.stdin.readline()
t0 = time.monotonic()
os.kill(pid, signal.SIGSTOP)
time.sleep(duration_s)
os.kill(pid, signal.SIGCONT)
print(t0, time.monotonic(), flush=True)
"""


class ProcessFaults(threading.Thread):
    """Plays the stall/hog/kill specs against the given process IDs (see the module docstring)."""

    def __init__(self, specs: Sequence[FaultSpec], pids: dict[str, int],
                 scenario_time_s: Callable[[], float | None], poll_s: float = 0.001) -> None:
        super().__init__(name="process-faults", daemon=True)
        self.specs = sorted((s for s in specs if not s.in_emulator), key=lambda s: s.start_s)
        self.pids = pids
        self._time = scenario_time_s
        self._poll_s = poll_s
        self._stop_event = threading.Event()
        self._hogs: list[subprocess.Popen[bytes]] = []
        self._stallers: dict[int, subprocess.Popen[str]] = {}
        self.events: list[dict[str, Any]] = []

    def _log(self, spec: FaultSpec, event: str, t_s: float | None) -> None:
        self.events.append({"event": event, "t_s": None if t_s is None else round(t_s, 6),
                            "mono_s": round(time.monotonic(), 6), "kind": spec.kind,
                            "target": spec.target, "fault": spec.label()})

    def _wait_until(self, t_s: float) -> float | None:
        while not self._stop_event.is_set():
            now = self._time()
            if now is not None and now >= t_s:
                return now
            self._stop_event.wait(self._poll_s)
        return None

    def run(self) -> None:
        pid = self.pids.get("controller", 0)
        for i, spec in enumerate(self.specs):  # ready before the onset
            if spec.kind == "stall" and pid > 0:
                self._stallers[i] = subprocess.Popen(
                    [sys.executable, "-c", _STALLER, str(pid), repr(spec.duration_s or 0.0)],
                    stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        for i, spec in enumerate(self.specs):
            now = self._wait_until(spec.start_s)
            if now is None:
                return
            pid = self.pids.get(spec.target, 0)
            if spec.kind != "hog" and pid <= 0:  # never 0: os.kill(0, ...) is the whole group
                self._log(spec, "no such process", now)
                continue
            self._log(spec, "start", now)
            try:
                if spec.kind == "stall":
                    self._stall(i, spec)
                elif spec.kind == "kill":
                    os.kill(pid, getattr(signal, "SIG" + str(spec.param("signal"))))
                elif spec.kind == "hog":
                    self._start_hog(spec)
            except ProcessLookupError:
                self._log(spec, "process gone", self._time())

    def _stall(self, i: int, spec: FaultSpec) -> None:
        staller = self._stallers[i]
        assert staller.stdin is not None and staller.stdout is not None
        staller.stdin.write("go\n")
        staller.stdin.flush()
        line = staller.stdout.readline().split()
        staller.wait()
        if len(line) == 2:  # the helper's own clock: when the stop and the resume happened
            self.events[-1]["mono_s"] = round(float(line[0]), 6)
            self._log(spec, "end", self._time())
            self.events[-1]["mono_s"] = round(float(line[1]), 6)
        else:
            self._log(spec, "stall helper failed", self._time())

    def _start_hog(self, spec: FaultSpec) -> None:
        workers = int(spec.param("workers")) or (os.cpu_count() or 1)
        code = _HOG.format(d=float(spec.duration_s or 0.0))
        self._hogs = [subprocess.Popen([sys.executable, "-c", code]) for _ in range(workers)]

    def stop(self) -> None:
        """End the thread; resume a stalled controller; end the hog workers."""
        self._stop_event.set()
        self.join(timeout=5.0)
        pid = self.pids.get("controller", 0)
        if pid > 0 and any(spec.kind == "stall" for spec in self.specs):
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.kill(pid, signal.SIGCONT)
        for staller in self._stallers.values():
            if staller.poll() is None:
                staller.kill()
            staller.wait()
        for hog in self._hogs:
            if hog.poll() is None:
                hog.kill()
            hog.wait()

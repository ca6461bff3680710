"""Run a scenario as two real processes on one CAN bus: the emulator and the controller.

``run_two_process(scenario, mode, controller, out_dir)`` opens the bus (a bus that does not
open, or python-can's in-process ``virtual``, is refused before anything is written), writes
``scenario.json`` (the scenario document the emulator reads), starts a bus recorder
(``bus.log``), the controller (``python -m firmware_py``) and the emulator (``python -m
plant_emulator``) as subprocesses in OUT, waits for the emulator to finish the scenario, stops
the controller with SIGTERM, joins both processes' traces into ``trace.csv`` (the columns of
:mod:`etwrv.analysis.trace`), and writes ``metrics.json`` (the in-process metrics plus
``interrupted``, ``bus`` and ``processes``) and ``plot.png``.

The bus (etwrv.runners.busconfig): python-can's configuration when it names an interface
(``CAN_INTERFACE`` etc., or a can.conf), otherwise python-can's ``udp_multicast`` on a group and
port of this run's own, so concurrent runs never hear each other. ``OUT/commands.txt`` holds
both command lines as they ran, every bus setting included (udp_multicast's port too, also when
it came from can.conf or CAN_CONFIG), written once both processes have started.
"""

from __future__ import annotations

import json
import math
import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from etwrv.analysis.buslog import BusRecorder
from etwrv.analysis.busmetrics import bus_metrics
from etwrv.analysis.metrics import compute_metrics, interrupted_metrics
from etwrv.analysis.plot import run_title
from etwrv.runners.busconfig import (
    TwoProcessError,
    bus_arguments,
    check_bus,
    open_config_bus,
    run_bus_config,
)
from etwrv.runners.controlconfig import write_controller_config
from etwrv.runners.modes import BUS_MODE_NAMES, BUS_MODES, Mode
from etwrv.runners.runfiles import fault_names, join_traces
from etwrv_can.ids import IMU_TX3_ID
from plant_emulator.scenario import Scenario

PROGRESS_TTY_S = 0.5  # a \r-updated line on a terminal
PROGRESS_LINE_S = 1.0  # one line per second when stderr is a file or a pipe


def _tail(path: Path, lines: int = 15) -> str:
    try:
        text = path.read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError:
        return ""
    tail = [line for line in text[-lines:] if line.strip()]
    return "\n".join(tail) if tail else f"(nothing in {path.name})"


def _stop(proc: subprocess.Popen[bytes], timeout_s: float = 5.0) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return int(proc.returncode)


def _commands_text(ctrl_cmd: list[str], emu_cmd: list[str]) -> str:
    return (
        "# The two processes of this run, on one bus, with every bus setting. Paths are\n"
        "# relative to the run folder: run them from it, the controller first.\n"
        f"{shlex.join(ctrl_cmd)}\n{shlex.join(emu_cmd)}\n"
    )


class _Progress:
    """Progress on stderr: a line updated in place on a terminal, else a line per second."""

    def __init__(self, label: str, duration_s: float, enabled: bool) -> None:
        self.label, self.duration_s, self.enabled = label, duration_s, enabled
        self.tty = sys.stderr.isatty()
        self.every_s = PROGRESS_TTY_S if self.tty else PROGRESS_LINE_S
        self.last = -math.inf
        self.shown = False

    def show(self, now: float, wall_s: float, simulated_s: float | None) -> None:
        if not self.enabled or now - self.last < self.every_s:
            return
        self.last = now
        done = (f"{simulated_s:6.2f} s simulated (incl. stand)" if simulated_s is not None
                else "running")
        line = f"{self.label}: {done} / {self.duration_s:.1f} s, {wall_s:5.1f} s wall"
        try:
            if self.tty:
                print(f"\r{line}", end="", file=sys.stderr, flush=True)
            else:
                print(line, file=sys.stderr, flush=True)
            self.shown = True
        except OSError:  # stderr gone (closed pipe): the run goes on without progress
            self.enabled = False

    def end(self) -> None:
        if self.enabled and self.shown and self.tty:
            print(file=sys.stderr, flush=True)


def run_two_process(
    scenario: Scenario,
    mode: str = Mode.LOCKSTEP,
    controller: str = "fwnn",
    out_dir: str | Path = "runs/latest",
    *,
    progress: bool | None = None,
    bus_log: str | None = "bus.log",
    bus_config: dict[str, Any] | None = None,
    controller_args: tuple[str, ...] = (),
    emulator_args: tuple[str, ...] = (),
    timeout_s: float | None = None,
    write_plot: bool = True,
    backend: str = "float",
) -> dict[str, Any]:
    """Run ``scenario`` with both processes; return the metrics (also in OUT/metrics.json).

    Both processes run in OUT with paths relative to it (so commands.txt can be pasted there).
    ``bus_log=None`` runs without the bus recorder (metrics["bus"] is then None): on a bus
    where every receiver decodes every frame (udp_multicast), the recorder is a third busy
    process, and the benchmark measures the closed loop without it. A KeyboardInterrupt
    (Ctrl-C) stops both processes, and the metrics of what was complete are returned with
    ``interrupted`` true. Raises BusUnavailableError before anything is written when the bus cannot
    be opened, TwoProcessError when a process fails.
    """
    if mode not in BUS_MODES:
        raise ValueError(f"mode must be one of {BUS_MODE_NAMES}, got {mode!r}")
    out = Path(out_dir)
    config = run_bus_config(bus_config)
    check_bus(config)
    # Open the bus first: a bus that does not open is a one-line error and leaves no files.
    probe = open_config_bus(config)
    out.mkdir(parents=True, exist_ok=True)
    recorder = None
    if bus_log is not None:
        recorder = BusRecorder(probe, out / bus_log,
                               sample_period_s=1.0 / scenario.control_rate_hz
                               if mode == Mode.LOCKSTEP else None)
    else:
        probe.shutdown()
    bus_args = bus_arguments(config)
    (out / "scenario.json").write_text(json.dumps(scenario.to_document(), indent=1))
    rate = scenario.control_rate_hz
    py = sys.executable
    ctrl_cmd = [
        py, "-m", "firmware_py", *bus_args,
        "--trigger", "sync" if mode == Mode.LOCKSTEP else "timer",
        "--rate-hz", repr(rate), "--controller", controller, "--backend", backend,
        "--stats-out", "controller_stats.json", "--trace-out", "controller_trace.csv",
        *(["--no-realtime"] if mode == Mode.LOCKSTEP else []),
        *controller_args,
    ]
    ctrl_cmd += ["--config", write_controller_config(scenario, controller, out).name]
    emu_cmd = [
        py, "-m", "plant_emulator", *bus_args, "--scenario", "scenario.json",
        "--mode", mode, "--out", ".", *emulator_args,
    ]
    show = _Progress(f"{scenario.name} {mode}", scenario.duration_s,
                     sys.stderr.isatty() if progress is None else progress)
    limit_s = timeout_s if timeout_s is not None else 120.0 + 20.0 * scenario.duration_s
    if recorder is not None:
        recorder.start()
    ctrl_log = (out / "controller.log").open("wb")
    emu_log = (out / "emulator.log").open("wb")
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    emu: subprocess.Popen[bytes] | None = None
    interrupted = False
    t0 = time.monotonic()
    ctrl = subprocess.Popen(ctrl_cmd, stdout=ctrl_log, stderr=subprocess.STDOUT, env=env,
                            cwd=out)
    try:
        time.sleep(0.2)
        emu = subprocess.Popen(emu_cmd, stdout=emu_log, stderr=subprocess.STDOUT, env=env,
                               cwd=out)
        (out / "commands.txt").write_text(_commands_text(ctrl_cmd, emu_cmd))
        while emu.poll() is None:
            if ctrl.poll() is not None:
                raise TwoProcessError(
                    f"the controller exited ({ctrl.returncode}) before the emulator finished: "
                    + _tail(out / "controller.log", 3).replace("\n", " | ")
                    + f" (logs in {out})"
                )
            now = time.monotonic()
            if now - t0 > limit_s:
                raise TwoProcessError(f"the run did not finish within {limit_s:.0f} s "
                                      f"(logs in {out})")
            show.show(now, now - t0, None if recorder is None
                      else recorder.frames_of(IMU_TX3_ID) / rate)
            time.sleep(0.05)
        show.end()
        if emu.returncode != 0:
            raise TwoProcessError(
                f"the emulator failed ({emu.returncode}): "
                + _tail(out / "emulator.log", 3).replace("\n", " | ") + f" (logs in {out})"
            )
    except KeyboardInterrupt:
        interrupted = True
        show.end()
    finally:
        if emu is not None and emu.poll() is None:
            _stop(emu)
        ctrl_rc = _stop(ctrl)
        if recorder is not None:
            recorder.stop()
            recorder.close_bus()
        ctrl_log.close()
        emu_log.close()
    wall_s = time.monotonic() - t0
    if interrupted:
        return _finish_interrupted(scenario, mode, controller, out, bus_log, ctrl_rc, wall_s,
                                   write_plot)
    return _finish(scenario, mode, controller, out, bus_log, ctrl_rc, wall_s, write_plot)


def _finish_interrupted(scenario: Scenario, mode: str, controller: str, out: Path,
                        bus_log: str | None, ctrl_rc: int, wall_s: float,
                        write_plot: bool) -> dict[str, Any]:
    """The metrics of what both processes wrote before they stopped, marked interrupted."""
    try:
        metrics = _finish(scenario, mode, controller, out, bus_log, ctrl_rc, wall_s,
                          write_plot, interrupted=True)
    except (OSError, ValueError) as exc:  # a process stopped before writing its files
        metrics = interrupted_metrics(scenario, mode, controller, f"no complete result: {exc}")
        (out / "metrics.json").write_text(json.dumps(metrics, indent=1, default=str))
    return metrics


def _finish(
    scenario: Scenario,
    mode: str,
    controller: str,
    out: Path,
    bus_log: str | None,
    ctrl_rc: int,
    wall_s: float,
    write_plot: bool,
    interrupted: bool = False,
) -> dict[str, Any]:
    stats = json.loads((out / "controller_stats.json").read_text())
    emu = json.loads((out / "emulator.json").read_text())
    trace = join_traces(out / "emulator_trace.csv", out / "controller_trace.csv")
    trace.write_csv(out / "trace.csv")
    faults = fault_names(trace)
    metrics = compute_metrics(
        trace, scenario, mode, controller,
        deadline_misses=int(stats.get("loop", {}).get("missed_cycles", 0)), faults=faults,
    )
    # Ended by a signal: Ctrl-C here, or SIGINT sent to the whole process group.
    metrics["interrupted"] = interrupted or str(emu.get("end_reason", "")).startswith("signal")
    metrics["bus"] = (bus_metrics(out / bus_log, scenario.control_rate_hz)
                      if bus_log is not None else None)
    metrics["processes"] = {
        "controller_exit": ctrl_rc,
        "wall_s": round(wall_s, 3),
        "sim_per_wall": round(scenario.duration_s / wall_s, 3) if wall_s > 0 else None,
        "controller": stats,
        "emulator": emu,
    }
    (out / "metrics.json").write_text(json.dumps(metrics, indent=1, default=str))
    if write_plot:
        from etwrv.analysis.plot import plot_run

        plot_run(trace, out / "plot.png", title=run_title(scenario.name, controller, mode,
                                                          str(stats.get("backend", "float"))))
    return metrics

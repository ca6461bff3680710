"""Run a scenario as two real processes on one CAN bus: the emulator and the controller.

``run_two_process(scenario, mode, controller, out_dir)`` opens the bus (a bus that does not
open, or python-can's in-process ``virtual``, is refused before anything is written), writes
``scenario.json`` (the scenario document the emulator reads), starts a bus recorder
(``bus.log``), the controller (``python -m firmware_py``) and the emulator (``python -m
plant_emulator``) as subprocesses in OUT, waits for the emulator to finish the scenario, stops
the controller with SIGTERM, joins both processes' traces into ``trace.csv`` (the columns of
:mod:`etwrv.analysis.trace`), and writes ``metrics.json`` (the in-process metrics plus
``interrupted``, ``bus`` and ``processes``) and ``plot.png``.

The bus: python-can's configuration when it names an interface (``CAN_INTERFACE`` etc., or a
can.conf), otherwise python-can's ``udp_multicast`` on a group and port of this run's own, so
concurrent runs never hear each other. ``OUT/commands.txt`` holds both command lines as they
ran, every bus setting included (udp_multicast's port too, also when it came from can.conf or
CAN_CONFIG), written once both processes have started.
"""

from __future__ import annotations

import json
import math
import os
import random
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import can
import can.util

from etwrv.analysis.buslog import BusRecorder
from etwrv.analysis.busmetrics import bus_metrics
from etwrv.analysis.metrics import compute_metrics, interrupted_metrics
from etwrv.analysis.plot import run_title
from etwrv.runners.runfiles import fault_names, join_traces
from etwrv_can.cliargs import bus_error
from etwrv_can.link import IMU_IDS, open_bus
from plant_emulator.scenario import Scenario

IMU_TX3_ID = IMU_IDS[-1]  # the last frame of a sample: one per published sample

MODES = ("lockstep", "realtime")
# python-can interfaces that live inside one process and so cannot join the two.
IN_PROCESS_INTERFACES = ("virtual",)
PROGRESS_TTY_S = 0.5  # a \r-updated line on a terminal
PROGRESS_LINE_S = 1.0  # one line per second when stderr is a file or a pipe


class TwoProcessError(OSError):
    """One of the processes failed or the run timed out (message says which)."""


class BusUnavailableError(TwoProcessError):
    """The bus could not be opened, or cannot join two processes (a configuration error)."""


def embedded_bus_config(seed: int | None = None) -> dict[str, Any]:
    """A udp_multicast group and port of this run's own (IPv4, link-local TTL)."""
    rng = random.Random(seed if seed is not None else (os.getpid() << 20) ^ time.time_ns())
    group = f"239.{rng.randint(1, 254)}.{rng.randint(1, 254)}.{rng.randint(1, 254)}"
    return {"interface": "udp_multicast", "channel": group, "port": rng.randint(20000, 60000)}


def configured_bus() -> dict[str, Any] | None:
    """python-can's configuration (can.conf, then CAN_INTERFACE/CAN_CHANNEL/CAN_CONFIG) when it
    names an interface, every key of it (udp_multicast's port too), else None."""
    config = {**can.util.load_file_config(), **can.util.load_environment_config()}
    if config.get("interface"):
        return {k: v for k, v in config.items() if v is not None and v != ""}
    return None


def bus_arguments(config: dict[str, Any]) -> list[str]:
    """The can.cli options selecting ``config`` for a child process: every setting, so that a
    command line pasted from commands.txt lands on the same bus whatever the environment."""
    args = ["-i", str(config["interface"])]
    if config.get("channel") is not None:
        args += ["-c", str(config["channel"])]
    if config.get("bitrate"):
        args += ["-b", str(config["bitrate"])]
    extra = [f"{k}={v}" for k, v in config.items() if k not in ("interface", "channel", "bitrate")]
    if extra:
        args += ["--bus-kwargs", *extra]
    return args


def check_bus(config: dict[str, Any]) -> None:
    """Refuse a bus that cannot carry two processes (python-can's in-process ``virtual``)."""
    interface = str(config.get("interface"))
    if interface in IN_PROCESS_INTERFACES:
        raise BusUnavailableError(
            f"the configured bus is python-can's {interface!r} interface (CAN_INTERFACE or "
            "can.conf), which lives inside one process and cannot join the controller and the "
            "emulator; use --mode inprocess, or unset CAN_INTERFACE (a udp_multicast bus of "
            "the run's own), or choose udp_multicast/socketcan"
        )


def _open_recorder_bus(config: dict[str, Any]) -> can.BusABC:
    kwargs = {k: v for k, v in config.items() if k not in ("interface", "channel")}
    try:
        return open_bus(channel=config.get("channel"), interface=config["interface"], **kwargs)
    except Exception as exc:
        raise BusUnavailableError(
            bus_error(exc, str(config["interface"]), config.get("channel"))
        ) from exc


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
    mode: str = "lockstep",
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
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    out = Path(out_dir)
    config = bus_config or configured_bus() or embedded_bus_config()
    check_bus(config)
    # Open the bus first: a bus that does not open is a one-line error and leaves no files.
    probe = _open_recorder_bus(config)
    out.mkdir(parents=True, exist_ok=True)
    recorder = None
    if bus_log is not None:
        recorder = BusRecorder(probe, out / bus_log,
                               sample_period_s=1.0 / scenario.control_rate_hz
                               if mode == "lockstep" else None)
    else:
        probe.shutdown()
    bus_args = bus_arguments(config)
    (out / "scenario.json").write_text(json.dumps(scenario.to_document(), indent=1))
    rate = scenario.control_rate_hz
    py = sys.executable
    ctrl_cmd = [
        py, "-m", "firmware_py", *bus_args,
        "--trigger", "sync" if mode == "lockstep" else "timer",
        "--rate-hz", repr(rate), "--controller", controller, "--backend", backend,
        "--stats-out", "controller_stats.json", "--trace-out", "controller_trace.csv",
        *(["--no-realtime"] if mode == "lockstep" else []),
        *controller_args,
    ]
    config_file = _controller_config(scenario, controller, out)
    if config_file is not None:
        ctrl_cmd += ["--config", config_file.name]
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


def _controller_config(scenario: Scenario, controller: str, out: Path) -> Path | None:
    """The in-process runner's configuration for this scenario (geometry, LQR gains), as JSON."""
    from etwrv.runners.inprocess import default_control_config

    cfg = default_control_config(scenario, controller)
    path = out / "controller_config.json"
    path.write_text(json.dumps(_config_dict(cfg), indent=1))
    return path


def _config_dict(cfg: Any) -> dict[str, Any]:
    """Only the settings that differ from ControlConfig's defaults (geometry, LQR gains)."""
    import dataclasses

    default = type(cfg)()
    return {
        f.name: (list(v) if isinstance(v := getattr(cfg, f.name), tuple) else v)
        for f in dataclasses.fields(cfg)
        if getattr(cfg, f.name) != getattr(default, f.name)
    }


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

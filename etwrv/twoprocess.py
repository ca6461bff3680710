"""Run a scenario as two real processes on one CAN bus: the emulator and the controller.

``run_two_process(scenario, mode, controller, out_dir)`` writes ``scenario.json`` (the scenario
document the emulator reads), starts a bus recorder (``bus.log``), the controller
(``python -m firmware_py``) and the emulator (``python -m plant_emulator``) as subprocesses,
waits for the emulator to finish the scenario, stops the controller with SIGTERM, joins both
processes' traces into ``trace.csv`` (the columns of :mod:`etwrv.trace`), and writes
``metrics.json`` (the in-process metrics plus ``bus`` and ``processes``) and ``plot.png``.

The bus: python-can's configuration when it names an interface (``CAN_INTERFACE`` etc., or a
can.conf), otherwise python-can's ``udp_multicast`` on a group and port of this run's own, so
concurrent runs never hear each other. Command lines are in ``OUT/commands.txt``.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import can
import can.util

from etwrv.buslog import BusRecorder
from etwrv.busmetrics import bus_metrics
from etwrv.metrics import compute_metrics
from etwrv.runfiles import fault_names, join_traces
from etwrv_can.link import open_bus
from plant_emulator.scenario import Scenario

MODES = ("lockstep", "realtime")


class TwoProcessError(OSError):
    """The bus could not be opened or one of the processes failed (message says which)."""


def embedded_bus_config(seed: int | None = None) -> dict[str, Any]:
    """A udp_multicast group and port of this run's own (IPv4, link-local TTL)."""
    rng = random.Random(seed if seed is not None else (os.getpid() << 20) ^ time.time_ns())
    group = f"239.{rng.randint(1, 254)}.{rng.randint(1, 254)}.{rng.randint(1, 254)}"
    return {"interface": "udp_multicast", "channel": group, "port": rng.randint(20000, 60000)}


def configured_bus() -> dict[str, Any] | None:
    """python-can's configuration when it names an interface, else None."""
    config = {**can.util.load_file_config(), **can.util.load_environment_config()}
    if config.get("interface"):
        return {k: config[k] for k in ("interface", "channel", "bitrate") if config.get(k)}
    return None


def bus_arguments(config: dict[str, Any]) -> list[str]:
    """The can.cli options selecting ``config`` for a child process."""
    args = ["-i", str(config["interface"])]
    if config.get("channel") is not None:
        args += ["-c", str(config["channel"])]
    if config.get("bitrate"):
        args += ["-b", str(config["bitrate"])]
    if config.get("port") is not None:
        args += ["--bus-kwargs", f"port={config['port']}"]
    return args


def _open_recorder_bus(config: dict[str, Any]) -> can.BusABC:
    kwargs = {k: v for k, v in config.items() if k not in ("interface", "channel")}
    try:
        return open_bus(channel=config.get("channel"), interface=config["interface"], **kwargs)
    except Exception as exc:
        raise TwoProcessError(
            f"cannot open the CAN bus {config}: {exc.__class__.__name__}: {exc}"
        ) from exc


def _tail(path: Path, lines: int = 15) -> str:
    try:
        text = path.read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError:
        return ""
    return "\n".join(text[-lines:])


def _stop(proc: subprocess.Popen[bytes], timeout_s: float = 5.0) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return int(proc.returncode)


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

    ``bus_log=None`` runs without the bus recorder (metrics["bus"] is then None): on a bus
    where every receiver decodes every frame (udp_multicast), the recorder is a third busy
    process, and the benchmark measures the closed loop without it.
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    config = bus_config or configured_bus() or embedded_bus_config()
    bus_args = bus_arguments(config)
    (out / "scenario.json").write_text(json.dumps(scenario.to_document(), indent=1))
    rate = scenario.control_rate_hz
    py = sys.executable
    ctrl_cmd = [
        py, "-m", "firmware_py", *bus_args,
        "--trigger", "sync" if mode == "lockstep" else "timer",
        "--rate-hz", repr(rate), "--controller", controller, "--backend", backend,
        "--stats-out", str(out / "controller_stats.json"),
        "--trace-out", str(out / "controller_trace.csv"),
        *(["--no-realtime"] if mode == "lockstep" else []),
        *controller_args,
    ]
    config_file = _controller_config(scenario, controller, out)
    if config_file is not None:
        ctrl_cmd += ["--config", str(config_file)]
    emu_cmd = [
        py, "-m", "plant_emulator", *bus_args, "--scenario", str(out / "scenario.json"),
        "--mode", mode, "--out", str(out), *emulator_args,
    ]
    (out / "commands.txt").write_text(" ".join(ctrl_cmd) + "\n" + " ".join(emu_cmd) + "\n")
    show = sys.stderr.isatty() if progress is None else progress
    limit_s = timeout_s if timeout_s is not None else 120.0 + 20.0 * scenario.duration_s
    recorder = None
    if bus_log is not None:
        recorder = BusRecorder(_open_recorder_bus(config), out / bus_log)
        recorder.start()
    ctrl_log = (out / "controller.log").open("wb")
    emu_log = (out / "emulator.log").open("wb")
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    ctrl = subprocess.Popen(ctrl_cmd, stdout=ctrl_log, stderr=subprocess.STDOUT, env=env)
    emu: subprocess.Popen[bytes] | None = None
    t0 = time.monotonic()
    try:
        time.sleep(0.2)
        emu = subprocess.Popen(emu_cmd, stdout=emu_log, stderr=subprocess.STDOUT, env=env)
        last_shown = 0.0
        while emu.poll() is None:
            if ctrl.poll() is not None:
                raise TwoProcessError(
                    f"the controller exited ({ctrl.returncode}) before the emulator finished:\n"
                    + _tail(out / "controller.log")
                )
            now = time.monotonic()
            if now - t0 > limit_s:
                raise TwoProcessError(f"the run did not finish within {limit_s:.0f} s")
            if show and now - last_shown >= 0.5:
                last_shown = now
                done = (f"{recorder.frames_of(0x17C) / rate:6.2f} s simulated (incl. stand)"
                        if recorder is not None else "running")
                print(
                    f"\r{scenario.name} {mode}: {done} / {scenario.duration_s:.1f} s, "
                    f"{now - t0:5.1f} s wall",
                    end="", file=sys.stderr, flush=True,
                )
            time.sleep(0.05)
        if show:
            print(file=sys.stderr)
        if emu.returncode != 0:
            raise TwoProcessError(
                f"the emulator failed ({emu.returncode}):\n" + _tail(out / "emulator.log")
            )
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
    return _finish(scenario, mode, controller, out, bus_log, ctrl_rc, wall_s, write_plot)


def _controller_config(scenario: Scenario, controller: str, out: Path) -> Path | None:
    """The in-process runner's configuration for this scenario (geometry, LQR gains), as JSON."""
    from etwrv.inprocess import default_control_config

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
        from etwrv.plot import plot_run

        plot_run(trace, out / "plot.png", title=f"{scenario.name} · {controller} · {mode}")
    return metrics

"""Run one faulted scenario: both processes on a bus of their own, the faults, the bus log.

:func:`run_faulted` is ``etwrv.runners.twoprocess.run_two_process`` for a run that may end badly:
the emulator gets the emulator-side faults (``--faults faults.json``), a :class:`ProcessFaults`
thread plays stall/hog/kill on the scenario's clock, and a controller that exits early (killed,
crashed) does not abort the run: the emulator plays the scenario to its end, so the plant shows what
a dead controller does to the vehicle. Writes the run folder (commands.txt, bus.log, controller_*
and emulator_* files, faults.log, process_faults.json) and returns what the analysis needs besides
it (exit codes, wall time, clock offset of the bus log).

:func:`run_case` is one campaign case: the case's scenario, the run, the analysis, and in real
time up to ``retries`` repeats of a case that was invalid (something tripped before the onset).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import re
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from etwrv.analysis.buslog import BusRecorder
from etwrv.faults.matrix import Case, case_scenario
from etwrv.faults.procfaults import ProcessFaults
from etwrv.runners.busconfig import (
    TwoProcessError,
    bus_arguments,
    check_bus,
    configured_bus,
    embedded_bus_config,
)
from etwrv.runners.busconfig import open_config_bus as _open_recorder_bus
from etwrv.runners.controlconfig import write_controller_config as _controller_config
from etwrv.runners.twoprocess import _finish, _stop
from etwrv_can.ids import SIM_SYNC_ID
from firmware_py.app_config import AppConfig
from plant_emulator.faults import FaultSpec
from plant_emulator.scenario import Scenario

_RELEASED = re.compile(r"released sample=(\d+) mono_s=([0-9.]+)")


class _ScenarioClock:
    """Scenario time of a running emulator: its release line, then (lockstep) the SIM_SYNC
    count the bus recorder heard, or (real time) the monotonic time since the release."""

    def __init__(self, emulator_log: Path, recorder: BusRecorder, lockstep: bool,
                 dt_s: float) -> None:
        self._log = emulator_log
        self._recorder = recorder
        self._lockstep = lockstep
        self._dt_s = dt_s
        self.release: tuple[int, float] | None = None
        self._next_read = 0.0

    def read_release(self) -> None:
        """Look for the emulator's release line (sets :attr:`release` when it is there)."""
        try:
            found = _RELEASED.search(self._log.read_text(encoding="utf-8", errors="replace"))
        except OSError:
            return
        if found is not None:
            self.release = (int(found.group(1)), float(found.group(2)))

    def __call__(self) -> float | None:
        if self.release is None:
            now = time.monotonic()
            if now < self._next_read:
                return None
            self._next_read = now + 0.01
            self.read_release()
            if self.release is None:
                return None
        sample, mono = self.release
        if self._lockstep:
            return (self._recorder.frames_of(SIM_SYNC_ID) - 1 - sample) * self._dt_s
        return time.monotonic() - mono


def run_faulted(
    scenario: Scenario,
    faults: Sequence[FaultSpec],
    mode: str,
    out_dir: Path,
    controller: str = "fwnn",
    backend: str = "float",
    timeout_s: float | None = None,
    bus_log: str = "bus.log",
    bus_config: dict[str, Any] | None = None,
    controller_args: Sequence[str] = (),
    emulator_args: Sequence[str] = (),
) -> dict[str, Any]:
    """Run ``scenario`` with ``faults`` (its own [[faults]] are not played: pass them here) in
    ``mode``; the run folder is ``out_dir``. The bus: ``bus_config``, else the rule of `etwrv
    run` (:func:`campaign_bus`): python-can's configured bus, else a udp_multicast group and port
    of this run's own."""
    out = Path(out_dir)
    config = bus_config or campaign_bus() or embedded_bus_config()
    check_bus(config)
    out.mkdir(parents=True, exist_ok=True)
    bus_args = bus_arguments(config)
    document = dataclasses.replace(scenario, faults=()).to_document()
    (out / "scenario.json").write_text(json.dumps(document, indent=1))
    emulator_faults = [f.to_document() for f in faults if f.in_emulator]
    (out / "faults.json").write_text(json.dumps({"faults": emulator_faults}, indent=1))
    py = sys.executable
    ctrl_cmd = [
        py, "-m", "firmware_py", *bus_args,
        "--trigger", "sync" if mode == "lockstep" else "timer",
        "--rate-hz", repr(scenario.control_rate_hz), "--controller", controller,
        "--backend", backend, "--stats-out", str(out / "controller_stats.json"),
        "--trace-out", str(out / "controller_trace.csv"),
        *(["--no-realtime"] if mode == "lockstep" else []),
    ]
    ctrl_cmd += list(controller_args)
    sync_timeout_s = lockstep_sync_timeout_s(faults) if mode == "lockstep" else None
    if sync_timeout_s is not None:
        ctrl_cmd += ["--sync-timeout-s", repr(sync_timeout_s)]
    config_file = _controller_config(scenario, controller, out)
    if config_file is not None:
        ctrl_cmd += ["--config", str(config_file)]
    emu_cmd = [py, "-m", "plant_emulator", *bus_args, "--scenario", str(out / "scenario.json"),
               "--mode", mode, "--out", str(out), "--faults", str(out / "faults.json"),
               "--announce-release", *emulator_args]
    (out / "commands.txt").write_text(" ".join(ctrl_cmd) + "\n" + " ".join(emu_cmd) + "\n")
    limit_s = timeout_s if timeout_s is not None else 120.0 + 20.0 * scenario.duration_s
    recorder = BusRecorder(_open_recorder_bus(config), out / bus_log)
    wall_minus_mono_s = time.time() - time.monotonic()
    recorder.start()
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    info: dict[str, Any] = {"mode": mode, "bus": config, "wall_minus_mono_s": wall_minus_mono_s,
                            "sync_timeout_s": sync_timeout_s,
                            "controller_exit_early": None, "timed_out": False}
    t0 = time.monotonic()
    with (out / "controller.log").open("wb") as ctrl_log, \
            (out / "emulator.log").open("wb") as emu_log:
        ctrl = subprocess.Popen(ctrl_cmd, stdout=ctrl_log, stderr=subprocess.STDOUT, env=env)
        emu: subprocess.Popen[bytes] | None = None
        procs: ProcessFaults | None = None
        clock: _ScenarioClock | None = None
        try:
            if mode != "lockstep":  # lockstep: the emulator starts when it hears the controller
                time.sleep(0.2)
            emu = subprocess.Popen(emu_cmd, stdout=emu_log, stderr=subprocess.STDOUT, env=env)
            clock = _ScenarioClock(out / "emulator.log", recorder, mode == "lockstep",
                                   1.0 / scenario.control_rate_hz)
            procs = ProcessFaults(faults, {"controller": ctrl.pid, "emulator": emu.pid}, clock)
            procs.start()
            while emu.poll() is None:
                if ctrl.poll() is not None and info["controller_exit_early"] is None:
                    info["controller_exit_early"] = ctrl.returncode
                if time.monotonic() - t0 > limit_s:
                    info["timed_out"] = True
                    break
                time.sleep(0.05)
            if emu.returncode is not None and emu.returncode < 0:
                # The emulator was killed: let the controller react (its sync timeout in
                # lockstep, its sensor intervals in real time), then a second.
                wait_s = (sync_timeout_s or AppConfig.sync_timeout_s) if mode == "lockstep" \
                    else 0.0
                time.sleep(wait_s + 1.0)
        finally:
            if procs is not None:
                procs.stop()
            if emu is not None:
                info["emulator_exit"] = _stop(emu)
            if info["controller_exit_early"] is None and _signalled(procs, "controller"):
                # Signalled by the case: its own exit is the result, however late a loaded
                # host lets it finish writing (the emulator may end first); not _stop's TERM.
                with contextlib.suppress(subprocess.TimeoutExpired):
                    info["controller_exit_early"] = ctrl.wait(timeout=10.0)
            info["controller_exit"] = _stop(ctrl)
            recorder.stop()
            recorder.close_bus()
    info["wall_s"] = round(time.monotonic() - t0, 3)
    if clock is not None and clock.release is None:
        clock.read_release()
    info["release"] = None if clock is None or clock.release is None else list(clock.release)
    info["recorder_error"] = None if recorder.error is None else repr(recorder.error)
    info["process_faults"] = [] if procs is None else procs.events
    (out / "process_faults.json").write_text(json.dumps(info["process_faults"], indent=1))
    (out / "run.json").write_text(json.dumps(info, indent=1, default=str))
    return info


# Lockstep: the controller's wall-clock sync timeout (firmware default 0.5 s) is for a vanished
# emulator; a loaded shared host stalls a process that long now and then, and the timed-out
# cycles then count as missing samples (SAFE with IMU_TIMEOUT + ENCODER_TIMEOUT at a time
# unrelated to the fault). The campaign gives it 2 s, except where the case kills the emulator
# (the row it measures is that timeout, at its default); a run with a controller cycle that
# waited that long anyway is invalid (etwrv.faults.analyse) and repeated.
LOCKSTEP_SYNC_TIMEOUT_S = 2.0


def lockstep_sync_timeout_s(faults: Sequence[FaultSpec]) -> float | None:
    """The controller's --sync-timeout-s in a lockstep case (None: its default)."""
    if any(f.kind == "kill" and f.target == "emulator" for f in faults):
        return None
    return LOCKSTEP_SYNC_TIMEOUT_S


def campaign_bus() -> dict[str, Any] | None:
    """The bus every case of a campaign shares: python-can's configuration when it names an
    interface (CAN_INTERFACE/CAN_CHANNEL/CAN_CONFIG or can.conf, as `etwrv run` reads it), else
    None (each case gets a udp_multicast group and port of its own)."""
    return configured_bus()


def run_with_faults(scenario: Scenario, faults: Sequence[FaultSpec], mode: str,
                    controller: str, out_dir: Path, backend: str = "float",
                    bus_log: str = "bus.log") -> dict[str, Any]:
    """``etwrv run --fault ...``: the faulted run, then the usual metrics.json, trace.csv and
    plot.png (etwrv.runners.twoprocess), with the injected faults and process outcomes added."""
    info = run_faulted(scenario, faults, mode, Path(out_dir), controller, backend,
                       bus_log=bus_log)
    out = Path(out_dir)
    if not (out / "controller_stats.json").exists() or not (out / "emulator.json").exists():
        raise TwoProcessError(
            f"the run left no controller stats or emulator summary (controller exit "
            f"{info.get('controller_exit')}, emulator exit {info.get('emulator_exit')}): see "
            f"{out}/controller.log and emulator.log; the bus log is {out}/{bus_log}")
    metrics = _finish(scenario, mode, controller, out, bus_log, int(info["controller_exit"]),
                      float(info["wall_s"]), True)
    emu = json.loads((out / "emulator.json").read_text())
    metrics["injected_faults"] = emu.get("fault_events", []) + info["process_faults"]
    metrics["controller_exit_early"] = info["controller_exit_early"]
    (out / "metrics.json").write_text(json.dumps(metrics, indent=1, default=str))
    return metrics


def _signalled(procs: ProcessFaults | None, target: str) -> bool:
    """True when the case's process faults started a signal (kill) on ``target``."""
    return procs is not None and any(
        e.get("event") == "start" and e.get("kind") == "kill" and e.get("target") == target
        for e in procs.events)


def run_case(case: Case, mode: str, out_root: Path, retries: int = 2,
             reanalyse: bool = False, resume: bool = False,
             bus_config: dict[str, Any] | None = None) -> dict[str, Any]:
    """One campaign case -> its result (etwrv.faults.analyse.CASE_KEYS and more).

    A case in which something tripped before the onset is invalid and repeated, at most
    ``retries`` times; every attempt's folder is kept (``NAME``, ``NAME.retry1``, ...).
    ``reanalyse``: no run, the existing folders (and their run.json) are analysed again;
    ``resume``: the same, and the attempts still due (an invalid last one) are run."""
    from etwrv.faults.analyse import analyse_case

    scenario = case_scenario(case)
    attempts = 1 + retries
    result: dict[str, Any] = {}
    for attempt in range(attempts):
        folder = out_root / (case.name if attempt == 0 else f"{case.name}.retry{attempt}")
        if (reanalyse or resume) and (folder / "run.json").exists():
            info = json.loads((folder / "run.json").read_text(encoding="utf-8"))
        elif reanalyse:
            if attempt:
                break
            raise ValueError(f"--reanalyse: {folder} has no run.json")
        else:
            info = run_faulted(scenario, case.faults, mode, folder, bus_config=bus_config
                               or embedded_bus_config(), controller_args=case.controller_args,
                               emulator_args=case.emulator_args)
        result = analyse_case(case, mode, folder, info)
        result["attempts"] = attempt + 1
        if result["valid"]:
            break
    return result

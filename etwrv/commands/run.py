"""`etwrv run SCENARIO`: one closed-loop run -> DIR/metrics.json, DIR/trace.csv, DIR/plot.png.

The run is written into a fresh folder beside DIR and renamed into place when it is over; a
previous run in DIR is kept as DIR.prev (docs/processes.md, "Run folders"). The exit status
comes from the metrics (etwrv.analysis.metrics.outcome; the table is in docs/processes.md).
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from pathlib import Path
from typing import Any

from etwrv.analysis.metrics import (
    EXIT_BAD_ARGUMENTS,
    EXIT_INCOMPLETE,
    EXIT_INTERRUPTED,
    interrupted_metrics,
    outcome,
)
from etwrv.commands.console import say, summary_lines
from etwrv.runners.modes import DEFAULT_MODE, MODE_NAMES, Mode
from etwrv.runners.runfiles import (
    check_log_name,
    check_run_folder,
    commit_run_folder,
    discard_run_folder,
    staging_folder,
)
from etwrv_can.cliargs import default_of
from firmware_py.app import AppConfig
from firmware_py.control.config import CONTROLLERS
from firmware_py.fixed.select import BACKENDS
from plant_emulator.scenario import Scenario, load_scenario

DEFAULT_BUS_LOG = "bus.log"


def add_subparser(subparsers: Any) -> None:
    """Register `run`."""
    p = subparsers.add_parser(
        "run", help="run a scenario in closed loop",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
        epilog="Exit status: 0 balanced, 1 a process failed, 2 bad arguments or no bus, "
               "3 fell or a fault latched, 130 interrupted (docs/processes.md).",
    )
    p.add_argument("scenario", help="shipped scenario name (fig3, fig4) or path to a .toml")
    p.add_argument("--mode", choices=MODE_NAMES, default=DEFAULT_MODE,
                   help="inprocess: one process, no bus; lockstep: two processes on a bus, the "
                        "emulator is the clock; realtime: two processes, each on its own clock")
    p.add_argument("--controller", choices=CONTROLLERS, default=default_of(AppConfig, "controller"),
                   help="control law")
    p.add_argument("--backend", choices=BACKENDS, default=default_of(AppConfig, "backend"),
                   help="control-step arithmetic: float, or fixed (the Q-format twin)")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="run folder; default runs/NAME (a previous run there becomes DIR.prev)")
    p.add_argument("--json", action="store_true", help="last stdout line = metrics JSON")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.add_argument("--force", action="store_true",
                   help="two-process modes: run even if the bus load exceeds 80 %% "
                        "(etwrv_can.busguard)")
    p.add_argument("--bus-log", default=None, metavar="NAME",
                   help="two-process modes: file name of the bus recording in the run folder; "
                        "the extension picks python-can's format: .log candump, .asc, .blf, "
                        f".csv, ... (default {DEFAULT_BUS_LOG})")
    p.add_argument("--fault", action="append", default=[], metavar="KIND:key=value,...",
                   help="inject a fault (repeatable; beside the scenario's [[faults]]; "
                        "docs/faults.md), e.g. gap:target=imu,start_s=1,duration_s=0.1")
    p.set_defaults(func=main)


def run_inprocess_to_dir(scenario: Scenario, controller: str, out_dir: Path,
                         backend: str = "float") -> dict[str, Any]:
    """In-process run; writes metrics.json, trace.csv, plot.png; returns the metrics."""
    from etwrv.analysis.metrics import compute_metrics
    from etwrv.analysis.plot import plot_run, run_title
    from etwrv.runners.inprocess import run_inprocess

    result = run_inprocess(scenario, controller, backend=backend)
    metrics = compute_metrics(result.trace, scenario, Mode.INPROCESS, controller,
                              faults=result.faults)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n", encoding="utf-8")
    result.trace.write_csv(out_dir / "trace.csv")
    plot_run(result.trace, out_dir / "plot.png",
             title=run_title(scenario.name, controller, Mode.INPROCESS, backend))
    metrics["_wall_time_s"] = round(result.wall_time_s, 3)
    return metrics


def run_to_dir(scenario: Scenario, mode: Mode, controller: str, out_dir: Path,
               backend: str = "float", bus_log: str = DEFAULT_BUS_LOG,
               progress: bool | None = None) -> dict[str, Any]:
    """Dispatch on the mode (lockstep/realtime live in etwrv.runners.twoprocess)."""
    if mode == Mode.INPROCESS:
        return run_inprocess_to_dir(scenario, controller, out_dir, backend)
    twoprocess = importlib.import_module("etwrv.runners.twoprocess")
    metrics: dict[str, Any] = twoprocess.run_two_process(
        scenario, mode=mode, controller=controller, out_dir=out_dir, backend=backend,
        bus_log=bus_log, progress=progress,
    )
    return metrics


def check_mode_options(args: argparse.Namespace) -> None:
    """Options that do not apply to the chosen mode are errors, not silently ignored."""
    if args.mode == Mode.INPROCESS:
        for flag, given in (("--bus-log", args.bus_log is not None), ("--force", args.force)):
            if given:
                raise ValueError(f"{flag} applies to the two-process modes (lockstep, "
                                 "realtime), not to --mode inprocess, which has no bus")


def _mark_interrupted(stage: Path, scenario: Scenario, mode: str, controller: str) -> None:
    """metrics.json of a run stopped by Ctrl-C: what was complete, "interrupted": true."""
    path = stage / "metrics.json"
    try:
        metrics = json.loads(path.read_text(encoding="utf-8"))
        metrics["interrupted"] = True
    except (OSError, ValueError):
        metrics = interrupted_metrics(scenario, mode, controller, "stopped before a result")
    path.write_text(json.dumps(metrics, indent=1, default=str) + "\n", encoding="utf-8")


def main(args: argparse.Namespace) -> int:
    """Entry point of `etwrv run` (bad arguments raise ValueError: exit 2 in etwrv.cli)."""
    check_mode_options(args)
    mode = Mode(args.mode)
    scenario = load_scenario(args.scenario)
    out_dir = check_run_folder(args.out if args.out is not None
                               else Path("runs") / scenario.name)
    bus_log = check_log_name(args.bus_log if args.bus_log is not None else DEFAULT_BUS_LOG)
    if mode != Mode.INPROCESS:  # bus-load guard (refuses > 80 % unless --force)
        from etwrv_can.busguard import check_bus_load

        check_bus_load(scenario.control_rate_hz, force=args.force)
    from plant_emulator.faults import parse_fault_option

    faults = (*scenario.faults, *(parse_fault_option(text) for text in args.fault))
    if faults and mode == Mode.INPROCESS:
        raise ValueError("faults need --mode lockstep or realtime (the emulator plays them); "
                         "drop --fault or choose a two-process mode")
    stage = staging_folder(out_dir)
    try:
        if faults:  # the emulator plays them; stall/hog/kill need etwrv's process control
            from etwrv.faults.runner import run_with_faults

            metrics = run_with_faults(scenario, faults, mode, args.controller, stage,
                                      args.backend, bus_log)
        else:
            metrics = run_to_dir(scenario, mode, args.controller, stage, args.backend,
                                 bus_log, progress=not args.quiet)
    except KeyboardInterrupt:
        _mark_interrupted(stage, scenario, mode, args.controller)
        previous = commit_run_folder(stage, out_dir)
        say(f"interrupted: what was complete is in {out_dir}/ (metrics.json: "
            '"interrupted": true)' + (f"; the previous run is {previous}" if previous else ""),
            file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as exc:
        from etwrv.runners.busconfig import BusUnavailableError, TwoProcessError

        if isinstance(exc, TwoProcessError) and not isinstance(exc, BusUnavailableError):
            commit_run_folder(stage, out_dir)  # the logs say what went wrong
            say(f"etwrv run: error: {str(exc).replace(str(stage), str(out_dir))}",
                file=sys.stderr)
            return EXIT_INCOMPLETE
        discard_run_folder(stage)  # nothing ran: no folder describes it
        if isinstance(exc, BusUnavailableError):
            say(f"etwrv run: error: {exc}", file=sys.stderr)
            return EXIT_BAD_ARGUMENTS
        raise
    wall = metrics.pop("_wall_time_s", None)
    previous = commit_run_folder(stage, out_dir)
    code, _ = outcome(metrics)
    from etwrv.analysis.plot import PLOT_MISSING, plotting_available

    files = sorted(p.name for p in out_dir.iterdir() if p.name in (
        "metrics.json", "trace.csv", "plot.png", bus_log, "commands.txt"))
    if not plotting_available():
        say(PLOT_MISSING, file=sys.stderr)
    shown = {**metrics, "_wall_time_s": wall}
    lines = summary_lines(shown, out_dir, files, previous, args.backend)
    if args.json:
        say(*lines, file=sys.stderr)
        say(json.dumps(metrics, default=str))
    else:
        say(*lines)
    return code

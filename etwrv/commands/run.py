"""`etwrv run SCENARIO`: one closed-loop run → DIR/metrics.json, DIR/trace.csv, DIR/plot.png."""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from pathlib import Path
from typing import Any

from firmware_py.control.config import CONTROLLERS
from plant_emulator.scenario import Scenario, load_scenario

MODES = ("inprocess", "lockstep", "realtime")
DEFAULT_MODE = "lockstep"


def add_subparser(subparsers: Any) -> None:
    """Register `run`."""
    p = subparsers.add_parser("run", help="run a scenario in closed loop")
    p.add_argument("scenario", help="shipped scenario name (fig3, fig4) or path to a .toml")
    p.add_argument("--mode", choices=MODES, default=DEFAULT_MODE)
    p.add_argument("--controller", choices=CONTROLLERS, default="fwnn")
    p.add_argument("--out", type=Path, default=None, help="output folder (default runs/NAME)")
    p.add_argument("--json", action="store_true", help="last stdout line = metrics JSON")
    p.add_argument("--force", action="store_true",
                   help="run even if the bus load exceeds 80 %% (etwrv.bench_busload)")
    p.add_argument("--bus-log", default="bus.log", metavar="NAME",
                   help="file name of the bus recording in the run folder (two-process modes); "
                        "the extension picks python-can's format: .log candump (default), "
                        ".asc, .blf, .csv, ...")
    p.add_argument("--backend", choices=("float", "fixed"), default="float",
                   help="control-step arithmetic: float, or fixed (the Q-format twin)")
    p.add_argument("--fault", action="append", default=[], metavar="KIND:key=value,...",
                   help="inject a fault (repeatable; beside the scenario's [[faults]]; "
                        "docs/faults.md), e.g. gap:target=imu,start_s=1,duration_s=0.1")
    p.set_defaults(func=main)


def run_inprocess_to_dir(scenario: Scenario, controller: str, out_dir: Path,
                         backend: str = "float") -> dict[str, Any]:
    """In-process run; writes metrics.json, trace.csv, plot.png; returns the metrics."""
    from etwrv.inprocess import run_inprocess
    from etwrv.metrics import compute_metrics
    from etwrv.plot import plot_run

    result = run_inprocess(scenario, controller, backend=backend)
    metrics = compute_metrics(result.trace, scenario, "inprocess", controller,
                              faults=result.faults)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n", encoding="utf-8")
    result.trace.write_csv(out_dir / "trace.csv")
    plot_run(result.trace, out_dir / "plot.png",
             title=f"{scenario.name} — {controller} (in-process)")
    metrics["_wall_time_s"] = round(result.wall_time_s, 3)
    return metrics


def run_to_dir(scenario: Scenario, mode: str, controller: str, out_dir: Path,
               backend: str = "float", bus_log: str = "bus.log") -> dict[str, Any]:
    """Dispatch on the mode (lockstep/realtime live in etwrv.twoprocess)."""
    if mode == "inprocess":
        return run_inprocess_to_dir(scenario, controller, out_dir, backend)
    try:
        twoprocess = importlib.import_module("etwrv.twoprocess")
    except ModuleNotFoundError as exc:
        if exc.name != "etwrv.twoprocess":
            raise
        raise ValueError(
            f"--mode {mode} needs etwrv.twoprocess, which is not installed in this tree; "
            "use --mode inprocess"
        ) from exc
    metrics: dict[str, Any] = twoprocess.run_two_process(
        scenario, mode=mode, controller=controller, out_dir=out_dir, backend=backend,
        bus_log=bus_log,
    )
    return metrics


def main(args: argparse.Namespace) -> int:
    """Entry point of `etwrv run`."""
    scenario = load_scenario(args.scenario)
    if args.mode != "inprocess":  # bus-load guard (refuses > 80 % unless --force)
        from etwrv.bench_busload import check_bus_load

        check_bus_load(scenario.control_rate_hz, force=args.force)
    out_dir = args.out if args.out is not None else Path("runs") / scenario.name
    from plant_emulator.faults import parse_fault_option

    faults = (*scenario.faults, *(parse_fault_option(text) for text in args.fault))
    if faults:  # the emulator plays them; stall/hog/kill need etwrv's process control
        if args.mode == "inprocess":
            raise ValueError("faults need --mode lockstep or realtime (the emulator plays them)")
        from etwrv.faults.runner import run_with_faults

        metrics = run_with_faults(scenario, faults, args.mode, args.controller, out_dir,
                                  args.backend, args.bus_log)
    else:
        metrics = run_to_dir(scenario, args.mode, args.controller, out_dir, args.backend,
                             args.bus_log)
    wall = metrics.pop("_wall_time_s", None)
    from etwrv.plot import PLOT_MISSING, plotting_available

    plotted = plotting_available()
    if not plotted:
        print(PLOT_MISSING, file=sys.stderr)
    if not args.json:
        for key, value in metrics.items():
            print(f"{key:>22}: {value}")
        if wall is not None:
            print(f"{'wall_time_s':>22}: {wall}")
        print(f"wrote {out_dir}/metrics.json, trace.csv" + (", plot.png" if plotted else ""))
    else:
        if wall is not None:
            print(f"wall time {wall} s, wrote {out_dir}", file=sys.stderr)
        print(json.dumps(metrics))
    return 0

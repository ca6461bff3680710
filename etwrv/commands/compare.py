"""`etwrv compare SCENARIO`: the three controllers on one scenario, a table and compare.png
(one column per controller). The folder is written like a run's (etwrv.commands.run): fresh,
renamed into place, a previous one kept as DIR.prev. Exit status: the worst of the runs'
(etwrv.analysis.metrics.outcome: 3 when any controller fell or latched a fault)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from etwrv.analysis.metrics import EXIT_INTERRUPTED, outcome
from etwrv.analysis.trace import Trace
from etwrv.commands.console import say
from etwrv.commands.run import run_to_dir
from etwrv.runners.modes import MODE_NAMES, Mode
from etwrv.runners.runfiles import (
    check_run_folder,
    commit_run_folder,
    discard_run_folder,
    staging_folder,
)
from firmware_py.control.config import CONTROLLERS
from plant_emulator.scenario import load_scenario

TABLE_KEYS = (
    "balanced", "max_abs_pitch_deg", "final_abs_pitch_deg", "speed_settle_s_max",
    "speed_rms_err_m_s", "yaw_settle_s", "max_abs_torque_nm", "faults",
)


def add_subparser(subparsers: Any) -> None:
    """Register `compare`."""
    p = subparsers.add_parser("compare", help="run fwnn, fbfn and lqr on one scenario",
                              formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("scenario", help="shipped scenario name or path to a .toml")
    p.add_argument("--mode", choices=MODE_NAMES, default=Mode.INPROCESS,
                   help="how each run runs")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="output folder; default runs/compare-NAME (a previous one becomes "
                        "DIR.prev)")
    p.add_argument("--json", action="store_true", help="last stdout line = list of metrics")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.set_defaults(func=main)


def format_table(rows: list[dict[str, Any]]) -> str:
    """A plain-text table, one line per controller."""
    header = ["controller", *TABLE_KEYS]
    lines = [" | ".join(header)]
    for m in rows:
        cells = [str(m["controller"])]
        for key in TABLE_KEYS:
            value = m.get(key)
            cells.append(",".join(value) if isinstance(value, list) else str(value))
        lines.append(" | ".join(cells))
    return "\n".join(lines)


def main(args: argparse.Namespace) -> int:
    """Entry point of `etwrv compare`."""
    from etwrv.analysis.plot import PLOT_MISSING, plot_overlay

    scenario = load_scenario(args.scenario)
    out_dir = check_run_folder(args.out if args.out is not None
                               else Path("runs") / f"compare-{scenario.name}")
    stage = staging_folder(out_dir)
    rows: list[dict[str, Any]] = []
    traces: dict[str, Trace] = {}
    try:
        for controller in CONTROLLERS:
            sub = stage / controller
            metrics = run_to_dir(scenario, Mode(args.mode), controller, sub,
                                 progress=not args.quiet)
            metrics.pop("_wall_time_s", None)
            rows.append(metrics)
            traces[controller] = Trace.read_csv(sub / "trace.csv")
            if metrics.get("interrupted"):
                raise KeyboardInterrupt
    except KeyboardInterrupt:
        (stage / "compare.json").write_text(json.dumps(rows, indent=2) + "\n", encoding="utf-8")
        commit_run_folder(stage, out_dir)
        say(f"interrupted: the runs that were complete are in {out_dir}/", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception:
        discard_run_folder(stage)
        raise
    plotted = plot_overlay(traces, stage / "compare.png",
                           title=f"{scenario.name} · {args.mode} · each controller")
    (stage / "compare.json").write_text(json.dumps(rows, indent=2) + "\n", encoding="utf-8")
    previous = commit_run_folder(stage, out_dir)
    say(format_table(rows))
    if not plotted:
        say(PLOT_MISSING, file=sys.stderr)
    say(f"wrote {out_dir}/" + ("compare.png, " if plotted else "") + "compare.json"
        + (f"; the previous one is now {previous}" if previous else ""))
    if args.json:
        say(json.dumps(rows, default=str))
    return max(outcome(m)[0] for m in rows)

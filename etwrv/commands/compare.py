"""`etwrv compare SCENARIO`: the three controllers on one scenario, a table and an overlay plot."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from etwrv.commands.run import MODES, run_to_dir
from etwrv.trace import Trace
from firmware_py.control.config import CONTROLLERS
from plant_emulator.scenario import load_scenario

TABLE_KEYS = (
    "balanced", "max_abs_pitch_deg", "final_abs_pitch_deg", "speed_settle_s_max",
    "speed_rms_err_m_s", "yaw_settle_s", "max_abs_torque_nm", "faults",
)


def add_subparser(subparsers: Any) -> None:
    """Register `compare`."""
    p = subparsers.add_parser("compare", help="run fwnn, fbfn and lqr on one scenario")
    p.add_argument("scenario", help="shipped scenario name or path to a .toml")
    p.add_argument("--mode", choices=MODES, default="inprocess")
    p.add_argument("--out", type=Path, default=None,
                   help="output folder (default runs/compare-NAME)")
    p.add_argument("--json", action="store_true", help="last stdout line = list of metrics")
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
    from etwrv.plot import PLOT_MISSING, plot_overlay

    scenario = load_scenario(args.scenario)
    out_dir = args.out if args.out is not None else Path("runs") / f"compare-{scenario.name}"
    rows: list[dict[str, Any]] = []
    traces: dict[str, Trace] = {}
    for controller in CONTROLLERS:
        sub = out_dir / controller
        metrics = run_to_dir(scenario, args.mode, controller, sub)
        metrics.pop("_wall_time_s", None)
        rows.append(metrics)
        traces[controller] = Trace.read_csv(sub / "trace.csv")
    plotted = plot_overlay(traces, out_dir / "compare.png", title=f"{scenario.name} ({args.mode})")
    (out_dir / "compare.json").write_text(json.dumps(rows, indent=2) + "\n", encoding="utf-8")
    print(format_table(rows))
    if not plotted:
        print(PLOT_MISSING, file=sys.stderr)
    print(f"wrote {out_dir}/" + ("compare.png, " if plotted else "") + "compare.json")
    if args.json:
        print(json.dumps(rows))
    return 0

#!/usr/bin/env python3
"""Prepare and report a docker compose run (installed in the image as ``etwrv-compose-run``).

``etwrv run`` does both around its own subprocesses; under docker compose the two processes are
containers, so the steps around them are two one-shot commands on the shared run folder:

    etwrv-compose-run prepare --scenario fig3 --controller fwnn --out /runs
        scenario.json (the emulator's scenario document) and controller_config.json (the
        controller configuration ``etwrv run`` would use); stale results of an earlier run in
        the folder are removed so that a report never reads them.
    etwrv-compose-run report --out /runs --mode realtime --controller fwnn
        metrics.json from the run folder (the same keys as ``etwrv run``), printed as JSON,
        then one line saying balanced or why not; the exit status is etwrv run's, from the same
        metrics (etwrv.analysis.metrics.outcome; docs/processes.md): 0 balanced, 3 it fell, a fault
        latched, or the controller itself exited non-zero (its status is in
        controller_stats.json, so the report agrees with the controller), 2 a result file is
        missing.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

RESULT_FILES = (
    "emulator_trace.csv", "emulator.json", "controller_stats.json", "controller_trace.csv",
    "metrics.json", "trace.csv", "bus.log",
)


def prepare(scenario_name: str, controller: str, out: Path) -> list[Path]:
    """Write scenario.json and controller_config.json into ``out``; return the paths."""
    from etwrv.runners.controlconfig import default_control_config
    from plant_emulator.scenario import load_scenario

    out.mkdir(parents=True, exist_ok=True)
    for name in RESULT_FILES:
        (out / name).unlink(missing_ok=True)
    scenario = load_scenario(scenario_name)
    config = default_control_config(scenario, controller)
    config_doc = {
        f.name: (list(v) if isinstance(v := getattr(config, f.name), tuple) else v)
        for f in dataclasses.fields(config)
    }
    written = [out / "scenario.json", out / "controller_config.json"]
    written[0].write_text(json.dumps(scenario.to_document(), indent=1))
    written[1].write_text(json.dumps(config_doc, indent=1))
    return written


def report(out: Path, mode: str, controller: str, control_rate_hz: float | None = None
           ) -> dict[str, Any]:
    """Compute metrics.json of the run in ``out`` (raises FileNotFoundError if files lack)."""
    from etwrv.analysis.busmetrics import bus_metrics
    from etwrv.analysis.metrics import compute_metrics
    from etwrv.runners.runfiles import fault_names, join_traces
    from plant_emulator.scenario import load_scenario

    scenario_file = out / "scenario.json"
    scenario = load_scenario(scenario_file)
    stats = json.loads((out / "controller_stats.json").read_text())
    emulator = json.loads((out / "emulator.json").read_text())
    ctrl_trace = out / "controller_trace.csv"
    trace = join_traces(out / "emulator_trace.csv", ctrl_trace if ctrl_trace.is_file() else None)
    trace.write_csv(out / "trace.csv")
    metrics = compute_metrics(
        trace, scenario, mode, controller,
        deadline_misses=int(stats.get("loop", {}).get("missed_cycles", 0)),
        faults=fault_names(trace),
    )
    bus_log = out / "bus.log"
    rate_hz = control_rate_hz if control_rate_hz is not None else scenario.control_rate_hz
    metrics["interrupted"] = str(emulator.get("end_reason", "")).startswith("signal")
    metrics["bus"] = bus_metrics(bus_log, rate_hz) if bus_log.is_file() else None
    metrics["processes"] = {"controller_exit": stats.get("exit_code"), "controller": stats,
                            "emulator": emulator}
    (out / "metrics.json").write_text(json.dumps(metrics, indent=1, default=str))
    return metrics


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``prepare`` or ``report`` (see the module docstring)."""
    parser = argparse.ArgumentParser(prog="etwrv-compose-run", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="step", required=True)
    p = sub.add_parser("prepare", help="write scenario.json and controller_config.json",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--scenario", default="fig3", help="shipped name or a TOML file")
    p.add_argument("--controller", default="fwnn", help="control law")
    p.add_argument("--out", type=Path, default=Path("/runs"), help="the shared run folder")
    r = sub.add_parser("report", help="write and print metrics.json of a finished run",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    r.add_argument("--out", type=Path, default=Path("/runs"), help="the shared run folder")
    r.add_argument("--mode", default="realtime", help="the emulator's mode (for metrics.json)")
    r.add_argument("--controller", default="fwnn", help="the control law (for metrics.json)")
    args = parser.parse_args(argv)
    try:
        if args.step == "prepare":
            for path in prepare(args.scenario, args.controller, args.out):
                print(f"etwrv-compose-run: wrote {path}")
            return 0
        metrics = report(args.out, args.mode, args.controller)
    except (FileNotFoundError, ValueError) as exc:
        print(f"etwrv-compose-run {args.step}: error: {exc}", file=sys.stderr)
        return 2
    from etwrv.analysis.metrics import outcome

    code, why = outcome(metrics)
    print(json.dumps(metrics, indent=1, default=str))
    print(f"etwrv-compose-run report: {why} (exit {code})", file=sys.stderr)
    return code


if __name__ == "__main__":
    sys.exit(main())

"""``python -m plant_emulator`` / ``etwrv-emulator``: the emulator process (docs/processes.md)."""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
from collections.abc import Sequence
from pathlib import Path

from can.typechecking import CanFilter

from etwrv_can.link import CTRL_STATUS_ID, add_bus_arguments, emulator_filters, open_bus_from_args
from plant_emulator.app import MODES, EmulatorApp, EmulatorConfig, apply_realtime_priority
from plant_emulator.faults import FaultSpec, parse_fault_option, parse_faults
from plant_emulator.scenario import ScenarioError, load_scenario

LOG = logging.getLogger("plant_emulator")


def build_parser() -> argparse.ArgumentParser:
    """The emulator's command line."""
    p = argparse.ArgumentParser(
        prog="etwrv-emulator",
        description="Two ODrive axes, an IMU and the rider over the vehicle dynamics, on CAN.",
    )
    add_bus_arguments(p)
    p.add_argument("--scenario", required=True, help="shipped name, .toml or .json path")
    p.add_argument("--mode", choices=MODES, default="realtime")
    p.add_argument("--out", type=Path, default=None, help="folder for the trace and summary")
    p.add_argument("--left-node", type=int, default=0)
    p.add_argument("--right-node", type=int, default=1)
    p.add_argument("--left-direction", type=int, choices=(1, -1), default=1)
    p.add_argument("--right-direction", type=int, choices=(1, -1), default=1)
    p.add_argument("--watchdog-timeout-s", type=float, default=0.1)
    p.add_argument("--lockstep-timeout-s", type=float, default=0.5)
    p.add_argument("--stand-timeout-s", type=float, default=30.0)
    p.add_argument("--duration-s", type=float, default=None)
    p.add_argument("--tail-s", type=float, default=0.0,
                   help="keep running this long after the scenario's end")
    p.add_argument("--no-truth", action="store_true", help="do not send PLANT_TRUTH frames")
    p.add_argument("--no-realtime", action="store_true",
                   help="realtime mode without SCHED_FIFO (lockstep never asks for it)")
    p.add_argument("--fault", action="append", default=[], metavar="KIND:key=value,...",
                   help="inject a fault (repeatable; docs/faults.md), beside the scenario's "
                        "[[faults]]")
    p.add_argument("--faults", type=Path, default=None, metavar="FILE.json",
                   help="more faults: a JSON file {\"faults\": [...]} (etwrv run writes it)")
    p.add_argument("--announce-release", action="store_true",
                   help="print 'released sample=K mono_s=T' at the release (etwrv faults)")
    p.add_argument("-v", "--verbose", action="store_true")
    return p


def _faults(args: argparse.Namespace, scenario: object) -> tuple[FaultSpec, ...]:
    """The scenario's faults, then --faults FILE, then each --fault (ValueError names it)."""
    out = list(getattr(scenario, "faults", ()))
    if args.faults is not None:
        try:
            doc = json.loads(args.faults.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise ValueError(f"--faults {args.faults}: cannot read it ({exc})") from exc
        items = doc.get("faults") if isinstance(doc, dict) else doc
        out += parse_faults(items, f"{args.faults}: faults")
    out += [parse_fault_option(text) for text in args.fault]
    return tuple(out)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script."""
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="emulator %(levelname)s %(message)s")
    try:
        plan = load_scenario(args.scenario)
        config = EmulatorConfig(
            mode=args.mode, nodes=(args.left_node, args.right_node),
            directions=(args.left_direction, args.right_direction),
            watchdog_timeout_s=args.watchdog_timeout_s,
            lockstep_timeout_s=args.lockstep_timeout_s, stand_timeout_s=args.stand_timeout_s,
            duration_s=args.duration_s, send_truth=not args.no_truth, tail_s=args.tail_s,
            announce_release=args.announce_release,
        )
        faults = _faults(args, plan)
    except (ScenarioError, ValueError) as exc:
        print(f"etwrv-emulator: error: {exc}", file=sys.stderr)
        return 2
    status: CanFilter = {"can_id": CTRL_STATUS_ID, "can_mask": 0x7FF, "extended": False}
    filters = [*emulator_filters(config.nodes), status]
    try:
        bus = open_bus_from_args(args, can_filters=filters)
    except Exception as exc:
        print(f"etwrv-emulator: error: cannot open the bus: {exc}", file=sys.stderr)
        return 2
    app = EmulatorApp(bus, plan, config, faults)
    if config.mode == "realtime" and not args.no_realtime:
        apply_realtime_priority()

    def _stop(signum: int, _frame: object) -> None:
        app.end_reason = f"signal {signum}"
        app.stop_requested = True  # ends the loop at the next sample

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    try:
        rc = app.run()
    finally:
        bus.shutdown()
    if args.out is not None:
        app.write_outputs(args.out)
    LOG.info("done: %s, %d samples", app.end_reason, app.k)
    return rc


if __name__ == "__main__":
    sys.exit(main())

"""``python -m plant_emulator`` / ``etwrv-emulator``: the emulator process (docs/processes.md)."""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from can.typechecking import CanFilter

from etwrv_can.cliargs import (
    add_drive_arguments,
    bus_error,
    default_of,
    nonnegative_float,
    positive_float,
    process_parser,
    usage_error,
)
from etwrv_can.ids import CTRL_STATUS_ID
from etwrv_can.link import emulator_filters, open_bus_from_args
from plant_emulator.app import MODES, EmulatorApp, EmulatorConfig, apply_realtime_priority
from plant_emulator.faults import FaultSpec, parse_fault_option, parse_faults
from plant_emulator.scenario import ScenarioError, load_scenario

LOG = logging.getLogger("plant_emulator")
PROG = "etwrv-emulator"


def _cfg(name: str) -> Any:
    return default_of(EmulatorConfig, name)


def build_parser() -> argparse.ArgumentParser:
    """The emulator's command line (every default read from EmulatorConfig)."""
    p = process_parser(
        PROG, "Two ODrive axes, an IMU and the rider over the vehicle dynamics, on CAN.",
        "Exit status: 0 the scenario played to its end, 2 bad arguments or no bus, 3 the "
        "controller never armed / was never heard (docs/processes.md).")
    p.add_argument("--scenario", required=True,
                   help="shipped name (fig3, fig4), a .toml file or a run's scenario.json")
    p.add_argument("--mode", choices=MODES, default=_cfg("mode"),
                   help="realtime: physics on its own clock; lockstep: the emulator is the clock")
    p.add_argument("--out", type=Path, default=None,
                   help="folder for emulator_trace.csv and emulator.json; default: none written")
    add_drive_arguments(p, _cfg("nodes"), _cfg("directions"))
    p.add_argument("--watchdog-timeout-s", type=positive_float,
                   default=_cfg("watchdog_timeout_s"),
                   help="axis watchdog: no Set_Input_Torque for this long -> IDLE [s]")
    p.add_argument("--lockstep-timeout-s", type=positive_float,
                   default=_cfg("lockstep_timeout_s"),
                   help="lockstep: wait at most this long for the controller's cycle; after 3 "
                        "misses in a row it steps on without it, a period per 2 ms [s, wall]")
    p.add_argument("--stand-timeout-s", type=positive_float, default=_cfg("stand_timeout_s"),
                   help="give up (exit 3) when the controller has not armed by then [s]")
    p.add_argument("--duration-s", type=positive_float, default=_cfg("duration_s"),
                   help="scenario duration [s]; default: the scenario's own")
    p.add_argument("--tail-s", type=nonnegative_float, default=_cfg("tail_s"),
                   help="keep running this long after the scenario's end [s]")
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
    p.add_argument("-v", "--verbose", action="store_true", help="log at INFO (default WARNING)")
    return p


def _error(message: str) -> int:
    return usage_error(PROG, message)


# Why the emulator ended without playing the scenario, and what to check (exit 3).
_HINTS = {
    "no controller on the bus": "start etwrv-controller with --trigger sync on the same bus "
                                "(interface, channel and, for udp_multicast, the port)",
    "controller never armed": "the controller must bring both axes to closed loop: are its "
                              "--left-node/--right-node these nodes, is it on the same bus?",
}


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
    except (ScenarioError, ValueError, OSError) as exc:
        return _error(str(exc))
    status: CanFilter = {"can_id": CTRL_STATUS_ID, "can_mask": 0x7FF, "extended": False}
    try:
        filters = [*emulator_filters(config.nodes), status]
        bus = open_bus_from_args(args, can_filters=filters)
    except Exception as exc:
        return _error(bus_error(exc, args.interface, args.channel))
    try:
        app = EmulatorApp(bus, plan, config, faults)
    except ValueError as exc:  # a setting only the protocol ends check (e.g. a node ID)
        bus.shutdown()
        return _error(str(exc))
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
    if rc != 0:
        hint = _HINTS.get(app.end_reason, "see emulator.json and -v")
        print(f"{PROG}: ended without playing the scenario ({app.end_reason} within "
              f"--stand-timeout-s {config.stand_timeout_s:g} s): {hint}; exit {rc}",
              file=sys.stderr)
    return rc


if __name__ == "__main__":
    sys.exit(main())

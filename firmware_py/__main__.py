"""``python -m firmware_py`` / ``etwrv-controller``: the controller process (docs/processes.md)."""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from etwrv_can.cliargs import (
    add_drive_arguments,
    bus_error,
    default_of,
    positive_float,
    positive_int,
    process_parser,
    usage_error,
)
from etwrv_can.link import controller_filters, open_bus_from_args
from firmware_py.app import AppConfig
from firmware_py.control.config import CONTROLLERS, ControlConfig
from firmware_py.fixed.select import BACKENDS
from firmware_py.loop import TRIGGERS, apply_realtime_setup
from firmware_py.safety import SafetyConfig

LOG = logging.getLogger("firmware_py")
PROG = "etwrv-controller"


def _app(name: str) -> Any:
    return default_of(AppConfig, name)


def build_parser() -> argparse.ArgumentParser:
    """The controller's command line (every default read from AppConfig / SafetyConfig; the
    selectors' choices are the values of their StrEnums, which AppConfig turns the strings
    into)."""
    p = process_parser(
        PROG, "Balance controller firmware for the two-wheeled vehicle, on CAN.",
        "Exit status: 0 orderly stop, 2 bad arguments or no bus, 3 ended by a fault "
        "(docs/processes.md).")
    p.add_argument("--trigger", choices=TRIGGERS, default=_app("trigger"),
                   help="timer: own clock at --rate-hz; sync: one cycle per sensor sample "
                        "(lockstep)")
    p.add_argument("--rate-hz", type=positive_float, default=_app("rate_hz"),
                   help="control rate [Hz], 10..10000")
    p.add_argument("--controller", choices=CONTROLLERS, default=_app("controller"),
                   help="control law")
    p.add_argument("--backend", choices=BACKENDS, default=_app("backend"),
                   help="control-step arithmetic: float, or fixed (the Q-format twin)")
    p.add_argument("--config", type=Path, default=None,
                   help="ControlConfig as TOML (a [control] table or top level) or JSON; "
                        "default: ControlConfig's defaults")
    add_drive_arguments(p, (_app("left_node"), _app("right_node")),
                        (_app("left_direction"), _app("right_direction")))
    p.add_argument("--status-rate-hz", type=positive_float, default=_app("status_rate_hz"),
                   help="CTRL_STATUS rate [Hz], at most --rate-hz")
    p.add_argument("--vel-limit-turns-s", type=positive_float,
                   default=_app("vel_limit_turns_s"),
                   help="Set_Limits velocity limit [turn/s] (docs/processes.md: torque-mode "
                        "clamp)")
    p.add_argument("--sensor-timeout-cycles", type=positive_int, default=None,
                   help="IMU and encoder ride-through intervals [cycles]; default: "
                        "SafetyConfig's, derived from the physics (docs/safety.md)")
    p.add_argument("--sync-timeout-s", type=positive_float, default=_app("sync_timeout_s"),
                   help="sync trigger (lockstep) only: no SIM_SYNC for this long -> the emulator "
                        "is gone -> SAFE [s, wall]; long, so that a stalled host does not end "
                        "a lockstep run (the timer trigger detects silence by the sensor "
                        "ride-through instead)")
    p.add_argument("--arming-timeout-s", type=positive_float,
                   default=default_of(SafetyConfig, "arming_timeout_s"),
                   help="both axes must reach closed loop within this time [s]")
    p.add_argument("--exit-on-safe", action="store_true",
                   help="exit once SAFE/FAULT is reached and IDLE was sent")
    p.add_argument("--max-runtime-s", type=positive_float, default=_app("max_runtime_s"),
                   help="stop after this long [s]; default: until signalled")
    p.add_argument("--stats-out", type=Path, default=None,
                   help="write counters, latencies, final state and exit code here (JSON)")
    p.add_argument("--trace-out", type=Path, default=None,
                   help="per-cycle CSV: estimates, state, faults, torques, latency")
    p.add_argument("--no-realtime", action="store_true", help="skip SCHED_FIFO/mlockall")
    p.add_argument("-v", "--verbose", action="store_true", help="log at INFO (default WARNING)")
    return p


def load_control_config(path: Path | None) -> ControlConfig:
    """ControlConfig from a TOML or JSON file (errors name the key)."""
    if path is None:
        return ControlConfig()
    text = path.read_text(encoding="utf-8")
    data: Any = json.loads(text) if path.suffix == ".json" else tomllib.loads(text)
    if not isinstance(data, dict):
        raise ValueError(f"{path}: must hold a table")
    table = data.get("control", data)
    return ControlConfig.from_mapping(table)


def _error(message: str) -> int:
    return usage_error(PROG, message)


def ride_through_args(cycles: int | None, rate_hz: float) -> dict[str, float]:
    """SafetyConfig's ride-through intervals from ``--sensor-timeout-cycles`` (none: defaults)."""
    if cycles is None:
        return {}
    if cycles < 1:
        raise ValueError(f"--sensor-timeout-cycles must be >= 1, got {cycles}")
    return {"imu_ride_through_s": cycles / rate_hz, "encoder_ride_through_s": cycles / rate_hz}


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script."""
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="controller %(levelname)s %(message)s")
    from firmware_py.app import ControllerApp

    try:
        control = load_control_config(args.config)
        config = AppConfig(
            rate_hz=args.rate_hz, trigger=args.trigger, controller=args.controller,
            backend=args.backend, control=control,
            safety=SafetyConfig(**ride_through_args(args.sensor_timeout_cycles, args.rate_hz),
                                arming_timeout_s=args.arming_timeout_s),  # limits: control's
            left_node=args.left_node, right_node=args.right_node,
            left_direction=args.left_direction, right_direction=args.right_direction,
            status_rate_hz=args.status_rate_hz, vel_limit_turns_s=args.vel_limit_turns_s,
            sync_timeout_s=args.sync_timeout_s,
            exit_on_safe=args.exit_on_safe, max_runtime_s=args.max_runtime_s,
            record_trace=args.trace_out is not None or args.stats_out is not None,
            stats_path=args.stats_out, trace_path=args.trace_out,  # flushed while running
        )
    except (OSError, ValueError, tomllib.TOMLDecodeError) as exc:
        return _error(str(exc))
    try:
        bus = open_bus_from_args(
            args, can_filters=controller_filters((args.left_node, args.right_node)))
    except Exception as exc:
        return _error(bus_error(exc, args.interface, args.channel))
    try:
        app = ControllerApp(bus, config)
    except ValueError as exc:  # a setting only the protocol ends check (e.g. a node ID)
        bus.shutdown()
        return _error(str(exc))
    denied: list[str] = []
    if not args.no_realtime:
        denied = apply_realtime_setup()

    def _stop(signum: int, _frame: object) -> None:
        app.request_stop()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    try:
        rc = app.run()
    finally:
        bus.shutdown()
    exit_code = 0 if app.stop_requested else rc
    if args.trace_out is not None:
        import numpy as np

        from firmware_py.app import TRACE_COLUMNS

        np.savetxt(args.trace_out, app.trace(), delimiter=",", header=",".join(TRACE_COLUMNS),
                   comments="", fmt="%.17g")
    if args.stats_out is not None:
        stats = app.stats()
        stats["realtime_not_permitted"] = denied
        stats["exit_code"] = exit_code
        stats["stopped_by_signal"] = bool(app.stop_requested)
        args.stats_out.write_text(json.dumps(stats, indent=1))
    LOG.info("exit: %s after %d cycles", app.safety.state.name, app.loop.stats.cycles)
    if exit_code != 0:
        print(f"{PROG}: ended in {app.safety.state.name}: cause 0x{app.safety.cause:03x}, "
              f"faults 0x{app.safety.fault:03x} (docs/safety.md), exit {exit_code}",
              file=sys.stderr)
    logging.shutdown()
    return exit_code


if __name__ == "__main__":
    sys.exit(main())

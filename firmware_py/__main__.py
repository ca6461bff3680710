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

from etwrv_can.link import add_bus_arguments, controller_filters, open_bus_from_args
from firmware_py.control.config import CONTROLLERS, ControlConfig
from firmware_py.fixed.select import BACKENDS
from firmware_py.loop import TRIGGERS, apply_realtime_setup
from firmware_py.safety import SafetyConfig

LOG = logging.getLogger("firmware_py")


def build_parser() -> argparse.ArgumentParser:
    """The controller's command line."""
    p = argparse.ArgumentParser(
        prog="etwrv-controller",
        description="Balance controller firmware for the two-wheeled vehicle, on CAN.",
    )
    add_bus_arguments(p)
    p.add_argument("--trigger", choices=TRIGGERS, default="timer")
    p.add_argument("--rate-hz", type=float, default=500.0)
    p.add_argument("--controller", choices=CONTROLLERS, default="fwnn")
    p.add_argument("--backend", choices=BACKENDS, default="float",
                   help="control-step arithmetic: float, or fixed (the Q-format twin)")
    p.add_argument("--config", type=Path, default=None,
                   help="ControlConfig as TOML (a [control] table or top level) or JSON")
    p.add_argument("--left-node", type=int, default=0)
    p.add_argument("--right-node", type=int, default=1)
    p.add_argument("--left-direction", type=int, choices=(1, -1), default=1)
    p.add_argument("--right-direction", type=int, choices=(1, -1), default=1)
    p.add_argument("--status-rate-hz", type=float, default=100.0)
    p.add_argument("--vel-limit-turns-s", type=float, default=400.0,
                   help="Set_Limits velocity limit (see docs/processes.md: torque-mode clamp)")
    p.add_argument("--sensor-timeout-cycles", type=int, default=None,
                   help="IMU and encoder ride-through intervals in cycles (default: "
                        "SafetyConfig's, from physics: docs/safety.md)")
    p.add_argument("--sync-timeout-s", type=float, default=0.5)
    p.add_argument("--arming-timeout-s", type=float, default=10.0)
    p.add_argument("--exit-on-safe", action="store_true",
                   help="exit once SAFE/FAULT is reached and IDLE was sent")
    p.add_argument("--max-runtime-s", type=float, default=None)
    p.add_argument("--stats-out", type=Path, default=None)
    p.add_argument("--trace-out", type=Path, default=None,
                   help="per-cycle CSV: estimates, state, faults, torques, latency")
    p.add_argument("--no-realtime", action="store_true", help="skip SCHED_FIFO/mlockall")
    p.add_argument("-v", "--verbose", action="store_true")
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
    from firmware_py.app import AppConfig, ControllerApp

    try:
        control = load_control_config(args.config)
        config = AppConfig(
            rate_hz=args.rate_hz, trigger=args.trigger, controller=args.controller,
            backend=args.backend, control=control,
            safety=SafetyConfig(**ride_through_args(args.sensor_timeout_cycles, args.rate_hz),
                                torque_limit_nm=control.torque_limit_nm,
                                fall_limit_rad=control.fall_limit_rad,
                                arming_timeout_s=args.arming_timeout_s),
            left_node=args.left_node, right_node=args.right_node,
            left_direction=args.left_direction, right_direction=args.right_direction,
            status_rate_hz=args.status_rate_hz, vel_limit_turns_s=args.vel_limit_turns_s,
            sync_timeout_s=args.sync_timeout_s,
            exit_on_safe=args.exit_on_safe, max_runtime_s=args.max_runtime_s,
            record_trace=args.trace_out is not None or args.stats_out is not None,
            stats_path=args.stats_out, trace_path=args.trace_out,  # flushed while running
        )
    except (OSError, ValueError, tomllib.TOMLDecodeError) as exc:
        print(f"etwrv-controller: error: {exc}", file=sys.stderr)
        return 2
    try:
        bus = open_bus_from_args(
            args, can_filters=controller_filters((args.left_node, args.right_node)))
    except Exception as exc:
        print(f"etwrv-controller: error: cannot open the bus: {exc}", file=sys.stderr)
        return 2
    app = ControllerApp(bus, config)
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
    if args.trace_out is not None:
        import numpy as np

        from firmware_py.app import TRACE_COLUMNS

        np.savetxt(args.trace_out, app.trace(), delimiter=",", header=",".join(TRACE_COLUMNS),
                   comments="", fmt="%.17g")
    if args.stats_out is not None:
        stats = app.stats()
        stats["realtime_not_permitted"] = denied
        args.stats_out.write_text(json.dumps(stats, indent=1))
    LOG.info("exit: %s after %d cycles", app.safety.state.name, app.loop.stats.cycles)
    logging.shutdown()
    return 0 if app.stop_requested else rc


if __name__ == "__main__":
    sys.exit(main())

"""Bus load of a configuration, from the DBC and the configured rates, and the 80 % guard.

The frame set is the DBC's: every message with a ``GenMsgCycleTime``. The DBC's cycle times are
written for the default 500 Hz control rate; the frames at the control period (torque commands,
encoder estimates, IMU TX1–TX3: 2 ms) scale with the configured control rate, the others
(heartbeats, rider command, controller status, plant truth) keep their own period. Frame bits
come from etwrv_can.busload (classic 11-bit frames; worst-case bit stuffing by default, as the
run metrics use).

``check_bus_load`` is the guard ``etwrv run`` and ``etwrv bench`` call: a configuration whose
load exceeds ``BUS_LOAD_LIMIT`` (0.8) at the configured bitrate is refused with a ValueError
unless forced. The bitrate is python-can's configured one (``CAN_BITRATE``, can.conf, or the
bus config's ``bitrate``); an embedded bus without a bitrate is judged at ``DEFAULT_BITRATE_BIT_S``
(1 Mbit/s: the rate this design needs, docs/can.md).
"""

from __future__ import annotations

import sys
from typing import Any

from etwrv_can.busload import bus_load
from etwrv_can.dbc import load_database

BUS_LOAD_LIMIT = 0.8
DEFAULT_BITRATE_BIT_S = 1_000_000.0
DBC_CONTROL_PERIOD_MS = 2  # the DBC's cycle time of the per-control-cycle frames (500 Hz)


class BusLoadError(ValueError):
    """The configured traffic does not fit the bus (message says by how much)."""


def configured_frames(control_rate_hz: float = 500.0) -> list[tuple[str, float, int]]:
    """(message name, frames per second, dlc) of every periodic DBC message."""
    if not control_rate_hz > 0.0:
        raise ValueError(f"control rate must be > 0, got {control_rate_hz!r}")
    frames = []
    for msg in load_database().messages:
        period_ms = msg.cycle_time or 0
        if period_ms <= 0:
            continue
        if msg.is_extended_frame:
            raise ValueError(f"{msg.name}: extended frames are not in this bus budget")
        rate = control_rate_hz if period_ms == DBC_CONTROL_PERIOD_MS else 1000.0 / period_ms
        frames.append((msg.name, rate, int(msg.length)))
    return frames


def configured_bus_load(control_rate_hz: float, bitrate_bit_s: float,
                        worst_case: bool = True) -> float:
    """Fraction of the bus the configured traffic uses (0.47, not 47)."""
    pairs = [(rate, dlc) for _, rate, dlc in configured_frames(control_rate_hz)]
    return bus_load(pairs, bitrate_bit_s, worst_case=worst_case)


def configured_bitrate(bus_config: dict[str, Any] | None = None) -> float:
    """The bitrate the guard judges: bus_config's, else python-can's configuration, else
    DEFAULT_BITRATE_BIT_S."""
    if bus_config and bus_config.get("bitrate"):
        return float(bus_config["bitrate"])
    from etwrv_can.link import python_can_config

    value = python_can_config().get("bitrate")
    return float(value) if value else DEFAULT_BITRATE_BIT_S


def check_bus_load(control_rate_hz: float, bitrate_bit_s: float | None = None,
                   force: bool = False, limit: float = BUS_LOAD_LIMIT) -> float:
    """Return the worst-case load; raise BusLoadError above ``limit`` unless ``force`` (then
    warn on stderr)."""
    bitrate = configured_bitrate() if bitrate_bit_s is None else float(bitrate_bit_s)
    load = configured_bus_load(control_rate_hz, bitrate)
    if load > limit:
        text = (f"bus load {load:.0%} at {bitrate / 1000:.0f} kbit/s and {control_rate_hz:g} Hz "
                f"exceeds {limit:.0%} (worst-case bit stuffing, DBC frame set)")
        if not force:
            raise BusLoadError(text + "; lower the control rate, raise the bitrate, or --force")
        print(f"warning: {text}; forced", file=sys.stderr)
    return load

"""The thin python-can adapter: open the bus through python-can's own configuration, and the
kernel receive filters of each side. No bus abstraction beyond this.

Configuration is python-can's (``can.util.load_config``): explicit arguments, then
``CAN_INTERFACE`` / ``CAN_CHANNEL`` / ``CAN_BITRATE`` / ``CAN_CONFIG``, then ``~/can.conf`` and the
other python-can config files. Only when none of them names an interface does this module fall
back to ``socketcan`` on ``vcan0`` (and only then to channel ``vcan0``).

Command lines use ``can.cli``'s bus options (:func:`add_bus_arguments`) and
:func:`open_bus_from_args`.

Filters: the controller wakes only for drive -> host frames of its two nodes, the IMU frames and
the rider command (:func:`controller_filters`); the emulator only for frames addressed to its
nodes (:func:`emulator_filters`, the same node-ID mask the ODrive firmware subscribes with).
SocketCAN applies them in the kernel; other interfaces in ``BusABC.recv``.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterable, Sequence
from typing import Any

import can
import can.cli
import can.util
from can.typechecking import CanFilter

from etwrv_can.ids import (
    CTRL_STATUS_ID,
    IMU_IDS,
    PLANT_TRUTH_ID,
    RIDER_CMD_ID,
    SIM_SYNC_ID,
    odrive_id,
)
from etwrv_can.odrive import Cmd

DEFAULT_INTERFACE = "socketcan"
DEFAULT_CHANNEL = "vcan0"
STD_MASK = 0x7FF
NODE_MASK = 0x7E0  # CAN Simple: the node ID bits of a standard ID

# Drive -> host frames (every one the DBC lists; the controller listens to them all).
DRIVE_TO_HOST: tuple[Cmd, ...] = (
    Cmd.HEARTBEAT, Cmd.GET_MOTOR_ERROR, Cmd.GET_ENCODER_ERROR, Cmd.GET_SENSORLESS_ERROR,
    Cmd.GET_ENCODER_ESTIMATES, Cmd.GET_ENCODER_COUNT, Cmd.GET_IQ, Cmd.GET_SENSORLESS_ESTIMATES,
    Cmd.GET_BUS_VOLTAGE_CURRENT, Cmd.GET_ADC_VOLTAGE, Cmd.GET_CONTROLLER_ERROR,
)

_BUS_KEYWORDS = ("channel", "interface", "bitrate", "fd", "data_bitrate", "timing")


def python_can_config() -> dict[str, Any]:
    """python-can's configured bus settings: a can.conf file's, overridden by the environment
    (``CAN_INTERFACE``, ``CAN_CHANNEL``, ``CAN_BITRATE``, ``CAN_CONFIG``), as can.util layers
    them."""
    return {**can.util.load_file_config(), **can.util.load_environment_config()}


def _configured(key: str, given: dict[str, Any]) -> bool:
    """True when ``key`` comes from the arguments, the environment or a python-can file."""
    if given.get(key) is not None:
        return True
    if can.util.load_environment_config().get(key):
        return True
    return bool(can.util.load_file_config().get(key))


def open_bus(
    channel: str | int | None = None,
    interface: str | None = None,
    receive_own_messages: bool = False,
    can_filters: Sequence[CanFilter] | None = None,
    **kwargs: Any,
) -> can.BusABC:
    """Open the bus via ``can.Bus`` (python-can's configuration), default socketcan/vcan0.

    Raises python-can's own errors (``can.CanInterfaceNotImplementedError``,
    ``can.CanInitializationError``, ``OSError``) when the bus cannot be opened.
    """
    config: dict[str, Any] = {k: v for k, v in kwargs.items() if v is not None}
    if channel is not None:
        config["channel"] = channel
    if interface is not None:
        config["interface"] = interface
    if not _configured("interface", config):
        config["interface"] = DEFAULT_INTERFACE
        if not _configured("channel", config):
            config["channel"] = DEFAULT_CHANNEL
    return can.Bus(
        receive_own_messages=receive_own_messages,
        can_filters=list(can_filters) if can_filters is not None else None,
        **config,
    )


def add_bus_arguments(parser: argparse.ArgumentParser, prefix: str | None = None) -> None:
    """python-can's standard bus options (``can.cli.add_bus_arguments``) on ``parser``."""
    can.cli.add_bus_arguments(parser, filter_arg=False, prefix=prefix)


def open_bus_from_args(
    namespace: argparse.Namespace,
    can_filters: Sequence[CanFilter] | None = None,
    receive_own_messages: bool = False,
    prefix: str | None = None,
) -> can.BusABC:
    """Open the bus from options added by :func:`add_bus_arguments` (unset ones: config)."""
    config: dict[str, Any] = {}
    for keyword in _BUS_KEYWORDS:
        key = f"{prefix}_{keyword}" if prefix else keyword
        if key in namespace:
            config[keyword] = getattr(namespace, key)
    kw_key = f"{prefix}_bus_kwargs" if prefix else "bus_kwargs"
    if kw_key in namespace and getattr(namespace, kw_key):
        config.update(getattr(namespace, kw_key))
    return open_bus(can_filters=can_filters, receive_own_messages=receive_own_messages, **config)


def _exact(ids: Iterable[int]) -> list[CanFilter]:
    return [{"can_id": i, "can_mask": STD_MASK, "extended": False} for i in ids]


def controller_filters(node_ids: Iterable[int]) -> list[CanFilter]:
    """Drive -> host frames of ``node_ids``, the three IMU frames, the rider command and the
    lockstep marker SIM_SYNC (never on a vehicle's bus; harmless there).

    Ordered by rate (IMU and encoder estimates every cycle first): where the interface filters
    in ``BusABC.recv`` (udp_multicast, virtual), python-can tries them in this order; the kernel
    (SocketCAN) does not care."""
    nodes = list(node_ids)
    estimates = [odrive_id(n, Cmd.GET_ENCODER_ESTIMATES) for n in nodes]
    rest = [odrive_id(n, cmd) for n in nodes for cmd in DRIVE_TO_HOST
            if cmd != Cmd.GET_ENCODER_ESTIMATES]
    return _exact([*IMU_IDS, *estimates, RIDER_CMD_ID, *rest, SIM_SYNC_ID])


def emulator_filters(node_ids: Iterable[int]) -> list[CanFilter]:
    """Every frame addressed to the emulated nodes (host -> drive commands and RTR requests)."""
    return [{"can_id": odrive_id(n, 0), "can_mask": NODE_MASK, "extended": False} for n in node_ids]


def monitor_filters() -> list[CanFilter]:
    """Status and plant truth only (a passive monitor that ignores the fast frames)."""
    return _exact([CTRL_STATUS_ID, PLANT_TRUTH_ID])

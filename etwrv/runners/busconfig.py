"""The bus a two-process run uses, shared by the runners, the benchmarks and the fault campaign.

A bus is described by a dict of python-can settings (``interface``, ``channel``, ``bitrate``
and any interface keyword, e.g. udp_multicast's ``port``):

* :func:`run_bus_config`: python-can's configuration when it names an interface
  (:func:`configured_bus`: ``CAN_INTERFACE`` etc., or a can.conf), otherwise
  :func:`embedded_bus_config`, python-can's ``udp_multicast`` on a group and port of this run's
  own, so concurrent runs never hear each other (every bus its own group AND its own port);
* :func:`check_bus` refuses a bus that cannot join two processes (python-can's ``virtual``);
* :func:`bus_arguments` is the can.cli command line selecting the bus in a child process;
* :func:`open_config_bus` opens it here, a failure being one line (:class:`BusUnavailableError`).
"""

from __future__ import annotations

import os
import random
import time
from typing import Any

import can

from etwrv_can.cliargs import bus_error
from etwrv_can.link import open_bus, python_can_config

# python-can interfaces that live inside one process and so cannot join the two.
IN_PROCESS_INTERFACES = ("virtual",)


class TwoProcessError(OSError):
    """One of the processes failed or the run timed out (message says which)."""


class BusUnavailableError(TwoProcessError):
    """The bus could not be opened, or cannot join two processes (a configuration error).
    A TwoProcessError, so that a caller catching a run's errors gets this one too."""


def embedded_bus_config(seed: int | None = None) -> dict[str, Any]:
    """A udp_multicast group and port of this run's own (IPv4, link-local TTL)."""
    rng = random.Random(seed if seed is not None else (os.getpid() << 20) ^ time.time_ns())
    group = f"239.{rng.randint(1, 254)}.{rng.randint(1, 254)}.{rng.randint(1, 254)}"
    return {"interface": "udp_multicast", "channel": group, "port": rng.randint(20000, 60000)}


def configured_bus() -> dict[str, Any] | None:
    """python-can's configuration (can.conf, then CAN_INTERFACE/CAN_CHANNEL/CAN_CONFIG) when it
    names an interface, every key of it (udp_multicast's port too), else None."""
    config = python_can_config()
    if config.get("interface"):
        return {k: v for k, v in config.items() if v is not None and v != ""}
    return None


def run_bus_config(bus_config: dict[str, Any] | None = None) -> dict[str, Any]:
    """The bus of a run: ``bus_config`` when given, else python-can's configured bus, else a
    udp_multicast bus of the run's own."""
    return bus_config or configured_bus() or embedded_bus_config()


def bus_arguments(config: dict[str, Any]) -> list[str]:
    """The can.cli options selecting ``config`` for a child process: every setting, so that a
    command line pasted from commands.txt lands on the same bus whatever the environment."""
    args = ["-i", str(config["interface"])]
    if config.get("channel") is not None:
        args += ["-c", str(config["channel"])]
    if config.get("bitrate"):
        args += ["-b", str(config["bitrate"])]
    extra = [f"{k}={v}" for k, v in config.items() if k not in ("interface", "channel", "bitrate")]
    if extra:
        args += ["--bus-kwargs", *extra]
    return args


def check_bus(config: dict[str, Any]) -> None:
    """Refuse a bus that cannot carry two processes (python-can's in-process ``virtual``)."""
    interface = str(config.get("interface"))
    if interface in IN_PROCESS_INTERFACES:
        raise BusUnavailableError(
            f"the configured bus is python-can's {interface!r} interface (CAN_INTERFACE or "
            "can.conf), which lives inside one process and cannot join the controller and the "
            "emulator; use --mode inprocess, or unset CAN_INTERFACE (a udp_multicast bus of "
            "the run's own), or choose udp_multicast/socketcan"
        )


def open_config_bus(config: dict[str, Any]) -> can.BusABC:
    """Open the bus ``config`` describes; BusUnavailableError (one line: which bus, why, the
    fix) when it does not open."""
    kwargs = {k: v for k, v in config.items() if k not in ("interface", "channel")}
    try:
        return open_bus(channel=config.get("channel"), interface=config["interface"], **kwargs)
    except Exception as exc:
        raise BusUnavailableError(
            bus_error(exc, str(config["interface"]), config.get("channel"))
        ) from exc

"""Shared pieces of the three command lines (``etwrv``, ``etwrv-controller``, ``etwrv-emulator``).

* range-checked ``argparse`` types: a bad value is argparse's one-line usage error, exit 2;
* :func:`default_of`: a CLI default read from the dataclass field, never restated;
* :func:`package_version`: the one version, from the installed package's metadata;
* :func:`bus_error`: why a bus did not open, and what to do, on one line;
* :func:`process_parser`, :func:`add_drive_arguments`, :func:`usage_error`: what both process
  command lines (controller, emulator) share, as ``can.cli.add_bus_arguments`` gives every
  python-can tool the same bus options.

No I/O at import; nothing here touches a bus.
"""

from __future__ import annotations

import argparse
import dataclasses
import errno
import math
import sys
from importlib import metadata
from typing import Any

from etwrv_can.link import add_bus_arguments

DISTRIBUTION = "etwrv"
EXIT_BAD_ARGUMENTS = 2  # also: the bus cannot be opened (the exit codes: docs/processes.md)


def _number(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return value


def positive_float(text: str) -> float:
    """A finite number > 0."""
    value = _number(text)
    if value <= 0.0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def nonnegative_float(text: str) -> float:
    """A finite number >= 0."""
    value = _number(text)
    if value < 0.0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return value


def positive_int(text: str) -> int:
    """An integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text}")
    return value


def int_range(low: int, high: int) -> Any:
    """An argparse type: an integer in [low, high]."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"must be in {low}..{high}, got {text}")
        return value

    parse.__name__ = f"integer {low}..{high}"
    return parse


def default_of(cls: type, name: str) -> Any:
    """The default of dataclass field ``name`` of ``cls`` (its factory called if it has one)."""
    for f in dataclasses.fields(cls):
        if f.name == name:
            if f.default is not dataclasses.MISSING:
                return f.default
            if f.default_factory is not dataclasses.MISSING:
                return f.default_factory()
            break
    raise KeyError(f"{cls.__name__}.{name} has no default")


def package_version() -> str:
    """The installed distribution's version (pyproject.toml's), or "unknown" when not installed."""
    try:
        return metadata.version(DISTRIBUTION)
    except metadata.PackageNotFoundError:
        return "unknown (not installed: pip install -e .)"


def bus_error(exc: BaseException, interface: str | None, channel: object = None) -> str:
    """One line: which bus did not open, why, and the fix."""
    where = f"the CAN bus {interface or '(configured)'}" + (f" {channel}" if channel else "")
    code = getattr(exc, "errno", None)
    if code is None and isinstance(exc.__cause__, OSError):
        code = exc.__cause__.errno
    if code == errno.EAFNOSUPPORT and interface in (None, "socketcan"):
        return (f"cannot open {where}: the kernel has no SocketCAN (AF_CAN); "
                "use udp_multicast (-i udp_multicast) or load vcan (sudo modprobe vcan)")
    if code == errno.ENODEV:
        return (f"cannot open {where}: no such network interface; bring it up "
                f"(sudo ip link add dev {channel or 'vcan0'} type vcan; "
                f"sudo ip link set up {channel or 'vcan0'}) or choose another -c/--channel")
    if code in (errno.EACCES, errno.EPERM):
        return f"cannot open {where}: permission denied ({exc}); run with the rights it needs"
    text = str(exc).strip() or exc.__class__.__name__
    return (f"cannot open {where}: {text} "
            "(check -i/-c/--bus-kwargs, CAN_INTERFACE/CAN_CHANNEL/CAN_CONFIG and can.conf)")


NODE_ID = int_range(0, 63)  # CAN Simple's 6 node bits; the codec refuses the ones that collide


def process_parser(prog: str, description: str, epilog: str) -> argparse.ArgumentParser:
    """A process's parser: every default shown in ``--help``, ``--version``, python-can's bus
    options (``can.cli.add_bus_arguments``)."""
    p = argparse.ArgumentParser(prog=prog, description=description, epilog=epilog,
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--version", action="version", version=f"{prog} {package_version()}")
    add_bus_arguments(p)
    return p


def add_drive_arguments(parser: argparse.ArgumentParser, nodes: tuple[int, int],
                        directions: tuple[int, int]) -> None:
    """The two ODrive axes: ``--left-node/--right-node`` (0..63) and
    ``--left-direction/--right-direction`` (1 or -1), defaults given by the caller (read from
    its dataclass)."""
    parser.add_argument("--left-node", type=NODE_ID, default=nodes[0],
                        help="ODrive node ID of the left axis")
    parser.add_argument("--right-node", type=NODE_ID, default=nodes[1],
                        help="ODrive node ID of the right axis")
    parser.add_argument("--left-direction", type=int, choices=(1, -1), default=directions[0],
                        help="sign from motor-positive to wheel-forward, left axis")
    parser.add_argument("--right-direction", type=int, choices=(1, -1), default=directions[1],
                        help="sign from motor-positive to wheel-forward, right axis")


def usage_error(prog: str, message: str) -> int:
    """Print ``PROG: error: message`` (one line, stderr); return the bad-arguments exit status."""
    print(f"{prog}: error: {message}", file=sys.stderr)
    return EXIT_BAD_ARGUMENTS

"""The `etwrv` command line: one module per subcommand in etwrv.commands."""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from etwrv import __version__

# Each entry is a module in etwrv.commands exposing add_subparser(subparsers), which registers
# its parser and sets `func` (a callable taking the parsed args and returning an exit code).
COMMANDS: tuple[str, ...] = ("run", "compare", "linearize", "bench", "faults")


def build_parser() -> argparse.ArgumentParser:
    """Build the top-level parser with every subcommand registered."""
    parser = argparse.ArgumentParser(
        prog="etwrv",
        description="Adaptive FWNN balance control of a two-wheeled vehicle over CAN.",
    )
    parser.add_argument("--version", action="version", version=f"etwrv {__version__}")
    subparsers = parser.add_subparsers(title="commands", dest="command", required=True)
    for name in COMMANDS:
        module = importlib.import_module(f"etwrv.commands.{name}")
        module.add_subparser(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except KeyboardInterrupt:
        return 130
    except (ValueError, OSError) as exc:
        print(f"etwrv {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

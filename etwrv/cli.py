"""The `etwrv` command line: one module per subcommand in etwrv.commands.

Exit statuses (docs/processes.md): 0 done (a run: balanced), 1 a run's process failed, 2 bad
arguments (one line on stderr, never a traceback), 3 a run fell or latched a fault, 130
interrupted (Ctrl-C / SIGINT, or SIGTERM), after writing what was complete.
"""

from __future__ import annotations

import argparse
import importlib
import signal
import sys
import tomllib
from collections.abc import Sequence

from etwrv.analysis.metrics import EXIT_BAD_ARGUMENTS, EXIT_INTERRUPTED
from etwrv.commands.console import say
from etwrv_can.cliargs import package_version

# Each entry is a module in etwrv.commands exposing add_subparser(subparsers), which registers
# its parser and sets `func` (a callable taking the parsed args and returning an exit code).
COMMANDS: tuple[str, ...] = ("run", "compare", "linearize", "bench", "faults")


def build_parser() -> argparse.ArgumentParser:
    """Build the top-level parser with every subcommand registered."""
    parser = argparse.ArgumentParser(
        prog="etwrv",
        description="Adaptive FWNN balance control of a two-wheeled vehicle over CAN.",
    )
    parser.add_argument("--version", action="version", version=f"etwrv {package_version()}")
    subparsers = parser.add_subparsers(title="commands", dest="command", required=True)
    for name in COMMANDS:
        module = importlib.import_module(f"etwrv.commands.{name}")
        module.add_subparser(subparsers)
    return parser


def _interrupt(signum: int, _frame: object) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: --help/--version 0, a usage error (one line) 2
        return exc.code if isinstance(exc.code, int) else EXIT_BAD_ARGUMENTS
    # Ctrl-C and SIGTERM end a run the same way, also when started with SIGINT ignored (a
    # background job): the commands write what is complete and return 130.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        return int(args.func(args))
    except KeyboardInterrupt:
        say("etwrv: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except (ValueError, OSError, tomllib.TOMLDecodeError) as exc:
        message = " ".join(str(exc).split()) or exc.__class__.__name__
        say(f"etwrv {args.command}: error: {message}", file=sys.stderr)
        return EXIT_BAD_ARGUMENTS


if __name__ == "__main__":
    sys.exit(main())

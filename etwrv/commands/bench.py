"""`etwrv bench [--realtime-s S] [--json]`: the benchmark suite (etwrv.bench.suite), measured now.

Prints a table (or, with --json, one JSON object as the last stdout line, the keys of
etwrv.bench.suite.run_benchmarks). The bus-load guard runs first: a configuration above 80 % of the
configured bitrate is refused unless --force.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from etwrv_can.cliargs import positive_float


def add_subparser(subparsers: Any) -> None:
    """Register `bench`."""
    p = subparsers.add_parser("bench", help="measure step, codec, lockstep, real time, bus load",
                              formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--realtime-s", type=positive_float, default=60.0,
                   help="duration of each real-time loop at 500 Hz [s]")
    p.add_argument("--scale", type=positive_float, default=1.0,
                   help="multiplies the number of timed calls (smaller = quicker, noisier)")
    p.add_argument("--json", action="store_true", help="last stdout line = results JSON")
    p.add_argument("--force", action="store_true", help="run even if the bus load exceeds 80 %%")
    p.set_defaults(func=main)


def _fmt(x: Any) -> str:
    return f"{x:.4g}" if isinstance(x, float) else str(x)


def _flatten(prefix: str, obj: Any, out: list[tuple[str, str]]) -> None:
    if isinstance(obj, dict):
        for k, v in obj.items():
            _flatten(f"{prefix}.{k}" if prefix else str(k), v, out)
    else:
        out.append((prefix, _fmt(obj)))


def main(args: argparse.Namespace) -> int:
    """Entry point of `etwrv bench`."""
    from etwrv.bench.suite import RATE_HZ, run_benchmarks
    from etwrv_can.busguard import check_bus_load

    check_bus_load(RATE_HZ, force=args.force)

    def say(msg: str) -> None:
        print(f"bench: {msg} ...", file=sys.stderr, flush=True)

    summary, details = run_benchmarks(args.realtime_s, args.scale, progress=say)
    rows: list[tuple[str, str]] = []
    _flatten("", summary, rows)
    extra: list[tuple[str, str]] = []
    _flatten("", details, extra)
    if args.json:
        for key, value in extra:
            print(f"{key:>44}: {value}", file=sys.stderr)
        print(json.dumps(summary))
    else:
        for key, value in rows + extra:
            print(f"{key:>44}: {value}")
    return 0

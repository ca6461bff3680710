#!/usr/bin/env python3
"""Render the README's results tables from `etwrv compare` output (compare.json), so that no
number in them is typed by hand:

    etwrv compare fig3 --mode inprocess --out runs/compare-fig3-inprocess
    etwrv compare fig4 --mode inprocess --out runs/compare-fig4-inprocess
    python tools/results_table.py runs/compare-fig3-inprocess runs/compare-fig4-inprocess

prints the Markdown table (one row per scenario and controller); ``--no-balanced`` leaves the
"balanced" column out (the README's lockstep table).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

# (header, metrics key, format)
COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("max \\|θ_p\\| °", "max_abs_pitch_deg", "{:.3f}"),
    ("speed settle s", "speed_settle_s_max", "{:.2f}"),
    ("speed RMS m/s", "speed_rms_err_m_s", "{:.4f}"),
    ("yaw settle s", "yaw_settle_s", "{:.2f}"),
    ("max \\|C\\| N·m", "max_abs_torque_nm", "{:.1f}"),
)


def _cell(value: Any, fmt: str) -> str:
    return "—" if value is None else fmt.format(value)


def render(folders: Sequence[Path], balanced: bool = True) -> str:
    """The Markdown table of every run in the folders' compare.json, in their order."""
    head = ["scenario", "controller", *(["balanced"] if balanced else []),
            *(h for h, _, _ in COLUMNS)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for folder in folders:
        for m in json.loads((folder / "compare.json").read_text(encoding="utf-8")):
            cells = [str(m["scenario"]), str(m["controller"])]
            if balanced:
                cells.append("yes" if m["balanced"] else "**no**")
            cells += [_cell(m.get(key), fmt) for _, key, fmt in COLUMNS]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: folders written by `etwrv compare --out`."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("folders", nargs="+", type=Path, help="etwrv compare output folders")
    parser.add_argument("--no-balanced", action="store_true", help="leave that column out")
    args = parser.parse_args(argv)
    try:
        print(render(args.folders, balanced=not args.no_balanced))
    except (OSError, ValueError, KeyError) as exc:
        print(f"results_table: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python3
"""CI's verdict over repeated real-time campaign runs: a case fails the gate when it failed in
every run given (a regression fails each run; one loaded-host hiccup in one run is reported,
not fatal), for a reason other than a performance bar (the speed-RMS ratio: reported, as
`etwrv faults --strict` treats it; etwrv.faults.analyse.safety_failed is the rule).

    python tools/faults_gate.py runs/ci-faults-realtime-1 runs/ci-faults-realtime-2

Reads each folder's faults.json (written by `etwrv faults`). Prints one line per case that
failed somewhere (its runs and first reason) and a summary. Exit 0: no case failed in every
run; 1: some did (named); 2: a folder has no readable faults.json, or the runs disagree on
the cases they ran.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from etwrv.faults.analyse import safety_failed


def load(folder: Path) -> dict[str, dict[str, Any]]:
    """The case results of one campaign folder, by case name (ValueError: not readable)."""
    path = folder / "faults.json"
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        return {str(r["case"]): r for r in doc["results"]}
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{path}: not a campaign result ({exc.__class__.__name__}: {exc}); "
                         "run `etwrv faults --out FOLDER` first") from exc


def gate(runs: Sequence[dict[str, dict[str, Any]]]
         ) -> tuple[list[str], list[str], list[str]]:
    """(lines to print, cases that failed a safety bar in every run, cases that failed in
    every run on a performance bar alone)."""
    names = list(runs[0])
    if any(list(r) != names for r in runs[1:]):
        raise ValueError("the runs did not run the same cases; compare like with like")
    lines: list[str] = []
    always: list[str] = []
    performance: list[str] = []
    for name in names:
        failed = [i for i, r in enumerate(runs, 1) if not r[name].get("pass")]
        if not failed:
            continue
        reasons = runs[failed[0] - 1][name].get("reasons") or ["?"]
        first = str(reasons[0]) if isinstance(reasons, list) and reasons else "?"
        lines.append(f"{name}: failed in run {', '.join(map(str, failed))} of {len(runs)}: "
                     f"{first}")
        unsafe = [i for i in failed if safety_failed(runs[i - 1][name])]
        if len(unsafe) == len(runs):
            always.append(name)
        elif len(failed) == len(runs):
            lines[-1] += " (a performance bar only: reported, not fatal)"
            performance.append(name)
    return lines, always, performance


def main(argv: Sequence[str]) -> int:
    if len(argv) < 1:
        print(__doc__, file=sys.stderr)
        return 2
    try:
        runs = [load(Path(a)) for a in argv]
        lines, always, performance = gate(runs)
    except ValueError as exc:
        print(f"faults_gate: error: {exc}", file=sys.stderr)
        return 2
    for line in lines:
        print(f"faults_gate: {line}")
    n = len(runs[0])
    if always:
        print(f"faults_gate: FAILED: {len(always)} of {n} cases failed in all {len(runs)} runs: "
              f"{', '.join(always)}")
        return 1
    every = (f"; {len(performance)} failed in all of them on a performance bar alone: "
             f"{', '.join(performance)}" if performance else "")
    print(f"faults_gate: passed: none of {n} cases failed a safety bar in all {len(runs)} runs "
          f"({len(lines)} failed in some{every})")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

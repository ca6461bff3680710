#!/usr/bin/env python3
"""The speed bar of the loss and jitter cases over several campaign runs, grouped by label.

    python tools/realtime_speed_ratios.py LABEL=FOLDER [LABEL=FOLDER ...]

Each FOLDER is the ``--out`` of an ``etwrv faults`` run (its faults.json) that ran the riding
loss and jitter cases beside ``none-riding`` (e.g. the real-time subset of .ci/run). One line
per run: the firmware commit, the date, the no-fault baseline (the mean of the six no-fault
seeds) and each case's RMS speed error against it, the ratio the campaign judges at 1.5x; then
per label and case the mean and range over its runs. In real time one run is one draw of the
host's timing as well as of the noise, so a difference between firmwares means something
only against this spread. A measurement, not a test.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

CASES = ("loss-imu-1pct-riding", "loss-imu-5pct-riding", "loss-imu-20pct-riding",
         "jitter-imu-1ms-riding", "jitter-imu-3ms-riding")


def ratios(folder: Path) -> tuple[str, float, dict[str, float]]:
    """(header line, baseline [m/s], ratio by case) of one campaign folder."""
    doc = json.loads((folder / "faults.json").read_text(encoding="utf-8"))
    by_case = {r["case"]: r for r in doc["results"]}
    missing = [c for c in CASES if c not in by_case]
    if missing:
        raise ValueError(f"{folder}: no result for {', '.join(missing)}")
    h = doc["header"]
    base = float(by_case[CASES[0]]["baseline_speed_rms_error_m_s"])
    return (f"code {h.get('code')}, {h.get('date')}", base,
            {c: float(by_case[c]["speed_rms_vs_baseline"]) for c in CASES})


def main(argv: list[str]) -> int:
    if not argv or any("=" not in a for a in argv):
        print("usage: python tools/realtime_speed_ratios.py LABEL=FOLDER [LABEL=FOLDER ...]",
              file=sys.stderr)
        return 2
    groups: dict[str, list[dict[str, float]]] = {}
    for arg in argv:
        label, _, folder = arg.partition("=")
        try:
            head, base, got = ratios(Path(folder))
        except (OSError, ValueError, KeyError) as exc:
            print(f"realtime_speed_ratios: {exc}", file=sys.stderr)
            return 1
        groups.setdefault(label, []).append(got)
        print(f"{label} {folder}: {head}, baseline {base * 1e3:.2f} mm/s; "
              + ", ".join(f"{c} {v:.2f}x" for c, v in got.items()))
    for label, runs in groups.items():
        print(f"{label}, {len(runs)} runs: " + ", ".join(
            f"{c} mean {np.mean([r[c] for r in runs]):.2f}x "
            f"({min(r[c] for r in runs):.2f}-{max(r[c] for r in runs):.2f})" for c in CASES))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

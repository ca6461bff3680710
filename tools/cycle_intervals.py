#!/usr/bin/env python3
"""How far apart the controller's cycles were in real time, inside a case's fault window.

    python tools/cycle_intervals.py CASE FOLDER [FOLDER ...]

Each FOLDER is the ``--out`` of an ``etwrv faults --mode realtime`` run that ran CASE. From the
controller's trace (``mono_s``; ``imu_age_s`` is NaN on a cycle without a new IMU sample) and
the plant's (its ``t_s`` against ``mono_s`` maps the fault window, faults.json, onto the
controller's clock): the interval since the previous cycle of every cycle that brought a real
IMU sample, from 0.2 s after the onset to the end of the window, pooled over the folders; its
percentiles and its coefficient of variation, and the share of cycles that brought no sample.
The sample-triggered cycle follows the samples, so a late sample makes the cycles irregular;
lockstep's cycles are all one period. A measurement, not a test.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from etwrv.runners.runfiles import read_table

SETTLE_S = 0.2  # after the onset, before the intervals count


def intervals(run: Path) -> tuple[np.ndarray, int, int]:
    """(intervals in ms of the cycles with a real sample, those cycles, cycles without one)."""
    faults = json.loads((run / "faults.json").read_text(encoding="utf-8"))["faults"]
    if not faults:
        raise ValueError(f"{run}: no fault in faults.json")
    start = min(float(f["start_s"]) for f in faults) + SETTLE_S
    end = max(float(f["start_s"]) + float(f.get("duration_s") or 0.0) for f in faults)
    emu = read_table(run / "emulator_trace.csv")
    ctl = read_table(run / "controller_trace.csv")
    ok = np.isfinite(emu["mono_s"]) & np.isfinite(emu["t_s"])
    sim_s = np.interp(ctl["mono_s"], emu["mono_s"][ok], emu["t_s"][ok])
    gap_ms = np.diff(ctl["mono_s"]) * 1e3
    inside = (sim_s[1:] > start) & (sim_s[1:] < end)
    real = inside & np.isfinite(ctl["imu_age_s"][1:])
    return gap_ms[real], int(real.sum()), int((inside & ~real).sum())


def main(argv: list[str]) -> int:
    if len(argv) < 2:
        print("usage: python tools/cycle_intervals.py CASE FOLDER [FOLDER ...]", file=sys.stderr)
        return 2
    case, folders = argv[0], argv[1:]
    pooled = []
    with_sample = without = 0
    try:
        for folder in folders:
            got, n_real, n_none = intervals(Path(folder) / case)
            pooled.append(got)
            with_sample += n_real
            without += n_none
    except (OSError, ValueError, KeyError) as exc:
        print(f"cycle_intervals: {exc}", file=sys.stderr)
        return 1
    x = np.concatenate(pooled)
    if not len(x):
        print(f"cycle_intervals: no cycle with a sample in {case}'s window", file=sys.stderr)
        return 1
    p1, p5, p50, p95, p99 = np.percentile(x, [1, 5, 50, 95, 99])
    print(f"{case}, {len(folders)} runs, {with_sample} cycles with a real IMU sample in the "
          f"window: interval since the cycle before, p1 {p1:.2f}, p5 {p5:.2f}, p50 {p50:.2f}, "
          f"p95 {p95:.2f}, p99 {p99:.2f} ms, coefficient of variation {x.std() / x.mean():.2f}; "
          f"{without} cycles without a sample "
          f"({100.0 * without / (with_sample + without):.0f} % of the window's)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

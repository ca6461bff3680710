#!/usr/bin/env python3
"""Why the speed drifts with the encoders lost: the run folders of tools/realtime-repeat.

    python tools/encoder_loss_drift.py LABEL=FOLDER [LABEL=FOLDER ...]

Each FOLDER holds run1, run2, ... of ``tools/realtime-repeat gap-encoders-permanent-riding``.
Per run, from the controller's trace against the plant's (matched by monotonic time): the
pitch-estimate error (plant - estimate) averaged over the second before the loss and from 1 s
after it to the end, and the rate at which the speed-estimate error (plant - estimate) grows
over that same late window (a straight-line fit). Then one line fitting that rate to the
late pitch-estimate error over every run: with the IMU alone the speed is the model's integral
of the acceleration the lean makes (g per radian in balance), so a change of the pitch
estimate's error after the disturbance was learnt drifts the speed estimate by about g times
that change. A measurement, not a test.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from etwrv.runners.runfiles import read_table

CASE = "gap-encoders-permanent-riding"
LATE_AFTER_S = 1.0  # the late window starts this long after the loss


def one_run(folder: Path) -> tuple[float, float, float, float] | None:
    """(pitch error before, pitch error late [rad], speed-error rate late [m/s²], final
    speed [m/s]) of one run, or None when the run left no traces."""
    case = folder / CASE
    try:
        ctrl = read_table(case / "controller_trace.csv")
        plant = read_table(case / "emulator_trace.csv")
        onset = float(json.loads((case / "faults.json").read_text())["faults"][0]["start_s"])
    except (OSError, ValueError, KeyError, IndexError):
        return None
    k = np.clip(np.searchsorted(plant["mono_s"], ctrl["mono_s"]), 0, len(plant["mono_s"]) - 1)
    t = plant["t_s"][k]
    pitch_err = plant["pitch_rad"][k] - ctrl["est_pitch_rad"]
    speed_err = plant["speed_m_s"][k] - ctrl["est_speed_m_s"]
    before = (t > onset - 1.0) & (t < onset)
    late = t > onset + LATE_AFTER_S
    if before.sum() < 10 or late.sum() < 10:
        return None
    rate = float(np.polyfit(t[late], speed_err[late], 1)[0])
    return (float(pitch_err[before].mean()), float(pitch_err[late].mean()), rate,
            float(plant["speed_m_s"][-1]))


def main(argv: list[str]) -> int:
    if not argv or any("=" not in a for a in argv):
        print("usage: python tools/encoder_loss_drift.py LABEL=FOLDER [LABEL=FOLDER ...]",
              file=sys.stderr)
        return 2
    late_err: list[float] = []
    rates: list[float] = []
    print(f"# {CASE}: pitch-estimate error (plant - estimate) in the second before the loss and "
          f"from {LATE_AFTER_S:g} s after it to the end; the speed-estimate error's rate over "
          "the late window; the plant's final speed")
    for arg in argv:
        label, folder = arg.split("=", 1)
        runs = sorted(Path(folder).glob("run*[0-9]"), key=lambda p: int(p.name[3:]))
        for run in runs:
            got = one_run(run)
            if got is None:
                print(f"{label} {run.name}: no traces")
                continue
            before, late, rate, final = got
            late_err.append(late)
            rates.append(rate)
            print(f"{label} {run.name}: pitch error before {np.degrees(before):+.4f} deg, late "
                  f"{np.degrees(late):+.4f} deg; speed error rate late {rate:+.5f} m/s^2; "
                  f"final speed {final:+.4f} m/s")
    if len(rates) < 3:
        print("fewer than 3 runs with traces: no fit")
        return 1
    slope, intercept = np.polyfit(late_err, rates, 1)
    r = float(np.corrcoef(late_err, rates)[0, 1])
    print(f"fit over {len(rates)} runs: rate = {slope:.2f} m/s^2 per rad x (late pitch error - "
          f"{np.degrees(-intercept / slope):.3f} deg), correlation {r:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

"""Files of a two-process run: the joined trace and the fault names seen in it.

(The scenario the emulator reads is ``Scenario.to_document()`` written as scenario.json.)

* :func:`join_traces` merges the emulator's trace (plant truth, commands, commanded torques, one
  row per sample, ``mono_s`` = ``time.monotonic()`` when the sample was published) with the
  controller's (estimates, fault bits, one row per cycle, ``mono_s`` at the cycle) into a
  :class:`etwrv.trace.Trace`: each sample row takes the first controller cycle at or after its
  publication, the one that used it. Both clocks are the host's CLOCK_MONOTONIC.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from etwrv.trace import COLUMNS, Trace
from firmware_py import signals

FAULT_BITS: dict[int, str] = {
    value: name[len("FAULT_"):].lower()
    for name, value in vars(signals).items()
    if name.startswith("FAULT_") and name != "FAULT_NONE" and isinstance(value, int)
}


def read_table(path: str | Path) -> dict[str, np.ndarray]:
    """A CSV with a header line, as float columns by name."""
    with Path(path).open(newline="", encoding="utf-8") as fh:
        reader = csv.reader(fh)
        header = next(reader, None)
        if header is None:
            raise ValueError(f"{path}: empty file")
        rows = [[float(v) for v in line] for line in reader if line]
    data = np.array(rows, dtype=float).reshape(len(rows), len(header))
    return {name: data[:, i] for i, name in enumerate(header)}


def join_traces(emulator_csv: str | Path, controller_csv: str | Path | None) -> Trace:
    """The run's trace: emulator rows, estimates and faults from the controller's cycles."""
    emu = read_table(emulator_csv)
    n = len(emu["t_s"])
    out = np.zeros((n, len(COLUMNS)))
    for i, name in enumerate(COLUMNS):
        out[:, i] = emu[name]
    if controller_csv is not None and Path(controller_csv).exists():
        ctrl = read_table(controller_csv)
        if len(ctrl["mono_s"]) and n:
            idx = np.searchsorted(ctrl["mono_s"], emu["mono_s"], side="left")
            idx = np.clip(idx, 0, len(ctrl["mono_s"]) - 1)
            for name in ("est_pitch_rad", "est_speed_m_s", "est_yaw_rad", "fault"):
                out[:, COLUMNS.index(name)] = ctrl[name][idx]
    return Trace.from_array(out)


def fault_names(trace: Trace) -> list[str]:
    """Names of every fault bit seen in the trace (informational SATURATED left out)."""
    seen = 0
    for value in trace["fault"]:
        if math.isfinite(value):
            seen |= int(value)
    return [
        name for bit, name in sorted(FAULT_BITS.items())
        if seen & bit and bit != signals.FAULT_SATURATED
    ]

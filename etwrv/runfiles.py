"""Files of a two-process run: the scenario document for the emulator, and the joined trace.

* :func:`scenario_document` turns a validated :class:`etwrv.scenario.Scenario` back into the
  TOML schema (as a JSON-able dict) that ``plant_emulator.scenario_io`` reads, so derived
  scenarios (``with_plant(...)``) run in the emulator too.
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
from typing import Any

import numpy as np

from etwrv.scenario import Profile, Scenario
from etwrv.trace import COLUMNS, Trace
from firmware_py import signals

FAULT_BITS: dict[int, str] = {
    value: name[len("FAULT_"):].lower()
    for name, value in vars(signals).items()
    if name.startswith("FAULT_") and name != "FAULT_NONE" and isinstance(value, int)
}


def _profile_doc(p: Profile) -> dict[str, Any]:
    if p.kind == "constant":
        return {"kind": "constant", "value": p.value}
    if p.kind == "square":
        return {"kind": "square", "low": p.low, "high": p.high, "period_s": p.period_s,
                "duty": p.duty, "start_high": p.start_high}
    return {"kind": "steps", "value": p.value, "times_s": list(p.times_s),
            "values": list(p.values)}


def _plain(value: Any) -> Any:
    return list(value) if isinstance(value, tuple) else value


def scenario_document(s: Scenario) -> dict[str, Any]:
    """The scenario in the TOML schema of etwrv/scenario.py, as a JSON-able dict."""
    return {
        "name": s.name,
        "description": s.description,
        "duration_s": s.duration_s,
        "seed": s.seed,
        "control_rate_hz": s.control_rate_hz,
        "plant": {k: _plain(v) for k, v in s.plant},
        "initial": {
            "speed_m_s": s.initial.speed_m_s,
            "pitch_deg": math.degrees(s.initial.pitch_rad),
            "pitch_rate_deg_s": math.degrees(s.initial.pitch_rate_rad_s),
            "yaw_rate_deg_s": math.degrees(s.initial.yaw_rate_rad_s),
        },
        "speed_cmd": _profile_doc(s.speed_cmd),
        "yaw_ref": _profile_doc(s.yaw_ref),
        "disturbance": {"f2": s.disturbance.f2, "f4": s.disturbance.f4,
                        "f6": s.disturbance.f6, "start_s": s.disturbance.start_s},
        "sensors": {
            "noise": s.sensors.noise,
            "imu": {k: _plain(v) for k, v in s.sensors.imu},
            "drive": {k: _plain(v) for k, v in s.sensors.drive},
        },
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

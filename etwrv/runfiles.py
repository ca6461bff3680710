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


# ---------------------------------------------------------------------- run folders
# A run writes into a fresh hidden folder beside its target and renames it into place when it
# is over; a previous run in the target is kept as NAME.prev (one generation: an older .prev is
# removed). See docs/processes.md, "Run folders".
PREVIOUS_SUFFIX = ".prev"
# Files a run writes; a log name given by the user must not replace one of them.
RUN_FILES = frozenset({
    "metrics.json", "trace.csv", "plot.png", "scenario.json", "commands.txt",
    "controller.log", "emulator.log", "controller_stats.json", "controller_trace.csv",
    "controller_config.json", "emulator.json", "emulator_trace.csv", "compare.json",
    "compare.png",
})


def check_run_folder(out: str | Path) -> Path:
    """The run folder ``out``, refused (ValueError, the message says why) when it is empty, the
    current folder or one above it, a file, or an existing folder that holds no earlier run."""
    text = str(out)
    if not text.strip():
        raise ValueError("--out must name a folder (got an empty string); e.g. --out runs/fig3")
    path = Path(text)
    resolved = path.resolve()
    if resolved == Path.cwd().resolve() or resolved in Path.cwd().resolve().parents:
        raise ValueError(f"--out {text}: the current folder or one above it cannot be a run "
                         "folder (it is replaced as a whole); name a subfolder, e.g. runs/NAME")
    if path.exists() and not path.is_dir():
        raise ValueError(f"--out {text}: is a file; name a folder")
    if path.is_dir():
        entries = {p.name for p in path.iterdir()}
        if entries and not entries & {"metrics.json", "scenario.json", "commands.txt",
                                      "compare.json"}:
            raise ValueError(f"--out {text}: exists and holds no earlier run (no metrics.json); "
                             "a run folder is replaced as a whole: choose a new or empty folder")
    return path


def check_log_name(name: str, option: str = "--bus-log") -> str:
    """A file name inside the run folder: no directory part, not one of the run's own files."""
    if not name or name in (".", "..") or Path(name).name != name or "/" in name or "\\" in name:
        raise ValueError(f"{option} {name!r}: must be a file name inside the run folder "
                         "(no directory, no '..', not absolute), e.g. bus.asc")
    if name in RUN_FILES:
        raise ValueError(f"{option} {name}: is one of the run's own files; choose another "
                         "name, e.g. bus.log")
    return name


def staging_folder(target: Path) -> Path:
    """A fresh, empty folder beside ``target`` to write the run into."""
    import tempfile

    target.parent.mkdir(parents=True, exist_ok=True)
    return Path(tempfile.mkdtemp(prefix=f".{target.name}.partial-", dir=target.parent))


def commit_run_folder(staging: Path, target: Path) -> Path | None:
    """Rename ``staging`` into place as ``target``; return where the previous run went (its
    NAME.prev), or None when there was none (an empty target folder is simply replaced)."""
    import shutil

    previous: Path | None = None
    if target.is_dir():
        if any(target.iterdir()):
            previous = target.with_name(target.name + PREVIOUS_SUFFIX)
            if previous.exists():
                shutil.rmtree(previous)
            target.rename(previous)
        else:
            target.rmdir()
    staging.rename(target)
    return previous


def discard_run_folder(staging: Path) -> None:
    """Remove a staging folder of a run that did not start (nothing in it describes a run)."""
    import shutil

    shutil.rmtree(staging, ignore_errors=True)

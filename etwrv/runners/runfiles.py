"""Files of a two-process run: the joined trace and the fault names seen in it.

(The scenario the emulator reads is ``Scenario.to_document()`` written as scenario.json.)

* :func:`join_traces` merges the emulator's trace (plant truth, commands, commanded torques, one
  row per sample, ``mono_s`` = ``time.monotonic()`` when the sample was published) with the
  controller's (estimates, fault bits, one row per cycle, ``mono_s`` at the cycle) into a
  :class:`etwrv.analysis.trace.Trace`: each sample row takes the first controller cycle at or
  after its publication, the one that used it. Both clocks are the host's CLOCK_MONOTONIC.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from etwrv.analysis.trace import COLUMNS, Trace
from firmware_py import signals

FAULT_BITS: dict[int, str] = signals.fault_names()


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

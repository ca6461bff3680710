"""Console output of the etwrv commands: results to stdout, surviving a closed pipe, and the
short human summary a run ends with (the full metrics are in metrics.json and ``--json``)."""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any, TextIO

from etwrv.analysis.metrics import outcome

_closed: set[int] = set()


def say(*lines: str, file: TextIO | None = None) -> None:
    """Print lines; a reader that went away (``etwrv run fig3 | head``) ends the output, not
    the command: the run's files and exit status stay what they are."""
    stream = sys.stdout if file is None else file
    if id(stream) in _closed:
        return
    try:
        for line in lines:
            print(line, file=stream)
        stream.flush()
    except BrokenPipeError:
        _closed.add(id(stream))
        try:  # later writes (and the interpreter's final flush) go nowhere, silently
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, stream.fileno())
            os.close(devnull)
        except (OSError, ValueError):
            pass


def _fmt(value: Any, unit: str = "", digits: int = 4) -> str:
    if value is None:
        return "n/a"
    if isinstance(value, float):
        return f"{value:.{digits}g}{unit}"
    return f"{value}{unit}"


def summary_lines(metrics: dict[str, Any], out_dir: Path, files: list[str],
                  previous: Path | None, backend: str) -> list[str]:
    """A few lines: what ran, balanced or why not, the key metrics, where the files are."""
    code, why = outcome(metrics)
    head = (f"{metrics.get('scenario')} · {metrics.get('controller')} · {metrics.get('mode')}"
            f" · {backend} backend: ")
    head += "balanced" if code == 0 else ("INTERRUPTED" if code == 130 else "FAILED") + f" — {why}"
    lines = [head]
    lines.append(
        f"  max |pitch| {_fmt(metrics.get('max_abs_pitch_deg'), ' deg')}, speed RMS error "
        f"{_fmt(metrics.get('speed_rms_err_m_s'), ' m/s')}, speed settle "
        f"{_fmt(metrics.get('speed_settle_s_max'), ' s')}, yaw settle "
        f"{_fmt(metrics.get('yaw_settle_s'), ' s')}, max torque "
        f"{_fmt(metrics.get('max_abs_torque_nm'), ' N·m')}, faults "
        f"{', '.join(metrics.get('faults') or []) or 'none'}"
    )
    processes = metrics.get("processes") or {}
    bus = metrics.get("bus") or {}
    wall = processes.get("wall_s", metrics.get("_wall_time_s"))
    extra = []
    if wall is not None:
        extra.append(f"wall {_fmt(wall, ' s')}")
    if processes.get("sim_per_wall") is not None:
        extra.append(f"{_fmt(processes['sim_per_wall'], 'x', 3)} real time")
    if bus.get("bus_load_1m") is not None:
        extra.append(f"bus load {100.0 * float(bus['bus_load_1m']):.1f} % of 1 Mbit/s")
    if extra:
        lines.append("  " + ", ".join(extra))
    where = f"wrote {out_dir}/: " + ", ".join(files)
    if previous is not None:
        where += f"; the previous run is now {previous}"
    lines.append(where)
    return lines

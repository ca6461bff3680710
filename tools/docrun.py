"""Run a measuring command and keep what its figures belong to: the dates, the commit, the
machine and the load average while it ran (the machine may be shared). Used by
tools/bench_doc.py and tools/results_table.py, which commit the result under docs/data/."""

from __future__ import annotations

import os
import platform
import statistics
import subprocess
import threading
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
LOAD_EVERY_S = 5.0
SOURCES = ("firmware_py", "plant_emulator", "etwrv", "etwrv_can", "dbc", "pyproject.toml",
           "setup.py")


def loadavg() -> tuple[float, float, float] | None:
    """/proc/loadavg's 1, 5 and 15 minute averages (None where there is none)."""
    try:
        parts = Path("/proc/loadavg").read_text(encoding="ascii").split()
        return float(parts[0]), float(parts[1]), float(parts[2])
    except (OSError, ValueError, IndexError):
        return None


def _cpuinfo() -> str:
    try:
        return Path("/proc/cpuinfo").read_text(encoding="utf-8")
    except OSError:
        return ""


def machine() -> dict[str, Any]:
    """What the figures belong to besides the code: the CPU, its count, the interpreter."""
    info = _cpuinfo()
    cpu = next((line.split(":", 1)[1].strip() for line in info.splitlines()
                if line.startswith("model name")), platform.processor() or "unknown")
    return {"nproc": os.cpu_count(), "cpu": cpu,
            "hypervisor": (" hypervisor" in info) if info else None,
            "python": platform.python_version(), "implementation": platform.python_implementation(),
            "kernel": platform.release()}


def git(*args: str) -> str:
    proc = subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, check=False)
    return proc.stdout.strip() if proc.returncode == 0 else ""


def utc_now() -> str:
    return datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def load_summary(samples: Sequence[tuple[float, float, float]]) -> dict[str, Any]:
    ones = [s[0] for s in samples]
    return {"every_s": LOAD_EVERY_S, "samples": len(ones),
            "loadavg_1m": ({"min": min(ones), "median": statistics.median(ones),
                            "max": max(ones)} if ones else None)}


def run_recorded(argv: Sequence[str], shown: str, cwd: Path = ROOT
                 ) -> tuple[subprocess.CompletedProcess[str], dict[str, Any]]:
    """Run argv (text captured) while sampling the load; return it and the record's header
    (``shown`` is the command as a user types it)."""
    samples: list[tuple[float, float, float]] = []
    done = threading.Event()

    def sample() -> None:
        while not done.is_set():
            value = loadavg()
            if value is not None:
                samples.append(value)
            done.wait(LOAD_EVERY_S)

    start, load_start = utc_now(), loadavg()
    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    try:
        proc = subprocess.run(list(argv), cwd=cwd, capture_output=True, text=True, check=False)
    finally:
        done.set()
        sampler.join()
    header = {
        "command": shown,
        "date_start": start, "date_end": utc_now(),
        "commit": git("rev-parse", "HEAD"),
        "commit_subject": git("log", "-1", "--format=%s")[:120],
        # Uncommitted changes to what runs (not to the docs being written meanwhile).
        "dirty": bool(git("status", "--porcelain", "--untracked-files=no", "--", *SOURCES)),
        "machine": machine(),
        "load": {"loadavg_start": load_start, "loadavg_end": loadavg(),
                 **load_summary(samples)},
    }
    return proc, header


def stamp(date_utc: str) -> str:
    """A file-name form of a UTC date: 2026-12-17T00:53:37Z -> 2026-12-17T005337Z."""
    return date_utc.replace(":", "")

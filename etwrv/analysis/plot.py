"""Plots of runs (matplotlib, Agg backend): one run like the paper's Fig. 3/4, or a comparison.

matplotlib is the optional ``plot`` extra (``pip install 'etwrv[plot]'``): without it both
functions write nothing and return False, and the callers say so; metrics and traces do not
need it.

Read at a glance: the title names scenario, controller, mode and backend; the pitch panel has
the ±10° target band, the torque panel the ±50 N·m drive limit; yaw (in degrees) sits beside
pitch; left and right torque differ in colour and line style. After a fall (|pitch| beyond the
fall limit) the axes keep the range of the run before it, the fall is marked, and what goes
beyond is clipped (said in the panel). The comparison draws one column per controller (small
multiples with shared axes), so a noisy controller hides no other.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from etwrv.analysis.trace import Trace
from firmware_py.control.config import ControlConfig

PLOT_MISSING = "plot skipped: matplotlib is not installed (pip install 'etwrv[plot]')"
PITCH_TARGET_DEG = 10.0  # the pitch band of the paper's targets (docs/control.md)
TORQUE_LIMIT_NM = ControlConfig().torque_limit_nm
FALL_LIMIT_DEG = math.degrees(ControlConfig().fall_limit_rad)
LIMIT_STYLE: dict[str, Any] = {"color": "tab:red", "ls": ":", "lw": 1.0}


def plotting_available() -> bool:
    """True when matplotlib can be imported."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return False
    return True


def run_title(scenario: str, controller: str, mode: str, backend: str = "float") -> str:
    """The title of a run's plot: what ran, where, with which arithmetic."""
    return f"{scenario} · {controller} · {mode} · {backend} backend"


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def fall_index(trace: Trace) -> int | None:
    """Index of the first row with |pitch| at or beyond the fall limit (or not finite)."""
    pitch_deg = np.degrees(trace["pitch_rad"])
    bad = np.nonzero(~np.isfinite(pitch_deg) | (np.abs(pitch_deg) >= FALL_LIMIT_DEG))[0]
    return int(bad[0]) if bad.size else None


def _limits(values: list[np.ndarray], floor: float, margin: float = 0.12) -> tuple[float, float]:
    """A y range holding every finite value given (at least ±floor), with a margin."""
    finite = [v[np.isfinite(v)] for v in values]
    data = np.concatenate([f for f in finite if f.size] or [np.zeros(1)])
    low, high = min(float(data.min()), -floor), max(float(data.max()), floor)
    pad = margin * (high - low)
    return low - pad, high + pad


def _panels(trace: Trace, axes: dict[str, Any], compact: bool = False) -> None:
    """Draw one run into the axes speed, pitch, yaw, torque (limits, fall marked and clipped)."""
    t = trace["t_s"]
    fall = fall_index(trace)
    before = slice(0, fall if fall is not None and fall > 0 else len(t))
    pitch_deg = np.degrees(trace["pitch_rad"])
    ax = axes["speed"]
    ax.plot(t, trace["speed_cmd_m_s"], "k--", lw=1, label="command v*")
    if not compact:  # the estimate under the plant's truth, which stays visible on top
        ax.plot(t, trace["est_speed_m_s"], color="tab:orange", lw=0.8, alpha=0.7,
                label="v (estimate)")
    ax.plot(t, trace["speed_m_s"], color="tab:blue", lw=1.2, label="v (plant)", zorder=3)
    ax.set_ylim(*_limits([trace["speed_cmd_m_s"][before], trace["speed_m_s"][before]], 0.1))
    ax = axes["pitch"]
    if not compact:
        ax.plot(t, np.degrees(trace["est_pitch_rad"]), color="tab:orange", lw=0.8, alpha=0.7,
                label="θ_p (estimate)")
    ax.plot(t, pitch_deg, color="tab:blue", lw=1.2, label="θ_p (plant)", zorder=3)
    for sign in (1.0, -1.0):
        ax.axhline(sign * PITCH_TARGET_DEG, **LIMIT_STYLE,
                   label=f"±{PITCH_TARGET_DEG:g}° target" if sign > 0 else None)
    ax.set_ylim(*_limits([pitch_deg[before]], PITCH_TARGET_DEG * 1.1))
    ax = axes["yaw"]
    ax.plot(t, np.degrees(trace["yaw_ref_rad"]), "k--", lw=1, label="θ_y,ref")
    ax.plot(t, np.degrees(trace["yaw_rad"]), color="tab:green", label="θ_y (plant)")
    ax.set_ylim(*_limits([np.degrees(trace["yaw_rad"][before]),
                          np.degrees(trace["yaw_ref_rad"][before])], 1.0))
    ax = axes["torque"]
    ax.plot(t, trace["torque_left_nm"], color="tab:blue", lw=0.8, label="C_L (left)")
    ax.plot(t, trace["torque_right_nm"], color="tab:orange", lw=0.8, ls="--", alpha=0.6,
            label="C_R (right, dashed)")
    for sign in (1.0, -1.0):
        ax.axhline(sign * TORQUE_LIMIT_NM, **LIMIT_STYLE,
                   label=f"±{TORQUE_LIMIT_NM:g} N·m limit" if sign > 0 else None)
    ax.set_ylim(-1.15 * TORQUE_LIMIT_NM, 1.15 * TORQUE_LIMIT_NM)
    if fall is not None:
        t_fall = float(t[fall])
        for name, ax in axes.items():
            ax.axvspan(t_fall, float(t[-1]), color="tab:red", alpha=0.08)
            ax.axvline(t_fall, color="tab:red", lw=1.2)
            if name == "pitch":
                late = t_fall > 0.5 * (float(t[0]) + float(t[-1]))
                ax.text(t_fall, ax.get_ylim()[0], f" fell at {t_fall:.2f} s (axes clipped) ",
                        color="tab:red", va="bottom", ha="right" if late else "left",
                        fontsize=8)


def plot_run(trace: Trace, path: str | Path, title: str = "") -> bool:
    """Speed with its command, pitch beside yaw (degrees), both wheel torques against time.

    Returns False (and writes nothing) when matplotlib is not installed.
    """
    if not plotting_available():
        return False
    plt = _pyplot()
    fig = plt.figure(figsize=(10, 9))
    grid = fig.add_gridspec(3, 2, height_ratios=(1.0, 1.0, 1.0))
    speed = fig.add_subplot(grid[0, :])
    axes = {
        "speed": speed,
        "pitch": fig.add_subplot(grid[1, 0], sharex=speed),
        "yaw": fig.add_subplot(grid[1, 1], sharex=speed),
        "torque": fig.add_subplot(grid[2, :], sharex=speed),
    }
    _panels(trace, axes)
    for name, label in (("speed", "speed [m/s]"), ("pitch", "pitch [deg]"),
                        ("yaw", "yaw [deg]"), ("torque", "wheel torque [N·m]")):
        axes[name].set_ylabel(label)
        axes[name].grid(True, alpha=0.3)
        axes[name].legend(loc="upper right", fontsize=7)
    for name in ("pitch", "yaw", "torque"):
        axes[name].set_xlabel("time [s]")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def plot_overlay(traces: Mapping[str, Trace], path: str | Path, title: str = "") -> bool:
    """Small multiples: one column per run (e.g. per controller), the rows of :func:`plot_run`,
    each row on shared axes so the columns compare directly.

    Returns False (and writes nothing) when matplotlib is not installed.
    """
    if not plotting_available() or not traces:
        return False
    plt = _pyplot()
    rows = (("speed", "speed [m/s]"), ("pitch", "pitch [deg]"), ("yaw", "yaw [deg]"),
            ("torque", "wheel torque [N·m]"))
    n = len(traces)
    fig, grid = plt.subplots(len(rows), n, figsize=(4.2 * n + 1.0, 10), sharex=True,
                             sharey="row", squeeze=False)
    for col, (label, trace) in enumerate(traces.items()):
        axes = {name: grid[r][col] for r, (name, _) in enumerate(rows)}
        _panels(trace, axes, compact=True)
        grid[0][col].set_title(label)
        grid[-1][col].set_xlabel("time [s]")
        for r, (_name, ylabel) in enumerate(rows):
            grid[r][col].grid(True, alpha=0.3)
            if col == 0:
                grid[r][col].set_ylabel(ylabel)
    # Shared rows: the widest range any column asked for.
    for r in range(len(rows)):
        lows, highs = zip(*(grid[r][c].get_ylim() for c in range(n)), strict=True)
        grid[r][0].set_ylim(min(lows), max(highs))
    for r in range(len(rows)):
        grid[r][-1].legend(loc="upper right", fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return True

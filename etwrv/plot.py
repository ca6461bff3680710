"""Plots of runs (matplotlib, Agg backend): one run like the paper's Fig. 3/4, or an overlay.

matplotlib is the optional ``plot`` extra (``pip install 'etwrv[plot]'``): without it both
functions write nothing and return False, and the callers say so; metrics and traces do not
need it.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from etwrv.trace import Trace

PLOT_MISSING = "plot skipped: matplotlib is not installed (pip install 'etwrv[plot]')"


def plotting_available() -> bool:
    """True when matplotlib can be imported."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return False
    return True


def _axes(title: str):  # type: ignore[no-untyped-def]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    fig.suptitle(title)
    axes[0].set_ylabel("speed [m/s]")
    axes[1].set_ylabel("pitch [deg]")
    axes[2].set_ylabel("yaw error [rad]")
    axes[3].set_ylabel("wheel torque [N·m]")
    axes[3].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    return fig, axes, plt


def plot_run(trace: Trace, path: str | Path, title: str = "") -> bool:
    """Speed with its command, pitch, yaw error, both wheel torques against time.

    Returns False (and writes nothing) when matplotlib is not installed.
    """
    if not plotting_available():
        return False
    fig, axes, plt = _axes(title)
    t = trace["t_s"]
    axes[0].plot(t, trace["speed_cmd_m_s"], "k--", lw=1, label="command v*")
    axes[0].plot(t, trace["speed_m_s"], label="v (plant)")
    axes[0].plot(t, trace["est_speed_m_s"], lw=0.8, alpha=0.7, label="v (estimate)")
    axes[1].plot(t, np.degrees(trace["pitch_rad"]), label="θ_p (plant)")
    axes[1].plot(t, np.degrees(trace["est_pitch_rad"]), lw=0.8, alpha=0.7, label="θ_p (estimate)")
    axes[2].plot(t, trace["yaw_err_rad"], label="θ_y − θ_y,ref")
    axes[3].plot(t, trace["torque_left_nm"], lw=0.8, label="C_L")
    axes[3].plot(t, trace["torque_right_nm"], lw=0.8, label="C_R")
    for ax in axes:
        ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def plot_overlay(traces: Mapping[str, Trace], path: str | Path, title: str = "") -> bool:
    """The same four panels with one line per run (e.g. per controller).

    Returns False (and writes nothing) when matplotlib is not installed.
    """
    if not plotting_available():
        return False
    fig, axes, plt = _axes(title)
    first = True
    for label, trace in traces.items():
        t = trace["t_s"]
        if first:
            axes[0].plot(t, trace["speed_cmd_m_s"], "k--", lw=1, label="command v*")
            first = False
        axes[0].plot(t, trace["speed_m_s"], label=label)
        axes[1].plot(t, np.degrees(trace["pitch_rad"]), label=label)
        axes[2].plot(t, trace["yaw_err_rad"], label=label)
        axes[3].plot(t, 0.5 * (trace["torque_left_nm"] + trace["torque_right_nm"]), lw=0.8,
                     label=f"{label} (C_L+C_R)/2")
    for ax in axes:
        ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True

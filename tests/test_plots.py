"""Plots read at a glance: title with backend and mode, limit lines, yaw in degrees beside
pitch, axes that stay readable after a fall (marked), left/right torque distinguishable, one
column per controller in the comparison."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from etwrv.analysis.plot import (
    FALL_LIMIT_DEG,
    PITCH_TARGET_DEG,
    TORQUE_LIMIT_NM,
    _panels,
    fall_index,
    plot_overlay,
    plot_run,
    run_title,
)
from etwrv.analysis.trace import COLUMNS, Trace

pytest.importorskip("matplotlib", reason="the plots need the plot extra (matplotlib)")


def _trace(fall_at_s: float | None = None, n: int = 1000, dt_s: float = 0.002) -> Trace:
    """A balanced run (speed 0..0.8 m/s, small pitch), optionally falling at ``fall_at_s`` and
    then swinging ±7 m/s and beyond 80° as a fallen vehicle's wheels do."""
    data = np.zeros((n, len(COLUMNS)))
    t = np.arange(n) * dt_s
    col = {name: i for i, name in enumerate(COLUMNS)}
    data[:, col["t_s"]] = t
    data[:, col["speed_cmd_m_s"]] = 0.8
    data[:, col["speed_m_s"]] = 0.8 * (1 - np.exp(-t))
    data[:, col["pitch_rad"]] = np.radians(-5.0) * np.sin(t)
    data[:, col["yaw_rad"]] = 0.01 * t
    data[:, col["torque_left_nm"]] = 10.0
    data[:, col["torque_right_nm"]] = -10.0
    if fall_at_s is not None:
        after = t >= fall_at_s
        data[after, col["pitch_rad"]] = np.radians(80.0)
        data[after, col["speed_m_s"]] = 7.0 * np.sin(40 * t[after])
    return Trace.from_array(data)


def _axes() -> tuple[Any, dict[str, Any]]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, grid = plt.subplots(4, 1)
    return fig, dict(zip(("speed", "pitch", "yaw", "torque"), grid, strict=True))


def test_title_names_mode_and_backend() -> None:
    assert run_title("fig3", "fwnn", "lockstep", "fixed") != run_title("fig3", "fwnn",
                                                                        "lockstep", "float")
    assert "fixed backend" in run_title("fig3", "fwnn", "lockstep", "fixed")


def test_limit_lines_and_distinguishable_torques() -> None:
    import matplotlib.pyplot as plt

    fig, axes = _axes()
    _panels(_trace(), axes)
    levels = {round(float(line.get_ydata()[0]), 6) for line in axes["pitch"].get_lines()
              if line.get_label().startswith("±") or line.get_linestyle() == ":"}
    assert {PITCH_TARGET_DEG, -PITCH_TARGET_DEG} <= levels
    torque_levels = {round(float(line.get_ydata()[0]), 6) for line in axes["torque"].get_lines()
                     if line.get_linestyle() == ":"}
    assert {TORQUE_LIMIT_NM, -TORQUE_LIMIT_NM} <= torque_levels
    left, right = axes["torque"].get_lines()[:2]
    assert (left.get_color(), left.get_linestyle()) != (right.get_color(), right.get_linestyle())
    # Yaw in degrees: 0.01 rad/s over 2 s is 1.15 deg at the end.
    yaw = next(line for line in axes["yaw"].get_lines() if "plant" in line.get_label())
    assert float(yaw.get_ydata()[-1]) == pytest.approx(np.degrees(0.01 * 1.998), rel=1e-6)
    plt.close(fig)


def test_after_a_fall_the_axes_keep_the_run_and_the_fall_is_marked() -> None:
    import matplotlib.pyplot as plt

    trace = _trace(fall_at_s=1.5)
    index = fall_index(trace)
    assert index is not None and trace["t_s"][index] == pytest.approx(1.5)
    assert fall_index(_trace()) is None
    fig, axes = _axes()
    _panels(trace, axes)
    low, high = axes["speed"].get_ylim()
    assert high < 1.5 and low > -0.5  # the ±7 m/s swing is clipped, the run stays readable
    assert axes["pitch"].get_ylim()[1] < FALL_LIMIT_DEG
    assert any("fell at 1.50 s" in text.get_text() for text in axes["pitch"].texts)
    plt.close(fig)


def test_run_and_comparison_files(tmp_path: Path) -> None:
    assert plot_run(_trace(fall_at_s=1.0), tmp_path / "run.png", title="t")
    runs = {"fwnn": _trace(), "fbfn": _trace(), "lqr": _trace(fall_at_s=1.2)}
    assert plot_overlay(runs, tmp_path / "compare.png", title="t")
    assert (tmp_path / "run.png").stat().st_size > 10_000
    assert (tmp_path / "compare.png").stat().st_size > 10_000

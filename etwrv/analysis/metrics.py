"""Scenario metrics from a trace (the same definitions for every mode and controller).

Keys (all present, None where not applicable):

- balanced: |pitch| never beyond the fall limit (default 30°) and the run reached its duration;
- duration_s: time of the last row; cycles: number of rows (control cycles);
- max_abs_pitch_deg, final_abs_pitch_deg;
- speed_settle_s_max: worst time after a speed-command step (including t = 0 when the command
  differs from the initial speed) until |v − v*| stays ≤ 0.04 m/s up to the next step; a step that
  never settles counts its whole window (so the figure is a lower bound and fails any target
  shorter than the window); None without steps;
- speed_rms_err_m_s: RMS of v − v* over the last second of each constant-command segment (the
  last second of each half-period for a square wave);
- yaw_settle_s: time from the start until |yaw error| stays ≤ 0.02 rad (0.0 if it never left
  the band; the duration if it is outside the band at the end);
- max_abs_torque_nm: largest commanded wheel torque; deadline_misses; faults (names);
- interrupted: the run was stopped by a signal (Ctrl-C) before its end; the other keys then
  describe what was complete.

:func:`exit_code` turns metrics into the exit status of ``etwrv run`` and of the compose
``report`` (one table: docs/processes.md), :func:`outcome` says why in words.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from etwrv.analysis.trace import Trace
from firmware_py import signals
from plant_emulator.scenario import Scenario

SPEED_BAND_M_S = 0.04
YAW_BAND_RAD = 0.02
FALL_LIMIT_DEG = 30.0

METRIC_KEYS: tuple[str, ...] = (
    "scenario",
    "mode",
    "controller",
    "balanced",
    "duration_s",
    "cycles",
    "max_abs_pitch_deg",
    "final_abs_pitch_deg",
    "speed_settle_s_max",
    "speed_rms_err_m_s",
    "yaw_settle_s",
    "max_abs_torque_nm",
    "deadline_misses",
    "faults",
    "interrupted",
)

# Exit statuses of a run (docs/processes.md, "Exit codes").
EXIT_OK = 0  # completed, balanced, no fault latched
EXIT_INCOMPLETE = 1  # a process failed or the run timed out (no metrics)
EXIT_BAD_ARGUMENTS = 2  # bad arguments, scenario file, or a bus that cannot be opened
EXIT_FELL_OR_FAULT = 3  # completed, but it fell or a fault latched (the controller's 3 too)
EXIT_INTERRUPTED = 130  # Ctrl-C / SIGINT (128 + 2); metrics.json has "interrupted": true

# Fault bits that mean something went wrong (FAULT_SATURATED is informational).
_FAULT_NAMES = {
    bit: name for bit, name in signals.fault_names().items() if bit != signals.FAULT_SATURATED
}


def settle_time_s(t_s: np.ndarray, err: np.ndarray, band: float, t0_s: float) -> float:
    """Time after t0_s until |err| stays within band to the end of the arrays."""
    outside = np.nonzero(np.abs(err) > band)[0]
    if outside.size == 0:
        return 0.0
    last = int(outside[-1])
    if last + 1 >= t_s.size:
        return float(t_s[-1] - t0_s) if t_s.size else 0.0
    return max(0.0, float(t_s[last + 1] - t0_s))


def _round(value: float | None, ndigits: int = 4) -> float | None:
    if value is None or not math.isfinite(value):
        return None
    return round(float(value), ndigits)


def compute_metrics(
    trace: Trace,
    scenario: Scenario,
    mode: str,
    controller: str,
    deadline_misses: int = 0,
    faults: Sequence[str] = (),
    fall_limit_deg: float = FALL_LIMIT_DEG,
) -> dict[str, Any]:
    """Metrics of one run (keys METRIC_KEYS, in that order)."""
    t = trace["t_s"]
    n = len(trace)
    fault_names = list(dict.fromkeys(faults))
    out: dict[str, Any] = dict.fromkeys(METRIC_KEYS)
    out.update(scenario=scenario.name, mode=mode, controller=controller, cycles=n,
               deadline_misses=int(deadline_misses), interrupted=False)
    if n == 0:
        out.update(balanced=False, duration_s=0.0, faults=[*fault_names, "empty_trace"])
        return out
    dt = 1.0 / scenario.control_rate_hz
    pitch_deg = np.degrees(trace["pitch_rad"])
    finite = bool(np.all(np.isfinite(trace.data)))
    max_pitch = float(np.max(np.abs(pitch_deg))) if finite else math.inf
    reached_end = float(t[-1]) >= scenario.duration_s - 1.5 * dt
    out["balanced"] = bool(finite and max_pitch < fall_limit_deg and reached_end)
    out["duration_s"] = _round(float(t[-1]) + dt, 3)
    out["max_abs_pitch_deg"] = _round(max_pitch, 3)
    out["final_abs_pitch_deg"] = _round(abs(float(pitch_deg[-1])), 3)

    v_err = trace["speed_m_s"] - trace["speed_cmd_m_s"]
    steps = [s for s in scenario.speed_step_times_s() if s < float(t[-1])]
    boundaries = [*steps, float(t[-1]) + dt]
    if steps:
        worst = 0.0
        for start, end in itertools.pairwise(boundaries):
            sel = (t >= start) & (t < end)
            worst = max(worst, settle_time_s(t[sel], v_err[sel], SPEED_BAND_M_S, start))
        out["speed_settle_s_max"] = _round(worst, 3)
    seg_starts = [0.0, *[s for s in steps if s > 0.0]]
    seg_ends = [*seg_starts[1:], float(t[-1]) + dt]
    mask = np.zeros(n, dtype=bool)
    for start, end in zip(seg_starts, seg_ends, strict=True):
        mask |= (t >= max(start, end - 1.0)) & (t < end)
    if np.any(mask):
        out["speed_rms_err_m_s"] = _round(float(np.sqrt(np.mean(v_err[mask] ** 2))), 5)
    out["yaw_settle_s"] = _round(settle_time_s(t, trace["yaw_err_rad"], YAW_BAND_RAD, 0.0), 3)
    torques = np.concatenate((trace["torque_left_nm"], trace["torque_right_nm"]))
    out["max_abs_torque_nm"] = _round(float(np.max(np.abs(torques))), 3)

    seen = 0
    for bits in trace["fault"]:
        if math.isfinite(bits):
            seen |= int(bits)
    for bit, name in sorted(_FAULT_NAMES.items()):
        if seen & bit and name not in fault_names:
            fault_names.append(name)
    if not reached_end and "stopped_early" not in fault_names:
        fault_names.append("stopped_early")
    out["faults"] = fault_names
    return out


def interrupted_metrics(scenario: Scenario, mode: str, controller: str, why: str
                        ) -> dict[str, Any]:
    """The metrics of a run interrupted before anything was complete."""
    out: dict[str, Any] = dict.fromkeys(METRIC_KEYS)
    out.update(scenario=scenario.name, mode=mode, controller=controller, balanced=False,
               cycles=0, faults=["stopped_early"], interrupted=True, note=why)
    return out


def _controller_exit(metrics: dict[str, Any]) -> int | None:
    processes = metrics.get("processes") or {}
    code = processes.get("controller_exit")
    if code is None:  # the compose report: the controller wrote its own status
        code = (processes.get("controller") or {}).get("exit_code")
    return None if code is None else int(code)


def outcome(metrics: dict[str, Any]) -> tuple[int, str]:
    """(exit status, one line saying why) of a run's metrics.

    130 when interrupted; 3 when it did not stay balanced, a fault latched (``faults``), or the
    controller process itself ended with a non-zero status (a fault it latched, e.g. after the
    emulator stopped); else 0.
    """
    if metrics.get("interrupted"):
        return EXIT_INTERRUPTED, "interrupted before the end (the metrics cover what was complete)"
    problems: list[str] = []
    if not metrics.get("balanced"):
        problems.append(f"not balanced (max |pitch| {metrics.get('max_abs_pitch_deg')} deg)")
    if metrics.get("faults"):
        problems.append("faults: " + ", ".join(map(str, metrics["faults"])))
    ctrl = _controller_exit(metrics)
    if ctrl not in (None, 0):
        problems.append(f"the controller exited {ctrl}")
    if problems:
        return EXIT_FELL_OR_FAULT, "; ".join(problems)
    return EXIT_OK, "balanced"


def exit_code(metrics: dict[str, Any]) -> int:
    """The exit status of a run with these metrics (see :func:`outcome`)."""
    return outcome(metrics)[0]

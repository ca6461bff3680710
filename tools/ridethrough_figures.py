#!/usr/bin/env python3
"""The figures of docs/safety.md's bus-level ride-through table, measured again.

    python tools/ridethrough_figures.py            # every row (about 1-2 min on 2 cores)
    python tools/ridethrough_figures.py imu-lost   # the rows whose name starts with that

Each row runs fig3 riding on the lockstep rig of the tests (tests/lockstep_rig.py: both apps
in one process, the emulator's fault injector, one controller cycle per SIM_SYNC;
deterministic) with the faults of the row, and prints one line: the states seen, max |pitch|
over the row's window, the saturated cycles (a wheel torque at |49.9| N·m or more), and where
the row is a stop, the time and distance from the onset to standstill (the plant's |speed|
first below ``SafetyConfig.standstill_speed_m_s``), the hold and the true speed while held.
The same cases are asserted, with bounds, by tests/test_ridethrough.py, tests/test_late_samples.py
and tests/test_tiltback.py; this script prints the figures the table quotes.
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from lockstep_rig import RunResult, run_lockstep  # the tests' rig, found by path

from firmware_py.safety import LifeState, SafetyConfig


@dataclass(frozen=True)
class Row:
    name: str
    faults: tuple[str, ...]
    duration_s: float
    window_s: tuple[float, float]  # max |pitch| over this window of scenario time
    onset_s: float = 0.0  # stops: time and distance counted from here
    rider_disable_at_s: float | None = None
    safety: SafetyConfig | None = None
    speed_high_m_s: float | None = None
    scenario: str = "fig3"
    accel_noise: float | None = None  # the wheel-rate observer's process noise (IMU lost)


def window_max_pitch_deg(run: RunResult, t0: float, t1: float) -> float:
    """max |pitch| in degrees over [t0, t1] of scenario time, ending where the torque was cut
    (SAFE/FAULT: after it the chassis tips onto its stop, which is no balancing figure)."""
    cut = np.nonzero((run.state == LifeState.SAFE) | (run.state == LifeState.FAULT))[0]
    if cut.size:
        t1 = min(t1, float(run.t_s[cut[0]]))
    w = (run.t_s >= t0) & (run.t_s <= t1)
    return float(np.degrees(np.max(np.abs(run.pitch_rad[w]))))


def saturated_cycles(run: RunResult) -> int:
    """Cycles in which either wheel torque is at the ±50 N·m limit (|torque| ≥ 49.9)."""
    return int(np.sum(np.abs(run.torque_nm).max(axis=1) >= 49.9))


def state_sequence(run: RunResult) -> str:
    """The life states in the order they were first entered, e.g. 'RUNNING > DEGRADED'."""
    seen: list[str] = []
    for s in run.state:
        name = LifeState(int(s)).name
        if not seen or seen[-1] != name:
            seen.append(name)
    return " > ".join(seen)


def stop_figures(run: RunResult, onset_s: float) -> str:
    """Time and distance from the onset until the plant's |speed| is first below the
    standstill threshold; when SAFE followed a hold, the hold and max |true speed| during it."""
    standstill = SafetyConfig().standstill_speed_m_s
    after = run.t_s >= onset_s
    idx = np.nonzero(after & (np.abs(run.speed_m_s) < standstill))[0]
    if idx.size == 0:
        return "no standstill"
    i = int(idx[0])
    moving = after & (run.t_s < run.t_s[i])
    dist = float(np.sum(run.speed_m_s[moving]) * (run.t_s[1] - run.t_s[0]))
    text = f"standstill {run.t_s[i] - onset_s:.2f} s after the onset, {dist:.2f} m"
    safe = np.nonzero(run.state == LifeState.SAFE)[0]
    if safe.size:
        t_safe = float(run.t_s[safe[0]])
        hold = run.ctrl.safety.hold_s
        text += f"; SAFE at {t_safe:.2f} s (cause 0x{run.ctrl.safety.cause:03x})"
        if run.ctrl.safety.cause != 0:
            held = (run.t_s >= t_safe - hold) & (run.t_s < t_safe)
            text += (f", hold {hold:.2f} s, max |true speed| held "
                     f"{float(np.max(np.abs(run.speed_m_s[held]))):.3f} m/s")
        else:
            text += f", true speed then {float(run.speed_m_s[safe[0]]):+.3f} m/s"
    return text


def _speed_at(run: RunResult, t_s: float) -> str:
    return f"{float(run.speed_m_s[np.searchsorted(run.t_s, t_s)]):.2f} m/s"


def _fault_torque_off(run: RunResult, onset_s: float) -> str:
    fault = np.nonzero(run.state == LifeState.FAULT)[0]
    if fault.size == 0:
        return "no FAULT"
    t = float(run.t_s[fault[0]])
    zero = bool(np.all(run.torque_nm[run.t_s > t] == 0.0))
    return f"FAULT {1000 * (t - onset_s):.0f} ms after the onset, torque 0 after: {zero}"


S = 1.5  # tests/test_ridethrough.py's onset (riding, accelerating towards 0.8 m/s)
W = (1.4, 2.5)
ROWS: tuple[Row, ...] = (
    Row("none", (), 2.6, W),
    Row("gap-imu-100ms", (f"gap:target=imu,start_s={S},duration_s=0.1",), 2.6, W),
    Row("gap-encoders-100ms", (f"gap:target=encoders,start_s={S},duration_s=0.1",), 2.6, W),
    Row("gap-sensors-100ms", (f"gap:target=sensors,start_s={S},duration_s=0.1",), 2.6, W),
    Row("gap-imu-200ms", (f"gap:target=imu,start_s={S},duration_s=0.2",), 2.6, W),
    Row("loss-imu-20pct", ("loss:target=imu,start_s=0.5,duration_s=2.0,magnitude=20,"
                           "per=sample,seed=4",), 2.6, W),
    Row("corrupt-imu-10", (f"corrupt:target=imu,start_s={S},magnitude=10",), 2.6, W),
    Row("freeze-imu-50ms", (f"freeze:target=imu,start_s={S},duration_s=0.05",), 2.6, W),
    Row("duplicate-all-1s", ("duplicate:target=all,start_s=1.0,duration_s=1.0",), 2.6, W),
    Row("jitter-sensors-3ms", ("jitter:target=sensors,start_s=1.0,duration_s=1.0,magnitude=3,"
                               "seed=2",), 2.6, W),
    Row("reorder-imu-3ms", ("reorder:target=imu,start_s=1.0,duration_s=1.0,magnitude=3,"
                            "seed=5",), 2.6, W),
    Row("spike-left-1", (f"spike:target=encoder_left,start_s={S},magnitude=1",), 2.6, W),
    Row("spike-encoders-10", (f"spike:target=encoders,start_s={S},magnitude=10",), 2.6, W),
    Row("nan-left-3", (f"nan:target=encoder_left,start_s={S},magnitude=3",), 2.6, W),
    Row("spoof-left", (f"spoof:target=heartbeat_left,start_s={S},magnitude=1",), 2.6, W),
    Row("gap-imu-500ms-at-1.5s", (f"gap:target=imu,start_s={S},duration_s=0.5",), 3.0,
        (S, 3.0), onset_s=S),
    Row("gap-imu-500ms-at-3s", ("gap:target=imu,start_s=3.0,duration_s=0.5",), 8.0,
        (3.0, 8.0), onset_s=3.0),
    Row("imu-lost-at-3s", ("gap:target=imu,start_s=3.0",), 14.0, (3.0, 14.0), onset_s=3.0,
        safety=SafetyConfig(degraded_hold_s=5.0)),
    Row("none-6s", (), 6.0, (3.0, 5.5)),
    *(Row(f"delay-imu-{d}ms", (f"delay:target=imu,start_s=3.0,duration_s=2.0,magnitude={d}",),
          6.0, (3.0, 5.5)) for d in (4, 20, 30, 34, 50, 100)),
    Row("encoders-lost-at-3s", ("gap:target=encoders,start_s=3.0",), 13.0, (3.0, 13.0),
        onset_s=3.0),
    Row("rider-disable-at-3s", (), 7.0, (3.0, 7.0), onset_s=3.0, rider_disable_at_s=3.0),
    Row("drive-error-left", (f"drive_error:target=axis_left,start_s={S}",), 2.0, (S, 2.0),
        onset_s=S),
    Row("tiltback-3m-s", (), 12.0, (0.0, 12.0), speed_high_m_s=3.0),
    Row("agreement-fig3", (), 16.0, (0.0, 16.0)),
    Row("agreement-fig4", (), 10.0, (0.0, 10.0), scenario="fig4"),
    Row("agreement-vel-0.5", ("spike:target=encoder_left,start_s=3.0,magnitude=1,value=0.5",),
        4.0, (3.0, 4.0)),
    *(Row(f"observer-noise-{q:g}", ("gap:target=imu,start_s=3.0",), 9.0, (3.0, 9.0),
          onset_s=3.0, accel_noise=q) for q in (0.005, 0.01, 0.05, 0.5, 10.0)),
)


def observer_poles_1_s(accel_noise: float = 0.005) -> tuple[float, ...]:
    """Continuous-time poles (ln z / dt, real parts, 1/s) of the IMU-lost wheel-rate observer's
    error dynamics F·(I − K·H) on the default configuration's nominal model at 500 Hz."""
    from firmware_py.control.config import ControlConfig
    from firmware_py.predictor import nominal_model, wheel_rate_kalman_gain

    c = ControlConfig()
    dt = 0.002
    a43, _b4, a23, _b2 = nominal_model(c)
    k = np.array(wheel_rate_kalman_gain(a43, a23, c.wheel_radius_m, dt, accel_noise))
    f = np.array([[1.0 + dt * dt * a43, dt, 0.0], [dt * a43, 1.0, 0.0], [dt * a23, 0.0, 1.0]])
    h = np.array([[0.0, -1.0, 1.0 / c.wheel_radius_m]])
    z = np.linalg.eigvals(f @ (np.eye(3) - np.outer(k, h)))
    return tuple(sorted((float(np.log(zi).real / dt) for zi in z), reverse=True))


def describe(row: Row, run: RunResult) -> str:
    """One line of figures for a row."""
    parts = [f"{row.name}: {state_sequence(run)}",
             f"max |pitch| {window_max_pitch_deg(run, *row.window_s):.2f} deg "
             f"({row.window_s[0]:g}-{row.window_s[1]:g} s)",
             f"saturated cycles {saturated_cycles(run)}"]
    extra: dict[str, Callable[[], str]] = {
        "drive": lambda: _fault_torque_off(run, row.onset_s),
        "tiltback": lambda: (f"tilt-back activations {run.ctrl.tiltback.activations}, "
                             f"max speed {float(run.speed_m_s.max()):.2f} m/s"),
        "agreement": lambda: ("agreement max |residual|/bound "
                              f"{run.ctrl.predictor.agreement.max_ratio:.2f}, "
                              f"drops {run.ctrl.predictor.agreement.counts()}"),
        "observer": lambda: "poles " + ", ".join(
            f"{p:.2f}" for p in observer_poles_1_s(row.accel_noise or 0.005)) + " 1/s",
        "rider": lambda: ("STOPPING at "
                          f"{float(run.t_s[np.argmax(run.state == LifeState.STOPPING)]):.2f} s"),
        "gap-imu-500ms": lambda: ("speed at the onset " + _speed_at(run, row.onset_s)),
        "delay": lambda: (f"aged {run.ctrl.imu.aged}, carried "
                          f"{run.ctrl.predictor.carried_samples}"),
    }
    for prefix, fn in extra.items():
        if row.name.startswith(prefix):
            parts.append(fn())
    if row.onset_s and not row.name.startswith("drive"):
        parts.append(stop_figures(run, row.onset_s))
    return "; ".join(parts)


def main(argv: list[str]) -> int:
    rows = [r for r in ROWS if not argv or any(r.name.startswith(a) for a in argv)]
    if not rows:
        print(f"ridethrough_figures: no row starts with {' or '.join(argv)}; rows: "
              + ", ".join(r.name for r in ROWS), file=sys.stderr)
        return 2
    import firmware_py.predictor as predictor

    gain = predictor.wheel_rate_kalman_gain
    for row in rows:
        if row.accel_noise is not None:  # SamplePredictor reads the module's name at build
            predictor.wheel_rate_kalman_gain = functools.partial(  # type: ignore[assignment]
                gain, accel_noise=row.accel_noise)
        try:
            run = run_lockstep(row.scenario, faults=row.faults, duration_s=row.duration_s,
                               rider_disable_at_s=row.rider_disable_at_s, safety=row.safety,
                               speed_high_m_s=row.speed_high_m_s)
        finally:
            predictor.wheel_rate_kalman_gain = gain
        print(describe(row, run), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

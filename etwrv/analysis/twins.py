"""The float control step and its Q-format twin on the same inputs (docs/fixed_point.md).

:func:`record_step_inputs` runs a scenario in process with the float step and records every
call it gets (the stand's ``observe`` and each cycle's ``update``); :func:`replay_twins` feeds
that record into a fresh float step and a fresh fixed step side by side and reports how far
apart they are, step by step on identical inputs (no closed-loop divergence). Used by
tests/test_fixed_step.py (the bounds) and tools/control_runs.py (the figures of the docs).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import etwrv.runners.inprocess as inprocess
from firmware_py.control.config import ControlConfig
from firmware_py.control.step import ControlStep
from firmware_py.fixed.step import FixedControlStep
from firmware_py.signals import MEASUREMENT_FIELDS, Commands, Measurements, TorqueOutput
from plant_emulator.scenario import Scenario

# (0 = observe / 1 = update, the measurement slots, speed command, yaw reference, dt)
StepCall = tuple[int, tuple[float, ...], float, float, float]


@dataclass(frozen=True)
class TwinTracking:
    """How far the fixed step is from the float step over a replayed record."""

    cycles: int  # update calls replayed
    max_torque_diff_nm: float  # largest |float - fixed| wheel torque of any cycle
    max_pitch_diff_rad: float  # largest |float - fixed| pitch estimate of any cycle
    fault_mismatches: int  # cycles whose fault bits differ


def record_step_inputs(scenario: Scenario, config: ControlConfig,
                       controller: str = "fwnn") -> list[StepCall]:
    """Every call the float step gets in an in-process run of ``scenario``."""
    log: list[StepCall] = []

    class Recorder:
        def __init__(self, cfg: ControlConfig, name: str, backend: str) -> None:
            self.inner = ControlStep(cfg, name)

        def __getattr__(self, attr: str) -> Any:
            return getattr(self.inner, attr)

        def observe(self, m: Measurements, dt: float) -> None:
            log.append((0, tuple(getattr(m, s) for s in MEASUREMENT_FIELDS), 0.0, 0.0, dt))
            self.inner.observe(m, dt)

        def update(self, m: Measurements, c: Commands, dt: float, out: TorqueOutput) -> None:
            log.append((1, tuple(getattr(m, s) for s in MEASUREMENT_FIELDS), c.speed_cmd_m_s,
                        c.yaw_ref_rad, dt))
            self.inner.update(m, c, dt, out)

    original = inprocess.make_control_step
    inprocess.make_control_step = Recorder  # type: ignore[assignment]
    try:
        inprocess.run_inprocess(scenario, controller, config=config)
    finally:
        inprocess.make_control_step = original
    return log


def replay_twins(log: list[StepCall], config: ControlConfig,
                 controller: str = "fwnn") -> TwinTracking:
    """Feed the record into a float and a fixed step side by side."""
    a, b = ControlStep(config, controller), FixedControlStep(config, controller)
    m, c, oa, ob = Measurements(), Commands(), TorqueOutput(), TorqueOutput()
    worst = worst_pitch = 0.0
    cycles = mismatches = 0
    for kind, values, speed, yaw, dt in log:
        for s, v in zip(MEASUREMENT_FIELDS, values, strict=True):
            setattr(m, s, v)
        if kind == 0:
            a.observe(m, dt)
            b.observe(m, dt)
            continue
        c.speed_cmd_m_s, c.yaw_ref_rad = speed, yaw
        a.update(m, c, dt, oa)
        b.update(m, c, dt, ob)
        cycles += 1
        mismatches += ob.fault != oa.fault
        worst = max(worst, abs(oa.torque_left_nm - ob.torque_left_nm),
                    abs(oa.torque_right_nm - ob.torque_right_nm))
        worst_pitch = max(worst_pitch, abs(a.pitch_rad - b.pitch_rad))
    return TwinTracking(cycles, worst, worst_pitch, mismatches)

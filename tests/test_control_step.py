"""ControlStep: finite, limited output for any finite input; NaN/inf → torque 0 + fault."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_py.control.config import ControlConfig
from firmware_py.control.step import ControlStep
from firmware_py.signals import (
    FAULT_FALL,
    FAULT_NONFINITE_INPUT,
    MEASUREMENT_FIELDS,
    Commands,
    Measurements,
    TorqueOutput,
)

FIELDS = MEASUREMENT_FIELDS
finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)


@pytest.mark.parametrize("controller", ["fwnn", "fbfn", "lqr"])
@settings(max_examples=60, deadline=None)
@given(values=st.lists(st.lists(finite, min_size=12, max_size=12), min_size=1, max_size=8),
       dt=st.floats(min_value=1e-4, max_value=0.1))
def test_output_finite_and_within_limits(controller: str, values: list[list[float]],
                                         dt: float) -> None:
    step = ControlStep(ControlConfig(), controller)
    meas, cmd, out = Measurements(), Commands(), TorqueOutput()
    for row in values:
        for name, value in zip(FIELDS, row, strict=False):
            setattr(meas, name, value)
        cmd.speed_cmd_m_s = row[10]
        cmd.yaw_ref_rad = row[11]
        step.update(meas, cmd, dt, out)
        assert math.isfinite(out.torque_left_nm) and math.isfinite(out.torque_right_nm)
        assert abs(out.torque_left_nm) <= 50.0 and abs(out.torque_right_nm) <= 50.0


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("field", [*FIELDS, "speed_cmd_m_s", "yaw_ref_rad", "dt"])
def test_nonfinite_input_gives_zero_torque_and_fault(bad: float, field: str) -> None:
    step = ControlStep(ControlConfig(), "fwnn")
    meas, cmd, out = Measurements(), Commands(), TorqueOutput()
    meas.accel_x_m_s2 = -1.0  # leaning: a healthy cycle gives non-zero torque
    step.update(meas, cmd, 0.002, out)
    assert out.torque_left_nm != 0.0
    dt = 0.002
    if field == "dt":
        dt = bad
    elif field in FIELDS:
        setattr(meas, field, bad)
    else:
        setattr(cmd, field, bad)
    step.update(meas, cmd, dt, out)
    assert out.torque_left_nm == 0.0 and out.torque_right_nm == 0.0
    assert out.fault & FAULT_NONFINITE_INPUT


def test_fall_latches_zero_torque_until_reset() -> None:
    step = ControlStep(ControlConfig(), "fwnn")
    meas, cmd, out = Measurements(), Commands(), TorqueOutput()
    meas.accel_x_m_s2 = -9.80665 * math.sin(math.radians(40))
    meas.accel_z_m_s2 = 9.80665 * math.cos(math.radians(40))
    step.update(meas, cmd, 0.002, out)
    assert out.fault & FAULT_FALL and out.torque_left_nm == 0.0
    meas.accel_x_m_s2, meas.accel_z_m_s2 = 0.0, 9.80665
    step.update(meas, cmd, 0.002, out)
    assert out.fault & FAULT_FALL
    step.reset()
    step.update(meas, cmd, 0.002, out)
    assert not out.fault & FAULT_FALL


def test_unknown_controller_and_bad_config_are_rejected() -> None:
    with pytest.raises(ValueError, match="controller"):
        ControlStep(ControlConfig(), "pid")
    with pytest.raises(ValueError, match=r"control\.k6_nm_s_rad"):
        ControlConfig.from_mapping({"k6_nm_s_rad": -1.0})
    with pytest.raises(ValueError, match=r"control\.nonsense"):
        ControlConfig.from_mapping({"nonsense": 1.0})
    with pytest.raises(ValueError, match=r"control\.lqr_yaw_gains"):
        ControlConfig.from_mapping({"lqr_yaw_gains": [1.0]})
    assert ControlConfig.from_mapping({"r2": 0.4}).r2 == 0.4


def test_update_allocates_nothing_per_cycle() -> None:
    import tracemalloc

    step = ControlStep(ControlConfig(), "fwnn")
    meas, cmd, out = Measurements(), Commands(), TorqueOutput()
    meas.accel_x_m_s2 = -0.2
    for _ in range(200):
        step.update(meas, cmd, 0.002, out)
    tracemalloc.start()
    before = tracemalloc.take_snapshot()
    for _ in range(2000):
        step.update(meas, cmd, 0.002, out)
    after = tracemalloc.take_snapshot()
    tracemalloc.stop()
    grown = sum(s.size_diff for s in after.compare_to(before, "filename")
                if "firmware_py" in str(s.traceback))
    assert grown < 1024


def test_feasible_reference_is_smooth_bounded_and_ends_at_the_command() -> None:
    """The speed reference (docs/control.md §4): the flat output p* reaches the command without
    overshoot, p̈* (the lean reference times k_a) never exceeds the acceleration limit, v* =
    p* − κ·ω*, and the reference stops moving; the fixed backend follows the same profile."""
    from firmware_py.fixed.qmath import FRAC24, to_float, to_q
    from firmware_py.fixed.step import FixedControlStep

    cfg = ControlConfig()
    step = ControlStep(cfg)
    fixed = FixedControlStep(cfg)
    dt = 0.002
    dt_q = to_q(dt, FRAC24)
    target_q = to_q(0.8, FRAC24)
    moving = True
    peak_lean = 0.0
    for k in range(3000):
        moving = step._shape_reference(0.8, dt)
        fixed._shape_reference(target_q, dt_q)
        assert step.flat_ref_m_s <= 0.8 + 1e-9
        assert step.flat_rate_ref_m_s2 <= cfg.accel_limit_m_s2 + 1e-9
        assert step.pitch_ref_rad == pytest.approx(
            step.flat_rate_ref_m_s2 / cfg.ref_accel_per_lean_m_s2_rad)
        assert step.speed_ref_m_s == pytest.approx(
            step.flat_ref_m_s - cfg.ref_flat_rate_gain_m_rad * step.pitch_rate_ref_rad_s)
        assert to_float(fixed.speed_ref, FRAC24) == pytest.approx(step.speed_ref_m_s, abs=1e-4)
        assert to_float(fixed.pitch_ref, FRAC24) == pytest.approx(step.pitch_ref_rad, abs=1e-5)
        peak_lean = max(peak_lean, step.pitch_ref_rad)
        if k == 100:
            assert moving
    assert not moving
    assert step.speed_ref_m_s == pytest.approx(0.8, abs=cfg.ref_settled_m_s)
    assert peak_lean > 0.9 * cfg.accel_limit_m_s2 / cfg.ref_accel_per_lean_m_s2_rad

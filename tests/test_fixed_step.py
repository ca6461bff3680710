"""The fixed-point control step: same interface and safety as the float one, and its torques
track the float backend's within the stated bounds (docs/fixed_point.md):

* step by step on the same input stream (the sensor stream of a float closed-loop run replayed
  into both backends): |C_fixed − C_float| ≤ OPEN_LOOP_BOUND_NM on every cycle, every wheel;
* in closed loop (each backend drives its own simulation of fig3/fig4): the per-cycle torque
  is sensor noise times a high gain (K6 ≈ 1000 N·m·s/rad), so two loops whose states differ by
  micro-radians differ by several N·m on single cycles. The bound is therefore stated on the
  torque the drive actually follows, averaged over 50 ms (25 cycles): RMS of the difference
  ≤ CLOSED_LOOP_AVG_RMS_BOUND_NM, worst window ≤ CLOSED_LOOP_AVG_MAX_BOUND_NM; and the
  per-cycle RMS difference is no more than CHAOS_FACTOR × that between the float loop and the
  float loop with the wheel radius changed by 1 ppm (the loop's own sensitivity). Metrics close,
  and every issue-4 target the float backend meets the fixed backend meets too.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import etwrv.runners.inprocess as inprocess
from etwrv.analysis.metrics import compute_metrics
from etwrv.analysis.twins import record_step_inputs, replay_twins
from etwrv.runners.controlconfig import default_control_config
from firmware_py.control.config import ControlConfig
from firmware_py.control.step import ControlStep
from firmware_py.fixed.select import make_control_step
from firmware_py.fixed.step import FixedControlStep
from firmware_py.signals import (
    FAULT_FALL,
    FAULT_NONFINITE_INPUT,
    MEASUREMENT_FIELDS,
    Commands,
    Measurements,
    TorqueOutput,
)
from plant_emulator.scenario import load_scenario

OPEN_LOOP_BOUND_NM = 0.05  # measured ≤ 0.02 N·m (fig3, fig4)
CLOSED_LOOP_AVG_RMS_BOUND_NM = 0.6  # measured ≈ 0.30–0.33 N·m
CLOSED_LOOP_AVG_MAX_BOUND_NM = 3.0  # measured ≈ 1.3–1.5 N·m
CHAOS_FACTOR = 1.5  # measured ≈ 1.0: fixed vs float ≈ float vs float with R + 1 ppm
AVG_CYCLES = 25
SLOTS = MEASUREMENT_FIELDS


def test_non_finite_input_gives_zero_torque_and_fault() -> None:
    step = FixedControlStep(ControlConfig(), "fwnn")
    meas, cmd, out = Measurements(), Commands(), TorqueOutput()
    for bad in (math.nan, math.inf, -math.inf):
        meas.gyro_y_rad_s = bad
        out.torque_left_nm = out.torque_right_nm = 7.0
        step.update(meas, cmd, 0.002, out)
        assert out.torque_left_nm == 0.0 and out.torque_right_nm == 0.0
        assert out.fault & FAULT_NONFINITE_INPUT
    meas.gyro_y_rad_s = 0.0
    for dt in (0.0, -0.002, math.nan, 1e-9):
        step.update(meas, cmd, dt, out)
        assert out.fault & FAULT_NONFINITE_INPUT and out.torque_left_nm == 0.0
    assert step.cycles == 0  # no state change on rejected input


def test_fall_is_latched_until_reset() -> None:
    step = FixedControlStep(ControlConfig(), "fwnn")
    meas, cmd, out = Measurements(), Commands(), TorqueOutput()
    meas.accel_x_m_s2 = -9.80665 * math.sin(math.radians(40.0))  # leaning 40° forward
    meas.accel_z_m_s2 = 9.80665 * math.cos(math.radians(40.0))
    step.update(meas, cmd, 0.002, out)
    assert out.fault & FAULT_FALL and out.torque_left_nm == 0.0
    meas.accel_x_m_s2, meas.accel_z_m_s2 = 0.0, 9.80665
    step.update(meas, cmd, 0.002, out)
    assert out.fault & FAULT_FALL
    step.reset()
    step.update(meas, cmd, 0.002, out)
    assert not out.fault & FAULT_FALL


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-1e6, 1e6), min_size=len(SLOTS), max_size=len(SLOTS)),
       st.floats(-50.0, 50.0), st.floats(-100.0, 100.0),
       st.sampled_from(("fwnn", "fbfn", "lqr")))
def test_output_finite_and_limited_for_any_finite_input(
    values: list[float], speed: float, yaw: float, controller: str
) -> None:
    step = FixedControlStep(ControlConfig(), controller)
    meas, cmd, out = Measurements(), Commands(), TorqueOutput()
    for name, v in zip(SLOTS, values, strict=True):
        setattr(meas, name, v)
    cmd.speed_cmd_m_s, cmd.yaw_ref_rad = speed, yaw
    for _ in range(20):
        step.update(meas, cmd, 0.002, out)
        for t in (out.torque_left_nm, out.torque_right_nm):
            assert math.isfinite(t) and abs(t) <= 50.0


def test_config_that_does_not_fit_the_format_is_refused() -> None:
    with pytest.raises(ValueError, match="k6_nm_s_rad"):
        FixedControlStep(ControlConfig(k6_nm_s_rad=1e5), "fwnn")
    with pytest.raises(ValueError, match="backend"):
        make_control_step(ControlConfig(), "fwnn", "double")


def test_initial_parameters_match_the_float_network() -> None:
    from firmware_py.control.laws import PostureLaw
    from firmware_py.fixed.laws import FixedPostureLaw

    a = ControlStep(ControlConfig(), "fwnn").posture
    b = FixedControlStep(ControlConfig(), "fwnn").posture
    assert isinstance(a, PostureLaw) and isinstance(b, FixedPostureLaw)
    assert b.net.within_bounds()
    for j in range(a.net.n_nodes):
        assert abs(b.net.weights[j] / 65536 - a.net.weights[j]) <= 1e-5
        for i in range(4):
            assert abs(b.net.centers[j][i] / 2**24 - a.net.centers[j][i]) <= 1e-7
            assert abs(b.net.dilations[j][i] / 2**24 - a.net.dilations[j][i]) <= 1e-7


@pytest.mark.slow
@pytest.mark.parametrize("name", ["fig3", "fig4"])
def test_step_by_step_tracking_on_the_same_inputs(name: str) -> None:
    scenario = load_scenario(name)
    cfg = default_control_config(scenario, "fwnn")
    t = replay_twins(record_step_inputs(scenario, cfg), cfg)
    assert t.fault_mismatches == 0
    assert t.cycles >= 2000
    assert t.max_torque_diff_nm <= OPEN_LOOP_BOUND_NM, t.max_torque_diff_nm
    assert t.max_pitch_diff_rad <= 1e-5


TARGETS = (  # (metric, limit, "max" = value must be ≤ limit); balanced is checked separately
    ("max_abs_pitch_deg", 10.0), ("speed_settle_s_max", 3.0), ("speed_rms_err_m_s", 0.03),
    ("yaw_settle_s", 2.0), ("max_abs_torque_nm", 50.0),
)


def _moving_average(x: np.ndarray, n: int = AVG_CYCLES) -> np.ndarray:
    return np.convolve(x, np.ones(n) / n, mode="valid")


def _torque_difference(ta: Any, tb: Any, col: str) -> tuple[np.ndarray, np.ndarray]:
    x, y = np.asarray(ta.column(col)), np.asarray(tb.column(col))
    k = min(len(x), len(y))
    return x[:k] - y[:k], _moving_average(x[:k]) - _moving_average(y[:k])


def _rms(d: np.ndarray) -> float:
    return float(np.sqrt(np.mean(d * d)))


@pytest.mark.slow
@pytest.mark.parametrize("name", ["fig3", "fig4"])
def test_closed_loop_fixed_meets_what_float_meets(name: str) -> None:
    import dataclasses

    scenario = load_scenario(name)
    runs = {be: inprocess.run_inprocess(scenario, "fwnn", backend=be) for be in ("float", "fixed")}
    met = {be: compute_metrics(r.trace, scenario, "inprocess", "fwnn", faults=r.faults)
           for be, r in runs.items()}
    assert met["fixed"]["balanced"] == met["float"]["balanced"]
    for key, limit in TARGETS:
        f, x = met["float"][key], met["fixed"][key]
        if f is not None and f <= limit:
            assert x is not None and x <= limit, (key, f, x)
    assert abs(met["fixed"]["max_abs_pitch_deg"] - met["float"]["max_abs_pitch_deg"]) <= 0.5
    cfg = default_control_config(scenario, "fwnn")
    nudged = dataclasses.replace(cfg, wheel_radius_m=cfg.wheel_radius_m * (1.0 + 1e-6))
    sensitivity = inprocess.run_inprocess(scenario, "fwnn", config=nudged).trace
    ta, tb = runs["float"].trace, runs["fixed"].trace
    for col in ("torque_left_nm", "torque_right_nm"):
        raw, avg = _torque_difference(ta, tb, col)
        assert _rms(avg) <= CLOSED_LOOP_AVG_RMS_BOUND_NM, (col, _rms(avg))
        assert float(np.max(np.abs(avg))) <= CLOSED_LOOP_AVG_MAX_BOUND_NM
        own, _ = _torque_difference(ta, sensitivity, col)
        assert _rms(raw) <= CHAOS_FACTOR * _rms(own), (col, _rms(raw), _rms(own))

"""The fault table of firmware_py.safety: every row, its reaction, and the final torque clamp."""

from __future__ import annotations

import itertools
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_py.control.config import ControlConfig
from firmware_py.safety import LifeState, SafetyConfig, SafetyMonitor, saturate_torque_nm
from firmware_py.signals import (
    FAULT_DRIVE_ERROR,
    FAULT_ENCODER_TIMEOUT,
    FAULT_FALL,
    FAULT_HEARTBEAT_LOST,
    FAULT_IMU_ERRORS,
    FAULT_IMU_TIMEOUT,
    FAULT_NONE,
    FAULT_NONFINITE_INPUT,
    FAULT_NONFINITE_OUTPUT,
    FAULT_RIDER_LOST,
    FAULT_RIDER_WARNING,
    MEASUREMENT_FIELDS,
    Commands,
    Measurements,
)

PERIOD_S = 0.002
LIMITS = ControlConfig()  # the limits' owner


def running_monitor(config: SafetyConfig | None = None) -> SafetyMonitor:
    mon = SafetyMonitor(config or SafetyConfig(), PERIOD_S, LIMITS.fall_limit_rad)
    mon.begin_arming(0.0, 0)
    mon.armed(1)
    assert mon.state == LifeState.RUNNING
    return mon


def healthy(mon: SafetyMonitor, cycle: int, **over: object) -> LifeState:
    """One update with everything fine except what ``over`` changes."""
    cmd = over.pop("cmd", None) or Commands()
    args: dict[str, object] = {
        "cycle": cycle,
        "imu_age_s": 0.0,
        "encoder_age_s": 0.0,
        "imu_errors_total": 0,
        "drive_faults": 0,
        "meas": Measurements(),
        "pitch_rad": 0.01,
        "rider_ok": True,
        "cmd": cmd,
    }
    args.update(over)
    return mon.update(**args)  # type: ignore[arg-type]


def test_life_cycle_init_arming_running() -> None:
    mon = SafetyMonitor(SafetyConfig(), PERIOD_S, LIMITS.fall_limit_rad)
    assert mon.state == LifeState.INIT and not mon.torque_allowed
    assert healthy(mon, 0) == LifeState.INIT  # nothing happens before arming
    mon.begin_arming(1.0, 0)
    assert mon.state == LifeState.ARMING and not mon.torque_allowed
    # On the stand the sensors are not checked yet (the vehicle is held).
    assert healthy(mon, 1, imu_age_s=100.0, pitch_rad=1.0) == LifeState.ARMING
    mon.armed(2)
    assert mon.state == LifeState.RUNNING and mon.torque_allowed


def test_arming_timeout_is_a_fault() -> None:
    mon = SafetyMonitor(SafetyConfig(arming_timeout_s=1.0), PERIOD_S, LIMITS.fall_limit_rad)
    mon.begin_arming(10.0, 0)
    mon.check_arming(10.9, 5)
    assert mon.state == LifeState.ARMING
    mon.check_arming(11.1, 6)
    assert mon.state == LifeState.FAULT and mon.cycle_entered == 6


def test_drive_error_while_arming_is_a_fault() -> None:
    mon = SafetyMonitor(SafetyConfig(), PERIOD_S, LIMITS.fall_limit_rad)
    mon.begin_arming(0.0, 0)
    assert healthy(mon, 3, drive_faults=FAULT_DRIVE_ERROR) == LifeState.FAULT
    assert mon.cause == FAULT_DRIVE_ERROR


BOTH = {"imu_age_s": 0.21, "encoder_age_s": 0.21}


@pytest.mark.parametrize(
    ("over", "bit", "state"),
    [
        (BOTH, FAULT_IMU_TIMEOUT | FAULT_ENCODER_TIMEOUT, LifeState.SAFE),
        ({"pitch_rad": math.radians(30.5)}, FAULT_FALL, LifeState.SAFE),
        ({"pitch_rad": -math.radians(30.5)}, FAULT_FALL, LifeState.SAFE),
        ({"pitch_rad": math.nan}, FAULT_NONFINITE_INPUT, LifeState.SAFE),
        ({"drive_faults": FAULT_DRIVE_ERROR}, FAULT_DRIVE_ERROR, LifeState.FAULT),
        ({"drive_faults": FAULT_HEARTBEAT_LOST}, FAULT_HEARTBEAT_LOST, LifeState.FAULT),
    ],
)
def test_each_torque_off_row(over: dict[str, object], bit: int, state: LifeState) -> None:
    mon = running_monitor()
    for cycle in range(2, 10):
        assert healthy(mon, cycle) == LifeState.RUNNING
    assert healthy(mon, 10, **over) == state
    assert mon.cause == bit and mon.fault & bit
    assert not mon.torque_allowed and mon.latched and mon.cycle_entered == 10
    # Latched: a healthy cycle afterwards does not bring the torque back.
    assert healthy(mon, 11) == state


@pytest.mark.parametrize(
    ("over", "bit"),
    [
        ({"imu_age_s": 0.201}, FAULT_IMU_TIMEOUT),
        ({"encoder_age_s": 0.201}, FAULT_ENCODER_TIMEOUT),
        ({"imu_errors_total": 21}, FAULT_IMU_ERRORS),
    ],
)
def test_each_degraded_row_keeps_torque_and_warns(over: dict[str, object], bit: int) -> None:
    mon = running_monitor()
    cmd = Commands()
    cmd.speed_cmd_m_s = 0.8
    healthy(mon, 2, cmd=cmd)
    assert healthy(mon, 3, cmd=cmd, **over) == LifeState.DEGRADED
    assert mon.cause == bit and mon.fault & FAULT_RIDER_WARNING
    assert mon.torque_allowed and not mon.latched
    # Latched DEGRADED: healthy sensors again do not resume the ride; the speed ramps to 0.
    speeds = [mon.cmd_out.speed_cmd_m_s]
    for cycle in range(4, 1000):
        assert healthy(mon, cycle, cmd=cmd, speed_m_s=0.5) == LifeState.DEGRADED
        speeds.append(mon.cmd_out.speed_cmd_m_s)
    assert all(b <= a for a, b in itertools.pairwise(speeds)) and speeds[-1] == 0.0
    assert speeds[0] == pytest.approx(0.8 - 0.5 * PERIOD_S)


def test_ride_through_intervals_come_from_the_config() -> None:
    mon = running_monitor()
    # Up to the interval: RUNNING on the prediction, for either sensor and for both at once.
    for age in (0.002, 0.1, 0.2):
        assert healthy(mon, 2, imu_age_s=age, encoder_age_s=age) == LifeState.RUNNING
    mon = running_monitor(SafetyConfig(imu_ride_through_s=0.05))
    assert healthy(mon, 2, imu_age_s=0.05) == LifeState.RUNNING
    assert healthy(mon, 3, imu_age_s=0.051) == LifeState.DEGRADED


def test_degraded_holds_upright_at_standstill_then_safe_after_the_hold() -> None:
    config = SafetyConfig(degraded_hold_s=1.0, standstill_time_constant_s=0.0)  # unfiltered
    mon = running_monitor(config)
    healthy(mon, 2, imu_age_s=0.3)
    assert mon.state == LifeState.DEGRADED
    cycle = 3
    for _ in range(100):  # still moving: no hold yet
        assert healthy(mon, cycle, imu_age_s=0.3, speed_m_s=0.3) == LifeState.DEGRADED
        cycle += 1
    hold_cycles = round(1.0 / PERIOD_S)
    for _ in range(hold_cycles - 1):
        assert healthy(mon, cycle, imu_age_s=0.3, speed_m_s=0.01) == LifeState.DEGRADED
        cycle += 1
    assert healthy(mon, cycle, imu_age_s=0.3, speed_m_s=0.01) == LifeState.SAFE
    assert mon.cause == FAULT_IMU_TIMEOUT  # the cause stays the sensor's


def test_degraded_rider_disable_at_standstill_is_safe_but_not_while_moving() -> None:
    mon = running_monitor(SafetyConfig(standstill_time_constant_s=0.0))
    healthy(mon, 2, encoder_age_s=0.3)
    assert healthy(mon, 3, encoder_age_s=0.3, speed_m_s=0.5,
                   rider_disabled=True) == LifeState.DEGRADED
    assert healthy(mon, 4, encoder_age_s=0.3, speed_m_s=0.0,
                   rider_disabled=True) == LifeState.SAFE
    assert mon.cause == FAULT_ENCODER_TIMEOUT


def test_degraded_then_the_other_sensor_lost_is_safe() -> None:
    mon = running_monitor()
    assert healthy(mon, 2, imu_age_s=0.5) == LifeState.DEGRADED
    assert healthy(mon, 3, imu_age_s=0.5, encoder_age_s=0.1) == LifeState.DEGRADED
    assert healthy(mon, 4, imu_age_s=0.5, encoder_age_s=0.25) == LifeState.SAFE
    assert mon.cause == FAULT_IMU_TIMEOUT | FAULT_ENCODER_TIMEOUT


def test_nonfinite_measurement_slot_is_caught() -> None:
    for slot in MEASUREMENT_FIELDS:
        mon = running_monitor()
        meas = Measurements()
        setattr(meas, slot, math.inf)
        assert healthy(mon, 5, meas=meas) == LifeState.SAFE, slot
        assert mon.cause == FAULT_NONFINITE_INPUT


def test_imu_error_budget_tolerates_sporadic_errors_and_a_10_frame_burst() -> None:
    mon = running_monitor()
    total = 0
    for cycle in range(2, 2000):
        if cycle % 20 == 0:  # one error every 20 cycles: 5 % of frames, leaked away
            total += 1
        assert healthy(mon, cycle, imu_errors_total=total) == LifeState.RUNNING
    total += 10  # a 10-frame CRC burst
    assert healthy(mon, 3000, imu_errors_total=total) == LifeState.RUNNING
    for k in range(1, 1000):  # then a persistently corrupt IMU: DEGRADED, never torque off
        state = healthy(mon, 3000 + k, imu_errors_total=total + 3 * k)
        if state != LifeState.RUNNING:
            break
    assert state == LifeState.DEGRADED and mon.cause == FAULT_IMU_ERRORS and k <= 4


def test_output_fault_and_stop_request() -> None:
    mon = running_monitor()
    mon.output_fault(7)
    assert mon.state == LifeState.FAULT and mon.cause == FAULT_NONFINITE_OUTPUT
    mon2 = running_monitor()
    mon2.request_stop(9)
    assert mon2.state == LifeState.SAFE and mon2.fault == FAULT_NONE


def test_rider_lost_is_a_controlled_stop_not_torque_off() -> None:
    config = SafetyConfig(stop_decel_m_s2=0.5)
    mon = running_monitor(config)
    cmd = Commands()
    cmd.speed_cmd_m_s = 0.8
    cmd.yaw_ref_rad = 0.3
    healthy(mon, 2, cmd=cmd)
    assert mon.cmd_out.speed_cmd_m_s == 0.8
    speeds = []
    for cycle in range(3, 3 + 1000):
        state = healthy(mon, cycle, rider_ok=False, cmd=cmd)
        assert state == LifeState.STOPPING and mon.torque_allowed
        speeds.append(mon.cmd_out.speed_cmd_m_s)
        assert mon.cmd_out.yaw_ref_rad == 0.3  # heading held
    assert mon.fault & FAULT_RIDER_LOST
    # Monotone ramp at the configured deceleration, reaching 0 within 0.8/0.5 s = 800 cycles.
    assert all(b <= a for a, b in itertools.pairwise(speeds))
    assert speeds[0] == pytest.approx(0.8 - 0.5 * PERIOD_S)
    assert speeds[799] == 0.0 and speeds[-1] == 0.0
    # The rider comes back: running again with the rider's command.
    assert healthy(mon, 5000, cmd=cmd) == LifeState.RUNNING
    assert mon.cmd_out.speed_cmd_m_s == 0.8


def test_corrupt_rider_command_values_are_a_controlled_stop() -> None:
    mon = running_monitor()
    cmd = Commands()
    cmd.speed_cmd_m_s = math.nan
    assert healthy(mon, 2, cmd=cmd) == LifeState.STOPPING
    assert math.isfinite(mon.cmd_out.speed_cmd_m_s)


def test_bad_config_names_the_field() -> None:
    with pytest.raises(ValueError, match="imu_ride_through_s"):
        SafetyConfig(imu_ride_through_s=0.0)
    with pytest.raises(ValueError, match="fall_limit_rad"):
        SafetyMonitor(SafetyConfig(), PERIOD_S, math.nan)
    with pytest.raises(ValueError, match="period_s"):
        SafetyMonitor(SafetyConfig(), 0.0, LIMITS.fall_limit_rad)


floats = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(max_examples=300, deadline=None)
@given(value=floats, limit=st.floats(min_value=0.1, max_value=200.0))
def test_final_clamp_is_finite_and_within_limits(value: float, limit: float) -> None:
    out = saturate_torque_nm(value, limit)
    assert math.isfinite(out) and abs(out) <= limit
    if math.isfinite(value) and abs(value) <= limit:
        assert out == value


@settings(max_examples=200, deadline=None)
@given(
    values=st.lists(floats, min_size=12, max_size=12),
    ages=st.tuples(st.floats(0.0, 1.0), st.floats(0.0, 1.0)),
    errors=st.integers(0, 50),
    drive=st.sampled_from([0, FAULT_DRIVE_ERROR, FAULT_HEARTBEAT_LOST]),
    rider_ok=st.booleans(),
)
def test_fuzzed_inputs_give_a_defined_state_and_finite_command(
    values: list[float],
    ages: tuple[float, float],
    errors: int,
    drive: int,
    rider_ok: bool,
) -> None:
    mon = running_monitor()
    meas = Measurements()
    for slot, value in zip(MEASUREMENT_FIELDS, values, strict=False):
        setattr(meas, slot, value)
    cmd = Commands()
    cmd.speed_cmd_m_s, cmd.yaw_ref_rad = values[10], values[11]
    state = mon.update(2, ages[0], ages[1], errors, drive, meas, values[0], rider_ok, cmd)
    assert state in LifeState
    assert math.isfinite(mon.cmd_out.speed_cmd_m_s) and math.isfinite(mon.cmd_out.yaw_ref_rad)
    finite = meas.all_finite()
    cfg = mon.config
    must_trip = (
        not finite
        or not math.isfinite(values[0])
        or abs(values[0]) > math.radians(30.0)
        or (ages[0] > cfg.imu_ride_through_s and ages[1] > cfg.encoder_ride_through_s)
        or drive != 0
    )
    must_degrade = (ages[0] > cfg.imu_ride_through_s or ages[1] > cfg.encoder_ride_through_s
                    or errors > cfg.imu_error_budget)
    assert mon.latched == must_trip
    assert (state == LifeState.DEGRADED) == (must_degrade and not must_trip)
    # Torque a control step might produce from garbage is still clamped before encoding.
    for torque in values:
        out = saturate_torque_nm(torque, LIMITS.torque_limit_nm)
        assert math.isfinite(out) and abs(out) <= LIMITS.torque_limit_nm


def test_standstill_is_judged_on_the_filtered_speed() -> None:
    mon = running_monitor(SafetyConfig(degraded_hold_s=0.1))
    healthy(mon, 2, imu_age_s=0.3)
    for k in range(3, 3000):  # a noisy estimate around 0 with spikes of 0.08 m/s
        spike = 0.08 if k % 25 == 0 else 0.0
        if healthy(mon, k, imu_age_s=0.3, speed_m_s=spike) == LifeState.SAFE:
            break
    assert mon.state == LifeState.SAFE and k < 3 + round(0.1 / PERIOD_S) + 5


@pytest.mark.parametrize("lost", ["none", "rider", "imu", "encoders"])
def test_rider_disable_is_torque_off_at_standstill_in_every_balancing_state(lost: str) -> None:
    """RUNNING, STOPPING (rider lost before) and DEGRADED (either sensor): the disable while
    moving ramps the command down and keeps the torque; at standstill it is SAFE."""
    mon = running_monitor(SafetyConfig(standstill_time_constant_s=0.0, stop_decel_m_s2=0.5))
    cmd = Commands()
    cmd.speed_cmd_m_s = 0.8
    ages = {"imu_age_s": 0.3} if lost == "imu" else (
        {"encoder_age_s": 0.3} if lost == "encoders" else {})
    healthy(mon, 2, cmd=cmd, speed_m_s=0.8)
    if lost == "rider":
        assert healthy(mon, 3, cmd=cmd, rider_ok=False, speed_m_s=0.8) == LifeState.STOPPING
    else:
        healthy(mon, 3, cmd=cmd, speed_m_s=0.8, **ages)
    before = mon.state
    assert before == {"none": LifeState.RUNNING, "rider": LifeState.STOPPING,
                      "imu": LifeState.DEGRADED, "encoders": LifeState.DEGRADED}[lost]
    speeds = []
    for cycle in range(4, 4 + 1000):  # disabled while moving at 0.8 m/s: ramp, torque kept
        state = healthy(mon, cycle, cmd=cmd, rider_ok=False, rider_disabled=True,
                        speed_m_s=0.8, **ages)
        assert mon.torque_allowed, cycle
        speeds.append(mon.cmd_out.speed_cmd_m_s)
    assert state == (LifeState.STOPPING if before != LifeState.DEGRADED else before)
    assert speeds[-1] == 0.0 and all(b <= a for a, b in itertools.pairwise(speeds))
    assert healthy(mon, 2000, rider_ok=False, rider_disabled=True, speed_m_s=0.06,
                   **ages) == state  # 0.06 m/s is not standstill
    assert healthy(mon, 2001, rider_ok=False, rider_disabled=True, speed_m_s=0.04,
                   **ages) == LifeState.SAFE
    if lost in ("none", "rider"):
        assert mon.cause == FAULT_NONE  # an orderly stop: the rider's own decision
    if lost == "none":
        assert not mon.fault & FAULT_RIDER_LOST  # a disable is not a lost command


def test_rider_disable_then_enable_before_standstill_rides_on() -> None:
    mon = running_monitor(SafetyConfig(standstill_time_constant_s=0.0))
    cmd = Commands()
    cmd.speed_cmd_m_s = 0.8
    assert healthy(mon, 2, cmd=cmd, rider_ok=False, rider_disabled=True,
                   speed_m_s=0.8) == LifeState.STOPPING
    assert healthy(mon, 3, cmd=cmd, speed_m_s=0.8) == LifeState.RUNNING
    assert mon.cmd_out.speed_cmd_m_s == 0.8


@pytest.mark.parametrize(("speed_at_loss_m_s", "hold_s"), [
    (0.8, 0.06 / (0.0146 * 0.8)),  # 5.1 s: the creep of the predicted speed stays ≤ 0.06 m/s
    (0.0, 30.0),  # lost at standstill: nothing learnt at speed, no creep: degraded_hold_s
])
def test_encoders_lost_hold_follows_the_speed_at_the_loss(speed_at_loss_m_s: float,
                                                         hold_s: float) -> None:
    mon = running_monitor(SafetyConfig(standstill_time_constant_s=0.0))
    healthy(mon, 2, speed_m_s=speed_at_loss_m_s)
    healthy(mon, 3, encoder_age_s=0.3, speed_m_s=speed_at_loss_m_s)
    assert mon.state == LifeState.DEGRADED and mon.hold_s == pytest.approx(hold_s)
    cycle = 4  # the command is 0 already: standstill from the loss on
    while healthy(mon, cycle, encoder_age_s=0.3, speed_m_s=0.0) == LifeState.DEGRADED:
        cycle += 1
    assert mon.state == LifeState.SAFE and mon.cause == FAULT_ENCODER_TIMEOUT
    held = (cycle - 3 + 1) * PERIOD_S
    assert held == pytest.approx(hold_s, abs=2 * PERIOD_S)

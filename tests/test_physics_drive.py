"""Drive model: current-loop lag, torque limit, direction/gear, encoder and PLL velocity."""

from __future__ import annotations

import math

import pytest

from plant_emulator.drive import DriveModel, DriveParams
from plant_emulator.dynamics import V_M_S, WHEEL_LEFT_RAD, WHEEL_RIGHT_RAD, X_M, Vehicle
from plant_emulator.params import VehicleParams


def test_first_order_current_lag() -> None:
    drive = DriveModel(DriveParams(time_constant_s=1e-3))
    drive.command(10.0)
    mean = drive.update(1e-3)
    assert drive.wheel_torque_nm == pytest.approx(10.0 * (1.0 - math.exp(-1.0)))
    # The mean over the interval is the integral of the exponential approach, divided by dt.
    assert mean == pytest.approx(10.0 * (1.0 - (1.0 - math.exp(-1.0))))
    for _ in range(20):
        drive.update(1e-3)
    assert drive.wheel_torque_nm == pytest.approx(10.0, rel=1e-6)
    assert drive.iq_measured_a == pytest.approx(10.0 / 0.8, rel=1e-6)


def test_torque_limit_is_current_limit_times_torque_constant() -> None:
    drive = DriveModel()
    drive.command(500.0)
    for _ in range(50):
        torque = drive.update(2e-3)
    assert torque == pytest.approx(50.0)
    drive.set_current_limit_a(10.0)
    for _ in range(50):
        torque = drive.update(2e-3)
    assert torque == pytest.approx(8.0)
    drive.command(-500.0)
    for _ in range(50):
        torque = drive.update(2e-3)
    assert torque == pytest.approx(-8.0)
    with pytest.raises(ValueError, match="current_limit"):
        drive.set_current_limit_a(math.nan)
    assert drive.current_limit_a == 10.0


def test_direction_and_gear_map_motor_torque_to_wheel_torque() -> None:
    drive = DriveModel(DriveParams(direction=-1, gear_ratio=2.0, time_constant_s=1e-6))
    drive.command(5.0)
    assert drive.update(2e-3) == pytest.approx(-10.0, rel=1e-3)
    assert drive.torque_estimate_nm == pytest.approx(5.0)


def test_disabled_drive_gives_no_torque_and_bad_commands_are_refused() -> None:
    drive = DriveModel()
    drive.command(20.0)
    drive.update(0.01)
    drive.enabled = False
    assert drive.update(0.002) == 0.0 and drive.iq_measured_a == 0.0
    with pytest.raises(ValueError, match="finite"):
        drive.command(math.inf)
    assert drive.torque_command_nm == 20.0
    with pytest.raises(ValueError, match="dt_s"):
        drive.update(-1.0)


def test_torque_mode_velocity_limit_clamps_like_odrive() -> None:
    drive = DriveModel(DriveParams(vel_gain_nm_per_turn_s=0.5, time_constant_s=1e-6))
    drive.set_vel_limit_turns_s(2.0)
    drive.vel_estimate_turns_s = 1.8
    drive.command(30.0)
    assert drive.update(2e-3) == pytest.approx(0.5 * (2.0 - 1.8), rel=1e-3)


def test_encoder_reads_wheel_angle_minus_pitch_on_the_motor_side() -> None:
    for direction, gear in ((1, 1.0), (-1, 1.0), (1, 3.0), (-1, 2.5)):
        params = DriveParams(direction=direction, gear_ratio=gear, counts_per_rev=8192)
        veh = Vehicle(VehicleParams())
        veh.set_state(pitch_rad=0.1, wheel_left_rad=1.0, wheel_right_rad=-0.4)
        left, right = DriveModel(params), DriveModel(params)
        rel_l, rel_r = veh.wheel_rel_angles_rad()
        assert (rel_l, rel_r) == pytest.approx((0.9, -0.5))
        left.reset_encoder(rel_l)
        right.reset_encoder(rel_r)
        for drive, rel in ((left, rel_l), (right, rel_r)):
            expected = direction * gear * rel / (2 * math.pi)
            assert drive.count == math.floor(expected * 8192)
            assert drive.pos_estimate_turns == pytest.approx(expected, abs=1.0 / 8192)
            assert drive.vel_estimate_turns_s == 0.0


def test_pll_tracks_a_moving_wheel_and_is_not_the_true_velocity() -> None:
    """Closed loop with the plant: positions within a few counts, velocity converges after a
    transient, and at standstill the PLL snaps to exactly zero (ODrive behaviour)."""
    p = VehicleParams()
    veh = Vehicle(p)
    veh.set_state(pitch_rad=0.0)
    drive = DriveModel(DriveParams(counts_per_rev=8192, gear_ratio=1.0))
    drive.reset_encoder(veh.wheel_rel_angles_rad()[0])
    dt = 0.002
    errors_after_settle = []
    first_vel_error = None
    for k in range(600):
        # Drive both wheels with a slowly varying torque and balance nothing: short run only.
        tq = 8.0 * math.sin(2 * math.pi * 1.5 * k * dt)
        veh.step(tq, tq, dt)
        veh.set_state(
            x_m=veh.state[X_M],
            v_m_s=veh.state[V_M_S],
            pitch_rad=0.0,  # keep the chassis upright, the wheels free (a rig)
            pitch_rate_rad_s=0.0,
            wheel_left_rad=veh.state[WHEEL_LEFT_RAD],
            wheel_right_rad=veh.state[WHEEL_RIGHT_RAD],
        )
        rel_l = veh.wheel_rel_angles_rad()[0]
        drive.measure(rel_l, dt)
        true_turns = rel_l / (2 * math.pi)
        true_vel = veh.wheel_rates_rad_s()[0] / (2 * math.pi)
        assert drive.pos_estimate_turns == pytest.approx(true_turns, abs=4.0 / 8192)
        if k == 1:
            first_vel_error = abs(drive.vel_estimate_turns_s - true_vel)
        if k > 50:
            errors_after_settle.append(abs(drive.vel_estimate_turns_s - true_vel))
    assert first_vel_error is not None and first_vel_error > 0.0
    # One count of phase error moves the PLL velocity by ki·T = 125 counts/s = 0.015 turns/s:
    # the estimate carries quantisation noise of a few of those, as on a real ODrive.
    rms = math.sqrt(sum(e * e for e in errors_after_settle) / len(errors_after_settle))
    assert rms < 0.02
    assert max(errors_after_settle) < 0.08
    for _ in range(100):
        drive.measure(drive.pos_estimate_turns * 2 * math.pi, dt)
    assert drive.vel_estimate_turns_s == 0.0


def test_pll_velocity_lags_a_step_in_rate() -> None:
    drive = DriveModel(DriveParams(pll_bandwidth_rad_s=1000.0))
    drive.reset_encoder(0.0)
    rate = 2.0 * math.pi * 1.0  # 1 turn/s
    angle = 0.0
    dt = 0.002
    angle += rate * dt
    drive.measure(angle, dt)
    assert drive.vel_estimate_turns_s > 0.0
    for _ in range(20):
        angle += rate * dt
        drive.measure(angle, dt)
    assert drive.vel_estimate_turns_s == pytest.approx(1.0, abs=0.02)


@pytest.mark.parametrize(
    ("kw", "field"),
    [
        ({"time_constant_s": 0.0}, "time_constant_s"),
        ({"counts_per_rev": 0}, "counts_per_rev"),
        ({"direction": 0}, "direction"),
        ({"current_limit_a": -1.0}, "current_limit_a"),
        ({"gear_ratio": math.nan}, "gear_ratio"),
    ],
)
def test_bad_drive_parameters_are_rejected(kw: dict, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        DriveParams(**kw)

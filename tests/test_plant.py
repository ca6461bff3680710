"""The one Plant: named indices match the column and state names, the adapter conversions are
each other's inverse, the emulator's PlantSim is that Plant, push and load act on it."""

from __future__ import annotations

import math

import pytest

from plant_emulator import dynamics, plant
from plant_emulator.drive import (
    motor_to_wheel_torque_nm,
    motor_turns_to_wheel_rad,
    wheel_to_motor_torque_nm,
)
from plant_emulator.plant import Plant
from plant_emulator.plant_sim import PlantSim
from plant_emulator.scenario import load_scenario


def test_named_indices_match_the_names() -> None:
    for i, name in enumerate(plant.TRACE_COLUMNS):
        assert getattr(plant, f"COL_{name.upper()}") == i
    for i, name in enumerate(dynamics.STATE_NAMES):
        assert getattr(dynamics, name.upper()) == i


@pytest.mark.parametrize(("direction", "gear"), [(1, 1.0), (-1, 1.0), (1, 8.0), (-1, 3.5)])
def test_adapter_conversions(direction: int, gear: float) -> None:
    assert motor_to_wheel_torque_nm(
        wheel_to_motor_torque_nm(12.5, direction, gear), direction, gear) == pytest.approx(12.5)
    assert wheel_to_motor_torque_nm(10.0, direction, gear) == pytest.approx(10.0 / (direction
                                                                                    * gear))
    # one motor turn is 2π/(direction·gear) rad of wheel relative to the chassis
    assert motor_turns_to_wheel_rad(gear, direction, gear) == pytest.approx(direction * 2 * math.pi)


def test_stand_holds_then_release_starts_the_clock() -> None:
    p = Plant(load_scenario("fig3"))
    v = p.vehicle
    assert (v.v_dot_m_s2, v.pitch_acc_rad_s2, v.yaw_acc_rad_s2) == (0.0, 0.0, 0.0)
    for _ in range(10):
        p.advance()  # on the stand: the drives run, nothing moves
    assert v.state[dynamics.PITCH_RAD] == math.radians(-3.8) and p.t_s == 0.0
    p.release()
    assert v.pitch_acc_rad_s2 != 0.0  # let go: gravity acts
    for _ in range(5):
        p.advance()
    assert p.t_s == 5 * p.dt_s
    row = [math.nan] * len(plant.TRACE_COLUMNS)
    p.fill_truth(row)
    assert row[plant.COL_T_S] == p.t_s and row[plant.COL_SPEED_CMD_M_S] == 0.8
    assert row[plant.COL_PITCH_RAD] == v.state[dynamics.PITCH_RAD]
    assert math.isnan(row[plant.COL_TORQUE_LEFT_NM])  # the runner's columns are left alone


def test_emulator_plant_is_the_plant() -> None:
    from etwrv_can.codec import Codec

    sim = PlantSim(load_scenario("fig4"), Codec(), lambda _msg: None, directions=(1, -1))
    assert isinstance(sim, Plant)
    assert [d.params.direction for d in sim.drives] == [1, -1]
    assert [a.drive for a in sim.axes] == list(sim.drives)


def _released(name: str) -> Plant:
    p = Plant(load_scenario(name))
    p.release()
    return p


def test_push_moment_tips_the_chassis_and_stays_through_advance() -> None:
    free, pushed = _released("fig4"), _released("fig4")
    pushed.set_pitch_moment_nm(200.0)
    for _ in range(50):
        free.advance()
        pushed.advance()
    assert pushed.vehicle.state[dynamics.PITCH_RAD] > free.vehicle.state[dynamics.PITCH_RAD] + 1e-3
    pushed.set_pitch_moment_nm(0.0)
    with pytest.raises(ValueError, match="finite"):
        pushed.set_pitch_moment_nm(math.nan)


def test_load_change_keeps_the_state_and_changes_the_dynamics() -> None:
    light, heavy = _released("fig3"), _released("fig3")
    heavy.add_load_kg(40.0)
    assert heavy.vehicle_params.load_mass_kg == light.vehicle_params.load_mass_kg + 40.0
    assert heavy.vehicle.state == light.vehicle.state
    for _ in range(50):
        light.advance()
        heavy.advance()
    assert heavy.vehicle.state[dynamics.PITCH_RAD] != light.vehicle.state[dynamics.PITCH_RAD]
    with pytest.raises(ValueError, match="load_mass_kg"):
        heavy.add_load_kg(-1000.0)

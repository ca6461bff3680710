"""The plant's per-cycle path keeps no memory: tracemalloc over many cycles."""

from __future__ import annotations

import math
import tracemalloc

from plant_emulator.dynamics import PITCH_RAD, PITCH_RATE_RAD_S
from plant_emulator.plant import Plant
from plant_emulator.scenario import load_scenario


def test_plant_cycle_does_not_grow_memory() -> None:
    """The one Plant's period (the emulator's and the in-process runner's): IMU, drives,
    disturbances, vehicle, encoders and the trace row."""
    plant = Plant(load_scenario("fig3"))
    plant.release()
    state = plant.vehicle.state
    row = [0.0] * 16

    def cycle() -> None:
        plant.imu.sample(plant.vehicle)
        c = 600.0 * state[PITCH_RAD] + 120.0 * state[PITCH_RATE_RAD_S]
        plant.command_wheel_torques_nm(0.5 * c, 0.5 * c)
        plant.advance()
        plant.fill_truth(row)

    for _ in range(200):
        cycle()
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        for _ in range(2000):
            cycle()
        after = tracemalloc.get_traced_memory()[0]
    finally:
        tracemalloc.stop()
    assert after - before < 2048  # bytes kept after 2000 cycles (allocator noise only)
    assert abs(state[PITCH_RAD]) < 0.1  # the run stayed representative (balanced near upright)
    assert math.isfinite(row[0]) and row[0] > 4.0  # it ran past the release (t_s in the row)

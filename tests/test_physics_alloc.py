"""The plant's per-cycle path keeps no memory: tracemalloc over many cycles."""

from __future__ import annotations

import math
import tracemalloc

from plant_emulator.drive import DriveModel
from plant_emulator.dynamics import Vehicle
from plant_emulator.imu import ImuModel, ImuParams
from plant_emulator.params import VehicleParams


def test_plant_cycle_does_not_grow_memory() -> None:
    veh = Vehicle(VehicleParams().with_load(20.0))
    veh.set_state(pitch_rad=math.radians(-3.8))
    drives = (DriveModel(), DriveModel())
    for d in drives:
        d.reset_encoder(0.0)
    imu = ImuModel(ImuParams(gyro_noise_rad_s=1e-3, accel_noise_m_s2=1e-2), seed=2)
    dt = 0.002
    state = veh.state

    def cycle() -> None:
        c = 600.0 * state[2] + 120.0 * state[3]
        drives[0].command(0.5 * c)
        drives[1].command(0.5 * c)
        veh.step(drives[0].update(dt), drives[1].update(dt), dt, 4)
        rel_l, rel_r = veh.wheel_rel_angles_rad()
        drives[0].measure(rel_l, dt)
        drives[1].measure(rel_r, dt)
        imu.sample(veh)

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
    assert abs(state[2]) < 0.1  # the run stayed representative (balanced near upright)

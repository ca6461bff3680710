"""Benchmark of the plant physics (no timing assertions anywhere; figures are reported).

API:
    bench_plant(sim_s=1.0, rate_hz=500.0, substeps=4, repeats=7, with_sensors=True)
        -> dict[str, float | int]

One run simulates `sim_s` of fig3's vehicle (Table I, +20 kg; its disturbance left out) under a
stabilising PD torque at `rate_hz` with `substeps` RK4 sub-steps per period; with_sensors runs
the one Plant (plant_emulator/plant.py: both drive models with current loop and encoder PLL, the
IMU, the vehicle) every period, i.e. the whole emulator physics. Reports
the median and the 10/90 % percentiles of the wall time over `repeats` runs measured in the same
process, and the median ratio wall/simulated time (< 1 = faster than real time).
"""

from __future__ import annotations

import dataclasses
import math
import statistics
import time

from plant_emulator.dynamics import PITCH_RAD, PITCH_RATE_RAD_S
from plant_emulator.plant import Plant
from plant_emulator.scenario import Disturbance, load_scenario


def _one_run(sim_s: float, rate_hz: float, substeps: int, with_sensors: bool) -> float:
    scenario = dataclasses.replace(load_scenario("fig3"), control_rate_hz=rate_hz,
                                   disturbance=Disturbance())
    plant = Plant(scenario)
    plant.substeps = substeps
    plant.release()
    veh = plant.vehicle
    dt = plant.dt_s
    n = round(sim_s * rate_hz)
    state = veh.state
    t0 = time.perf_counter()
    for _ in range(n):
        # A stabilising PD torque keeps the run representative (near upright, moving).
        c = 600.0 * state[PITCH_RAD] + 120.0 * state[PITCH_RATE_RAD_S]
        if with_sensors:
            plant.imu.sample(veh)
            plant.command_wheel_torques_nm(0.5 * c, 0.5 * c)
            plant.advance()
        else:
            veh.step(0.5 * c, 0.5 * c, dt, substeps)
    return time.perf_counter() - t0


def bench_plant(
    sim_s: float = 1.0,
    rate_hz: float = 500.0,
    substeps: int = 4,
    repeats: int = 7,
    with_sensors: bool = True,
) -> dict[str, float | int]:
    """Wall time of `sim_s` simulated seconds: median, p10, p90 and real-time ratio."""
    if not (sim_s > 0 and rate_hz > 0 and substeps >= 1 and repeats >= 1):
        raise ValueError("bench_plant: need sim_s > 0, rate_hz > 0, substeps >= 1, repeats >= 1")
    walls = sorted(_one_run(sim_s, rate_hz, substeps, with_sensors) for _ in range(repeats))
    median = statistics.median(walls)
    return {
        "sim_s": sim_s,
        "rate_hz": rate_hz,
        "substeps": substeps,
        "repeats": repeats,
        "with_sensors": int(with_sensors),
        "wall_median_s": median,
        "wall_p10_s": walls[int(0.1 * (repeats - 1))],
        "wall_p90_s": walls[math.ceil(0.9 * (repeats - 1))],
        "realtime_ratio_median": median / sim_s,
    }

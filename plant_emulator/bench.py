"""Benchmark of the plant physics (no timing assertions anywhere; figures are reported).

API:
    bench_plant(sim_s=1.0, rate_hz=500.0, substeps=4, repeats=7, with_sensors=True)
        -> dict[str, float | int]

One run simulates `sim_s` of the Table I vehicle (+20 kg) tracking a gentle torque pattern at
`rate_hz` with `substeps` RK4 sub-steps per period; with_sensors also runs both drive models
(current loop, encoder PLL) and the IMU every period, i.e. the whole emulator physics. Reports
the median and the 10/90 % percentiles of the wall time over `repeats` runs measured in the same
process, and the median ratio wall/simulated time (< 1 = faster than real time).
"""

from __future__ import annotations

import math
import statistics
import time

from plant_emulator.drive import DriveModel
from plant_emulator.dynamics import Vehicle
from plant_emulator.imu import ImuModel, ImuParams
from plant_emulator.params import VehicleParams


def _one_run(sim_s: float, rate_hz: float, substeps: int, with_sensors: bool) -> float:
    params = VehicleParams().with_load(20.0)
    veh = Vehicle(params)
    veh.set_state(pitch_rad=math.radians(-3.8))
    drives = (DriveModel(), DriveModel())
    imu = ImuModel(ImuParams(gyro_noise_rad_s=1e-3, accel_noise_m_s2=1e-2), seed=1)
    for drive in drives:
        drive.reset_encoder(0.0)
    dt = 1.0 / rate_hz
    n = round(sim_s * rate_hz)
    state = veh.state
    t0 = time.perf_counter()
    for _ in range(n):
        # A stabilising PD torque keeps the run representative (near upright, moving).
        c = 600.0 * state[2] + 120.0 * state[3]
        if with_sensors:
            drives[0].command(0.5 * c)
            drives[1].command(0.5 * c)
            tl = drives[0].update(dt)
            tr = drives[1].update(dt)
            veh.step(tl, tr, dt, substeps)
            rel_l, rel_r = veh.wheel_rel_angles_rad()
            drives[0].measure(rel_l, dt)
            drives[1].measure(rel_r, dt)
            imu.sample(veh)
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

"""The closed loop in one process: plant, drives, IMU, encoders and the firmware's ControlStep.

Per control period dt = 1/control_rate_hz (default 2 ms):

1. the IMU model samples the plant (mount offset, bias, noise, quantisation); each drive's
   encoder model has measured the wheel angle relative to the chassis (counts per revolution,
   PLL velocity estimate) → firmware_py.signals.Measurements (``read_sensors``: adapter
   conversion, direction and gear ratio removed, turns → rad);
2. ControlStep.update() → wheel torques (the same object the firmware process runs);
3. ``Plant.advance`` (plant_emulator/plant.py, the same object the emulator process runs): each
   drive model turns the wheel-torque command into applied torque (current-loop lag, torque
   limit from current limit × torque constant) and the plant integrates dt with 4 RK4
   sub-steps under the scenario's disturbances.

The trace row of cycle k holds the plant truth at t_k and the torques commanded at t_k.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from etwrv.analysis.trace import Trace
from etwrv.runners.controlconfig import default_control_config
from firmware_py.control.config import ControlConfig
from firmware_py.fixed.select import make_control_step
from firmware_py.signals import FAULT_FALL, Commands, Measurements, TorqueOutput
from plant_emulator.drive import motor_turns_to_wheel_rad
from plant_emulator.dynamics import PITCH_RAD
from plant_emulator.plant import (
    COL_EST_PITCH_RAD,
    COL_EST_SPEED_M_S,
    COL_EST_YAW_RAD,
    COL_FAULT,
    COL_TORQUE_LEFT_NM,
    COL_TORQUE_RIGHT_NM,
    Plant,
)
from plant_emulator.scenario import Scenario


@dataclass
class InProcessResult:
    """What one in-process run returns."""

    trace: Trace
    faults: tuple[str, ...]
    wall_time_s: float
    controller: str


STAND_S = 0.5


def read_imu(plant: Plant, meas: Measurements) -> None:
    """Sample the IMU into Measurements, as the firmware's IMU reader would."""
    imu = plant.imu
    imu.sample(plant.vehicle)
    meas.gyro_x_rad_s = imu.gyro_x_rad_s
    meas.gyro_y_rad_s = imu.gyro_y_rad_s
    meas.gyro_z_rad_s = imu.gyro_z_rad_s
    meas.accel_x_m_s2 = imu.accel_x_m_s2
    meas.accel_y_m_s2 = imu.accel_y_m_s2
    meas.accel_z_m_s2 = imu.accel_z_m_s2


def read_sensors(plant: Plant, meas: Measurements) -> None:
    """The IMU and both encoders into Measurements, as the firmware's readers would (the
    adapter's conversion: direction and gear removed, turns -> rad)."""
    read_imu(plant, meas)
    left, right = plant.drives
    lp, rp = left.params, right.params
    meas.left_rel_angle_rad = motor_turns_to_wheel_rad(
        left.pos_estimate_turns, lp.direction, lp.gear_ratio)
    meas.left_rel_rate_rad_s = motor_turns_to_wheel_rad(
        left.vel_estimate_turns_s, lp.direction, lp.gear_ratio)
    meas.right_rel_angle_rad = motor_turns_to_wheel_rad(
        right.pos_estimate_turns, rp.direction, rp.gear_ratio)
    meas.right_rel_rate_rad_s = motor_turns_to_wheel_rad(
        right.vel_estimate_turns_s, rp.direction, rp.gear_ratio)


def run_inprocess(
    scenario: Scenario,
    controller: str = "fwnn",
    config: ControlConfig | None = None,
    stop_on_fall: bool = True,
    backend: str = "float",
) -> InProcessResult:
    """Simulate the scenario with the given controller; return the trace and faults.
    ``backend``: "float" (ControlStep) or "fixed" (firmware_py.fixed, Q-format)."""
    start = time.perf_counter()
    cfg = config if config is not None else default_control_config(scenario, controller)
    step = make_control_step(cfg, controller, backend)
    plant = Plant(scenario)
    meas = Measurements()
    cmd = Commands()
    out = TorqueOutput()
    dt = plant.dt_s
    n_cycles = round(scenario.duration_s * scenario.control_rate_hz)
    trace = Trace(capacity=n_cycles)
    state = plant.vehicle.state
    # The stand: the chassis is held at the initial state (no accelerations) while the
    # estimator converges on the IMU (ControlStep.observe); the encoder fields stay 0.
    for _ in range(round(STAND_S / dt)):
        read_imu(plant, meas)
        step.observe(meas, dt)
    plant.release()
    faults: list[str] = []
    row = [0.0] * len(trace.columns)
    for _ in range(n_cycles):
        t = plant.t_s
        read_sensors(plant, meas)
        cmd.speed_cmd_m_s = scenario.speed_cmd_m_s(t)
        cmd.yaw_ref_rad = scenario.yaw_ref_rad(t)
        step.update(meas, cmd, dt, out)
        plant.fill_truth(row)
        row[COL_TORQUE_LEFT_NM] = out.torque_left_nm
        row[COL_TORQUE_RIGHT_NM] = out.torque_right_nm
        row[COL_EST_PITCH_RAD] = step.pitch_rad
        row[COL_EST_SPEED_M_S] = step.speed_m_s
        row[COL_EST_YAW_RAD] = step.yaw_rad
        row[COL_FAULT] = float(out.fault)
        trace.append(row)
        if out.fault & FAULT_FALL or abs(state[PITCH_RAD]) > cfg.fall_limit_rad:
            faults.append("fall")
            if stop_on_fall:
                break
        plant.command_wheel_torques_nm(out.torque_left_nm, out.torque_right_nm)
        plant.advance()
    return InProcessResult(
        trace=trace,
        faults=tuple(dict.fromkeys(faults)),
        wall_time_s=time.perf_counter() - start,
        controller=controller,
    )

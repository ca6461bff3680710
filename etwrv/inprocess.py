"""The closed loop in one process: plant, drives, IMU, encoders and the firmware's ControlStep.

Per control period dt = 1/control_rate_hz (default 2 ms):

1. the IMU model samples the plant (mount offset, bias, noise, quantisation); each drive's
   encoder model has measured the wheel angle relative to the chassis (counts per revolution,
   PLL velocity estimate) → firmware_py.signals.Measurements (adapter conversion: direction and
   gear ratio removed, turns → rad);
2. ControlStep.update() → wheel torques (the same object the firmware process runs);
3. each drive model turns the wheel-torque command into applied torque (current-loop lag, torque
   limit from current limit × torque constant);
4. the plant integrates dt with 4 RK4 sub-steps under the scenario's disturbances.

The trace row of cycle k holds the plant truth at t_k and the torques commanded at t_k.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

from etwrv.trace import Trace
from firmware_py.control.config import ControlConfig
from firmware_py.fixed.select import AnyControlStep, make_control_step
from firmware_py.signals import FAULT_FALL, Commands, Measurements, TorqueOutput
from plant_emulator.drive import DriveModel
from plant_emulator.dynamics import Vehicle
from plant_emulator.imu import ImuModel
from plant_emulator.linearize import paper_disturbance_to_physical
from plant_emulator.scenario import Scenario

TWO_PI = 2.0 * math.pi
PLANT_SUBSTEPS = 4


@dataclass
class InProcessResult:
    """What one in-process run returns."""

    trace: Trace
    faults: tuple[str, ...]
    wall_time_s: float
    controller: str


def default_control_config(scenario: Scenario, controller: str) -> ControlConfig:
    """The controller configuration for a scenario: the design defaults, geometry from the
    scenario's vehicle and IMU mount, and (for lqr) gains from the linearisation."""
    import dataclasses

    params = scenario.vehicle_params()
    imu = scenario.imu_params()
    cfg = ControlConfig(
        wheel_radius_m=params.wheel_radius_m,
        track_width_m=params.track_width_m,
        imu_mount_x_m=imu.mount_x_m,
        imu_mount_z_m=imu.mount_z_m,
    )
    if controller == "lqr":
        from etwrv.lqr_design import lqr_gains

        k_p, k_y = lqr_gains(params)
        cfg = dataclasses.replace(cfg, lqr_posture_gains=k_p, lqr_yaw_gains=k_y)
    return cfg


STAND_S = 0.5


def _stand(vehicle: Vehicle, imu: ImuModel, step: AnyControlStep, meas: Measurements, dt: float
           ) -> None:
    """Emulate the stand: the chassis is held at the initial state (no accelerations) while the
    estimator converges (ControlStep.observe), then released."""
    held = (vehicle.v_dot_m_s2, vehicle.pitch_acc_rad_s2, vehicle.yaw_acc_rad_s2)
    vehicle.v_dot_m_s2 = vehicle.pitch_acc_rad_s2 = vehicle.yaw_acc_rad_s2 = 0.0
    for _ in range(round(STAND_S / dt)):
        imu.sample(vehicle)
        meas.gyro_x_rad_s = imu.gyro_x_rad_s
        meas.gyro_y_rad_s = imu.gyro_y_rad_s
        meas.gyro_z_rad_s = imu.gyro_z_rad_s
        meas.accel_x_m_s2 = imu.accel_x_m_s2
        meas.accel_y_m_s2 = imu.accel_y_m_s2
        meas.accel_z_m_s2 = imu.accel_z_m_s2
        step.observe(meas, dt)
    vehicle.v_dot_m_s2, vehicle.pitch_acc_rad_s2, vehicle.yaw_acc_rad_s2 = held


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
    params = scenario.vehicle_params()
    cfg = config if config is not None else default_control_config(scenario, controller)
    step = make_control_step(cfg, controller, backend)
    vehicle = Vehicle(params)
    imu = ImuModel(scenario.imu_params(), seed=scenario.seed)
    drive_params = scenario.drive_params()
    drives = (DriveModel(drive_params), DriveModel(drive_params))
    ini = scenario.initial
    vehicle.set_state(
        v_m_s=ini.speed_m_s,
        pitch_rad=ini.pitch_rad,
        pitch_rate_rad_s=ini.pitch_rate_rad_s,
        yaw_rate_rad_s=ini.yaw_rate_rad_s,
    )
    rel_l, rel_r = vehicle.wheel_rel_angles_rad()
    drives[0].reset_encoder(rel_l)
    drives[1].reset_encoder(rel_r)
    # Encoder velocities start at the true relative rates (the stand releases a moving wheel
    # only if the scenario says so).
    meas = Measurements()
    cmd = Commands()
    out = TorqueOutput()
    dt = 1.0 / scenario.control_rate_hz
    n_cycles = round(scenario.duration_s * scenario.control_rate_hz)
    trace = Trace(capacity=n_cycles)
    state = vehicle.state
    to_rad = TWO_PI / (drive_params.direction * drive_params.gear_ratio)
    to_motor = 1.0 / (drive_params.direction * drive_params.gear_ratio)
    _stand(vehicle, imu, step, meas, dt)
    last_dist = (math.nan, math.nan, math.nan)
    faults: list[str] = []
    row = [0.0] * len(trace.columns)
    for k in range(n_cycles):
        t = k * dt
        dist = scenario.disturbance_paper(t)
        if dist != last_dist:
            vehicle.set_disturbance(*paper_disturbance_to_physical(params, *dist))
            last_dist = dist
        imu.sample(vehicle)
        meas.gyro_x_rad_s = imu.gyro_x_rad_s
        meas.gyro_y_rad_s = imu.gyro_y_rad_s
        meas.gyro_z_rad_s = imu.gyro_z_rad_s
        meas.accel_x_m_s2 = imu.accel_x_m_s2
        meas.accel_y_m_s2 = imu.accel_y_m_s2
        meas.accel_z_m_s2 = imu.accel_z_m_s2
        meas.left_rel_angle_rad = drives[0].pos_estimate_turns * to_rad
        meas.left_rel_rate_rad_s = drives[0].vel_estimate_turns_s * to_rad
        meas.right_rel_angle_rad = drives[1].pos_estimate_turns * to_rad
        meas.right_rel_rate_rad_s = drives[1].vel_estimate_turns_s * to_rad
        cmd.speed_cmd_m_s = scenario.speed_cmd_m_s(t)
        cmd.yaw_ref_rad = scenario.yaw_ref_rad(t)
        step.update(meas, cmd, dt, out)
        yaw_ref = cmd.yaw_ref_rad
        row[0] = t
        row[1] = cmd.speed_cmd_m_s
        row[2] = state[1]
        row[3] = state[2]
        row[4] = state[3]
        row[5] = state[4]
        row[6] = state[5]
        row[7] = yaw_ref
        row[8] = state[4] - yaw_ref
        row[9] = out.torque_left_nm
        row[10] = out.torque_right_nm
        row[11] = step.pitch_rad
        row[12] = step.speed_m_s
        row[13] = step.yaw_rad
        row[14] = float(out.fault)
        trace.append(row)
        if out.fault & FAULT_FALL or abs(state[2]) > cfg.fall_limit_rad:
            faults.append("fall")
            if stop_on_fall:
                break
        drives[0].command(out.torque_left_nm * to_motor)
        drives[1].command(out.torque_right_nm * to_motor)
        applied_l = drives[0].update(dt)
        applied_r = drives[1].update(dt)
        vehicle.step(applied_l, applied_r, dt, PLANT_SUBSTEPS)
        rel_l, rel_r = vehicle.wheel_rel_angles_rad()
        drives[0].measure(rel_l, dt)
        drives[1].measure(rel_r, dt)
    return InProcessResult(
        trace=trace,
        faults=tuple(dict.fromkeys(faults)),
        wall_time_s=time.perf_counter() - start,
        controller=controller,
    )

"""The plant side of the closed loop, written once: vehicle, two drives, IMU, stand, disturbances.

I/O-free and clock-free. The emulator process (:class:`plant_emulator.plant_sim.PlantSim`, which
adds the two ODrive axes on top), the in-process runner (etwrv/runners/inprocess.py) and the physics
benchmark (plant_emulator/bench.py) all drive this one object, so they integrate the same way.

One control period (:meth:`Plant.advance`): each drive turns its last torque command into
applied wheel torque (current loop, limit), the vehicle integrates with ``PLANT_SUBSTEPS`` RK4
sub-steps under the scenario's disturbances (plus any extra pitch moment), and the encoders
measure the wheel angle relative to the chassis. Sampling the IMU (``plant.imu.sample(
plant.vehicle)``) is the caller's step, at the start of a period.

On the stand (before :meth:`release`) the chassis is held in the scenario's initial pose with
no acceleration: the IMU sees gravity only, so the controller's estimator converges there, and
nothing moves. :meth:`release` lets go at the scenario's initial state; ``t_s`` starts there.

A trace row (:data:`RUN_COLUMNS`) is filled by index with the named indices ``COL_*``;
:meth:`Plant.fill_truth` writes the plant's part of it (time, commands, true state).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Final

from plant_emulator.drive import DriveModel, wheel_to_motor_torque_nm
from plant_emulator.dynamics import (
    PITCH_RAD,
    PITCH_RATE_RAD_S,
    V_M_S,
    YAW_RAD,
    YAW_RATE_RAD_S,
    Vehicle,
)
from plant_emulator.imu import ImuModel
from plant_emulator.linearize import paper_disturbance_to_physical
from plant_emulator.scenario import Scenario

PLANT_SUBSTEPS: Final = 4

# The columns of a run's trace, written once here (the emulator writes the plant's side of it;
# etwrv.analysis.trace.Trace uses the same tuple for in-process and two-process runs).
RUN_COLUMNS: tuple[str, ...] = (
    "t_s",
    "speed_cmd_m_s",
    "speed_m_s",
    "pitch_rad",
    "pitch_rate_rad_s",
    "yaw_rad",
    "yaw_rate_rad_s",
    "yaw_ref_rad",
    "yaw_err_rad",
    "torque_left_nm",
    "torque_right_nm",
    "est_pitch_rad",
    "est_speed_m_s",
    "est_yaw_rad",
    "fault",
)
# The emulator's own trace: RUN_COLUMNS, then the monotonic time of the sample (for the join).
TRACE_COLUMNS: tuple[str, ...] = (*RUN_COLUMNS, "mono_s")

# Named indices of the trace row (tests/test_plant.py checks them against the tuples above).
COL_T_S: Final = 0
COL_SPEED_CMD_M_S: Final = 1
COL_SPEED_M_S: Final = 2
COL_PITCH_RAD: Final = 3
COL_PITCH_RATE_RAD_S: Final = 4
COL_YAW_RAD: Final = 5
COL_YAW_RATE_RAD_S: Final = 6
COL_YAW_REF_RAD: Final = 7
COL_YAW_ERR_RAD: Final = 8
COL_TORQUE_LEFT_NM: Final = 9
COL_TORQUE_RIGHT_NM: Final = 10
COL_EST_PITCH_RAD: Final = 11
COL_EST_SPEED_M_S: Final = 12
COL_EST_YAW_RAD: Final = 13
COL_FAULT: Final = 14
COL_MONO_S: Final = 15

_NO_DISTURBANCE: Final = (0.0, 0.0, 0.0)


class Plant:
    """Vehicle + two drive models + IMU model of one scenario; see the module docstring.

    ``directions``: the motor sense of each drive (the emulator's --left/right-direction);
    None takes ``[sensors.drive] direction`` for both (the in-process runner)."""

    def __init__(self, scenario: Scenario, directions: tuple[int, int] | None = None) -> None:
        self.scenario = scenario
        self.dt_s = 1.0 / scenario.control_rate_hz
        self.substeps = PLANT_SUBSTEPS  # RK4 sub-steps per period
        self.vehicle_params = scenario.vehicle_params()
        drive = scenario.drive_params()
        senses = directions if directions is not None else (drive.direction, drive.direction)
        self.vehicle = Vehicle(self.vehicle_params)
        self.imu = ImuModel(scenario.imu_params(), seed=scenario.seed)
        self.drives: tuple[DriveModel, DriveModel] = (
            DriveModel(dataclasses.replace(drive, direction=senses[0])),
            DriveModel(dataclasses.replace(drive, direction=senses[1])),
        )
        self.released = False
        self.t_s = 0.0
        self.steps = 0
        self.pitch_moment_nm = 0.0  # an extra moment on the chassis (a push), on top
        self._last_dist: tuple[float, float, float] = (math.nan, math.nan, math.nan)
        self._set_initial()
        v = self.vehicle
        v.v_dot_m_s2 = v.pitch_acc_rad_s2 = v.yaw_acc_rad_s2 = 0.0  # held by the stand

    def _set_initial(self) -> None:
        ini = self.scenario.initial
        self.vehicle.set_state(
            v_m_s=ini.speed_m_s,
            pitch_rad=ini.pitch_rad,
            pitch_rate_rad_s=ini.pitch_rate_rad_s,
            yaw_rate_rad_s=ini.yaw_rate_rad_s,
        )
        rel_l, rel_r = self.vehicle.wheel_rel_angles_rad()
        self.drives[0].reset_encoder(rel_l)
        self.drives[1].reset_encoder(rel_r)

    def release(self) -> None:
        """Take the vehicle off the stand at the scenario's initial state; t_s = 0 from here."""
        self._set_initial()
        self.released = True
        self.t_s = 0.0
        self.steps = 0

    def command_wheel_torques_nm(self, left_nm: float, right_nm: float) -> None:
        """Set both drives' torque commands from wheel torques (the adapter's conversion)."""
        left, right = self.drives
        lp, rp = left.params, right.params
        left.command(wheel_to_motor_torque_nm(left_nm, lp.direction, lp.gear_ratio))
        right.command(wheel_to_motor_torque_nm(right_nm, rp.direction, rp.gear_ratio))

    def advance(self) -> None:
        """Integrate one control period (drives, plant, encoders); on the stand only the
        drives run."""
        dt = self.dt_s
        left, right = self.drives
        applied_l = left.update(dt)
        applied_r = right.update(dt)
        if self.released:
            dist = self.scenario.disturbance_paper(self.t_s)
            if dist != self._last_dist:
                self._set_disturbance(dist)
            self.vehicle.step(applied_l, applied_r, dt, self.substeps)
            self.t_s = (self.steps + 1) * dt
            self.steps += 1
        rel_l, rel_r = self.vehicle.wheel_rel_angles_rad()
        left.measure(rel_l, dt)
        right.measure(rel_r, dt)

    def _set_disturbance(self, dist: tuple[float, float, float]) -> None:
        left, right, chassis = paper_disturbance_to_physical(self.vehicle_params, *dist)
        self.vehicle.set_disturbance(left, right, chassis + self.pitch_moment_nm)
        self._last_dist = dist

    def set_pitch_moment_nm(self, moment_nm: float) -> None:
        """An extra moment on the chassis about the axle [N·m, forward-lean positive] on top of
        the scenario's disturbance, from now until changed (0 ends it). A fault's push."""
        if not math.isfinite(moment_nm):
            raise ValueError(f"Plant.set_pitch_moment_nm: must be finite, got {moment_nm!r}")
        self.pitch_moment_nm = float(moment_nm)
        self._set_disturbance(self.scenario.disturbance_paper(self.t_s) if self.released
                              else _NO_DISTURBANCE)

    def add_load_kg(self, mass_kg: float) -> None:
        """Add (or with a negative value, remove) load at the load point, keeping the state:
        a new Vehicle with the new mass properties, the same state and fallen flag."""
        params = dataclasses.replace(
            self.vehicle_params, load_mass_kg=self.vehicle_params.load_mass_kg + mass_kg)
        vehicle = Vehicle(params)  # ValueError (naming the field) for a negative total
        vehicle.state[:] = self.vehicle.state
        vehicle.fallen = self.vehicle.fallen
        self.vehicle, self.vehicle_params = vehicle, params
        self._set_disturbance(self.scenario.disturbance_paper(self.t_s) if self.released
                              else _NO_DISTURBANCE)

    def fill_truth(self, row: list[float]) -> None:
        """Write the plant's part of a trace row at the current time: t, commands, true state
        (COL_T_S .. COL_YAW_ERR_RAD); the runner writes torques, estimates and fault."""
        st = self.vehicle.state
        sc = self.scenario
        t = self.t_s
        yaw_ref = sc.yaw_ref_rad(t)
        row[COL_T_S] = t
        row[COL_SPEED_CMD_M_S] = sc.speed_cmd_m_s(t)
        row[COL_SPEED_M_S] = st[V_M_S]
        row[COL_PITCH_RAD] = st[PITCH_RAD]
        row[COL_PITCH_RATE_RAD_S] = st[PITCH_RATE_RAD_S]
        row[COL_YAW_RAD] = st[YAW_RAD]
        row[COL_YAW_RATE_RAD_S] = st[YAW_RATE_RAD_S]
        row[COL_YAW_REF_RAD] = yaw_ref
        row[COL_YAW_ERR_RAD] = st[YAW_RAD] - yaw_ref

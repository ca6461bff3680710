"""The emulated vehicle as the bus sees it: plant, two ODrive axes, IMU model, stand, trace.

I/O-free; :mod:`plant_emulator.app` owns the bus and the clock. One control period
(``advance``), in the order of etwrv/inprocess.py so that both runners integrate the same way:
each axis' drive turns the last torque setpoint into applied wheel torque (current loop, limit;
zero unless the axis is in CLOSED_LOOP_CONTROL), the plant integrates with 4 RK4 sub-steps under
the scenario's disturbances, and the encoders measure the wheel angle relative to the chassis.

On the stand (before :meth:`release`) the chassis is held in the scenario's initial pose with no
acceleration (the IMU sees gravity only, as in etwrv/inprocess.py, so the controller's estimator
converges there): the drives run, nothing moves. :meth:`release` lets go at the scenario's
initial state; the scenario's clock (``t_s``) starts there.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import can

from etwrv_can.codec import Codec
from etwrv_can.odrive import AxisState, ControlMode, InputMode
from plant_emulator.drive import DriveModel
from plant_emulator.dynamics import Vehicle
from plant_emulator.imu import ImuModel
from plant_emulator.linearize import paper_disturbance_to_physical
from plant_emulator.odrive_axis import OdriveAxisEmulator
from plant_emulator.scenario import Scenario

PLANT_SUBSTEPS = 4

# The columns of a run's trace, written once here (the emulator writes the plant's side of it;
# etwrv.trace.Trace uses the same tuple for in-process and two-process runs).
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


class PlantSim:
    """Vehicle + drives + IMU model of one scenario; see the module docstring."""

    def __init__(
        self,
        plan: Scenario,
        codec: Codec,
        send: Callable[[can.Message], None],
        nodes: tuple[int, int] = (0, 1),
        directions: tuple[int, int] = (1, 1),
        watchdog_timeout_s: float = 0.1,
    ) -> None:
        import dataclasses

        self.plan = plan
        self.dt_s = 1.0 / plan.control_rate_hz
        self.vehicle_params = plan.vehicle_params()
        drive_params = plan.drive_params()
        self.vehicle = Vehicle(self.vehicle_params)
        self.imu = ImuModel(plan.imu_params(), seed=plan.seed)
        self.drives = tuple(
            DriveModel(dataclasses.replace(drive_params, direction=d)) for d in directions
        )
        # Heartbeats and estimates are published by the app on its schedule (period 0 here).
        self.axes = tuple(
            OdriveAxisEmulator(
                codec,
                node,
                drive,
                send,
                heartbeat_period_s=0.0,
                encoder_period_s=0.0,
                watchdog_timeout_s=watchdog_timeout_s,
                startup_control_mode=ControlMode.POSITION_CONTROL,
                startup_input_mode=InputMode.PASSTHROUGH,
            )
            for node, drive in zip(nodes, self.drives, strict=True)
        )
        self._wheel_per_motor = tuple(d * drive_params.gear_ratio for d in directions)
        self.released = False
        self.t_s = 0.0
        self.steps = 0
        self._last_dist = (math.nan, math.nan, math.nan)
        self.idle_times_s: list[float | None] = [None, None]
        self._set_initial()
        v = self.vehicle
        v.v_dot_m_s2 = v.pitch_acc_rad_s2 = v.yaw_acc_rad_s2 = 0.0  # held by the stand

    @property
    def both_closed_loop(self) -> bool:
        """True when both axes are in CLOSED_LOOP_CONTROL."""
        return all(a.state == AxisState.CLOSED_LOOP_CONTROL for a in self.axes)

    def release(self) -> None:
        """Take the vehicle off the stand at the scenario's initial state; t_s = 0 from here."""
        p = self.plan.initial
        self.vehicle.set_state(
            v_m_s=p.speed_m_s,
            pitch_rad=p.pitch_rad,
            pitch_rate_rad_s=p.pitch_rate_rad_s,
            yaw_rate_rad_s=p.yaw_rate_rad_s,
        )
        for axis, rel in zip(self.axes, self.vehicle.wheel_rel_angles_rad(), strict=True):
            axis.drive.reset_encoder(rel)
        self.released = True
        self.t_s = 0.0
        self.steps = 0

    def _set_initial(self) -> None:
        p = self.plan.initial
        self.vehicle.set_state(
            v_m_s=p.speed_m_s, pitch_rad=p.pitch_rad, pitch_rate_rad_s=p.pitch_rate_rad_s,
            yaw_rate_rad_s=p.yaw_rate_rad_s,
        )
        for axis, rel in zip(self.axes, self.vehicle.wheel_rel_angles_rad(), strict=True):
            axis.drive.reset_encoder(rel)

    def commanded_wheel_torque_nm(self, side: int) -> float:
        """The wheel torque the controller asked for (its setpoint, before the drive)."""
        return self.axes[side].input_torque_nm * self._wheel_per_motor[side]

    def advance(self) -> None:
        """Integrate one control period (drives, plant, encoders)."""
        dt = self.dt_s
        left, right = self.axes
        applied_l = left.update(dt)
        applied_r = right.update(dt)
        if self.released:
            dist = self.plan.disturbance_paper(self.t_s)
            if dist != self._last_dist:
                self.vehicle.set_disturbance(
                    *paper_disturbance_to_physical(self.vehicle_params, *dist))
                self._last_dist = dist
            self.vehicle.step(applied_l, applied_r, dt, PLANT_SUBSTEPS)
            self.t_s = (self.steps + 1) * dt
            self.steps += 1
        rel_l, rel_r = self.vehicle.wheel_rel_angles_rad()
        left.measure(rel_l, dt)
        right.measure(rel_r, dt)

    def note_idle(self, now_s: float) -> None:
        """Remember when each axis first left closed loop after release."""
        if not self.released:
            return
        for i, axis in enumerate(self.axes):
            if self.idle_times_s[i] is None and axis.state != AxisState.CLOSED_LOOP_CONTROL:
                self.idle_times_s[i] = now_s

    def trace_row(self, row: list[float], mono_s: float) -> None:
        """Fill one trace row (TRACE_COLUMNS) for the sample at the current time."""
        st = self.vehicle.state
        p = self.plan
        t = self.t_s
        yaw_ref = p.yaw_ref.value_at(t)
        row[0] = t
        row[1] = p.speed_cmd.value_at(t)
        row[2] = st[1]
        row[3] = st[2]
        row[4] = st[3]
        row[5] = st[4]
        row[6] = st[5]
        row[7] = yaw_ref
        row[8] = st[4] - yaw_ref
        row[9] = self.commanded_wheel_torque_nm(0)
        row[10] = self.commanded_wheel_torque_nm(1)
        row[15] = mono_s

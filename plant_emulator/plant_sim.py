"""The emulated vehicle as the bus sees it: the one Plant, with two ODrive axes on its drives.

I/O-free; :mod:`plant_emulator.app` owns the bus and the clock. :class:`PlantSim` is a
:class:`plant_emulator.plant.Plant` (vehicle, drives, IMU, stand, disturbances, trace truth)
whose drives are answered on the bus by two :class:`OdriveAxisEmulator` (``axes``): a drive's
torque command is whatever the controller last sent to its axis, and zero unless the axis is in
CLOSED_LOOP_CONTROL. ``advance`` is Plant.advance (the same integration as
etwrv/runners/inprocess.py).
"""

from __future__ import annotations

from collections.abc import Callable

import can

from etwrv_can.codec import Codec
from etwrv_can.odrive import AxisState, ControlMode, InputMode
from plant_emulator.drive import motor_to_wheel_torque_nm
from plant_emulator.odrive_axis import OdriveAxisEmulator
from plant_emulator.plant import (
    COL_MONO_S,
    COL_TORQUE_LEFT_NM,
    COL_TORQUE_RIGHT_NM,
    PLANT_SUBSTEPS,
    RUN_COLUMNS,
    TRACE_COLUMNS,
    Plant,
)
from plant_emulator.scenario import Scenario

__all__ = ["PLANT_SUBSTEPS", "RUN_COLUMNS", "TRACE_COLUMNS", "PlantSim"]


class PlantSim(Plant):
    """The scenario's Plant with two ODrive axes; see the module docstring."""

    def __init__(
        self,
        plan: Scenario,
        codec: Codec,
        send: Callable[[can.Message], None],
        nodes: tuple[int, int] = (0, 1),
        directions: tuple[int, int] = (1, 1),
        watchdog_timeout_s: float = 0.1,
    ) -> None:
        super().__init__(plan, directions)
        self.plan = plan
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
        gear = self.drives[0].params.gear_ratio
        self._senses = tuple((d, gear) for d in directions)
        self.idle_times_s: list[float | None] = [None, None]

    @property
    def both_closed_loop(self) -> bool:
        """True when both axes are in CLOSED_LOOP_CONTROL."""
        return all(a.state == AxisState.CLOSED_LOOP_CONTROL for a in self.axes)

    def commanded_wheel_torque_nm(self, side: int) -> float:
        """The wheel torque the controller asked for (its setpoint, before the drive)."""
        direction, gear = self._senses[side]
        return motor_to_wheel_torque_nm(self.axes[side].input_torque_nm, direction, gear)

    def note_idle(self, now_s: float) -> None:
        """Remember when each axis first left closed loop after release."""
        if not self.released:
            return
        for i, axis in enumerate(self.axes):
            if self.idle_times_s[i] is None and axis.state != AxisState.CLOSED_LOOP_CONTROL:
                self.idle_times_s[i] = now_s

    def trace_row(self, row: list[float], mono_s: float) -> None:
        """Fill one trace row (TRACE_COLUMNS) for the sample at the current time; the
        estimate and fault columns are the controller's (joined later, etwrv.runners.runfiles)."""
        self.fill_truth(row)
        row[COL_TORQUE_LEFT_NM] = self.commanded_wheel_torque_nm(0)
        row[COL_TORQUE_RIGHT_NM] = self.commanded_wheel_torque_nm(1)
        row[COL_MONO_S] = mono_s

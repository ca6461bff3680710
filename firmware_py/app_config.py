"""The controller process's configuration (the CLI fills it) and its trace columns."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Final

import numpy as np

from firmware_py.control.config import ControlConfig, Controller
from firmware_py.fixed.select import Backend
from firmware_py.loop import Trigger
from firmware_py.safety import SafetyConfig
from firmware_py.tiltback import TiltBackConfig

# The controller trace's columns, by name and by index (Final ints: constants in a compiled
# build); tests/test_app_structure.py checks that the two agree.
TRACE_COLUMNS: tuple[str, ...] = (
    "mono_s", "cycle", "state", "est_pitch_rad", "est_speed_m_s", "est_yaw_rad", "fault",
    "torque_left_nm", "torque_right_nm", "latency_s", "imu_age_s",
)
COL_MONO_S: Final = 0
COL_CYCLE: Final = 1
COL_STATE: Final = 2
COL_EST_PITCH_RAD: Final = 3
COL_EST_SPEED_M_S: Final = 4
COL_EST_YAW_RAD: Final = 5
COL_FAULT: Final = 6
COL_TORQUE_LEFT_NM: Final = 7
COL_TORQUE_RIGHT_NM: Final = 8
COL_LATENCY_S: Final = 9
COL_IMU_AGE_S: Final = 10


def fill_trace_row(row: np.ndarray, mono_s: float, cycle: int, state: int, pitch_rad: float,
                   speed_m_s: float, yaw_rad: float, fault: int, torque_left_nm: float,
                   torque_right_nm: float, latency_s: float, imu_age_s: float) -> None:
    """Write one controller trace row in place (real-time safe: no allocation of ours)."""
    row[COL_MONO_S] = mono_s
    row[COL_CYCLE] = cycle
    row[COL_STATE] = state
    row[COL_EST_PITCH_RAD] = pitch_rad
    row[COL_EST_SPEED_M_S] = speed_m_s
    row[COL_EST_YAW_RAD] = yaw_rad
    row[COL_FAULT] = fault
    row[COL_TORQUE_LEFT_NM] = torque_left_nm
    row[COL_TORQUE_RIGHT_NM] = torque_right_nm
    row[COL_LATENCY_S] = latency_s
    row[COL_IMU_AGE_S] = imu_age_s


@dataclass(frozen=True)
class AppConfig:
    """Everything the controller process is configured with (the CLI fills it)."""

    rate_hz: float = 500.0
    trigger: Trigger = Trigger.TIMER
    controller: Controller = Controller.FWNN
    backend: Backend = Backend.FLOAT  # step and predictor arithmetic (FIXED: the Q-format twins)
    # The limits (torque, fall) are ControlConfig's only; the safety monitor is given them.
    control: ControlConfig = field(default_factory=ControlConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    tiltback: TiltBackConfig = field(default_factory=TiltBackConfig)
    left_node: int = 0
    right_node: int = 1
    left_direction: int = 1
    right_direction: int = 1
    status_rate_hz: float = 100.0
    # Set_Limits Velocity_Limit. In torque mode ODrive clamps the torque to
    # vel_gain·(vel_limit − vel) (enable_torque_mode_vel_limit); with the default vel_gain of
    # 1/6 N·m/(turn/s) a limit of 50 turns/s caps the torque at 8.3 N·m. 400 turns/s keeps that
    # clamp above the 50 N·m torque limit.
    vel_limit_turns_s: float = 400.0
    # Sync trigger (lockstep) only: no SIM_SYNC for this long of wall time -> the emulator is
    # gone -> SAFE. In lockstep the plant waits for the controller, so a long wait costs no
    # balance; it only has to outlast a loaded host stalling a process (0.5 s latched SAFE in
    # runs on the 2-core VM). The timer trigger never uses it: there the sensor ride-through
    # intervals (SafetyConfig) detect a silent emulator or drive.
    sync_timeout_s: float = 5.0
    exit_on_safe: bool = False
    exit_grace_s: float = 0.05
    max_runtime_s: float | None = None
    record_trace: bool = True
    # Timer trigger: the cycle starts when the complete sample arrives, the timer is only the
    # deadline (False: the cycle runs at the deadline only, the periodic timer).
    sample_triggered: bool = True
    # Written while running (every flush_interval_s, by a thread, so that a crash or SIGKILL
    # keeps the record up to the last flush): the stats JSON and the trace CSV.
    stats_path: Path | None = None
    trace_path: Path | None = None
    flush_interval_s: float = 1.0

    def __post_init__(self) -> None:
        if not (10.0 <= self.rate_hz <= 10000.0):
            raise ValueError(f"rate_hz must be in [10, 10000], got {self.rate_hz!r}")
        if self.trigger not in tuple(Trigger):
            raise ValueError(f"trigger must be timer or sync, got {self.trigger!r}")
        # A plain string names the same member: keep the enum (frozen: object.__setattr__).
        object.__setattr__(self, "trigger", Trigger(self.trigger))
        for name, enum in (("controller", Controller), ("backend", Backend)):
            value = getattr(self, name)
            if value not in tuple(enum):
                raise ValueError(f"{name} must be one of {', '.join(enum)}, got {value!r}")
            object.__setattr__(self, name, enum(value))
        if not (0.0 < self.status_rate_hz <= self.rate_hz):
            raise ValueError("status_rate_hz must be in (0, rate_hz]")
        if self.left_node == self.right_node or not (
            0 <= self.left_node <= 10 and 0 <= self.right_node <= 10
        ):
            raise ValueError("node IDs must differ and be in 0..10")
        if not 0.01 <= self.flush_interval_s <= 3600.0:
            raise ValueError(f"flush_interval_s must be in [0.01, 3600], got "
                             f"{self.flush_interval_s!r}")

"""ODrive CAN Simple 0.5.6 constants: command IDs, axis states, modes and error bits.

The same numbers are the value tables of etwrv.dbc (tests/test_odrive_constants.py checks that
they agree). Both protocol ends (firmware_py.odrive_client and plant_emulator.odrive_axis) use
these names instead of magic numbers.
"""

from __future__ import annotations

from enum import IntEnum, IntFlag


class Cmd(IntEnum):
    """5-bit command IDs (arbitration ID = node_id << 5 | cmd)."""

    HEARTBEAT = 0x01
    ESTOP = 0x02
    GET_MOTOR_ERROR = 0x03
    GET_ENCODER_ERROR = 0x04
    GET_SENSORLESS_ERROR = 0x05
    SET_AXIS_NODE_ID = 0x06
    SET_AXIS_STATE = 0x07
    GET_ENCODER_ESTIMATES = 0x09
    GET_ENCODER_COUNT = 0x0A
    SET_CONTROLLER_MODE = 0x0B
    SET_INPUT_POS = 0x0C
    SET_INPUT_VEL = 0x0D
    SET_INPUT_TORQUE = 0x0E
    SET_LIMITS = 0x0F
    START_ANTICOGGING = 0x10
    SET_TRAJ_VEL_LIMIT = 0x11
    SET_TRAJ_ACCEL_LIMITS = 0x12
    SET_TRAJ_INERTIA = 0x13
    GET_IQ = 0x14
    GET_SENSORLESS_ESTIMATES = 0x15
    REBOOT = 0x16
    GET_BUS_VOLTAGE_CURRENT = 0x17
    CLEAR_ERRORS = 0x18
    SET_LINEAR_COUNT = 0x19
    SET_POS_GAIN = 0x1A
    SET_VEL_GAINS = 0x1B
    GET_ADC_VOLTAGE = 0x1C
    GET_CONTROLLER_ERROR = 0x1D


# DBC message suffix (after "Axis0_") of each command.
CMD_NAMES: dict[Cmd, str] = {
    Cmd.HEARTBEAT: "Heartbeat",
    Cmd.ESTOP: "Estop",
    Cmd.GET_MOTOR_ERROR: "Get_Motor_Error",
    Cmd.GET_ENCODER_ERROR: "Get_Encoder_Error",
    Cmd.GET_SENSORLESS_ERROR: "Get_Sensorless_Error",
    Cmd.SET_AXIS_NODE_ID: "Set_Axis_Node_ID",
    Cmd.SET_AXIS_STATE: "Set_Axis_State",
    Cmd.GET_ENCODER_ESTIMATES: "Get_Encoder_Estimates",
    Cmd.GET_ENCODER_COUNT: "Get_Encoder_Count",
    Cmd.SET_CONTROLLER_MODE: "Set_Controller_Mode",
    Cmd.SET_INPUT_POS: "Set_Input_Pos",
    Cmd.SET_INPUT_VEL: "Set_Input_Vel",
    Cmd.SET_INPUT_TORQUE: "Set_Input_Torque",
    Cmd.SET_LIMITS: "Set_Limits",
    Cmd.START_ANTICOGGING: "Start_Anticogging",
    Cmd.SET_TRAJ_VEL_LIMIT: "Set_Traj_Vel_Limit",
    Cmd.SET_TRAJ_ACCEL_LIMITS: "Set_Traj_Accel_Limits",
    Cmd.SET_TRAJ_INERTIA: "Set_Traj_Inertia",
    Cmd.GET_IQ: "Get_Iq",
    Cmd.GET_SENSORLESS_ESTIMATES: "Get_Sensorless_Estimates",
    Cmd.REBOOT: "Reboot",
    Cmd.GET_BUS_VOLTAGE_CURRENT: "Get_Bus_Voltage_Current",
    Cmd.CLEAR_ERRORS: "Clear_Errors",
    Cmd.SET_LINEAR_COUNT: "Set_Linear_Count",
    Cmd.SET_POS_GAIN: "Set_Pos_Gain",
    Cmd.SET_VEL_GAINS: "Set_Vel_Gains",
    Cmd.GET_ADC_VOLTAGE: "Get_ADC_Voltage",
    Cmd.GET_CONTROLLER_ERROR: "Get_Controller_Error",
}

# Getters 0.5.6 answers only to a remote (RTR) or zero-length request (can_simple.cpp
# do_command: ``if (msg.rtr || msg.len == 0)``).
RTR_ANSWERED: frozenset[int] = frozenset({
    Cmd.GET_MOTOR_ERROR, Cmd.GET_ENCODER_ERROR, Cmd.GET_SENSORLESS_ERROR,
    Cmd.GET_ENCODER_ESTIMATES, Cmd.GET_ENCODER_COUNT, Cmd.GET_IQ, Cmd.GET_SENSORLESS_ESTIMATES,
    Cmd.GET_BUS_VOLTAGE_CURRENT,
})
# Getters 0.5.6 answers to any frame, whatever its RTR bit and length.
ALWAYS_ANSWERED: frozenset[int] = frozenset({Cmd.GET_ADC_VOLTAGE, Cmd.GET_CONTROLLER_ERROR})


class AxisState(IntEnum):
    """Axis::AxisState (0.5.6)."""

    UNDEFINED = 0
    IDLE = 1
    STARTUP_SEQUENCE = 2
    FULL_CALIBRATION_SEQUENCE = 3
    MOTOR_CALIBRATION = 4
    ENCODER_INDEX_SEARCH = 6
    ENCODER_OFFSET_CALIBRATION = 7
    CLOSED_LOOP_CONTROL = 8
    LOCKIN_SPIN = 9
    ENCODER_DIR_FIND = 10
    HOMING = 11
    ENCODER_HALL_POLARITY_CALIBRATION = 12
    ENCODER_HALL_PHASE_CALIBRATION = 13


class ControlMode(IntEnum):
    """Controller::ControlMode."""

    VOLTAGE_CONTROL = 0
    TORQUE_CONTROL = 1
    VELOCITY_CONTROL = 2
    POSITION_CONTROL = 3


class InputMode(IntEnum):
    """Controller::InputMode."""

    INACTIVE = 0
    PASSTHROUGH = 1
    VEL_RAMP = 2
    POS_FILTER = 3
    MIX_CHANNELS = 4
    TRAP_TRAJ = 5
    TORQUE_RAMP = 6
    MIRROR = 7
    TUNING = 8


class AxisError(IntFlag):
    """Axis::Error bits."""

    NONE = 0
    INVALID_STATE = 0x1
    MOTOR_FAILED = 0x40
    SENSORLESS_ESTIMATOR_FAILED = 0x80
    ENCODER_FAILED = 0x100
    CONTROLLER_FAILED = 0x200
    WATCHDOG_TIMER_EXPIRED = 0x800
    MIN_ENDSTOP_PRESSED = 0x1000
    MAX_ENDSTOP_PRESSED = 0x2000
    ESTOP_REQUESTED = 0x4000
    HOMING_WITHOUT_ENDSTOP = 0x20000
    OVER_TEMP = 0x40000
    UNKNOWN_POSITION = 0x80000


class ControllerError(IntFlag):
    """Controller::Error bits."""

    NONE = 0
    OVERSPEED = 0x1
    INVALID_INPUT_MODE = 0x2
    UNSTABLE_GAIN = 0x4
    INVALID_MIRROR_AXIS = 0x8
    INVALID_LOAD_ENCODER = 0x10
    INVALID_ESTIMATE = 0x20
    INVALID_CIRCULAR_RANGE = 0x40
    SPINOUT_DETECTED = 0x80


def node_of(arbitration_id: int) -> int:
    """Node ID of a CAN Simple arbitration ID."""
    return arbitration_id >> 5


def cmd_of(arbitration_id: int) -> int:
    """Command ID of a CAN Simple arbitration ID."""
    return arbitration_id & 0x1F

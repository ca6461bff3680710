"""OdriveAxisEmulator frame by frame: every state transition, watchdog, estop, clear errors,
reboot, wrong-mode requests, RTR answers; commands encoded with the *official* ODrive DBC."""

from __future__ import annotations

import math
import tracemalloc
from pathlib import Path
from typing import Any

import can
import cantools
import pytest
from cantools.database.can import Database
from odrive_rig import CODEC, INTERFACES, Rig

from etwrv_can.odrive import AxisError, AxisState, Cmd, ControlMode, InputMode
from plant_emulator.drive import DriveModel, DriveParams
from plant_emulator.odrive_axis import OdriveAxisEmulator

# The official ODrive 0.5.6 DBC, vendored beside the tests (tests/data/README.md: source, MIT).
REF_PATH = Path(__file__).resolve().parent / "data" / "odrive-cansimple-0.5.6.dbc"


def _ref() -> Database | None:
    db = cantools.database.load_file(str(REF_PATH))
    assert isinstance(db, Database)
    return db


REF = _ref()


def _as_dict(decoded: object) -> dict[str, Any]:
    """cantools' decode result as the dict it is for a plain message."""
    assert isinstance(decoded, dict)
    return decoded


class Bench:
    """One emulated axis (node 3) and the list of frames it sent; commands via the official DBC."""

    def __init__(self, **kw: object) -> None:
        self.sent: list[can.Message] = []
        self.drive = DriveModel(DriveParams())
        self.emu = OdriveAxisEmulator(CODEC, 3, self.drive, self._collect,
                                      **kw)  # type: ignore[arg-type]
        self.t = 0.0

    def _collect(self, msg: can.Message) -> None:
        self.sent.append(can.Message(arbitration_id=msg.arbitration_id, data=bytes(msg.data),
                                     is_extended_id=False, dlc=msg.dlc))

    def cmd(self, name: str, **values: float) -> bool:
        if REF is not None and name != "Estop":
            m = REF.get_message_by_name(f"Axis3_{name}")
            data = m.encode(values) if m.signals else b""
            arb = m.frame_id
        else:
            fc = CODEC.odrive(name, 3)
            for k, v in values.items():
                setattr(fc.values, k, v)
            msg = fc.encode()
            data, arb = bytes(msg.data), msg.arbitration_id
        return self.emu.on_frame(can.Message(arbitration_id=arb, data=data, is_extended_id=False,
                                             dlc=len(data)), self.t)

    def advance(self, seconds: float, feed: bool = True) -> None:
        for _ in range(round(seconds / 0.002)):
            self.t += 0.002
            if feed:
                self.cmd("Set_Input_Torque", Input_Torque=self.emu.input_torque_nm)
            self.emu.poll(self.t)
            self.emu.update(0.002)

    def arm(self) -> None:
        self.cmd("Set_Controller_Mode", Control_Mode=ControlMode.TORQUE_CONTROL,
                 Input_Mode=InputMode.PASSTHROUGH)
        self.cmd("Set_Axis_State", Axis_Requested_State=AxisState.CLOSED_LOOP_CONTROL)
        assert self.emu.state == AxisState.CLOSED_LOOP_CONTROL

    def last(self, cmd: int) -> can.Message:
        return [m for m in self.sent if m.arbitration_id == (3 << 5 | cmd)][-1]


def test_power_on_idle_with_factory_modes() -> None:
    b = Bench()
    assert b.emu.state == AxisState.IDLE and b.emu.axis_error == 0
    assert b.emu.control_mode == ControlMode.POSITION_CONTROL
    assert not b.drive.enabled


def test_idle_to_closed_loop_and_back() -> None:
    b = Bench()
    b.arm()
    assert b.drive.enabled
    b.cmd("Set_Axis_State", Axis_Requested_State=AxisState.IDLE)
    assert b.emu.state == AxisState.IDLE and b.emu.axis_error == 0 and not b.drive.enabled


def test_undefined_request_is_no_request() -> None:
    b = Bench()
    b.arm()
    b.cmd("Set_Axis_State", Axis_Requested_State=AxisState.UNDEFINED)
    assert b.emu.state == AxisState.CLOSED_LOOP_CONTROL


@pytest.mark.parametrize("state", [AxisState.MOTOR_CALIBRATION,
                                   AxisState.FULL_CALIBRATION_SEQUENCE, AxisState.HOMING, 5, 99])
def test_unsupported_state_refused_with_invalid_state(state: int) -> None:
    b = Bench()
    b.arm()
    b.cmd("Set_Axis_State", Axis_Requested_State=state)
    assert b.emu.state == AxisState.IDLE
    assert b.emu.axis_error == AxisError.INVALID_STATE


def test_uncalibrated_closed_loop_refused() -> None:
    b = Bench(calibrated=False)
    b.cmd("Set_Axis_State", Axis_Requested_State=AxisState.CLOSED_LOOP_CONTROL)
    assert b.emu.state == AxisState.IDLE and b.emu.axis_error == AxisError.INVALID_STATE


def test_closed_loop_refused_while_error_present_until_cleared() -> None:
    b = Bench()
    b.cmd("Estop")
    b.cmd("Set_Axis_State", Axis_Requested_State=AxisState.CLOSED_LOOP_CONTROL)
    assert b.emu.state == AxisState.IDLE and b.emu.axis_error == AxisError.ESTOP_REQUESTED
    b.cmd("Clear_Errors")
    assert b.emu.axis_error == 0 and b.emu.state == AxisState.IDLE  # clear keeps the state
    b.arm()


def test_torque_only_in_closed_loop_torque_passthrough() -> None:
    b = Bench()
    b.cmd("Set_Input_Torque", Input_Torque=3.0)  # stored in IDLE, not applied
    assert b.emu.input_torque_nm == 3.0 and b.emu.update(0.01) == 0.0
    b.arm()
    b.advance(0.02)
    assert b.drive.torque_command_nm == pytest.approx(3.0)
    assert b.emu.update(0.01) == pytest.approx(3.0, rel=1e-3)
    # Wrong mode: velocity control is not modelled -> no torque reaches the motor.
    b.cmd("Set_Controller_Mode", Control_Mode=ControlMode.VELOCITY_CONTROL,
          Input_Mode=InputMode.PASSTHROUGH)
    assert b.emu.state == AxisState.CLOSED_LOOP_CONTROL and b.drive.torque_command_nm == 0.0
    b.cmd("Set_Controller_Mode", Control_Mode=ControlMode.TORQUE_CONTROL,
          Input_Mode=InputMode.TORQUE_RAMP)
    b.cmd("Set_Input_Torque", Input_Torque=3.0)
    assert b.drive.torque_command_nm == 0.0


def test_invalid_mode_numbers_fail_the_controller() -> None:
    b = Bench()
    b.arm()
    b.cmd("Set_Controller_Mode", Control_Mode=1, Input_Mode=42)
    assert b.emu.controller_error & 0x2
    assert b.emu.axis_error & AxisError.CONTROLLER_FAILED and b.emu.state == AxisState.IDLE


def test_nonfinite_torque_ignored_and_counted() -> None:
    b = Bench()
    b.arm()
    b.cmd("Set_Input_Torque", Input_Torque=2.0)
    fc = CODEC.odrive("Set_Input_Torque", 3)
    msg = fc.encode()
    msg.data[0:4] = b"\x00\x00\xc0\x7f"  # NaN on the wire (our encoder would never send it)
    b.emu.on_frame(msg, b.t)
    assert b.emu.rejected_inputs == 1 and b.emu.input_torque_nm == 2.0


def test_limits_applied() -> None:
    b = Bench()
    b.cmd("Set_Limits", Velocity_Limit=20.0, Current_Limit=10.0)
    assert b.drive.current_limit_a == 10.0 and b.drive.vel_limit_turns_s == 20.0
    b.arm()
    b.cmd("Set_Input_Torque", Input_Torque=100.0)
    b.advance(0.05)
    # Torque mode with a velocity limit: clamp vel_gain x (limit - vel) = 20/6 N.m at rest.
    assert b.emu.update(0.01) == pytest.approx(20.0 / 6.0, rel=1e-3)
    b.cmd("Set_Limits", Velocity_Limit=1000.0, Current_Limit=10.0)
    b.advance(0.05)
    assert b.emu.update(0.01) == pytest.approx(8.0, rel=1e-3)  # 10 A x 0.8 N.m/A
    b.cmd("Set_Limits", Velocity_Limit=-1.0, Current_Limit=math.nan)
    assert b.emu.rejected_inputs == 2 and b.drive.current_limit_a == 10.0


def test_watchdog_expiry_and_feeding() -> None:
    b = Bench(watchdog_timeout_s=0.05)
    b.arm()
    b.advance(0.5)  # fed every 2 ms: stays armed
    assert b.emu.state == AxisState.CLOSED_LOOP_CONTROL
    b.advance(0.06, feed=False)
    assert b.emu.state == AxisState.IDLE
    assert b.emu.axis_error == AxisError.WATCHDOG_TIMER_EXPIRED


def test_watchdog_fed_by_any_frame_and_off_when_zero() -> None:
    b = Bench(watchdog_timeout_s=0.05)
    b.arm()
    for _ in range(50):  # only RTR requests: they feed too (do_command feeds first)
        b.t += 0.004
        b.emu.on_frame(can.Message(arbitration_id=3 << 5 | Cmd.GET_IQ, is_remote_frame=True,
                                   is_extended_id=False, dlc=8), b.t)
        b.emu.poll(b.t)
    assert b.emu.state == AxisState.CLOSED_LOOP_CONTROL
    b2 = Bench(watchdog_timeout_s=0.0)
    b2.arm()
    b2.advance(1.0, feed=False)
    assert b2.emu.state == AxisState.CLOSED_LOOP_CONTROL


def test_estop() -> None:
    b = Bench()
    b.arm()
    b.cmd("Estop")
    assert b.emu.state == AxisState.IDLE and b.emu.axis_error == AxisError.ESTOP_REQUESTED
    assert not b.drive.enabled


def test_reboot_silent_then_power_on_state() -> None:
    b = Bench(reboot_time_s=0.2)
    b.arm()
    b.cmd("Set_Limits", Velocity_Limit=20.0, Current_Limit=10.0)
    b.cmd("Reboot")
    assert b.emu.booting and not b.drive.enabled
    b.sent.clear()
    b.advance(0.1, feed=False)
    assert not b.sent  # silent while booting
    assert not b.cmd("Set_Axis_State", Axis_Requested_State=AxisState.CLOSED_LOOP_CONTROL)
    b.advance(0.2, feed=False)
    assert not b.emu.booting and b.sent
    assert b.emu.state == AxisState.IDLE and b.emu.control_mode == ControlMode.POSITION_CONTROL
    assert b.drive.current_limit_a == 62.5


def test_periodic_frames_and_heartbeat_content() -> None:
    b = Bench()
    b.advance(1.0, feed=False)
    hbs = [m for m in b.sent if m.arbitration_id == 3 << 5 | Cmd.HEARTBEAT]
    encs = [m for m in b.sent if m.arbitration_id == 3 << 5 | Cmd.GET_ENCODER_ESTIMATES]
    assert len(hbs) in (10, 11)  # one at start-up, then every 100 ms up to t = 1 s
    assert len(encs) in (500, 501)  # every 2 ms
    b.cmd("Estop")
    b.emu.motor_error = 0x10
    b.emu.publish_heartbeat()
    hb = CODEC.odrive("Heartbeat", 3)
    assert hb.decode(b.last(Cmd.HEARTBEAT).data)
    # Unfed for 1 s: the watchdog fired in IDLE too (0.5.6 checks it in every state).
    assert (hb.values.Axis_Error, hb.values.Axis_State, hb.values.Motor_Error_Flag) == (
        AxisError.ESTOP_REQUESTED | AxisError.WATCHDOG_TIMER_EXPIRED, AxisState.IDLE, 1)
    if REF is not None:  # and the official DBC reads the same
        d = _as_dict(REF.decode_message(3 << 5 | 1, bytes(b.last(Cmd.HEARTBEAT).data),
                                        decode_choices=False))
        assert (d["Axis_Error"], d["Axis_State"], d["Motor_Error_Flag"]) == (0x4800, 1, 1)


@pytest.mark.parametrize("cmd", [Cmd.GET_MOTOR_ERROR, Cmd.GET_ENCODER_ERROR,
                                 Cmd.GET_CONTROLLER_ERROR, Cmd.GET_IQ,
                                 Cmd.GET_BUS_VOLTAGE_CURRENT, Cmd.GET_ENCODER_ESTIMATES])
@pytest.mark.parametrize("remote", [True, False])
def test_rtr_and_zero_length_requests_answered(cmd: Cmd, remote: bool) -> None:
    b = Bench(encoder_period_s=0.0, heartbeat_period_s=0.0)
    b.emu.motor_error = 1 << 35  # UNBALANCED_PHASES: needs the 64-bit field
    req = can.Message(arbitration_id=3 << 5 | cmd, is_remote_frame=remote, is_extended_id=False,
                      dlc=8 if remote else 0)
    assert b.emu.on_frame(req, 0.0)
    assert len(b.sent) == 1 and b.sent[0].arbitration_id == 3 << 5 | cmd
    assert b.sent[0].dlc == 8
    if cmd == Cmd.GET_MOTOR_ERROR:
        fc = CODEC.odrive("Get_Motor_Error", 3)
        assert fc.decode(b.sent[0].data) and fc.values.Motor_Error == 1 << 35
    if cmd == Cmd.GET_BUS_VOLTAGE_CURRENT:
        fc = CODEC.odrive("Get_Bus_Voltage_Current", 3)
        assert fc.decode(b.sent[0].data) and fc.values.Bus_Voltage == 48.0


def test_ignores_other_nodes_error_and_extended_frames() -> None:
    b = Bench()
    assert not b.emu.on_frame(can.Message(is_error_frame=True), 0.0)
    assert not b.emu.on_frame(can.Message(arbitration_id=0x07, data=bytes([8]) + bytes(7),
                                          is_extended_id=False), 0.0)
    assert not b.emu.on_frame(can.Message(arbitration_id=3 << 5 | 7, data=bytes(8),
                                          is_extended_id=True), 0.0)
    assert b.emu.on_frame(can.Message(arbitration_id=3 << 5 | 7, data=bytes(2),
                                      is_extended_id=False), 0.0)
    assert b.emu.rx_short == 1  # read zero-filled as 0.5.6 does: state 0 = no request
    # A remote frame for a setter is taken (feeds the watchdog) but changes nothing.
    assert b.emu.on_frame(can.Message(arbitration_id=3 << 5 | 7, is_remote_frame=True,
                                      is_extended_id=False, dlc=8), 0.0)
    assert b.emu.state == AxisState.IDLE and not b.sent


@pytest.mark.parametrize("interface", INTERFACES)
def test_rig_bus_level_watchdog(interface: str) -> None:
    """The same watchdog expiry end to end on the bus (virtual; socketcan when enabled)."""
    r = Rig(interface, watchdog_timeout_s=0.05)
    try:
        r.bring_up()
        r.run(0.1, host=False, torque_nm=None)
        assert r.emu.axis_error == AxisError.WATCHDOG_TIMER_EXPIRED
    finally:
        r.close()


def test_emulator_steady_state_allocates_nothing_of_ours() -> None:
    sent: list[can.Message] = []
    drive = DriveModel(DriveParams())
    emu = OdriveAxisEmulator(CODEC, 0, drive, sent.append)
    fc = CODEC.odrive("Set_Input_Torque", 0)
    state = CODEC.odrive("Set_Axis_State", 0)
    state.values.Axis_Requested_State = AxisState.CLOSED_LOOP_CONTROL
    mode = CODEC.odrive("Set_Controller_Mode", 0)
    mode.values.Control_Mode, mode.values.Input_Mode = 1, 1
    emu.on_frame(mode.encode(), 0.0)
    emu.on_frame(state.encode(), 0.0)
    t = 0.0

    def cycle(k: int) -> None:
        nonlocal t
        t += 0.002
        fc.values.Input_Torque = 0.001 * (k % 100)
        emu.on_frame(fc.encode(), t)
        emu.poll(t)
        emu.update(0.002)
        emu.measure(0.0001 * (k % 100), 0.002)
        sent.clear()

    for k in range(500):
        cycle(k)
    tracemalloc.start()
    s0 = tracemalloc.take_snapshot()
    for k in range(3000):
        cycle(k)
    s1 = tracemalloc.take_snapshot()
    tracemalloc.stop()
    grown = sum(s.size_diff for s in s1.compare_to(s0, "filename")
                if ("odrive_axis" in str(s.traceback) or "codec" in str(s.traceback))
                and s.size_diff > 0)
    assert grown < 1024
    assert emu.state == AxisState.CLOSED_LOOP_CONTROL

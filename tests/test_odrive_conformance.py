"""The emulated axis as a 0.5.6 CAN Simple node, judged by a client written only from the
official DBC (tests/data/odrive-cansimple-0.5.6.dbc, read with cantools; the project's codec is
not used to build or read its frames), message by message; and the project's own client/rig
and that client agree on every frame.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import can
import cantools
import pytest
from cantools.database.can import Database
from odrive_rig import CODEC, Rig

from etwrv_can.odrive import AxisError, AxisState
from plant_emulator.drive import DriveModel, DriveParams
from plant_emulator.odrive_axis import OdriveAxisEmulator

OFFICIAL_PATH = Path(__file__).resolve().parent / "data" / "odrive-cansimple-0.5.6.dbc"
OFFICIAL = cantools.database.load_file(str(OFFICIAL_PATH))
assert isinstance(OFFICIAL, Database)
NODE = 2
ESTOP_CMD = 0x02  # missing from the official file: a zero-length frame host -> drive


class DbcClient:
    """A host built from the official DBC alone: names in, cantools-encoded frames out."""

    def __init__(self, emu: OdriveAxisEmulator, sent: list[can.Message]) -> None:
        self.emu = emu
        self.sent = sent
        self.t = 0.0

    def node(self) -> int:
        return self.emu.node_id

    def msg(self, name: str) -> Any:
        # The official file lists nodes 0..7 with identical layouts; IDs are node << 5 | cmd.
        return OFFICIAL.get_message_by_name(f"Axis0_{name}")

    def send(self, name: str, dlc: int | None = None, rtr: bool = False, **values: Any) -> bool:
        m = self.msg(name)
        data = b"" if rtr or not m.signals else m.encode(values, strict=False)
        if dlc is not None and not rtr:
            data = data[:dlc]
        frame = can.Message(arbitration_id=self.node() << 5 | (m.frame_id & 0x1F), data=data,
                            is_remote_frame=rtr, dlc=8 if rtr else len(data),
                            is_extended_id=False)
        return self.emu.on_frame(frame, self.t)

    def raw(self, cmd: int, data: bytes = b"") -> bool:
        return self.emu.on_frame(can.Message(arbitration_id=self.node() << 5 | cmd, data=data,
                                             is_extended_id=False), self.t)

    def request(self, name: str, rtr: bool = True, data: bytes = b"") -> dict[str, Any] | None:
        """RTR (or data) request; the decoded answer, or None when the drive stays silent."""
        self.sent.clear()
        m = self.msg(name)
        if rtr:
            self.send(name, rtr=True)
        else:
            self.raw(m.frame_id & 0x1F, data)
        answers = [f for f in self.sent if f.arbitration_id == self.node() << 5 | m.frame_id]
        if not answers:
            return None
        assert len(answers) == 1 and answers[0].dlc == 8
        decoded = m.decode(bytes(answers[0].data), decode_choices=False)
        assert isinstance(decoded, dict)
        return decoded

    def heartbeat(self) -> dict[str, Any]:
        self.sent.clear()
        self.emu.publish_heartbeat()
        hb = self.msg("Heartbeat")
        decoded = hb.decode(bytes(self.sent[-1].data), decode_choices=False)
        assert isinstance(decoded, dict)
        return decoded

    def advance(self, seconds: float, feed: bool = True) -> None:
        for _ in range(round(seconds / 0.002)):
            self.t += 0.002
            if feed:
                self.send("Set_Input_Torque", Input_Torque=self.emu.input_torque_nm)
            self.emu.poll(self.t)
            self.emu.update(0.002)
            self.emu.measure(0.0, 0.002)


def _client(**kw: Any) -> DbcClient:
    sent: list[can.Message] = []

    def collect(msg: can.Message) -> None:
        sent.append(can.Message(arbitration_id=msg.arbitration_id, data=bytes(msg.data),
                                dlc=msg.dlc, is_extended_id=False))

    emu = OdriveAxisEmulator(CODEC, NODE, DriveModel(DriveParams()), collect,
                             heartbeat_period_s=0.0, encoder_period_s=0.0, **kw)
    return DbcClient(emu, sent)


def _closed_loop(c: DbcClient) -> None:
    c.send("Set_Controller_Mode", Control_Mode=1, Input_Mode=1)
    assert c.send("Set_Axis_State", Axis_Requested_State=8)
    assert c.emu.state == AxisState.CLOSED_LOOP_CONTROL


# Every message of the official DBC (Axis0_ suffix) and the test below that covers it.
COVERED = {
    "Heartbeat", "Get_Motor_Error", "Get_Encoder_Error", "Get_Sensorless_Error",
    "Set_Axis_Node_ID", "Set_Axis_State", "Get_Encoder_Estimates", "Get_Encoder_Count",
    "Set_Controller_Mode", "Set_Input_Pos", "Set_Input_Vel", "Set_Input_Torque", "Set_Limits",
    "Start_Anticogging", "Set_Traj_Vel_Limit", "Set_Traj_Accel_Limits", "Set_Traj_Inertia",
    "Get_Iq", "Get_Sensorless_Estimates", "Reboot", "Get_Bus_Voltage_Current", "Clear_Errors",
    "Set_Linear_Count", "Set_Pos_Gain", "Set_Vel_Gains", "Get_ADC_Voltage",
    "Get_Controller_Error",
}


def test_every_official_message_is_covered() -> None:
    names = {m.name.split("_", 1)[1] for m in OFFICIAL.messages if m.name.startswith("Axis0_")}
    assert names == COVERED


def test_closed_loop_torque_and_short_dlc_setters() -> None:
    c = _client()
    c.send("Set_Controller_Mode", Control_Mode=1, Input_Mode=1)
    assert c.send("Set_Axis_State", dlc=1, Axis_Requested_State=8)  # pyodrivecan's DLC 1
    assert c.emu.state == AxisState.CLOSED_LOOP_CONTROL
    c.send("Set_Input_Torque", dlc=4, Input_Torque=1.5)  # DLC 4: acts as on 0.5.6
    assert c.emu.input_torque_nm == 1.5
    c.advance(0.05)
    assert c.emu.drive.torque_command_nm == 1.5
    c.send("Set_Input_Torque", dlc=2, Input_Torque=1.5)  # 2 bytes of the float, zero-filled
    assert c.emu.input_torque_nm == pytest.approx(0.0, abs=1e-30)
    c.send("Set_Axis_State", dlc=1, Axis_Requested_State=1)
    assert c.emu.state == AxisState.IDLE


def test_setpoints_and_feed_forwards() -> None:
    c = _client()
    _closed_loop(c)
    c.send("Set_Input_Vel", Input_Vel=3.0, Input_Torque_FF=0.7)  # the FF is the torque input
    assert (c.emu.input_vel_turns_s, c.emu.input_torque_nm) == (3.0, pytest.approx(0.7))
    c.send("Set_Input_Pos", Input_Pos=1.25, Vel_FF=0.5, Torque_FF=-0.25)
    assert (c.emu.input_pos_turns, c.emu.input_vel_turns_s, c.emu.input_torque_nm) == (
        1.25, pytest.approx(0.5), pytest.approx(-0.25))
    c.send("Set_Limits", Velocity_Limit=30.0, Current_Limit=12.0)
    assert (c.emu.drive.vel_limit_turns_s, c.emu.drive.current_limit_a) == (30.0, 12.0)


def test_stored_settings() -> None:
    c = _client()
    c.send("Set_Traj_Vel_Limit", Traj_Vel_Limit=5.0)
    c.send("Set_Traj_Accel_Limits", Traj_Accel_Limit=2.0, Traj_Decel_Limit=3.0)
    c.send("Set_Traj_Inertia", Traj_Inertia=0.125)
    c.send("Set_Pos_Gain", Pos_Gain=40.0)
    c.send("Set_Vel_Gains", Vel_Gain=0.25, Vel_Integrator_Gain=0.5)
    assert c.emu.stored == {"Traj_Vel_Limit": 5.0, "Traj_Accel_Limit": 2.0,
                            "Traj_Decel_Limit": 3.0, "Traj_Inertia": 0.125, "Pos_Gain": 40.0,
                            "Vel_Gain": 0.25, "Vel_Integrator_Gain": 0.5}
    assert c.send("Start_Anticogging") and c.emu.anticogging_requests == 1


def test_getters_answer_rtr_and_zero_length_only() -> None:
    c = _client()
    for name in ("Get_Motor_Error", "Get_Encoder_Error", "Get_Sensorless_Error",
                 "Get_Encoder_Estimates", "Get_Encoder_Count", "Get_Iq",
                 "Get_Sensorless_Estimates", "Get_Bus_Voltage_Current"):
        assert c.request(name) is not None, name  # RTR
        assert c.request(name, rtr=False) is not None, name  # DLC 0
        assert c.request(name, rtr=False, data=bytes(8)) is None, name  # a data frame: silent


def test_0x1c_and_0x1d_answer_any_frame() -> None:
    c = _client(adc_voltage_v=1.65)
    assert c.request("Get_Controller_Error", rtr=False, data=bytes(8)) == {"Controller_Error": 0}
    assert c.request("Get_Controller_Error") == {"Controller_Error": 0}
    assert c.request("Get_ADC_Voltage", rtr=False, data=bytes([5])) == {
        "ADC_Voltage": pytest.approx(1.65)}
    assert c.request("Get_ADC_Voltage") is not None  # RTR: GPIO 0 (zero-filled)
    assert c.request("Get_ADC_Voltage", rtr=False, data=bytes([17])) is None  # no GPIO 17


def test_getter_values() -> None:
    c = _client()
    _closed_loop(c)
    c.send("Set_Input_Torque", Input_Torque=2.0)
    c.advance(0.1)
    iq = c.request("Get_Iq")
    assert iq is not None and iq["Iq_Setpoint"] == pytest.approx(2.0 / 0.8, rel=1e-6)
    bus = c.request("Get_Bus_Voltage_Current")
    assert bus is not None and bus["Bus_Voltage"] == 48.0
    assert c.request("Get_Sensorless_Estimates") == {"Sensorless_Pos_Estimate": 0.0,
                                                     "Sensorless_Vel_Estimate": 0.0}
    assert c.request("Get_Sensorless_Error") == {"Sensorless_Error": 0}
    # Encoder count from the model; Set_Linear_Count moves it (negative: int32 on the wire).
    c.emu.measure(2.0 * math.pi * 1.5, 0.002)  # 1.5 motor turns
    cnt = c.request("Get_Encoder_Count")
    assert cnt == {"Shadow_Count": c.emu.drive.count, "Count_in_CPR": c.emu.drive.count % 8192}
    assert c.emu.drive.count == pytest.approx(1.5 * 8192, abs=2)
    c.send("Set_Linear_Count", Position=-100)
    cnt = c.request("Get_Encoder_Count")
    assert cnt is not None and cnt["Shadow_Count"] == (-100) & 0xFFFFFFFF  # unsigned in the DBC
    est = c.request("Get_Encoder_Estimates")
    assert est is not None and est["Pos_Estimate"] == pytest.approx(-100 / 8192)


def test_watchdog_in_every_state_estop_and_clear() -> None:
    c = _client(watchdog_timeout_s=0.1)
    c.advance(0.2, feed=False)  # IDLE and unfed: 0.5.6 checks the watchdog here too
    assert c.heartbeat()["Axis_Error"] == AxisError.WATCHDOG_TIMER_EXPIRED
    assert c.send("Set_Axis_State", Axis_Requested_State=8)
    assert c.emu.state == AxisState.IDLE  # refused while the error is present
    c.send("Clear_Errors")
    _closed_loop(c)
    c.advance(0.2, feed=False)
    hb = c.heartbeat()
    assert (hb["Axis_Error"], hb["Axis_State"]) == (AxisError.WATCHDOG_TIMER_EXPIRED, 1)
    c.send("Clear_Errors")
    _closed_loop(c)
    c.raw(ESTOP_CMD)
    hb = c.heartbeat()
    assert (hb["Axis_Error"], hb["Axis_State"]) == (AxisError.ESTOP_REQUESTED, 1)
    c.send("Clear_Errors")
    assert c.heartbeat()["Axis_Error"] == 0 and c.emu.state == AxisState.IDLE


def test_invalid_state_cleared_by_the_next_request() -> None:
    c = _client()
    c.send("Set_Axis_State", Axis_Requested_State=3)  # calibration: not modelled
    assert c.heartbeat()["Axis_Error"] == AxisError.INVALID_STATE
    _closed_loop(c)  # axis.cpp clears INVALID_STATE when it takes a new request
    assert c.heartbeat()["Axis_Error"] == 0


def test_node_id_moves_and_reboot_restores_it() -> None:
    c = _client()
    assert c.send("Set_Axis_Node_ID", Axis_Node_ID=5)
    assert c.emu.node_id == 5
    c.sent.clear()
    c.emu.publish_heartbeat()
    assert c.sent[-1].arbitration_id == 5 << 5 | 0x01  # heartbeats on the new ID
    assert c.request("Get_Iq") is not None  # getters on the new ID (c.node() follows it)
    old = can.Message(arbitration_id=NODE << 5 | 0x0E, data=bytes(8), is_extended_id=False)
    assert not c.emu.on_frame(old, c.t)  # the old ID is not this node any more
    assert c.send("Set_Axis_Node_ID", Axis_Node_ID=63)  # out of this bus' range: refused
    assert c.emu.node_id == 5 and c.emu.rejected_inputs == 1
    assert c.send("Reboot")
    assert c.emu.node_id == NODE  # not saved: the configured node after power-on


def test_reboot_is_a_silent_gap_then_power_on() -> None:
    c = _client(reboot_time_s=0.25)
    _closed_loop(c)
    c.send("Set_Limits", Velocity_Limit=30.0, Current_Limit=12.0)
    c.emu.measure(2.0 * math.pi * 3.0, 0.002)
    c.sent.clear()
    assert c.send("Reboot")
    gap_end = c.t + 0.25
    while c.t < gap_end - 0.002:
        c.advance(0.002, feed=False)
        c.emu.publish_heartbeat()
        c.emu.publish_estimates()
        assert not c.send("Set_Input_Torque", Input_Torque=1.0)  # deaf while booting
    assert c.sent == []  # silent: no heartbeat, estimate or answer
    c.advance(0.004, feed=False)
    hb = c.heartbeat()
    assert (hb["Axis_Error"], hb["Axis_State"]) == (0, 1)
    assert c.emu.drive.current_limit_a == DriveParams().current_limit_a
    assert c.emu.drive.count == 0  # the incremental encoder restarts from 0


# ---------------------------------------------------------------------- agreement
def _decode_both(frame: can.Message) -> tuple[dict[str, Any], dict[str, Any]] | None:
    """(official cantools decode, project codec decode) of a data frame, None if not ODrive."""
    aid = frame.arbitration_id
    if aid >> 5 > 7 or frame.is_remote_frame or not frame.data:
        return None
    official = OFFICIAL.get_message_by_frame_id(aid)
    decoded = official.decode(bytes(frame.data), decode_choices=False)
    assert isinstance(decoded, dict)
    fc = CODEC.odrive(official.name.split("_", 1)[1], aid >> 5)
    assert fc.decode(frame.data), official.name
    ours = {name: getattr(fc.values, name) for name in fc.layout.signal_names}
    return decoded, ours


def test_project_rig_and_official_client_agree_on_every_frame() -> None:
    """The project's client and emulator (odrive_rig: bring-up, torque, error requests, shutdown)
    and the official DBC read every frame on the bus to the same values; and every frame the
    official-DBC client sends through every message reads the same with the project's codec."""
    rig = Rig(directions=(1, -1))
    try:
        rig.bring_up()
        rig.run(0.1, torque_nm=2.0)
        rig.clients[0].request_error_details()
        rig.run(0.02, torque_nm=2.0)
        for c in rig.clients:
            c.shutdown(rig.t)
        rig.run(0.3, torque_nm=None)
    finally:
        rig.close()
    seen: set[str] = set()
    for frame in rig.host_rx + rig.drive_rx:
        both = _decode_both(frame)
        if both is None:
            continue
        official, ours = both
        assert official == {k: ours[k] for k in official}, frame
        seen.add(OFFICIAL.get_message_by_frame_id(frame.arbitration_id).name.split("_", 1)[1])
    assert {"Heartbeat", "Get_Encoder_Estimates", "Set_Input_Torque", "Set_Axis_State",
            "Set_Controller_Mode", "Set_Limits"} <= seen
    # The official client's frames (every setter) and the emulator's answers (every getter).
    c = _client()
    frames: list[can.Message] = []
    for m in OFFICIAL.messages:
        if not m.name.startswith("Axis0_") or not m.signals:
            continue
        values = {s.name: (1 if s.name in ("Control_Mode", "Input_Mode") else 2)
                  for s in m.signals}
        if "Master" in m.senders:
            frames.append(can.Message(arbitration_id=NODE << 5 | m.frame_id,
                                      data=m.encode(values, strict=False), is_extended_id=False))
        else:
            c.sent.clear()
            c.send(m.name.split("_", 1)[1], rtr=True)
            if m.name == "Axis0_Heartbeat":
                c.emu.publish_heartbeat()
            frames += c.sent
    names = set()
    for frame in frames:
        both = _decode_both(frame)
        assert both is not None
        official, ours = both
        assert official == {k: ours[k] for k in official}, frame
        names.add(OFFICIAL.get_message_by_frame_id(frame.arbitration_id).name.split("_", 1)[1])
    assert names == {n for n in COVERED if OFFICIAL.get_message_by_name(f"Axis0_{n}").signals}

"""etwrv_can.link: python-can configuration honoured, defaults, CLI options, per-side filters;
etwrv_can.odrive constants agree with the DBC value tables."""

from __future__ import annotations

import argparse
import uuid

import can
import pytest

from etwrv_can import link
from etwrv_can.codec import Codec
from etwrv_can.odrive import (
    CMD_NAMES,
    AxisError,
    AxisState,
    ControllerError,
    ControlMode,
    InputMode,
)

CODEC = Codec()


@pytest.fixture
def no_can_config(monkeypatch: pytest.MonkeyPatch) -> None:
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setattr(can.util, "CONFIG_FILES", [])


def _capture(monkeypatch: pytest.MonkeyPatch) -> dict[str, object]:
    seen: dict[str, object] = {}

    def fake_bus(**kwargs: object) -> str:
        seen.update(kwargs)
        return "bus"

    monkeypatch.setattr(can, "Bus", fake_bus)
    return seen


def test_default_is_socketcan_vcan0_only_when_unconfigured(
        no_can_config: None, monkeypatch: pytest.MonkeyPatch) -> None:
    seen = _capture(monkeypatch)
    link.open_bus()
    assert seen["interface"] == "socketcan" and seen["channel"] == "vcan0"


def test_environment_wins_over_default(no_can_config: None,
                                       monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    seen = _capture(monkeypatch)
    link.open_bus()
    assert "interface" not in seen and "channel" not in seen  # left to can.Bus's own config


def test_explicit_arguments_passed_through(no_can_config: None,
                                           monkeypatch: pytest.MonkeyPatch) -> None:
    seen = _capture(monkeypatch)
    filters = link.controller_filters([0, 1])
    link.open_bus(channel="can1", interface="pcan", bitrate=1_000_000, can_filters=filters)
    assert (seen["interface"], seen["channel"], seen["bitrate"]) == ("pcan", "can1", 1_000_000)
    assert seen["can_filters"] == filters and seen["receive_own_messages"] is False


def test_cli_options(no_can_config: None) -> None:
    parser = argparse.ArgumentParser()
    link.add_bus_arguments(parser)
    channel = f"cli-{uuid.uuid4().hex}"
    ns = parser.parse_args(["-i", "virtual", "-c", channel, "--bus-kwargs",
                            "preserve_timestamps=True"])
    bus = link.open_bus_from_args(ns, can_filters=link.emulator_filters([0]))
    other = can.Bus(interface="virtual", channel=channel)
    try:
        other.send(can.Message(arbitration_id=0x0E, data=bytes(8), is_extended_id=False))
        other.send(can.Message(arbitration_id=0x174, data=bytes(8), is_extended_id=False))
        got = bus.recv(timeout=0.0)
        assert got is not None and got.arbitration_id == 0x0E
        assert bus.recv(timeout=0.0) is None  # the IMU frame is not for the emulator
    finally:
        bus.shutdown()
        other.shutdown()


def _matches(filters: list[can.typechecking.CanFilter], arb: int) -> bool:
    return any((arb & f["can_mask"]) == (f["can_id"] & f["can_mask"]) for f in filters)


def test_filters_per_side() -> None:
    ctrl = link.controller_filters([0, 1])
    emu = link.emulator_filters([0, 1])
    for lay in CODEC.layouts.values():
        name, fid = lay.name, lay.frame_id
        senders = CODEC.database.get_message_by_name(name).senders
        to_controller = senders != ["Controller"] and name not in ("PLANT_TRUTH",)
        assert _matches(ctrl, fid) is to_controller, name
        assert _matches(emu, fid) is name.startswith("Axis"), name
    assert _matches(link.monitor_filters(), 0x300) and not _matches(link.monitor_filters(), 0x9)


def test_controller_filters_list_every_cycle_frame_first() -> None:
    ids = [f["can_id"] for f in link.controller_filters([0, 1])]
    assert ids[:5] == [*link.IMU_IDS, 0x009, 0x029]  # python-can tries them in order
    assert len(ids) == len(set(ids)) == 3 + 2 * len(link.DRIVE_TO_HOST) + 2  # + SIM_SYNC


def test_link_ids_match_dbc() -> None:
    imu = tuple(CODEC.layouts[n].frame_id for n in ("IMU_TX1", "IMU_TX2", "IMU_TX3"))
    assert imu == link.IMU_IDS
    assert CODEC.layouts["RIDER_CMD"].frame_id == link.RIDER_CMD_ID
    assert CODEC.layouts["CTRL_STATUS"].frame_id == link.CTRL_STATUS_ID
    assert CODEC.layouts["PLANT_TRUTH"].frame_id == link.PLANT_TRUTH_ID
    assert CODEC.layouts["SIM_SYNC"].frame_id == link.SIM_SYNC_ID


def _table(msg: str, sig: str) -> dict[int, str]:
    choices = CODEC.database.get_message_by_name(msg).get_signal_by_name(sig).choices
    assert choices is not None
    return {int(k): str(v) for k, v in choices.items()}


def test_odrive_constants_match_dbc() -> None:
    for cmd, name in CMD_NAMES.items():
        assert CODEC.odrive_cmd_id(name) == cmd
    assert set(CMD_NAMES.values()) == set(CODEC.odrive_layouts)
    assert _table("Axis0_Heartbeat", "Axis_State") == {s.value: s.name for s in AxisState}
    assert _table("Axis0_Heartbeat", "Axis_Error") == {
        e.value: n for n, e in AxisError.__members__.items()}
    assert _table("Axis0_Set_Controller_Mode", "Control_Mode") == {
        m.value: m.name for m in ControlMode}
    assert _table("Axis0_Set_Controller_Mode", "Input_Mode") == {m.value: m.name for m in InputMode}
    assert _table("Axis0_Get_Controller_Error", "Controller_Error") == {
        e.value: n for n, e in ControllerError.__members__.items()}

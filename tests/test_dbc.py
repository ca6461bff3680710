"""etwrv.dbc: bit-compatible with the official ODrive DBC, quirks mended, complete metadata."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cantools
import pytest
from cantools.database.can import Database
from hypothesis import given, settings
from hypothesis import strategies as st

from etwrv_can.codec import Codec
from etwrv_can.dbc import dbc_path, load_database
from firmware_py import signals
from firmware_py.safety import LifeState

# The official ODrive 0.5.6 DBC, vendored beside the tests (tests/data/README.md: source, MIT).
REFERENCE = Path(__file__).resolve().parent / "data" / "odrive-cansimple-0.5.6.dbc"
DB = load_database()
CODEC = Codec(DB)


def _ref() -> Database:
    db = cantools.database.load_file(str(REFERENCE))
    assert isinstance(db, Database)
    return db


# (message suffix, signal) -> our length, for the documented, mended quirks only.
MENDED_LENGTHS = {
    ("Heartbeat", "Motor_Error_Flag"): 8,
    ("Heartbeat", "Encoder_Error_Flag"): 8,
    ("Heartbeat", "Controller_Error_Flag"): 7,
    ("Get_Motor_Error", "Motor_Error"): 64,
}
MENDED_UNITS = {("Set_Input_Vel", "Input_Vel"): "rev/s", ("Set_Input_Vel", "Input_Torque_FF"): "Nm"}


def test_dbc_is_found_and_loads() -> None:
    assert dbc_path().name == "etwrv.dbc"
    assert dbc_path().is_file()
    assert len(DB.messages) == 63


def test_cantools_dump_works() -> None:
    out = subprocess.run([sys.executable, "-m", "cantools", "dump", str(dbc_path())],
                         capture_output=True, text=True, check=True, timeout=120)
    assert "Axis0_Heartbeat" in out.stdout and "PLANT_TRUTH" in out.stdout


def test_every_message_has_cycle_time_and_comment() -> None:
    for m in DB.messages:
        assert m.comment, m.name
        assert m.dbc is not None and "GenMsgCycleTime" in m.dbc.attributes, m.name
        for s in m.signals:
            assert s.comment, (m.name, s.name)


def test_drive_layouts_bit_compatible_with_official() -> None:
    ref = _ref()
    seen_mended = set()
    for ours in DB.messages:
        if not ours.name.startswith(("Axis0_", "Axis1_")):
            continue
        suffix = ours.name.split("_", 1)[1]
        if suffix == "Estop":  # missing from the official file (mended: added)
            with pytest.raises(KeyError):
                ref.get_message_by_name(ours.name)
            assert ours.frame_id & 0x1F == 0x02 and ours.length == 0
            continue
        theirs = ref.get_message_by_name(ours.name)
        assert (ours.frame_id, ours.length, ours.is_extended_frame) == (
            theirs.frame_id, theirs.length, theirs.is_extended_frame)
        assert sorted(s.name for s in ours.signals) == sorted(s.name for s in theirs.signals)
        for ts in theirs.signals:
            os_ = ours.get_signal_by_name(ts.name)
            key = (suffix, ts.name)
            assert (os_.start, os_.byte_order, os_.is_signed, os_.is_float, os_.scale,
                    os_.offset) == (ts.start, ts.byte_order, ts.is_signed, ts.is_float,
                                    ts.scale, ts.offset), key
            if key in MENDED_LENGTHS:
                assert os_.length == MENDED_LENGTHS[key] != ts.length
                seen_mended.add(key)
            else:
                assert os_.length == ts.length, key
            if key in MENDED_UNITS:
                assert os_.unit == MENDED_UNITS[key] != ts.unit
            elif ts.unit:
                assert os_.unit == ts.unit, key
            if ts.choices:
                assert os_.choices is not None, key
                assert {int(k): str(v) for k, v in os_.choices.items()} == {
                    int(k): str(v) for k, v in ts.choices.items()}, key
    assert seen_mended == set(MENDED_LENGTHS)


_REF = _ref()
_DRIVE_NAMES = [m.name for m in DB.messages
                if m.name.startswith("Axis") and m.length and not m.name.endswith("Estop")]


@pytest.mark.parametrize("name", _DRIVE_NAMES)
@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_drive_frames_agree_with_official(name: str, data: st.DataObject) -> None:
    """Our frames decode with the official DBC to the same values, and vice versa."""
    assert _REF is not None
    ref_msg = _REF.get_message_by_name(name)
    ours = DB.get_message_by_name(name)
    values: dict[str, float | int] = {}
    for s in ref_msg.signals:
        if s.is_float:
            values[s.name] = data.draw(st.floats(width=32, allow_nan=False, allow_infinity=False))
        else:  # raw values within the official (narrower) width, so both files can carry it
            lo, hi = ((-(1 << (s.length - 1)), (1 << (s.length - 1)) - 1) if s.is_signed
                      else (0, (1 << s.length) - 1))
            raw = data.draw(st.integers(lo, hi))
            values[s.name] = raw if s.scale == 1 else ref_msg.get_signal_by_name(
                s.name).conversion.raw_to_scaled(raw)
    # Official -> ours: a command the official file encodes is understood by our codec.
    frame = ref_msg.encode(values, strict=False)
    fc = CODEC.odrive(name.split("_", 1)[1], ours.frame_id >> 5)
    assert fc.decode(frame)
    for key, val in values.items():
        assert getattr(fc.values, key) == val
    # Ours -> official.
    fc.reset_values()
    for key, val in values.items():
        setattr(fc.values, key, val)
    decoded = ref_msg.decode(bytes(fc.encode().data), decode_choices=False)
    assert decoded == values


def _choices(msg: str, sig: str) -> dict[int, str]:
    ch = DB.get_message_by_name(msg).get_signal_by_name(sig).choices
    assert ch is not None, (msg, sig)
    return {int(k): str(v) for k, v in ch.items()}


def test_value_tables_present() -> None:
    assert _choices("Axis0_Heartbeat", "Axis_State")[8] == "CLOSED_LOOP_CONTROL"
    assert _choices("Axis0_Heartbeat", "Axis_Error")[2048] == "WATCHDOG_TIMER_EXPIRED"
    assert _choices("Axis0_Set_Controller_Mode", "Control_Mode")[1] == "TORQUE_CONTROL"
    assert _choices("Axis0_Set_Controller_Mode", "Input_Mode")[1] == "PASSTHROUGH"
    for cmd, sig in (("Get_Motor_Error", "Motor_Error"), ("Get_Encoder_Error", "Encoder_Error"),
                     ("Get_Controller_Error", "Controller_Error")):
        assert _choices("Axis0_" + cmd, sig)[0] == "NONE"


def test_status_values_match_firmware_signals() -> None:
    st_msg = DB.get_message_by_name("CTRL_STATUS")
    states = _choices("CTRL_STATUS", "STATE")
    assert states == {0: "INIT", 1: "ARMING", 2: "RUNNING", 3: "SAFE", 4: "FAULT", 5: "STOPPING",
                      6: "DEGRADED"}
    assert states == {int(s): s.name for s in LifeState}
    faults = _choices("CTRL_STATUS", "FAULT_CODE")
    ours = {getattr(signals, n): n.removeprefix("FAULT_") for n in dir(signals)
            if n.startswith("FAULT_")}
    assert faults == ours
    assert st_msg.get_signal_by_name("FAULT_CODE").length == 16
    # Tilt-back has its own status bit (FAULT_CODE is full): bit 11, OVERRUN_CNT 7 bits.
    tilt = st_msg.get_signal_by_name("TILTBACK")
    assert (tilt.start, tilt.length) == (11, 1)
    assert _choices("CTRL_STATUS", "TILTBACK") == {0: "OFF", 1: "ACTIVE"}
    assert st_msg.get_signal_by_name("OVERRUN_CNT").length == 7
    assert sum(s.length for s in st_msg.signals) == 64


def test_imu_layout_as_specified() -> None:
    expect = {
        "IMU_TX1": (0x174, {"YAW_RATE": (0, 16), "YAW_RATE_STAT": (20, 4),
                            "TEMPERATURE": (24, 8), "AY": (32, 16), "MSG_CNT": (48, 4),
                            "AY_STAT": (52, 4), "CRC": (56, 8)}),
        "IMU_TX2": (0x178, {"ROLL_RATE": (0, 16), "ROLL_RATE_STAT": (20, 4), "AX": (32, 16),
                            "MSG_CNT": (48, 4), "AX_STAT": (52, 4), "CRC": (56, 8)}),
        "IMU_TX3": (0x17C, {"PITCH_RATE": (0, 16), "HW_INDEX": (16, 4),
                            "PITCH_RATE_STAT": (20, 4), "AZ": (32, 16), "MSG_CNT": (48, 4),
                            "AZ_STAT": (52, 4), "CRC": (56, 8)}),
    }
    for name, (fid, sigs) in expect.items():
        m = DB.get_message_by_name(name)
        assert m.frame_id == fid
        assert {s.name: (s.start, s.length) for s in m.signals} == sigs
        for s in m.signals:
            assert s.byte_order == "little_endian" and not s.is_signed
            if s.name.endswith("_RATE"):
                assert (s.scale, s.offset, s.unit) == (0.005, -163.84, "deg/s")
            if s.name in ("AX", "AY", "AZ"):
                assert (s.scale, s.offset, s.unit) == (0.000127465, -4.1768, "g")
    assert DB.get_message_by_name("IMU_TX1").get_signal_by_name("TEMPERATURE").offset == -50


def test_priorities() -> None:
    ids = {m.name: m.frame_id for m in DB.messages}
    drive_max = max(v for k, v in ids.items() if k.startswith("Axis"))
    assert drive_max < ids["IMU_TX1"] < ids["IMU_TX2"] < ids["IMU_TX3"] < ids["RIDER_CMD"]
    assert ids["RIDER_CMD"] < ids["CTRL_STATUS"] < ids["PLANT_TRUTH"]
    # SIM_SYNC, the lockstep sample marker (never on a vehicle's bus), ranks just below it.
    assert ids["PLANT_TRUTH"] == max(v for k, v in ids.items() if k != "SIM_SYNC")
    assert ids["SIM_SYNC"] == ids["PLANT_TRUTH"] + 1 == max(ids.values())


def test_vendored_reference_is_the_official_file() -> None:
    """tests/data holds the official file unchanged (tests/data/README.md gives its hash)."""
    import hashlib

    digest = hashlib.sha256(REFERENCE.read_bytes()).hexdigest()
    assert digest == "4db07a4cef0ee1a87cfbfc779cabd7db3176072c688a694e3b8842c2dd9bcb55"
    assert digest in (REFERENCE.parent / "README.md").read_text(encoding="utf-8")

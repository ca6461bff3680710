"""etwrv_can.ids against the DBC (parsed again here, apart from the cached copy ids.py read),
the one CTRL_STATUS state enum, fault_names(), and no CAN ID restated in the source."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from etwrv_can import ids
from etwrv_can.dbc import load_database
from etwrv_can.odrive import Cmd
from firmware_py import safety, signals
from firmware_py.signals import fault_names

REPO = Path(__file__).resolve().parent.parent
DB = load_database()  # a parse of its own, not the shared_database() that ids.py read


def _choices(message: str, signal: str) -> dict[int, str]:
    choices = DB.get_message_by_name(message).get_signal_by_name(signal).choices
    assert choices is not None, (message, signal)
    return {int(k): str(v) for k, v in choices.items()}


@pytest.mark.parametrize(("const", "message"), [
    ("IMU_TX1_ID", "IMU_TX1"), ("IMU_TX2_ID", "IMU_TX2"), ("IMU_TX3_ID", "IMU_TX3"),
    ("RIDER_CMD_ID", "RIDER_CMD"), ("CTRL_STATUS_ID", "CTRL_STATUS"),
    ("PLANT_TRUTH_ID", "PLANT_TRUTH"), ("SIM_SYNC_ID", "SIM_SYNC"),
])
def test_ids_are_the_dbc_frame_ids(const: str, message: str) -> None:
    assert getattr(ids, const) == DB.get_message_by_name(message).frame_id


def test_imu_ids_in_sample_order_and_unknown_names_are_named() -> None:
    assert tuple(DB.get_message_by_name(f"IMU_TX{i}").frame_id for i in (1, 2, 3)) == ids.IMU_IDS
    with pytest.raises(KeyError, match="NO_SUCH"):
        ids.frame_id("NO_SUCH")


def test_odrive_ids_are_the_dbc_axis_messages() -> None:
    """node << 5 | cmd for every command the DBC lists, for both axes it lists."""
    seen = 0
    for msg in DB.messages:
        m = re.fullmatch(r"Axis(\d+)_(\w+)", msg.name)
        if m is None:
            continue
        cmd = Cmd[m.group(2).upper()]
        assert ids.odrive_id(int(m.group(1)), cmd) == msg.frame_id, msg.name
        seen += 1
    assert seen >= 2 * 20
    assert ids.odrive_id(3, 0x2E) == 3 << ids.ODRIVE_CMD_BITS | 0x0E  # the cmd is masked


def test_life_state_is_the_dbc_value_table_and_shared() -> None:
    assert _choices("CTRL_STATUS", "STATE") == {int(s): s.name for s in ids.LifeState}
    assert safety.LifeState is ids.LifeState  # one enum, importable where it always was
    import plant_emulator.app as emulator_app

    assert emulator_app.LifeState is ids.LifeState


def test_fault_names_are_the_dbc_fault_code_table() -> None:
    table = _choices("CTRL_STATUS", "FAULT_CODE")
    names = fault_names()
    assert names == {bit: name.lower() for bit, name in table.items() if bit}
    assert list(names) == sorted(names)  # by bit
    assert names[signals.FAULT_FALL] == "fall"


def test_etwrv_fault_names_are_signals_fault_names() -> None:
    from etwrv.analysis import metrics
    from etwrv.runners import runfiles

    assert fault_names() == runfiles.FAULT_BITS
    assert {b: n for b, n in fault_names().items()
                                    if b != signals.FAULT_SATURATED} == metrics._FAULT_NAMES


_RESTATED = re.compile(
    r"\b0x(?:174|178|17c|1a0|300|7f0|7f1)\b|<<\s*5\s*\|", re.IGNORECASE)


def test_no_can_id_is_restated_in_the_packages() -> None:
    """The project's frame IDs and the CAN Simple arithmetic live in etwrv_can.ids only."""
    offenders = []
    for pkg in ("firmware_py", "plant_emulator", "etwrv", "etwrv_can"):
        for path in sorted((REPO / pkg).rglob("*.py")):
            if path.name == "ids.py" and path.parent.name == "etwrv_can":
                continue
            for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
                code = line.split("#", 1)[0]
                if _RESTATED.search(code) and '"""' not in line and "``" not in line:
                    offenders.append(f"{path.relative_to(REPO)}:{n}: {line.strip()}")
    assert not offenders, offenders

"""Every CAN ID the project uses, read from etwrv.dbc (never typed again), and the CTRL_STATUS
state enum that both processes share.

The IDs are read once, at import, from the DBC that the codec compiles (the same parsed
database: :func:`etwrv_can.dbc.shared_database`). ODrive CAN Simple IDs are
``node_id << ODRIVE_CMD_BITS | cmd`` (:func:`odrive_id`), the command IDs being
:class:`etwrv_can.odrive.Cmd` (checked against the DBC's ``Axis0_*`` messages by
tests/test_ids.py).

``LifeState`` is the DBC's ``CTRL_STATUS.STATE`` value table as an enum: the controller's
life cycle (firmware_py.safety) and what the emulator reads back (plant_emulator.app).
tests/test_ids.py checks names and values against the DBC.
"""

from __future__ import annotations

from enum import IntEnum
from typing import Final

from etwrv_can.codec import ODRIVE_CMD_BITS, ODRIVE_CMD_MASK
from etwrv_can.dbc import shared_database

__all__ = [
    "CTRL_STATUS_ID", "IMU_IDS", "IMU_TX1_ID", "IMU_TX2_ID", "IMU_TX3_ID", "ODRIVE_CMD_BITS",
    "ODRIVE_CMD_MASK", "PLANT_TRUTH_ID", "RIDER_CMD_ID", "SIM_SYNC_ID", "LifeState",
    "frame_id", "odrive_id",
]


def frame_id(name: str) -> int:
    """The arbitration ID of the DBC message ``name`` (KeyError naming it when absent)."""
    try:
        return int(shared_database().get_message_by_name(name).frame_id)
    except KeyError:
        raise KeyError(f"no message {name!r} in the DBC") from None


IMU_TX1_ID: Final = frame_id("IMU_TX1")
IMU_TX2_ID: Final = frame_id("IMU_TX2")
IMU_TX3_ID: Final = frame_id("IMU_TX3")  # the last frame of a sample
IMU_IDS: Final = (IMU_TX1_ID, IMU_TX2_ID, IMU_TX3_ID)
RIDER_CMD_ID: Final = frame_id("RIDER_CMD")
CTRL_STATUS_ID: Final = frame_id("CTRL_STATUS")
PLANT_TRUTH_ID: Final = frame_id("PLANT_TRUTH")  # emulator only: the plant's true state
SIM_SYNC_ID: Final = frame_id("SIM_SYNC")  # lockstep only: the emulator's end-of-sample marker


def odrive_id(node_id: int, cmd: int) -> int:
    """CAN Simple arbitration ID of command ``cmd`` (an ``etwrv_can.odrive.Cmd``) of a node
    (no range check: the codec refuses nodes that collide, ``Codec.odrive``)."""
    return node_id << ODRIVE_CMD_BITS | (cmd & ODRIVE_CMD_MASK)


class LifeState(IntEnum):
    """The controller's life-cycle states, CTRL_STATUS.STATE (the DBC's value table)."""

    INIT = 0
    ARMING = 1
    RUNNING = 2
    SAFE = 3
    FAULT = 4
    STOPPING = 5
    DEGRADED = 6

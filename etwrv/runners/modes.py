"""How a scenario runs: the one set of run modes of ``etwrv run``, ``etwrv compare`` and
``etwrv faults``.

The two bus modes are the emulator's (``plant_emulator.app.MODES``: plant_emulator cannot import
etwrv, so tests/test_modes.py ties the two together). argparse takes the plain names
(``MODE_NAMES``, ``BUS_MODE_NAMES``): its error message shows each choice's repr.
"""

from __future__ import annotations

from enum import StrEnum
from typing import Final


class Mode(StrEnum):
    """A run mode."""

    INPROCESS = "inprocess"  # one process, no bus
    LOCKSTEP = "lockstep"  # two processes on a bus, the emulator is the clock
    REALTIME = "realtime"  # two processes on a bus, each on its own clock


BUS_MODES: Final = (Mode.LOCKSTEP, Mode.REALTIME)  # the two-process modes
DEFAULT_MODE: Final = Mode.LOCKSTEP  # etwrv run's
MODE_NAMES: Final = tuple(mode.value for mode in Mode)
BUS_MODE_NAMES: Final = tuple(mode.value for mode in BUS_MODES)

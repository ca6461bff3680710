"""The one set of run modes (etwrv.runners.modes): the bus modes are the emulator's, and every
command line takes its choices and defaults from it."""

from __future__ import annotations

import argparse

import pytest

from etwrv.cli import build_parser
from etwrv.runners.modes import BUS_MODE_NAMES, BUS_MODES, DEFAULT_MODE, MODE_NAMES, Mode
from plant_emulator.app import MODES as EMULATOR_MODES


def test_the_bus_modes_are_the_emulators() -> None:
    """plant_emulator cannot import etwrv: this ties its MODES to etwrv's two-process modes."""
    assert set(BUS_MODES) == set(EMULATOR_MODES)
    assert set(MODE_NAMES) == {Mode.INPROCESS, *EMULATOR_MODES}


def _mode_action(command: str) -> argparse.Action:
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    parser = sub.choices[command]
    return next(a for a in parser._actions if "--mode" in a.option_strings)


@pytest.mark.parametrize(("command", "choices", "default"), [
    ("run", MODE_NAMES, DEFAULT_MODE),
    ("compare", MODE_NAMES, Mode.INPROCESS),
    ("faults", BUS_MODE_NAMES, Mode.LOCKSTEP),
])
def test_every_command_reads_its_modes_from_the_enum(command: str, choices: tuple[str, ...],
                                                     default: Mode) -> None:
    action = _mode_action(command)
    assert tuple(action.choices or ()) == choices
    assert all(type(c) is str for c in action.choices or ())  # plain names for argparse
    assert action.default == default


def test_a_bad_mode_names_the_choices_plainly(capsys: pytest.CaptureFixture[str]) -> None:
    """argparse shows each choice's repr: the names, not <Mode.LOCKSTEP: 'lockstep'>."""
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(["run", "fig4", "--mode", "warp"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "choose from 'inprocess', 'lockstep', 'realtime'" in err and "<Mode" not in err

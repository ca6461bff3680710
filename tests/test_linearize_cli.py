"""`etwrv linearize`: text and --json output, load options, bad input."""

from __future__ import annotations

import json

import pytest

from etwrv.cli import main
from plant_emulator.linearize import linearize
from plant_emulator.params import VehicleParams

KEYS = ("A22", "A23", "A43", "A66", "B2", "B4", "B6")


def _last_json(capsys: pytest.CaptureFixture[str]) -> dict:
    out = capsys.readouterr().out.strip().splitlines()
    return json.loads(out[-1])


def test_json_without_options_is_table_i_without_load(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["linearize", "--json"]) == 0
    data = _last_json(capsys)
    lin = linearize(VehicleParams()).as_dict()
    for key in KEYS:
        assert data[key] == pytest.approx(lin[key], rel=1e-15)
    assert isinstance(data["convention"], str) and data["convention"]
    assert data["A23"] < 0 < data["A43"] and data["B4"] < 0 < data["B2"] and data["B6"] > 0


def test_load_options_change_the_pitch_coefficients(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["linearize", "--load-kg", "20", "--json"]) == 0
    at_cg = _last_json(capsys)
    assert main(["linearize", "--load-kg", "20", "--load-height-m", "1.5", "--json"]) == 0
    high = _last_json(capsys)
    ref = linearize(VehicleParams().with_load(20.0)).as_dict()
    for key in KEYS:
        assert at_cg[key] == pytest.approx(ref[key], rel=1e-15)
    assert high["A43"] != at_cg["A43"]
    assert high["A66"] == at_cg["A66"]  # a load on the chassis axis leaves the yaw inertia


def test_text_output_lists_the_coefficients(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["linearize"]) == 0
    out = capsys.readouterr().out
    for key in KEYS:
        assert f"  {key}" in out


def test_bad_load_is_a_clear_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["linearize", "--load-kg", "-5"]) == 2
    err = capsys.readouterr().err
    assert "--load-kg: must be >= 0" in err and "Traceback" not in err  # the flag typed

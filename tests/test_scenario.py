"""Scenario files: one schema and validator for both processes; round trip; strict errors a
user can act on (file, key path, what is allowed); the reference page matches the schema."""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from tool_module import load_tool

from plant_emulator import scenario_schema as schema
from plant_emulator.drive import DriveParams
from plant_emulator.imu import ImuParams
from plant_emulator.params import VehicleParams
from plant_emulator.scenario import (
    ScenarioError,
    from_document,
    load_scenario,
    shipped_scenarios,
)

REPO = Path(__file__).resolve().parent.parent

MINIMAL = """duration_s = 2.0
[plant]
[initial]
[speed_cmd]
kind = "steps"
times_s = [1.0]
values = [0.5]
"""


def test_shipped_fig3_and_fig4() -> None:
    assert {"fig3", "fig4"} <= set(shipped_scenarios())
    s3 = load_scenario("fig3")
    assert s3.duration_s == 16.0
    assert s3.initial.pitch_rad == math.radians(-3.8)
    assert [s3.speed_cmd_m_s(t) for t in (0.0, 3.99, 4.0, 7.99, 8.0)] == [0.8, 0.8, 0.0, 0.0, 0.8]
    assert s3.speed_step_times_s() == (0.0, 4.0, 8.0, 12.0)
    assert s3.vehicle_params().load_mass_kg == 20.0
    assert s3.vehicle_params().ground_friction == 0.03
    assert s3.disturbance_paper(1.0) == (0.5, 0.5, 0.0)
    s4 = load_scenario("fig4")
    assert s4.yaw_ref_rad(0.0) == pytest.approx(-math.pi / 4)
    assert s4.disturbance_paper(0.0) == (0.0, 0.0, 0.5)
    assert s4.speed_step_times_s() == ()


@pytest.mark.parametrize("name", ["fig3", "fig4"])
def test_document_round_trip(name: str, tmp_path: Path) -> None:
    """to_document() -> JSON file -> load_scenario gives the same scenario, float for float
    (what the emulator process plays is what etwrv validated)."""
    s = load_scenario(name)
    assert from_document(s.to_document()) == s
    path = tmp_path / "scenario.json"
    path.write_text(json.dumps(s.to_document(), indent=1))
    back = load_scenario(path)
    assert back == s
    assert back.initial.pitch_rad == s.initial.pitch_rad
    assert back.vehicle_params() == s.vehicle_params()
    assert back.imu_params() == s.imu_params()
    heavy = s.with_plant(load_mass_kg=40.0)
    assert load_scenario(_write_json(tmp_path, heavy.to_document())).vehicle_params() \
        .load_mass_kg == 40.0


def _write_json(tmp_path: Path, doc: dict[str, Any]) -> Path:
    path = tmp_path / "derived.json"
    path.write_text(json.dumps(doc))
    return path


def test_load_by_path_and_defaults(tmp_path: Path) -> None:
    p = tmp_path / "mine.toml"
    p.write_text(MINIMAL)
    s = load_scenario(p)
    assert s.name == "mine" and s.speed_cmd_m_s(0.5) == 0.0 and s.speed_cmd_m_s(1.5) == 0.5
    assert s.vehicle_params() == VehicleParams() and s.drive_params() == DriveParams()
    assert s.imu_params() == ImuParams() and s.yaw_ref_rad(3.0) == 0.0
    assert (s.seed, s.control_rate_hz, s.faults) == (1, 500.0, ())


def _bad(tmp_path: Path, text: str) -> str:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    message = str(info.value)
    assert message.startswith(f"{path}: "), message
    assert "Traceback" not in message and "__init__" not in message, message
    assert "VehicleParams(" not in message and "keyword argument" not in message, message
    return message


@pytest.mark.parametrize(
    ("edit", "key_path", "must_say"),
    [
        ((MINIMAL.replace("[plant]", "[plant]\nload_mas_kg = 20.0"), "plant.load_mas_kg",
          ("unknown key (did you mean load_mass_kg?", "chassis_mass_kg"))),
        ((MINIMAL.replace("[plant]\n", ""), "plant", ("missing table [plant]", "required"))),
        ((MINIMAL.replace("[initial]\n", ""), "initial", ("missing table [initial]",))),
        ((MINIMAL.split("[speed_cmd]")[0], "speed_cmd", ("missing table [speed_cmd]",))),
        ((MINIMAL.replace("duration_s = 2.0\n", ""), "duration_s", ("missing", "> 0", "s"))),
        ((MINIMAL.replace("duration_s = 2.0", "duration_s = -1.0"), "duration_s",
          ("> 0", "-1.0"))),
        ((MINIMAL + "[yaw_ref]\nkind = \"sine\"\n", "yaw_ref.kind",
          ("constant", "square", "steps"))),
        ((MINIMAL.replace('kind = "steps"\ntimes_s = [1.0]\nvalues = [0.5]',
                          'kind = "square"\nlow = 0\nhigh = 1\nperiod_s = 0'),
          "speed_cmd.period_s", ("> 0",))),
        ((MINIMAL.replace('kind = "steps"\ntimes_s = [1.0]\nvalues = [0.5]',
                          'kind = "square"\nlow = 0\nhigh = 1\nperiod_s = 2\nstart_high = 1'),
          "speed_cmd.start_high", ("true or false",))),
        ((MINIMAL.replace("times_s = [1.0]", "times_s = []").replace("[0.5]", "[]"),
          "speed_cmd.times_s", ("non-empty",))),
        ((MINIMAL.replace("values = [0.5]", "values = [0.5, 1.0]"), "speed_cmd.values",
          ("per entry of times_s", "got 2 for 1"))),
        ((MINIMAL.replace("values = [0.5]", "values = [0.5]\nperiod_s = 3"),
          "speed_cmd.period_s", ("unknown key", "times_s", "values", "value"))),
        ((MINIMAL.replace("[initial]", "[initial]\npitch_deg = 45.0"), "initial.pitch_deg",
          ("(-30, 30)", "deg"))),
        ((MINIMAL.replace("[plant]", "[plant]\nload_mass_kg = -5.0"), "plant.load_mass_kg",
          (">= 0", "kg"))),
        ((MINIMAL + "[disturbance]\nf7 = 1.0\n", "disturbance.f7", ("f2", "f4", "f6"))),
        ((MINIMAL.replace("duration_s = 2.0", "duration_s = 2.0\nseed = 1.5"), "seed",
          ("integer",))),
        ((MINIMAL.replace("duration_s = 2.0", "duration_s = 2.0\nextra = 1"), "extra",
          ("unknown key", "duration_s", "speed_cmd"))),
        ((MINIMAL + "[sensors.imu]\ngyro_bias_rad_s = [0.1, 0.2]\n",
          "sensors.imu.gyro_bias_rad_s", ("3 components",))),
        ((MINIMAL + "[sensors.drive]\ncounts_per_rev = 0\n", "sensors.drive.counts_per_rev",
          ("> 0",))),
        ((MINIMAL + "[sensors]\nnoise = \"yes\"\n", "sensors.noise", ("true or false",))),
        ((MINIMAL.replace("[plant]\n", "").replace("duration_s = 2.0",
                                                    "duration_s = 2.0\nplant = 3"),
          "plant", ("must be a table",))),
    ],
)
def test_errors_name_file_key_and_what_is_allowed(
    tmp_path: Path, edit: str, key_path: str, must_say: tuple[str, ...]
) -> None:
    message = _bad(tmp_path, edit)
    assert message.split(": ")[1] == key_path, message
    for text in must_say:
        assert text in message, (text, message)


def test_unknown_name_and_unreadable_files(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match=r"^fig99: unknown scenario \(shipped: fig3, fig4"):
        load_scenario("fig99")
    assert "not valid TOML" in _bad(tmp_path, "duration_s = = 3")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ScenarioError, match=r"bad\.json: not valid JSON"):
        load_scenario(bad)
    with pytest.raises(ScenarioError, match="cannot read the file"):
        load_scenario(tmp_path / "absent.toml")


def test_emulator_cli_rejects_a_bad_scenario_with_the_same_line(tmp_path: Path) -> None:
    """Both processes use the one validator: etwrv-emulator prints the message etwrv raises."""
    path = tmp_path / "typo.toml"
    path.write_text(MINIMAL.replace("[plant]", "[plant]\nload_mas_kg = 20.0"))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    run = subprocess.run([sys.executable, "-m", "plant_emulator", "--scenario", str(path)],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 2
    assert run.stderr.strip() == f"etwrv-emulator: error: {info.value}"


def test_every_dataclass_field_has_a_schema_key_with_its_default_and_range() -> None:
    """The schema's keys are the parameter dataclasses' fields, and each dataclass rejects a
    value just outside the range the schema documents (the two checks agree)."""
    for section, cls in ((schema.PLANT, VehicleParams), (schema.IMU, ImuParams),
                         (schema.DRIVE, DriveParams)):
        fields = {f.name: f.default for f in dataclasses.fields(cls)}
        assert [k.name for k in section.keys] == list(fields), section.path
        for key in section.keys:
            assert key.default == fields[key.name] or key.default is None
            outside = key.gt if key.gt is not None else (
                key.ge - 1e-9 if key.ge is not None else None)
            if outside is not None:
                bad = int(outside) if key.kind == "integer" else outside
                with pytest.raises(ValueError):
                    cls(**{key.name: bad})
                with pytest.raises(schema.KeyPathError):
                    key.check(bad, key.name)


def _reference_module() -> Any:
    return load_tool("scenario_reference")


def test_reference_page_is_the_schema() -> None:
    """docs/scenarios.md holds exactly what tools/scenario_reference.py renders."""
    ref = _reference_module()
    page = (REPO / "docs" / "scenarios.md").read_text(encoding="utf-8")
    assert ref.render() in page, "stale: run python tools/scenario_reference.py"
    for section in schema.SECTIONS:
        for key in (*section.keys, *(k for _, ks in section.variants for k in ks)):
            assert f"| `{key.name}` |" in page


def test_reference_page_fails_when_the_schema_gains_a_key(monkeypatch: pytest.MonkeyPatch
                                                           ) -> None:
    ref = _reference_module()
    page = (REPO / "docs" / "scenarios.md").read_text(encoding="utf-8")
    extra = schema.Key("new_key_m", "number", "m", "a key the page does not have", 0.0)
    grown = dataclasses.replace(schema.INITIAL, keys=(*schema.INITIAL.keys, extra))
    monkeypatch.setattr(schema, "SECTIONS", tuple(
        grown if s is schema.INITIAL else s for s in schema.SECTIONS))
    assert ref.render() not in page


def test_shipped_files_are_complete_documents() -> None:
    """Each shipped file names every required table itself (nothing filled in silently)."""
    import tomllib
    from importlib.resources import files

    for name in shipped_scenarios():
        doc = tomllib.loads((files("plant_emulator.scenarios") / f"{name}.toml").read_text())
        for section in schema.SECTIONS:
            if section.required and section.path:
                assert section.path in doc, (name, section.path)
        broken = copy.deepcopy(doc)
        del broken["speed_cmd"]
        with pytest.raises(ScenarioError, match="speed_cmd"):
            from_document(broken, source=name)


def test_faults_round_trip_and_errors_name_the_file(tmp_path: Path) -> None:
    """[[faults]] (contract 2): parsed by plant_emulator.faults, written back by to_document(),
    and its errors carry the file name and the key path."""
    pytest.importorskip("plant_emulator.faults", reason="fault injection not in this tree")
    text = MINIMAL + ('[[faults]]\nkind = "gap"\ntarget = "imu"\nstart_s = 1.0\n'
                      'duration_s = 0.1\n')
    path = tmp_path / "faulty.toml"
    path.write_text(text)
    s = load_scenario(path)
    assert len(s.faults) == 1 and s.faults[0].kind == "gap"
    assert load_scenario(_write_json(tmp_path, s.to_document())) == s
    message = _bad(tmp_path, text.replace("duration_s = 0.1", "duration_s = -1.0"))
    assert message.split(": ")[1] == "faults[0].duration_s", message

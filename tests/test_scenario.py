"""Scenario files: the shipped ones load; invalid ones give errors naming the field."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from etwrv.scenario import ScenarioError, load_scenario, parse_scenario, shipped_scenarios


def test_shipped_fig3_and_fig4() -> None:
    assert {"fig3", "fig4"} <= set(shipped_scenarios())
    s3 = load_scenario("fig3")
    assert s3.duration_s == 16.0
    assert s3.initial.pitch_rad == pytest.approx(math.radians(-3.8))
    assert [s3.speed_cmd_m_s(t) for t in (0.0, 3.99, 4.0, 7.99, 8.0)] == [0.8, 0.8, 0.0, 0.0, 0.8]
    assert s3.speed_step_times_s() == (0.0, 4.0, 8.0, 12.0)
    assert s3.vehicle_params().load_mass_kg == 20.0
    assert s3.vehicle_params().ground_friction == 0.03
    assert s3.disturbance_paper(1.0) == (0.5, 0.5, 0.0)
    s4 = load_scenario("fig4")
    assert s4.yaw_ref_rad(0.0) == pytest.approx(-math.pi / 4)
    assert s4.disturbance_paper(0.0) == (0.0, 0.0, 0.5)
    assert s4.speed_step_times_s() == ()


def test_load_by_path(tmp_path: Path) -> None:
    p = tmp_path / "mine.toml"
    p.write_text('duration_s = 2.0\n[speed_cmd]\nkind = "steps"\ntimes_s = [1.0]\nvalues = [0.5]\n')
    s = load_scenario(p)
    assert s.name == "mine" and s.speed_cmd_m_s(0.5) == 0.0 and s.speed_cmd_m_s(1.5) == 0.5


@pytest.mark.parametrize(
    ("doc", "field"),
    [
        ({}, "duration_s"),
        ({"duration_s": -1.0}, "duration_s"),
        ({"duration_s": 1.0, "speed_cmd": {"kind": "square", "low": 0, "high": 1,
                                           "period_s": 0}}, "speed_cmd.period_s"),
        ({"duration_s": 1.0, "speed_cmd": {"kind": "sine"}}, "speed_cmd.kind"),
        ({"duration_s": 1.0, "yaw_ref": {"kind": "constant", "value": "x"}}, "yaw_ref.value"),
        ({"duration_s": 1.0, "initial": {"pitch_deg": 45.0}}, "initial.pitch_deg"),
        ({"duration_s": 1.0, "plant": {"load_mass_kg": -5.0}}, "plant."),
        ({"duration_s": 1.0, "plant": {"no_such_field": 1.0}}, "plant."),
        ({"duration_s": 1.0, "disturbance": {"f7": 1.0}}, "disturbance.f7"),
        ({"duration_s": 1.0, "seed": 1.5}, "seed"),
        ({"duration_s": 1.0, "extra": 1}, "extra"),
    ],
)
def test_invalid_documents_name_the_field(doc: dict[str, object], field: str) -> None:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(doc, name="bad")
    assert str(info.value).startswith(field)


def test_unknown_name_and_bad_toml(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="unknown scenario"):
        load_scenario("fig99")
    p = tmp_path / "x.toml"
    p.write_text("duration_s = = 3")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(p)

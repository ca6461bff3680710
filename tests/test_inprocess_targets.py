"""Closed-loop targets of the in-process runs (true plant behind the sensor and drive models).

Targets (issue 4): balanced; max |pitch| ≤ 10°; speed settle ≤ 3.0 s; speed RMS error ≤ 0.03 m/s;
yaw settle ≤ 2.0 s; |torque| ≤ 50 N·m; FWNN no worse than FBFN. All three controllers meet them
on the shipped seeds; FWNN against FBFN and the same targets over 40 noise seeds:
tests/test_fwnn_vs_fbfn.py. fig3's pitch peak is 9.83–9.92° (shipped seed): f2 = f4 = 0.5 alone
need a 7.6° lean, braking within 3 s about 2° more (tests/test_control_braking_bound.py).
"""

from __future__ import annotations

import functools
from typing import Any

import pytest

from etwrv.analysis.metrics import METRIC_KEYS, compute_metrics
from etwrv.runners.inprocess import run_inprocess
from plant_emulator.scenario import load_scenario

pytestmark = pytest.mark.slow

CASES = {"nominal": {}, "load40": {"load_mass_kg": 40.0}, "friction005": {"ground_friction": 0.05}}


@functools.cache
def metrics(scenario: str, controller: str, case: str = "nominal") -> dict[str, Any]:
    sc = load_scenario(scenario)
    if CASES[case]:
        sc = sc.with_plant(**CASES[case])
    result = run_inprocess(sc, controller)
    return compute_metrics(result.trace, sc, "inprocess", controller, faults=result.faults)


def _common(m: dict[str, Any]) -> None:
    assert set(m) == set(METRIC_KEYS)
    assert m["balanced"] is True
    assert m["faults"] == []
    assert m["max_abs_torque_nm"] <= 50.0


@pytest.mark.parametrize("case", list(CASES))
def test_fwnn_fig3(case: str) -> None:
    m = metrics("fig3", "fwnn", case)
    _common(m)
    assert m["speed_settle_s_max"] <= 3.0
    assert m["speed_rms_err_m_s"] <= 0.03
    assert m["yaw_settle_s"] <= 2.0
    assert m["max_abs_pitch_deg"] <= 10.0


@pytest.mark.parametrize("case", list(CASES))
def test_fwnn_fig4(case: str) -> None:
    m = metrics("fig4", "fwnn", case)
    _common(m)
    assert m["yaw_settle_s"] <= 2.0
    assert m["max_abs_pitch_deg"] <= 10.0
    assert m["speed_rms_err_m_s"] <= 0.03
    assert m["max_abs_torque_nm"] < 50.0  # the saturated yaw surface does not hit the limit


@pytest.mark.parametrize("scenario", ["fig3", "fig4"])
def test_fbfn(scenario: str) -> None:
    m = metrics(scenario, "fbfn")
    _common(m)
    assert m["yaw_settle_s"] <= 2.0
    assert m["speed_rms_err_m_s"] <= 0.03
    assert m["max_abs_pitch_deg"] <= 10.0
    if scenario == "fig3":
        assert m["speed_settle_s_max"] <= 3.0


@pytest.mark.parametrize("scenario", ["fig3", "fig4"])
def test_lqr(scenario: str) -> None:
    m = metrics(scenario, "lqr")
    _common(m)
    assert m["yaw_settle_s"] <= 2.0
    assert m["speed_rms_err_m_s"] <= 0.03
    assert m["max_abs_pitch_deg"] <= 10.0
    if scenario == "fig3":
        assert m["speed_settle_s_max"] <= 3.0  # 2.82 s; over noise seeds 3.0-3.6 s in 3 of 36

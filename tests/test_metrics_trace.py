"""Trace CSV round trip, metric definitions on synthetic traces, and the `etwrv run` command."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from etwrv.analysis.metrics import METRIC_KEYS, compute_metrics, settle_time_s
from etwrv.analysis.trace import COLUMNS, Trace
from etwrv.cli import main
from plant_emulator.scenario import load_scenario


def _synthetic(tau_s: float) -> Trace:
    sc = load_scenario("fig3")
    tr = Trace(16)
    for k in range(8000):
        t = k / 500.0
        vc = sc.speed_cmd_m_s(t)
        prev = 0.8 if vc == 0.0 else 0.0
        if t < 4.0:
            prev = 0.0
        v = vc + (prev - vc) * math.exp(-(t % 4.0) / tau_s)
        tr.append([t, vc, v, 0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, -2.0, 0.0, 0.0, 0.0, 0.0])
    return tr


def test_metrics_on_first_order_response() -> None:
    sc = load_scenario("fig3")
    m = compute_metrics(_synthetic(0.5), sc, "inprocess", "fwnn")
    assert list(m) == list(METRIC_KEYS)
    assert m["speed_settle_s_max"] == pytest.approx(0.5 * math.log(0.8 / 0.04), abs=0.01)
    assert m["balanced"] is True and m["max_abs_torque_nm"] == 2.0 and m["cycles"] == 8000
    assert m["yaw_settle_s"] == 0.0 and m["faults"] == []


def test_settle_time_definition() -> None:
    t = np.arange(0.0, 1.0, 0.1)
    err = np.array([1.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    assert settle_time_s(t, err, 0.5, 0.0) == pytest.approx(0.4)


def test_trace_csv_round_trip(tmp_path: Path) -> None:
    tr = _synthetic(0.3)
    tr.write_csv(tmp_path / "t.csv")
    back = Trace.read_csv(tmp_path / "t.csv")
    assert back.columns == COLUMNS and np.array_equal(back.data, tr.data)
    (tmp_path / "bad.csv").write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match="header"):
        Trace.read_csv(tmp_path / "bad.csv")


def test_run_command_writes_outputs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    assert main(["run", "fig4", "--mode", "inprocess", "--out", str(out), "--json"]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    metrics = json.loads(last)
    assert list(metrics) == list(METRIC_KEYS) and metrics["scenario"] == "fig4"
    for name in ("metrics.json", "trace.csv", "plot.png"):
        assert (out / name).stat().st_size > 0

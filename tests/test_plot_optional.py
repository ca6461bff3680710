"""matplotlib is the optional `plot` extra: without it a run still writes its metrics and trace."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import etwrv.analysis.plot
from etwrv.cli import main


def test_run_without_matplotlib_writes_metrics_and_says_why_no_plot(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(etwrv.analysis.plot, "plotting_available", lambda: False)
    out = tmp_path / "run"
    assert main(["run", "fig4", "--mode", "inprocess", "--out", str(out), "--json"]) == 0
    captured = capsys.readouterr()
    assert "pip install 'etwrv[plot]'" in captured.err
    assert json.loads(captured.out.strip().splitlines()[-1])["balanced"] is True
    assert (out / "metrics.json").is_file() and (out / "trace.csv").is_file()
    assert not (out / "plot.png").exists()


def test_run_with_matplotlib_writes_the_plot(tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert main(["run", "fig4", "--mode", "inprocess", "--out", str(out)]) == 0
    assert (out / "plot.png").stat().st_size > 10_000

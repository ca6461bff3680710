"""tools/stall_replay.py: its errors are one line with exit 2, a folder without a run's files is
skipped and counted, and the figures safety.md quotes are the committed output's."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from tool_module import load_tool

ROOT = Path(__file__).resolve().parents[1]


def test_bad_cap_and_empty_folders(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    tool = load_tool("stall_replay")
    assert tool.main([str(tmp_path), "--cap-s", "0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--cap-s must be > 0" in err
    assert tool.main([str(tmp_path)]) == 0
    assert "0 runs, 1 skipped" in capsys.readouterr().out


def test_safety_md_quotes_the_committed_output() -> None:
    out = (ROOT / "docs" / "data" / "stall-replay-2026-12-17.txt").read_text()
    page = (ROOT / "docs" / "safety.md").read_text()
    figures = {}
    for line in out.splitlines():
        m = re.search(r"cap ([\d.]+) s: (\d+) late cycles .* median ([\d.]+)°, p90 ([\d.]+)°",
                      line)
        if m:
            figures[float(m.group(1))] = (m.group(3), m.group(4))
    assert set(figures) == {1.0, 0.004, 0.002}
    for cap, words in ((1.0, "without a cap (1 s)"), (0.004, "at 4 ms"), (0.002, "at 2 ms")):
        median, p90 = figures[cap]
        assert f"{median}° / {p90}° {words}" in " ".join(page.split()), cap
    assert "134 runs" in out and "134 real-time run folders" in " ".join(page.split())

"""docs/results.md is what tools/results_table.py renders from the committed `etwrv compare` runs
in docs/data/, and each run says where it came from."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

from tool_module import load_tool

REPO = Path(__file__).resolve().parent.parent
DATA = REPO / "docs" / "data"


def _tool() -> Any:
    return load_tool("results_table")


def test_page_is_the_committed_runs() -> None:
    page = (REPO / "docs" / "results.md").read_text(encoding="utf-8")
    assert page == _tool().page(), "stale: run python tools/results_table.py doc"


def test_every_run_names_its_command_date_machine_and_load() -> None:
    files = sorted(DATA.glob("compare-*.json"))
    assert files
    for path in files:
        run = json.loads(path.read_text(encoding="utf-8"))
        assert run["command"] == f"etwrv compare {run['scenario']} --mode {run['mode']}"
        assert path.name.startswith(f"compare-{run['scenario']}-{run['mode']}-")
        assert run["machine"]["nproc"] and run["machine"]["cpu"], path.name
        assert run["load"]["loadavg_1m"]["max"] >= run["load"]["loadavg_1m"]["min"]
        assert {m["controller"] for m in run["compare"]} == {"fwnn", "fbfn", "lqr"}


def test_a_changed_run_changes_the_page(tmp_path: Path) -> None:
    tool = _tool()
    files = sorted(DATA.glob("compare-*.json"))
    for path in files:
        shutil.copy2(path, tmp_path / path.name)
    assert tool.page(tmp_path) == tool.page()
    run = json.loads(files[0].read_text(encoding="utf-8"))
    run["compare"][0]["max_abs_pitch_deg"] = 12.3456
    run["compare"][0]["balanced"] = False
    (tmp_path / files[0].name).write_text(json.dumps(run), encoding="utf-8")
    changed = tool.page(tmp_path)
    assert changed != tool.page()
    assert "| **no** | 12.346 |" in changed
    # One table per run, one row per controller.
    assert changed.count("| scenario | controller |") == len(files)


def test_folder_table_is_the_same_renderer(tmp_path: Path) -> None:
    tool = _tool()
    first = json.loads(sorted(DATA.glob("compare-*.json"))[0].read_text(encoding="utf-8"))
    (tmp_path / "compare.json").write_text(json.dumps(first["compare"]), encoding="utf-8")
    assert tool.render([tmp_path]) == tool.table(first["compare"])
    assert "balanced" not in tool.render([tmp_path], balanced=False).splitlines()[0]

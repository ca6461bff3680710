"""docs/benchmarks.md holds exactly what tools/bench_doc.py renders from the committed
`etwrv bench --json` runs in docs/data/ (one run per row), and each run says where it came from."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

from tool_module import load_tool

REPO = Path(__file__).resolve().parent.parent
DATA = REPO / "docs" / "data"


def _tool() -> Any:
    return load_tool("bench_doc")


def _page() -> str:
    return (REPO / "docs" / "benchmarks.md").read_text(encoding="utf-8")


def test_page_is_the_committed_runs() -> None:
    tool = _tool()
    section = tool.render()
    assert section in _page(), "stale: run python tools/bench_doc.py"
    assert _page().count(tool.BEGIN) == 1 and _page().count(tool.END) == 1


def test_every_run_names_its_command_date_machine_and_load() -> None:
    files = sorted(DATA.glob("bench-*.json"))
    assert files
    for path in files:
        run = json.loads(path.read_text(encoding="utf-8"))
        words = run["command"].split()
        if words[0].startswith("PYTHONPATH="):  # a compiled build in front of the package
            assert run["bench"]["native_modules"], path.name
            words = words[1:]
        assert words[:2] == ["etwrv", "bench"] and "--json" in words, path.name
        assert run["date_start"].startswith(path.name[len("bench-"):len("bench-") + 10])
        assert run["machine"]["nproc"] and run["machine"]["cpu"], path.name
        assert run["load"].get("loadavg_1m") or run["load"].get("note"), path.name
        assert run["bench"]["step_us"]["float"]["median"] > 0.0, path.name


def test_one_row_per_run_and_a_new_run_changes_the_page(tmp_path: Path) -> None:
    tool = _tool()
    for path in DATA.glob("bench-*.json"):
        shutil.copy2(path, tmp_path / path.name)
    n_runs = len(list(tmp_path.glob("bench-*.json")))
    section = tool.render(tmp_path)
    for name in (p.name for p in tmp_path.glob("bench-*.json")):
        assert section.count(f"(data/{name})") == 1
    # Three tables of one row per run (the date cell starts each row).
    first = json.loads(sorted(tmp_path.glob("bench-*.json"))[0].read_text(encoding="utf-8"))
    date_cell = "| " + tool._date(first) + " |"
    assert section.count(date_cell) == 3
    # One more run, with another float step: the committed page no longer matches.
    run: dict[str, Any] = json.loads(json.dumps(first))
    run["date_start"], run["date_end"] = "2099-01-01T00:00:00Z", "2099-01-01T00:05:00Z"
    run["bench"]["step_us"]["float"]["median"] = 12.345
    (tmp_path / "bench-2099-01-01T000000Z.json").write_text(json.dumps(run), encoding="utf-8")
    grown = tool.render(tmp_path)
    assert grown not in _page()
    assert "12.3 µs (met)" in grown and f"of {n_runs + 1} |" in grown


def test_splice_replaces_only_the_section() -> None:
    tool = _tool()
    page = f"prose before\n{tool.BEGIN}\nold\n{tool.END}\nprose after\n"
    out = tool.splice(page, f"{tool.BEGIN}\nnew\n{tool.END}")
    assert out == f"prose before\n{tool.BEGIN}\nnew\n{tool.END}\nprose after\n"


def test_details_are_parsed_from_stderr() -> None:
    tool = _tool()
    stderr = ("bench: lockstep fig4 over the default bus, and the raw echo ...\n"
              "                           echo_cycles_per_s: 2288\n"
              "              realtime.naive_rate_hz: 358.1\n")
    assert tool.parse_details(stderr) == {"echo_cycles_per_s": "2288",
                                          "realtime.naive_rate_hz": "358.1"}

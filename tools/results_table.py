#!/usr/bin/env python3
"""The `etwrv compare` tables, rendered from compare.json, so that no number in them is typed by
hand:

    python tools/results_table.py FOLDER...           # print the table of `etwrv compare` folders
    python tools/results_table.py record SCENARIO MODE   # run `etwrv compare`, keep it, render
    python tools/results_table.py doc                 # re-render docs/results.md

``record`` runs ``etwrv compare SCENARIO --mode MODE`` in a scratch folder while sampling the
load (tools/docrun.py), and commits its compare.json as
docs/data/compare-SCENARIO-MODE-<UTC start>.json with the command, the dates, the commit, the
machine and the load. docs/results.md is rendered from every such file (one row per scenario and
controller of each run); tests/test_results_doc.py fails when the page differs from ``page()``.
``--no-balanced`` leaves the "balanced" column out of the printed table.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from docrun import ROOT, run_recorded, stamp  # tools/ is not a package: found by path

DATA = ROOT / "docs" / "data"
PAGE = ROOT / "docs" / "results.md"
MODES = ("inprocess", "lockstep", "realtime")

# (header, metrics key, format)
COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("max \\|θ_p\\| °", "max_abs_pitch_deg", "{:.3f}"),
    ("speed settle s", "speed_settle_s_max", "{:.2f}"),
    ("speed RMS m/s", "speed_rms_err_m_s", "{:.4f}"),
    ("yaw settle s", "yaw_settle_s", "{:.2f}"),
    ("max \\|C\\| N·m", "max_abs_torque_nm", "{:.1f}"),
)


def _cell(value: Any, fmt: str) -> str:
    return "—" if value is None else fmt.format(value)


def _faults(m: dict[str, Any]) -> str:
    """The latched faults, and the controller's wall-clock sync timeouts (lockstep) if any."""
    text = ", ".join(str(f) for f in m.get("faults") or []) or "—"
    loop = ((m.get("processes") or {}).get("controller") or {}).get("loop") or {}
    if loop.get("sync_timeouts"):
        text += f" ({loop['sync_timeouts']} sync timeouts)"
    return text


def table(metrics: Sequence[dict[str, Any]], balanced: bool = True) -> str:
    """The Markdown table of a list of runs' metrics, in their order."""
    head = ["scenario", "controller", *(["balanced"] if balanced else []),
            *(h for h, _, _ in COLUMNS), "faults"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for m in metrics:
        cells = [str(m["scenario"]), str(m["controller"])]
        if balanced:
            cells.append("yes" if m["balanced"] else "**no**")
        cells += [_cell(m.get(key), fmt) for _, key, fmt in COLUMNS]
        cells.append(_faults(m))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def render(folders: Sequence[Path], balanced: bool = True) -> str:
    """The Markdown table of every run in the folders' compare.json, in their order."""
    metrics: list[dict[str, Any]] = []
    for folder in folders:
        metrics += json.loads((folder / "compare.json").read_text(encoding="utf-8"))
    return table(metrics, balanced)


def record(scenario: str, mode: str) -> Path:
    """Run `etwrv compare SCENARIO --mode MODE` once and commit its compare.json with its
    header under docs/data/."""
    with tempfile.TemporaryDirectory(prefix="etwrv-results-") as tmp:
        out = Path(tmp) / "compare"
        shown = f"etwrv compare {scenario} --mode {mode}"
        proc, header = run_recorded(
            [sys.executable, "-m", "etwrv", "compare", scenario, "--mode", mode, "--quiet",
             "--out", str(out)], shown)
        path_json = out / "compare.json"
        if not path_json.is_file():
            sys.stderr.write(proc.stderr[-3000:])
            raise SystemExit(f"results_table: `{shown}` exited {proc.returncode} and wrote no "
                             "compare.json; nothing recorded")
        metrics = json.loads(path_json.read_text(encoding="utf-8"))
    doc = {**header, "scenario": Path(scenario).stem, "mode": mode,
           "exit_status": proc.returncode,
           "recorded_by": f"python tools/results_table.py record {scenario} {mode}",
           "compare": metrics}
    DATA.mkdir(parents=True, exist_ok=True)
    path = DATA / f"compare-{Path(scenario).stem}-{mode}-{stamp(header['date_start'])}.json"
    path.write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    return path


def runs(data: Path = DATA) -> list[tuple[str, dict[str, Any]]]:
    """Every committed compare run, by mode, then scenario, then date: (file name, document)."""
    found = [(p.name, json.loads(p.read_text(encoding="utf-8")))
             for p in data.glob("compare-*.json")]
    order = {m: i for i, m in enumerate(MODES)}

    def key(item: tuple[str, dict[str, Any]]) -> tuple[int, str, str]:
        doc = item[1]
        return (order.get(doc["mode"], len(MODES)), str(doc["scenario"]),
                str(doc["date_start"]))

    return sorted(found, key=key)


def _about(name: str, doc: dict[str, Any]) -> str:
    m, load = doc.get("machine") or {}, doc.get("load") or {}
    one = load.get("loadavg_1m")
    load_text = (f"1-min load average {one['min']:.2f}–{one['max']:.2f} while it ran"
                 if one else "load not sampled")
    commit = str(doc.get("commit", ""))[:7] + (" + uncommitted source changes" if doc.get("dirty")
                                               else "")
    return (f"`{doc['command']}` (exit {doc.get('exit_status', '?')}), "
            f"{doc['date_start']}–{str(doc.get('date_end', '')).partition('T')[2]}, "
            f"code {commit}, {m.get('nproc', '?')} × {m.get('cpu', '?')}, {load_text}; "
            f"[{name}](data/{name})")


TITLES = {"inprocess": "In-process (the control step and the plant in one process, no bus)",
          "lockstep": "Two processes on udp_multicast, lockstep",
          "realtime": "Two processes on udp_multicast, real time"}


def page(data: Path = DATA) -> str:
    """docs/results.md, from the committed compare runs."""
    lines = ["<!-- generated by `python tools/results_table.py doc` from "
             "docs/data/compare-*.json; do not edit by hand -->",
             "# Results of `etwrv compare`", "",
             "Each table is one committed `etwrv compare` run (docs/data/compare-*.json): the",
             "three controllers on one scenario, with the command, the code, the machine and the",
             "1-minute load average while it ran. Add a run with",
             "`python tools/results_table.py record SCENARIO MODE`; tests/test_results_doc.py",
             "fails when this page differs from what the script renders. The targets, the three",
             "plant cases and the noise-seed statistics: [control.md](control.md) §7; every",
             "metric of a run is in its metrics.json. *faults* are the latched fault bits; in",
             "lockstep, *sync timeouts* count the controller's wall-clock `--sync-timeout-s`",
             "expiring while it waited for the emulator's next sample (a loaded host); enough",
             "of them latch IMU_TIMEOUT + ENCODER_TIMEOUT, torque off ([faults.md](faults.md)).",
             ""]
    current = None
    for name, doc in runs(data):
        mode = doc["mode"]
        if mode != current:
            lines += [f"## {TITLES.get(mode, mode)}", ""]
            current = mode
        lines += [_about(name, doc), "", table(doc["compare"]), ""]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: folders written by `etwrv compare --out`, or record / doc."""
    args_in = list(sys.argv[1:] if argv is None else argv)
    if args_in[:1] == ["record"]:
        if len(args_in) != 3 or args_in[2] not in MODES:
            print(f"results_table: usage: record SCENARIO {{{','.join(MODES)}}}",
                  file=sys.stderr)
            return 2
        print(f"results_table: wrote {record(args_in[1], args_in[2]).relative_to(ROOT)}")
        args_in = ["doc"]
    if args_in[:1] == ["doc"]:
        PAGE.write_text(page(), encoding="utf-8")
        print(f"results_table: wrote {PAGE.relative_to(ROOT)} from {len(runs())} runs")
        return 0
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    parser.add_argument("folders", nargs="+", type=Path, help="etwrv compare output folders")
    parser.add_argument("--no-balanced", action="store_true", help="leave that column out")
    args = parser.parse_args(args_in)
    try:
        print(render(args.folders, balanced=not args.no_balanced))
    except (OSError, ValueError, KeyError) as exc:
        print(f"results_table: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())

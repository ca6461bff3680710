"""The campaign's outputs: faults.md (a table a person reads), faults.json, a plot per failure."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from etwrv.faults.analyse import CASE_KEYS, STATE_NAMES
from etwrv.runners.runfiles import read_table


def _fmt(value: Any) -> str:
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def summary_by_kind(results: list[dict[str, Any]]) -> list[tuple[str, int, int]]:
    """(kind, passed, failed), in the order kinds first appear."""
    passed: Counter[str] = Counter()
    failed: Counter[str] = Counter()
    for r in results:
        (passed if r["pass"] else failed)[r["kind"]] += 1
    kinds = list(dict.fromkeys(r["kind"] for r in results))
    return [(k, passed[k], failed[k]) for k in kinds]


def markdown(results: list[dict[str, Any]], header: dict[str, Any]) -> str:
    """faults.md: what was run, the summary by kind, then one row per case."""
    n_pass = sum(1 for r in results if r["pass"])
    lines = [
        f"# Fault campaign: {n_pass} of {len(results)} cases pass",
        "",
        f"Command: `{header['command']}`  ",
        f"Mode: {header['mode']}; matrix: {header['matrix']}; code: {header['code']}; "
        f"wall time {header['wall_s']:.0f} s with {header['jobs']} jobs; {header['date']}."
        + (f" Verdicts {header['reanalysed']}." if header.get("reanalysed") else ""),
        "",
        "Expected reactions are the bars of the firmware issue (what the vehicle should do), "
        "so a failing case shows the gap. *Reaction* is the time from the fault onset to the "
        "controller's first state change; *bad torque* counts torque frames that were "
        "non-finite, beyond ±50 N·m, or non-zero after SAFE/FAULT.",
        "",
        "| kind | pass | fail |",
        "|---|---|---|",
        *(f"| {k} | {p} | {f} |" for k, p, f in summary_by_kind(results)),
        "",
        "| case | expected | observed | reaction ms | balanced | max pitch ° | bad torque | "
        "result | why |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        observed = r["observed_state"]
        if r.get("fault_bits_after_onset"):
            observed += " (" + ", ".join(r["fault_bits_after_onset"]) + ")"
        verdict = "pass" if r["pass"] else "FAIL"
        if not r.get("valid", True):
            verdict += " (invalid)"
        lines.append(
            f"| {r['case']} | {r['expected']} | {observed} | {_fmt(r['reaction_ms'])} | "
            f"{_fmt(r['balanced'])} | {_fmt(r['max_abs_pitch_deg'])} | "
            f"{r['bad_torque_frames']} | {verdict} | "
            + "; ".join(r["reasons"]).replace("|", "\\|") + " |")
    return "\n".join(lines) + "\n"


def write_outputs(results: list[dict[str, Any]], header: dict[str, Any], out: Path,
                  plots: bool = True) -> None:
    """faults.md, faults.json and failed/NAME.png (when matplotlib is there)."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "faults.md").write_text(markdown(results, header), encoding="utf-8")
    (out / "faults.json").write_text(json.dumps({"header": header, "results": results},
                                                indent=1, default=str), encoding="utf-8")
    if plots:
        for r in results:
            if not r["pass"]:
                plot_case(r, out / "failed" / f"{r['case']}.png")


def brief(r: dict[str, Any]) -> dict[str, Any]:
    """The keys of ``--json`` (CASE_KEYS)."""
    return {k: r[k] for k in CASE_KEYS}


def plot_case(r: dict[str, Any], path: Path) -> bool:
    """Pitch, speed, torque and state of one case, the fault window shaded; False without
    matplotlib or a plant trace."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    folder = Path(r["folder"])
    try:
        emu = read_table(folder / "emulator_trace.csv")
    except (OSError, ValueError, StopIteration):
        return False
    path.parent.mkdir(parents=True, exist_ok=True)
    t = emu["t_s"]
    fig, axes = plt.subplots(4, 1, figsize=(6.0, 6.0), sharex=True)
    axes[0].plot(t, np.degrees(emu["pitch_rad"]), lw=0.8)
    axes[0].set_ylabel("pitch °")
    axes[1].plot(t, emu["speed_m_s"], lw=0.8, label="speed")
    axes[1].plot(t, emu["speed_cmd_m_s"], lw=0.6, ls="--", label="command")
    axes[1].set_ylabel("m/s")
    axes[2].plot(t, emu["torque_left_nm"], lw=0.6, label="left")
    axes[2].plot(t, emu["torque_right_nm"], lw=0.6, label="right")
    axes[2].set_ylabel("torque N·m")
    states = r["states"]
    if states:
        st_t = [s["t_s"] for s in states] + [float(t[-1]) if len(t) else 0.0]
        inverse = {v: k for k, v in STATE_NAMES.items()}
        st_v = [inverse.get(s["state"], -1) for s in states]
        axes[3].step(st_t, [*st_v, st_v[-1]], where="post", lw=0.9)
        axes[3].set_yticks(sorted(STATE_NAMES), [STATE_NAMES[k] for k in sorted(STATE_NAMES)],
                           fontsize=6)
    axes[3].set_ylabel("state")
    axes[3].set_xlabel("t after release [s]")
    window_end = min(float(t[-1]) if len(t) else r["duration_s"], _window_end(r))
    for ax in axes:
        ax.axvspan(r["onset_s"], window_end, color="tab:red", alpha=0.15, lw=0)
        ax.grid(alpha=0.3)
    axes[0].set_title(f"{r['case']}: {'; '.join(r['reasons'])[:90]}", fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return True


def _window_end(r: dict[str, Any]) -> float:
    ends = [e["t_s"] for e in r.get("fault_events", []) if e.get("event") == "end"]
    ends += [e["t_s"] for e in r.get("process_faults", []) if e.get("event") == "end"
             and e.get("t_s") is not None]
    if ends:
        return float(max(ends))
    if r["kind"] in ("none",):
        return float(r["onset_s"])
    return float(r["duration_s"])  # permanent or instantaneous: shade to the end


def safety_rows(markdown_text: str) -> list[str]:
    """The first cell of every row of the fault table of docs/safety.md (the table under the
    ``## Fault table`` heading), as written (``\\|`` unescaped)."""
    rows: list[str] = []
    in_section = False
    for line in markdown_text.splitlines():
        if line.startswith("## "):
            if in_section and rows:
                break
            in_section = line.strip() == "## Fault table"
            continue
        if not in_section:
            continue
        if not line.startswith("|"):
            if rows:
                break
            continue
        cells = [c.strip().replace("\\|", "|") for c in
                 line.replace("\\|", "\0").strip().strip("|").split("|")]
        cells = [c.replace("\0", "|") for c in cells]
        if set(cells[0]) <= set("-: ") or cells[0] == "fault (bit)":
            continue  # the header and its separator
        rows.append(cells[0])
    return rows

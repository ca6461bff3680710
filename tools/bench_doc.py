#!/usr/bin/env python3
"""docs/benchmarks.md from the committed `etwrv bench --json` runs in docs/data/.

    python tools/bench_doc.py record [-- BENCH-ARGS]   # run `etwrv bench --json`, keep it
    python tools/bench_doc.py                          # re-render docs/benchmarks.md

``record`` runs ``python -m etwrv bench --json BENCH-ARGS`` in the checkout, samples
/proc/loadavg every 5 s while it runs (the machine may be shared), and writes
docs/data/bench-<UTC start>.json: the command, the dates, the commit, the machine, the load, the
JSON line as printed (``bench``) and the stderr details (``details``). Then it renders:
the section of docs/benchmarks.md between the ``<!-- bench-runs -->`` markers is rebuilt from
every docs/data/bench-*.json, one run per row; no figure in it is typed by hand
(tests/test_bench_doc.py fails when the page's section differs from ``render()``). The prose
around the section holds definitions, no measurements.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from docrun import ROOT, run_recorded, stamp  # tools/ is not a package: found by path

DATA = ROOT / "docs" / "data"
PAGE = ROOT / "docs" / "benchmarks.md"

Getter = Callable[[dict[str, Any]], Any]


def _get(obj: dict[str, Any], *path: str) -> Any:
    for key in path:
        if not isinstance(obj, dict) or key not in obj:
            return None
        obj = obj[key]
    return obj


def _us(x: Any) -> str:
    return "—" if x is None else (f"{x:.1f}" if x < 100 else f"{x:.0f}")


def _pct(x: Any, digits: int = 2) -> str:
    return "—" if x is None else f"{100 * x:.{digits}f} %"


def _times(x: Any) -> str:
    return "—" if x is None else f"{x:.1f}×"


def _pair(a: Any, b: Any, fmt: Callable[[Any], str] = _us) -> str:
    return "—" if a is None and b is None else f"{fmt(a)} / {fmt(b)}"


# The targets of the benchmark issue (requirements, not measurements): (label, value getter,
# how the value is shown, the bound as text, the test).
TARGETS: tuple[tuple[str, Getter, Callable[[Any], str], str, Callable[[float], bool]], ...] = (
    ("control step, float backend, median", lambda b: _get(b, "step_us", "float", "median"),
     lambda x: f"{_us(x)} µs", "≤ 15 µs", lambda x: x <= 15.0),
    ("numpy reference / float step", lambda b: _get(b, "step_speedup_vs_reference"),
     _times, "≥ 3×", lambda x: x >= 3.0),
    ("net allocations per step", lambda b: _get(b, "allocations_per_step"),
     lambda x: f"{x:g}", "0", lambda x: x == 0.0),
    ("lockstep fig4, × real time", lambda b: _get(b, "lockstep", "x_realtime"),
     lambda x: f"{x:.2f}×", "≥ 5×", lambda x: x >= 5.0),
    ("lockstep / raw echo", lambda b: _get(b, "lockstep", "ratio_to_echo"),
     lambda x: f"{x:.3f}", "≥ 0.667 (echo ≤ 1.5× lockstep)", lambda x: x >= 1 / 1.5),
    ("real time 500 Hz, deadline misses", lambda b: _get(b, "realtime", "deadline_miss_rate"),
     lambda x: _pct(x, 3), "≤ 0.1 %", lambda x: x <= 0.001),
    ("sensor→torque p99, sample trigger", lambda b: _get(b, "realtime",
                                                         "sample_trigger_latency_us", "p99"),
     lambda x: f"{_us(x)} µs", "≤ 500 µs", lambda x: x <= 500.0),
    ("  of it ours (TX3 in our code → both torques sent), p99",
     lambda b: _get(b, "realtime", "sample_trigger_split_us", "ours", "p99"),
     lambda x: f"{_us(x)} µs", "≤ 500 µs", lambda x: x <= 500.0),
    ("bus load at 1 Mbit/s, worst-case stuffing", lambda b: _get(b, "bus_load", "1M"),
     lambda x: _pct(x, 1), "≤ 50 %", lambda x: x <= 0.50),
)


# ---------------------------------------------------------------------------------- recording

def parse_details(stderr: str) -> dict[str, str]:
    """`etwrv bench --json` prints its other figures to stderr as ``key: value`` lines."""
    details: dict[str, str] = {}
    for line in stderr.splitlines():
        if line.startswith("bench: ") or ": " not in line:
            continue
        key, _, value = line.strip().partition(": ")
        if key and " " not in key:
            details[key] = value.strip()
    return details


def _short(pythonpath: str) -> str:
    """PYTHONPATH as the reader would type it: paths inside the checkout made relative."""
    parts = []
    for part in pythonpath.split(os.pathsep):
        path = Path(part).resolve()
        parts.append(str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else part)
    return os.pathsep.join(parts)


def record(bench_args: Sequence[str]) -> Path:
    """Run `etwrv bench --json BENCH-ARGS` once and keep everything about it in docs/data/."""
    shown = " ".join(["etwrv", "bench", "--json", *bench_args])
    pythonpath = os.environ.get("PYTHONPATH")
    if pythonpath:  # a compiled build (tools/build-native DIR) in front of the pure package
        shown = f"PYTHONPATH={_short(pythonpath)} {shown}"
    # Started outside the checkout: `python -m` puts the current folder first on sys.path, which
    # in the checkout is the pure source and would hide a compiled build on PYTHONPATH.
    with tempfile.TemporaryDirectory(prefix="etwrv-bench-") as cwd:
        proc, header = run_recorded(
            [sys.executable, "-m", "etwrv", "bench", "--json", *bench_args], shown, Path(cwd))
    lines = proc.stdout.strip().splitlines()
    if proc.returncode != 0 or not lines:
        sys.stderr.write(proc.stderr[-3000:])
        raise SystemExit(f"bench_doc: `{shown}` exited {proc.returncode}; nothing recorded")
    doc = {**header, "recorded_by": "python tools/bench_doc.py record",
           "bench": json.loads(lines[-1]), "details": parse_details(proc.stderr)}
    DATA.mkdir(parents=True, exist_ok=True)
    path = DATA / f"bench-{stamp(header['date_start'])}.json"
    path.write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    return path


# ---------------------------------------------------------------------------------- rendering

def runs(data: Path = DATA) -> list[tuple[str, dict[str, Any]]]:
    """Every committed run, oldest first: (file name, document)."""
    return [(p.name, json.loads(p.read_text(encoding="utf-8")))
            for p in sorted(data.glob("bench-*.json"))]


def _date(run: dict[str, Any]) -> str:
    start, end = str(run.get("date_start", "?")), str(run.get("date_end", ""))
    day, _, t0 = start.partition("T")
    t1 = end.partition("T")[2]
    return f"{day} {t0[:5]}–{t1[:5]}" if t1 else f"{day} {t0[:5]}"


def _build(bench: dict[str, Any]) -> str:
    native = bench.get("native_modules")
    if native is None:
        return "pure (field not recorded)"
    return f"compiled ({len(native)} modules)" if native else "pure"


def _load(run: dict[str, Any]) -> str:
    load = run.get("load") or {}
    one = load.get("loadavg_1m")
    if one:
        return (f"1-min load {one['min']:.2f}–{one['max']:.2f} (median {one['median']:.2f}, "
                f"{load['samples']} samples)")
    return str(load.get("note", "not recorded"))


def _machine(run: dict[str, Any]) -> str:
    m = run.get("machine") or {}
    vm = ", a VM" if m.get("hypervisor") else ""
    return (f"{m.get('nproc', '?')} × {m.get('cpu', '?')}{vm}; "
            f"{m.get('implementation', 'CPython')} {m.get('python', '?')}")


def _commit(run: dict[str, Any]) -> str:
    commit = str(run.get("commit", ""))[:7] or "?"
    return commit + (" + uncommitted source changes" if run.get("dirty") else "")


def _row(cells: Sequence[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def tables(all_runs: Sequence[tuple[str, dict[str, Any]]]) -> list[str]:
    lines = ["### The runs", "",
             _row(["run (UTC)", "command", "build", "machine", "load while it ran", "code",
                   "file"]),
             "|" + "---|" * 7]
    for name, run in all_runs:
        lines.append(_row([_date(run), f"`{run.get('command', '?')}`", _build(run["bench"]),
                           _machine(run), _load(run), _commit(run),
                           f"[{name}](data/{name})"]))
    lines += ["", "### Control step and codec (µs)", "",
              _row(["run (UTC)", "float median / p99", "fixed median / p99",
                    "numpy reference median / p99", "reference / float",
                    "allocations per step", "codec per frame, ours / cantools"]),
              "|" + "---|" * 7]
    for _, run in all_runs:
        b = run["bench"]
        s = b.get("step_us", {})
        lines.append(_row([
            _date(run),
            *(_pair(_get(s, k, "median"), _get(s, k, "p99")) for k in ("float", "fixed",
                                                                        "reference")),
            _times(b.get("step_speedup_vs_reference")),
            "—" if b.get("allocations_per_step") is None else f"{b['allocations_per_step']:g}",
            _pair(_get(b, "codec_us_per_frame", "ours"), _get(b, "codec_us_per_frame",
                                                                "cantools"),
                  lambda x: "—" if x is None else f"{x:.2f}")]))
    lines += ["", "### Closed loop, real time and bus", "",
              _row(["run (UTC)", "lockstep fig4 cycles/s (× real time)", "lockstep / echo",
                    "deadline misses", "jitter p50 / p99 / p99.9 µs (naive loop)",
                    "sensor→torque µs p50 / p99, timer trigger",
                    "sensor→torque µs p50 / p99, sample trigger",
                    "of it: bus / ours p99 µs (receive floor p50 / p99)", "bus load 1 Mbit/s"]),
              "|" + "---|" * 9]
    for _, run in all_runs:
        b = run["bench"]
        lock, rt = b.get("lockstep", {}), b.get("realtime", {})
        cps = lock.get("cycles_per_s")
        jit, naive = rt.get("jitter_us", {}), rt.get("naive_jitter_us", {})
        lines.append(_row([
            _date(run),
            "—" if cps is None else f"{cps:.0f} ({lock['x_realtime']:.2f}×)",
            "—" if lock.get("ratio_to_echo") is None else f"{lock['ratio_to_echo']:.3f}",
            _pct(rt.get("deadline_miss_rate"), 3),
            " / ".join(_us(jit.get(k)) for k in ("p50", "p99", "p999"))
            + " (" + " / ".join(_us(naive.get(k)) for k in ("p50", "p99", "p999")) + ")",
            _pair(_get(rt, "latency_us", "p50"), _get(rt, "latency_us", "p99")),
            _pair(_get(rt, "sample_trigger_latency_us", "p50"),
                  _get(rt, "sample_trigger_latency_us", "p99")),
            _split(rt),
            _pct(_get(b, "bus_load", "1M"), 1)]))
    return lines


def _split(rt: dict[str, Any]) -> str:
    """The sample-triggered latency's two parts (p99) and the receive-only baseline."""
    bus = _get(rt, "sample_trigger_split_us", "bus", "p99")
    ours = _get(rt, "sample_trigger_split_us", "ours", "p99")
    if bus is None and ours is None:
        return "— (not in this run)"
    floor = _pair(_get(rt, "receive_floor_us", "p50"), _get(rt, "receive_floor_us", "p99"))
    return f"{_pair(bus, ours)} ({floor})"


def targets(all_runs: Sequence[tuple[str, dict[str, Any]]]) -> list[str]:
    """Each target against every run: how many runs met it, and the latest value."""
    lines = [_row(["target", "bound", "latest run", "runs that met it"]), "|---|---|---|---|"]
    for label, get, show, bound, ok in TARGETS:
        values = [get(run["bench"]) for _, run in all_runs]
        known = [v for v in values if v is not None]
        latest = values[-1] if values else None
        met = sum(1 for v in known if ok(v))
        lines.append(_row([label, bound,
                           "—" if latest is None else
                           f"{show(latest)} ({'met' if ok(latest) else 'missed'})",
                           f"{met} of {len(known)}"]))
    return lines


BEGIN, END = "<!-- bench-runs -->", "<!-- /bench-runs -->"


def render(data: Path = DATA) -> str:
    """The generated section of the page (between the markers), from the committed runs."""
    all_runs = runs(data)
    parts = [BEGIN,
             "<!-- generated by `python tools/bench_doc.py` from docs/data/bench-*.json; "
             "do not edit by hand -->", "",
             "Targets (from the benchmark issue) against the committed runs:", "",
             *targets(all_runs), "", *tables(all_runs), END]
    return "\n".join(parts)


def splice(page: str, section: str) -> str:
    """The page with its generated section replaced (appended when it has none)."""
    if BEGIN in page and END in page:
        head, _, rest = page.partition(BEGIN)
        _, _, tail = rest.partition(END)
        return head + section + tail
    return page.rstrip("\n") + "\n\n" + section + "\n"


def main(argv: Sequence[str]) -> int:
    if argv and argv[0] == "record":
        rest = list(argv[1:])
        if rest and rest[0] == "--":
            rest = rest[1:]
        path = record(rest)
        print(f"bench_doc: wrote {path.relative_to(ROOT)}")
    elif argv:
        print(__doc__, file=sys.stderr)
        return 2
    if not any(DATA.glob("bench-*.json")):
        print("bench_doc: no docs/data/bench-*.json; run `python tools/bench_doc.py record`",
              file=sys.stderr)
        return 2
    PAGE.write_text(splice(PAGE.read_text(encoding="utf-8"), render()), encoding="utf-8")
    print(f"bench_doc: wrote {PAGE.relative_to(ROOT)} from {len(runs())} runs")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

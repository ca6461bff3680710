"""`etwrv faults`: the fault campaign -> OUT/faults.md, OUT/faults.json, OUT/failed/*.png.

Each case is a pure function of its spec (two processes on a bus of their own), so cases run in
parallel: ``--jobs N`` worker processes on this machine (default: the number of cores), or
``--dask ADDRESS`` on a Dask distributed scheduler (the optional ``cluster`` extra). One
progress line per case on stderr; ``--json`` prints the list of case results (the keys of
etwrv.faults.analyse.CASE_KEYS) as the last stdout line.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import json
import os
import subprocess
import sys
import time
from collections.abc import Callable, Iterable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from etwrv.faults.matrix import Case, MatrixError, load_matrix
from etwrv.runners.modes import BUS_MODE_NAMES as MODES
from etwrv_can.cliargs import int_range, positive_int


def add_subparser(subparsers: Any) -> None:
    """Register `faults`."""
    p = subparsers.add_parser("faults", help="run the fault campaign (docs/faults.md)",
                              formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("matrix", nargs="?", default=None, type=Path,
                   help="campaign TOML (default: the shipped etwrv/faults/default.toml)")
    p.add_argument("--mode", choices=MODES, default="lockstep",
                   help="lockstep: the emulator is the clock, deterministic; realtime: both "
                        "processes on their own clocks (where stall and hog mean something)")
    p.add_argument("--quick", action="store_true", help="only the cases marked quick")
    p.add_argument("--case", action="append", default=[], metavar="NAME",
                   help="only these cases (repeatable; a prefix selects several)")
    p.add_argument("--jobs", type=positive_int, default=None,
                   help="cases run in parallel (default: the number of cores; 1 on a bus named "
                        "by CAN_INTERFACE or can.conf, which every case shares)")
    p.add_argument("--dask", default=None, metavar="ADDRESS",
                   help="submit the cases to a Dask scheduler (pip install 'etwrv[cluster]')")
    p.add_argument("--retries", type=int_range(0, 10), default=2,
                   help="repeats of a case invalid because something tripped before the onset")
    p.add_argument("--out", type=Path, default=Path("runs/faults"),
                   help="campaign folder: one folder per case, faults.md, faults.json")
    p.add_argument("--no-plots", action="store_true", help="no plot for a failed case")
    p.add_argument("--reanalyse", action="store_true",
                   help="run nothing: analyse the case folders in --out again (same matrix)")
    p.add_argument("--resume", action="store_true",
                   help="as --reanalyse, and run what is missing: cases not run yet, repeats "
                        "of invalid ones (within --retries)")
    p.add_argument("--json", action="store_true", help="last stdout line = the case results")
    p.add_argument("--strict", action="store_true",
                   help="exit 1 when a case fails for a reason other than a performance bar "
                        "(the speed-RMS ratio; default: 0 once the campaign has run)")
    p.set_defaults(func=main)


def select(cases: Iterable[Case], quick: bool, names: list[str]) -> list[Case]:
    """The cases to run: --quick ones, or those named (prefixes)."""
    out = [c for c in cases if (c.quick or not quick)
           and (not names or any(c.name.startswith(n) for n in names))]
    if not out:
        raise MatrixError("no case selected (check --case / --quick)")
    return out


def _run_one(case: Case, mode: str, out: str, retries: int,
             reanalyse: bool = False, resume: bool = False,
             bus_config: dict[str, Any] | None = None) -> dict[str, Any]:
    """A worker's job (module-level: picklable for process pools and Dask). A case that could
    not be run or analysed is a failed result with the error, not the end of the campaign."""
    from etwrv.faults.runner import run_case

    try:
        return run_case(case, mode, Path(out), retries, reanalyse, resume, bus_config)
    except Exception as exc:  # reported per case; the campaign exits 1 (main)
        return {
            "case": case.name, "kind": case.kind, "target": case.target,
            "magnitude": case.magnitude, "unit": case.unit, "riding": case.riding,
            "expected": case.expected, "observed_state": "not run", "reaction_ms": None,
            "balanced": None, "max_abs_pitch_deg": None, "bad_torque_frames": 0, "pass": False,
            "reasons": [f"could not run or analyse: {exc.__class__.__name__}: {exc}"],
            "error": repr(exc), "states": [], "wall_s": None, "valid": False, "expect":
            case.expect, "onset_s": case.onset_s, "duration_s": case.duration_s,
            "folder": str(Path(out) / case.name)}


def _progress(done: int, total: int, r: dict[str, Any]) -> None:
    what = "pass" if r["pass"] else "FAIL: " + "; ".join(r["reasons"])
    reaction = "" if r["reaction_ms"] is None else f" after {r['reaction_ms']:g} ms"
    print(f"[{done}/{total}] {r['case']}: {r['observed_state']}{reaction}, "
          f"{'balanced' if r['balanced'] else 'fell' if r['balanced'] is False else '?'}, "
          f"{what} ({r['wall_s']} s)", file=sys.stderr, flush=True)


def run_cases(cases: list[Case], mode: str, out: Path, jobs: int = 1, retries: int = 2,
              dask_address: str | None = None,
              progress: Callable[[int, int, dict[str, Any]], None] | None = _progress,
              reanalyse: bool = False, resume: bool = False,
              bus_config: dict[str, Any] | None = None) -> list[dict[str, Any]]:
    """Run ``cases`` (in matrix order in the result) on a pool or a Dask cluster;
    ``bus_config``: the bus every case shares (one at a time), None: a bus of each case's own."""
    from etwrv.faults.analyse import apply_baselines

    by_name: dict[str, dict[str, Any]] = {}
    if dask_address is not None:
        try:
            from distributed import Client, as_completed
        except ImportError as exc:
            raise ValueError("--dask needs the cluster extra: pip install 'etwrv[cluster]'") \
                from exc
        with Client(dask_address) as client:
            futures = [client.submit(_run_one, c, mode, str(out), retries, reanalyse, resume,
                                     bus_config, key=f"case-{c.name}", pure=False)
                       for c in cases]
            for future in as_completed(futures):
                r = future.result()
                by_name[r["case"]] = r
                if progress:
                    progress(len(by_name), len(cases), r)
    else:
        with concurrent.futures.ProcessPoolExecutor(max_workers=max(1, jobs)) as pool:
            pending = {pool.submit(_run_one, c, mode, str(out), retries, reanalyse, resume,
                                   bus_config) for c in cases}
            for future in concurrent.futures.as_completed(pending):
                r = future.result()
                by_name[r["case"]] = r
                if progress:
                    progress(len(by_name), len(cases), r)
    results = [by_name[c.name] for c in cases]
    apply_baselines(results)
    return results


def _code_version() -> str:
    """The git commit of this tree (ETWRV_CODE_VERSION when set: a tree exported from git)."""
    if os.environ.get("ETWRV_CODE_VERSION"):
        return os.environ["ETWRV_CODE_VERSION"]
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown (no git)"
    return head + (" + uncommitted changes" if dirty else "")


def shared_bus(jobs: int | None, dask: str | None) -> tuple[dict[str, Any] | None, int]:
    """The bus rule of `etwrv run`: python-can's configured bus (CAN_INTERFACE etc.), which
    every case then shares, one case at a time; else None (each case its own udp_multicast
    group and port) and the jobs asked (default: the number of cores). ValueError (exit 2)
    for parallel cases asked on a shared bus."""
    from etwrv.faults.runner import campaign_bus
    from etwrv.runners.twoprocess import check_bus

    bus = campaign_bus()
    if bus is None:
        return None, jobs or os.cpu_count() or 1
    check_bus(bus)
    if (jobs or 1) > 1 or dask is not None:
        where = f"{bus['interface']}" + (f" {bus['channel']}" if bus.get("channel") else "")
        raise ValueError(
            f"the configured bus ({where}, from CAN_INTERFACE/CAN_CHANNEL/CAN_CONFIG or can.conf) "
            f"is shared by every case, so cases cannot run in parallel on it: use --jobs 1 "
            f"(and no --dask), or unset CAN_INTERFACE (each case then gets a udp_multicast bus "
            f"of its own)")
    return bus, 1


def main(args: argparse.Namespace) -> int:
    """Entry point of `etwrv faults`."""
    if args.jobs is not None and args.jobs < 1:
        raise ValueError(f"--jobs must be >= 1 (got {args.jobs})")
    bus, args.jobs = shared_bus(args.jobs, args.dask)
    cases = select(load_matrix(args.matrix), args.quick, args.case)
    t0 = time.monotonic()
    where = "bus " + " ".join(map(str, bus.values())) if bus else "each case on a bus of its own"
    print(f"etwrv faults: {len(cases)} cases, {args.mode}, "
          f"{'dask ' + args.dask if args.dask else str(args.jobs) + ' jobs'}, {where} -> "
          f"{args.out}", file=sys.stderr, flush=True)
    results = run_cases(cases, args.mode, args.out, args.jobs, args.retries, args.dask,
                        reanalyse=args.reanalyse, resume=args.resume, bus_config=bus)
    from etwrv.faults.report import brief, write_outputs

    header = {
        "command": " ".join(["etwrv", *sys.argv[1:]]) if sys.argv[1:2] == ["faults"]
        else "etwrv faults", "mode": args.mode,
        "matrix": str(args.matrix or "etwrv/faults/default.toml") + (" --quick" if args.quick
                                                                    else ""),
        "code": _code_version(), "jobs": args.jobs if args.dask is None else f"dask {args.dask}",
        "wall_s": time.monotonic() - t0, "date": datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"),
    }
    if args.reanalyse or args.resume:  # the campaign's own header stays; say what re-read it
        try:
            previous = json.loads((args.out / "faults.json").read_text())["header"]
        except (OSError, ValueError, KeyError):
            previous = {}
        what = "re-analysed, missing cases run," if args.resume else "re-analysed"
        analysed = f"{what} by `{header['command']}` at {header['code']} ({header['wall_s']:.0f} s)"
        before = previous.get("reanalysed")
        header = {**header, **previous,
                  "reanalysed": f"{before}; then {analysed}" if before else analysed}
    write_outputs(results, header, args.out, plots=not args.no_plots)
    n_pass = sum(1 for r in results if r["pass"])
    print(f"{n_pass} of {len(results)} cases pass ({header['wall_s']:.0f} s); wrote "
          f"{args.out}/faults.md, faults.json", file=sys.stderr)
    if args.json:
        print(json.dumps([brief(r) for r in results]))
    errors = [r["case"] for r in results if r.get("error")]
    if errors:
        print(f"etwrv faults: {len(errors)} cases could not be run or analysed: "
              f"{', '.join(errors)}", file=sys.stderr)
        return 1
    from etwrv.faults.analyse import safety_failed

    unsafe = [r["case"] for r in results if safety_failed(r)]
    if args.strict and unsafe:
        print(f"etwrv faults: --strict: {len(unsafe)} cases failed beyond a performance bar: "
              f"{', '.join(unsafe)}", file=sys.stderr)
        return 1
    return 0

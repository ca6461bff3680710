"""The benchmark suite behind ``etwrv bench``: every figure measured in the same run.

``run_benchmarks(realtime_s)`` returns ``(summary, details)``. ``summary`` has exactly the keys of
the issue (rates and loads as fractions):

    {"step_us": {"float": {"median", "p99"}, "fixed": {...}, "reference": {...}},
     "step_speedup_vs_reference", "allocations_per_step",
     "codec_us_per_frame": {"ours", "cantools"},
     "lockstep": {"cycles_per_s", "x_realtime", "ratio_to_echo"},
     "realtime": {"rate_hz", "deadline_miss_rate", "jitter_us": {"p50", "p99", "p999"},
                  "latency_us": {"p50", "p99"}, "sample_trigger_latency_us": {"p50", "p99"},
                  "sample_trigger_split_us": {"bus": {"p50", "p99"}, "ours": {"p50", "p99"}},
                  "receive_floor_us": {"p50", "p99"},
                  "naive_jitter_us": {"p50", "p99", "p999"}},
     "bus_load": {"500k", "1M"}}

Definitions (docs/benchmarks.md): step times are per call (perf_counter_ns around each
``update``) over a varying input stream after a warm-up; the reference is
etwrv.bench.reference (plain numpy); the speed-up is the reference's median over the float
backend's. ``allocations_per_step`` is the larger of the two backends' net project-code blocks
per step (etwrv.bench.alloc.net_blocks, with replay). Codec: etwrv_can.bench (mean over the
cycle's message mix of encode + decode, ours and cantools'). Lockstep: fig4 in lockstep over the
default bus (etwrv.runners.twoprocess, the two processes without the bus recorder), cycles per
second = the emulator's samples / its wall time from the first sample to the last;
``ratio_to_echo`` = that over the raw echo's cycles per second on a bus of the same kind
(etwrv.bench.echo, the median of a run before and two after; 1.0 = at the stack's limit). Real time:
etwrv.bench.realtime in a child process. Bus load: etwrv_can.busguard (worst-case stuffing,
DBC frame set, 500 Hz).
"""

from __future__ import annotations

import json
import math
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from etwrv.bench.alloc import PROJECT_PACKAGES, net_blocks, process_blocks
from etwrv.bench.reference import NumpyReferenceStep
from etwrv_can.busguard import configured_bus_load
from firmware_py.control.config import ControlConfig
from firmware_py.fixed.select import make_control_step
from firmware_py.signals import Commands, Measurements, TorqueOutput

RATE_HZ = 500.0
DT_S = 1.0 / RATE_HZ
STREAM_LEN = 101
STEP_CALLS = {"float": 20000, "fixed": 4000, "reference": 4000}
ALLOC_CALLS = {"float": 10000, "fixed": 1000}


def input_stream(n: int = STREAM_LEN) -> list[tuple[float, ...]]:
    """A loop of varying sensor values and commands (gyro x/y/z, accel x/z, wheel rates L/R,
    speed command), exercising adaptation, dead zone and saturation."""
    rows: list[tuple[float, ...]] = []
    for k in range(n):
        t = 2.0 * math.pi * k / n
        rows.append((0.05 * math.sin(t), 0.3 * math.sin(2 * t), 0.2 * math.cos(t),
                     -0.4 * math.sin(t), 9.80665 + 0.05 * math.cos(3 * t),
                     2.0 * math.sin(t), 1.8 * math.sin(t + 0.3), 0.8 if k < n // 2 else 0.0))
    return rows


def step_driver(step: Any) -> tuple[Callable[[], None], Callable[[], None], list[Any]]:
    """(one cycle of ``step`` on the next stream row, rewind to the initial state, the objects
    that hold the state: the step and its input and output slots)."""
    meas, cmd, out = Measurements(), Commands(), TorqueOutput()
    rows = input_stream()
    n = len(rows)
    pos = [0]

    def one() -> None:
        k = pos[0]
        pos[0] = k + 1 if k + 1 < n else 0
        r = rows[k]
        meas.gyro_x_rad_s = r[0]
        meas.gyro_y_rad_s = r[1]
        meas.gyro_z_rad_s = r[2]
        meas.accel_x_m_s2 = r[3]
        meas.accel_z_m_s2 = r[4]
        meas.left_rel_rate_rad_s = r[5]
        meas.right_rel_rate_rad_s = r[6]
        cmd.speed_cmd_m_s = r[7]
        step.update(meas, cmd, DT_S, out)

    def rewind() -> None:
        if hasattr(step, "reset"):
            step.reset()
        pos[0] = 0

    return one, rewind, [step, meas, cmd, out]


def time_per_call_us(fn: Callable[[], None], n: int, warmup: int = 500) -> dict[str, float]:
    """Median and p99 of the per-call time (µs)."""
    for _ in range(warmup):
        fn()
    clock = time.perf_counter_ns
    samples = [0] * n
    for i in range(n):
        t0 = clock()
        fn()
        samples[i] = clock() - t0
    arr = np.asarray(samples, dtype=float) / 1000.0
    return {"median": float(np.median(arr)), "p99": float(np.percentile(arr, 99))}


def _steps(config: ControlConfig) -> dict[str, Any]:
    return {"float": make_control_step(config, "fwnn", "float"),
            "fixed": make_control_step(config, "fwnn", "fixed"),
            "reference": NumpyReferenceStep(config)}


def bench_steps(scale: float = 1.0) -> dict[str, dict[str, float]]:
    """Per-call time of the three control steps, interleaved in chunks (same machine state)."""
    steps = _steps(ControlConfig())
    drivers = {name: step_driver(s)[0] for name, s in steps.items()}
    chunks = 4
    parts: dict[str, list[dict[str, float]]] = {k: [] for k in drivers}
    for _ in range(chunks):
        for name, fn in drivers.items():
            n = max(50, int(STEP_CALLS[name] * scale / chunks))
            parts[name].append(time_per_call_us(fn, n, warmup=100))
    return {k: {"median": statistics.median(p["median"] for p in v),
                "p99": statistics.median(p["p99"] for p in v)} for k, v in parts.items()}


def bench_allocations(scale: float = 1.0, compiled: bool = False) -> float:
    """Net blocks per step, the larger of the two backends: the project code's (tracemalloc),
    or, for a compiled build (no Python frames to attribute blocks to, no __slots__ to tell the
    replaced state values by), the whole interpreter's block count, which also counts the
    state values in flight (at most STATE_NOISE_BLOCKS over the run)."""
    worst = 0.0
    for backend, calls in ALLOC_CALLS.items():
        one, rewind, roots = step_driver(make_control_step(ControlConfig(), "fwnn", backend))
        n = max(100, int(calls * scale))
        if compiled:  # untraced: as many steps as the float backend's traced run
            n = max(100, int(ALLOC_CALLS["float"] * scale))
            blocks = process_blocks(one, n, warmup=200, reset=rewind)
        else:
            blocks = net_blocks(one, n, warmup=200, reset=rewind, roots=roots)
        worst = max(worst, abs(blocks) / n)
    return worst


def bench_codec(scale: float = 1.0) -> dict[str, float]:
    """Encode + decode µs per frame, ours and cantools', over one cycle's message mix."""
    from etwrv_can.bench import codec_benchmark

    result = codec_benchmark(n=max(200, int(2000 * scale)), repeats=5)
    return {"ours": result["mean"]["ours_total"], "cantools": result["mean"]["cantools_total"]}


def bench_lockstep(echo_cycles: int = 2000) -> tuple[dict[str, float], dict[str, Any]]:
    """fig4 in lockstep over the default bus, and the raw echo on a bus of the same kind."""
    from etwrv.bench.appwork import app_work_us
    from etwrv.bench.echo import echo_cycles_per_s
    from etwrv.runners.busconfig import run_bus_config
    from etwrv.runners.modes import Mode
    from etwrv.runners.twoprocess import run_two_process
    from plant_emulator.scenario import load_scenario

    scenario = load_scenario("fig4")
    config = run_bus_config()
    # The echo before and twice after the closed loop, median: the VM drifts within a run.
    echoes = [echo_cycles_per_s(config, echo_cycles)]
    with tempfile.TemporaryDirectory(prefix="etwrv-bench-") as tmp:
        # No bus recorder: the two processes of the closed loop only, as in the echo.
        metrics = run_two_process(scenario, Mode.LOCKSTEP, "fwnn", Path(tmp), progress=False,
                                  write_plot=False, bus_log=None)
    emulator = metrics["processes"]["emulator"]
    cycles_per_s = emulator["samples"] / emulator["run_wall_s"]
    echoes += [echo_cycles_per_s(config, echo_cycles) for _ in range(2)]
    echo = statistics.median(echoes)
    # Our code's share: the same per-sample calls of both apps, without a bus. The two
    # processes are in series in lockstep, so the echo's cycle plus this sum predicts ours.
    work = app_work_us("fig4", samples=max(300, int(1.25 * echo_cycles)))
    echo_us = 1e6 / echo
    summary = {"cycles_per_s": cycles_per_s, "x_realtime": cycles_per_s / RATE_HZ,
               "ratio_to_echo": cycles_per_s / echo}
    return summary, {"echo_cycles_per_s": echo,
                     "echo_runs_cycles_per_s": [round(e) for e in echoes],
                     "balanced": metrics.get("balanced"),
                     "samples": emulator["samples"], "run_wall_s": emulator["run_wall_s"],
                     "cycle_us": {"lockstep": 1e6 / cycles_per_s, "echo": echo_us},
                     "app_us_per_cycle": work,
                     "ratio_to_echo_if_only_our_code_added": echo_us / (echo_us + work["sum"])}


def bench_realtime(duration_s: float) -> dict[str, Any]:
    """etwrv.bench.realtime in a child process (its real-time set-up stays there)."""
    cmd = [sys.executable, "-m", "etwrv.bench.realtime", "--duration-s", repr(duration_s),
           "--rate-hz", repr(RATE_HZ)]
    proc = subprocess.run(cmd, capture_output=True, text=True,
                          timeout=2.0 * duration_s + 120.0, check=False)
    lines = proc.stdout.strip().splitlines()
    if proc.returncode != 0 or not lines:
        raise OSError(f"real-time benchmark failed ({proc.returncode}): {proc.stderr[-800:]}")
    result: dict[str, Any] = json.loads(lines[-1])
    return result


def native_modules() -> list[str]:
    """The project's modules that run compiled (tools/build-native, mypyc), sorted; [] for the
    pure-Python build. Imports the control step and the plant models first."""
    import importlib.machinery

    import firmware_py.control.step  # noqa: F401  (the float backend)
    import plant_emulator.plant_sim  # noqa: F401  (the emulator's models)

    return sorted(
        name for name, mod in list(sys.modules.items())
        if name.split(".")[0] in PROJECT_PACKAGES
        and isinstance(getattr(mod, "__loader__", None), importlib.machinery.ExtensionFileLoader)
    )


def run_benchmarks(realtime_s: float = 60.0, scale: float = 1.0,
                   progress: Callable[[str], None] | None = None
                   ) -> tuple[dict[str, Any], dict[str, Any]]:
    """Run every benchmark; return (summary with the issue's keys, extra details)."""
    say = progress if progress is not None else (lambda _msg: None)
    say("control step (float, fixed, numpy reference)")
    steps = bench_steps(scale)
    native = native_modules()
    say("allocations per step")
    alloc = bench_allocations(scale, compiled=bool(native))
    say("codec (ours, cantools)")
    codec = bench_codec(scale)
    say("lockstep fig4 over the default bus, and the raw echo")
    lockstep, lock_details = bench_lockstep(max(200, int(2000 * scale)))
    say(f"real time at {RATE_HZ:g} Hz: naive loop {realtime_s:g} s, then ours {realtime_s:g} s"
        f" periodic and sample-triggered, the receive floor {realtime_s / 3:g} s")
    rt = bench_realtime(realtime_s)
    realtime = {k: rt[k] for k in ("rate_hz", "deadline_miss_rate", "jitter_us", "latency_us",
                                   "sample_trigger_latency_us", "sample_trigger_split_us",
                                   "receive_floor_us", "naive_jitter_us")}
    summary: dict[str, Any] = {
        "native_modules": native,
        "step_us": steps,
        "step_speedup_vs_reference": steps["reference"]["median"] / steps["float"]["median"],
        "allocations_per_step": alloc,
        "codec_us_per_frame": codec,
        "lockstep": lockstep,
        "realtime": realtime,
        "bus_load": {"500k": configured_bus_load(RATE_HZ, 500_000.0),
                     "1M": configured_bus_load(RATE_HZ, 1_000_000.0)},
    }
    details = {
        "allocations_probe": ("interpreter block count (compiled build)" if native
                              else "tracemalloc, project code"),
        **lock_details,
        "fixed_speedup_vs_reference": steps["reference"]["median"] / steps["fixed"]["median"],
        "codec_speedup_vs_cantools": codec["cantools"] / codec["ours"],
        "bus_load_nominal": {"500k": configured_bus_load(RATE_HZ, 500_000.0, worst_case=False),
                             "1M": configured_bus_load(RATE_HZ, 1_000_000.0, worst_case=False)},
        "realtime": {k: v for k, v in rt.items() if k not in realtime},
    }
    return summary, details

"""Codec benchmark: our compiled codec against cantools' encode/decode, in the same run.

``codec_benchmark()`` returns, per message and for the mix, the median over ``repeats`` runs of
the encode and decode cost per frame in µs for both, and the ratio cantools / ours. Not a
timed test: it reports what this machine measured (tools/bench_codec.py prints it).
"""

from __future__ import annotations

import statistics
import time
from functools import partial
from typing import Any

from etwrv_can.codec import Codec

# The frames of one control cycle, with representative values.
BENCH_VALUES: dict[str, dict[str, float | int]] = {
    "Axis0_Set_Input_Torque": {"Input_Torque": 1.25},
    "Axis0_Get_Encoder_Estimates": {"Pos_Estimate": 12.5, "Vel_Estimate": -0.75},
    "Axis0_Heartbeat": {"Axis_Error": 0, "Axis_State": 8, "Motor_Error_Flag": 0,
                        "Encoder_Error_Flag": 0, "Controller_Error_Flag": 0,
                        "Trajectory_Done_Flag": 1},
    "IMU_TX1": {"YAW_RATE": 1.5, "YAW_RATE_STAT": 0, "TEMPERATURE": 25, "AY": 0.01,
                "MSG_CNT": 3, "AY_STAT": 0, "CRC": 0},
    "RIDER_CMD": {"SPEED_CMD": 1.0, "YAW_REF": 0.5, "ENABLE": 1, "ALIVE_CNT": 7, "CRC": 0},
    "CTRL_STATUS": {"STATE": 2, "OVERRUN_CNT": 0, "TILTBACK": 0, "CYCLE_CNT": 100, "FAULT_CODE": 0,
                    "EST_PITCH": 0.01, "EST_SPEED": 0.5},
}


def _time_per_call_us(fn: Any, n: int) -> float:
    t0 = time.perf_counter_ns()
    for _ in range(n):
        fn()
    return (time.perf_counter_ns() - t0) / n / 1000.0


def codec_benchmark(n: int = 5000, repeats: int = 7,
                    codec: Codec | None = None) -> dict[str, dict[str, float]]:
    """Median µs per frame: {message: {ours_encode, ours_decode, cantools_encode, ...}}."""
    codec = codec if codec is not None else Codec()
    results: dict[str, dict[str, float]] = {}
    for name, values in BENCH_VALUES.items():
        fc = codec.frame(name)
        for key, val in values.items():
            setattr(fc.values, key, val)
        data = bytes(fc.encode().data)
        msg = codec.database.get_message_by_name(name)
        runs: dict[str, list[float]] = {k: [] for k in (
            "ours_encode", "ours_decode", "cantools_encode", "cantools_decode")}
        for _ in range(repeats):  # interleaved so both see the same machine state
            runs["ours_encode"].append(_time_per_call_us(fc.encode, n))
            runs["ours_decode"].append(_time_per_call_us(partial(fc.decode, data), n))
            runs["cantools_encode"].append(_time_per_call_us(partial(msg.encode, values), n))
            runs["cantools_decode"].append(_time_per_call_us(partial(msg.decode, data), n))
        med = {k: statistics.median(v) for k, v in runs.items()}
        med["ours_total"] = med["ours_encode"] + med["ours_decode"]
        med["cantools_total"] = med["cantools_encode"] + med["cantools_decode"]
        med["speedup"] = med["cantools_total"] / med["ours_total"]
        results[name] = med
    keys = ("ours_total", "cantools_total")
    mix = {k: statistics.fmean(r[k] for r in results.values()) for k in keys}
    mix["speedup"] = mix["cantools_total"] / mix["ours_total"]
    results["mean"] = mix
    return results

"""Bus metrics of a recorded run: frame rates per ID, bus load, sensor-to-torque latency.

Read from the log :mod:`etwrv.buslog` wrote (any format ``can.LogReader`` reads). Frame names
come from the DBC through cantools. A "cycle" on the bus is one IMU_TX3 frame: the emulator
sends the encoder estimates of both axes, then IMU TX1, TX2, TX3, so TX3 completes a sensor
sample. The sensor-to-torque latency of a cycle is the time from that TX3 to the later of the two
Set_Input_Torque frames that follow it (before the next TX3), as the recorder's clock saw them.

Bus load is computed from frame lengths with worst-case bit stuffing (standard 11-bit IDs:
47 + 8·DLC bits, plus ⌊(34 + 8·DLC − 1)/4⌋ stuff bits), at 500 kbit/s and 1 Mbit/s, for the
frame mix scaled to the control rate (in lockstep the wall-clock rate means nothing for a real
bus).
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

import can
import numpy as np

from etwrv_can.dbc import load_database

IMU_TX3_ID = 0x17C
SET_INPUT_TORQUE = 0x0E


def frame_bits_worst_case(dlc: int, extended: bool = False) -> int:
    """Bits on the wire of one data frame, with worst-case stuffing."""
    if extended:
        return 67 + 8 * dlc + (54 + 8 * dlc - 1) // 4
    return 47 + 8 * dlc + (34 + 8 * dlc - 1) // 4


def bus_metrics(
    log_path: str | Path,
    control_rate_hz: float,
    left_node: int = 0,
    right_node: int = 1,
) -> dict[str, Any]:
    """Compute the bus metrics of one log; keys are documented in docs/processes.md."""
    db = load_database()
    names = {m.frame_id: m.name for m in db.messages}
    left_tq = left_node << 5 | SET_INPUT_TORQUE
    right_tq = right_node << 5 | SET_INPUT_TORQUE
    counts: Counter[int] = Counter()
    bits: Counter[int] = Counter()
    first_t = last_t = None
    latencies: list[float] = []
    sample_t: float | None = None
    seen_left = seen_right = False
    n_samples = 0
    with can.LogReader(str(log_path)) as reader:
        for msg in reader:
            if msg.is_error_frame:
                continue
            t = float(msg.timestamp)
            first_t = t if first_t is None else first_t
            last_t = t
            aid = msg.arbitration_id
            counts[aid] += 1
            bits[aid] += frame_bits_worst_case(len(msg.data), msg.is_extended_id)
            if aid == IMU_TX3_ID:
                n_samples += 1
                sample_t = t
                seen_left = seen_right = False
            elif sample_t is not None and aid in (left_tq, right_tq):
                if aid == left_tq:
                    seen_left = True
                else:
                    seen_right = True
                if seen_left and seen_right:
                    latencies.append(t - sample_t)
                    sample_t = None
    wall_s = (last_t - first_t) if first_t is not None and last_t is not None else 0.0
    per_cycle = {aid: counts[aid] / n_samples for aid in counts} if n_samples else {}
    load_bits_s = sum(bits[aid] / n_samples for aid in counts) * control_rate_hz if n_samples else 0
    lat = np.array(latencies) * 1e6
    rows = {
        f"0x{aid:03X} {names.get(aid, '?')}": {
            "frames": counts[aid],
            "per_cycle": round(per_cycle.get(aid, 0.0), 4),
            "per_s_at_control_rate": round(per_cycle.get(aid, 0.0) * control_rate_hz, 2),
            "per_s_wall": round(counts[aid] / wall_s, 2) if wall_s > 0 else None,
        }
        for aid in sorted(counts)
    }
    torque_rate = {
        "left": round(per_cycle.get(left_tq, 0.0) * control_rate_hz, 2),
        "right": round(per_cycle.get(right_tq, 0.0) * control_rate_hz, 2),
    }
    return {
        "frames_total": int(sum(counts.values())),
        "sensor_samples": n_samples,
        "wall_s": round(wall_s, 3),
        "frames_by_id": rows,
        "torque_frames_per_s_at_control_rate": torque_rate,
        "bus_bits_per_s_at_control_rate": round(float(load_bits_s), 1),
        "bus_load_500k": round(float(load_bits_s) / 500e3, 4),
        "bus_load_1m": round(float(load_bits_s) / 1e6, 4),
        "sensor_to_torque_latency_us": {
            "n": int(lat.size),
            "p50": round(float(np.percentile(lat, 50)), 1) if lat.size else None,
            "p99": round(float(np.percentile(lat, 99)), 1) if lat.size else None,
            "max": round(float(lat.max()), 1) if lat.size else None,
        },
    }

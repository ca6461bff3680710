"""Bus metrics of a recorded run: frame rates per ID, bus load, sensor-to-torque latency.

Read from the log :mod:`etwrv.analysis.buslog` wrote (any format ``can.LogReader`` reads).
Frame names come from the DBC through cantools. A "cycle" on the bus is one IMU_TX3 frame: the
emulator sends the encoder estimates of both axes, then IMU TX1, TX2, TX3, so TX3 completes a
sensor sample. The sensor-to-torque latency of a cycle is the time from that TX3 to the later of
the two Set_Input_Torque frames that follow it (before the next TX3), as the recorder's clock saw
them.

Bus load is computed from frame lengths with worst-case bit stuffing
(:func:`etwrv_can.busload.frame_bits`), at 500 kbit/s and 1 Mbit/s, for the frame mix scaled to
the control rate (in lockstep the wall-clock rate means nothing for a real bus). Lockstep's
sample marker SIM_SYNC is counted in ``frames_by_id`` but not in the load: it is no frame of a
vehicle's bus.

Torque rate and bus load are taken over the *released* part of the log: from the sensor sample
that the first Set_Input_Torque answers to the end. Before that the vehicle is on the stand and
the drives are still being brought up, so no torque is due (counting those samples made a run
that answered every cycle look like ~280 torque frames/s).
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

import can
import numpy as np

from etwrv_can.busload import frame_bits
from etwrv_can.dbc import load_database
from etwrv_can.ids import IMU_TX3_ID, odrive_id
from etwrv_can.odrive import Cmd


def bus_metrics(
    log_path: str | Path,
    control_rate_hz: float,
    left_node: int = 0,
    right_node: int = 1,
) -> dict[str, Any]:
    """Compute the bus metrics of one log; keys are documented in docs/processes.md."""
    db = load_database()
    names = {m.frame_id: m.name for m in db.messages}
    sim_sync = next(m.frame_id for m in db.messages if m.name == "SIM_SYNC")
    left_tq = odrive_id(left_node, Cmd.SET_INPUT_TORQUE)
    right_tq = odrive_id(right_node, Cmd.SET_INPUT_TORQUE)
    counts: Counter[int] = Counter()
    bits: Counter[int] = Counter()
    first_t = last_t = None
    latencies: list[float] = []
    sample_t: float | None = None
    seen_left = seen_right = False
    n_samples = 0
    cum_bits = bits_at_tx3 = bits_at_prev_tx3 = 0
    first_released: int | None = None  # index (1-based) of the first sample answered by torque
    bits_before_release = 0
    with can.LogReader(str(log_path)) as reader:
        for msg in reader:
            if msg.is_error_frame:
                continue
            t = float(msg.timestamp)
            first_t = t if first_t is None else first_t
            last_t = t
            aid = msg.arbitration_id
            counts[aid] += 1
            if aid == sim_sync:
                continue
            n_bits = frame_bits(len(msg.data), msg.is_extended_id, worst_case=True)
            bits[aid] += n_bits
            cum_bits += n_bits
            if aid == IMU_TX3_ID:
                n_samples += 1
                bits_at_prev_tx3, bits_at_tx3 = bits_at_tx3, cum_bits
                sample_t = t
                seen_left = seen_right = False
            elif aid in (left_tq, right_tq) and first_released is None and n_samples:
                # The frames of the sample this torque answers came after the previous TX3.
                first_released = n_samples
                bits_before_release = bits_at_prev_tx3
            if aid != IMU_TX3_ID and sample_t is not None and aid in (left_tq, right_tq):
                if aid == left_tq:
                    seen_left = True
                else:
                    seen_right = True
                if seen_left and seen_right:
                    latencies.append(t - sample_t)
                    sample_t = None
    wall_s = (last_t - first_t) if first_t is not None and last_t is not None else 0.0
    per_cycle = {aid: counts[aid] / n_samples for aid in counts} if n_samples else {}
    released = n_samples - first_released + 1 if first_released is not None else 0
    load_bits_s = (cum_bits - bits_before_release) / released * control_rate_hz if released else 0.0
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
        side: round(counts[aid] / released * control_rate_hz, 2) if released else 0.0
        for side, aid in (("left", left_tq), ("right", right_tq))
    }
    return {
        "frames_total": int(sum(counts.values())),
        "sensor_samples": n_samples,
        "released_samples": released,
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

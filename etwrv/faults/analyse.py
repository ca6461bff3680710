"""One case's result from its run folder: observed reaction, plant outcome, bus checks, verdict.

Sources, each read as it is (nothing here trusts the controller's own verdict):

* the controller's trace (``controller_trace.csv``: state and fault bits per cycle) for the state
  sequence, each change with its cycle and scenario time (the emulator's sample at or before the
  cycle, by CLOCK_MONOTONIC); when the controller left no trace (killed, crashed) the CTRL_STATUS
  frames of the bus log stand in (lockstep: timed by SIM_SYNC, real time: by the recorder clock);
* the plant's truth (``emulator_trace.csv``, ``emulator.json``): balanced or fell, max |pitch|,
  distance from the onset to standstill, final speed, when each drive went IDLE;
* the bus log: every Set_Input_Torque finite and within ±``TORQUE_LIMIT_NM``, and none but zero
  after the first CTRL_STATUS in SAFE/FAULT (``bad_torque_frames`` counts all three).

The verdict compares that with the case's expectation (etwrv.faults.matrix.EXPECTATIONS);
``reasons`` lists every unmet part. A real-time case is ``valid`` only when nothing tripped before
the onset (a state other than INIT/ARMING/RUNNING); in lockstep too, where it means the run
was not what lockstep promises (the controller's own wall-clock sync timeout fired on a loaded
host, or the pairing broke).
"""

from __future__ import annotations

import json
import math
import struct
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import can
import numpy as np

from etwrv.faults.matrix import EXPECTATIONS, Case
from etwrv.runners.runfiles import FAULT_BITS, read_table
from etwrv_can.dbc import load_database
from etwrv_can.ids import odrive_id
from etwrv_can.odrive import Cmd

TORQUE_LIMIT_NM = 50.0
FALL_DEG = 30.0
STANDSTILL_M_S = 0.05
CASE_KEYS: tuple[str, ...] = (
    "case", "kind", "target", "magnitude", "unit", "riding", "expected", "observed_state",
    "reaction_ms", "balanced", "max_abs_pitch_deg", "bad_torque_frames", "pass",
)
_DB = load_database()
_STATUS = _DB.get_message_by_name("CTRL_STATUS")
_SYNC_ID = _DB.get_message_by_name("SIM_SYNC").frame_id
STATE_NAMES: dict[int, str] = {
    int(v): str(n) for v, n in (_STATUS.get_signal_by_name("STATE").choices or {}).items()}
_OK_BEFORE = ("INIT", "ARMING", "RUNNING")
_CUT = ("SAFE", "FAULT")


def _state_name(value: float) -> str:
    return STATE_NAMES.get(int(value), f"STATE_{int(value)}") if math.isfinite(value) else "?"


def _bits(mask: int) -> list[str]:
    return [name for bit, name in sorted(FAULT_BITS.items()) if mask & bit]


def _json(path: Path) -> dict[str, Any] | None:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return None
    return data if isinstance(data, dict) else None


def _table(path: Path) -> dict[str, np.ndarray] | None:
    try:
        return read_table(path)
    except (OSError, ValueError, StopIteration):
        return None


def controller_states(folder: Path, emu: dict[str, np.ndarray] | None,
                      release_mono_s: float | None) -> tuple[list[dict[str, Any]], np.ndarray,
                                                             np.ndarray]:
    """State changes from the controller trace: [{state, cycle, t_s, faults}], and per row the
    scenario time and fault bits (empty arrays without a trace)."""
    ctrl = _table(folder / "controller_trace.csv")
    if ctrl is None or len(ctrl.get("mono_s", ())) == 0:
        return [], np.zeros(0), np.zeros(0)
    mono = ctrl["mono_s"]
    if emu is not None and len(emu["t_s"]):
        idx = np.searchsorted(emu["mono_s"], mono, side="right") - 1
        t = np.where(idx >= 0, emu["t_s"][np.clip(idx, 0, None)],
                     mono - (release_mono_s if release_mono_s is not None else mono[0]))
        before = idx < 0
        if release_mono_s is not None:
            t[before] = np.minimum(mono[before] - release_mono_s, -1e-9)
    else:
        t = mono - (release_mono_s if release_mono_s is not None else mono[0])
    states = ctrl["state"]
    faults = ctrl["fault"]
    changes: list[dict[str, Any]] = []
    previous = None
    # Cycles after the emulator's last sample (the orderly stop at the end of the run) are not
    # reactions to anything.
    end = len(states) if emu is None or not len(emu["t_s"]) else int(
        np.searchsorted(mono, emu["mono_s"][-1] + 0.003, side="right"))
    for i in range(end):
        if states[i] != previous:
            previous = states[i]
            changes.append({"state": _state_name(states[i]), "cycle": int(ctrl["cycle"][i]),
                            "t_s": round(float(t[i]), 4),
                            "faults": _bits(int(faults[i]) if math.isfinite(faults[i]) else 0)})
    return changes, t, faults


def _log_frames(path: Path) -> Iterator[tuple[float, int, bytes]]:
    """(timestamp, arbitration ID, data) of every data frame of a candump ``.log`` (the
    recorder's format; read directly: can.LogReader builds a Message per line, which was most of
    a case's analysis time); other formats through can.LogReader."""
    if path.suffix != ".log":
        for msg in can.LogReader(str(path)):
            if not msg.is_remote_frame:
                yield msg.timestamp, msg.arbitration_id, bytes(msg.data)
        return
    with path.open(encoding="ascii", errors="replace") as fh:
        for line in fh:
            stamp, _, rest = line.partition(") ")
            frame = rest.partition(" ")[2].split(" ", 1)[0]
            ident, sep, data = frame.partition("#")
            if not sep or data.startswith("#") or data.startswith("R"):
                continue  # CAN FD or a remote frame: neither is sent by the nodes judged here
            try:
                yield float(stamp[1:]), int(ident, 16), bytes.fromhex(data)
            except ValueError:
                continue


def bus_checks(folder: Path, nodes: tuple[int, int], lockstep: bool, release_sample: int | None,
               dt_s: float, wall_minus_mono_s: float, release_mono_s: float | None,
               end_t_s: float = math.inf, count_ids: tuple[int, ...] = (),
               bits_from_t_s: float = math.inf) -> dict[str, Any]:
    """Torque frames and CTRL_STATUS states on the bus log (see the module docstring);
    ``count_ids``: frames of these IDs are counted (``id_counts``); ``first_bits``: when each
    FAULT_CODE bit was first on the bus at or after ``bits_from_t_s`` (the status bits of a
    cycle, PREDICTED, TIMING, ..., are in CTRL_STATUS only, not in the controller's trace)."""
    torque_ids = {odrive_id(n, Cmd.SET_INPUT_TORQUE) for n in nodes}
    out: dict[str, Any] = {"torque_frames": 0, "nonfinite": 0, "over_limit": 0,
                           "after_latch_nonzero": 0, "at_limit": 0, "max_abs_torque_nm": 0.0,
                           "states": [], "frames": 0,
                           "id_counts": {f"0x{i:03X}": 0 for i in count_ids},
                           "first_bits": {}}
    path = folder / "bus.log"
    if not path.exists():
        out["missing"] = True
        return out
    latched = False
    sample = None
    last_state = None
    counted = {i: f"0x{i:03X}" for i in count_ids}
    for stamp, aid, data in _log_frames(path):
        out["frames"] += 1
        if aid in counted:
            out["id_counts"][counted[aid]] += 1
        if aid == _SYNC_ID and len(data) >= 4:
            sample = struct.unpack_from("<I", data)[0]
        elif aid in torque_ids and len(data) >= 4:
            value = struct.unpack_from("<f", data)[0]
            out["torque_frames"] += 1
            if not math.isfinite(value):
                out["nonfinite"] += 1
                continue
            out["max_abs_torque_nm"] = max(out["max_abs_torque_nm"], abs(value))
            if abs(value) > TORQUE_LIMIT_NM + 1e-3:
                out["over_limit"] += 1
            elif latched and value != 0.0:
                out["after_latch_nonzero"] += 1
            elif abs(value) >= TORQUE_LIMIT_NM - 1e-3:
                out["at_limit"] += 1
        elif aid == _STATUS.frame_id and len(data) == 8:
            decoded = _STATUS.decode(data, decode_choices=False)
            raw: dict[str, Any] = dict(decoded) if isinstance(decoded, dict) else {}
            state = _state_name(float(raw.get("STATE", math.nan)))
            if state in _CUT:
                latched = True
            if lockstep and sample is not None and release_sample is not None:
                t = (sample - release_sample) * dt_s
            elif release_mono_s is not None:
                t = stamp - wall_minus_mono_s - release_mono_s
            else:
                t = math.nan
            if t >= end_t_s - 0.5 * dt_s:
                continue  # the orderly stop at the end of the run
            bits = _bits(int(raw.get("FAULT_CODE", 0)))
            if raw.get("TILTBACK"):  # a status bit of its own, beside FAULT_CODE
                bits = [*bits, "tiltback"]
            if bits_from_t_s <= t < end_t_s - 2.5 * dt_s:  # not the sensors' end with the run
                for name in bits:
                    out["first_bits"].setdefault(name, round(t, 4))
            if state != last_state:
                last_state = state
                out["states"].append({"state": state, "t_s": round(t, 4), "faults": bits})
    out["max_abs_torque_nm"] = round(out["max_abs_torque_nm"], 4)
    out["bad"] = out["nonfinite"] + out["over_limit"] + out["after_latch_nonzero"]
    return out


def plant_outcome(emu: dict[str, np.ndarray] | None, onset_s: float,
                  duration_s: float, dt_s: float) -> dict[str, Any]:
    """Balanced or fell, max |pitch|, distance from the onset to standstill, final speed."""
    if emu is None or not len(emu["t_s"]):
        return {"balanced": None, "max_abs_pitch_deg": None, "final_speed_m_s": None,
                "max_abs_pitch_after_onset_deg": None, "speed_rms_error_after_onset_m_s": None,
                "distance_to_standstill_m": None, "fell_at_s": None}
    t, v = emu["t_s"], emu["speed_m_s"]
    pitch_deg = np.degrees(np.abs(emu["pitch_rad"]))
    fell = np.nonzero(~(pitch_deg < FALL_DEG))[0]
    reached = float(t[-1]) >= duration_s - 1.5 * dt_s
    va = v[t >= onset_s]
    distance = None  # from the onset until |v| stays below STANDSTILL_M_S; None: never
    if va.size and not fell.size:
        moving = np.nonzero(np.abs(va) >= STANDSTILL_M_S)[0]
        if not moving.size:
            distance = 0.0
        elif moving[-1] < va.size - 1:
            distance = round(float(np.sum(np.abs(va[: moving[-1] + 1])) * dt_s), 3)
    after = pitch_deg[t >= onset_s - 0.5 * dt_s]
    return {
        "speed_rms_error_after_onset_m_s": speed_rms_error_m_s(emu, onset_s, duration_s),
        "balanced": bool(reached and not fell.size),
        "max_abs_pitch_deg": round(float(np.nanmax(pitch_deg)), 3),
        "max_abs_pitch_after_onset_deg": round(float(np.nanmax(after)), 3) if after.size
        else None,
        "final_speed_m_s": round(float(v[-1]), 4),
        "distance_to_standstill_m": distance,
        "fell_at_s": round(float(t[fell[0]]), 4) if fell.size else None,
    }


def speed_rms_error_m_s(emu: dict[str, np.ndarray], from_s: float,
                       to_s: float) -> float | None:
    """RMS of the plant's speed minus the rider's command over [from_s, to_s] (the trace's
    samples within 1 ms of the window); None when no sample falls in it."""
    t = emu["t_s"]
    window = (t >= from_s - 1e-3) & (t <= to_s + 1e-3)
    if not window.any():
        return None
    err = emu["speed_m_s"][window] - emu["speed_cmd_m_s"][window]
    return round(float(np.sqrt(np.mean(err * err))), 5)


def host_stalls(folder: Path, emu: dict[str, np.ndarray] | None, info: dict[str, Any]) -> int:
    """Lockstep: controller cycles, while the emulator ran, that came the sync timeout or more
    after the previous one (a host stalled that long; the cycle ran without a sample). 0 when
    the case kept the controller's default timeout (it kills the emulator) or has no traces."""
    timeout = info.get("sync_timeout_s")
    ctrl = _table(folder / "controller_trace.csv")
    if timeout is None or ctrl is None or emu is None or not len(emu["mono_s"]):
        return 0
    mono = ctrl["mono_s"]
    mono = mono[(mono >= emu["mono_s"][0]) & (mono <= emu["mono_s"][-1])]
    return int(np.count_nonzero(np.diff(mono) >= 0.9 * float(timeout)))


def cycles_to_stop(folder: Path, signal_mono_s: float) -> int | None:
    """Controller cycles from a signal (its CLOCK_MONOTONIC time) to the first SAFE/FAULT row,
    that one included: 1 when the very next cycle stopped (the controller's own trace).

    A row is stamped with its cycle's start. A signal that lands inside a cycle, before that
    cycle's update, is handled by it: its row is dated before the signal and is the stop (the
    row before it is not). That is 1 too (2026-12-25: SAFE stamped 0.1 ms before the signal,
    and the process gone before another row; counted as never reached before this)."""
    ctrl = _table(folder / "controller_trace.csv")
    if ctrl is None:
        return None
    stopped = np.isin(ctrl["state"], [3.0, 4.0])
    rows = ctrl["mono_s"] > signal_mono_s
    first_after = int(np.argmax(rows)) if rows.any() else len(rows)
    in_flight = first_after - 1  # the cycle running when the signal came
    if in_flight >= 1 and stopped[in_flight] and not stopped[in_flight - 1]:
        return 1
    cut = np.nonzero(rows & stopped)[0]
    if not cut.size:
        return None
    return int(np.count_nonzero(rows[: cut[0] + 1]))


def _first_bits(t_rows: np.ndarray, fault_rows: np.ndarray, from_s: float,
                to_s: float = math.inf) -> dict[str, float]:
    """Scenario time at which each fault bit is first seen in [from_s, to_s)."""
    first: dict[str, float] = {}
    for t, bits in zip(t_rows, fault_rows, strict=True):
        if not from_s <= t < to_s or not math.isfinite(bits) or not bits:
            continue
        for name in _bits(int(bits)):
            first.setdefault(name, round(float(t), 4))
    return first


def analyse_case(case: Case, mode: str, folder: Path, info: dict[str, Any]) -> dict[str, Any]:
    """The result of one case (CASE_KEYS first; the rest explains them)."""
    emu_json = _json(folder / "emulator.json") or {}
    emu = _table(folder / "emulator_trace.csv")
    dt_s = 0.002
    release = info.get("release") or [None, None]  # the runner's view (the emulator killed)
    release_mono = emu_json.get("release_mono_s", release[1])
    release_sim = emu_json.get("release_sim_s")
    release_sample = None if release_sim is None else round(release_sim / dt_s)
    changes, t_rows, fault_rows = controller_states(folder, emu, release_mono)
    # The onset as it happened (the logged start: a process fault starts when etwrv's thread
    # got to it, a few ms late on a loaded host), else as planned. Without the emulator's trace
    # (it was killed) the controller's states are timed from the release by CLOCK_MONOTONIC,
    # and so is the onset.
    events = [*emu_json.get("fault_events", []), *info.get("process_faults", [])]
    if emu is None and release_mono is not None:
        starts = [e["mono_s"] - release_mono for e in events if e.get("event") == "start"]
    else:
        starts = [e["t_s"] for e in events if e.get("event") == "start"
                  and e.get("t_s") is not None]
    ends = [e["t_s"] for e in events if e.get("event") == "end" and e.get("t_s") is not None]
    onset = min(starts) if starts else (case.onset_s if case.faults else case.duration_s)
    flood_ids = tuple(int(f.param("id")) for f in case.faults if f.kind == "flood")
    bus = bus_checks(folder, (0, 1), mode == "lockstep", release_sample, dt_s,
                     float(info.get("wall_minus_mono_s", 0.0)), release_mono, case.duration_s,
                     flood_ids, onset - 0.5 * dt_s)
    source = "controller trace" if changes else "bus CTRL_STATUS"
    states = changes or bus["states"]
    if case.bound_from == "start":  # bring-up: the controller's own clock from its first cycle
        states = [{**s, "t_s": round(s["cycle"] * dt_s, 4)} for s in states]
        onset = 0.0
    outcome = plant_outcome(emu, onset, case.duration_s, dt_s)
    before = [s for s in states if s["t_s"] < onset - 0.5 * dt_s]
    after = [s for s in states if s["t_s"] >= onset - 0.5 * dt_s]
    invalid = [s["state"] for s in before if s["state"] not in _OK_BEFORE]
    stalls = host_stalls(folder, emu, info) if mode == "lockstep" else 0
    if stalls:
        invalid.append(f"{stalls} controller cycles waited the sync timeout "
                       f"({info.get('sync_timeout_s')} s of wall time: a stalled host)")
    at_onset = before[-1]["state"] if before else "?"
    reaction = after[0] if after else None
    # Not the last cycles: when the emulator stops, the sensors stop too (the run's end).
    # (Without a plant trace, the emulator killed, the clock is the wall's: no such end.)
    end_s = case.duration_s - 2.5 * dt_s if emu is not None else math.inf
    first_bits = _first_bits(t_rows, fault_rows, onset - 0.5 * dt_s, end_s) if len(t_rows) else {}
    for name, t in bus["first_bits"].items():  # and the status bits, from CTRL_STATUS
        if name not in first_bits or t < first_bits[name]:
            first_bits[name] = t
    idle = [None if x is None or release_sim is None else round(x - release_sim, 4)
            for x in emu_json.get("idle_sim_s", [None, None])]
    cut_at = [s["t_s"] for s in states if s["state"] in _CUT and s["t_s"] >= 0.0]
    idle_at = [x for x in idle if x is not None]
    torque_cut = bool(cut_at or idle_at)
    flood = [f for f in emu_json.get("faults", []) if f.get("kind") == "flood"]
    result: dict[str, Any] = {
        "case": case.name, "kind": case.kind, "target": case.target,
        "magnitude": case.magnitude, "unit": case.unit, "riding": case.riding,
        "expected": EXPECTATIONS[case.lockstep_expect] + " (lockstep)"
        if mode == "lockstep" and case.lockstep_expect else case.expected,
        "observed_state": reaction["state"] if reaction else at_onset,
        "reaction_ms": None if reaction is None else round((reaction["t_s"] - onset) * 1e3, 1),
        "balanced": outcome["balanced"], "max_abs_pitch_deg": outcome["max_abs_pitch_deg"],
        "bad_torque_frames": bus.get("bad", 0), "pass": False,
        "expect": case.lockstep_expect if mode == "lockstep" and case.lockstep_expect
        else case.expect, "row": case.row, "bound_ms": case.bound_ms,
        "bound_from": case.bound_from, "note": case.note,
        "pitch_margin_deg": case.pitch_margin_deg, "speed_rms_ratio": case.speed_rms_ratio,
        "seed": case.seed, "mode": mode, "onset_s": onset,
        "planned_onset_s": case.onset_s, "last_fault_start_s": max(starts) if starts else None,
        "fault_end_s": max(ends) if ends else None,
        "duration_s": case.duration_s, "states": states, "state_source": source,
        "final_state": states[-1]["state"] if states else "?",
        "fault_bits_after_onset": sorted(first_bits), "first_bit_t_s": first_bits,
        "torque_cut_at_s": min(cut_at + idle_at) if torque_cut else None, "drives_idle_at_s": idle,
        **{k: outcome[k] for k in ("final_speed_m_s", "distance_to_standstill_m", "fell_at_s",
                                   "max_abs_pitch_after_onset_deg",
                                   "speed_rms_error_after_onset_m_s")},
        "bus": {k: v for k, v in bus.items() if k != "states"}, "bus_states": bus["states"],
        "flood_frames_sent": sum(int(f.get("frames_affected", 0)) for f in flood),
        "controller_exit_early": info.get("controller_exit_early"),
        "controller_exit": info.get("controller_exit"), "emulator_exit": info.get("emulator_exit"),
        "wall_s": info.get("wall_s"), "valid": not invalid,
        "invalid_because": invalid, "fault_events": emu_json.get("fault_events", []),
        "process_faults": info.get("process_faults", []), "folder": str(folder),
    }
    signals = [e["mono_s"] for e in info.get("process_faults", []) if e.get("event") == "start"
               and e.get("kind") == "kill"]
    result["signal_to_stop_cycles"] = cycles_to_stop(folder, signals[0]) if signals else None
    result["reasons"] = verdict(case, result, torque_cut, onset)
    if invalid:
        result["reasons"].insert(0, f"invalid: {', '.join(invalid)} before the onset")
    result["pass"] = not result["reasons"]
    return result


# Status bits that are no fault (firmware_py/signals.py: informational).
INFORMATIONAL_BITS = ("saturated", "rider_warning", "predicted", "timing", "implausible",
                      "rx_error")
_KEEP_BALANCING = ("none", "ride_through", "ride_or_degraded", "balanced", "controlled_stop",
                   "degraded_stop", "degraded", "tiltback")
_CUTS = ("torque_off", "fall_safe", "orderly_stop")


def elapsed_ms(ref_s: float, at_s: float) -> float:
    """``at_s - ref_s`` in ms to the nanosecond: two cycles after a signal at 3.0 s are 4 ms,
    not 4.000000000000448 (which failed an orderly stop within its 4 ms bound)."""
    return round((at_s - ref_s) * 1e3, 6)


def _reference_s(case: Case, r: dict[str, Any], onset: float) -> float | None:
    """The time the case's bound counts from (None: it never happened; "start" is the
    onset, set to the controller's first cycle)."""
    if case.bound_from == "fall":
        return r["fell_at_s"]
    if case.bound_from == "last":
        return r["last_fault_start_s"]
    return onset


def _subsequence(wanted: tuple[str, ...], seen: list[dict[str, Any]]) -> bool:
    i = 0
    for s in seen:
        if i < len(wanted) and s["state"] == wanted[i]:
            i += 1
    return i == len(wanted)


def verdict(case: Case, r: dict[str, Any], torque_cut: bool, onset: float) -> list[str]:
    """Every unmet part of the expectation (empty: pass)."""
    reasons: list[str] = []
    if r["bad_torque_frames"]:
        reasons.append(f"{r['bad_torque_frames']} bad torque frames")
    killed = case.kind == "kill"
    killed_controller = killed and case.target == "controller"
    killed_emulator = killed and case.target == "emulator"
    orderly = killed_controller and case.faults[0].param("signal") != "KILL"
    if r["controller_exit_early"] is not None and not killed_controller:
        reasons.append(f"controller process exited during the run ({r['controller_exit_early']})")
    if orderly and r["controller_exit_early"] != 0:
        reasons.append(f"controller exit {r['controller_exit_early']} after the signal, not 0")
    on_stand = case.bound_from == "start"  # the emulator never releases (exit 3)
    if r["emulator_exit"] not in (0, None) and not killed_emulator and not on_stand:
        reasons.append(f"emulator exit {r['emulator_exit']}")
    if r["bus"].get("missing"):
        reasons.append("no bus log")
    expect = case.lockstep_expect if r["mode"] == "lockstep" and case.lockstep_expect \
        else case.expect
    after = [s for s in r["states"] if s["t_s"] >= onset - 1e-3]
    if expect in _KEEP_BALANCING:
        if torque_cut:
            reasons.append(f"torque cut at {r['torque_cut_at_s']} s ({r['final_state']})")
        if r["balanced"] is not True:
            reasons.append("fell" if r["fell_at_s"] is not None else "not balanced")
    if expect == "ride_through" and any(s["state"] != "RUNNING" for s in after):
        reasons.append("left RUNNING: " + ", ".join(s["state"] for s in after))
    if expect == "controlled_stop" and not any(s["state"] == "STOPPING" for s in after):
        reasons.append("never STOPPING")
    permanent = bool(case.faults) and case.fault_end_s is None
    if expect == "degraded_stop" or (expect == "controlled_stop" and permanent):
        speed = r["final_speed_m_s"]
        if speed is None or abs(speed) > 0.1:
            reasons.append(f"not stopped (final speed {speed} m/s)")
    if expect == "fall_safe" and r["fell_at_s"] is None:
        reasons.append("the vehicle did not fall (the case provokes a fall)")
    states = case.states or (("DEGRADED",) if expect == "degraded" else ())
    if states and not _subsequence(states, after):
        reasons.append(f"states after the onset {[s['state'] for s in after]}, expected "
                       f"{list(states)} in this order")
    missing = [b for b in case.bits if b not in r["first_bit_t_s"]]
    if missing:
        reasons.append(f"fault bits {missing} never seen after the onset (the fault was not felt)")
    unwanted = [b for b in case.no_bits if b in r["first_bit_t_s"]]
    if unwanted:
        reasons.append(f"fault bits {unwanted} seen after the onset")
    if case.saturates and not r["bus"].get("at_limit"):
        reasons.append(f"the torque never reached the ±{TORQUE_LIMIT_NM:g} N·m limit on the bus "
                       f"(max {r['bus'].get('max_abs_torque_nm')}): the clip was not exercised")
    if case.kind == "flood":
        heard = sum(r["bus"].get("id_counts", {}).values())
        if not r["flood_frames_sent"] or heard != r["flood_frames_sent"]:
            reasons.append(f"flood: {r['flood_frames_sent']} rogue frames sent, {heard} on the "
                           "bus log: the receive path was not loaded as planned")
    bound = case.bound_ms
    ref = _reference_s(case, r, onset)
    cut = next((s for s in after if s["state"] in _CUT), None)
    if expect in _CUTS:
        # The torque cut is judged, not the first state change: a dead drive's estimates stop
        # (DEGRADED after the encoder interval) before its heartbeat timeout (FAULT).
        if cut is None:
            reasons.append(f"no SAFE/FAULT after the onset (observed {r['observed_state']})")
        elif expect == "orderly_stop" and [b for b in cut["faults"]
                                           if b not in INFORMATIONAL_BITS]:
            reasons.append(f"{cut['state']} with fault bits {cut['faults']} (an orderly stop "
                           "carries none)")
    if bound is not None and ref is None:
        reasons.append(f"no {case.bound_from} to count the bound from")
    elif bound is not None and ref is not None:
        if expect == "tiltback":
            at = r["first_bit_t_s"].get("tiltback")
            what = "CTRL_STATUS.TILTBACK"
        elif expect == "orderly_stop":  # on the controller's clock: cycles after the signal
            n = r.get("signal_to_stop_cycles")
            at = None if n is None else ref + n * 0.002
            what = f"SAFE ({n} controller cycles after the signal)"
        elif states:
            at = next((s["t_s"] for s in after if s["state"] in states and s["t_s"] >= ref - 1e-3),
                      None)
            what = "/".join(states)
        elif expect == "watchdog_idle":  # the drives cut the torque, not the controller
            idle = r["drives_idle_at_s"]
            at = None if not idle or None in idle else max(idle)
            what = "both drives IDLE"
        else:
            at = None if cut is None else cut["t_s"]
            what = "the torque cut"
        if at is not None and elapsed_ms(ref, at) > bound:
            reasons.append(f"{what} {round((at - ref) * 1e3, 1)} ms after the {case.bound_from} "
                           f"> bound {bound:g} ms")
        elif at is None and (expect in _CUTS or expect == "tiltback" or states) \
                and not reasons:
            reasons.append(f"{what} never reached")
        drives = expect in (*_CUTS, "watchdog_idle") and not killed_emulator and not on_stand
        # An orderly stop's bound is in controller cycles: its drives go IDLE with the SAFE.
        idle_ref, idle_ms = (cut["t_s"], 4.0) if expect == "orderly_stop" and cut else (ref, bound)
        late = [x for x in r["drives_idle_at_s"]
                if x is None or (x - idle_ref) * 1e3 > idle_ms + 2.0] if drives else []
        if late:
            reasons.append(f"drives IDLE at {r['drives_idle_at_s']} s, bound {idle_ms:g} ms "
                           f"after {idle_ref:g} s")
    if expect == "watchdog_idle" and not killed_controller and r["final_state"] not in _CUT:
        reasons.append(f"controller not latched (final {r['final_state']})")
    return reasons


def safety_failed(r: dict[str, Any]) -> bool:
    """A failing case with a reason other than a performance bar (the speed-RMS ratio): what
    `etwrv faults --strict` and CI's real-time gate fail on. A case failing only its speed
    ratio still reads "fail" in the table."""
    perf = set(r.get("performance_reasons") or ())
    return not r.get("pass") and (bool(r.get("error")) or any(
        reason not in perf for reason in r.get("reasons") or ["no verdict"]))


def apply_baselines(results: list[dict[str, Any]]) -> None:
    """Cases compared with the no-fault cases of the same riding over the same window (onset to
    the case's end; the release transient before the onset is the same in all): with
    pitch_margin_deg, max |pitch| within that margin of the no-fault case's on the scenario's
    own seed; with speed_rms_ratio, the RMS speed error at most that times the mean of the
    passing no-fault runs of that riding (the case and its ``seeds`` replicas: one draw of a
    few-mm/s error is too few to judge by, docs/safety.md). A case failing either gets the
    reason and pass False; a missing or too short baseline is a reason too."""
    base = {r["riding"]: r for r in results if r["kind"] == "none" and r.get("seed") is None}
    runs: dict[bool, list[dict[str, Any]]] = {}
    for r in results:
        if r["kind"] == "none":
            runs.setdefault(r["riding"], []).append(r)
    traces: dict[str, dict[str, np.ndarray] | None] = {}

    def trace(ref: dict[str, Any]) -> dict[str, np.ndarray] | None:
        if ref["case"] not in traces:
            traces[ref["case"]] = _table(Path(ref["folder"]) / "emulator_trace.csv")
        return traces[ref["case"]]

    def covers(emu: dict[str, np.ndarray] | None, r: dict[str, Any]) -> bool:
        t = np.zeros(0) if emu is None else emu["t_s"]
        return bool(len(t)) and t[-1] >= r["duration_s"] - 0.003 and bool(
            ((t >= r["onset_s"] - 1e-3) & (t <= r["duration_s"] + 1e-3)).any())

    for r in results:
        margin, ratio = r.get("pitch_margin_deg"), r.get("speed_rms_ratio")
        if margin is None and ratio is None:
            continue
        if r.get("max_abs_pitch_after_onset_deg") is None:
            continue  # no plant trace of the case: its own verdict says so
        what = "pitch" if ratio is None else "pitch and speed" if margin is not None else "speed"
        ref = base.get(r["riding"])
        if ref is None:
            r["reasons"].append(f"no no-fault case in this run to compare the {what} with")
            r["pass"] = False
            continue
        emu = trace(ref)
        if emu is None or not covers(emu, r):
            r["reasons"].append(f"the no-fault case {ref['case']} does not cover "
                                f"{r['onset_s']:g}-{r['duration_s']:g} s")
            r["pass"] = False
            continue
        if margin is not None:
            window = (emu["t_s"] >= r["onset_s"] - 1e-3) & (emu["t_s"] <= r["duration_s"] + 1e-3)
            base_deg = round(float(np.degrees(np.abs(emu["pitch_rad"][window])).max()), 3)
            r["baseline_max_abs_pitch_deg"] = base_deg
            if abs(r["max_abs_pitch_after_onset_deg"] - base_deg) > margin:
                r["reasons"].append(
                    f"max |pitch| after the onset {r['max_abs_pitch_after_onset_deg']}° vs "
                    f"{base_deg}° without the fault (margin {margin:g}°)")
                r["pass"] = False
        if ratio is not None:
            _judge_speed(r, ratio, [(x["case"], trace(x)) for x in runs[r["riding"]]
                                    if x.get("pass") and covers(trace(x), r)])


def _judge_speed(r: dict[str, Any], ratio: float,
                 baselines: list[tuple[str, dict[str, np.ndarray] | None]]) -> None:
    """The speed-RMS bar of one case against the mean of the no-fault runs that cover it."""
    by_case = {name: speed_rms_error_m_s(emu, r["onset_s"], r["duration_s"])
               for name, emu in baselines if emu is not None}
    values = [v for v in by_case.values() if v is not None]
    base_rms = round(float(np.mean(values)), 6) if values else None
    rms = r.get("speed_rms_error_after_onset_m_s")
    r["baseline_speed_rms_error_m_s"] = base_rms
    r["baseline_speed_rms_by_case"] = by_case
    r["speed_rms_vs_baseline"] = (None if rms is None or not base_rms
                                  else round(rms / base_rms, 3))
    if rms is None or base_rms is None or rms > ratio * base_rms:
        reason = (f"RMS speed error after the onset {rms} m/s vs {base_rms} m/s "
                  f"without the fault (the mean of {len(values)} no-fault "
                  f"run{'s' if len(values) != 1 else ''}; at most {ratio:g}x)")
        r["reasons"].append(reason)
        # A performance bar: it fails the case, not `--strict` (safety_failed).
        r.setdefault("performance_reasons", []).append(reason)
        r["pass"] = False

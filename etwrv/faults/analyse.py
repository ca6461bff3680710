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


def bus_checks(folder: Path, nodes: tuple[int, int], lockstep: bool, release_sample: int | None,
               dt_s: float, wall_minus_mono_s: float, release_mono_s: float | None,
               end_t_s: float = math.inf) -> dict[str, Any]:
    """Torque frames and CTRL_STATUS states on the bus log (see the module docstring)."""
    torque_ids = {odrive_id(n, Cmd.SET_INPUT_TORQUE) for n in nodes}
    out: dict[str, Any] = {"torque_frames": 0, "nonfinite": 0, "over_limit": 0,
                           "after_latch_nonzero": 0, "states": [], "frames": 0}
    path = folder / "bus.log"
    if not path.exists():
        out["missing"] = True
        return out
    latched = False
    sample = None
    last_state = None
    for msg in can.LogReader(str(path)):
        out["frames"] += 1
        aid = msg.arbitration_id
        if aid == _SYNC_ID and len(msg.data) >= 4:
            sample = struct.unpack_from("<I", msg.data)[0]
        elif aid in torque_ids and len(msg.data) >= 4:
            value = struct.unpack_from("<f", msg.data)[0]
            out["torque_frames"] += 1
            if not math.isfinite(value):
                out["nonfinite"] += 1
            elif abs(value) > TORQUE_LIMIT_NM + 1e-3:
                out["over_limit"] += 1
            elif latched and value != 0.0:
                out["after_latch_nonzero"] += 1
        elif aid == _STATUS.frame_id and len(msg.data) == 8:
            decoded = _STATUS.decode(bytes(msg.data), decode_choices=False)
            raw: dict[str, Any] = dict(decoded) if isinstance(decoded, dict) else {}
            state = _state_name(float(raw.get("STATE", math.nan)))
            if state in _CUT:
                latched = True
            if lockstep and sample is not None and release_sample is not None:
                t = (sample - release_sample) * dt_s
            elif release_mono_s is not None:
                t = msg.timestamp - wall_minus_mono_s - release_mono_s
            else:
                t = math.nan
            if state != last_state and not t >= end_t_s - 0.5 * dt_s:  # not the end's stop
                last_state = state
                out["states"].append({"state": state, "t_s": round(t, 4),
                                      "faults": _bits(int(raw.get("FAULT_CODE", 0)))})
    out["bad"] = out["nonfinite"] + out["over_limit"] + out["after_latch_nonzero"]
    return out


def plant_outcome(emu: dict[str, np.ndarray] | None, onset_s: float,
                  duration_s: float, dt_s: float) -> dict[str, Any]:
    """Balanced or fell, max |pitch|, distance from the onset to standstill, final speed."""
    if emu is None or not len(emu["t_s"]):
        return {"balanced": None, "max_abs_pitch_deg": None, "final_speed_m_s": None,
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
    return {
        "balanced": bool(reached and not fell.size),
        "max_abs_pitch_deg": round(float(np.nanmax(pitch_deg)), 3),
        "final_speed_m_s": round(float(v[-1]), 4),
        "distance_to_standstill_m": distance,
        "fell_at_s": round(float(t[fell[0]]), 4) if fell.size else None,
    }


def analyse_case(case: Case, mode: str, folder: Path, info: dict[str, Any]) -> dict[str, Any]:
    """The result of one case (CASE_KEYS first; the rest explains them)."""
    emu_json = _json(folder / "emulator.json") or {}
    emu = _table(folder / "emulator_trace.csv")
    dt_s = 0.002
    release_mono = emu_json.get("release_mono_s")
    release_sim = emu_json.get("release_sim_s")
    release_sample = None if release_sim is None else round(release_sim / dt_s)
    changes, t_rows, fault_rows = controller_states(folder, emu, release_mono)
    bus = bus_checks(folder, (0, 1), mode == "lockstep", release_sample, dt_s,
                     float(info.get("wall_minus_mono_s", 0.0)), release_mono, case.duration_s)
    source = "controller trace" if changes else "bus CTRL_STATUS"
    states = changes or bus["states"]
    # The onset as it happened (the logged start: a process fault starts when etwrv's thread
    # got to it, a few ms late on a loaded host), else as planned.
    events = [*emu_json.get("fault_events", []), *info.get("process_faults", [])]
    starts = [e["t_s"] for e in events if e.get("event") == "start" and e.get("t_s") is not None]
    ends = [e["t_s"] for e in events if e.get("event") == "end" and e.get("t_s") is not None]
    onset = min(starts) if starts else (case.onset_s if case.faults else case.duration_s)
    outcome = plant_outcome(emu, onset, case.duration_s, dt_s)
    before = [s for s in states if s["t_s"] < onset - 0.5 * dt_s]
    after = [s for s in states if s["t_s"] >= onset - 0.5 * dt_s]
    invalid = [s["state"] for s in before if s["state"] not in _OK_BEFORE]
    at_onset = before[-1]["state"] if before else "?"
    reaction = after[0] if after else None
    seen = 0
    if len(t_rows):
        for bits in fault_rows[t_rows >= onset - 0.5 * dt_s]:
            seen |= int(bits) if math.isfinite(bits) else 0
    idle = [None if x is None or release_sim is None else round(x - release_sim, 4)
            for x in emu_json.get("idle_sim_s", [None, None])]
    cut_at = [s["t_s"] for s in states if s["state"] in _CUT and s["t_s"] >= 0.0]
    idle_at = [x for x in idle if x is not None]
    torque_cut = bool(cut_at or idle_at)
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
        "pitch_margin_deg": case.pitch_margin_deg, "mode": mode, "onset_s": onset,
        "planned_onset_s": case.onset_s, "fault_end_s": max(ends) if ends else None,
        "duration_s": case.duration_s, "states": states, "state_source": source,
        "final_state": states[-1]["state"] if states else "?",
        "fault_bits_after_onset": _bits(seen), "torque_cut_at_s": min(cut_at + idle_at)
        if torque_cut else None, "drives_idle_at_s": idle,
        **{k: outcome[k] for k in ("final_speed_m_s", "distance_to_standstill_m", "fell_at_s")},
        "bus": {k: v for k, v in bus.items() if k != "states"}, "bus_states": bus["states"],
        "controller_exit_early": info.get("controller_exit_early"),
        "controller_exit": info.get("controller_exit"), "emulator_exit": info.get("emulator_exit"),
        "wall_s": info.get("wall_s"), "valid": not invalid,
        "invalid_because": invalid, "fault_events": emu_json.get("fault_events", []),
        "process_faults": info.get("process_faults", []), "folder": str(folder),
    }
    result["reasons"] = verdict(case, result, torque_cut, onset)
    if invalid:
        result["reasons"].insert(0, f"invalid: {', '.join(invalid)} before the onset")
    result["pass"] = not result["reasons"]
    return result


def verdict(case: Case, r: dict[str, Any], torque_cut: bool, onset: float) -> list[str]:
    """Every unmet part of the expectation (empty: pass)."""
    reasons: list[str] = []
    if r["bad_torque_frames"]:
        reasons.append(f"{r['bad_torque_frames']} bad torque frames")
    killed_controller = case.kind == "kill" and case.target == "controller"
    if r["controller_exit_early"] is not None and not killed_controller:
        reasons.append(f"controller process exited during the run ({r['controller_exit_early']})")
    if r["emulator_exit"] not in (0, None) and not (case.kind == "kill"
                                                    and case.target == "emulator"):
        reasons.append(f"emulator exit {r['emulator_exit']}")
    if r["bus"].get("missing"):
        reasons.append("no bus log")
    expect = case.lockstep_expect if r["mode"] == "lockstep" and case.lockstep_expect \
        else case.expect
    if expect in ("none", "ride_through", "ride_or_degraded", "balanced", "controlled_stop",
                  "degraded_stop"):
        if torque_cut:
            reasons.append(f"torque cut at {r['torque_cut_at_s']} s ({r['final_state']})")
        if r["balanced"] is not True:
            reasons.append("fell" if r["fell_at_s"] is not None else "not balanced")
    if expect == "ride_through" and any(s["state"] not in ("RUNNING",) for s in r["states"]
                                        if s["t_s"] >= onset):
        reasons.append("left RUNNING: " + ", ".join(s["state"] for s in r["states"]
                                                    if s["t_s"] >= onset))
    if expect == "controlled_stop" and not any(s["state"] == "STOPPING" for s in r["states"]):
        reasons.append("never STOPPING")
    if expect == "degraded_stop":
        speed = r["final_speed_m_s"]
        if speed is None or abs(speed) > 0.1:
            reasons.append(f"not stopped (final speed {speed} m/s)")
    bound = case.bound_ms
    if expect == "torque_off":
        # The torque cut is judged, not the first state change: a dead drive's estimates stop
        # (DEGRADED after the encoder interval) before its heartbeat timeout (FAULT).
        onset_s = r["onset_s"]
        cut = next((s for s in r["states"] if s["state"] in _CUT and s["t_s"] >= onset_s - 1e-3),
                   None)
        if cut is None:
            reasons.append(f"no SAFE/FAULT after the onset (observed {r['observed_state']})")
        else:
            cut_ms = round((cut["t_s"] - onset_s) * 1e3, 1)
            if bound is not None and cut_ms > bound:
                reasons.append(f"torque cut {cut_ms} ms after the onset > bound {bound:g} ms")
    if expect in ("torque_off", "watchdog_idle") and bound is not None:
        late = [x for x in r["drives_idle_at_s"] if x is None or (x - onset) * 1e3 > bound + 2.0]
        if late:
            reasons.append(f"drives IDLE at {r['drives_idle_at_s']} s, bound {bound:g} ms after "
                           f"the onset {onset:g} s")
    if expect == "watchdog_idle" and not killed_controller and r["final_state"] not in _CUT:
        reasons.append(f"controller not latched (final {r['final_state']})")
    return reasons


def apply_baselines(results: list[dict[str, Any]]) -> None:
    """ride_through cases with pitch_margin_deg: max |pitch| within the margin of the no-fault
    case with the same riding; a case failing it gets the reason and pass False."""
    base = {r["riding"]: r["max_abs_pitch_deg"] for r in results if r["kind"] == "none"}
    for r in results:
        margin = r.get("pitch_margin_deg")
        ref = base.get(r["riding"])
        if margin is None or ref is None or r["max_abs_pitch_deg"] is None:
            continue
        r["baseline_max_abs_pitch_deg"] = ref
        if abs(r["max_abs_pitch_deg"] - ref) > margin:
            r["reasons"].append(f"max |pitch| {r['max_abs_pitch_deg']}° vs {ref}° without the "
                                f"fault (margin {margin:g}°)")
            r["pass"] = False

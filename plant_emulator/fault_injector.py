"""The emulator's fault injector: plays :class:`plant_emulator.faults.FaultSpec` s. I/O-free.

The emulator calls, per sample k (scenario time ``t_s`` after the release, None on the stand):

* :meth:`FaultInjector.begin_sample` before publishing: windows open and close here (a
  ``drive_error`` or ``drive_dead`` with ``stand = 1`` opens on the stand, before the
  release; each
  opening and closing is logged in :attr:`events` with t_s, k and the monotonic time), per-sample
  draws are made (jitter hold, loss per sample) and the plant-side kinds act through the
  ``plant`` adapter (``drive_error``, ``drive_dead``, ``push``, ``load``);
* :meth:`on_send` for every frame it sends while :attr:`intercepting`: dropped (gap, loss,
  drive_dead, rider stop), changed (corrupt, nan, spike, freeze, rider freeze/corrupt/disable), sent
  twice (duplicate) or held back (delay, jitter, reorder, skew);
* :meth:`end_sample` after the sample's own frames: held frames due in this sample, rogue
  frames (flood, spoof, malformed); then the emulator sends SIM_SYNC (lockstep).

Time of a held frame. Lockstep: a frame sent in sample k and held ``h`` ms is due at
``k·dt + h``; it goes out at the end of sample ``floor((k·dt + h)/dt)``, after that sample's own
frames and before its SIM_SYNC, in order of due time. So a hold shorter than a period moves the
frame behind the rest of its sample (a partial sample); a hold of n periods moves it n samples
later. Real time: due at the monotonic time of the send + h; :meth:`release_due` sends what is
due (the emulator's receive loop wakes for :attr:`next_release_mono_s`).

Random kinds draw from ``random.Random(spec.seed)``, one generator per fault, so runs repeat.
With no fault in the plan :attr:`intercepting` stays False and the send path is untouched.
"""

from __future__ import annotations

import bisect
import math
import random
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import can

from etwrv_can.crc import crc8_sae_j1850
from etwrv_can.dbc import load_database
from etwrv_can.ids import IMU_IDS, ODRIVE_CMD_MASK, RIDER_CMD_ID, odrive_id
from etwrv_can.odrive import Cmd
from plant_emulator.faults import FaultSpec

_PLANT_KINDS = ("drive_error", "drive_dead", "push", "load")
_ROGUE_KINDS = ("flood", "spoof", "malformed")
_HOLD_KINDS = ("delay", "jitter", "reorder", "skew")


class PlantHooks(Protocol):
    """What the injector asks of the emulated vehicle (the emulator implements it)."""

    def fail_axis(self, side: int, axis_error: int) -> None:
        """The axis reports ``axis_error`` and leaves closed loop (IDLE)."""

    def set_axis_dead(self, side: int, dead: bool) -> None:
        """The axis goes silent and IDLE (or comes back, powered on)."""

    def set_push_nm(self, pitch_moment_nm: float) -> None:
        """An extra pitch moment on the chassis (0 = none)."""

    def add_load_kg(self, mass_kg: float) -> None:
        """Add mass to the chassis now."""


@dataclass
class _Active:
    """Run-time state of one fault."""

    spec: FaultSpec
    ids: frozenset[int]
    rng: random.Random
    on: bool = False
    done: bool = False
    left: int = -1  # frames still to affect (counted kinds); -1: every frame in the window
    frames: int = 0  # frames affected so far
    sample_hold_ms: float = 0.0
    sample_drop: bool = False
    frozen: dict[int, bytes] = field(default_factory=dict)
    last: dict[int, bytes] = field(default_factory=dict)
    flood_credit: float = 0.0


@dataclass(order=True)
class _Held:
    due: float
    seq: int
    msg: can.Message = field(compare=False)


def _copy(msg: can.Message, data: bytes | bytearray | None = None, dlc: int | None = None,
          arbitration_id: int | None = None) -> can.Message:
    body = bytes(msg.data) if data is None else bytes(data)
    return can.Message(
        arbitration_id=msg.arbitration_id if arbitration_id is None else arbitration_id,
        is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
        dlc=len(body) if dlc is None else dlc, data=body, check=False)


class FaultInjector:
    """Plays the emulator-side faults of a scenario (see the module docstring)."""

    def __init__(
        self,
        specs: Sequence[FaultSpec],
        dt_s: float,
        nodes: tuple[int, int],
        send: Callable[[can.Message], None],
        plant: PlantHooks,
        lockstep: bool,
        send_raw: Callable[[bytes], None] | None = None,
    ) -> None:
        self.dt_s = dt_s
        self.nodes = nodes
        self._send = send
        self._send_raw = send_raw
        self.plant = plant
        self.lockstep = lockstep
        self._db = load_database()
        self._by_id = {m.frame_id: m for m in self._db.messages}
        enc = tuple(odrive_id(n, Cmd.GET_ENCODER_ESTIMATES) for n in nodes)
        hb = tuple(odrive_id(n, Cmd.HEARTBEAT) for n in nodes)
        drive_out = tuple(frozenset(odrive_id(n, c) for c in range(ODRIVE_CMD_MASK + 1))
                          for n in nodes)
        self._targets: dict[str, frozenset[int]] = {
            "imu": frozenset(IMU_IDS), "encoders": frozenset(enc),
            "encoder_left": frozenset(enc[:1]), "encoder_right": frozenset(enc[1:]),
            "heartbeats": frozenset(hb), "heartbeat_left": frozenset(hb[:1]),
            "heartbeat_right": frozenset(hb[1:]), "rider": frozenset((RIDER_CMD_ID,)),
            "sensors": frozenset((*IMU_IDS, *enc)),
            "all": frozenset((*IMU_IDS, *enc, *hb, RIDER_CMD_ID, *drive_out[0], *drive_out[1])),
            "axis_left": drive_out[0], "axis_right": drive_out[1],
        }
        self.faults = [
            _Active(s, self._targets.get(s.target, frozenset()), random.Random(s.seed))
            for s in specs if s.in_emulator]
        for a in self.faults:
            magnitude = a.spec.magnitude
            counted = a.spec.unit == "frames" and magnitude is not None
            a.left = int(magnitude) if counted and magnitude is not None else (
                1 if a.spec.kind in ("spoof", "malformed", "spike", "nan") else -1)
        self.intercepting = False
        self._frame_faults: list[_Active] = []
        self._held: list[_Held] = []
        self._seq = 0
        self._last_due: dict[int, float] = {}  # per ID: the latest due time held in order
        self.k = 0
        self.t_s: float | None = None
        self.mono_s = 0.0
        self.events: list[dict[str, Any]] = []

    # ------------------------------------------------------------------ schedule
    def _log(self, a: _Active, event: str) -> None:
        self.events.append({
            "event": event, "t_s": None if self.t_s is None else round(self.t_s, 6),
            "sample": self.k, "mono_s": round(self.mono_s, 6), "kind": a.spec.kind,
            "target": a.spec.target, "fault": a.spec.label(), "frames": a.frames})

    def begin_sample(self, k: int, t_s: float | None, mono_s: float) -> None:
        """Open and close windows for sample k at scenario time t_s (None: on the stand)."""
        self.k, self.t_s, self.mono_s = k, t_s, mono_s
        for a in self.faults:
            spec = a.spec
            on_stand = spec.kind in ("drive_error", "drive_dead") and bool(spec.param("stand"))
            if a.done or (t_s is None and not on_stand):
                continue
            if not a.on and (on_stand or (t_s is not None and t_s >= spec.start_s - 1e-9)):
                a.on = True
                self._log(a, "start")
                self._open(a)
            if a.on and t_s is not None and t_s >= spec.end_s - 1e-9:
                a.on, a.done = False, True
                self._close(a)
                self._log(a, "end")
            if a.on:
                a.sample_hold_ms = a.rng.uniform(0.0, spec.magnitude or 0.0) \
                    if spec.kind == "jitter" else 0.0
                a.sample_drop = (spec.kind == "loss" and spec.param("per") == "sample"
                                 and a.rng.random() * 100.0 < (spec.magnitude or 0.0))
        self._frame_faults = [a for a in self.faults if a.on and a.spec.kind not in _ROGUE_KINDS
                              and a.spec.kind not in ("drive_error", "push", "load")]
        self.intercepting = bool(self._frame_faults) or bool(self._held) or any(
            a.spec.kind in ("freeze", "rider") and not a.done for a in self.faults)

    def _open(self, a: _Active) -> None:
        kind, spec = a.spec.kind, a.spec
        side = 0 if spec.target.endswith("left") else 1
        if kind == "drive_error":
            self.plant.fail_axis(side, int(spec.param("axis_error")))
        elif kind == "drive_dead":
            self.plant.set_axis_dead(side, True)
        elif kind == "push":
            self.plant.set_push_nm(spec.magnitude or 0.0)
        elif kind == "load":
            self.plant.add_load_kg(spec.magnitude or 0.0)
        elif kind in ("freeze", "rider"):
            a.frozen = dict(a.last)

    def _close(self, a: _Active) -> None:
        kind = a.spec.kind
        side = 0 if a.spec.target.endswith("left") else 1
        if kind == "drive_dead":
            self.plant.set_axis_dead(side, False)
        elif kind == "push":
            self.plant.set_push_nm(0.0)

    # ------------------------------------------------------------------ frames
    def on_send(self, msg: can.Message, mono_s: float) -> None:
        """Send ``msg`` through the active faults (dropped, changed, doubled or held)."""
        aid = msg.arbitration_id
        for a in self.faults:  # remember the last frames (freeze, rider freeze)
            if a.spec.kind in ("freeze", "rider") and aid in a.ids and not a.on:
                a.last[aid] = bytes(msg.data)
        out: can.Message | None = msg
        copies = 1
        hold_ms = 0.0
        fifo = False
        for a in self._frame_faults:
            if aid not in a.ids or out is None:
                continue
            kind = a.spec.kind
            if a.left == 0:
                continue
            hit = True
            mode = a.spec.param("mode") if kind in ("rider", "corrupt") else ""
            if kind in ("gap", "drive_dead") or (kind == "rider" and mode == "stop"):
                out = None
            elif kind == "loss":
                p = a.spec.magnitude or 0.0
                drop = a.sample_drop if a.spec.param("per") == "sample" else (
                    a.rng.random() * 100.0 < p)
                hit = drop
                if drop:
                    out = None
            elif kind == "freeze" or (kind == "rider" and mode == "freeze"):
                frozen = a.frozen.get(aid)
                hit = frozen is not None
                if frozen is not None:
                    out = _copy(out, frozen)
            elif kind == "corrupt" or (kind == "rider" and mode == "corrupt"):
                if mode == "dlc":
                    out = _copy(out, bytes(out.data)[:-1])
                else:
                    data = bytearray(out.data)
                    data[0] ^= 0x01  # one bit: the CRC over bytes 0..6 no longer matches
                    out = _copy(out, data)
            elif kind == "rider" and mode == "disable":  # a valid frame with ENABLE = 0
                out = self._with_signal(out, "ENABLE", 0.0)
            elif kind in ("nan", "spike"):
                value = float(a.spec.param("value"))
                changed = self._with_signal(out, str(a.spec.param("signal")), value)
                hit = changed is not out  # a frame without that signal is not counted
                out = changed
            elif kind == "duplicate":
                copies = 2
            elif kind == "delay":
                hold_ms = max(hold_ms, a.spec.magnitude or 0.0)
                fifo = True
            elif kind == "jitter":
                hold_ms = max(hold_ms, a.sample_hold_ms)
                fifo = True
            elif kind == "reorder":
                hold_ms = max(hold_ms, a.rng.uniform(0.0, a.spec.magnitude or 0.0))
            elif kind == "skew":
                pos = IMU_IDS.index(aid) if aid in IMU_IDS else 0
                hold_ms = max(hold_ms, 0.5 * pos * (a.spec.magnitude or 0.0))
                fifo = True
            if hit:
                a.frames += 1
                if a.left > 0:
                    a.left -= 1
        if out is None:
            return
        behind = self._held and aid in self._last_due  # frames of this ID still held in order
        for _ in range(copies):
            if hold_ms > 0.0 or behind:
                self._hold(out, hold_ms, fifo or bool(behind), mono_s)
            else:
                self._send(out)

    def _with_signal(self, msg: can.Message, signal: str, value: float) -> can.Message:
        """A copy of ``msg`` with one signal set (CRC recomputed where the frame has one)."""
        frame = self._by_id.get(msg.arbitration_id) or self._by_id[msg.arbitration_id & 0x1F]
        decoded = frame.decode(bytes(msg.data), decode_choices=False)
        values: dict[str, Any] = dict(decoded) if isinstance(decoded, dict) else {}
        if signal not in values:
            return msg
        sig = frame.get_signal_by_name(signal)
        if math.isfinite(value) and sig.minimum is not None and sig.maximum is not None:
            value = min(max(value, float(sig.minimum)), float(sig.maximum))
        values[signal] = value
        data = bytearray(frame.encode(values, strict=False))
        if "CRC" in values:
            data[7] = crc8_sae_j1850(data)
        return _copy(msg, data)

    def _hold(self, msg: can.Message, hold_ms: float, fifo: bool, mono_s: float) -> None:
        base = self.k * self.dt_s if self.lockstep else mono_s
        due = base + hold_ms * 1e-3
        aid = msg.arbitration_id
        if fifo:
            due = max(due, self._last_due.get(aid, -math.inf))
            self._last_due[aid] = due
        self._seq += 1
        bisect.insort(self._held, _Held(due, self._seq, _copy(msg)))
        self.intercepting = True

    @property
    def next_release_mono_s(self) -> float:
        """Real time: when the next held frame is due (inf when none)."""
        return self._held[0].due if self._held and not self.lockstep else math.inf

    def _release(self, held: _Held) -> None:
        aid = held.msg.arbitration_id
        if self._last_due.get(aid) == held.due:
            del self._last_due[aid]  # nothing of this ID is held any more
        self._send(held.msg)

    def release_due(self, mono_s: float) -> None:
        """Real time: send the held frames due by ``mono_s``."""
        while self._held and self._held[0].due <= mono_s:
            self._release(self._held.pop(0))

    def end_sample(self, mono_s: float) -> None:
        """After the sample's own frames: held frames due now, rogue frames."""
        if self.lockstep:
            limit = (self.k + 1) * self.dt_s - 1e-9
            while self._held and self._held[0].due < limit:
                self._release(self._held.pop(0))
        else:
            self.release_due(mono_s)
        for a in self.faults:
            if not a.on or a.spec.kind not in _ROGUE_KINDS or a.left == 0:
                continue
            kind = a.spec.kind
            if kind == "flood":
                a.flood_credit += (a.spec.magnitude or 0.0) * self.dt_s
                n = int(a.flood_credit)
                a.flood_credit -= n
                rogue = can.Message(arbitration_id=int(a.spec.param("id")), data=bytes(8),
                                    is_extended_id=False)
                for _ in range(n):
                    self._send(rogue)
                a.frames += n
                continue
            if kind == "spoof":
                self._send(self._spoofed_heartbeat(a.spec))
            elif kind == "malformed":
                self._send_malformed(str(a.spec.param("mode")))
            a.frames += 1
            if a.left > 0:
                a.left -= 1

    def _spoofed_heartbeat(self, spec: FaultSpec) -> can.Message:
        node = self.nodes[0 if spec.target.endswith("left") else 1]
        frame = self._by_id.get(odrive_id(node, Cmd.HEARTBEAT)) or self._by_id[Cmd.HEARTBEAT]
        data = frame.encode({
            "Axis_Error": int(spec.param("axis_error")),
            "Axis_State": int(spec.param("axis_state")),
            "Motor_Error_Flag": 0, "Encoder_Error_Flag": 0, "Controller_Error_Flag": 0,
            "Trajectory_Done_Flag": 1}, strict=False)
        return can.Message(arbitration_id=odrive_id(node, Cmd.HEARTBEAT), data=data,
                           is_extended_id=False)

    def _send_malformed(self, mode: str) -> None:
        """``dlc_mismatch``: a frame whose DLC (8) disagrees with its 7 data bytes (on
        udp_multicast the receiver's python-can refuses it in ``recv`` with CanOperationError;
        on ``virtual`` it arrives as such a Message). ``garbage``: a datagram that is no
        python-can message at all (udp_multicast only; elsewhere the DLC form is sent)."""
        if mode == "garbage" and self._send_raw is not None:
            self._send_raw(b"\xc1 not a python-can msgpack message")
            return
        first = sorted(self._targets["encoders"])[0]
        self._send(can.Message(arbitration_id=first, dlc=8, data=bytes(7),
                               is_extended_id=False, check=False))

    # ------------------------------------------------------------------ results
    def summary(self) -> list[dict[str, Any]]:
        """One entry per emulator-side fault: the spec, whether it ran, frames affected."""
        out = []
        for a in self.faults:
            starts = [e for e in self.events if e["fault"] == a.spec.label()
                      and e["event"] == "start"]
            out.append({**a.spec.to_document(), "label": a.spec.label(),
                        "started_t_s": starts[0]["t_s"] if starts else None,
                        "frames_affected": a.frames})
        return out

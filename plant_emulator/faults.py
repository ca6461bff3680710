"""Fault schema: what a scenario's ``[[faults]]`` array and ``--fault KIND:key=value,...`` say.

One :class:`FaultSpec` per fault: its ``kind``, the ``target`` it acts on, ``start_s`` (seconds of
scenario time after the release from the stand), ``duration_s`` (None: permanent), a
``magnitude`` in the kind's ``unit``, the kind's own ``params`` and a ``seed`` for random kinds.
:func:`parse_faults` validates a list of tables (TOML / JSON) into specs; every error is a
``ValueError`` whose message starts with the key path (``faults[2].duration_s: must be >= 0
(got -1)``). :func:`parse_fault_option` reads the command-line form. The injector that plays
them is :mod:`plant_emulator.fault_injector` (emulator-side kinds); ``stall``, ``hog`` and
``kill`` need a process and are played by etwrv's orchestration (``etwrv.faults.procfaults``).

Kinds (docs/faults.md has the full table with every parameter):

==============  ================================================  ==========  ==============
kind            what                                              magnitude   targets
==============  ================================================  ==========  ==============
gap             nothing of the target's frames is sent            ms (=dur.)  frame targets
loss            each target frame dropped with probability m      percent     frame targets
delay           every target frame held back m ms (order kept)    ms          frame targets
jitter          each sample's target frames held 0..m ms (FIFO)   ms          frame targets
reorder         each target frame held 0..m ms (order not kept)   ms          frame targets
skew            IMU TX2 held m/2 ms, TX3 m ms                     ms          imu
corrupt         m frames (None: all in the window) bad CRC or DLC frames      frame targets
nan             a float signal set to NaN / ±inf in m frames      frames      encoders
spike           a signal set to a finite ``value`` in m frames    frames      frame targets
freeze          the IMU repeats its last frames (frozen MSG_CNT)  ms (=dur.)  imu
duplicate       every target frame sent twice                     ms (=dur.)  frame targets
malformed       m datagrams a decoder does not expect             frames      bus
spoof           m heartbeats with Axis_Error from nobody's node   frames      heartbeat_*
drive_error     the axis reports Axis_Error and goes IDLE         —           axis_*
drive_dead      the axis goes silent and IDLE                     ms (=dur.)  axis_*
                (both: ``stand = 1`` acts from the first sample on the stand, before the
                release; a dead axis then never confirms closed loop: bring-up fails)
flood           a rogue node sends ``id`` at m frames/s           frames/s    bus
rider           the rider command stops / freezes / corrupt / 0   ms (=dur.)  rider
push            a pitch moment on the chassis                     N.m         vehicle
load            mass added to the chassis                         kg          vehicle
stall           SIGSTOP/SIGCONT of the controller                 ms (=dur.)  controller
hog             CPU load on every core                            s (=dur.)   host
kill            SIGKILL (or ``signal`` TERM/INT) of a process     —           controller, emulator
==============  ================================================  ==========  ==============
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

# Frame targets: which frames the emulator sends a fault acts on.
FRAME_TARGETS: tuple[str, ...] = (
    "imu", "encoders", "encoder_left", "encoder_right", "heartbeats", "heartbeat_left",
    "heartbeat_right", "rider", "sensors", "all",
)
AXIS_TARGETS: tuple[str, ...] = ("axis_left", "axis_right")
PROCESS_KINDS: tuple[str, ...] = ("stall", "hog", "kill")


@dataclass(frozen=True)
class KindInfo:
    """What one kind accepts: targets (first = default), unit, magnitude rule, params."""

    targets: tuple[str, ...]
    unit: str
    magnitude: str  # "required", "optional", "duration" (derived from duration_s), "none"
    params: Mapping[str, tuple[type, Any]]  # name -> (type, default)
    permanent_ok: bool = True


_NO: Mapping[str, tuple[type, Any]] = {}
KINDS: Mapping[str, KindInfo] = {
    "gap": KindInfo(FRAME_TARGETS, "ms", "duration", _NO),
    "loss": KindInfo(FRAME_TARGETS, "percent", "required", {"per": (str, "frame")}),
    "delay": KindInfo(FRAME_TARGETS, "ms", "required", _NO),
    "jitter": KindInfo(FRAME_TARGETS, "ms", "required", _NO),
    "reorder": KindInfo(FRAME_TARGETS, "ms", "required", _NO),
    "skew": KindInfo(("imu",), "ms", "required", _NO),
    "corrupt": KindInfo(FRAME_TARGETS, "frames", "optional", {"mode": (str, "crc")}),
    "nan": KindInfo(("encoders", "encoder_left", "encoder_right"), "frames", "optional",
                    {"signal": (str, "Vel_Estimate"), "value": (str, "nan")}),
    "spike": KindInfo(FRAME_TARGETS, "frames", "optional",
                      {"signal": (str, "Vel_Estimate"), "value": (float, 1000.0)}),
    "freeze": KindInfo(("imu",), "ms", "duration", _NO),
    "duplicate": KindInfo(FRAME_TARGETS, "ms", "duration", _NO),
    "malformed": KindInfo(("bus",), "frames", "optional", {"mode": (str, "dlc_mismatch")}),
    "spoof": KindInfo(("heartbeat_left", "heartbeat_right"), "frames", "optional",
                      {"axis_error": (int, 0x40), "axis_state": (int, 8)}),
    "drive_error": KindInfo(AXIS_TARGETS, "", "none", {"axis_error": (int, 0x40),
                                                       "stand": (int, 0)}),
    "drive_dead": KindInfo(AXIS_TARGETS, "ms", "duration", {"stand": (int, 0)}),
    "flood": KindInfo(("bus",), "frames/s", "required", {"id": (int, 0)}),
    "rider": KindInfo(("rider",), "ms", "duration", {"mode": (str, "stop")}),
    "push": KindInfo(("vehicle",), "N.m", "required", _NO, permanent_ok=False),
    "load": KindInfo(("vehicle",), "kg", "required", _NO),
    "stall": KindInfo(("controller",), "ms", "duration", _NO, permanent_ok=False),
    "hog": KindInfo(("host",), "s", "duration", {"workers": (int, 0)}, permanent_ok=False),
    "kill": KindInfo(("controller", "emulator"), "", "none", {"signal": (str, "KILL")}),
}
_CHOICES: Mapping[tuple[str, str], tuple[str, ...]] = {
    ("loss", "per"): ("frame", "sample"),
    ("corrupt", "mode"): ("crc", "dlc"),
    ("nan", "value"): ("nan", "inf", "-inf"),
    ("malformed", "mode"): ("dlc_mismatch", "garbage"),
    ("rider", "mode"): ("stop", "freeze", "corrupt", "disable"),
    ("kill", "signal"): ("KILL", "TERM", "INT"),
}
_CRC_TARGETS = ("imu", "rider")
_COMMON = ("kind", "target", "start_s", "duration_s", "magnitude", "unit", "seed")


@dataclass(frozen=True)
class FaultSpec:
    """One fault (see the module docstring); build with :func:`parse_faults`."""

    kind: str
    target: str
    start_s: float
    duration_s: float | None = None  # None: permanent
    magnitude: float | None = None
    unit: str = ""
    params: tuple[tuple[str, Any], ...] = ()
    seed: int = 0

    def param(self, name: str) -> Any:
        """A kind parameter (its default when the spec does not set it)."""
        for key, value in self.params:
            if key == name:
                return value
        return KINDS[self.kind].params[name][1]

    @property
    def end_s(self) -> float:
        """Scenario time at which the fault window closes (inf when permanent)."""
        return math.inf if self.duration_s is None else self.start_s + self.duration_s

    @property
    def in_emulator(self) -> bool:
        """True for the kinds the emulator plays (not stall, hog, kill)."""
        return self.kind not in PROCESS_KINDS

    def to_document(self) -> dict[str, Any]:
        """The TOML/JSON table form (``parse_faults([spec.to_document()])[0] == spec``)."""
        doc: dict[str, Any] = {"kind": self.kind, "target": self.target, "start_s": self.start_s}
        if self.duration_s is not None:
            doc["duration_s"] = self.duration_s
        if self.magnitude is not None and KINDS[self.kind].magnitude != "duration":
            doc["magnitude"] = self.magnitude
        if self.seed:
            doc["seed"] = self.seed
        doc.update(self.params)
        return doc

    def label(self) -> str:
        """A short human name: ``gap imu 100 ms`` / ``gap imu permanent``."""
        if self.magnitude is None:
            amount = "permanent" if self.duration_s is None else ""
        else:
            amount = f"{self.magnitude:g} {self.unit}".strip()
        return " ".join(p for p in (self.kind, self.target, amount) if p)


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{where}: must be a number (got {value!r})")
    if not math.isfinite(float(value)):
        raise ValueError(f"{where}: must be finite (got {value!r})")
    return float(value)


def _param(kind: str, name: str, value: Any, where: str) -> Any:
    typ, _ = KINDS[kind].params[name]
    if typ is float:
        return _number(value, where)
    if typ is int:
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise ValueError(f"{where}: must be a non-negative integer (got {value!r})")
        return int(value)
    if not isinstance(value, str):
        raise ValueError(f"{where}: must be a string (got {value!r})")
    choices = _CHOICES.get((kind, name))
    if choices is not None and value not in choices:
        raise ValueError(f"{where}: must be one of {', '.join(choices)} (got {value!r})")
    return value


def parse_fault(item: object, where: str) -> FaultSpec:
    """One table -> a FaultSpec; errors start with ``where`` (e.g. ``faults[0]``)."""
    if not isinstance(item, Mapping):
        raise ValueError(f"{where}: must be a table (got {item!r})")
    kind = item.get("kind")
    if not isinstance(kind, str) or kind not in KINDS:
        raise ValueError(f"{where}.kind: must be one of {', '.join(KINDS)} (got {kind!r})")
    info = KINDS[kind]
    for key in item:
        if key not in _COMMON and key not in info.params:
            allowed = ", ".join((*_COMMON, *info.params))
            raise ValueError(f"{where}.{key}: unknown key for kind {kind} (allowed: {allowed})")
    target = item.get("target", info.targets[0])
    if target not in info.targets:
        raise ValueError(
            f"{where}.target: {kind} acts on {', '.join(info.targets)} (got {target!r})")
    start_s = _number(item.get("start_s", 0.0), f"{where}.start_s")
    if start_s < 0.0:
        raise ValueError(f"{where}.start_s: must be >= 0 (got {start_s:g})")
    duration_s: float | None = None
    if item.get("duration_s") is not None:
        duration_s = _number(item["duration_s"], f"{where}.duration_s")
        if duration_s < 0.0:
            raise ValueError(f"{where}.duration_s: must be >= 0 (got {duration_s:g})")
    elif not info.permanent_ok:
        raise ValueError(f"{where}.duration_s: {kind} needs a duration (it cannot be permanent)")
    magnitude: float | None = None
    if info.magnitude == "duration":
        if "magnitude" in item:
            raise ValueError(f"{where}.magnitude: {kind} is measured by duration_s; remove it")
        if duration_s is not None:
            magnitude = duration_s * (1000.0 if info.unit == "ms" else 1.0)
    elif info.magnitude == "none":
        if "magnitude" in item:
            raise ValueError(f"{where}.magnitude: {kind} has no magnitude; remove it")
    elif "magnitude" in item:
        magnitude = _number(item["magnitude"], f"{where}.magnitude")
        if magnitude < 0.0:
            raise ValueError(f"{where}.magnitude: must be >= 0 (got {magnitude:g})")
    elif info.magnitude == "required":
        raise ValueError(f"{where}.magnitude: missing ({kind} needs it, in {info.unit})")
    if kind == "loss" and magnitude is not None and magnitude > 100.0:
        raise ValueError(f"{where}.magnitude: a loss is 0..100 percent (got {magnitude:g})")
    if info.unit == "frames" and magnitude is not None and magnitude != int(magnitude):
        raise ValueError(f"{where}.magnitude: a number of frames (got {magnitude:g})")
    unit = item.get("unit", info.unit)
    if unit != info.unit:
        raise ValueError(f"{where}.unit: {kind} is measured in {info.unit!r} (got {unit!r})")
    seed = item.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"{where}.seed: must be a non-negative integer (got {seed!r})")
    params = tuple(sorted(
        (name, _param(kind, name, item[name], f"{where}.{name}"))
        for name in info.params if name in item))
    spec = FaultSpec(kind=kind, target=target, start_s=start_s, duration_s=duration_s,
                     magnitude=magnitude, unit=info.unit, params=params, seed=seed)
    if kind == "corrupt" and spec.param("mode") == "crc" and target not in _CRC_TARGETS:
        raise ValueError(f"{where}.mode: {target} frames carry no CRC (crc corrupts imu or "
                         "rider; use mode = \"dlc\")")
    return spec


def parse_faults(items: object, where: str = "faults") -> tuple[FaultSpec, ...]:
    """A list of tables -> FaultSpecs; a ValueError names the key path (``faults[2].kind``)."""
    if items is None:
        return ()
    if not isinstance(items, list | tuple):
        raise ValueError(f"{where}: must be an array of tables (got {items!r})")
    return tuple(parse_fault(item, f"{where}[{i}]") for i, item in enumerate(items))


def _scalar(text: str) -> Any:
    low = text.lower()
    if low in ("true", "false"):
        return low == "true"
    try:
        return int(text, 0)
    except ValueError:
        pass
    try:
        number = float(text)
    except ValueError:
        return text
    return number if math.isfinite(number) else text  # "nan", "inf": a string parameter


def parse_fault_option(text: str, where: str = "--fault") -> FaultSpec:
    """``KIND:key=value,...`` (the ``--fault`` option) -> a FaultSpec.

    Example: ``gap:target=imu,start_s=1.0,duration_s=0.1``; numbers are read as numbers
    (``id=0x000`` too), anything else as a string."""
    kind, _, rest = text.partition(":")
    table: dict[str, Any] = {"kind": kind.strip()}
    for part in filter(None, (p.strip() for p in rest.split(","))):
        key, eq, value = part.partition("=")
        if not eq or not key.strip():
            raise ValueError(f"{where} {text!r}: {part!r} is not key=value "
                             "(e.g. gap:target=imu,start_s=1,duration_s=0.1)")
        table[key.strip()] = _scalar(value.strip())
    return parse_fault(table, f"{where} {text!r}")

"""The campaign matrix as data: ``etwrv/faults/default.toml`` (or a user's file) -> cases.

File layout::

    [campaign]
    scenario = "fig3"        # the vehicle: plant, sensors, disturbance and seed of this scenario
    onset_s = 1.5            # fault onset, s after the release
    after_s = 2.5            # the case runs this long after the fault window (or the onset)
    riding_speed_m_s = 0.8   # riding cases: initial speed and constant speed command

    [[case]]
    kind = "gap"             # a kind of plant_emulator.faults
    target = "imu"
    magnitudes = [4, 10, "permanent"]   # in the kind's unit; omitted: one case, no magnitude
    riding = [false, true]   # standing and/or riding (default both)
    duration_s = 1.0         # window of magnitude kinds (loss, jitter, ...); omitted: burst/perm.
    params = { mode = "crc" }            # kind parameters
    expect = "ride_through"  # one of EXPECTATIONS
    lockstep_expect = "..."  # where lockstep cannot show it (a stall: the emulator waits)
    row = "IMU sample missing (IMU_TIMEOUT)"   # the docs/safety.md row
    bound_ms = 102           # torque_off / watchdog_idle: the reaction bound from the onset
    pitch_margin_deg = 1.0   # ride_through: max |pitch| within this of the no-fault case
    quick = [10]             # magnitudes in --quick (true: all; default: none)

A case's scenario is derived from the campaign scenario (see :func:`case_scenario`): its
vehicle, sensors, disturbances and seed; released at rest and upright; standing (speed command
0) or riding (speed command ``riding_speed_m_s`` from the release, as fig3's first half: the
onset comes after it has settled); duration onset + fault window + ``after_s``.
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from plant_emulator.faults import KINDS, FaultSpec, parse_fault
from plant_emulator.scenario import InitialState, Profile, Scenario, load_scenario

EXPECTATIONS: Mapping[str, str] = {
    "none": "no fault: balanced, RUNNING throughout",
    "ride_through": "ride-through: no torque cut (never SAFE/FAULT), balanced",
    "ride_or_degraded": "ride-through or DEGRADED: no torque cut, balanced",
    "degraded_stop": "DEGRADED: stopped and upright >= 5 s, no torque cut",
    "controlled_stop": "STOPPING (RIDER_LOST): keep balancing, ramp to 0, no torque cut",
    "balanced": "balanced, no torque cut",
    "torque_off": "SAFE or FAULT within the bound, drives IDLE",
    "watchdog_idle": "drives IDLE by their watchdog (0.1 s); controller latched",
}
_CASE_KEYS = ("kind", "target", "magnitudes", "riding", "duration_s", "params", "expect", "row",
              "bound_ms", "pitch_margin_deg", "quick", "after_s", "lockstep_expect")
_UNIT_TAG = {"ms": "ms", "percent": "pct", "frames": "frames", "frames/s": "per_s",
             "N.m": "Nm", "kg": "kg", "s": "s", "": ""}


class MatrixError(ValueError):
    """An invalid campaign file; the message names the file and the key path."""


@dataclass(frozen=True)
class Case:
    """One campaign case: a scenario variant, its faults and what is expected."""

    name: str
    kind: str
    target: str
    magnitude: float | None
    unit: str
    riding: bool
    faults: tuple[FaultSpec, ...]
    expect: str
    expected: str
    row: str
    bound_ms: float | None
    pitch_margin_deg: float | None
    onset_s: float
    duration_s: float
    scenario: str
    riding_speed_m_s: float
    quick: bool
    lockstep_expect: str = ""  # overrides expect in lockstep (empty: the same)

    @property
    def fault_end_s(self) -> float | None:
        """Scenario time at which the fault window closes (None: permanent or no fault)."""
        ends = [f.end_s for f in self.faults]
        if not ends or any(e == float("inf") for e in ends):
            return None
        return max(ends)


def _magnitude_tag(value: float | None, unit: str, permanent: bool) -> str:
    if permanent:
        return "permanent"
    if value is None:
        return ""
    text = f"{value:g}".replace(".", "p")
    return f"{text}{_UNIT_TAG.get(unit, unit)}"


def _case_name(kind: str, target: str, tag: str, params: Mapping[str, Any], riding: bool) -> str:
    variant = "-".join(str(v) for k, v in sorted(params.items())
                       if k in ("mode", "signal") or (k == "value" and isinstance(v, str)))
    parts = [kind, target, tag, variant, "riding" if riding else "standing"]
    return "-".join(p for p in parts if p)


def _fault_table(kind: str, target: str, magnitude: Any, table: Mapping[str, Any],
                 onset_s: float) -> tuple[dict[str, Any], bool]:
    """The FaultSpec table of one magnitude; True when permanent."""
    info = KINDS[kind]
    out: dict[str, Any] = {"kind": kind, "target": target, "start_s": onset_s,
                           **dict(table.get("params", {}))}
    permanent = magnitude == "permanent"
    if info.magnitude == "duration":
        if not permanent and magnitude is not None:
            scale = 1e-3 if info.unit == "ms" else 1.0
            out["duration_s"] = float(magnitude) * scale
    else:
        if magnitude is not None and not permanent:
            out["magnitude"] = magnitude
        if "duration_s" in table:
            out["duration_s"] = table["duration_s"]
    return out, permanent or (info.magnitude == "duration" and magnitude is None)


def parse_matrix(data: Mapping[str, Any], source: str = "") -> tuple[Case, ...]:
    """Validate a parsed campaign document into cases (errors name the key path)."""
    where0 = f"{source}: " if source else ""
    camp = data.get("campaign", {})
    if not isinstance(camp, Mapping):
        raise MatrixError(f"{where0}campaign: must be a table")
    scenario = str(camp.get("scenario", "fig3"))
    onset_s = float(camp.get("onset_s", 1.5))
    after_s = float(camp.get("after_s", 2.5))
    speed = float(camp.get("riding_speed_m_s", 0.8))
    items = data.get("case", [])
    if not isinstance(items, list) or not items:
        raise MatrixError(f"{where0}case: needs at least one [[case]] table")
    cases: list[Case] = []
    for i, table in enumerate(items):
        where = f"case[{i}]"
        if not isinstance(table, Mapping):
            raise MatrixError(f"{where0}{where}: must be a table")
        for key in table:
            if key not in _CASE_KEYS:
                raise MatrixError(f"{where0}{where}.{key}: unknown key (allowed: "
                                  f"{', '.join(_CASE_KEYS)})")
        expect = table.get("expect", "")
        lockstep_expect = table.get("lockstep_expect", "")
        for key, value in (("expect", expect), ("lockstep_expect", lockstep_expect or "none")):
            if value not in EXPECTATIONS:
                raise MatrixError(f"{where0}{where}.{key}: one of {', '.join(EXPECTATIONS)} "
                                  f"(got {value!r})")
        kind = str(table.get("kind", "none"))
        ridings = table.get("riding", [False, True])
        ridings = ridings if isinstance(ridings, list) else [ridings]
        quick = table.get("quick", [])
        magnitudes = table.get("magnitudes", [None])
        case_after = float(table.get("after_s", after_s))
        for magnitude in magnitudes:
            for riding in ridings:
                faults: tuple[FaultSpec, ...] = ()
                target = str(table.get("target", ""))
                unit = ""
                permanent = False
                if kind != "none":
                    if kind not in KINDS:
                        raise MatrixError(f"{where0}{where}.kind: not a fault kind ({kind!r})")
                    doc, permanent = _fault_table(kind, target or KINDS[kind].targets[0],
                                                  magnitude, table, onset_s)
                    try:
                        spec = parse_fault(doc, f"{where0}{where}")
                    except ValueError as exc:
                        raise MatrixError(str(exc)) from exc
                    faults = (spec,)
                    target, unit = spec.target, spec.unit
                window = 0.0 if not faults or faults[0].duration_s is None else \
                    faults[0].duration_s
                value = None if magnitude in (None, "permanent") else float(magnitude)
                tag = _magnitude_tag(value, unit, permanent and kind != "none")
                if not tag and faults and faults[0].duration_s is not None:
                    tag = f"all{faults[0].duration_s * 1e3:g}ms"  # every frame in the window
                cases.append(Case(
                    name=_case_name(kind, target, tag, table.get("params", {}), bool(riding)),
                    kind=kind, target=target, magnitude=value, unit=unit, riding=bool(riding),
                    faults=faults, expect=expect, expected=EXPECTATIONS[expect],
                    row=str(table.get("row", "")),
                    bound_ms=None if "bound_ms" not in table else float(table["bound_ms"]),
                    pitch_margin_deg=(None if "pitch_margin_deg" not in table
                                      else float(table["pitch_margin_deg"])),
                    onset_s=onset_s, duration_s=round(onset_s + window + case_after, 6),
                    scenario=scenario, riding_speed_m_s=speed,
                    quick=quick is True or (isinstance(quick, list) and magnitude in quick),
                    lockstep_expect=str(lockstep_expect),
                ))
    names = [c.name for c in cases]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise MatrixError(f"{where0}case: two cases named {sorted(dup)[0]!r}")
    return tuple(cases)


def load_matrix(path: str | Path | None = None) -> tuple[Case, ...]:
    """The shipped matrix (None) or a campaign TOML file."""
    if path is None:
        text = (importlib.resources.files("etwrv.faults") / "default.toml").read_text("utf-8")
        source = "etwrv/faults/default.toml"
    else:
        try:
            text = Path(path).read_text(encoding="utf-8")
        except OSError as exc:
            raise MatrixError(f"cannot read the campaign file {path}: {exc}") from exc
        source = str(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise MatrixError(f"{source}: not valid TOML: {exc}") from exc
    return parse_matrix(data, source)


def case_scenario(case: Case) -> Scenario:
    """The case's scenario: the campaign scenario's vehicle, standing or riding, no faults
    (the runner hands the faults to the emulator itself)."""
    base = load_scenario(case.scenario)
    speed = case.riding_speed_m_s if case.riding else 0.0
    return dataclasses.replace(
        base, name=case.name, duration_s=case.duration_s,
        description=f"etwrv faults case {case.name} on {case.scenario}'s vehicle",
        initial=InitialState(),  # released at rest, upright; riding: commanded from t = 0
        speed_cmd=Profile(kind="constant", value=speed),
        yaw_ref=Profile(kind="constant", value=0.0), faults=())

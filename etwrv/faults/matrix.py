"""The campaign matrix as data: ``etwrv/faults/default.toml`` (or a user's file) -> cases.

File layout::

    [campaign]
    scenario = "fig3"        # the vehicle: plant, sensors, disturbance and seed of this scenario
    onset_s = 3.01           # fault onset, s after the release (riding: at the riding speed)
    standing_onset_s = 2.01  # the onset of standing cases (default: onset_s)
    after_s = 1.0            # the case runs this long after the fault window (or the onset)
    riding_speed_m_s = 0.8   # riding cases: constant speed command from the release

    [[case]]
    kind = "gap"             # a kind of plant_emulator.faults
    target = "imu"
    magnitudes = [4, 10, "permanent"]   # in the kind's unit; omitted: one case, no magnitude
    riding = [false, true]   # standing and/or riding (default both)
    duration_s = 1.0         # window of magnitude kinds (loss, jitter, ...); omitted: burst/perm.
    params = { mode = "crc" }            # kind parameters
    expect = "ride_through"  # one of EXPECTATIONS
    lockstep_expect = "..."  # where lockstep cannot show it (a stall: the emulator waits)
    row = "IMU lost"         # the docs/safety.md fault-table row: its first cell up to " (";
                             # an array when the case measures several rows
    bound_ms = 102           # the reaction bound: the state of ``states`` (or the torque cut)
                             # this long after ``bound_from`` at the latest
    bound_from = "onset"     # "onset", "fall" (the plant's |pitch| > 30°), "last" (the last
                             # fault's start: a fault of ``extra``) or "start" (the
                             # controller's first cycle, on its own clock: bring-up)
    states = ["DEGRADED"]    # states that must follow the onset, in this order
    bits = ["imu_timeout"]   # fault bits that must be seen after the onset (the fault was felt)
    no_bits = ["predicted"]  # fault bits that must not be seen after the onset
    saturates = true         # the torque must reach the limit on the bus (the clip acts)
    extra = [{kind = "rider", mode = "disable", start_s = 0.5}]  # more faults, start_s from
                             # the onset (a second event of the same case)
    pitch_margin_deg = 1.0   # max |pitch| from the onset within this of the no-fault case's
                             # over the same window
    speed_rms_ratio = 1.5    # the RMS speed error (plant speed - rider's command) from the
                             # onset at most this times the mean of the no-fault runs (the
                             # no-fault case and its seeds) over the same window
    seeds = [3, 4, 5]        # run the case once per noise seed (the scenario's, then more:
                             # "-seedN" named); the no-fault cases' replicas are the baseline
                             # of speed_rms_ratio (their mean), one draw being too few
    quick = [10]             # magnitudes in --quick (true: all; default: none)
    quick_riding = true      # only the riding (false: standing) variant in --quick
    note = "..."             # what the case cannot show (in faults.json)
    controller_args = ["--arming-timeout-s", "1.0"]   # more options of either process
    emulator_args = ["--stand-timeout-s", "2.0"]

A case's scenario is derived from the campaign scenario (see :func:`case_scenario`): its
vehicle, sensors, disturbances and seed; released at rest and upright; standing (speed command
0) or riding (speed command ``riding_speed_m_s`` from the release, as fig3's first half: the
onset comes after it has settled: at 3 s it rides at 0.8 m/s; standing, the release transient
under fig3's disturbance has settled by 2 s); duration onset + fault window + ``after_s``.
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
    "degraded": "DEGRADED within the bound, no torque cut, balanced",
    "tiltback": "tilt-back (CTRL_STATUS.TILTBACK) within the bound, no torque cut, balanced",
    "torque_off": "SAFE or FAULT within the bound, drives IDLE",
    "fall_safe": "the vehicle falls; SAFE (FALL) within the bound of the fall, drives IDLE",
    "orderly_stop": "SAFE without a fault bit within the bound, drives IDLE, controller exit 0",
    "watchdog_idle": "drives IDLE by their watchdog (0.1 s); controller latched",
}
BOUND_FROM = ("onset", "fall", "last", "start")
_CASE_KEYS = ("kind", "target", "magnitudes", "riding", "duration_s", "params", "expect", "row",
              "bound_ms", "pitch_margin_deg", "speed_rms_ratio", "quick", "after_s",
              "lockstep_expect", "bound_from", "states", "bits", "no_bits", "saturates", "extra",
              "note", "quick_riding", "controller_args", "emulator_args", "seeds")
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
    bound_from: str = "onset"
    states: tuple[str, ...] = ()
    bits: tuple[str, ...] = ()
    no_bits: tuple[str, ...] = ()
    saturates: bool = False
    note: str = ""
    rows: tuple[str, ...] = ()  # the fault-table rows it measures (``row`` joins them)
    controller_args: tuple[str, ...] = ()  # more options of python -m firmware_py
    emulator_args: tuple[str, ...] = ()  # more options of python -m plant_emulator
    speed_rms_ratio: float | None = None  # RMS speed error within this x the no-fault runs'
    seed: int | None = None  # the noise seed of a replica (None: the scenario's own)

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
    stand = "on-stand" if params.get("stand") else ""
    parts = [kind, target, tag, variant, stand, "riding" if riding else "standing"]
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
    riding_onset_s = float(camp.get("onset_s", 3.01))
    standing_onset_s = float(camp.get("standing_onset_s", riding_onset_s))
    after_s = float(camp.get("after_s", 1.0))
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
        lists = {key: _names(table, key, f"{where0}{where}") for key in ("states", "bits",
                                                                          "no_bits")}
        bound_from = str(table.get("bound_from", "onset"))
        if bound_from not in BOUND_FROM:
            raise MatrixError(f"{where0}{where}.bound_from: one of {', '.join(BOUND_FROM)} "
                              f"(got {bound_from!r})")
        rows = table.get("row", [])
        rows = [rows] if isinstance(rows, str) else rows
        if not isinstance(rows, list) or not all(isinstance(x, str) for x in rows):
            raise MatrixError(f"{where0}{where}.row: a row name or an array of them")
        seeds = _seeds(table, f"{where0}{where}")
        extra = table.get("extra", [])
        if not isinstance(extra, list) or not all(isinstance(e, Mapping) for e in extra):
            raise MatrixError(f"{where0}{where}.extra: must be an array of fault tables")
        for magnitude in magnitudes:
            for riding in ridings:
                onset_s = riding_onset_s if riding else standing_onset_s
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
                    target, unit = spec.target, spec.unit
                    faults = (spec, *_extra_faults(extra, onset_s, f"{where0}{where}"))
                ends = [f.end_s for f in faults if f.end_s != float("inf")]
                window = max(ends) - onset_s if ends else 0.0
                value = None if magnitude in (None, "permanent") else float(magnitude)
                tag = _magnitude_tag(value, unit, permanent and kind != "none")
                if not tag and faults and faults[0].duration_s is not None:
                    tag = f"all{faults[0].duration_s * 1e3:g}ms"  # every frame in the window
                name = _case_name(kind, target, tag, table.get("params", {}), bool(riding))
                if extra:  # a second event: its kind and mode in the name
                    name += "-then-" + "-".join(
                        f"{f.kind}-{f.param('mode')}" if "mode" in KINDS[f.kind].params
                        else f.kind for f in faults[1:])
                case = Case(
                    name=name,
                    kind=kind, target=target, magnitude=value, unit=unit, riding=bool(riding),
                    faults=faults, expect=expect, expected=EXPECTATIONS[expect],
                    row=" / ".join(rows), rows=tuple(rows),
                    bound_ms=None if "bound_ms" not in table else float(table["bound_ms"]),
                    pitch_margin_deg=(None if "pitch_margin_deg" not in table
                                      else float(table["pitch_margin_deg"])),
                    onset_s=onset_s, duration_s=round(onset_s + window + case_after, 6),
                    scenario=scenario, riding_speed_m_s=speed,
                    quick=(quick is True or (isinstance(quick, list) and magnitude in quick))
                    and table.get("quick_riding", riding) == riding,
                    lockstep_expect=str(lockstep_expect), bound_from=bound_from,
                    states=lists["states"], bits=lists["bits"], no_bits=lists["no_bits"],
                    saturates=bool(table.get("saturates", False)),
                    note=str(table.get("note", "")),
                    controller_args=_names(table, "controller_args", f"{where0}{where}"),
                    emulator_args=_names(table, "emulator_args", f"{where0}{where}"),
                    speed_rms_ratio=_positive(table, "speed_rms_ratio", f"{where0}{where}"),
                )
                cases.append(case)
                own = load_scenario(scenario).seed if seeds else None
                cases.extend(dataclasses.replace(case, name=f"{name}-seed{seed}", seed=seed,
                                                 quick=False)
                             for seed in seeds if seed != own)
    names = [c.name for c in cases]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise MatrixError(f"{where0}case: two cases named {sorted(dup)[0]!r}")
    return tuple(cases)


def _positive(table: Mapping[str, Any], key: str, where: str) -> float | None:
    """An optional positive number (None when absent)."""
    if key not in table:
        return None
    value = table[key]
    if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0.0:
        raise MatrixError(f"{where}.{key}: must be a positive number (got {value!r})")
    return float(value)


def _seeds(table: Mapping[str, Any], where: str) -> tuple[int, ...]:
    """The optional ``seeds`` array: distinct non-negative integers."""
    value = table.get("seeds", [])
    if (not isinstance(value, list) or len(set(value)) != len(value)
            or not all(isinstance(v, int) and not isinstance(v, bool) and v >= 0
                       for v in value)):
        raise MatrixError(f"{where}.seeds: must be an array of distinct non-negative "
                          f"integers (got {value!r})")
    return tuple(value)


def _names(table: Mapping[str, Any], key: str, where: str) -> tuple[str, ...]:
    value = table.get(key, [])
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise MatrixError(f"{where}.{key}: must be an array of names")
    return tuple(value)


def _extra_faults(extra: list[Mapping[str, Any]], onset_s: float,
                  where: str) -> tuple[FaultSpec, ...]:
    """The ``extra`` fault tables, their start_s counted from the onset."""
    out = []
    for j, doc in enumerate(extra):
        table = {**doc, "start_s": onset_s + float(doc.get("start_s", 0.0))}
        try:
            out.append(parse_fault(table, f"{where}.extra[{j}]"))
        except ValueError as exc:
            raise MatrixError(str(exc)) from exc
    return tuple(out)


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
        seed=base.seed if case.seed is None else case.seed,
        description=f"etwrv faults case {case.name} on {case.scenario}'s vehicle",
        initial=InitialState(),  # released at rest, upright; riding: commanded from t = 0
        speed_cmd=Profile(kind="constant", value=speed),
        yaw_ref=Profile(kind="constant", value=0.0), faults=())

"""The scenario file's schema, written once: every section and key with type, unit, range, default.

:mod:`plant_emulator.scenario` validates a document against these tables and
``tools/scenario_reference.py`` renders docs/scenarios.md from them (a test fails when the page
and the schema disagree). The defaults of ``[plant]``, ``[sensors.imu]`` and ``[sensors.drive]``
are read from the dataclass fields (VehicleParams, ImuParams, DriveParams); a test checks that
every field has a key here and that each dataclass rejects what the range here rejects.

Errors raised here are :class:`KeyPathError` (a key path and what is wrong); the scenario module
adds the file name.
"""

from __future__ import annotations

import dataclasses
import difflib
import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Final

from plant_emulator.drive import DriveParams
from plant_emulator.imu import ImuParams
from plant_emulator.params import VehicleParams


class KeyPathError(ValueError):
    """One invalid key: ``path`` (e.g. ``plant.load_mass_kg``) and what is wrong with it."""

    def __init__(self, path: str, problem: str) -> None:
        super().__init__(f"{path}: {problem}")
        self.path = path
        self.problem = problem


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED: Final = _Required()

# Value kinds: "number" (finite float), "integer", "bool", "string", "vector3" (3 numbers),
# "times" (non-empty array of numbers >= 0, strictly increasing), "numbers" (array of numbers).
KINDS: Final = ("number", "integer", "bool", "string", "vector3", "times", "numbers")


@dataclass(frozen=True)
class Key:
    """One key of a section: its value kind, unit, range, default and meaning."""

    name: str
    kind: str
    unit: str
    doc: str
    default: Any = REQUIRED
    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    choices: tuple[Any, ...] = ()
    default_text: str = ""  # the default in words, when it is not a value

    def range_text(self) -> str:
        """The allowed values in words (``> 0``, ``[10, 10000]``, ``(0, 1)``, ``any finite``)."""
        if self.choices:
            return " or ".join(show_value(c) for c in self.choices)
        low = f"({self.gt:g}" if self.gt is not None else (
            f"[{self.ge:g}" if self.ge is not None else "")
        high = f"{self.lt:g})" if self.lt is not None else (
            f"{self.le:g}]" if self.le is not None else "")
        if low and high:
            return f"{low}, {high}"
        if low:
            return f"> {self.gt:g}" if self.gt is not None else f">= {self.ge:g}"
        if high:
            return f"< {self.lt:g}" if self.lt is not None else f"<= {self.le:g}"
        return {"bool": "true or false", "string": "any text"}.get(self.kind, "any finite")

    def check(self, value: Any, path: str) -> Any:
        """The value, normalised (floats, tuples); KeyPathError naming ``path`` if it is invalid."""
        if self.kind == "bool":
            if not isinstance(value, bool):
                raise KeyPathError(path, f"must be true or false, got {value!r}")
            return value
        if self.kind == "string":
            if not isinstance(value, str):
                raise KeyPathError(path, f"must be a string, got {value!r}")
            return value
        if self.kind in ("vector3", "times", "numbers"):
            if not isinstance(value, list | tuple):
                raise KeyPathError(path, f"must be an array of numbers, got {value!r}")
            items = tuple(self._number(v, f"{path}[{i}]", float) for i, v in enumerate(value))
            if self.kind == "vector3" and len(items) != 3:
                raise KeyPathError(path, f"must have 3 components (x, y, z), got {len(items)}")
            if self.kind == "times" and (
                not items or items[0] < 0.0
                or any(b <= a for a, b in itertools.pairwise(items))
            ):
                raise KeyPathError(path, "must be a non-empty array of times >= 0, strictly "
                                 f"increasing, got {list(items)}")
            return items
        return self._number(value, path, int if self.kind == "integer" else float)

    def _number(self, value: Any, path: str, kind: type) -> Any:
        if kind is int and (isinstance(value, bool) or not isinstance(value, int)):
            raise KeyPathError(path, f"must be an integer, got {value!r}")
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise KeyPathError(path, f"must be a number, got {value!r}")
        if not math.isfinite(value):
            raise KeyPathError(path, f"must be finite, got {value!r}")
        out = kind(value)
        inside = (
            (self.gt is None or out > self.gt) and (self.ge is None or out >= self.ge)
            and (self.lt is None or out < self.lt) and (self.le is None or out <= self.le)
            and (not self.choices or out in self.choices)
        )
        if not inside:
            unit = f" {self.unit}" if self.unit else ""
            allowed = self.range_text()
            allowed = f"in {allowed}" if allowed[0] in "([" else allowed
            raise KeyPathError(path, f"must be {allowed}{unit}, got {value!r}")
        return out


@dataclass(frozen=True)
class Section:
    """A table of the document (``path`` "" is the top level).

    ``required``: the table must be present. ``variants``: for the command profiles, the keys
    allowed for each value of ``kind``."""

    path: str
    required: bool
    doc: str
    keys: tuple[Key, ...] = ()
    variants: tuple[tuple[str, tuple[Key, ...]], ...] = ()

    def allowed(self, kind: str | None = None) -> tuple[str, ...]:
        """Names of the keys allowed (for one profile kind)."""
        if self.variants:
            return ("kind", *(k.name for k in dict(self.variants).get(kind or "", ())))
        return tuple(k.name for k in self.keys)

    def read(self, table: Mapping[str, Any], tables: tuple[str, ...] = ()) -> dict[str, Any]:
        """Every key of the section, validated, with the defaults filled in (profiles: with
        ``kind``). ``tables``: names of sub-tables to leave for the caller."""
        where = f"{self.path}." if self.path else ""
        keys = self.keys
        if self.variants:
            kinds = tuple(k for k, _ in self.variants)
            kind = table.get("kind", REQUIRED)
            if kind is REQUIRED:
                raise KeyPathError(f"{where}kind", f"missing (required: one of {', '.join(kinds)})")
            if kind not in kinds:
                raise KeyPathError(f"{where}kind",
                                   f"must be one of {', '.join(kinds)}, got {kind!r}")
            keys = dict(self.variants)[kind]
        allowed = (*self.allowed(table.get("kind")), *tables)
        for name in table:
            if name not in allowed:
                close = difflib.get_close_matches(name, allowed, n=1)
                hint = f"did you mean {close[0]}? " if close else ""
                raise KeyPathError(f"{where}{name}",
                                   f"unknown key ({hint}allowed here: {', '.join(allowed)})")
        out: dict[str, Any] = {"kind": table["kind"]} if self.variants else {}
        for key in keys:
            if key.name in table:
                out[key.name] = key.check(table[key.name], f"{where}{key.name}")
            elif key.default is REQUIRED:
                unit = f" [{key.unit}]" if key.unit else ""
                raise KeyPathError(f"{where}{key.name}",
                                 f"missing (required: {key.doc}{unit}, {key.range_text()})")
            else:
                out[key.name] = key.default
        return out


def show_value(value: Any) -> str:
    """A value as it is written in TOML (for messages and docs/scenarios.md)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float) and abs(value) >= 1e4 and value.is_integer():
        return f"{value:.0f}"
    if isinstance(value, tuple):
        return "[" + ", ".join(show_value(v) for v in value) + "]"
    if isinstance(value, str):
        return f'"{value}"'
    return repr(value)


def _defaults(cls: type, keys: tuple[Key, ...]) -> tuple[Key, ...]:
    """The keys with their defaults read from the dataclass ``cls``."""
    fields = {f.name: f.default for f in dataclasses.fields(cls)}
    return tuple(dataclasses.replace(k, default=fields[k.name]) for k in keys)


def _profile_variants(unit: str) -> tuple[tuple[str, tuple[Key, ...]], ...]:
    return (
        ("constant", (Key("value", "number", unit, "the command"),)),
        ("square", (
            Key("low", "number", unit, "value in the low half"),
            Key("high", "number", unit, "value in the high half"),
            Key("period_s", "number", "s", "period", gt=0.0),
            Key("duty", "number", "", "fraction of the period in the first half", 0.5,
                gt=0.0, lt=1.0),
            Key("start_high", "bool", "", "the first half is the high one", True),
        )),
        ("steps", (
            Key("times_s", "times", "s", "step times"),
            Key("values", "numbers", unit, "value from each step time on (one per time)"),
            Key("value", "number", unit, "value before the first step", 0.0),
        )),
    )


TOP: Final = Section("", True, "Top level", (
    Key("name", "string", "", "scenario name (metrics, plot titles)", "",
        default_text="the file name's stem"),
    Key("description", "string", "", "one line for people", ""),
    Key("duration_s", "number", "s", "length of the run after release from the stand", gt=0.0),
    Key("seed", "integer", "", "sensor-noise seed", 1, ge=0.0),
    Key("control_rate_hz", "number", "Hz", "control and sample rate", 500.0,
        ge=10.0, le=10000.0),
))

PLANT: Final = Section("plant", True, "Vehicle parameters (paper Table I; "
                       "plant_emulator.params.VehicleParams). Write `[plant]` with no keys to "
                       "take every default.", _defaults(VehicleParams, (
    Key("chassis_mass_kg", "number", "kg", "chassis mass M_P", gt=0.0),
    Key("cg_height_m", "number", "m", "axle to chassis CG", gt=0.0),
    Key("pitch_inertia_kg_m2", "number", "kg·m²", "chassis pitch inertia about its CG", gt=0.0),
    Key("yaw_inertia_kg_m2", "number", "kg·m²", "chassis yaw inertia", gt=0.0),
    Key("roll_inertia_kg_m2", "number", "kg·m²", "chassis roll inertia", gt=0.0),
    Key("wheel_inertia_kg_m2", "number", "kg·m²", "spin inertia of one wheel with rotor", gt=0.0),
    Key("wheel_diameter_inertia_kg_m2", "number", "kg·m²", "one wheel about a diameter", ge=0.0),
    Key("wheel_mass_kg", "number", "kg", "mass of one wheel", gt=0.0),
    Key("wheel_radius_m", "number", "m", "wheel radius R", gt=0.0),
    Key("track_width_m", "number", "m", "distance between the wheels D", gt=0.0),
    Key("ground_friction", "number", "N·m·s/rad", "viscous rolling friction b per wheel", ge=0.0),
    Key("axle_friction", "number", "N·m·s/rad", "viscous hub friction per wheel", ge=0.0),
    Key("load_mass_kg", "number", "kg", "extra point mass on the chassis axis", ge=0.0),
    Key("load_height_m", "number", "m", "height of the load above the axle (absent: at the "
        "chassis CG)"),
    Key("gear_ratio", "number", "", "motor turns per wheel turn (not used by the dynamics)",
        gt=0.0),
    Key("gravity_m_s2", "number", "m/s²", "gravity", gt=0.0),
)))

INITIAL: Final = Section("initial", True, "State at release from the stand (position and "
                         "heading are 0). Write `[initial]` with no keys for upright at rest.", (
    Key("speed_m_s", "number", "m/s", "forward speed", 0.0),
    Key("pitch_deg", "number", "deg", "chassis pitch (docs/conventions.md)", 0.0,
        gt=-30.0, lt=30.0),
    Key("pitch_rate_deg_s", "number", "deg/s", "pitch rate", 0.0),
    Key("yaw_rate_deg_s", "number", "deg/s", "yaw rate", 0.0),
))

SPEED_CMD: Final = Section("speed_cmd", True, "Rider speed command, piecewise constant in time "
                           "since release.", variants=_profile_variants("m/s"))

YAW_REF: Final = Section("yaw_ref", False, "Rider yaw reference, relative to the heading at "
                         "release (yaw error = yaw − yaw_ref). Absent: constant 0.",
                         variants=_profile_variants("rad"))

DISTURBANCE: Final = Section("disturbance", False, "The paper's lumped disturbances (eq 4), "
                             "constant from start_s on. Absent: none.", (
    Key("f2", "number", "m/s²", "added forward acceleration", 0.0),
    Key("f4", "number", "rad/s²", "added pitch acceleration", 0.0),
    Key("f6", "number", "rad/s²", "added yaw acceleration", 0.0),
    Key("start_s", "number", "s", "time since release when they start", 0.0, ge=0.0),
))

SENSORS: Final = Section("sensors", False, "Sensor options. Absent: noise on, model defaults.", (
    Key("noise", "bool", "", "false: ideal IMU (noise and bias set to 0)", True),
))

IMU: Final = Section("sensors.imu", False, "IMU model (plant_emulator.imu.ImuParams). Absent: "
                     "every default (an error-free, quantised MM7.10).", _defaults(ImuParams, (
    Key("mount_x_m", "number", "m", "IMU forward of the axle"),
    Key("mount_y_m", "number", "m", "IMU left of the centre"),
    Key("mount_z_m", "number", "m", "IMU above the axle"),
    Key("gyro_bias_rad_s", "vector3", "rad/s", "fixed gyro bias (x, y, z)"),
    Key("accel_bias_m_s2", "vector3", "m/s²", "fixed accelerometer bias (x, y, z)"),
    Key("gyro_noise_rad_s", "number", "rad/s", "gyro white noise per sample (1 σ)", ge=0.0),
    Key("accel_noise_m_s2", "number", "m/s²", "accelerometer white noise per sample (1 σ)",
        ge=0.0),
    Key("quantise", "bool", "", "round to the frame's LSB and clip to its range"),
    Key("rate_lsb_rad_s", "number", "rad/s", "gyro resolution", gt=0.0),
    Key("accel_lsb_m_s2", "number", "m/s²", "accelerometer resolution", gt=0.0),
    Key("rate_range_rad_s", "number", "rad/s", "gyro range (±)", gt=0.0),
    Key("accel_range_m_s2", "number", "m/s²", "accelerometer range (±)", gt=0.0),
)))

DRIVE: Final = Section("sensors.drive", False, "Drive and encoder model of both axes "
                       "(plant_emulator.drive.DriveParams). Absent: every default.",
                       _defaults(DriveParams, (
    Key("time_constant_s", "number", "s", "current-loop time constant", gt=0.0),
    Key("torque_constant_nm_per_a", "number", "N·m/A", "motor torque constant", gt=0.0),
    Key("current_limit_a", "number", "A", "current limit (torque limit = limit × constant)",
        ge=0.0),
    Key("counts_per_rev", "integer", "counts", "encoder resolution per motor turn", gt=0.0),
    Key("gear_ratio", "number", "", "motor turns per wheel turn", gt=0.0),
    Key("direction", "integer", "", "motor sense (in-process runs; the emulator takes it from "
        "--left/right-direction)", choices=(1, -1)),
    Key("pll_bandwidth_rad_s", "number", "rad/s", "encoder PLL bandwidth", gt=0.0),
    Key("pll_rate_hz", "number", "Hz", "encoder PLL update rate", gt=0.0),
    Key("vel_limit_turns_s", "number", "turns/s", "velocity limit (inf: none; not writable in "
        "TOML, leave it out)", gt=0.0),
    Key("vel_gain_nm_per_turn_s", "number", "N·m/(turn/s)", "velocity-limit gain", gt=0.0),
)))

FAULTS_DOC: Final = ("`[[faults]]`: optional array of fault injections (plant_emulator.faults; "
                     "docs/faults.md). Absent: none.")

SECTIONS: Final = (TOP, PLANT, INITIAL, SPEED_CMD, YAW_REF, DISTURBANCE, SENSORS, IMU, DRIVE)
TOP_TABLES: Final = ("plant", "initial", "speed_cmd", "yaw_ref", "disturbance", "sensors",
                     "faults")

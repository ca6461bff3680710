"""Scenarios as data, read by both processes and by etwrv: one schema, one validator.

A scenario is a TOML file (the shipped ones live in ``plant_emulator/scenarios/``, found through
importlib.resources) or the JSON copy a run writes into its folder (:meth:`Scenario.to_document`).
The format, every key with unit, range and default, is documented in docs/scenarios.md, which is
rendered from :mod:`plant_emulator.scenario_schema` (``python tools/scenario_reference.py``).

``load_scenario(name_or_path)`` and ``from_document(data, source)`` validate into frozen
dataclasses; an error is a :class:`ScenarioError` whose message names the file, the key path
and what is allowed (``fig9.toml: plant.load_mas_kg: unknown key (allowed here: ...)``).
``from_document(s.to_document()) == s`` for every valid scenario (tests/test_scenario.py).

Yaw convention: the plant is released with heading 0, and the yaw reference is expressed in that
frame, so an initial yaw error of π/4 is written as a constant yaw reference of −π/4
(yaw error = yaw − yaw_ref, docs/conventions.md).
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.resources
import json
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from plant_emulator import scenario_schema as schema
from plant_emulator.drive import DriveParams
from plant_emulator.imu import ImuParams
from plant_emulator.params import VehicleParams
from plant_emulator.scenario_schema import KeyPathError

SHIPPED_PACKAGE = "plant_emulator.scenarios"
PROFILE_KINDS = tuple(kind for kind, _ in schema.SPEED_CMD.variants)
_IDEAL_IMU: dict[str, Any] = {
    "gyro_noise_rad_s": 0.0, "accel_noise_m_s2": 0.0,
    "gyro_bias_rad_s": (0.0, 0.0, 0.0), "accel_bias_m_s2": (0.0, 0.0, 0.0),
}


class ScenarioError(ValueError):
    """An invalid scenario: ``source`` (the file), ``key_path`` and the message naming both."""

    def __init__(self, source: str, key_path: str, problem: str) -> None:
        where = f"{key_path}: " if key_path else ""
        super().__init__(f"{source}: {where}{problem}" if source else f"{where}{problem}")
        self.source = source
        self.key_path = key_path


@dataclass(frozen=True)
class Profile:
    """A piecewise-constant command profile (speed in m/s or yaw in rad)."""

    kind: str = "constant"
    value: float = 0.0  # constant; steps: before times_s[0]
    low: float = 0.0  # square
    high: float = 0.0
    period_s: float = 1.0
    duty: float = 0.5
    start_high: bool = True
    times_s: tuple[float, ...] = ()  # steps: values[i] from times_s[i] on
    values: tuple[float, ...] = ()

    def value_at(self, t_s: float) -> float:
        """Profile value at time t_s (s since release)."""
        if self.kind == "constant":
            return self.value
        if self.kind == "square":
            phase = (t_s % self.period_s) / self.period_s
            first = phase < self.duty
            high = first if self.start_high else not first
            return self.high if high else self.low
        out = self.value
        for t_i, v_i in zip(self.times_s, self.values, strict=True):
            if t_s >= t_i:
                out = v_i
        return out

    def change_times_s(self, duration_s: float) -> tuple[float, ...]:
        """Times in (0, duration_s) where the value changes (steps of the command)."""
        if self.kind == "constant":
            return ()
        if self.kind == "square":
            if self.low == self.high:
                return ()
            out: list[float] = []
            k = 0
            while True:
                t_hi = k * self.period_s + self.duty * self.period_s
                t_next = (k + 1) * self.period_s
                for t in (k * self.period_s, t_hi):
                    if 0.0 < t < duration_s:
                        out.append(t)
                if t_next >= duration_s:
                    break
                k += 1
            return tuple(out)
        times: list[float] = []
        previous = self.value
        for t_i, v_i in zip(self.times_s, self.values, strict=True):
            if v_i != previous and 0.0 < t_i < duration_s:
                times.append(t_i)
            previous = v_i
        return tuple(times)

    def to_document(self) -> dict[str, Any]:
        """The profile's table, with only the keys of its kind."""
        names = schema.SPEED_CMD.allowed(self.kind)
        return {n: (list(v) if isinstance(v := getattr(self, n), tuple) else v) for n in names}


@dataclass(frozen=True)
class InitialState:
    """State at release from the stand, as written in the file (degrees)."""

    speed_m_s: float = 0.0
    pitch_deg: float = 0.0
    pitch_rate_deg_s: float = 0.0
    yaw_rate_deg_s: float = 0.0

    @property
    def pitch_rad(self) -> float:
        """Initial pitch [rad]."""
        return math.radians(self.pitch_deg)

    @property
    def pitch_rate_rad_s(self) -> float:
        """Initial pitch rate [rad/s]."""
        return math.radians(self.pitch_rate_deg_s)

    @property
    def yaw_rate_rad_s(self) -> float:
        """Initial yaw rate [rad/s]."""
        return math.radians(self.yaw_rate_deg_s)


@dataclass(frozen=True)
class Disturbance:
    """The paper's lumped disturbances f2, f4, f6 (eq 4 units), on from start_s."""

    f2: float = 0.0
    f4: float = 0.0
    f6: float = 0.0
    start_s: float = 0.0

    def paper_at(self, t_s: float) -> tuple[float, float, float]:
        """(f2, f4, f6) at time t_s."""
        if t_s < self.start_s:
            return (0.0, 0.0, 0.0)
        return (self.f2, self.f4, self.f6)


@dataclass(frozen=True)
class Sensors:
    """Sensor options: noise on/off and the keys given for the IMU and drive models."""

    noise: bool = True
    imu: tuple[tuple[str, Any], ...] = ()
    drive: tuple[tuple[str, Any], ...] = ()


@dataclass(frozen=True)
class Scenario:
    """One validated scenario. Build with load_scenario(); derive variants with with_plant().

    ``plant`` and ``sensors.imu``/``sensors.drive`` hold only the keys the file gives (the
    dataclass defaults fill the rest when the parameter objects are built)."""

    name: str
    duration_s: float
    description: str = ""
    seed: int = 1
    control_rate_hz: float = 500.0
    plant: tuple[tuple[str, Any], ...] = ()
    initial: InitialState = field(default_factory=InitialState)
    speed_cmd: Profile = field(default_factory=Profile)
    yaw_ref: Profile = field(default_factory=Profile)
    disturbance: Disturbance = field(default_factory=Disturbance)
    sensors: Sensors = field(default_factory=Sensors)
    faults: tuple[Any, ...] = ()  # plant_emulator.faults.FaultSpec
    source: str = field(default="", compare=False)

    def speed_cmd_m_s(self, t_s: float) -> float:
        """Rider speed command at t_s."""
        return self.speed_cmd.value_at(t_s)

    def yaw_ref_rad(self, t_s: float) -> float:
        """Rider yaw reference at t_s (rad, state convention, release-heading frame)."""
        return self.yaw_ref.value_at(t_s)

    def disturbance_paper(self, t_s: float) -> tuple[float, float, float]:
        """The paper's (f2, f4, f6) at t_s."""
        return self.disturbance.paper_at(t_s)

    def speed_step_times_s(self) -> tuple[float, ...]:
        """Times of speed-command steps, including t=0 when the command differs from v(0)."""
        steps = self.speed_cmd.change_times_s(self.duration_s)
        if abs(self.speed_cmd_m_s(0.0) - self.initial.speed_m_s) > 1e-12:
            return (0.0, *steps)
        return steps

    def vehicle_params(self) -> VehicleParams:
        """VehicleParams with this scenario's [plant] keys."""
        return VehicleParams(**dict(self.plant))

    def imu_params(self) -> ImuParams:
        """ImuParams with the [sensors.imu] keys; noise and bias zeroed if noise = false."""
        params = ImuParams(**dict(self.sensors.imu))
        return params if self.sensors.noise else dataclasses.replace(params, **_IDEAL_IMU)

    def drive_params(self) -> DriveParams:
        """DriveParams with the [sensors.drive] keys."""
        return DriveParams(**dict(self.sensors.drive))

    def with_plant(self, **overrides: Any) -> Scenario:
        """A copy with some [plant] keys changed (robustness cases), validated like a file."""
        doc = self.to_document()
        doc["plant"].update(overrides)
        return from_document(doc, self.source or self.name)

    def to_document(self) -> dict[str, Any]:
        """The scenario as a JSON-able document of the file format (every key written)."""
        ini, dist = self.initial, self.disturbance
        return {
            "name": self.name,
            "description": self.description,
            "duration_s": self.duration_s,
            "seed": self.seed,
            "control_rate_hz": self.control_rate_hz,
            "plant": _plain(self.plant),
            "initial": dataclasses.asdict(ini),
            "speed_cmd": self.speed_cmd.to_document(),
            "yaw_ref": self.yaw_ref.to_document(),
            "disturbance": dataclasses.asdict(dist),
            "sensors": {"noise": self.sensors.noise, "imu": _plain(self.sensors.imu),
                        "drive": _plain(self.sensors.drive)},
            "faults": [_fault_document(f) for f in self.faults],
        }


def _plain(items: tuple[tuple[str, Any], ...]) -> dict[str, Any]:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in items}


def _given(section: schema.Section, table: Mapping[str, Any]) -> tuple[tuple[str, Any], ...]:
    """The keys the file gives (validated), sorted: the override form of a parameter table."""
    values = section.read(table)
    return tuple(sorted((k, values[k]) for k in table))


def _table(root: Mapping[str, Any], section: schema.Section) -> Mapping[str, Any] | None:
    name = section.path.rsplit(".", 1)[-1]
    value = root.get(name)
    if value is None:
        if section.required:
            raise KeyPathError(section.path, f"missing table [{section.path}] (required: "
                             f"{section.doc} See docs/scenarios.md)")
        return None
    if not isinstance(value, Mapping):
        raise KeyPathError(section.path, f"must be a table [{section.path}], got {value!r}")
    return value


def _profile(root: Mapping[str, Any], section: schema.Section) -> Profile:
    table = _table(root, section)
    if table is None:
        return Profile()
    values = section.read(table)
    if values["kind"] == "steps" and len(values["values"]) != len(values["times_s"]):
        raise KeyPathError(f"{section.path}.values", "needs one value per entry of times_s "
                         f"(got {len(values['values'])} for {len(values['times_s'])} times)")
    return Profile(**values)


def _build(section: schema.Section, build: Any) -> None:
    """Build a parameter object once so that a cross-field check fails at load time."""
    try:
        build()
    except ValueError as exc:
        raise KeyPathError(section.path, str(exc)) from exc


def _fault_document(spec: Any) -> Any:
    to_doc = getattr(spec, "to_document", None)
    return to_doc() if callable(to_doc) else dataclasses.asdict(spec)


def _faults(data: Mapping[str, Any]) -> tuple[Any, ...]:
    items = data.get("faults", [])
    try:
        faults_module = importlib.import_module("plant_emulator.faults")
    except ModuleNotFoundError:
        if items:
            raise KeyPathError("faults", "fault injection is not in this build (no "
                             "plant_emulator.faults); remove the [[faults]] tables") from None
        return ()
    try:
        return tuple(faults_module.parse_faults(items, "faults"))
    except KeyPathError:
        raise
    except ValueError as exc:  # its message starts with the key path (faults[2].duration_s: ...)
        path, _, problem = str(exc).partition(": ")
        raise KeyPathError(path, problem or str(exc)) from exc


def _parse(data: Mapping[str, Any], name: str) -> Scenario:
    top = schema.TOP.read(data, tables=schema.TOP_TABLES)
    plant = _given(schema.PLANT, _table(data, schema.PLANT) or {})
    initial = InitialState(**schema.INITIAL.read(_table(data, schema.INITIAL) or {}))
    dist = _table(data, schema.DISTURBANCE)
    sens = _table(data, schema.SENSORS) or {}
    noise = schema.SENSORS.read(sens, tables=("imu", "drive"))["noise"]
    imu = _table(sens, schema.IMU) or {}
    drive = _table(sens, schema.DRIVE) or {}
    scenario = Scenario(
        name=top["name"] if "name" in data else name,
        description=top["description"],
        duration_s=top["duration_s"],
        seed=top["seed"],
        control_rate_hz=top["control_rate_hz"],
        plant=plant,
        initial=initial,
        speed_cmd=_profile(data, schema.SPEED_CMD),
        yaw_ref=_profile(data, schema.YAW_REF),
        disturbance=Disturbance() if dist is None else Disturbance(
            **schema.DISTURBANCE.read(dist)),
        sensors=Sensors(noise=noise, imu=_given(schema.IMU, imu),
                        drive=_given(schema.DRIVE, drive)),
        faults=_faults(data),
    )
    if not scenario.name:
        raise KeyPathError("name", "must be a non-empty string")
    _build(schema.PLANT, scenario.vehicle_params)
    _build(schema.IMU, scenario.imu_params)
    _build(schema.DRIVE, scenario.drive_params)
    return scenario


def from_document(data: Mapping[str, Any], source: str = "", name: str = "") -> Scenario:
    """Validate a parsed document (TOML or JSON) into a Scenario.

    ``source`` names the file in error messages; ``name`` is the name when the document has
    none (the file's stem)."""
    if not isinstance(data, Mapping):
        raise ScenarioError(source, "", "the document must be a table of keys")
    try:
        scenario = _parse(data, name or Path(source).stem or "scenario")
    except KeyPathError as exc:
        raise ScenarioError(source, exc.path, exc.problem) from None
    return dataclasses.replace(scenario, source=source)


def shipped_scenarios() -> tuple[str, ...]:
    """Names of the scenarios shipped in plant_emulator/scenarios."""
    root = importlib.resources.files(SHIPPED_PACKAGE)
    return tuple(sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml")))


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a shipped scenario by name (``fig3``), a .toml file or a run folder's .json copy."""
    path = Path(name_or_path)
    if path.suffix in (".toml", ".json") or path.exists():
        source = str(path)
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise ScenarioError(source, "", f"cannot read the file ({exc.strerror})") from None
    else:
        name = str(name_or_path)
        resource = importlib.resources.files(SHIPPED_PACKAGE) / f"{name}.toml"
        if not resource.is_file():
            raise ScenarioError(
                name, "", f"unknown scenario (shipped: {', '.join(shipped_scenarios())}; "
                "or give the path of a .toml or .json file)")
        text = resource.read_text(encoding="utf-8")
        source = f"{name}.toml"
        path = Path(source)
    try:
        data = json.loads(text) if path.suffix == ".json" else tomllib.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        kind = "JSON" if path.suffix == ".json" else "TOML"
        raise ScenarioError(source, "", f"not valid {kind}: {exc}") from None
    return from_document(data, source=source, name=path.stem)

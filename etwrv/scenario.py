"""Scenarios as data: plant parameters, initial state, rider commands, disturbances, sensors.

A scenario is a TOML file (the shipped ones live in ``etwrv/scenarios/``, found through
importlib.resources). ``load_scenario(name_or_path)`` parses and validates it into frozen
dataclasses; every error names the offending field (``speed_cmd.period_s: must be > 0``).

File layout (every table optional except ``duration_s``)::

    name = "fig3"                 # defaults to the file stem
    description = "..."
    duration_s = 16.0
    seed = 1                      # sensor noise seed
    control_rate_hz = 500.0
    [plant]                       # plant_emulator.params.VehicleParams overrides
    load_mass_kg = 20.0
    [initial]                     # state at release from the stand
    speed_m_s = 0.0; pitch_deg = -3.8; pitch_rate_deg_s = 0.0; yaw_rate_deg_s = 0.0
    [speed_cmd]                   # kind = "constant" | "square" | "steps"
    kind = "square"; low = 0.0; high = 0.8; period_s = 8.0; duty = 0.5; start_high = true
    [yaw_ref]                     # same kinds, rad, relative to the heading at release
    kind = "constant"; value = 0.0
    [disturbance]                 # the paper's f2, f4, f6 (eq 4), constant from start_s on
    f2 = 0.5; f4 = 0.5; f6 = 0.0; start_s = 0.0
    [sensors]
    noise = true                  # false: ideal IMU (no bias, no white noise)
    [sensors.imu]                 # plant_emulator.imu.ImuParams overrides
    [sensors.drive]               # plant_emulator.drive.DriveParams overrides

Yaw convention: the plant is released with heading 0, and the yaw reference is expressed in that
frame, so an initial yaw error of π/4 is written as a constant yaw reference of −π/4
(yaw error = yaw − yaw_ref, docs/conventions.md).
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import itertools
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

PROFILE_KINDS = ("constant", "square", "steps")


class ScenarioError(ValueError):
    """An invalid scenario file; the message starts with the offending field."""


def _num(table: Mapping[str, Any], key: str, where: str, default: float | None = None) -> float:
    """Read a finite number from a TOML table, naming the field on error."""
    if key not in table:
        if default is None:
            raise ScenarioError(f"{where}{key}: missing (required)")
        return default
    value = table[key]
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ScenarioError(f"{where}{key}: must be a number, got {value!r}")
    if not math.isfinite(float(value)):
        raise ScenarioError(f"{where}{key}: must be finite, got {value!r}")
    return float(value)


def _check_keys(table: Mapping[str, Any], allowed: tuple[str, ...], where: str) -> None:
    for key in table:
        if key not in allowed:
            raise ScenarioError(
                f"{where}{key}: unknown field (allowed: {', '.join(allowed)})"
            )


def _table(root: Mapping[str, Any], key: str, where: str = "") -> Mapping[str, Any]:
    value = root.get(key, {})
    if not isinstance(value, Mapping):
        raise ScenarioError(f"{where}{key}: must be a table")
    return value


@dataclass(frozen=True)
class Profile:
    """A piecewise-constant command profile (speed in m/s or yaw in rad)."""

    kind: str = "constant"
    value: float = 0.0  # constant
    low: float = 0.0  # square
    high: float = 0.0
    period_s: float = 1.0
    duty: float = 0.5
    start_high: bool = True
    times_s: tuple[float, ...] = ()  # steps: value[i] from times_s[i] on, value before times_s[0]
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


def _profile(root: Mapping[str, Any], key: str) -> Profile:
    where = f"{key}."
    table = _table(root, key)
    kind = table.get("kind", "constant")
    if kind not in PROFILE_KINDS:
        raise ScenarioError(f"{where}kind: must be one of {PROFILE_KINDS}, got {kind!r}")
    if kind == "constant":
        _check_keys(table, ("kind", "value"), where)
        return Profile(kind="constant", value=_num(table, "value", where, 0.0))
    if kind == "square":
        _check_keys(table, ("kind", "low", "high", "period_s", "duty", "start_high"), where)
        period = _num(table, "period_s", where)
        duty = _num(table, "duty", where, 0.5)
        if period <= 0.0:
            raise ScenarioError(f"{where}period_s: must be > 0, got {period}")
        if not 0.0 < duty < 1.0:
            raise ScenarioError(f"{where}duty: must be in (0, 1), got {duty}")
        start_high = table.get("start_high", True)
        if not isinstance(start_high, bool):
            raise ScenarioError(f"{where}start_high: must be true or false")
        return Profile(
            kind="square",
            low=_num(table, "low", where),
            high=_num(table, "high", where),
            period_s=period,
            duty=duty,
            start_high=start_high,
        )
    _check_keys(table, ("kind", "value", "times_s", "values"), where)
    times = table.get("times_s", [])
    values = table.get("values", [])
    if not isinstance(times, list) or not isinstance(values, list):
        raise ScenarioError(f"{where}times_s: times_s and values must be arrays")
    if len(times) != len(values) or not times:
        raise ScenarioError(f"{where}values: needs one value per entry of times_s (and >= 1)")
    t_list = [_num({"times_s": t}, "times_s", where) for t in times]
    v_list = [_num({"values": v}, "values", where) for v in values]
    if any(b <= a for a, b in itertools.pairwise(t_list)) or t_list[0] < 0.0:
        raise ScenarioError(f"{where}times_s: must be >= 0 and strictly increasing")
    return Profile(
        kind="steps", value=_num(table, "value", where, 0.0),
        times_s=tuple(t_list), values=tuple(v_list),
    )


@dataclass(frozen=True)
class InitialState:
    """State at release from the stand (position and heading are 0 by definition)."""

    speed_m_s: float = 0.0
    pitch_rad: float = 0.0
    pitch_rate_rad_s: float = 0.0
    yaw_rate_rad_s: float = 0.0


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
    """Sensor options: noise on/off and overrides for the IMU and drive models."""

    noise: bool = True
    imu: tuple[tuple[str, Any], ...] = ()
    drive: tuple[tuple[str, Any], ...] = ()


@dataclass(frozen=True)
class Scenario:
    """One validated scenario. Build with load_scenario(); derive variants with replace()."""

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
    source: str = ""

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

    def vehicle_params(self) -> Any:
        """plant_emulator.params.VehicleParams with this scenario's overrides."""
        from plant_emulator.params import VehicleParams

        return VehicleParams(**dict(self.plant))

    def imu_params(self) -> Any:
        """plant_emulator.imu.ImuParams with overrides; noise and bias zeroed if noise=false."""
        from plant_emulator.imu import ImuParams

        # TOML arrays are lists; the dataclass declares tuples (a compiled build checks).
        fields: dict[str, Any] = {
            k: tuple(v) if isinstance(v, list) else v for k, v in self.sensors.imu}
        params = ImuParams(**fields)
        if not self.sensors.noise:
            ideal: dict[str, Any] = {
                "gyro_noise_rad_s": 0.0,
                "accel_noise_m_s2": 0.0,
                "gyro_bias_rad_s": (0.0, 0.0, 0.0),
                "accel_bias_m_s2": (0.0, 0.0, 0.0),
            }
            params = dataclasses.replace(params, **ideal)
        return params

    def drive_params(self) -> Any:
        """plant_emulator.drive.DriveParams with this scenario's overrides."""
        from plant_emulator.drive import DriveParams

        return DriveParams(**dict(self.sensors.drive))

    def with_plant(self, **overrides: Any) -> Scenario:
        """A copy with some VehicleParams fields changed (robustness cases), validated."""
        plant = dict(self.plant)
        plant.update(overrides)
        out = dataclasses.replace(self, plant=tuple(sorted(plant.items())))
        _validate_params(out)
        return out


def _overrides(table: Mapping[str, Any], where: str) -> tuple[tuple[str, Any], ...]:
    for key, value in table.items():
        if isinstance(value, Mapping):
            raise ScenarioError(f"{where}{key}: nested tables are not allowed here")
    return tuple(sorted(table.items()))


def _validate_params(scenario: Scenario) -> None:
    """Build the plant-side parameter objects once so a bad field fails at load time."""
    checks = (
        ("plant.", scenario.vehicle_params),
        ("sensors.imu.", scenario.imu_params),
        ("sensors.drive.", scenario.drive_params),
    )
    for where, build in checks:
        try:
            build()
        except TypeError as exc:  # unknown keyword
            raise ScenarioError(f"{where}: {exc}") from exc
        except ValueError as exc:
            raise ScenarioError(f"{where}: {exc}") from exc


def parse_scenario(data: Mapping[str, Any], name: str = "", source: str = "") -> Scenario:
    """Validate a parsed TOML document into a Scenario (errors name the field)."""
    _check_keys(
        data,
        ("name", "description", "duration_s", "seed", "control_rate_hz", "plant", "initial",
         "speed_cmd", "yaw_ref", "disturbance", "sensors"),
        "",
    )
    scen_name = data.get("name", name)
    if not isinstance(scen_name, str) or not scen_name:
        raise ScenarioError("name: must be a non-empty string")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ScenarioError("description: must be a string")
    duration = _num(data, "duration_s", "")
    if duration <= 0.0:
        raise ScenarioError(f"duration_s: must be > 0, got {duration}")
    seed = data.get("seed", 1)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ScenarioError(f"seed: must be a non-negative integer, got {seed!r}")
    rate = _num(data, "control_rate_hz", "", 500.0)
    if not 10.0 <= rate <= 10000.0:
        raise ScenarioError(f"control_rate_hz: must be in [10, 10000], got {rate}")

    init = _table(data, "initial")
    _check_keys(init, ("speed_m_s", "pitch_deg", "pitch_rate_deg_s", "yaw_rate_deg_s"),
                "initial.")
    pitch_deg = _num(init, "pitch_deg", "initial.", 0.0)
    if abs(pitch_deg) >= 30.0:
        raise ScenarioError(f"initial.pitch_deg: must be within ±30°, got {pitch_deg}")
    initial = InitialState(
        speed_m_s=_num(init, "speed_m_s", "initial.", 0.0),
        pitch_rad=math.radians(pitch_deg),
        pitch_rate_rad_s=math.radians(_num(init, "pitch_rate_deg_s", "initial.", 0.0)),
        yaw_rate_rad_s=math.radians(_num(init, "yaw_rate_deg_s", "initial.", 0.0)),
    )
    dist = _table(data, "disturbance")
    _check_keys(dist, ("f2", "f4", "f6", "start_s"), "disturbance.")
    disturbance = Disturbance(
        f2=_num(dist, "f2", "disturbance.", 0.0),
        f4=_num(dist, "f4", "disturbance.", 0.0),
        f6=_num(dist, "f6", "disturbance.", 0.0),
        start_s=_num(dist, "start_s", "disturbance.", 0.0),
    )
    sens = _table(data, "sensors")
    _check_keys(sens, ("noise", "imu", "drive"), "sensors.")
    noise = sens.get("noise", True)
    if not isinstance(noise, bool):
        raise ScenarioError("sensors.noise: must be true or false")
    sensors = Sensors(
        noise=noise,
        imu=_overrides(_table(sens, "imu", "sensors."), "sensors.imu."),
        drive=_overrides(_table(sens, "drive", "sensors."), "sensors.drive."),
    )
    scenario = Scenario(
        name=scen_name,
        description=description,
        duration_s=duration,
        seed=seed,
        control_rate_hz=rate,
        plant=_overrides(_table(data, "plant"), "plant."),
        initial=initial,
        speed_cmd=_profile(data, "speed_cmd"),
        yaw_ref=_profile(data, "yaw_ref"),
        disturbance=disturbance,
        sensors=sensors,
        source=source,
    )
    _validate_params(scenario)
    return scenario


def shipped_scenarios() -> tuple[str, ...]:
    """Names of the scenarios shipped in etwrv/scenarios."""
    root = importlib.resources.files("etwrv.scenarios")
    return tuple(sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml")))


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a shipped scenario by name (``fig3``) or a TOML file by path."""
    text: str
    source: str
    candidate = Path(name_or_path)
    if candidate.suffix == ".toml" or candidate.exists():
        try:
            text = candidate.read_text(encoding="utf-8")
        except OSError as exc:
            raise ScenarioError(f"cannot read scenario file {candidate}: {exc}") from exc
        name = candidate.stem
        source = str(candidate)
    else:
        name = str(name_or_path)
        resource = importlib.resources.files("etwrv.scenarios") / f"{name}.toml"
        if not resource.is_file():
            raise ScenarioError(
                f"unknown scenario {name!r} (shipped: {', '.join(shipped_scenarios())}; "
                "or give a path to a .toml file)"
            )
        text = resource.read_text(encoding="utf-8")
        source = f"etwrv.scenarios/{name}.toml"
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: not valid TOML: {exc}") from exc
    return parse_scenario(data, name=name, source=source)

"""The scenario as the emulator needs it, read without the orchestration package.

The emulator reads the same document as ``etwrv.scenario`` (TOML, or the JSON copy that
``etwrv run`` writes into the run folder: one schema, see etwrv/scenario.py), but only what the
plant side plays: plant parameters, initial state, rider command profiles, disturbances, sensor
options, seed, rate and duration. ``etwrv.scenario.load_scenario`` is the full validator; this
module checks what it uses and names the field on error. A shipped name (``fig3``) is looked up
as package data of ``etwrv.scenarios`` (a data file, no code of that package is used).
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import json
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from plant_emulator.drive import DriveParams
from plant_emulator.imu import ImuParams
from plant_emulator.params import VehicleParams


class PlanError(ValueError):
    """The scenario cannot be used by the emulator; the message names the field."""


@dataclass(frozen=True)
class CommandProfile:
    """Piecewise-constant rider command: constant, square wave or steps (etwrv's Profile)."""

    kind: str = "constant"
    value: float = 0.0
    low: float = 0.0
    high: float = 0.0
    period_s: float = 1.0
    duty: float = 0.5
    start_high: bool = True
    times_s: tuple[float, ...] = ()
    values: tuple[float, ...] = ()

    def value_at(self, t_s: float) -> float:
        """The command at t_s (s since release)."""
        if self.kind == "constant":
            return self.value
        if self.kind == "square":
            first = (t_s % self.period_s) / self.period_s < self.duty
            return self.high if (first if self.start_high else not first) else self.low
        out = self.value
        for t_i, v_i in zip(self.times_s, self.values, strict=True):
            if t_s >= t_i:
                out = v_i
        return out


@dataclass(frozen=True)
class PlantPlan:
    """Everything the emulator plays for one scenario."""

    name: str
    duration_s: float
    seed: int
    control_rate_hz: float
    vehicle: VehicleParams
    imu: ImuParams
    drive: DriveParams
    speed_m_s: float
    pitch_rad: float
    pitch_rate_rad_s: float
    yaw_rate_rad_s: float
    speed_cmd: CommandProfile
    yaw_ref: CommandProfile
    f2: float
    f4: float
    f6: float
    disturbance_start_s: float


def _num(table: Mapping[str, Any], key: str, where: str, default: float | None = None) -> float:
    if key not in table:
        if default is None:
            raise PlanError(f"{where}{key}: missing (required)")
        return default
    value = table[key]
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise PlanError(f"{where}{key}: must be a finite number, got {value!r}")
    return float(value)


def _table(root: Mapping[str, Any], key: str, where: str = "") -> Mapping[str, Any]:
    value = root.get(key, {})
    if not isinstance(value, Mapping):
        raise PlanError(f"{where}{key}: must be a table")
    return value


def _profile(root: Mapping[str, Any], key: str) -> CommandProfile:
    t = _table(root, key)
    where = f"{key}."
    kind = t.get("kind", "constant")
    if kind == "constant":
        return CommandProfile(value=_num(t, "value", where, 0.0))
    if kind == "square":
        period = _num(t, "period_s", where)
        duty = _num(t, "duty", where, 0.5)
        if period <= 0.0 or not 0.0 < duty < 1.0:
            raise PlanError(f"{where}period_s/duty: need period_s > 0 and 0 < duty < 1")
        return CommandProfile(
            kind="square", low=_num(t, "low", where), high=_num(t, "high", where),
            period_s=period, duty=duty, start_high=bool(t.get("start_high", True)),
        )
    if kind == "steps":
        times = t.get("times_s", [])
        values = t.get("values", [])
        if not isinstance(times, list) or not isinstance(values, list) or len(times) != len(
            values
        ):
            raise PlanError(f"{where}values: needs one value per entry of times_s")
        return CommandProfile(
            kind="steps", value=_num(t, "value", where, 0.0),
            times_s=tuple(_num({"t": x}, "t", f"{where}times_s.") for x in times),
            values=tuple(_num({"v": x}, "v", f"{where}values.") for x in values),
        )
    raise PlanError(f"{where}kind: must be constant, square or steps, got {kind!r}")


def _build(cls: Any, overrides: Mapping[str, Any], where: str) -> Any:
    kwargs = {k: (tuple(v) if isinstance(v, list) else v) for k, v in overrides.items()}
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise PlanError(f"{where}: {exc}") from exc


def plan_from_document(data: Mapping[str, Any], name: str = "scenario") -> PlantPlan:
    """Turn a parsed scenario document (TOML schema) into a PlantPlan."""
    duration = _num(data, "duration_s", "")
    if duration <= 0.0:
        raise PlanError(f"duration_s: must be > 0, got {duration}")
    rate = _num(data, "control_rate_hz", "", 500.0)
    if not 10.0 <= rate <= 10000.0:
        raise PlanError(f"control_rate_hz: must be in [10, 10000], got {rate}")
    seed = data.get("seed", 1)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise PlanError(f"seed: must be a non-negative integer, got {seed!r}")
    sens = _table(data, "sensors")
    imu = _build(ImuParams, _table(sens, "imu", "sensors."), "sensors.imu.")
    if not sens.get("noise", True):
        zeros = {
            f.name: (0.0 if isinstance(getattr(imu, f.name), float) else (0.0, 0.0, 0.0))
            for f in dataclasses.fields(imu)
            if "noise" in f.name or "bias" in f.name
        }
        imu = dataclasses.replace(imu, **zeros)
    init = _table(data, "initial")
    dist = _table(data, "disturbance")
    return PlantPlan(
        name=str(data.get("name", name)),
        duration_s=duration,
        seed=seed,
        control_rate_hz=rate,
        vehicle=_build(VehicleParams, _table(data, "plant"), "plant."),
        imu=imu,
        drive=_build(DriveParams, _table(sens, "drive", "sensors."), "sensors.drive."),
        speed_m_s=_num(init, "speed_m_s", "initial.", 0.0),
        pitch_rad=math.radians(_num(init, "pitch_deg", "initial.", 0.0)),
        pitch_rate_rad_s=math.radians(_num(init, "pitch_rate_deg_s", "initial.", 0.0)),
        yaw_rate_rad_s=math.radians(_num(init, "yaw_rate_deg_s", "initial.", 0.0)),
        speed_cmd=_profile(data, "speed_cmd"),
        yaw_ref=_profile(data, "yaw_ref"),
        f2=_num(dist, "f2", "disturbance.", 0.0),
        f4=_num(dist, "f4", "disturbance.", 0.0),
        f6=_num(dist, "f6", "disturbance.", 0.0),
        disturbance_start_s=_num(dist, "start_s", "disturbance.", 0.0),
    )


def load_plan(name_or_path: str | Path) -> PlantPlan:
    """Load a scenario by shipped name, TOML path or JSON path (the run folder's copy)."""
    path = Path(name_or_path)
    if path.suffix in (".toml", ".json") or path.exists():
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise PlanError(f"cannot read scenario file {path}: {exc}") from exc
        name = path.stem
    else:
        name = str(name_or_path)
        try:
            resource = importlib.resources.files("etwrv.scenarios") / f"{name}.toml"
            found = resource.is_file()
        except ModuleNotFoundError:
            found = False
        if not found:
            raise PlanError(f"unknown scenario {name!r}: give a shipped name or a .toml/.json path")
        text = resource.read_text(encoding="utf-8")
        path = Path(f"{name}.toml")
    try:
        data = json.loads(text) if path.suffix == ".json" else tomllib.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        raise PlanError(f"{path}: cannot parse: {exc}") from exc
    if not isinstance(data, dict):
        raise PlanError(f"{path}: the document must be a table")
    return plan_from_document(data, name=name)

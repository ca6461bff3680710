"""The controller's configuration for a scenario, shared by both runners, the benchmarks, the
sweeps and the fault campaign.

:func:`default_control_config` is ControlConfig's design defaults with the geometry of the
scenario's vehicle and IMU mount and, for the lqr controller, the gains of the LQR design on the
scenario's linearisation (etwrv.runners.lqr_design). The in-process runner uses it as it is;
a two-process run hands it to the controller process as ``controller_config.json``
(:func:`write_controller_config`: only the settings that differ from the defaults).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

from firmware_py.control.config import ControlConfig
from plant_emulator.scenario import Scenario


def default_control_config(scenario: Scenario, controller: str) -> ControlConfig:
    """The controller configuration for a scenario: the design defaults, geometry from the
    scenario's vehicle and IMU mount, and (for lqr) gains from the linearisation."""
    params = scenario.vehicle_params()
    imu = scenario.imu_params()
    cfg = ControlConfig(
        wheel_radius_m=params.wheel_radius_m,
        track_width_m=params.track_width_m,
        imu_mount_x_m=imu.mount_x_m,
        imu_mount_z_m=imu.mount_z_m,
    )
    if controller == "lqr":
        from etwrv.runners.lqr_design import lqr_gains

        k_p, k_y = lqr_gains(params)
        cfg = dataclasses.replace(cfg, lqr_posture_gains=k_p, lqr_yaw_gains=k_y)
    return cfg


def config_changes(cfg: ControlConfig) -> dict[str, Any]:
    """Only the settings that differ from ControlConfig's defaults (geometry, LQR gains)."""
    default = type(cfg)()
    return {
        f.name: (list(v) if isinstance(v := getattr(cfg, f.name), tuple) else v)
        for f in dataclasses.fields(cfg)
        if getattr(cfg, f.name) != getattr(default, f.name)
    }


def write_controller_config(scenario: Scenario, controller: str, out: Path) -> Path:
    """The in-process runner's configuration for this scenario (geometry, LQR gains), as JSON in
    ``out``, for the controller process's ``--config``; returns the file's path."""
    path = out / "controller_config.json"
    path.write_text(json.dumps(config_changes(default_control_config(scenario, controller)),
                               indent=1))
    return path

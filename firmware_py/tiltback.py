"""Tilt-back: keep balancing authority by capping the speed command before the limits.

A balancing vehicle pushes back when it nears its limits (the VESC Float package's
``RUNNING_TILTBACK``): here, when the posture torque the law needs stays above
``torque_fraction`` of the total (C_θ ≤ 2 x 50 N·m) for ``hold_s``, or the speed estimate
exceeds ``speed_fraction`` of the speed-command limit (the vehicle pushed beyond what the rider
can command, e.g. downhill), the speed command's magnitude is capped
at the present speed and the cap is lowered at ``cap_decel_m_s2``, so the rider is slowed
smoothly (the control step's reference shaping still limits the acceleration). After
``recover_after_s`` without either condition the cap rises at ``recover_m_s2`` back to the
limit. While the cap acts the application sets FAULT_RIDER_WARNING in CTRL_STATUS.

Pure and real-time safe: ``update`` and ``apply`` allocate nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from firmware_py.signals import Commands


@dataclass(frozen=True)
class TiltBackConfig:
    """Thresholds of the tilt-back (every field checked on construction)."""

    torque_fraction: float = 0.8
    hold_s: float = 0.2
    speed_fraction: float = 1.0  # of the speed-command limit: pushed beyond it (downhill)
    cap_decel_m_s2: float = 0.5
    recover_after_s: float = 1.0
    recover_m_s2: float = 0.25

    def __post_init__(self) -> None:
        checks = (
            ("torque_fraction", 0.0 < self.torque_fraction <= 1.0),
            ("hold_s", 0.0 <= self.hold_s < 10.0),
            ("speed_fraction", 0.0 < self.speed_fraction <= 2.0),
            ("cap_decel_m_s2", 0.0 < self.cap_decel_m_s2 < 100.0),
            ("recover_after_s", 0.0 <= self.recover_after_s < 100.0),
            ("recover_m_s2", 0.0 < self.recover_m_s2 < 100.0),
        )
        for name, ok in checks:
            if not (ok and math.isfinite(getattr(self, name))):
                raise ValueError(f"TiltBackConfig.{name}: invalid value {getattr(self, name)!r}")


class TiltBack:
    """The speed-command cap (see the module docstring)."""

    def __init__(self, config: TiltBackConfig, speed_limit_m_s: float,
                 torque_total_limit_nm: float) -> None:
        self.config = config
        self.speed_limit_m_s = speed_limit_m_s
        self._torque_threshold_nm = config.torque_fraction * torque_total_limit_nm
        self._speed_threshold_m_s = config.speed_fraction * speed_limit_m_s
        self.cap_m_s = speed_limit_m_s
        self.over_s = 0.0
        self.quiet_s = 0.0
        self.activations = 0

    @property
    def active(self) -> bool:
        """True while the cap is below the speed-command limit."""
        return self.cap_m_s < self.speed_limit_m_s

    def update(self, torque_pitch_nm: float, speed_m_s: float, dt_s: float) -> bool:
        """One cycle with the posture torque C_θ and the speed estimate; True while active."""
        c = self.config
        if abs(torque_pitch_nm) > self._torque_threshold_nm:
            self.over_s += dt_s
        else:
            self.over_s = 0.0
        speed = abs(speed_m_s) if math.isfinite(speed_m_s) else 0.0
        if self.over_s >= c.hold_s or speed > self._speed_threshold_m_s:
            if not self.active:
                self.activations += 1
            cap = self.cap_m_s if self.cap_m_s < speed else speed
            cap -= c.cap_decel_m_s2 * dt_s
            self.cap_m_s = cap if cap > 0.0 else 0.0
            self.quiet_s = 0.0
        else:
            self.quiet_s += dt_s
            if self.quiet_s >= c.recover_after_s and self.active:
                cap = self.cap_m_s + c.recover_m_s2 * dt_s
                lim = self.speed_limit_m_s
                self.cap_m_s = cap if cap < lim else lim
        return self.active

    def apply(self, cmd: Commands) -> None:
        """Clamp the speed command to ±cap in place."""
        cap = self.cap_m_s
        v = cmd.speed_cmd_m_s
        if v > cap:
            cmd.speed_cmd_m_s = cap
        elif v < -cap:
            cmd.speed_cmd_m_s = -cap

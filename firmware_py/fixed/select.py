"""Backend selection: ``make_control_step(config, controller, backend)``.

"float" is firmware_py.control.step.ControlStep, "fixed" the Q-format twin
firmware_py.fixed.step.FixedControlStep; both have the same interface.
"""

from __future__ import annotations

from firmware_py.control.config import ControlConfig
from firmware_py.control.step import ControlStep
from firmware_py.fixed.step import FixedControlStep

BACKENDS = ("float", "fixed")
AnyControlStep = ControlStep | FixedControlStep  # same interface, either backend


def make_control_step(
    config: ControlConfig | None = None, controller: str = "fwnn", backend: str = "float"
) -> AnyControlStep:
    """Build the control step of the named backend."""
    if backend == "float":
        return ControlStep(config, controller)
    if backend == "fixed":
        return FixedControlStep(config, controller)
    raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")

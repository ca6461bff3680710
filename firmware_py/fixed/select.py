"""Backend selection: ``make_control_step(config, controller, backend)``.

"float" is firmware_py.control.step.ControlStep, "fixed" the Q-format twin
firmware_py.fixed.step.FixedControlStep; both have the same interface.
"""

from __future__ import annotations

from enum import StrEnum

from firmware_py.control.config import ControlConfig
from firmware_py.control.step import ControlStep
from firmware_py.fixed.step import FixedControlStep


class Backend(StrEnum):
    """The control step's arithmetic: floats, or the Q-format integer twin."""

    FLOAT = "float"
    FIXED = "fixed"


BACKENDS: tuple[str, ...] = tuple(b.value for b in Backend)
AnyControlStep = ControlStep | FixedControlStep  # same interface, either backend


def make_control_step(
    config: ControlConfig | None = None, controller: str = "fwnn", backend: str = "float"
) -> AnyControlStep:
    """Build the control step of the named backend."""
    if backend == Backend.FLOAT:
        return ControlStep(config, controller)
    if backend == Backend.FIXED:
        return FixedControlStep(config, controller)
    raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")

"""Backend selection: ``make_control_step(config, controller, backend)`` and, for the
ride-through, ``make_predictor(config, period_s, backend)``.

"float" is firmware_py.control.step.ControlStep with firmware_py.predictor.SamplePredictor,
"fixed" their Q-format twins firmware_py.fixed.step.FixedControlStep and
firmware_py.fixed.predictor.FixedSamplePredictor; each pair has the same interface.
"""

from __future__ import annotations

from enum import StrEnum

from firmware_py.control.config import ControlConfig
from firmware_py.control.step import ControlStep
from firmware_py.fixed.predictor import FixedSamplePredictor
from firmware_py.fixed.step import FixedControlStep
from firmware_py.predictor import SamplePredictor


class Backend(StrEnum):
    """The control step's arithmetic: floats, or the Q-format integer twin."""

    FLOAT = "float"
    FIXED = "fixed"


BACKENDS: tuple[str, ...] = tuple(b.value for b in Backend)
AnyControlStep = ControlStep | FixedControlStep  # same interface, either backend
AnyPredictor = SamplePredictor | FixedSamplePredictor  # same interface, either backend


def make_control_step(
    config: ControlConfig | None = None, controller: str = "fwnn", backend: str = "float",
    sample_period_s: float | None = None,
) -> AnyControlStep:
    """Build the control step of the named backend (``sample_period_s``: the IMU's period, the
    tilt filter's pull of one sample; None: the cycle's dt, firmware_py.control.estimator)."""
    if backend == Backend.FLOAT:
        return ControlStep(config, controller, sample_period_s)
    if backend == Backend.FIXED:
        return FixedControlStep(config, controller, sample_period_s)
    raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")


def make_predictor(config: ControlConfig, period_s: float, backend: str = "float"
                   ) -> AnyPredictor:
    """Build the ride-through predictor of the named backend."""
    if backend == Backend.FLOAT:
        return SamplePredictor(config, period_s)
    if backend == Backend.FIXED:
        return FixedSamplePredictor(config, period_s)
    raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")

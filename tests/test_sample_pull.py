"""Each real IMU sample pulls the tilt filter as one sample, however long its cycle.

In real time the cycle starts on the sample, so late samples make the cycles irregular (0.5 to
3.4 ms apart with 3 ms of jitter, docs/safety.md). The accelerometer's tilt error (the
chassis's real acceleration) cancels over consecutive samples only when they are summed with
equal weights; weighted by the cycle's dt the sum no longer telescopes and leaves a slow pitch
error that the speed loop follows.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_py.app import AppConfig, ControllerApp
from firmware_py.control.config import ControlConfig
from firmware_py.control.estimator import StateEstimator
from firmware_py.fixed.estimator import FixedStateEstimator
from firmware_py.fixed.qmath import FRAC24, to_float, to_q
from firmware_py.fixed.select import BACKENDS
from firmware_py.signals import Measurements

G = 9.80665
PERIOD_S = 0.002


class _Estimator:
    """Either backend's estimator fed the IMU alone (wheels still), in floats."""

    def __init__(self, backend: str, sample_period_s: float | None) -> None:
        self.backend = backend
        self.float = StateEstimator(ControlConfig(), sample_period_s)
        self.fixed = FixedStateEstimator(ControlConfig(), sample_period_s)
        self.m = Measurements()

    def update(self, tilt_rad: float, dt_s: float) -> float:
        """One sample whose accelerometer reads a tilt of ``tilt_rad`` (gyro 0); the pitch."""
        ax, az = -G * math.sin(tilt_rad), G * math.cos(tilt_rad)
        if self.backend == "float":
            self.m.accel_x_m_s2, self.m.accel_z_m_s2 = ax, az
            self.float.update(self.m, dt_s)
            return self.float.pitch_rad
        self.fixed.update(0, 0, 0, to_q(ax, FRAC24), to_q(az, FRAC24), 0, 0,
                          to_q(dt_s, FRAC24))
        return to_float(self.fixed.pitch, FRAC24)


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_sample_pulls_the_same_on_a_short_and_a_long_cycle(backend: str) -> None:
    pulls = {}
    for period in (None, PERIOD_S):
        for dt in (0.0005, PERIOD_S, 0.0035):
            est = _Estimator(backend, period)
            est.update(0.0, PERIOD_S)  # initialised level
            pulls[period, dt] = est.update(0.05, dt)
    tau = ControlConfig().tilt_time_constant_s
    one = PERIOD_S / (tau + PERIOD_S) * 0.05
    for dt in (0.0005, PERIOD_S, 0.0035):
        assert pulls[PERIOD_S, dt] == pytest.approx(one, rel=1e-4)
    # Without the sample period the pull is the cycle's: a quarter, and 1.75 times.
    assert pulls[None, 0.0005] == pytest.approx(one * 0.25 * (tau + PERIOD_S) / (tau + 0.0005),
                                                rel=1e-3)
    assert pulls[None, 0.0035] == pytest.approx(one * 1.75 * (tau + PERIOD_S) / (tau + 0.0035),
                                                rel=1e-3)
    assert pulls[None, PERIOD_S] == pulls[PERIOD_S, PERIOD_S]  # periodic: the same to the bit


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_telescoping_tilt_error_cancels_on_irregular_cycles(backend: str) -> None:
    """The accelerometer's error e_n = c_n − c_(n−1) (a bounded c_n: what the wheels' speed
    change makes of it) on cycles 0.5-3.5 ms apart, the true pitch 0. Per sample, the estimate
    is k·Σ(1 − k)^(n−j)·e_j, which the bound 2·k·max|c| holds; per cycle's dt it is a random
    walk that leaves it."""
    rng = np.random.default_rng(7)
    n = 5000
    c = rng.uniform(-0.05, 0.05, n)  # 50 mrad, the standing no-fault θ_acc error's scale
    c[0] = 0.0
    err = np.diff(c, prepend=0.0)
    dts = rng.uniform(0.0005, 0.0035, n)
    tau = ControlConfig().tilt_time_constant_s
    k = PERIOD_S / (tau + PERIOD_S)
    bound = 2.0 * k * float(np.max(np.abs(c)))
    worst = {}
    for period in (PERIOD_S, None):
        est = _Estimator(backend, period)
        pitch = [est.update(float(e), float(dt)) for e, dt in zip(err, dts, strict=True)]
        worst[period] = max(abs(p) for p in pitch[1:])
    assert worst[PERIOD_S] <= bound + 1e-6  # Q8.24 rounding: 6e-8 rad a step at most
    assert worst[None] > 3.0 * bound


def test_the_backends_agree_on_the_pull_of_one_sample() -> None:
    for tilt, dt in ((0.05, 0.0005), (-0.2, 0.003), (0.01, PERIOD_S)):
        got = []
        for backend in BACKENDS:
            est = _Estimator(backend, PERIOD_S)
            est.update(0.0, PERIOD_S)
            got.append(est.update(tilt, dt))
        assert got[1] == pytest.approx(got[0], abs=2e-7)


@pytest.mark.parametrize("value", [0.0, -0.002, math.nan, math.inf, True])
def test_a_sample_period_that_is_no_period_is_refused(value: float) -> None:
    with pytest.raises(ValueError, match="sample_period_s must be finite and > 0"):
        StateEstimator(ControlConfig(), value)
    with pytest.raises(ValueError, match="sample_period_s must be finite and > 0"):
        FixedStateEstimator(ControlConfig(), value)


@pytest.mark.parametrize("backend", BACKENDS)
def test_the_firmware_pulls_once_per_sample_at_its_rate(backend: str) -> None:
    class Bus:
        def send(self, msg: object) -> None:
            pass

        def recv(self, timeout: float) -> None:
            return None

    app = ControllerApp(Bus(), AppConfig(rate_hz=250.0, backend=backend))  # type: ignore[arg-type]
    est = app.step.estimator
    if isinstance(est, StateEstimator):
        assert est.sample_period_s == 1.0 / 250.0
    else:
        tau = ControlConfig().tilt_time_constant_s
        assert est.sample_pull is not None
        assert to_float(est.sample_pull, FRAC24) == pytest.approx(0.004 / (tau + 0.004),
                                                                  abs=1e-7)

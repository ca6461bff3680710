"""IMU samples replaced unread (two complete in one period): each still pulls the tilt filter.

Under jitter of up to 3 ms, or a cycle late by up to two periods, two samples can complete
between two cycles; the newer one is the cycle's sample, and before this the older one's
accelerometer reading was lost to the tilt filter. Summed over consecutive samples, the
accelerometer's tilt error (the chassis's real acceleration) cancels; a dropped term leaves a
slow pitch error the speed loop follows (docs/safety.md, "Speed tracking under IMU loss").
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
from pathlib import Path

import numpy as np
import pytest

from firmware_py.control import estimator as float_estimator
from firmware_py.control.config import ControlConfig
from firmware_py.control.estimator import MAX_SUPERSEDED_PULL, StateEstimator
from firmware_py.fixed import estimator as fixed_estimator
from firmware_py.fixed.estimator import FixedStateEstimator
from firmware_py.fixed.qmath import FRAC24, to_float, to_q
from firmware_py.signals import Measurements, SupersededSamples

sys.path.insert(0, str(Path(__file__).resolve().parent))
from lockstep_rig import run_lockstep
from test_imu_protocol import Pair, sample

from etwrv.faults.matrix import case_scenario, load_matrix

G = 9.80665


def test_reader_keeps_the_samples_a_newer_one_replaced_before_a_cycle_read_them() -> None:
    p = Pair()
    p.feed(p.frames(sample(ax=1.0, az=G)))
    assert p.rx.superseded.n == 0
    p.feed(p.frames(sample(ax=2.0, az=9.0)))  # no cycle read the first one
    p.feed(p.frames(sample(ax=3.0, az=9.5)))
    sup = p.rx.superseded
    assert p.rx.sample_seq == 3 and sup.n == 2 and p.rx.superseded_samples == 2
    assert sup.accel_x_m_s2 == pytest.approx(1.5, abs=2e-3)  # the mean of the two replaced
    assert sup.accel_z_m_s2 == pytest.approx((G + 9.0) / 2, abs=2e-3)
    assert p.meas.accel_x_m_s2 == pytest.approx(3.0, abs=2e-3)  # the newest is the sample
    assert p.rx.errors_total == 0 and p.rx.timing_total == 0  # neither an error nor timing
    p.rx.mark_read()
    p.feed(p.frames(sample(ax=4.0)))
    assert p.rx.superseded.n == 0 and p.rx.superseded_samples == 2


def _one_update(backend: str, sup_n: int, sup_ax: float, ax: float) -> float:
    """Pitch after one update from a settled estimator (tilt 0), in rad."""
    c = ControlConfig()
    dt = 0.002
    if backend == "float":
        est = StateEstimator(c)
        m = Measurements()
        m.accel_z_m_s2 = G
        est.update(m, dt)
        m.accel_x_m_s2 = ax
        sup = SupersededSamples()
        sup.n, sup.accel_x_m_s2, sup.accel_z_m_s2 = sup_n, sup_ax, G
        est.update(m, dt, True, sup)
        return est.pitch_rad
    fixed = FixedStateEstimator(c)

    def q(v: float) -> int:
        return to_q(v, FRAC24)

    fixed.update(0, 0, 0, 0, q(G), 0, 0, q(dt))
    fixed.update(0, 0, 0, q(ax), q(G), 0, 0, q(dt), True, sup_n, q(sup_ax), q(G))
    return to_float(fixed.pitch, FRAC24)


@pytest.mark.parametrize("backend", ["float", "fixed"])
def test_each_superseded_sample_pulls_as_one_sample(backend: str) -> None:
    """The pull of one sample plus one superseded sample with the same reading is two pulls;
    two different readings pull by their sum; past MAX_SUPERSEDED_PULL only the newest."""
    single = _one_update(backend, 0, 0.0, -0.5)
    assert single > 0.0  # a forward specific force of −0.5 m/s² reads as a lean
    assert _one_update(backend, 1, -0.5, -0.5) == pytest.approx(2 * single, rel=2e-3)
    other = _one_update(backend, 0, 0.0, -1.0)
    assert _one_update(backend, 1, -1.0, -0.5) == pytest.approx(single + other, rel=2e-3)
    assert _one_update(backend, MAX_SUPERSEDED_PULL + 1, -0.5, -0.5) == single


def test_the_backends_agree_on_superseded_pulls() -> None:
    for n, sup_ax, ax in ((1, 0.3, -0.2), (2, -0.7, 0.4), (1, 2.0, 2.0)):
        assert _one_update("fixed", n, sup_ax, ax) == pytest.approx(
            _one_update("float", n, sup_ax, ax), abs=2e-6)


def _jitter_runs(pulls: bool, monkeypatch: pytest.MonkeyPatch) -> tuple[float, int]:
    """Standing, 3 ms of IMU jitter (the campaign's case), seeds 3-6: the mean speed RMS error
    from the onset (mm/s) and the samples superseded."""
    case = next(c for c in load_matrix() if c.name == "jitter-imu-3ms-standing")
    (spec,) = case.faults
    limit = MAX_SUPERSEDED_PULL if pulls else 0
    monkeypatch.setattr(float_estimator, "MAX_SUPERSEDED_PULL", limit)
    monkeypatch.setattr(fixed_estimator, "MAX_SUPERSEDED_PULL", limit)
    rms = []
    superseded = 0
    for seed in (3, 4, 5, 6):
        scenario = dataclasses.replace(case_scenario(case), seed=seed)
        fault = (f"{spec.kind}:target={spec.target},start_s={spec.start_s},"
                 f"duration_s={spec.duration_s},magnitude={spec.magnitude},seed={seed}")
        seen: list[int] = []

        def on_cycle(emu, ctrl, seen: list[int] = seen) -> None:  # type: ignore[no-untyped-def]
            seen.append(ctrl.hw.imu.superseded_samples)

        run = run_lockstep(faults=(fault,), duration_s=scenario.duration_s, scenario=scenario,
                           on_cycle=on_cycle)
        w = run.t_s >= case.onset_s
        rms.append(float(np.sqrt(np.mean(run.speed_m_s[w] ** 2))) * 1e3)
        superseded += seen[-1]
    return float(np.mean(rms)), superseded


def test_jitter_costs_less_speed_when_every_sample_pulls(monkeypatch: pytest.MonkeyPatch
                                                         ) -> None:
    """Measured on the lockstep rig: 6.06 mm/s without the superseded samples' pull, 5.56 with
    it (the 16-seed study of docs/safety.md: pooled 1.47x -> 1.22x of no fault)."""
    with_pull, superseded = _jitter_runs(True, monkeypatch)
    without, superseded_without = _jitter_runs(False, monkeypatch)
    assert superseded == superseded_without > 100  # the jitter does supersede samples
    assert math.isfinite(with_pull) and with_pull < 0.95 * without


@pytest.mark.skipif(os.environ.get("ETWRV_EXPECT_NATIVE") == "1",
                    reason="spies on StateEstimator.update, which a compiled class does not "
                           "allow; the rule is firmware_py/app.py's, never compiled")
def test_superseded_samples_pull_only_beside_both_encoders(monkeypatch: pytest.MonkeyPatch
                                                           ) -> None:
    """With the encoders lost the correction's acceleration is the model's, and the extra pull
    raised the held speed (tools/disturbance_wander.py, docs/safety.md): from the loss on, no
    cycle hands the estimator a superseded sample; before it, the jitter's do."""
    offered: list[tuple[float, int]] = []
    original = StateEstimator.update

    def spy(self: StateEstimator, m: Measurements, dt_s: float, accel_valid: bool = True,
            superseded: SupersededSamples | None = None) -> None:
        offered.append((clock[0], 0 if superseded is None else superseded.n))
        original(self, m, dt_s, accel_valid, superseded)

    clock = [0.0]

    def on_cycle(emu, ctrl) -> None:  # type: ignore[no-untyped-def]
        clock[0] = emu.sim.t_s

    monkeypatch.setattr(StateEstimator, "update", spy)
    run_lockstep(faults=("jitter:target=imu,start_s=0.5,duration_s=20,magnitude=3,seed=1",
                         "gap:target=encoders,start_s=3.0"), duration_s=5.0, on_cycle=on_cycle)
    before = [n for t, n in offered if 0.6 < t < 2.9]
    after = [n for t, n in offered if t > 3.1]
    assert sum(n > 0 for n in before) > 20 and after and not any(after)


@pytest.mark.skipif(os.environ.get("ETWRV_EXPECT_NATIVE") == "1",
                    reason="spies on StateEstimator.update, which a compiled class does not "
                           "allow; the rule is firmware_py/app.py's, never compiled")
def test_no_superseded_pull_when_the_agreement_check_drops_the_imu(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """A cycle whose IMU sample the wheel/IMU agreement check dropped is a predicted cycle: the
    samples it superseded are from the same stream and pull nothing either."""
    from firmware_py import agreement
    offered: list[tuple[float, int]] = []
    original = StateEstimator.update
    check = agreement.AgreementCheck.check
    clock = [0.0]

    def spy(self: StateEstimator, m: Measurements, dt_s: float, accel_valid: bool = True,
            superseded: SupersededSamples | None = None) -> None:
        offered.append((clock[0], 0 if superseded is None else superseded.n))
        original(self, m, dt_s, accel_valid, superseded)

    def dropping(self, m, imu_new, left_new, right_new, pitch_rad, clock_s):  # type: ignore[no-untyped-def]
        drop = check(self, m, imu_new, left_new, right_new, pitch_rad, clock_s)
        return drop | agreement.DROP_IMU if 1.5 < clock[0] < 2.0 else drop

    def on_cycle(emu, ctrl) -> None:  # type: ignore[no-untyped-def]
        clock[0] = emu.sim.t_s

    monkeypatch.setattr(StateEstimator, "update", spy)
    monkeypatch.setattr(agreement.AgreementCheck, "check", dropping)
    run_lockstep(faults=("jitter:target=imu,start_s=0.5,duration_s=20,magnitude=3,seed=1",),
                 duration_s=2.5, on_cycle=on_cycle)
    before = [n for t, n in offered if 0.6 < t < 1.45]
    during = [n for t, n in offered if 1.55 < t < 1.95]
    assert sum(n > 0 for n in before) > 10 and during and not any(during)

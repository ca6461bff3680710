"""The wheel/IMU agreement check (issue 16 item 5): a combination that ±50 N·m cannot produce
in one period is a missing sample, counted by name; normal fig3/fig4 runs never trip it."""

from __future__ import annotations

import math

import pytest
from lockstep_rig import run_lockstep

from firmware_py.agreement import (
    DROP_IMU,
    DROP_LEFT,
    DROP_RIGHT,
    AgreementCheck,
    max_axle_accel_m_s2,
)
from firmware_py.control.config import ControlConfig
from firmware_py.predictor import SamplePredictor
from firmware_py.signals import Measurements

PERIOD_S = 0.002
R = 0.2
D = 0.5


def _check() -> AgreementCheck:
    return AgreementCheck(R, D, max_accel_m_s2=30.0, noise_rad_s=0.3)


def _meas(v: float, pitch_rate: float, yaw_rate: float = 0.0) -> Measurements:
    """A kinematically consistent sample at speed v (no slip, upright)."""
    m = Measurements()
    m.gyro_y_rad_s = pitch_rate
    m.gyro_z_rad_s = -yaw_rate  # upright: r = −gyro_z (turning right positive)
    m.left_rel_rate_rad_s = (v + yaw_rate * D / 2) / R - pitch_rate
    m.right_rel_rate_rad_s = (v - yaw_rate * D / 2) / R - pitch_rate
    return m


def test_the_bound_is_what_the_torque_can_do_in_a_period() -> None:
    p = SamplePredictor(ControlConfig(), PERIOD_S)
    a_max = max_axle_accel_m_s2(p.a23, p.b2, 100.0, math.radians(30.0))
    assert a_max == pytest.approx(abs(p.b2) * 100.0 + abs(p.a23) * 0.5)
    assert 25.0 < a_max < 40.0  # ≈ 31 m/s² on the default config
    per_period = p.agreement.max_rate_change_rad_s2 * PERIOD_S
    assert per_period == pytest.approx(a_max * PERIOD_S / ControlConfig().wheel_radius_m)


def test_consistent_motion_at_the_limit_passes_and_the_counters_stay_zero() -> None:
    c = _check()
    v, w, yaw = 0.5, 0.0, 0.0
    for k in range(200):  # 29 m/s² (just under 30), pitch and yaw rates changing fast
        v += 29.0 * PERIOD_S
        w = 2.0 * math.sin(0.1 * k)
        yaw = 1.0 * math.cos(0.07 * k)
        assert c.check(_meas(v, w, yaw), True, True, True, 0.0, k * PERIOD_S) == 0
    assert c.total == 0


def test_one_wheel_spike_drops_that_wheel_and_both_point_at_the_imu() -> None:
    c = _check()
    assert c.check(_meas(1.0, 0.1), True, True, True, 0.0, 0.0) == 0
    spiked = _meas(1.0, 0.1)
    spiked.left_rel_rate_rad_s += 1.0  # 1 rad/s in one period: 0.2 m/s in 2 ms = 100 m/s²
    assert c.check(spiked, True, True, True, 0.0, PERIOD_S) == DROP_LEFT and c.left == 1
    spiked = _meas(1.0, 0.1)
    spiked.right_rel_rate_rad_s -= 1.0
    assert c.check(spiked, True, True, True, 0.0, 2 * PERIOD_S) == DROP_RIGHT
    gyro = _meas(1.0, 0.1)
    gyro.gyro_y_rad_s += 2.0  # the common term of both wheels' equations (bound 1.2 rad/s here)
    assert c.check(gyro, True, True, True, 0.0, 3 * PERIOD_S) == DROP_IMU and c.imu == 1
    assert c.check(_meas(1.0, 0.1), True, True, True, 0.0, 4 * PERIOD_S) == 0
    assert c.counts() == {"agreement_left": 1, "agreement_right": 1, "agreement_imu": 1}


def test_a_lasting_offset_is_resynchronised_not_dropped_for_ever() -> None:
    c = AgreementCheck(R, D, max_accel_m_s2=30.0, noise_rad_s=0.3, resync_after=5)
    c.check(_meas(1.0, 0.0), True, True, True, 0.0, 0.0)
    drops = []
    for k in range(1, 10):
        m = _meas(1.0, 0.0)
        m.left_rel_rate_rad_s += 2.0
        drops.append(c.check(m, True, True, True, 0.0, k * PERIOD_S))
    assert drops[:5] == [DROP_LEFT] * 5 and drops[5:] == [0] * 4


def test_nothing_is_judged_without_all_three() -> None:
    c = _check()
    c.check(_meas(1.0, 0.0), True, True, True, 0.0, 0.0)
    m = _meas(1.0, 0.0)
    m.left_rel_rate_rad_s += 5.0
    assert c.check(m, True, True, False, 0.0, PERIOD_S) == 0 and c.total == 0


@pytest.mark.parametrize("scenario", ["fig3", "fig4"])
def test_normal_runs_never_trip_it(scenario: str) -> None:
    run = run_lockstep(scenario_name=scenario, duration_s=16.0)
    a = run.ctrl.predictor.agreement
    assert a.counts() == {"agreement_left": 0, "agreement_right": 0, "agreement_imu": 0}
    assert 0.05 < a.max_ratio < 0.8  # it was judged, with margin (measured 0.63)
    assert run.ctrl.predicted_cycles == 0


def test_one_spike_within_the_per_wheel_check_trips_it_and_is_ridden_through() -> None:
    # At 0.8 m/s the left wheel turns at ≈ 4 rad/s relative to the chassis; one estimate of
    # 0.5 turns/s (3.1 rad/s) is within the per-wheel rate-of-change check (3 rad/s per period)
    # but not what the torque can do: the agreement check drops it.
    base = run_lockstep(duration_s=4.0)
    run = run_lockstep(faults=("spike:target=encoder_left,start_s=3.0,magnitude=1,value=0.5",),
                       duration_s=4.0)
    stats = run.ctrl.stats()["implausible"]
    assert stats["agreement_left"] == 1 and stats["left_implausible"] == 0
    assert stats["agreement_right"] == 0 and stats["agreement_imu"] == 0
    assert run.states_seen() == {"RUNNING"}
    assert run.max_abs_pitch_deg <= base.max_abs_pitch_deg + 1.0

"""Ride-through, bus level: fig3 riding, both apps in lockstep with the emulator's fault injector
(tests/lockstep_rig.py), one cycle per SIM_SYNC. The issue-16 bars for timing faults: no torque
cut, max |pitch| within 1° of the same run without the fault, every torque finite and within
±50 N·m; a long IMU gap ends in DEGRADED, still balancing."""

from __future__ import annotations

import numpy as np
import pytest
from lockstep_rig import RunResult, run_lockstep

from firmware_py.control.config import ControlConfig
from firmware_py.fixed.predictor import FixedSamplePredictor
from firmware_py.predictor import SamplePredictor
from firmware_py.safety import LifeState, SafetyConfig
from firmware_py.signals import FAULT_ENCODER_TIMEOUT, FAULT_IMU_TIMEOUT, Measurements

DURATION_S = 2.6
START_S = 1.5  # riding, accelerating towards 0.8 m/s


@pytest.fixture(scope="module")
def baseline() -> RunResult:
    return run_lockstep(duration_s=DURATION_S)


def _check_balanced(run: RunResult, baseline: RunResult) -> None:
    assert np.all(np.isfinite(run.torque_nm)) and np.max(np.abs(run.torque_nm)) <= 50.0
    assert run.max_abs_pitch_deg <= baseline.max_abs_pitch_deg + 1.0
    assert abs(run.speed_m_s[-1] - baseline.speed_m_s[-1]) < 0.1


@pytest.mark.parametrize("fault", [
    f"gap:target=imu,start_s={START_S},duration_s=0.1",
    f"gap:target=encoders,start_s={START_S},duration_s=0.1",
    f"gap:target=sensors,start_s={START_S},duration_s=0.1",
    f"gap:target=imu,start_s={START_S},duration_s=0.2",
    "loss:target=imu,start_s=0.5,duration_s=2.0,magnitude=20,per=sample,seed=4",
    f"corrupt:target=imu,start_s={START_S},magnitude=10",
    "jitter:target=sensors,start_s=1.0,duration_s=1.0,magnitude=3,seed=2",
    "reorder:target=imu,start_s=1.0,duration_s=1.0,magnitude=3,seed=5",
    "duplicate:target=all,start_s=1.0,duration_s=1.0",
    f"freeze:target=imu,start_s={START_S},duration_s=0.05",
])
def test_timing_faults_are_ridden_through(fault: str, baseline: RunResult) -> None:
    run = run_lockstep(faults=(fault,), duration_s=DURATION_S)
    assert run.states_seen() == {"RUNNING"}, fault  # no torque cut, no degradation
    assert run.ctrl.safety.fault == 0
    _check_balanced(run, baseline)


def test_prediction_is_counted_and_timing_apart_from_errors(baseline: RunResult) -> None:
    run = run_lockstep(faults=(f"gap:target=imu,start_s={START_S},duration_s=0.1",
                               "duplicate:target=imu,start_s=1.0,duration_s=0.2"),
                       duration_s=DURATION_S)
    assert run.ctrl.predicted_cycles >= 50
    assert run.ctrl.imu.duplicate > 0 and run.ctrl.imu.errors_total == 0


def test_fixed_backend_rides_through_the_same_gap(baseline: RunResult) -> None:
    run = run_lockstep(faults=(f"gap:target=sensors,start_s={START_S},duration_s=0.1",),
                       duration_s=DURATION_S, backend="fixed")
    assert run.states_seen() == {"RUNNING"}
    _check_balanced(run, baseline)


def test_imu_gap_beyond_its_interval_is_degraded_and_still_balanced() -> None:
    run = run_lockstep(faults=(f"gap:target=imu,start_s={START_S},duration_s=0.5",),
                       duration_s=3.0)
    assert run.states_seen() == {"RUNNING", "DEGRADED"}
    assert run.ctrl.safety.state == LifeState.DEGRADED
    assert run.max_abs_pitch_deg < 15.0  # upright (fall limit 30°)
    assert np.all(np.isfinite(run.torque_nm)) and np.max(np.abs(run.torque_nm)) <= 50.0


@pytest.mark.parametrize(("fault", "counter"), [
    (f"spike:target=encoder_left,start_s={START_S},magnitude=1", "left_implausible"),
    (f"spike:target=encoders,start_s={START_S},magnitude=10", "right_implausible"),
    (f"spoof:target=heartbeat_left,start_s={START_S},magnitude=1", "left_hb_implausible"),
    (f"nan:target=encoder_left,start_s={START_S},magnitude=3", "left_rx_nonfinite"),
])
def test_implausible_inputs_are_missing_samples_counted_by_name(
        fault: str, counter: str, baseline: RunResult) -> None:
    run = run_lockstep(faults=(fault,), duration_s=DURATION_S)
    assert run.states_seen() == {"RUNNING"}, fault
    assert run.ctrl.stats()["implausible"][counter] >= 1
    _check_balanced(run, baseline)


def test_a_drive_in_error_is_torque_off_within_a_heartbeat_period() -> None:
    run = run_lockstep(faults=(f"drive_error:target=axis_left,start_s={START_S}",),
                       duration_s=2.0)
    assert run.ctrl.safety.state == LifeState.FAULT
    fault_t = run.t_s[np.argmax(run.state == LifeState.FAULT)]
    assert START_S <= fault_t <= START_S + 0.1 + 0.004  # the next heartbeat, then the cycle
    after = run.t_s > fault_t
    assert np.all(run.torque_nm[after] == 0.0)


def _stopped_upright(run: RunResult, t_s: float, until_s: float) -> None:
    """Stopped and upright from t_s until torque off (IDLE: then the chassis tips onto its
    stop, as a vehicle does whose rider has stepped off)."""
    during = (run.t_s >= t_s) & (run.t_s < until_s)
    assert np.all(np.abs(run.pitch_rad[during]) < np.radians(12.0))
    assert np.all(np.abs(run.speed_m_s[during]) < 0.1)


def test_imu_lost_for_good_riding_stops_holds_upright_then_idle_after_the_hold() -> None:
    # fig3 at 0.8 m/s, IMU gone for good at 3 s: DEGRADED on encoders + torque + model
    # (wheel-rate Kalman filter, disturbance learnt while the IMU was there).
    hold_s = 5.0
    run = run_lockstep(faults=("gap:target=imu,start_s=3.0",), duration_s=14.0,
                       safety=SafetyConfig(degraded_hold_s=hold_s))
    assert run.speed_m_s[np.searchsorted(run.t_s, 3.0)] > 0.7  # it was riding
    degraded = run.t_s[np.argmax(run.state == LifeState.DEGRADED)]
    assert 3.19 <= degraded <= 3.21  # the 0.2 s interval
    safe = run.t_s[np.argmax(run.state == LifeState.SAFE)]
    assert run.ctrl.safety.state == LifeState.SAFE and run.ctrl.safety.cause == FAULT_IMU_TIMEOUT
    stop_t = safe - hold_s  # standstill detected here, then held for hold_s
    assert stop_t <= 7.0  # stopped within 4 s of the loss
    _stopped_upright(run, stop_t, safe)
    moving = (run.t_s >= 3.0) & (run.t_s < stop_t)
    assert np.sum(run.speed_m_s[moving]) * 0.002 < 3.0  # the distance to standstill, m
    assert np.max(np.abs(run.torque_nm)) <= 50.0


def test_imu_lost_then_the_rider_disables_at_standstill_is_idle() -> None:
    run = run_lockstep(faults=("gap:target=imu,start_s=3.0",), duration_s=10.0,
                       rider_disable_at_s=8.0)
    safe = run.t_s[np.argmax(run.state == LifeState.SAFE)]
    assert run.ctrl.safety.state == LifeState.SAFE and 8.0 <= safe <= 8.4
    _stopped_upright(run, 7.0, safe)


@pytest.mark.parametrize("imu_delay_ms", [0, 4])
def test_encoders_lost_for_good_riding_stops_and_holds_within_the_creep_bound(
        imu_delay_ms: int) -> None:
    # fig3 at 0.8 m/s, encoders gone for good at 3 s: DEGRADED on IMU + torque + model. The
    # speed is then predicted; the friction the model learnt at 0.8 m/s makes it creep at
    # f_v·v/m11 = 1.5·0.8/171.5 = 0.007 m/s² (docs/safety.md), so the true speed while held is
    # bounded by the standstill threshold plus that creep over the ramp and the hold:
    # 0.05 + 0.007·(0.8 + 1.6 + 5) ≈ 0.10 m/s. The hold is cut to 5.1 s at 0.8 m/s, then SAFE.
    # The same with every IMU sample 4 ms late from the start (a constant transport delay):
    # the disturbance learnt from carried samples (before, it was never learnt and the true
    # speed reached 0.51 m/s while held).
    faults: tuple[str, ...] = ("gap:target=encoders,start_s=3.0",)
    if imu_delay_ms:
        faults += (f"delay:target=imu,start_s=0.5,duration_s=20,magnitude={imu_delay_ms}",)
    run = run_lockstep(faults=faults, duration_s=13.0)
    assert run.speed_m_s[np.searchsorted(run.t_s, 3.0)] > 0.7  # it was riding
    degraded = run.t_s[np.argmax(run.state == LifeState.DEGRADED)]
    assert 3.19 <= degraded <= 3.21
    assert run.ctrl.safety.state == LifeState.SAFE
    assert run.ctrl.safety.cause == FAULT_ENCODER_TIMEOUT
    safe = run.t_s[np.argmax(run.state == LifeState.SAFE)]
    assert 5.0 <= run.ctrl.safety.hold_s <= 5.5  # 0.06 m/s / (0.0146 1/s · 0.8 m/s)
    stop_t = safe - run.ctrl.safety.hold_s
    assert stop_t <= 7.0  # stopped within 4 s of the loss
    _stopped_upright(run, stop_t, safe)
    held = (run.t_s >= stop_t) & (run.t_s < safe)
    assert np.max(np.abs(run.speed_m_s[held])) <= 0.10
    assert np.max(np.abs(run.torque_nm)) <= 50.0


def _learnt_speed_disturbance(backend: str, faults: tuple[str, ...]) -> tuple[float, float]:
    """fig3 riding at 0.8 m/s: the predictor's d_v at 3.0 s (where the encoder cases lose the
    encoders) and its standard deviation over 1.5-3.0 s."""
    seen: list[float] = []

    def observe(emu, ctrl) -> None:  # type: ignore[no-untyped-def]
        if emu.sim.t_s >= 1.5:
            seen.append(float(ctrl.predictor.dist_speed_m_s2))

    run_lockstep(faults=faults, duration_s=3.0, backend=backend, on_cycle=observe)
    return seen[-1], float(np.std(seen))


IMU_TIMING_FAULTS = {
    "3 ms jitter": "jitter:target=imu,start_s=0.5,duration_s=20,magnitude=3,seed={seed}",
    "20 % of samples lost": "loss:target=imu,start_s=0.5,duration_s=20,magnitude=20,"
                            "per=sample,seed={seed}",
    "5 % of frames lost": "loss:target=imu,start_s=0.5,duration_s=20,magnitude=5,seed={seed}",
}


@pytest.mark.parametrize("backend", ["float", "fixed"])
@pytest.mark.parametrize("timing", list(IMU_TIMING_FAULTS))
def test_gaps_and_jitter_do_not_make_the_learnt_disturbance_wander(backend: str,
                                                                   timing: str) -> None:
    """The disturbance frozen when the encoders are lost is what the held speed creeps by
    (docs/safety.md, "Timing with the encoders lost"). Learnt only from two real samples in a
    row, each gap left the differentiated speed's noise uncancelled: with these faults d_v's
    std over 1.5-3 s was 0.033-0.083 m/s² (on time 0.012) and its value at 3 s 0.08-0.54
    (on time 0.34) over seeds 1-6 (docs/data/disturbance-wander-2026-12-25.txt). Learnt
    across the gaps (firmware_py/predictor.py), it stays with the on-time one."""
    on_time, on_time_std = _learnt_speed_disturbance(backend, ())
    for seed in (1, 2):
        d_v, std = _learnt_speed_disturbance(
            backend, (IMU_TIMING_FAULTS[timing].format(seed=seed),))
        assert std <= 0.03 and on_time_std <= 0.015, (seed, std, on_time_std)
        assert abs(d_v - on_time) <= 0.08, (seed, d_v, on_time)


def test_rider_disable_while_riding_ramps_down_then_torque_off_at_standstill() -> None:
    run = run_lockstep(duration_s=7.0, rider_disable_at_s=3.0)
    assert run.speed_m_s[np.searchsorted(run.t_s, 3.0)] > 0.7  # riding at 0.8 m/s
    stopping = run.t_s[np.argmax(run.state == LifeState.STOPPING)]
    safe = run.t_s[np.argmax(run.state == LifeState.SAFE)]
    assert 3.0 <= stopping <= 3.05 and safe > stopping + 0.8 / 0.5  # the ramp first
    assert run.ctrl.safety.state == LifeState.SAFE and run.ctrl.safety.cause == 0
    i = np.searchsorted(run.t_s, safe)
    assert abs(run.speed_m_s[i]) < 0.05  # torque off only at standstill (plant truth)
    assert np.all(run.torque_nm[run.t_s > safe] == 0.0)
    assert np.max(np.abs(np.degrees(run.pitch_rad[:i]))) < 12.0


@pytest.mark.parametrize("backend", ["float", "fixed"])
def test_which_cycles_learn_the_disturbance(backend: str) -> None:
    """d_ω from each real IMU sample, d_v from each cycle with both sensors real, each against
    the prediction from the last real measurement: across a gap of predicted cycles at once,
    not after a chain longer than ``max_learn_span_cycles`` (which then stays bounded), and
    not after a wheel-rate Kalman correction."""
    period_s = 0.002
    cfg = ControlConfig()
    p = (SamplePredictor if backend == "float" else FixedSamplePredictor)(cfg, period_s)
    p.start(0.0, 0.0, 0.0)

    def cycle(imu: bool, enc: bool, lost: bool = False) -> tuple[bool, bool]:
        m = Measurements()
        m.accel_z_m_s2 = 9.80665
        p.fill(m, imu, enc, enc, period_s, lost, 0.0)
        p.learn(0.0, 0.0, m.gyro_y_rad_s, 0.0, imu, enc, period_s)
        return p.learnt_rate, p.learnt_speed

    assert cycle(True, True) == (False, False)  # the first real one anchors both chains
    assert cycle(True, True) == (True, True)
    for _ in range(3):
        assert cycle(False, True) == (False, False)  # IMU missing: predicted
    assert cycle(True, True) == (True, True)  # learnt across the 3-cycle gap
    limit = p.max_learn_span_cycles
    for _ in range(limit + 50):
        assert cycle(True, False) == (True, False)  # encoders missing: d_ω only
    assert p._speed_span == limit + 1  # bounded, not counting on
    assert cycle(True, True) == (True, False)  # past the limit: a new chain for d_v
    assert cycle(True, True) == (True, True)
    assert cycle(False, True, lost=True) == (False, False)  # the Kalman filter corrects
    assert cycle(True, True) == (False, False)  # so no chain to learn from
    assert cycle(True, True) == (True, True)

"""The ride-through predictor's Q-format twin (firmware_py/fixed/predictor.py) tracks the float
predictor, and the fixed backend rides through at bus level as the float one does.

Step by step: both predictors are driven with one generated stream (a smooth ride: pitch,
speed and yaw consistent with the wheels, a varying torque) whose schedule runs every path of
``fill``: all sensors present (the disturbance learnt), the IMU missing within its interval,
the IMU lost (the Kalman correction), both encoders missing, one wheel missing (each side),
both sensors missing, late IMU samples carried forward (4 and 1 periods old), and one wheel
spike that the agreement check drops. ``learn`` gets the same arguments in both (what a step
would return: the truth while the IMU is there, the float twin's synthesized gyro integrated
while it is not). On every cycle each synthesized slot and each state value must agree within
a bound derived from the Q formats (``_Bound``): first-order error propagation through the
predictor's own recursion, where

* every Q8.24 rounding (a conversion, a product, the halving of a sum) is at most ½ LSB
  (L = 2⁻²⁴, 6.0·10⁻⁸), a Q16.16 one ½·2⁻¹⁶ (torques), a truncating division 1 LSB;
* a constant's quantisation is ½ LSB times its operand;
* dt = 2 ms is not a Q8.24 number: it is off by E_DT = 0.43 LSB (2.6·10⁻⁸ s), so a term
  x·dt is off by |x|·E_DT (the largest single term on a predicted cycle);
* qmath's sin/cos are within SIN_ERROR_BOUND (6·10⁻⁶) of the true values;
* errors propagate by the recursion (a gap of n cycles sums n local errors through the
  model's growth, 1 + dt·√A43 per cycle, 1/τ_sync = 50 amplifies a pitch error in the
  synthesized gyro), and the disturbance's low-pass contracts its own error by
  τ_d/(τ_d + dt) per update.

The measured worst ratio of difference to bound is printed per path (``-s``) and stated in
docs/fixed_point.md. Bus level (tests/lockstep_rig.py, fig3 riding): an IMU gap of 100 ms,
20 % IMU loss and the IMU lost for good while riding, fixed backend against float: the same
states at the same times, no torque cut (until the lost-IMU hold ends), max |pitch| within
PITCH_MARGIN_DEG of the float run. Allocation: the twin creates no objects of ours per cycle
(the fixed control step's probe, tests/test_allocation.py, traced over fewer cycles: each
integer operation makes a temporary int, freed within the cycle).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from lockstep_rig import RunResult, run_lockstep

import firmware_py.app as app_module
from etwrv.bench.alloc import STATE_NOISE_BLOCKS, net_blocks, process_blocks
from firmware_py.control.config import ControlConfig
from firmware_py.fixed.agreement import FixedAgreementCheck
from firmware_py.fixed.predictor import FixedSamplePredictor
from firmware_py.fixed.qmath import SIN_ERROR_BOUND
from firmware_py.fixed.select import make_predictor
from firmware_py.fixed.step import FixedControlStep
from firmware_py.predictor import G_STANDARD, SamplePredictor
from firmware_py.safety import LifeState, SafetyConfig
from firmware_py.signals import (
    FAULT_NONFINITE_INPUT,
    MEASUREMENT_FIELDS,
    Commands,
    Measurements,
    TorqueOutput,
)

P = 0.002
L = 2.0 ** -24  # Q8.24 LSB
L16 = 2.0 ** -16  # Q16.16 LSB
E_DT = abs(math.floor(P / L + 0.5) * L - P)  # dt's own quantisation, s
T = SIN_ERROR_BOUND
CFG = ControlConfig()
R = CFG.wheel_radius_m
D = CFG.track_width_m

# (cycles, imu present, left present, right present, imu lost, IMU age in periods, label)
SCHEDULE: tuple[tuple[int, bool, bool, bool, bool, int, str], ...] = (
    (400, True, True, True, False, 0, "all present"),
    (50, False, True, True, False, 0, "imu missing"),
    (100, True, True, True, False, 0, "all present"),
    (100, False, True, True, False, 0, "imu missing"),
    (150, False, True, True, True, 0, "imu lost (Kalman)"),
    (100, True, True, True, False, 0, "all present"),
    (50, True, False, False, False, 0, "encoders missing"),
    (50, True, False, True, False, 0, "left missing"),
    (50, True, True, False, False, 0, "right missing"),
    (100, True, True, True, False, 0, "all present"),
    (50, False, False, False, False, 0, "both missing"),
    (100, True, True, True, False, 0, "all present"),
    (100, True, True, True, False, 4, "late imu"),
    (60, True, True, True, False, 1, "late imu"),
    (100, True, True, True, False, 0, "all present"),
)
SPIKE_CYCLE = 1500  # in the last "all present" segment: one left wheel reading +2 rad/s


def _truth(i: int) -> tuple[float, float, float, float, float, float]:
    """(pitch, pitch rate, speed, axle acceleration, yaw rate, torque) of the generated ride."""
    t = i * P
    pitch = 0.03 * math.sin(3.0 * t) + 0.01
    rate = 0.09 * math.cos(3.0 * t)
    speed = 0.6 + 0.3 * math.sin(0.8 * t)
    accel = 0.24 * math.cos(0.8 * t)
    yaw_rate = 0.3 * math.sin(0.5 * t)
    torque = 30.0 * math.sin(2.0 * t) + 5.0
    return pitch, rate, speed, accel, yaw_rate, torque


def _measure(i: int, m: Measurements) -> None:
    """The sensors of the generated ride (kinematically consistent, no slip)."""
    pitch, rate, speed, accel, yaw, _ = _truth(i)
    s, c = math.sin(pitch), math.cos(pitch)
    m.gyro_x_rad_s = -yaw * s
    m.gyro_y_rad_s = rate
    m.gyro_z_rad_s = -yaw * c
    m.accel_x_m_s2 = accel * c - G_STANDARD * s
    m.accel_y_m_s2 = 0.0
    m.accel_z_m_s2 = accel * s + G_STANDARD * c
    m.left_rel_rate_rad_s = (speed + yaw * D / 2) / R - rate
    m.right_rel_rate_rad_s = (speed - yaw * D / 2) / R - rate
    m.left_rel_angle_rad = 3.0 * i * P
    m.right_rel_angle_rad = 2.9 * i * P
    if i == SPIKE_CYCLE:
        m.left_rel_rate_rad_s += 2.0


@dataclass
class _Bound:
    """First-order bounds on |fixed − float| of the twin's state and of this cycle's slots,
    propagated along the float predictor's recursion (module docstring)."""

    th: float = L / 2
    w: float = L / 2
    v: float = L / 2
    dw: float = 0.0
    dv: float = 0.0
    est: float = L / 2
    u: float = 0.0
    hd: float = 0.0
    slots: dict[str, float] = field(default_factory=dict)
    pred: tuple[float, float, float] = (0.0, 0.0, 0.0)  # (θ⁻, ω⁻, v⁻) after this fill
    pred_nod: tuple[float, float] = (0.0, 0.0)  # (ω⁻, v⁻) less the disturbances' part

    def fill(self, p: SamplePredictor, m: Measurements, imu: bool, left: bool, right: bool,
             lost: bool, age_n: int, history: list[tuple[float, float]]) -> None:
        """Bounds for one ``fill`` of the float twin ``p`` (its state before the fill) on the
        input sample ``m`` (unchanged), on the path the float twin took."""
        sl: dict[str, float] = {}
        th, w, v, u = p.pitch_rad, p.pitch_rate_rad_s, p.speed_m_s, p.torque_nm
        acc_w = p.a43 * th + p.b4 * u + p.dist_pitch_rad_s2
        acc_v = p.a23 * th + p.b2 * u + p.dist_speed_m_s2
        # Two products rounded, two constants quantised, the state's and the torque's errors.
        e_aw = abs(p.a43) * self.th + abs(p.b4) * self.u + (abs(th) + abs(u) + 2.0) * L / 2
        e_av = abs(p.a23) * self.th + abs(p.b2) * self.u + (abs(th) + abs(u) + 2.0) * L / 2
        w_p = w + P * acc_w
        v_p = v + P * acc_v
        e_wp_nod = self.w + abs(acc_w) * E_DT + P * e_aw + L / 2
        e_vp_nod = self.v + abs(acc_v) * E_DT + P * e_av + L / 2
        e_wp = e_wp_nod + P * self.dw
        e_vp = e_vp_nod + P * self.dv
        e_tp = self.th + abs(w_p) * E_DT + P * e_wp + L / 2
        th_p = th + P * w_p
        e_gy = L / 2  # the measured gyro, converted
        if imu and age_n:
            e_r, e_dp, rate, dp = L / 2, 0.0, m.gyro_y_rad_s, 0.0
            for th_k, u_k in history[-age_n:]:
                acc = p.a43 * th_k + p.b4 * u_k + p.dist_pitch_rad_s2
                e_acc = (abs(p.a43) + abs(th_k) + abs(u_k) + 2.0) * L / 2 \
                    + abs(p.b4) * L16 / 2 + self.dw
                rate += P * acc
                e_r += abs(acc) * E_DT + P * e_acc + L / 2
                dp += P * rate
                e_dp += abs(rate) * E_DT + P * e_r + L / 2
            e_gy = e_r
            ax, az = abs(m.accel_x_m_s2), abs(m.accel_z_m_s2)
            sl["gyro_y_rad_s"] = e_r
            sl["accel_x_m_s2"] = sl["accel_z_m_s2"] = (ax + az) * (T + e_dp + L) + 2.0 * L
        enc = left and right
        if not imu:
            if enc and lost:
                k = p.gain
                y = 0.5 * (m.left_rel_rate_rad_s + m.right_rel_rate_rad_s)
                nu = y - (v_p / R - w_p)
                e_nu = L + e_vp / R + abs(v_p) * L / 2 + L / 2 + e_wp
                e_tp += abs(k[0]) * e_nu + (abs(nu) + 1.0) * L / 2
                e_wp += abs(k[1]) * e_nu + (abs(nu) + 1.0) * L / 2
                e_vp += abs(k[2]) * e_nu + (abs(nu) + 1.0) * L / 2
                th_p += k[0] * nu
                w_p += k[1] * nu
                v_p += k[2] * nu
            est = p._est_pitch
            pull = th_p - est - w_p * P
            rate = w_p + pull / p.sync_time_constant_s
            inv_tau = 1.0 / p.sync_time_constant_s
            e_rate = e_wp + inv_tau * (e_tp + self.est + abs(w_p) * E_DT + P * e_wp + L) \
                + (abs(pull) + 1.0) * L / 2
            e_ps = self.est + abs(rate) * E_DT + P * e_rate + L / 2
            pitch_s = est + rate * P
            s, co = abs(math.sin(pitch_s)), abs(math.cos(pitch_s))
            hz, hx = abs(CFG.imu_mount_z_m), abs(CFG.imu_mount_x_m)
            e_sq = 2.0 * abs(rate) * e_rate + L / 2
            common = (abs(acc_v) + G_STANDARD) * (T + e_ps) + (abs(acc_w) + rate * rate + 1.0) * L \
                + 3.0 * L
            sl["gyro_y_rad_s"] = e_gy = e_rate
            sl["accel_x_m_s2"] = co * e_av + hz * e_aw + hx * e_sq + common
            sl["accel_z_m_s2"] = s * e_av + hz * e_sq + hx * e_aw + common
            if enc:
                diff = m.left_rel_rate_rad_s - m.right_rel_rate_rad_s
                yaw = R * diff / D
                e_yo = (R / D) * L + (abs(diff) + 1.0) * L / 2
                sl["gyro_x_rad_s"] = 0.0
                sl["gyro_z_rad_s"] = e_yo / co + abs(yaw) * (T + e_ps) / (co * co) + L
            else:
                sl["gyro_x_rad_s"] = sl["gyro_z_rad_s"] = L / 2
        if not enc:
            e_m = e_vp / R + (abs(v_p) + 1.0) * L / 2 + e_gy
            pairs = (("left", left, m.left_rel_rate_rad_s), ("right", right,
                                                             m.right_rel_rate_rad_s))
            for side, present, measured in pairs:
                if present:
                    continue
                other_present = right if side == "left" else left
                e_side = L / 2 + 2.0 * self.hd + L if other_present else e_m + self.hd + L / 2
                sl[f"{side}_rel_rate_rad_s"] = e_side
                # The increment rate·dt (|rate| within 10 rad/s of the true one), added as a
                # float to an angle of a few rad (its own rounding ≤ 10⁻¹⁴).
                sl[f"{side}_rel_angle_rad"] = (abs(measured) + 10.0) * E_DT + P * e_side + L \
                    + 1e-14
        else:
            self.hd = L
        self.slots = sl
        self.pred = (e_tp, e_wp, e_vp)
        self.pred_nod = (e_wp_nod, e_vp_nod)

    def learn(self, p: SamplePredictor, delta_w: float, delta_v: float, imu_real: bool,
              enc_real: bool, learnt_rate: bool, learnt_speed: bool) -> None:
        """The state's bounds after ``learn`` (``delta_*``: the measured minus the predicted
        rate and speed of the float twin, the disturbance update's input; ``learnt_*``: the
        float twin updated d_ω / d_v this cycle)."""
        e_tp, e_wp, e_vp = self.pred
        den = p.disturbance_time_constant_s + P
        shrink = p.disturbance_time_constant_s / den
        for name, e_nod, delta, learnt in (("dw", self.pred_nod[0], delta_w, learnt_rate),
                                           ("dv", self.pred_nod[1], delta_v, learnt_speed)):
            if learnt:
                grown = getattr(self, name) * shrink + (L / 2 + e_nod) / den \
                    + abs(delta) * (E_DT + L) / (den * den) + L
                setattr(self, name, grown)
        if imu_real:
            self.th = self.w = L / 2
            self.v = L / 2 if enc_real else e_vp
        else:
            self.th, self.w, self.v = e_tp, e_wp, e_vp
        self.est = L / 2
        self.u = L16 / 2


STATE = ("pitch_rad", "pitch_rate_rad_s", "speed_m_s", "dist_pitch_rad_s2", "dist_speed_m_s2",
         "torque_nm")


def _drive() -> tuple[dict[str, float], dict[str, dict[str, float]], SamplePredictor,
                      FixedSamplePredictor]:
    """Run the schedule through both twins; the worst |Δ|/bound per path and per value, and
    the worst |Δ| per value over the whole run."""
    fp, qp = SamplePredictor(CFG, P), FixedSamplePredictor(CFG, P)
    pitch0, rate0, speed0, *_ = _truth(0)
    fp.start(pitch0, rate0, speed0)
    qp.start(pitch0, rate0, speed0)
    bound = _Bound()
    history: list[tuple[float, float]] = []
    worst_abs: dict[str, float] = {}
    ratios: dict[str, dict[str, float]] = {}
    shadow = SamplePredictor(CFG, P)  # the float state before each fill, for the bound
    est = pitch0
    i = 0
    for cycles, imu, left, right, lost, age_n, label in SCHEDULE:
        ratio = ratios.setdefault(label, {})
        for _ in range(cycles):
            i += 1
            ma, mb, m0 = Measurements(), Measurements(), Measurements()
            for m in (ma, mb, m0):
                _measure(i, m)
            left_drops = fp.agreement.left
            for name in ("pitch_rad", "pitch_rate_rad_s", "speed_m_s", "torque_nm",
                         "dist_pitch_rad_s2", "dist_speed_m_s2", "_est_pitch"):
                setattr(shadow, name, getattr(fp, name))
            n = min(age_n, len(history))
            ra = fp.fill(ma, imu, left, right, P, lost, age_n * P)
            rb = qp.fill(mb, imu, left, right, P, lost, age_n * P)
            assert ra == rb and fp.carried == qp.carried, i
            dropped_left = fp.agreement.left > left_drops
            bound.fill(shadow, m0, imu, left and not dropped_left, right, lost, n, history)
            for f in MEASUREMENT_FIELDS:
                d = abs(getattr(ma, f) - getattr(mb, f))
                worst_abs[f] = max(worst_abs.get(f, 0.0), d)
                if f in bound.slots:
                    b = bound.slots[f]
                    assert d <= b, (i, label, f, d, b)
                    ratio[f] = max(ratio.get(f, 0.0), d / b if b else 0.0)
                else:
                    assert d == 0.0, (i, label, f, d)  # a slot not synthesized is untouched
            truth = _truth(i)
            torque = truth[5]
            if imu:
                pitch, rate, speed = truth[0], truth[1], truth[2]
            else:
                rate = ma.gyro_y_rad_s  # the step integrates the synthesized gyro
                pitch = est + rate * P
                speed = 0.5 * R * (ma.left_rel_rate_rad_s + ma.right_rel_rate_rad_s) + R * rate
            est = pitch
            delta_w = rate - fp._pred_rate
            delta_v = speed - fp._pred_speed
            enc_real = left and right and not dropped_left
            fp.learn(torque, pitch, rate, speed, imu, left and right, P)
            qp.learn(torque, pitch, rate, speed, imu, left and right, P)
            assert (fp.learnt_rate, fp.learnt_speed) == (qp.learnt_rate, qp.learnt_speed), i
            bound.learn(shadow, delta_w, delta_v, imu, enc_real, fp.learnt_rate,
                        fp.learnt_speed)
            history.append((pitch, torque))
            for name, b in zip(STATE, (bound.th, bound.w, bound.v, bound.dw, bound.dv,
                                       bound.u), strict=True):
                d = abs(getattr(fp, name) - getattr(qp, name))
                worst_abs[name] = max(worst_abs.get(name, 0.0), d)
                assert d <= b, (i, label, name, d, b)
                ratio[name] = max(ratio.get(name, 0.0), d / b if b else 0.0)
    return worst_abs, ratios, fp, qp


PAGE = (Path(__file__).resolve().parent.parent / "docs" / "fixed_point.md").read_text(
    encoding="utf-8")
DOC_ROWS = {
    "synthesized gyro_y (IMU missing or lost, both missing, carried)": ("gyro_y_rad_s",),
    "synthesized accel_x / accel_z": ("accel_x_m_s2", "accel_z_m_s2"),
    "synthesized gyro_z (yaw from odometry) / gyro_x (the last real one)": ("gyro_z_rad_s",
                                                                            "gyro_x_rad_s"),
    "synthesized wheel rate / wheel angle": ("wheel_rate", "wheel_angle"),
    "state pitch / pitch rate / speed": ("pitch_rad", "pitch_rate_rad_s", "speed_m_s"),
    "learnt disturbance d_ω / d_v": ("dist_pitch_rad_s2", "dist_speed_m_s2"),
    "C_θ": ("torque_nm",),
}
_SUPERSCRIPT = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


def _printed(x: float) -> str:
    """x as the page prints it: 8.2·10⁻⁵."""
    mantissa, exponent = f"{x:.1e}".split("e")
    return f"{mantissa}·10{str(int(exponent)).translate(_SUPERSCRIPT)}"


def test_the_twin_tracks_the_float_predictor_on_every_path_within_the_q_bounds() -> None:
    worst_abs, ratios, fp, qp = _drive()
    assert fp.carried_samples == qp.carried_samples == 160
    assert fp.agreement.counts() == qp.agreement.counts() == {
        "agreement_left": 1, "agreement_right": 0, "agreement_imu": 0}
    assert qp.agreement.max_ratio == pytest.approx(fp.agreement.max_ratio, abs=1e-5)
    assert fp.dist_pitch_rad_s2 != 0.0 and fp.dist_speed_m_s2 != 0.0  # learnt
    for label, r in ratios.items():
        print(f"{label}: worst |Δ|/bound " + ", ".join(f"{k} {v:.2f}" for k, v in r.items()))
    print("worst |Δ|: " + ", ".join(f"{k} {v:.2g}" for k, v in worst_abs.items()))
    # The page states these worst differences (docs/fixed_point.md, "Tracking the float
    # predictor"), as printed there: two significant digits.
    for side in ("rate_rad_s", "angle_rad"):
        worst_abs[f"wheel_{side.split('_')[0]}"] = max(worst_abs[f"left_rel_{side}"],
                                                       worst_abs[f"right_rel_{side}"])
    for row, names in DOC_ROWS.items():
        line = next((ln for ln in PAGE.splitlines() if ln.startswith(f"| {row} |")), None)
        assert line is not None, f"docs/fixed_point.md has no row '{row}'"
        for name in names:
            assert _printed(worst_abs[name]) in line, (row, name, _printed(worst_abs[name]))
    # Every path synthesized what it should (the bounds above were checked on each).
    assert {"gyro_y_rad_s", "accel_x_m_s2", "gyro_z_rad_s"} <= ratios["imu missing"].keys()
    assert "left_rel_rate_rad_s" in ratios["both missing"]
    assert "right_rel_rate_rad_s" in ratios["right missing"]
    assert "accel_x_m_s2" in ratios["late imu"]


def test_the_fixed_agreement_check_drops_what_the_float_one_drops() -> None:
    a = SamplePredictor(CFG, P).agreement
    q = FixedAgreementCheck(R, D, a.max_rate_change_rad_s2 * R)
    for k in range(1, 400):
        m = Measurements()
        _measure(k, m)
        if k % 37 == 0:  # the gyro: both wheels' residuals
            m.gyro_y_rad_s += 1.5
        if k % 53 == 0:
            m.right_rel_rate_rad_s -= 1.0
        conv = [math.floor(getattr(m, f) / L + 0.5) for f in (
            "gyro_x_rad_s", "gyro_y_rad_s", "gyro_z_rad_s", "left_rel_rate_rad_s",
            "right_rel_rate_rad_s")]
        pitch = _truth(k)[0]
        got = q.check(*conv, True, True, k % 11 != 0, math.floor(pitch / L + 0.5),
                      math.floor(P / L + 0.5))
        assert got == a.check(m, True, True, k % 11 != 0, pitch, k * P), k
    assert q.counts() == a.counts() and q.imu > 0 and q.right > 0
    assert q.max_ratio == pytest.approx(a.max_ratio, abs=1e-5)


def test_the_page_states_the_constants_and_the_asserted_margin() -> None:
    q = FixedSamplePredictor(CFG, P)
    flat = " ".join(PAGE.split())
    lsb = math.floor(P / L + 0.5)
    assert f"the 2 ms period is {lsb} LSB, {E_DT / L:.3f} LSB short of 2 ms" in flat
    gains = ", ".join(f"{k:.4f}".replace("-", "−") for k in q.gain)
    worst = max(abs(qk * L - k) / abs(k) for qk, k in zip(q.q_gain, q.gain, strict=True))
    assert f"entries are small ({gains})" in flat
    assert f"up to {_printed(worst)} relative" in flat
    assert f"({q.agreement.max_rate_change_rad_s2:.0f} rad/s² on the default config" in flat
    assert f"one generated ride ({sum(s[0] for s in SCHEDULE)} cycles)" in flat
    assert f"in the fault's window) within {PITCH_MARGIN_DEG}° of the float run" in flat
    assert f"within {PITCH_MARGIN_DEG}° of each other at every sample" in flat
    assert f"IMU lost for good: within {LOST_APART_DEG:.0f}°, and no more than twice" in flat


def test_a_non_finite_reading_is_left_for_the_step_and_an_unfit_model_is_refused() -> None:
    q = FixedSamplePredictor(CFG, P)
    q.start(0.0, 0.0, 0.0)
    m = Measurements()
    m.gyro_x_rad_s = math.nan
    m.left_rel_rate_rad_s = math.inf
    assert q.fill(m, True, True, False, P)  # the right wheel synthesized, no exception
    assert math.isnan(m.gyro_x_rad_s) and m.left_rel_rate_rad_s == math.inf  # left as read
    assert math.isfinite(m.right_rel_rate_rad_s)
    step = FixedControlStep(CFG)
    out = TorqueOutput()
    step.update(m, Commands(), P, out)
    assert out.fault & FAULT_NONFINITE_INPUT and out.torque_left_nm == 0.0  # the step refuses
    bad = dataclasses.replace(CFG, ref_torque_per_pitch_accel_nm_s2_rad=-0.001)  # B4 = −1000
    with pytest.raises(ValueError, match=r"A43 = .* does not fit Q8\.24"):
        FixedSamplePredictor(bad, P)


def test_make_predictor_builds_the_backends_twin() -> None:
    assert type(make_predictor(CFG, P, "float")) is SamplePredictor
    assert type(make_predictor(CFG, P, "fixed")) is FixedSamplePredictor
    with pytest.raises(ValueError, match="backend must be one of"):
        make_predictor(CFG, P, "double")


# ------------------------------------------------------------------ bus level (lockstep)

START_S = 1.5
# The fixed step alone differs by 0.02° with no fault (the "no-fault" case); the predictor twin
# may not add more than ten times that. Measured 0.008–0.03° (docs/fixed_point.md).
PITCH_MARGIN_DEG = 0.25
LOST_APART_DEG = 1.0  # measured 0.40° (the fixed step with the float predictor: 0.42°)
# (faults, fewest predicted cycles): no fault (the fixed step's own difference), the gap, loss.
LOST_APART_DEG = 1.0  # measured 0.40° (the fixed step with the float predictor: 0.42°)
# (faults, fewest predicted cycles, the window from the fault's start to 0.5 s after its end)
RIDE_FAULTS: dict[str, tuple[tuple[str, ...], int, tuple[float, float]]] = {
    "no-fault": ((), 0, (START_S, 2.6)),
    "imu-gap-100ms": ((f"gap:target=imu,start_s={START_S},duration_s=0.1",), 50,
                      (START_S, START_S + 0.6)),
    "imu-loss-20pct": (("loss:target=imu,start_s=0.5,duration_s=2.0,magnitude=20,per=sample,"
                        "seed=4",), 100, (0.5, 2.6)),
}


def _runs(faults: tuple[str, ...], **kw: object) -> tuple[RunResult, RunResult]:
    return (run_lockstep(faults=faults, backend="float", **kw),  # type: ignore[arg-type]
            run_lockstep(faults=faults, backend="fixed", **kw))  # type: ignore[arg-type]


def _max_pitch_deg(run: RunResult, where: np.ndarray) -> float:
    return float(np.degrees(np.max(np.abs(run.pitch_rad[where]))))


def _apart_deg(a: RunResult, b: RunResult, n: int) -> float:
    """The largest |pitch_a(t) − pitch_b(t)| over the first n samples (the same clock)."""
    assert np.array_equal(a.t_s[:n], b.t_s[:n])
    return float(np.degrees(np.max(np.abs(a.pitch_rad[:n] - b.pitch_rad[:n]))))


def _first_times(run: RunResult) -> dict[str, float]:
    return {LifeState(int(s)).name: float(run.t_s[np.argmax(run.state == s)])
            for s in np.unique(run.state)}


@pytest.mark.parametrize("case", sorted(RIDE_FAULTS))
def test_fixed_backend_rides_through_as_the_float_one(case: str) -> None:
    faults, fewest, (t0, t1) = RIDE_FAULTS[case]
    flt, fix = _runs(faults, duration_s=2.6)
    assert type(fix.ctrl.predictor) is FixedSamplePredictor
    assert type(flt.ctrl.predictor) is SamplePredictor
    assert fix.ctrl.predictor.agreement.max_ratio > 0.05  # the fixed check judged the samples
    assert fix.states_seen() == flt.states_seen() == {"RUNNING"}  # no torque cut
    assert fix.ctrl.safety.fault == flt.ctrl.safety.fault == 0
    assert fix.ctrl.predicted_cycles == flt.ctrl.predicted_cycles >= fewest
    assert np.all(np.isfinite(fix.torque_nm)) and np.max(np.abs(fix.torque_nm)) <= 50.0
    diff = abs(fix.max_abs_pitch_deg - flt.max_abs_pitch_deg)
    window = [_max_pitch_deg(run, (run.t_s >= t0) & (run.t_s <= t1)) for run in (flt, fix)]
    apart = _apart_deg(flt, fix, len(flt.t_s))
    print(f"{case}: max |pitch| float {flt.max_abs_pitch_deg:.4f}°, fixed "
          f"{fix.max_abs_pitch_deg:.4f}°, difference {diff:.4f}°; in the window {t0}-{t1} s "
          f"float {window[0]:.4f}°, fixed {window[1]:.4f}°; pitch apart at most {apart:.4f}°")
    assert diff <= PITCH_MARGIN_DEG and abs(window[1] - window[0]) <= PITCH_MARGIN_DEG
    assert apart <= PITCH_MARGIN_DEG
    assert abs(fix.speed_m_s[-1] - flt.speed_m_s[-1]) < 0.02


def test_fixed_backend_imu_lost_for_good_riding_as_the_float_one(
        monkeypatch: pytest.MonkeyPatch) -> None:
    hold_s = 5.0
    kw: dict[str, object] = {"duration_s": 12.0,
                             "safety": SafetyConfig(degraded_hold_s=hold_s)}
    flt, fix = _runs(("gap:target=imu,start_s=3.0",), **kw)
    # The fixed step with the float predictor (the fixed app before the twin), for comparison.
    monkeypatch.setattr(app_module, "make_predictor",
                        lambda c, period_s, backend: SamplePredictor(c, period_s))
    mixed = run_lockstep(faults=("gap:target=imu,start_s=3.0",), backend="fixed",
                         **kw)  # type: ignore[arg-type]
    assert type(mixed.ctrl.predictor) is SamplePredictor
    assert type(fix.ctrl.predictor) is FixedSamplePredictor
    t_flt, t_fix = _first_times(flt), _first_times(fix)
    assert t_fix.keys() == t_flt.keys() == {"RUNNING", "DEGRADED", "SAFE"}
    assert t_fix["DEGRADED"] == t_flt["DEGRADED"]  # the 0.2 s interval, by the clock
    # SAFE comes hold_s after standstill is judged on the (predicted) speed estimate: the two
    # backends' estimates cross the threshold at slightly different times.
    assert abs(t_fix["SAFE"] - t_flt["SAFE"]) <= 0.1
    assert fix.ctrl.safety.cause == flt.ctrl.safety.cause
    pitches = []
    for run, t in ((flt, t_flt), (fix, t_fix)):
        held = run.t_s < t["SAFE"]  # torque off after the hold: then the chassis tips over
        pitches.append(float(np.degrees(np.max(np.abs(run.pitch_rad[held])))))
        stop = (run.t_s >= t["SAFE"] - hold_s) & held
        assert np.all(np.abs(run.speed_m_s[stop]) < 0.1)  # stopped and held upright
        assert np.all(np.abs(run.pitch_rad[stop]) < np.radians(12.0))
        assert np.max(np.abs(run.torque_nm)) <= 50.0
    # Without the IMU the pitch is estimated from the wheels through a slow observer (poles
    # down to −0.68 1/s), so the two loops' small differences last: the trajectories are
    # bounded by LOST_APART_DEG, and the twin must not widen the fixed step's own gap more
    # than twofold.
    t_mixed = _first_times(mixed)["SAFE"]
    n = int(np.searchsorted(flt.t_s, min(t_flt["SAFE"], t_fix["SAFE"], t_mixed)))
    apart, apart_mixed = _apart_deg(flt, fix, n), _apart_deg(flt, mixed, n)
    print(f"imu lost for good: pitch apart at most {apart:.4f}° before SAFE (the fixed step "
          f"with the float predictor: {apart_mixed:.4f}°, SAFE at {t_mixed:.3f} s)")
    assert apart <= LOST_APART_DEG and apart <= 2.0 * apart_mixed
    print(f"imu lost for good: DEGRADED {t_fix['DEGRADED']:.3f} s (both), SAFE float "
          f"{t_flt['SAFE']:.3f} s, fixed {t_fix['SAFE']:.3f} s; max |pitch| before SAFE float "
          f"{pitches[0]:.4f}°, fixed {pitches[1]:.4f}°")
    assert abs(pitches[1] - pitches[0]) <= PITCH_MARGIN_DEG


# ------------------------------------------------------------------ allocation

@pytest.mark.slow
def test_the_twin_creates_no_objects_of_ours_per_cycle() -> None:
    p = FixedSamplePredictor(CFG, P)
    m = Measurements()
    k = [0]

    def one() -> None:
        i = k[0]
        k[0] = i + 1 if i < 96 else 0
        _measure(i + 1, m)
        imu_new = i % 7 != 0
        age = 4 * P if i % 3 == 0 else 0.0
        p.fill(m, imu_new, i % 11 != 0, True, P, i % 29 == 0, age)
        p.learn(10.0 * math.cos(0.1 * i), 0.01 * math.sin(0.1 * i), m.gyro_y_rad_s, 0.5,
                imu_new, i % 11 != 0, P)

    def rewind() -> None:
        k[0] = 0

    assert net_blocks(one, 10_000, warmup=300, reset=rewind, roots=[p, m, p.agreement]) == 0
    assert abs(process_blocks(one, 20_000, warmup=300, reset=rewind)) <= STATE_NOISE_BLOCKS
    assert p.carried_samples > 0

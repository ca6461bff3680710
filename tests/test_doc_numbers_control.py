"""The cheap numbers of docs/control.md, docs/physics.md and docs/fixed_point.md, recomputed.

Each test reads the numbers out of the page (a regex anchored on the sentence that states them,
or a table row) and asserts that they equal what the code computes now, within the printed
precision: linearisation coefficients, the zero-dynamics poles, the lean the disturbance needs,
the pole placement, the braking bound, configuration defaults, the drive, the IMU and the
Q-format ranges. A doc edit or a code change that makes them disagree fails here. The measured
tables are generated (tools/control_doc.py, tests/test_control_doc.py); the prose figures that
quote them are checked against the same committed runs in tests/test_control_doc.py.
"""

from __future__ import annotations

import cmath
import inspect
import math
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from firmware_py.control.config import ControlConfig
from plant_emulator.linearize import (
    Linearization,
    linearize,
    paper_disturbance_to_physical,
    steady_lean_acceleration_m_s2,
    steady_lean_torque_nm,
)
from plant_emulator.params import VehicleParams
from plant_emulator.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent
N = r"([−+-]?\d+(?:\.\d+)?)"  # one printed number (Unicode minus allowed)


def _page(name: str) -> str:
    return (ROOT / "docs" / name).read_text(encoding="utf-8")


CONTROL, PHYSICS, FIXED = _page("control.md"), _page("physics.md"), _page("fixed_point.md")


def grab(text: str, pattern: str) -> tuple[str, ...]:
    """The numbers of the first match of ``pattern`` (``N`` marks each), as printed."""
    found = re.search(pattern.replace("NUM", N), text)
    assert found, f"the page no longer says: {pattern}"
    return found.groups()


def value(printed: str) -> float:
    return float(printed.replace("−", "-").replace("+", ""))


def near(printed: str, actual: float, slack: float = 1.0) -> None:
    """``printed`` is ``actual`` rounded to the digits it shows (× slack half-units)."""
    digits = len(printed.partition(".")[2])
    tol = slack * 0.5 * 10.0 ** -digits + 1e-12
    assert abs(value(printed) - actual) <= tol, f"doc says {printed}, the code gives {actual:.6g}"


def nominal() -> Linearization:
    return linearize(load_scenario("fig3").vehicle_params())


# ---------------------------------------------------------------- linearisation tables


def test_control_linearisation_table() -> None:
    cols = ("A22", "A23", "A43", "B2", "B4", "A66", "B6")
    for label, kg in (("0 kg", 0.0), (r"\+20 kg", 20.0), (r"\+40 kg", 40.0)):
        cells = grab(CONTROL, rf"\| {label} \|" + r" NUM \|" * 8)
        lin = linearize(VehicleParams().with_load(kg) if kg else VehicleParams())
        for printed, col in zip(cells, cols, strict=False):
            near(printed, getattr(lin, col))
        near(cells[7], -lin.B4 / lin.B2)
    (a42,) = grab(CONTROL, r"the friction also gives A42 = NUM")
    near(a42, nominal().A42)


def test_physics_linearisation_table() -> None:
    cols = ("A22", "A23", "A43", "A66", "B2", "B4", "B6")
    for label, kg in (("no load", 0.0), (r"\+20 kg at the CG", 20.0)):
        cells = grab(PHYSICS, rf"\| {label} \|" + r" NUM \|" * 7)
        lin = linearize(VehicleParams().with_load(kg) if kg else VehicleParams())
        for printed, col in zip(cells, cols, strict=True):
            near(printed, getattr(lin, col))


# ---------------------------------------------------------------- control.md §2, §3


def _zero_dynamics(r1: float, r2: float, kp2: float) -> tuple[float, float, float, list[complex]]:
    lin = nominal()
    delta = r1 * lin.B4 + r2 * lin.B2
    a = (r2 * (lin.A43 * lin.B2 - lin.A23 * lin.B4) + r1 * lin.B4 * lin.A22 * kp2) / delta
    b = -lin.B4 * r1 * (kp2 - lin.A22) / delta
    disc = cmath.sqrt(b * b + 4 * a)
    return delta, a, b, [(b + disc) / 2, (b - disc) / 2]


def test_zero_dynamics_of_the_papers_surface_and_of_the_design() -> None:
    lin = nominal()
    (k,) = grab(CONTROL, r"M·g·L/\(det M·R\) > 0 \(NUM here\)")
    near(k, lin.A43 * lin.B2 - lin.A23 * lin.B4)
    r1, r2, ratio_paper, kp2, delta, a = grab(
        CONTROL, r"The paper's r1 = NUM, r2 = NUM \(ratio NUM\), k_p2 = NUM: Δ = NUM, a = NUM")
    near(ratio_paper, value(r2) / value(r1))
    d, a_true, _, poles = _zero_dynamics(value(r1), value(r2), value(kp2))
    near(delta, d)
    near(a, a_true)
    p_up, p_down = grab(CONTROL, r"poles \*\*NUM /s and NUM /s\*\*")
    near(p_up, max(p.real for p in poles))
    near(p_down, min(p.real for p in poles))
    ratio, q1, q2 = grab(CONTROL,
                         r"this project's r2/r1 = NUM the manifold\s+poles are NUM and NUM /s")
    cfg = ControlConfig()
    near(ratio, cfg.r2 / cfg.r1)
    poles = sorted(p.real for p in _zero_dynamics(cfg.r1, cfg.r2, cfg.kp2)[3])
    near(q1, poles[1])
    near(q2, poles[0])
    (bound,) = grab(CONTROL, r"r2/r1 inside \(0, NUM\)")
    near(bound, -lin.B4 / lin.B2)


def test_the_nonlinear_plant_falls_under_the_papers_equivalent_control() -> None:
    from plant_emulator.dynamics import Vehicle

    start, k6, limit, dt_ms, fall_s = grab(
        CONTROL, r"the nonlinear\s+\+20 kg plant from NUM° under the same control \(the linear "
                 r"model's equivalent control plus\s+K6·S, K6 = NUM, torque limited to ±NUM N·m "
                 r"total, no disturbance, NUM ms steps\) passes 30° after\s+\*\*NUM s\*\*")
    params = load_scenario("fig3").vehicle_params()
    lin = linearize(params)
    r1, r2, kp2 = 0.01, -15.0, 5.0
    delta = r1 * lin.B4 + r2 * lin.B2
    veh, t, dt = Vehicle(params), 0.0, value(dt_ms) / 1e3
    veh.set_state(pitch_rad=math.radians(value(start)))
    while t < 5.0 and abs(veh.state[2]) < math.radians(30.0):
        v, th, w = veh.state[1], veh.state[2], veh.state[3]
        s = r1 * (w + kp2 * th) + r2 * v
        f = -((r2 * lin.A23 + r1 * lin.A43) * th + r1 * kp2 * w + r2 * lin.A22 * v) / delta
        c = max(-value(limit), min(value(limit), f + value(k6) * s))
        veh.step(c / 2, c / 2, dt)
        t += dt
    near(fall_s, t, slack=1.0)


def _static_lean(lin: Linearization) -> tuple[float, float]:
    th, c = np.linalg.solve(np.array([[lin.A23, lin.B2], [lin.A43, lin.B4]]), [-0.5, -0.5])
    return float(th), float(c)


def test_the_lean_the_disturbances_need() -> None:
    lin = nominal()
    th, c = _static_lean(lin)
    rad, deg, torque = grab(CONTROL, r"= \*\*NUM rad = NUM°\*\* with C_θ ≈ NUM N·m")
    near(rad, th)
    near(deg, math.degrees(th))
    near(torque, c)
    deg_p, torque_p = grab(PHYSICS, r"≈ NUM° and C_θ ≈ NUM N·m for the \+20 kg vehicle")
    near(deg_p, math.degrees(th))
    near(torque_p, c)
    cfg = ControlConfig()
    (ve,) = grab(CONTROL, r"\(NUM m/s with the design below\)")
    near(ve, -cfg.r1 * cfg.kp2 * th / cfg.r2)
    v0, band, t, acc, extra, static, per_rad = grab(
        CONTROL, r"from\s+NUM m/s to within NUM m/s in ≤ NUM s needs an average NUM m/s², i\.e\. "
                 r"≈ NUM° more lean on top of\s+the static NUM° \(a ≈ NUM m/s² per rad")
    k_a = lin.A23 - lin.A43 * lin.B2 / lin.B4
    near(acc, -(value(v0) - value(band)) / value(t))
    near(extra, math.degrees(abs(value(acc)) / k_a))
    near(static, math.degrees(th))
    near(per_rad, k_a)
    (left,) = grab(CONTROL, r"leave about NUM° for all transients")
    near(left, 10.0 - abs(value(static)) - value(extra))


def test_flat_output_constants_and_the_configured_ones() -> None:
    lin = nominal()
    kappa, k_a = -lin.B2 / lin.B4, lin.A23 - lin.A43 * lin.B2 / lin.B4
    printed_kappa, printed_ka = grab(
        CONTROL, r"κ = −B2/B4 = NUM m/rad\) obeys\s+ṗ = k_a·\(θ_p − θ_static\) \(k_a = A23 − "
                 r"A43·B2/B4 = NUM m/s² per rad on the \+20 kg model")
    near(printed_kappa, kappa)
    near(printed_ka, k_a)
    cfg = ControlConfig()
    cfg_ka, cfg_kappa = grab(CONTROL, r"ControlConfig holds k_a = NUM,\s+κ = NUM")
    assert value(cfg_ka) == cfg.ref_accel_per_lean_m_s2_rad
    assert value(cfg_kappa) == cfg.ref_flat_rate_gain_m_rad
    assert abs(cfg.ref_accel_per_lean_m_s2_rad / k_a - 1) < 0.002  # the model's, rounded
    assert abs(cfg.ref_flat_rate_gain_m_rad / kappa - 1) < 0.002
    a, k, lean = grab(CONTROL, r"static \+ NUM/NUM rad = static \+\s+NUM°")
    assert value(a) == cfg.accel_limit_m_s2 and value(k) == cfg.ref_accel_per_lean_m_s2_rad
    near(lean, math.degrees(value(a) / value(k)))
    (moves,) = grab(CONTROL, r"from 0\.33 to\s+0\.32 m/s², which moves the braking lean by NUM°")
    near(moves, math.degrees(0.01 / cfg.ref_accel_per_lean_m_s2_rad))


def test_torque_feed_forward_gains() -> None:
    lin, cfg = nominal(), ControlConfig()
    for per_lean, per_acc in (grab(CONTROL, r"of the nominal model \(NUM·θ\* − NUM·ω̇\*\)"),
                              grab(CONTROL, r"= NUM·θ\* − NUM·ω̇\* N·m on top"),
                              grab(FIXED, r"feed-forward gains \(NUM N·m/rad, NUM N·m·s²/rad\)")):
        near(per_lean, -lin.A43 / lin.B4)
        near(per_acc.lstrip("−-"), -1.0 / lin.B4)
        assert value(per_lean) == cfg.ref_torque_per_lean_nm_rad
        assert abs(value(per_acc)) == abs(cfg.ref_torque_per_pitch_accel_nm_s2_rad)
    heavy = linearize(VehicleParams().with_load(40.0))
    (lean40,) = grab(CONTROL, r"where −A43/B4 is NUM instead of \d+\)")
    near(lean40, -heavy.A43 / heavy.B4)
    (low,) = grab(CONTROL, r"the nominal −A43/B4 is NUM % low\s+for the \+40 kg load")
    near(low, 100.0 * (1.0 - (lin.A43 / lin.B4) / (heavy.A43 / heavy.B4)))
    (fric,) = grab(CONTROL, r"friction terms,\s+NUM N·m at 0\.8 m/s")
    near(fric, steady_lean_torque_nm(load_scenario("fig3").vehicle_params(), 0.0, 0.8))


def test_pole_placement_maps_to_the_gains_and_the_poles() -> None:
    from etwrv.runners.lqr_design import posture_matrices

    cfg = ControlConfig()
    r2, kp2, ki, keff = grab(CONTROL, r"mapped to r2 = NUM, k_p2 = NUM, k_I = NUM, K_eff = NUM")
    assert (value(r2), value(kp2), value(ki)) == (cfg.r2, cfg.kp2, cfg.speed_integral_gain)
    k_eff = cfg.k6_nm_s_rad + cfg.k5_nm / cfg.posture_boundary_layer
    near(keff, k_eff)
    gain = -k_eff * cfg.r1 * np.array([cfg.r2 * cfg.speed_integral_gain, cfg.r2, cfg.kp2, 1.0])

    def poles(kg: float) -> list[complex]:
        a, b = posture_matrices(VehicleParams().with_load(kg))
        return sorted(np.linalg.eigvals(a - b @ gain[None, :]), key=lambda z: (z.real, z.imag))

    fast, re_c, im_c, wn, zeta, slow = grab(
        CONTROL, r"\*\*NUM, NUM ± NUMj \(ω_n = NUM, ζ = NUM\), NUM\*\*")
    p20 = poles(20.0)
    near(fast, p20[0].real)
    near(slow, p20[1].real)
    near(re_c, p20[2].real)
    near(im_c, abs(p20[2].imag))
    near(re_c, -value(wn) * value(zeta))
    near(im_c, value(wn) * math.sqrt(1 - value(zeta) ** 2))
    fast40, re40, im40, slow40 = grab(CONTROL, r"the same gains give\s+NUM, NUM ± NUMj, NUM")
    p40 = poles(40.0)
    near(fast40, p40[0].real)
    near(re40, p40[2].real)
    near(im40, abs(p40[2].imag))
    near(slow40, p40[1].real)
    (lag,) = grab(CONTROL, r"a lag v_e = \(k_p2/r2\)·a/k_a ≈ NUM m/s")
    near(lag, cfg.kp2 / cfg.r2 * cfg.accel_limit_m_s2 / cfg.ref_accel_per_lean_m_s2_rad)


def test_braking_bound() -> None:
    sys.path.insert(0, str(ROOT / "tests"))
    from test_control_braking_bound import DT_S, braking_feasible

    t10, b10, t975, b975, t95, b95 = grab(
        CONTROL, r"the shortest settle is \*\*NUM s at \|θ_p\| ≤ NUM°\*\*, NUM s at NUM°, NUM s\s+"
                 r"at NUM°")
    for t, b in ((t10, b10), (t975, b975), (t95, b95)):
        bound = math.radians(value(b))
        assert braking_feasible(value(t), bound), (t, b)
        assert not braking_feasible(value(t) - DT_S, bound), (t, b)
    (again,) = grab(CONTROL, r"a physical bound of\s+NUM s at 10°")
    assert again == t10


# ---------------------------------------------------------------- control.md §4–§6: defaults


def test_the_design_table_states_the_defaults() -> None:
    cfg = ControlConfig()
    r1, r2 = grab(CONTROL, r"\| r1, r2 \| 0\.01, −15 \| NUM, NUM \|")
    assert (value(r1), value(r2)) == (cfg.r1, cfg.r2)
    (kp2,) = grab(CONTROL, r"\| k_p2 \| 5 \| NUM \|")
    assert value(kp2) == cfg.kp2
    ki, lim = grab(CONTROL, r"\| S2 \| v_e \| v_e \+ NUM·∫v_e \(clamped ±NUM m·s\)")
    assert (value(ki), value(lim)) == (cfg.speed_integral_gain, cfg.speed_integral_limit_m)
    k5, k6 = grab(CONTROL, r"\| K5, K6 \| 5, 10 \| NUM N·m, NUM N·m·s/rad")
    assert (value(k5), value(k6)) == (cfg.k5_nm, cfg.k6_nm_s_rad)
    phi_p, phi_y = grab(CONTROL, r"\| Φ \(posture, yaw\) \| sgn\(\) \| NUM rad/s, NUM rad/s")
    assert (value(phi_p), value(phi_y)) == (cfg.posture_boundary_layer, cfg.yaw_boundary_layer)
    ky, wlim, k1, k2 = grab(CONTROL, r"\| K_y, k1, k2 \| 5, 0, 40 \| NUM with K_y·θ_y,e saturated "
                                     r"at ±NUM rad/s, NUM N·m, NUM N·m·s/rad")
    assert (value(ky), value(wlim), value(k1), value(k2)) == (
        cfg.ky, cfg.yaw_rate_limit_rad_s, cfg.k1_nm, cfg.k2_nm_s_rad)
    (wlim2,) = grab(CONTROL, r"\(ω_lim = NUM rad/s,\s+`yaw_rate_limit_rad_s`\)")
    assert value(wlim2) == cfg.yaw_rate_limit_rad_s
    turn, gyro_deg, gyro_rad = grab(CONTROL, r"turns π/4 at ≈ NUM rad/s, beyond the MM7\.10 gyro "
                                             r"range \(NUM °/s = NUM rad/s\)")
    near(turn, 5.0 * math.pi / 4.0)
    from plant_emulator.imu import RATE_RANGE_RAD_S

    near(gyro_deg, math.degrees(RATE_RANGE_RAD_S))
    near(gyro_rad, RATE_RANGE_RAD_S)
    rates = grab(CONTROL, r"posture r_W NUM, r_c NUM, r_ω NUM, r_g NUM; yaw NUM, NUM, NUM, NUM")
    assert tuple(value(x) for x in rates) == (
        cfg.posture_rate_w, cfg.posture_rate_c, cfg.posture_rate_omega, cfg.posture_rate_g,
        cfg.yaw_rate_w, cfg.yaw_rate_c, cfg.yaw_rate_omega, cfg.yaw_rate_g)
    (acc,) = grab(CONTROL, r"from a rate limit of NUM m/s²")
    assert value(acc) == cfg.accel_limit_m_s2
    (thr,) = grab(CONTROL, r"unless \\\|v − v\*\\\| > NUM m/s")
    assert value(thr) == cfg.ramp_integral_threshold_m_s
    acc2, w = grab(CONTROL, r"through a rate limit \(NUM m/s²\) to r; the flat output reference "
                            r"p\*\s+follows r through the critically damped \(s/w \+ 1\)⁻³, "
                            r"w = NUM rad/s")
    assert (value(acc2), value(w)) == (cfg.accel_limit_m_s2, cfg.ref_filter_rad_s)
    (settled,) = grab(CONTROL, r"\|command − p\*\| ≤ NUM m/s")
    assert value(settled) == cfg.ref_settled_m_s
    (thr2,) = grab(CONTROL, r"the lower\s+integration threshold \(NUM instead of")
    assert value(thr2) == cfg.ramp_integral_threshold_m_s


def test_boundary_layer_projection_and_initialisation() -> None:
    cfg = ControlConfig()
    sc = load_scenario("fig3")
    gyro, enc, sigma = grab(CONTROL, r"gyro NUM rad/s and encoder-velocity\s+noise ≈ NUM m/s give "
                                     r"σ_S ≈ NUM rad/s")
    assert value(gyro) == sc.imu_params().gyro_noise_rad_s
    near(sigma, math.hypot(value(gyro), cfg.r2 * value(enc)))
    (gain,) = grab(CONTROL, r"\(\(K5 \+ ĝ\)/Φ ≤ NUM N·m·s/rad")
    near(gain, (cfg.k5_nm + cfg.g_bound_nm) / cfg.posture_boundary_layer)
    wb, cb, dmin, dmax = grab(CONTROL, r"\|W_j\| ≤\s+NUM N·m, c_ji ∈ ±NUM·range_i, ω_ji ∈ "
                                       r"\[NUM, NUM\]/range_i")
    assert (value(wb), value(cb), value(dmin), value(dmax)) == (
        cfg.weight_bound_nm, cfg.center_bound, cfg.dilation_min, cfg.dilation_max)
    ranges = grab(CONTROL, r"\(range = NUM rad, NUM rad/s, NUM m/s,\s+NUM m/s for the posture "
                           r"inputs; NUM rad, NUM rad/s for yaw\), ĝ ∈ \[0, NUM N·m\]")
    assert tuple(value(x) for x in ranges) == (*cfg.posture_input_range, *cfg.yaw_input_range,
                                              cfg.g_bound_nm)
    zone, again = grab(CONTROL, r"S − NUM·sat\(S/NUM\) \(half the layer\)")
    near(zone, cfg.adapt_dead_zone * cfg.posture_boundary_layer)
    assert zone == again
    from firmware_py.control import fwnn

    source = inspect.getsource(fwnn)
    w0, spread, dil = grab(CONTROL, r"Weights uniform in ±NUM, centres ±NUM·range, dilations "
                                    r"\(1 ± NUM\)/range")
    assert f"rng.uniform(-{w0}, {w0})" in source and f"1.0 + rng.uniform(-{dil}, {dil})" in source
    assert value(spread) == cfg.init_center_spread


def test_the_setup_the_figures_were_measured_with() -> None:
    from etwrv.analysis.metrics import YAW_BAND_RAD
    from plant_emulator.drive import DriveParams
    from plant_emulator.plant import PLANT_SUBSTEPS

    sc, d = load_scenario("fig3"), DriveParams()
    plant_hz, sub, ctrl_hz, cpr, lag, limit = grab(
        CONTROL, r"measured in-process \(plant NUM Hz × NUM RK4 sub-steps,\s+controller NUM Hz, "
                 r"IMU model with bias/noise/quantisation, encoder NUM cpr with the drive's PLL\s+"
                 r"velocity, NUM ms current-loop lag, ±NUM N·m per wheel\)")
    assert value(plant_hz) == value(ctrl_hz) == sc.control_rate_hz
    assert value(sub) == PLANT_SUBSTEPS and value(cpr) == d.counts_per_rev
    assert value(lag) / 1e3 == d.time_constant_s
    assert value(limit) == d.current_limit_a * d.torque_constant_nm_per_a
    assert value(limit) == ControlConfig().torque_limit_nm
    (start,) = grab(CONTROL, r"Released\s+from NUM° it then brings the lean back")
    assert value(start) == sc.initial.pitch_deg
    (band,) = grab(CONTROL, r"the FBFN's yaw overshoot crosses the NUM rad band edge")
    assert abs(value(band)) == YAW_BAND_RAD
    (pct,) = grab(CONTROL, r"the model's 8\.03 and 1\.128 rounded up by NUM %")
    lin = nominal()
    cfg = ControlConfig()
    near(pct, 100 * max(cfg.ref_accel_per_lean_m_s2_rad / (lin.A23 - lin.A43 * lin.B2 / lin.B4),
                        cfg.ref_flat_rate_gain_m_rad / (-lin.B2 / lin.B4)) - 100)
    (nominal_gain,) = grab(CONTROL, r"where −A43/B4 is \d+ instead of NUM\)")
    near(nominal_gain, -lin.A43 / lin.B4)


def test_small_derived_figures() -> None:
    lin, cfg = nominal(), ControlConfig()
    (per_rad,) = grab(CONTROL, r"a = \(A23 − B2·A43/B4\)·θ_p ≈ NUM·θ_p here")
    near(per_rad, lin.A23 - lin.B2 * lin.A43 / lin.B4)
    (scale,) = grab(CONTROL, r"\(r1 = 1, NUM× the paper's scale\)")
    assert value(scale) == cfg.r1 / 0.01
    (k6,) = grab(FIXED, r"high gain \(K6 = NUM N·m·s/rad\)")
    assert value(k6) == cfg.k6_nm_s_rad
    (c_limit,) = grab(CONTROL, r"inside the ±NUM N·m C_θ limit")
    assert value(c_limit) == 2 * cfg.torque_limit_nm  # C_θ is clipped to ±2·T_max


def test_lqr_weights_are_the_designs() -> None:
    from etwrv.runners import lqr_design

    q = grab(CONTROL, r"Bryson weights \(NUM m·s, NUM m/s, NUM rad, NUM rad/s; NUM N·m\)")
    posture = [1 / math.sqrt(x) for x in np.diag(lqr_design.POSTURE_Q)]
    posture.append(1 / math.sqrt(lqr_design.POSTURE_R[0, 0]))
    for printed, actual in zip(q, posture, strict=True):
        near(printed, actual)
    y = grab(CONTROL, r"yaw \[θ_y,e, ω_y\] with \(NUM rad, NUM rad/s; NUM N·m\)")
    yaw = [1 / math.sqrt(x) for x in np.diag(lqr_design.YAW_Q)]
    yaw.append(1 / math.sqrt(lqr_design.YAW_R[0, 0]))
    for printed, actual in zip(y, yaw, strict=True):
        near(printed, actual)


def test_estimator_section() -> None:
    cfg = ControlConfig()
    sc = load_scenario("fig3")
    (tau,) = grab(CONTROL, r"Tilt: complementary filter, τ = NUM s")
    assert value(tau) == cfg.tilt_time_constant_s
    x, z = grab(CONTROL, r"`imu_mount_z_m`, default NUM, NUM m\)")
    assert (value(x), value(z)) == (cfg.imu_mount_x_m, cfg.imu_mount_z_m)
    (filt,) = grab(CONTROL, r"the\s+NUM ms-filtered derivatives")
    assert value(filt) / 1e3 == cfg.accel_filter_time_constant_s
    acc, tilt, corrected = grab(CONTROL, r"a NUM m/s²\s+acceleration reads as NUM° of tilt "
                                         r"\(tested: < NUM° with it\)")
    near(tilt, math.degrees(math.atan(value(acc) / 9.80665)))
    estimator_test = (ROOT / "tests" / "test_estimator.py").read_text(encoding="utf-8")
    assert f"assert abs(est.pitch_rad) < math.radians({corrected})" in estimator_test
    assert f"a = {value(acc)}" in estimator_test
    w1, w2 = grab(CONTROL, r"Yaw rate: NUM·gyro \+ NUM·odometry")
    assert value(w1) == cfg.yaw_gyro_weight and value(w2) == 1 - cfg.yaw_gyro_weight
    (sat,) = grab(CONTROL, r"odometry alone while the gyro reads\s+at ≥ NUM °/s")
    near(sat, math.degrees(cfg.gyro_saturation_rad_s), slack=1.0)
    from etwrv.runners.inprocess import STAND_S

    (stand,) = grab(CONTROL, r"the vehicle is held NUM s before release")
    assert value(stand) == STAND_S
    bias, offset = grab(CONTROL, r"accelerometer bias \(NUM m/s²\) leaves an unobservable NUM° "
                                 r"offset")
    assert value(bias) == sc.imu_params().accel_bias_m_s2[0]
    near(offset, math.degrees(value(bias) / 9.80665))
    fall, nodes, inputs = grab(CONTROL, r"(?s)\|θ̂_p\| > NUM° → torque 0.*?plain float loops \(NUM "
                                        r"nodes × NUM inputs\)")
    near(fall, math.degrees(cfg.fall_limit_rad))
    assert (value(nodes), value(inputs)) == (cfg.n_nodes, len(cfg.posture_input_range))


def test_yaw_sweep_grid_is_the_sweeps() -> None:
    from etwrv.sweeps import yaw_gain

    kys, lims, k2s = grab(CONTROL, r"Grid: K_y ∈ \{([\d., ]+)\} × ω_lim ∈ \{([\d.,\s]+)\} rad/s "
                                   r"× k2 ∈ \{([\d., ]+)\} N·m·s/rad, (\d+) points")[:3]
    (points,) = grab(CONTROL, r"N·m·s/rad, (\d+) points, both controllers")

    def floats(text: str) -> tuple[float, ...]:
        return tuple(float(x) for x in re.split(r",\s*", text.strip()))

    assert floats(kys) == yaw_gain.KY
    assert floats(lims) == yaw_gain.RATE_LIMIT_RAD_S
    assert floats(k2s) == yaw_gain.K2_NM_S_RAD
    assert int(points) == len(yaw_gain.KY) * len(yaw_gain.RATE_LIMIT_RAD_S) * len(
        yaw_gain.K2_NM_S_RAD)
    over, rate = grab(CONTROL, r"yaw overshoot \(the largest error beyond zero\) ≤ ([\d.,\sor]+) "
                               r"mrad; peak yaw rate ≤ ([\d.,\sor]+) rad/s")
    assert tuple(float(x) / 1e3 for x in re.split(r",\s*|\s+or\s+", over.strip())) == (
        yaw_gain.OVERSHOOT_RAD)
    assert tuple(float(x) for x in re.split(r",\s*|\s+or\s+", rate.strip())) == (
        yaw_gain.PEAK_RATE_RAD_S)
    (specs,) = grab(CONTROL, r"That makes (\d+) specifications")
    assert int(specs) == (len(yaw_gain.OVERSHOOT_RAD) * len(yaw_gain.PEAK_RATE_RAD_S)
                          * len(yaw_gain.TORQUE_NM))


def test_the_seed_test_asserts_the_stated_margins() -> None:
    source = (ROOT / "tests" / "test_fwnn_vs_fbfn.py").read_text(encoding="utf-8")
    pitch, settle = grab(CONTROL, r"`tests/test_fwnn_vs_fbfn\.py` asserts ≤ NUM° and ≤ NUM s\s+on "
                                  r"every seed")
    assert f'm["max_abs_pitch_deg"] <= {pitch}' in source
    assert f'm["speed_settle_s_max"] <= {settle}' in source
    assert "SEEDS = {\"fig3\": range(1, 41), \"fig4\": range(1, 41)}" in source
    (torque,) = grab(CONTROL, r"the speed integral carries the ≈ NUM N·m disturbance compensation")
    near(torque, _static_lean(nominal())[1])  # −32.65, printed to the unit


def test_speed_rms_margin() -> None:
    sys.path.insert(0, str(ROOT / "tests"))
    from test_fwnn_vs_fbfn import MARGIN_M_S

    margin, pct, target = grab(CONTROL, r"mean \+ 2·SE ≤ NUM mm/s \(NUM % of the NUM mm/s target\)")
    assert value(margin) / 1e3 == MARGIN_M_S
    near(pct, 100 * value(margin) / value(target))


# ---------------------------------------------------------------- physics.md


def test_fall_from_minus_3_8_degrees() -> None:
    from plant_emulator.dynamics import Vehicle

    t0, t20, t_lin = grab(PHYSICS, r"past 45° after NUM s \(NUM s with\s+\+20 kg\), backwards\. "
                                   r"The linear model θ = θ0·cosh\(√A43·t\) would say NUM s")
    th0, th_end = math.radians(-3.8), math.radians(45.0)
    for printed, params in ((t0, VehicleParams()), (t20, VehicleParams().with_load(20.0))):
        veh, t, dt = Vehicle(params), 0.0, 2e-4
        veh.set_state(pitch_rad=th0)
        while abs(veh.state[2]) < th_end:
            veh.step(0.0, 0.0, dt, substeps=1)
            t += dt
        assert veh.state[2] < 0.0  # backwards
        near(printed, t - dt / 2)
    near(t_lin, math.acosh(th_end / abs(th0)) / math.sqrt(linearize(VehicleParams()).A43))


def test_the_physics_tests_assert_the_stated_tolerances() -> None:
    source = (ROOT / "tests" / "test_physics_dynamics.py").read_text(encoding="utf-8")
    tol, span = grab(PHYSICS, r"conserved without friction, inputs and disturbances \(tested to "
                              r"(\d+e-\d+) over NUM s")
    assert f"for _ in range(int({float(span)} / DT))" in source
    assert f"assert worst / abs(e0) < {tol}" in source
    t0, tol0, t1, tol1 = grab(PHYSICS, r"\(NUM s without friction to (\d+e-\d+) rad, NUM s with "
                                       r"friction to (\d+e-\d+) rad")
    assert f"[(0.0, {float(t0)}, {tol0}), (0.03, {float(t1)}, {tol1})]" in source


def test_steady_lean_and_the_papers_steady_speed() -> None:
    p = VehicleParams().with_load(20.0)
    deg, torque, acc = grab(PHYSICS, r"At NUM°, Table I \+ 20 kg: C_θ = NUM N·m,\s+v̇ = NUM m/s²")
    near(torque, steady_lean_torque_nm(p, math.radians(value(deg))))
    near(acc, steady_lean_acceleration_m_s2(p, math.radians(value(deg))))
    (vss,) = grab(PHYSICS, r"it is ≈ NUM m/s at 3\.8°")
    lin = linearize(p)
    near(vss, (lin.B2 * lin.A43 - lin.A23 * lin.B4) / (lin.A22 * lin.B4)
         * math.sin(math.radians(3.8)), )


def test_paper_disturbance_mapping() -> None:
    cells = grab(PHYSICS, r"Table I \(NUM, NUM,\s+NUM\) N·m; \+20 kg \(NUM, NUM, NUM\) N·m")
    for printed, actual in zip(cells, (*paper_disturbance_to_physical(VehicleParams(), .5, .5, .5),
                                       *paper_disturbance_to_physical(
                                           VehicleParams().with_load(20.0), .5, .5, .5)),
                               strict=True):
        near(printed, actual)


def test_drive_and_imu_figures() -> None:
    from plant_emulator.drive import DriveParams
    from plant_emulator.imu import ACCEL_LSB_M_S2, ACCEL_RANGE_M_S2, RATE_LSB_RAD_S, ImuParams

    d = DriveParams()
    amps, kt, limit = grab(PHYSICS, r"Current_Limit × K_t = NUM A × NUM N·m/A = NUM N·m")
    assert (value(amps), value(kt)) == (d.current_limit_a, d.torque_constant_nm_per_a)
    near(limit, d.current_limit_a * d.torque_constant_nm_per_a)
    assert value(limit) == ControlConfig().torque_limit_nm
    (tau,) = grab(PHYSICS, r"first-order lag τ = NUM ms")
    assert value(tau) / 1e3 == d.time_constant_s
    (cpr,) = grab(PHYSICS, r"quantised to CPR = NUM counts")
    assert value(cpr) == d.counts_per_rev
    rate, bw = grab(PHYSICS, r"run internally at\s+NUM kHz, bandwidth NUM rad/s")
    assert (value(rate) * 1e3, value(bw)) == (d.pll_rate_hz, d.pll_bandwidth_rad_s)
    (step,) = grab(PHYSICS, r"moves the estimate by ki·T ≈ NUM turn/s")
    ki = (2 * d.pll_bandwidth_rad_s) ** 2 / 4
    near(step, ki / d.pll_rate_hz / d.counts_per_rev)
    (mount,) = grab(PHYSICS, r"midpoint, default NUM m up\)")
    assert value(mount) == ImuParams().mount_z_m
    rng, grange, rlsb, glsb = grab(PHYSICS, r"MM7\.10 frame range \(±NUM °/s,\s+±NUM g\) and "
                                            r"rounding to the CAN resolution \(NUM °/s, NUM g")
    near(rng, math.degrees(ImuParams().rate_range_rad_s))
    near(grange, ACCEL_RANGE_M_S2 / 9.80665)
    near(rlsb, math.degrees(RATE_LSB_RAD_S))
    near(glsb, ACCEL_LSB_M_S2 / 9.80665)
    stop, stop_deg = grab(PHYSICS, r"`pitch_stop_rad` \(default NUM rad ≈ NUM°\)")
    near(stop_deg, math.degrees(value(stop)))
    from plant_emulator.dynamics import Vehicle

    assert value(stop) == inspect.signature(Vehicle).parameters["pitch_stop_rad"].default


def _call_defaults(block: str, name: str) -> dict[str, str]:
    """keyword=default pairs of ``name(...)`` in the API block (numbers only)."""
    found = re.search(rf"{name}\(([^)]*)\)", block)
    assert found, name
    return {k: v for k, v in re.findall(r"(\w+)=([\w.+/-]+)", found.group(1))}


def test_api_block_states_the_dataclass_defaults() -> None:
    from plant_emulator.bench import bench_plant
    from plant_emulator.drive import DriveParams
    from plant_emulator.dynamics import Vehicle
    from plant_emulator.imu import ImuParams

    block = PHYSICS.partition("## API")[2]
    checked = 0
    for name, cls in (("VehicleParams", VehicleParams), ("DriveParams", DriveParams),
                      ("ImuParams", ImuParams), ("bench_plant", bench_plant),
                      (r"Vehicle", Vehicle), (r"veh\.set_state", Vehicle.set_state),
                      (r"veh\.step", Vehicle.step)):
        params = inspect.signature(cls).parameters
        for key, printed in _call_defaults(block, name).items():
            default = params[key].default
            if printed in ("None", "True", "False", "inf"):
                assert str(default) == printed, (name, key)
            elif "/" in printed:
                num, den = printed.split("/")
                assert default == pytest.approx(float(num) / float(den)), (name, key)
            else:
                assert default == float(printed), (name, key, printed, default)
            checked += 1
    assert checked >= 38
    friction, axle = grab(PHYSICS, r"\(`ground_friction`, default NUM\).*?\(`axle_friction`, "
                                   r"default NUM\)".replace(".*?", "(?s:.*?)"))
    assert (value(friction), value(axle)) == (VehicleParams().ground_friction,
                                              VehicleParams().axle_friction)
    (sub,) = grab(PHYSICS, r"\(`Vehicle\.step\(C_L, C_R, dt, substeps=NUM\)`")
    assert value(sub) == inspect.signature(Vehicle.step).parameters["substeps"].default


# ---------------------------------------------------------------- fixed_point.md


def test_q_formats() -> None:
    from firmware_py.fixed import qmath as q

    r24, res24 = grab(FIXED, r"\| \*\*Q8\.24\*\* \| ±NUM, NUM·10⁻⁸ \|")
    r16, res16 = grab(FIXED, r"\| \*\*Q16\.16\*\* \| ±NUM, NUM·10⁻⁵ \|")
    near(r24, q.Q_MAX / 2**24)
    near(res24, 2**-24 / 1e-8)
    near(r16, q.Q_MAX / 2**16)
    near(res16, 2**-16 / 1e-5)
    (g,) = grab(FIXED, r"accelerations \[m/s²\] \(so ±NUM g\)")
    near(g, 128 / 9.80665)
    n_tables, entries, size, kb = grab(FIXED, r"tables NUM × NUM entries × NUM B ≈ NUM KB")
    assert value(entries) == len(q.SIN_TABLE) == len(q.ATAN_TABLE) == (1 << q.TABLE_BITS) + 1
    near(kb, value(n_tables) * value(entries) * value(size) / 1000)
    turns, lsb = grab(FIXED, r"(?s)±128 rad \(NUM turns from release\).*?dt below one LSB "
                             r"\(NUM·10⁻⁸ s\)")
    assert int(value(turns)) == int(128 / (2 * math.pi))
    near(lsb, 2**-24 / 1e-8)
    k6, dil = grab(FIXED, r"K6 ≥ NUM N·m·s/rad, a dilation bound\s+≥ NUM\)")
    from firmware_py.fixed.step import FixedControlStep

    with pytest.raises(ValueError, match="k6_nm_s_rad"):
        FixedControlStep(ControlConfig(k6_nm_s_rad=value(k6)), "fwnn")
    FixedControlStep(ControlConfig(k6_nm_s_rad=value(k6) - 1.0), "fwnn")
    assert value(dil) == 128


def test_stated_table_bounds_are_the_asserted_ones() -> None:
    from firmware_py.fixed import qmath as q

    e, s, a = (grab(FIXED, r"linear interpolation; >> n \| ≤ NUM·10⁻⁶ absolute")
               + grab(FIXED, r"linear interpolation \| ≤ NUM·10⁻⁶ \|")
               + grab(FIXED, r"linear interpolation \| ≤ NUM·10⁻⁶ rad \|"))
    assert (value(e) * 1e-6, value(s) * 1e-6, value(a) * 1e-6) == pytest.approx(
        (q.EXP_ERROR_BOUND, q.SIN_ERROR_BOUND, q.ATAN_ERROR_BOUND))


def test_half_an_lsb() -> None:
    (half,) = grab(FIXED, r"plus half an LSB of Q8\.24 \(NUM·10⁻⁸\)")
    near(half, 2**-25 / 1e-8)


def test_error_analysis_figures() -> None:
    e, s, a, amax = grab(FIXED, r"(?s)\(ln 2\)² → NUM·10⁻⁷ relative.*?\|sin″\| ≤ 1 → "
                                r"NUM·10⁻⁶\.\s+atan: h = 1/256, max\|atan″\| = NUM → NUM·10⁻⁶")[:4]
    near(e, math.log(2) ** 2 / 8 / 256**2 / 1e-7)
    near(s, (math.pi / 512) ** 2 / 8 / 1e-6)
    near(a, 3 * math.sqrt(3) / 8)  # max |d²/dx² atan x| on [0, 1], at x = 1/√3
    near(amax, 3 * math.sqrt(3) / 8 / 8 / 256**2 / 1e-6)


def test_table_errors_as_measured() -> None:
    """The "Tested" column: the worst error over the grids of tests/test_fixed_qmath.py."""
    import random

    from firmware_py.fixed import qmath as q

    one = 1 << 24
    exp_err = max(abs(q.exp_neg(q.to_q(i * 5e-4, 24)) / one - math.exp(-i * 5e-4))
                  for i in range(0, 40001))
    sin_err = 0.0
    for i in range(-30000, 30001):
        x = i * 2.5e-4
        qa = q.to_q(x, 24)
        sin_err = max(sin_err, abs(q.sin24(qa) / one - math.sin(x)),
                      abs(q.cos24(qa) / one - math.cos(x)))
    rng = random.Random(3)
    atan_err = 0.0
    for _ in range(20000):
        y, x = rng.uniform(-20.0, 20.0), rng.uniform(-20.0, 20.0)
        atan_err = max(atan_err, abs(q.atan2_24(q.to_q(y, 24), q.to_q(x, 24)) / one
                                     - math.atan2(y, x)))
    m_exp, m_sin, m_atan = (grab(FIXED, r"\| NUM·10⁻7 over q ∈ \[0, 20\] \|".replace("⁻7", "⁻⁷"))
                            + grab(FIXED, r"\| NUM·10⁻⁶ over ±7\.5 rad \|")
                            + grab(FIXED, r"\| NUM·10⁻⁶ rad, all octants \|"))
    near(m_exp, exp_err / 1e-7)
    near(m_sin, sin_err / 1e-6)
    near(m_atan, atan_err / 1e-6)

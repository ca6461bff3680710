"""The numbers of docs/safety.md, can.md, conventions.md, processes.md, faults.md, deployment.md
and README.md that the code can recompute, parsed out of the pages and compared with what the
code computes now (within the printed precision).

A doc edit or a code change that makes a page and the code disagree fails here. Measured figures
(runs, campaigns, benchmarks) are not checked here: the pages state the command that printed
them (e.g. ``python tools/ridethrough_figures.py`` for safety.md's ride-through table).
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
from tool_module import load_tool

from etwrv_can.busguard import configured_bus_load, configured_frames
from etwrv_can.busload import bus_load, frame_bits
from firmware_py.agreement import AgreementCheck, max_axle_accel_m_s2
from firmware_py.control.config import ControlConfig
from firmware_py.predictor import nominal_model, wheel_rate_kalman_gain
from firmware_py.safety import LifeState, SafetyConfig
from firmware_py.tiltback import TiltBackConfig
from plant_emulator.linearize import linearize
from plant_emulator.params import MassProperties, VehicleParams

ROOT = Path(__file__).resolve().parents[1]
G = 9.80665
PERIOD_S = 0.002  # 500 Hz, AppConfig.rate_hz's default (checked below)


def page(name: str) -> str:
    """A page with every run of white space (line wraps included) made one space."""
    return re.sub(r"\s+", " ", (ROOT / name).read_text(encoding="utf-8"))


def grab(text: str, pattern: str, n: int = 1) -> list[str]:
    """The ``n`` groups of the one match of ``pattern`` (regex on the normalised page)."""
    found = re.findall(pattern, text)
    assert len(found) >= 1, f"wording not found: {pattern!r}"
    groups = found[0] if isinstance(found[0], tuple) else (found[0],)
    assert len(groups) == n, pattern
    return list(groups)


def printed(doc: str, value: float, tol: float | None = None) -> None:
    """``doc`` (a number as printed) equals ``value`` rounded to the printed decimals."""
    doc = doc.replace("−", "-").replace(",", "")
    decimals = len(doc.split(".")[1]) if "." in doc else 0
    bound = tol if tol is not None else 0.5 * 10.0 ** -decimals + 1e-9
    assert abs(float(doc) - value) <= bound, f"doc says {doc}, the code gives {value:.6g}"


def params(load_kg: float = 0.0, friction: float | None = None) -> VehicleParams:
    base = VehicleParams(load_mass_kg=load_kg)
    if friction is None:
        return base
    return VehicleParams(load_mass_kg=load_kg, ground_friction=friction)


def pole(load_kg: float) -> float:
    return math.sqrt(linearize(params(load_kg)).A43)


def prediction_error_deg(t_s: float, lam: float, e_w0: float = 0.005, delta: float = 0.5) -> float:
    """safety.md's open-loop pitch error without the IMU (e_θ0 = 0)."""
    return math.degrees(e_w0 / lam * math.sinh(lam * t_s)
                        + delta / lam ** 2 * (math.cosh(lam * t_s) - 1.0))


def time_to_deg(limit_deg: float, lam: float) -> float:
    lo, hi = 0.0, 5.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if prediction_error_deg(mid, lam) < limit_deg else (lo, mid)
    return 0.5 * (lo + hi)


def fig3_params() -> VehicleParams:
    return VehicleParams(load_mass_kg=20.0, ground_friction=0.03)


def fig3_disturbance_torque_nm() -> float:
    """|C_θ| that holds fig3's f2 = f4 = 0.5 in steady state (v̇ = ω̇_p = 0, linearised)."""
    lin = linearize(fig3_params())
    _theta, c = np.linalg.solve([[lin.A23, lin.B2], [lin.A43, lin.B4]], [-0.5, -0.5])
    return abs(float(c))


def capture_deg(c_free_nm: float) -> float:
    lin = linearize(fig3_params())
    return math.degrees(abs(lin.B4) * c_free_nm / lin.A43)


# ---- docs/safety.md -------------------------------------------------------------------------

def test_safety_linearisation_pole_growth_and_capture_region() -> None:
    text = page("docs/safety.md")
    a0, a20, a40 = grab(text, r"A43 = ([\d.]+) s⁻² no load, ([\d.]+) at \+20 kg, ([\d.]+) at "
                              r"\+40 kg", 3)
    printed(a0, linearize(params(0)).A43)
    printed(a20, linearize(params(20)).A43)
    printed(a40, linearize(params(40)).A43)
    lam, tau, l20, l40 = grab(text, r"λ = √A43 = ([\d.]+) s⁻¹ \(τ = ([\d.]+) s\) without load, "
                                    r"([\d.]+) at \+20 kg, ([\d.]+) at \+40 kg", 4)
    printed(lam, pole(0))
    printed(tau, 1.0 / pole(0))
    printed(l20, pole(20))
    printed(l40, pole(40))
    cycle, g15, g100, g200, g500 = grab(
        text, r"×([\d.]+) per 2 ms cycle, ×([\d.]+) in 15 ms, ×([\d.]+) in 100 ms, ×([\d.]+) in "
              r"200 ms, ×([\d.]+) in 500 ms", 5)
    for doc, t in ((cycle, PERIOD_S), (g15, 0.015), (g100, 0.1), (g200, 0.2), (g500, 0.5)):
        printed(doc, math.exp(pole(0) * t))
    # Torque authority: |B4|·C_free/A43 on fig3's vehicle.
    total = 2.0 * ControlConfig().torque_limit_nm
    printed(grab(text, r"C_θ ≤ (\d+) N·m")[0], total)
    rest, dist, need, free = grab(
        text, r"([\d.]+)° at rest with no disturbance \(C_free = \d+ N·m\), ([\d.]+)° under "
              r"fig3's disturbance, which needs ≈ (\d+) N·m of the \d+ \(C_free = (\d+) N·m;", 4)
    printed(rest, capture_deg(total))
    printed(need, fig3_disturbance_torque_nm())
    printed(free, total - fig3_disturbance_torque_nm())
    printed(dist, capture_deg(total - fig3_disturbance_torque_nm()))


def test_safety_prediction_error_without_the_imu_and_the_intervals() -> None:
    text = page("docs/safety.md")
    cfg = SafetyConfig()
    lam0, lam40 = pole(0), pole(40)
    d, ew = grab(text, r"δ the model error left \(taken as ([\d.]+) rad/s².*?e_ω0 = ([\d.]+) rad/s",
                 2)
    assert (float(d), float(ew)) == (0.5, 0.005)  # the values prediction_error_deg assumes
    printed(grab(text, r"At λ = ([\d.]+):")[0], lam0)
    for doc, t_ms in re.findall(r"([\d.]+)° after (\d+) ms", text):
        printed(doc, prediction_error_deg(int(t_ms) / 1000.0, lam0))
    assert len(re.findall(r"([\d.]+)° after (\d+) ms", text)) == 5
    one, one40, cap, cap40 = grab(
        text, r"1° is reached after ([\d.]+) s \(([\d.]+) s at \+40 kg\) and the capture limit of "
              r"[\d.]+° after ([\d.]+) s \(([\d.]+) s at \+40 kg\)", 4)
    printed(one, time_to_deg(1.0, lam0))
    printed(one40, time_to_deg(1.0, lam40))
    cap_deg = float(grab(text, r"the capture limit of ([\d.]+)°")[0])
    printed(str(cap_deg), capture_deg(2 * ControlConfig().torque_limit_nm
                                      - fig3_disturbance_torque_nm()))
    printed(cap, time_to_deg(cap_deg, lam0))
    printed(cap40, time_to_deg(cap_deg, lam40))
    printed(grab(text, r"`imu_ride_through_s` = ([\d.]+) s")[0], cfg.imu_ride_through_s)
    assert prediction_error_deg(cfg.imu_ride_through_s, lam0) < 1.0  # "better than 1°"
    printed(grab(text, r"`encoder_ride_through_s` = ([\d.]+) s")[0], cfg.encoder_ride_through_s)
    drift, after, dv = grab(text, r"δ_v·T: ([\d.]+) m/s after ([\d.]+) s with δ_v = ([\d.]+) m/s²",
                            3)
    assert float(after) == cfg.encoder_ride_through_s
    printed(drift, float(dv) * cfg.encoder_ride_through_s)


def test_safety_imu_error_budget() -> None:
    text = page("docs/safety.md")
    cfg = SafetyConfig()
    budget, leak, pct, burst, cycles = grab(
        text, r"`imu_error_budget` (\d+) frames, leak ([\d.]+) per cycle, i\.e\. sustained errors "
              r"above ≈ (\d+) % of frames\) only judges the sensor's health: a (\d+)-frame burst "
              r"fits, a persistently corrupt IMU \(3 rejected frames a cycle, no leak\) fills it "
              r"within (\d+) cycles", 5)
    printed(budget, cfg.imu_error_budget)
    printed(leak, cfg.imu_error_leak_per_cycle)
    # One rejected frame every k cycles balances the leak: k = 1 + 1/leak cycles, 3 frames each.
    k = 1.0 + 1.0 / cfg.imu_error_leak_per_cycle
    printed(pct, 100.0 / (3.0 * k))
    assert int(burst) <= cfg.imu_error_budget
    # Every frame rejected: +3 a cycle (no leak in a cycle with errors); beyond the budget after
    printed(cycles, math.floor(cfg.imu_error_budget / 3.0) + 1)
    row = grab(text, r"above (\d+) \| DEGRADED \| a burst of (\d+) bad frames", 2)
    assert float(row[0]) == cfg.imu_error_budget and int(row[1]) == cfg.imu_error_budget + 1


def test_safety_late_samples_and_the_counter() -> None:
    text = page("docs/safety.md")
    lam0 = pole(0)
    e20, e30 = grab(text, r"gives ([\d.]+)° at 20 ms and ([\d.]+)° at 30 ms", 2)
    printed(e20, prediction_error_deg(0.020, lam0))
    printed(e30, prediction_error_deg(0.030, lam0))
    printed(grab(text, r"\*\*`max_age_s` = `imu_ride_through_s` = ([\d.]+) s\*\*")[0],
            SafetyConfig().imu_ride_through_s)
    ppm = grab(text, r"a sensor clock up to (\d+) ppm slow is absorbed")[0]
    import inspect

    from firmware_py.imu_reader import ImuReader
    tol = inspect.signature(ImuReader.__init__).parameters["clock_tolerance"].default
    printed(ppm, tol * 1e6)
    from etwrv_can.dbc import load_database
    bits = load_database().get_message_by_name("IMU_TX1").get_signal_by_name("MSG_CNT").length
    printed(grab(text, r"MSG_CNT has (\d+) bits")[0], bits)
    periods, ms = grab(text, r"the age is known only up to (\d+) periods \((\d+) ms at 500 Hz\)",
                       2)
    printed(periods, 2 ** bits - 1)
    printed(ms, (2 ** bits - 1) * PERIOD_S * 1000)
    alias = grab(text, r"a delay of (\d+) ms or more that starts at once")[0]
    printed(alias, 2 ** bits * PERIOD_S * 1000)
    lost = grab(text, r"the same as a gap with (\d+) samples lost, and its age aliases by (\d+) ms",
                2)
    assert int(lost[0]) == 2 ** bits and float(lost[1]) == float(alias)
    delays = grab(text, r"(\d+), (\d+) and (\d+) ms fell \(by the counter arithmetic their ages "
                        r"read as (\d+), (\d+) and (\d+) ms", 6)
    for delay, age in zip(delays[:3], delays[3:], strict=True):
        printed(age, int(delay) % int(alias))
    printed(grab(text, r"An 8-bit counter would carry the bound to ([\d.]+) s")[0],
            (2 ** 8 - 1) * PERIOD_S, tol=0.011)
    printed(grab(text, r"delays beyond (\d+) ms are outside")[0], float(ms))
    age = grab(text, r"age known up to (\d+) samples \((\d+) ms at 500 Hz\)", 2)
    assert (int(age[0]), float(age[1])) == (int(periods), float(ms))


def test_safety_speed_without_the_encoders_and_the_hold() -> None:
    text = page("docs/safety.md")
    cfg = SafetyConfig()
    fig3 = fig3_params()
    m11 = MassProperties.from_params(fig3).m11
    r = fig3.wheel_radius_m

    def f_v(b: float) -> float:
        return 2.0 * (b + fig3.axle_friction) / r ** 2

    bias, sep = grab(text, r"fig3's ([\d.]+) m/s² accelerometer bias is a ([\d.]+)° pitch bias", 2)
    from plant_emulator.scenario import load_scenario
    scen = load_scenario("fig3")
    printed(bias, abs(scen.imu_params().accel_bias_m_s2[0]))
    printed(sep, math.degrees(float(bias) / G))
    fv, b = grab(text, r"f_v = 2\(b \+ b_a\)/R² \(([\d.]+) N·s/m for fig3's b = ([\d.]+)\)", 2)
    assert float(b) == fig3.ground_friction
    printed(fv, f_v(fig3.ground_friction))
    fv2, vloss, m, creep = grab(
        text, r"f_v·v_loss/m11 = ([\d.]+)·([\d.]+)/([\d.]+) = ([\d.]+) m/s²", 4)
    printed(m, m11)
    printed(creep, float(fv2) * float(vloss) / m11)
    creep_b05, b_table = grab(text, r"([\d.]+) m/s² at Table I's b = ([\d.]+)\)", 2)
    printed(creep_b05, f_v(float(b_table)) * float(vloss) / m11)
    per_speed = grab(text, r"`encoder_creep_per_speed_1_s` = ([\d.]+) s⁻¹")[0]
    printed(per_speed, cfg.encoder_creep_per_speed_1_s)
    printed(per_speed, f_v(float(b_table)) / m11)  # "f_v/m11 at Table I's b = 0.05"
    printed(grab(text, r"\*\*`encoder_creep_m_s` = ([\d.]+) m/s\*\*")[0], cfg.encoder_creep_m_s)
    hold = cfg.encoder_creep_m_s / (cfg.encoder_creep_per_speed_1_s * float(vloss))
    printed(grab(text, r"0\.06 / \(0\.0146·v_loss\), \*\*([\d.]+) s\*\* from")[0], hold)
    printed(grab(text, r"the IMU-lost case's (\d+) s would let it reach ([\d.]+) m/s", 2)[0],
            cfg.degraded_hold_s)
    printed(grab(text, r"the IMU-lost case's \d+ s would let it reach ([\d.]+) m/s")[0],
            cfg.encoder_creep_per_speed_1_s * float(vloss) * cfg.degraded_hold_s)
    printed(grab(text, r"the hold is `degraded_hold_s` \((\d+) s\)")[0], cfg.degraded_hold_s)
    th, c, v, ramp, h, bound = grab(
        text, r"([\d.]+) \+ ([\d.]+)·\(([\d.]+) \+ ([\d.]+) \+ ([\d.]+)\) ≈ ([\d.]+) m/s", 6)
    assert float(th) == cfg.standstill_speed_m_s
    printed(c, float(fv2) * float(vloss) / m11)
    assert float(v) == float(vloss)
    printed(ramp, float(vloss) / cfg.stop_decel_m_s2)
    printed(h, hold, tol=0.2)  # the hold, rounded to whole seconds in the bound
    printed(bound, float(th) + float(c) * (float(v) + float(ramp) + float(h)))
    # The fault table restates the hold.
    dtab = grab(text, r"0\.06 m/s / \(0\.0146 s⁻¹·\\?\|v_loss\\?\|\) if shorter\) \| "
                      r"(\d+) s \(([\d.]+) s with the encoders lost at 0\.8 m/s\)", 2)
    printed(dtab[0], cfg.degraded_hold_s)
    printed(dtab[1], hold)
    printed(grab(text, r"`degraded_hold_s` \((\d+) s\), then SAFE")[0], cfg.degraded_hold_s)


def test_safety_rider_disable_and_stop() -> None:
    text = page("docs/safety.md")
    cfg = SafetyConfig()
    tc, still = grab(text, r"low-passed with ([\d.]+) s is below \*\*`standstill_speed_m_s` = "
                           r"([\d.]+) m/s\*\*", 2)
    printed(tc, cfg.standstill_time_constant_s)
    printed(still, cfg.standstill_speed_m_s)
    frac = grab(text, r"kinetic energy 1/(\d+) of that at 0\.8 m/s")[0]
    printed(frac, (0.8 / cfg.standstill_speed_m_s) ** 2)
    decel, ramp = grab(text, r"`stop_decel_m_s2` \(([\d.]+) m/s²\), hold the last yaw reference.*?"
                             r"\(([\d.]+) s from 0\.8 m/s\)", 2)
    printed(decel, cfg.stop_decel_m_s2)
    printed(ramp, 0.8 / cfg.stop_decel_m_s2)
    assert "standstill command after \\|v*\\| / 0.5 s" in text
    assert "(\\|v̂\\| low-passed < 0.05 m/s, command 0)" in text
    assert "\\|v\\| / 0.5 s of ramp" in text


def test_safety_wheel_imu_agreement_bound() -> None:
    text = page("docs/safety.md")
    c = ControlConfig()
    _a43, _b4, a23, b2 = nominal_model(c)
    total = 2.0 * c.torque_limit_nm
    amax = max_axle_accel_m_s2(a23, b2, total, c.fall_limit_rad)
    b2d, tot, a23d, sin_f, res = grab(
        text, r"\|v̇\| ≤ \|B2\|·100 \+ \|A23\|·sin 30° = ([\d.]+)·(\d+) \+ ([\d.]+)·([\d.]+) = "
              r"([\d.]+) m/s²", 5)
    printed(b2d, b2)
    printed(tot, total)
    printed(a23d, abs(a23))
    printed(sin_f, math.sin(c.fall_limit_rad))
    printed(res, amax)
    per, radius, noise = grab(text, r"i\.e\. ([\d.]+) rad/s of v/R per 2 ms period at R = ([\d.]+) "
                                    r"m, plus ([\d.]+) rad/s for the estimates' noise", 3)
    printed(radius, c.wheel_radius_m)
    printed(per, amax * PERIOD_S / c.wheel_radius_m)
    chk = AgreementCheck(c.wheel_radius_m, c.track_width_m, amax)
    printed(noise, chk.noise_rad_s)
    printed(grab(text, r"after (\d+) in a row the next sample is the new reference")[0],
            chk.resync_after)
    tab = grab(text, r"\(([\d.]+) rad/s per period \+ ([\d.]+) rad/s noise\)", 2)
    printed(tab[0], amax * PERIOD_S / c.wheel_radius_m)
    printed(tab[1], chk.noise_rad_s)
    # One Vel_Estimate of 0.5 turns/s at 0.8 m/s, against the per-wheel check's step.
    from firmware_py.odrive_client import OdriveClientConfig
    jump, step = grab(text, r"\(([−\-\d.]+) rad/s in one period, inside the per-wheel check's "
                            r"([\d.]+) rad/s\)", 2)
    printed(jump, 0.5 * 2 * math.pi - 0.8 / c.wheel_radius_m)
    occ = OdriveClientConfig(side="left", node_id=0)
    printed(step, occ.max_wheel_accel_rad_s2 * PERIOD_S + occ.wheel_rate_noise_rad_s)
    from firmware_py import app
    printed(grab(text, r"measured time since the last cycle, up to (\d+) periods\)")[0],
            app._DT_MAX_PERIODS)


def test_safety_observer_poles() -> None:
    text = page("docs/safety.md")
    c = ControlConfig()
    a43, _b4, a23, _b2 = nominal_model(c)

    def poles(q: float) -> list[float]:
        k = np.array(wheel_rate_kalman_gain(a43, a23, c.wheel_radius_m, PERIOD_S, q))
        f = np.array([[1.0 + PERIOD_S ** 2 * a43, PERIOD_S, 0.0], [PERIOD_S * a43, 1.0, 0.0],
                      [PERIOD_S * a23, 0.0, 1.0]])
        h = np.array([[0.0, -1.0, 1.0 / c.wheel_radius_m]])
        z = np.linalg.eigvals(f @ (np.eye(3) - np.outer(k, h)))
        return sorted((float(np.log(zi).real / PERIOD_S) for zi in z), reverse=True)

    q, p1, p2, p3 = grab(text, r"process noise ([\d.]+) \(observer poles ([−\-\d.]+), ([−\-\d.]+), "
                               r"([−\-\d.]+) s⁻¹\)", 4)
    import inspect
    default_q = inspect.signature(wheel_rate_kalman_gain).parameters["accel_noise"].default
    printed(q, default_q)
    for doc, value in zip((p3, p2, p1), poles(default_q), strict=True):
        printed(doc, value)
    found = re.findall(r"process noise ([\d.]+), ([\d.]+) and ([\d.]+) \(fastest observer poles "
                       r"([−\-\d.]+), ([−\-\d.]+) and ([−\-\d.]+) s⁻¹\)", text)
    assert len(found) == 1, "the faster observers' sentence"
    qs, ps = found[0][:3], found[0][3:]
    for qd, pd in zip(qs, ps, strict=True):
        printed(pd, min(poles(float(qd))))


def test_safety_fault_table_constants() -> None:
    text = page("docs/safety.md")
    cfg = SafetyConfig()
    c = ControlConfig()
    from firmware_py.odrive_client import OdriveClientConfig
    hb = OdriveClientConfig(side="left", node_id=0).heartbeat_timeout_s
    t, periods = grab(text, r"\| (\S+) s \(([\d.]+) heartbeat periods, "
                            r"`OdriveClientConfig\.heartbeat_timeout_s`\)", 2)
    printed(t, hb)
    printed(periods, hb / 0.1)  # the 100 ms heartbeat (docs/can.md, checked below)
    printed(grab(text, r"\\\|estimated θ_p\\\| > (\d+)°")[0], math.degrees(c.fall_limit_rad))
    printed(grab(text, r"clipped to ±`torque_limit_nm` \(wheel, (\d+) N·m\)")[0], c.torque_limit_nm)
    for doc in re.findall(r"`imu_ride_through_s` \(([\d.]+) s\)", text):
        printed(doc, cfg.imu_ride_through_s)
    for doc in re.findall(r"`encoder_ride_through_s` \(([\d.]+) s\)", text):
        printed(doc, cfg.encoder_ride_through_s)
    printed(grab(text, r"`degraded_hold_s` \((\d+) s\), then SAFE")[0], cfg.degraded_hold_s)
    tb = TiltBackConfig()
    frac, tot, hold, vmax, dec, rec, rec_dec = grab(
        text, r"posture torque above (\d+) % of (\d+) N·m for ([\d.]+) s, or the speed estimate "
              r"beyond the ([\d.]+) m/s command limit \| the speed command is capped at the "
              r"present speed and the cap lowered at ([\d.]+) m/s² \(balancing authority kept\); "
              r"released after ([\d.]+) s without either, at ([\d.]+) m/s²", 7)
    printed(frac, 100 * tb.torque_fraction)
    printed(tot, 2 * c.torque_limit_nm)
    printed(hold, tb.hold_s)
    printed(vmax, c.speed_cmd_limit_m_s * tb.speed_fraction)
    printed(dec, tb.cap_decel_m_s2)
    printed(rec, tb.recover_after_s)
    printed(rec_dec, tb.recover_m_s2)
    from plant_emulator.app import EmulatorConfig
    printed(grab(text, r"\(`--watchdog-timeout-s`, default ([\d.]+) s\)")[0],
            EmulatorConfig().watchdog_timeout_s)
    # Status bits and life states as the code numbers them.
    from firmware_py import signals
    for name in ("RIDER_WARNING", "PREDICTED", "TIMING", "IMPLAUSIBLE", "RX_ERROR"):
        assert int(grab(text, name + r" \((0x[0-9a-fA-F]+)")[0], 16) == getattr(
            signals, "FAULT_" + name), name
    for state in LifeState:
        assert int(grab(text, r"\| " + state.name + r" \((\d)\) \|")[0]) == int(state)
    from etwrv_can.dbc import load_database
    tilt = load_database().get_message_by_name("CTRL_STATUS").get_signal_by_name("TILTBACK")
    assert int(grab(text, r"CTRL_STATUS\.TILTBACK, bit (\d+) of the frame")[0]) == tilt.start


def test_safety_fault_table_bounds_and_timing_names() -> None:
    text = page("docs/safety.md")
    cfg = SafetyConfig()
    import inspect

    from etwrv_can.dbc import load_database
    from firmware_py.imu_reader import ImuReader
    skew = inspect.signature(ImuReader.__init__).parameters["max_skew_s"].default
    printed(grab(text, r"more than `max_skew_s` = ([\d.]+) ms apart")[0], 1000 * skew)
    assert "p.t += 0.003  # TX3 arrives 3 ms after TX1" in (ROOT / "tests/test_imu_protocol.py"
                                                              ).read_text(encoding="utf-8")
    raw_lines = (ROOT / "docs/safety.md").read_text(encoding="utf-8").splitlines()
    for row, value in (("IMU lost (IMU_TIMEOUT)", cfg.imu_ride_through_s),
                       ("encoders lost (ENCODER_TIMEOUT)", cfg.encoder_ride_through_s),
                       ("both sensors lost (IMU_TIMEOUT + ENCODER_TIMEOUT)",
                        max(cfg.imu_ride_through_s, cfg.encoder_ride_through_s))):
        line = next(ln for ln in raw_lines if ln.startswith("| " + row + " |"))
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", line.strip().strip("|"))]
        printed(re.match(r"([\d.]+) s", cells[3]).group(1), value)
    hb_ms = load_database().get_message_by_name("Axis0_Heartbeat").cycle_time
    printed(grab(text, r"\(≤ (\d+) ms heartbeat period after the error\)")[0], hb_ms)
    printed(grab(text, r"too_old \(older than ([\d.]+) s\)")[0], cfg.imu_ride_through_s)
    assert "aged (a sample older than half a period, carried forward)" in text
    from firmware_py import predictor
    assert "imu_sample_age_s >= 0.5 * self.period_s" in inspect.getsource(predictor)


def test_safety_realtime_under_hog_ranges_are_the_data_files() -> None:
    text = page("docs/safety.md")
    name = grab(text, r"\[data/(realtime-under-hog-[\d-]+\.txt)\]")[0]
    runs = re.findall(r"run \d+: exit (\d+), balanced (\w+), max\|pitch\| ([\d.]+) deg, faults "
                      r"\[\], deadline misses (\d+), load ([\d.]+)",
                      (ROOT / "docs/data" / name).read_text(encoding="utf-8"))
    ok, n = grab(text, r"\*\*(\d+) of (\d+) balanced, exit 0, no fault\*\*", 2)
    assert int(n) == len(runs) == 10
    assert int(ok) == sum(1 for r in runs if r[0] == "0" and r[1] == "True")
    p_lo, p_hi, m_lo, m_hi, l_lo, l_hi = grab(
        text, r"max \|pitch\| ([\d.]+)-([\d.]+)° \(fig3 in lockstep.*?\), (\d+)-(\d+) deadline "
              r"misses a run, 1-min load average ([\d.]+)-([\d.]+) beside the hogs", 6)
    pitch = [float(r[2]) for r in runs]
    misses = [int(r[3]) for r in runs]
    load = [float(r[4]) for r in runs]
    printed(p_lo, min(pitch))
    printed(p_hi, max(pitch))
    assert (int(m_lo), int(m_hi)) == (min(misses), max(misses))
    printed(l_lo, min(load))
    printed(l_hi, max(load), tol=0.051)


def test_safety_realtime_repeat_figures_are_the_data_file() -> None:
    """The "Late samples" paragraph's before/after figures of tools/realtime-repeat."""
    text = page("docs/safety.md")
    name = grab(text, r"\[data/(realtime-repeat-gap-imu-200ms-[\d-]+\.txt)\]")[0]
    before, after = (ROOT / "docs/data" / name).read_text(encoding="utf-8").split("# after:")
    pattern = (r"run \d+: exit 0, attempts \d, pass True, observed \w+, max\|pitch\| after "
               r"onset ([\d.]+) deg, speed RMS error ([\d.]+) m/s, saturated (\w+), .*?aged "
               r"(\d+), IMU age median before onset ([\d.]+) ms")
    b = [(float(p), float(v), sat == "True", int(a), float(age))
         for p, v, sat, a, age in re.findall(pattern, before)]
    a_ = [(float(p), float(v), sat == "True", int(a), float(age))
          for p, v, sat, a, age in re.findall(pattern, after)]
    nb, tb = grab(text, r"Before, (\d+) of (\d+) runs kept an apparent age", 2)
    bad = [r for r in b if r[2]]
    good = [r for r in b if not r[2]]
    assert (int(nb), int(tb)) == (len(bad), len(b)) == (2, 25)
    lo, hi = grab(text, r"an apparent age of ([\d.]+)-([\d.]+) ms for the whole run", 2)
    printed(lo, min(r[4] for r in bad))
    printed(hi, max(r[4] for r in bad))
    assert all(r[3] > 2000 for r in bad)
    a_lo, a_hi = grab(text, r"`aged` over 2000 against\s+(\d+)-(\d+) in the others", 2)
    assert (int(a_lo), int(a_hi)) == (min(r[3] for r in good), max(r[3] for r in good))
    p1, p2, p3 = grab(text, r"the vehicle to ([\d.]+)° and ([\d.]+)° with the\s+torque "
                            r"saturated \(([\d.]+)° at most in the \d+ others\)", 3)
    printed(p1, min(r[0] for r in bad))
    printed(p2, max(r[0] for r in bad))
    printed(p3, max(r[0] for r in good))
    n_ok, n_all, p_max, v_max = grab(
        text, r"After, (\d+) of (\d+) runs stayed within ([\d.]+)°,\s+none saturated, speed "
              r"RMS error at most ([\d.]+) m/s", 4)
    assert int(n_ok) == int(n_all) == len(a_) == 30 and not any(r[2] for r in a_)
    printed(p_max, max(r[0] for r in a_))
    printed(v_max, max(r[1] for r in a_), tol=0.0006)
    printed(grab(text, r"One of the 30 still read ([\d.]+) ms old")[0], max(r[4] for r in a_))


def test_safety_ride_through_table_names_its_command() -> None:
    """The measured table's caption names the command that prints its figures and its run."""
    text = page("docs/safety.md")
    assert re.search(r"`python tools/ridethrough_figures\.py` \(2026-\d\d-\d\d, at [0-9a-f]{7}",
                     text)
    assert (ROOT / "tools" / "ridethrough_figures.py").is_file()


# ---- docs/can.md, docs/deployment.md, README.md: the bus --------------------------------------

def test_can_bus_budget_from_the_dbc() -> None:
    text = page("docs/can.md")
    nom8, wc8, nom0, wc0 = grab(text, r"8 data bytes → (\d+) bits nominal, (\d+) bits with "
                                      r"worst-case stuffing; 0 bytes → (\d+)/(\d+)", 4)
    assert [int(x) for x in (nom8, wc8, nom0, wc0)] == [
        frame_bits(8), frame_bits(8, worst_case=True),
        frame_bits(0), frame_bits(0, worst_case=True)]
    frames = configured_frames(500.0)
    rate = {name: r for name, r, _ in frames}
    assert {dlc for _, _, dlc in frames} == {8}
    rows = {
        "Set_Input_Torque × 2": rate["Axis0_Set_Input_Torque"] + rate["Axis1_Set_Input_Torque"],
        "Get_Encoder_Estimates × 2": rate["Axis0_Get_Encoder_Estimates"]
        + rate["Axis1_Get_Encoder_Estimates"],
        "IMU TX1–TX3": rate["IMU_TX1"] + rate["IMU_TX2"] + rate["IMU_TX3"],
        "Heartbeat × 2": rate["Axis0_Heartbeat"] + rate["Axis1_Heartbeat"],
        "RIDER_CMD": rate["RIDER_CMD"], "CTRL_STATUS": rate["CTRL_STATUS"],
        "PLANT_TRUTH": rate["PLANT_TRUTH"],
    }
    per_frame = {"Set_Input_Torque × 2": "Axis0_Set_Input_Torque",
                 "Get_Encoder_Estimates × 2": "Axis0_Get_Encoder_Estimates",
                 "IMU TX1–TX3": "IMU_TX1", "Heartbeat × 2": "Axis0_Heartbeat"}
    for label, total in rows.items():
        hz, fps = grab(text, r"\| " + re.escape(label) + r" \| (\d+) Hz \| (\d+) \|", 2)
        printed(fps, total)
        printed(hz, rate[per_frame.get(label, label)])
    total = sum(rows.values())
    printed(grab(text, r"\| total \| \| (\d+) \|")[0], total)
    for label, bitrate in (("250 kbit/s (ODrive default)", 250e3), ("500 kbit/s", 500e3),
                           ("1 Mbit/s", 1e6)):
        nom, wc = grab(text, r"\| " + re.escape(label) + r" \| ([\d.]+) % \| ([\d.]+) % \|", 2)
        printed(nom, 100 * configured_bus_load(500.0, bitrate, worst_case=False))
        printed(wc, 100 * configured_bus_load(500.0, bitrate))
    no_truth = [(r, d) for name, r, d in frames if name != "PLANT_TRUTH"]
    printed(grab(text, r"without the debug truth frame still (\d+) %")[0],
            100 * bus_load(no_truth, 500e3))
    truth100 = [(100.0 if name == "PLANT_TRUTH" else r, d) for name, r, d in frames]
    printed(grab(text, r"at 100 Hz it alone pushed the 1 Mbit/s worst case over 50 % "
                       r"\(([\d.]+) %\)")[0], 100 * bus_load(truth100, 1e6, worst_case=True))
    low, high = grab(text, r"IMU and encoder estimates at 250 Hz \((\d+) % / (\d+) %\)", 2)
    printed(low, 100 * configured_bus_load(250.0, 500e3, worst_case=False))
    printed(high, 100 * configured_bus_load(250.0, 500e3))


def test_bus_load_restated_in_deployment_processes_and_readme() -> None:
    frames = configured_frames(500.0)
    total = sum(r for _, r, _ in frames)
    dep = page("docs/deployment.md")
    fps, l1, w1, l5, w5 = grab(dep, r"The 500 Hz loop puts (\d+) frames/s on the bus: (\d+) % load "
                                    r"at 1 Mbit/s \(([\d.]+) % with worst-case bit stuffing\), "
                                    r"(\d+) % \(([\d.]+) %\) at 500 kbit/s", 5)
    printed(fps, total)
    printed(l1, 100 * configured_bus_load(500.0, 1e6, worst_case=False))
    printed(w1, 100 * configured_bus_load(500.0, 1e6))
    printed(l5, 100 * configured_bus_load(500.0, 500e3, worst_case=False))
    printed(w5, 100 * configured_bus_load(500.0, 500e3))
    proc = page("docs/processes.md")
    per, kbit, wc5, wc1 = grab(
        proc, r"~([\d.]+) frames per cycle → (\d+) kbit/s worst-case stuffed at 500 Hz "
              r"\(the DBC's budget, [^)]*\): the frame mix does \*\*not\*\* fit a 500 kbit/s "
              r"bus \(([\d.]+) %\), it takes ([\d.]+) % of 1 Mbit/s", 4)
    printed(per, total / 500.0)
    bits = sum(r * frame_bits(d, worst_case=True) for _, r, d in frames)
    printed(kbit, bits / 1000.0)
    printed(wc5, 100 * bits / 500e3)
    printed(wc1, 100 * bits / 1e6)


def test_can_message_table_against_the_dbc() -> None:
    """IDs, DLCs, cycle times and every `SIGNAL start/length` of docs/can.md's message table."""
    from etwrv_can.dbc import load_database
    db = load_database()
    lines = [ln for ln in (ROOT / "docs/can.md").read_text(encoding="utf-8").splitlines()
             if ln.startswith("| 0x") or ln.startswith("| `n<<5")]
    checked = 0
    for ln in lines:
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", ln.strip().strip("|"))]
        ident, name = cells[0], cells[1]
        if "–" in ident or "," in name:  # a range of rarely used frames
            continue
        msg = db.get_message_by_name(("Axis0_" if ident.startswith("`n") else "") + name)
        if ident.startswith("0x"):
            assert int(ident, 16) == msg.frame_id, name
        else:
            assert int(re.search(r"0x([0-9A-F]+)`", ident).group(1), 16) == msg.frame_id & 0x1F
        assert int(cells[2]) == msg.length, name
        cyc = re.match(r"(\d+) ms", cells[4])
        if cyc:
            assert int(cyc.group(1)) == msg.cycle_time, name
        for sig, start, length in re.findall(r"\b([A-Z][A-Za-z_]*) (\d+)/(\d+)", cells[5]):
            names = {x.name for x in msg.signals}
            s = msg.get_signal_by_name(sig if sig in names else sig + "_Flag")
            assert (s.start, s.length) == (int(start), int(length)), (name, sig)
            checked += 1
        for sig, scale in re.findall(r"\b([A-Z][A-Z_]+) \d+/\d+ s ×([\d.]+)", cells[5]):
            assert msg.get_signal_by_name(sig).scale == float(scale), (name, sig)
    assert checked >= 25
    text = page("docs/can.md")
    status = db.get_message_by_name("CTRL_STATUS")
    overrun = status.get_signal_by_name("OVERRUN_CNT").length
    for doc in re.findall(r"saturat\w* at (\d+)", text):
        assert int(doc) == 2 ** overrun - 1
    from firmware_py import signals
    assert 1 << int(grab(text, r"RIDER_WARNING \(FAULT_CODE bit (\d+)\)")[0]) == \
        signals.FAULT_RIDER_WARNING
    assert int(grab(text, r"has its own status bit, TILTBACK \(bit (\d+)\)")[0]) == \
        status.get_signal_by_name("TILTBACK").start
    speed = db.get_message_by_name("RIDER_CMD").get_signal_by_name("SPEED_CMD")
    assert float(grab(text, r"SPEED_CMD 0/16 s ×0\.001 m/s \[±(\d+)\]")[0]) == speed.maximum == \
        -speed.minimum
    hb = db.get_message_by_name("Axis0_Heartbeat").cycle_time
    assert f"heartbeats at {1000 // hb} Hz" in page("docs/processes.md")
    # Node IDs: 0…10 from the template, node 11 would hit the IMU frames.
    imu_lo = db.get_message_by_name("IMU_TX1").frame_id
    last, bad, lo, hi = grab(text, r"any node 0…(\d+) from node 0's layouts, changing only the "
                                   r"arbitration ID\. Node (\d+) "
                                   r"\((0x[0-9A-F]+)–(0x[0-9A-F]+)\)", 4)
    assert (int(last) + 1) << 5 <= imu_lo <= ((int(last) + 1) << 5 | 0x1F)
    assert int(bad) == int(last) + 1 and int(lo, 16) == int(bad) << 5
    assert int(hi, 16) == int(bad) << 5 | 0x1F


def test_can_imu_scaling_and_crc() -> None:
    from etwrv_can.crc import crc8_sae_j1850
    from etwrv_can.dbc import load_database
    text = page("docs/can.md")
    imu1 = load_database().get_message_by_name("IMU_TX1")
    rate = imu1.get_signal_by_name("YAW_RATE")
    acc = imu1.get_signal_by_name("AY")
    temp = imu1.get_signal_by_name("TEMPERATURE")
    lsb, off, lo, hi = grab(text, r"unsigned 16 bit × ([\d.]+) °/s, offset ([−\-\d.]+) \(range "
                                  r"([−\-\d.]+)…([\d.]+);", 4)
    assert (float(lsb), float(off.replace("−", "-"))) == (rate.scale, rate.offset)
    printed(lo, rate.offset)
    printed(hi, rate.offset + rate.scale * 0xFFFE)
    alsb, aoff = grab(text, r"unsigned 16 bit × ([\d.]+) g, offset ([−\-\d.]+)", 2)
    assert acc.scale == pytest.approx(float(alsb) * G, rel=1e-9) or acc.scale == float(alsb)
    assert acc.offset == pytest.approx(float(aoff.replace("−", "-")) * G, rel=1e-6) \
        or acc.offset == float(aoff.replace("−", "-"))
    assert float(grab(text, r"Temperature: (\d+) bit, offset ([−\-\d]+) °C", 2)[1]
                 .replace("−", "-")) == temp.offset
    poly, init, xorout, check = grab(text, r"poly (0x[0-9A-F]+), init (0x[0-9A-F]+), xorout "
                                           r"(0x[0-9A-F]+), not reflected; "
                                           r"check\(\"123456789\"\) = (0x[0-9A-F]+)", 4)
    assert crc8_sae_j1850(b"123456789", 9) == int(check, 16)
    import inspect

    from etwrv_can import crc
    src = inspect.getsource(crc)
    for value in (poly, init, xorout):
        assert value in src or value.lower() in src, value


def test_can_codec_cycle_cost_is_the_tables_sum() -> None:
    text = page("docs/can.md")
    table = {}
    for row in re.findall(r"\| (IMU_TX1|Get_Encoder_Estimates|Set_Input_Torque) \| ([\d.]+) \| "
                          r"([\d.]+) \|", text):
        table[row[0]] = (float(row[1]), float(row[2]))
    total, imu, enc, tq = grab(text, r"costs ≈ ([\d.]+) µs of codec time by the table "
                                     r"\(3 × ([\d.]+) \+ 2 × ([\d.]+) \+ 2 × ([\d.]+);", 4)
    assert float(imu) == table["IMU_TX1"][1] and float(enc) == table["Get_Encoder_Estimates"][1]
    assert float(tq) == table["Set_Input_Torque"][0]
    printed(total, 3 * float(imu) + 2 * float(enc) + 2 * float(tq), tol=0.05)
    rows = re.findall(r"\| ([A-Za-z_0-9]+) \| ([\d.]+) \| ([\d.]+) \| ([\d.]+) \| ([\d.]+) \| "
                      r"([\d.]+) \| ([\d.]+) \| ([\d.]+) \|", text)
    assert len(rows) == 6
    for row in rows:
        oe, od, ce, cd, os_, cs, _ratio = (float(x) for x in row[1:])
        printed(row[5], oe + od, tol=0.011)  # ours e+d
        printed(row[6], ce + cd, tol=0.011)
        printed(row[7], cs / os_, tol=0.051)


def test_can_emulator_defaults() -> None:
    text = page("docs/can.md")
    import inspect

    from plant_emulator.odrive_axis import OdriveAxisEmulator
    src = inspect.getsource(OdriveAxisEmulator)
    reboot = grab(text, r"`reboot_time_s` \(default ([\d.]+) s")[0]
    assert re.search(r"reboot_time_s: float = " + re.escape(reboot), src) or \
        re.search(r"reboot_time_s\s*=\s*" + re.escape(reboot), src), reboot


# ---- docs/conventions.md, docs/processes.md, docs/deployment.md, README.md --------------------

def test_conventions_signs_and_the_torque_limit() -> None:
    text = page("docs/conventions.md")
    for load in (0.0, 20.0, 40.0):
        for b in (0.0, 0.03, 0.05):
            lin = linearize(params(load, b))
            for name, op in re.findall(r"`(A\d\d|B\d) ([≤<>])", text):
                value = getattr(lin, name)
                ok = {"≤": value <= 0, "<": value < 0, ">": value > 0}[op]
                assert ok, (name, op, value, load, b)
    assert len(re.findall(r"`(A\d\d|B\d) ([≤<>])", text)) == 7
    from plant_emulator.drive import DriveParams
    kt, ilim, tlim = grab(text, r"default torque constant ([\d.]+) N·m/A, current limit ([\d.]+) A "
                                r"→ (\d+) N·m per wheel", 3)
    d = DriveParams()
    printed(kt, d.torque_constant_nm_per_a)
    printed(ilim, d.current_limit_a)
    printed(tlim, d.torque_constant_nm_per_a * d.current_limit_a)
    assert d.torque_constant_nm_per_a * d.current_limit_a == ControlConfig().torque_limit_nm


def test_processes_defaults_and_derived_figures() -> None:
    text = page("docs/processes.md")
    from firmware_py import app
    from firmware_py.app_config import AppConfig
    from plant_emulator.app import EmulatorConfig
    a, s, e = AppConfig(), SafetyConfig(), EmulatorConfig()
    flags = {"--rate-hz": a.rate_hz, "--left-node": a.left_node, "--right-node": a.right_node,
             "--left-direction": a.left_direction, "--right-direction": a.right_direction,
             "--status-rate-hz": a.status_rate_hz, "--sync-timeout-s": a.sync_timeout_s,
             "--arming-timeout-s": s.arming_timeout_s, "--vel-limit-turns-s": a.vel_limit_turns_s,
             "--watchdog-timeout-s": e.watchdog_timeout_s,
             "--lockstep-timeout-s": e.lockstep_timeout_s,
             "--stand-timeout-s": e.stand_timeout_s, "--tail-s": e.tail_s}
    for flag, value in flags.items():
        printed(grab(text, r"\[" + flag + r" ([\d.]+)\]")[0], value)
    printed(grab(text, r"No marker for `--sync-timeout-s` of wall time \(default (\d+) s\)")[0],
            a.sync_timeout_s)
    printed(grab(text, r"the controller waits `--sync-timeout-s` \((\d+) s of wall time\)")[0],
            a.sync_timeout_s)
    printed(grab(text, r"by default `SafetyConfig`'s ([\d.]+) s each")[0], s.imu_ride_through_s)
    assert s.imu_ride_through_s == s.encoder_ride_through_s
    gain, lim, cap, dflt = grab(text, r"with the default vel_gain 1/(\d) N·m/\(turn/s\) a (\d+) "
                                      r"turns/s limit caps the torque at ([\d.]+) N·m, so the "
                                      r"default is (\d+) turns/s", 4)
    from plant_emulator.drive import DriveParams
    printed("1", DriveParams().vel_gain_nm_per_turn_s * float(gain), tol=1e-9)
    printed(cap, float(lim) / float(gain))
    printed(dflt, a.vel_limit_turns_s)
    assert a.vel_limit_turns_s / float(gain) > ControlConfig().torque_limit_nm
    rows, secs = grab(text, r"a new trace block of ([\d ]+) rows \((\d+) s at 500 Hz\)", 2)
    printed(rows.replace(" ", ""), app._TRACE_CHUNK)
    printed(secs, app._TRACE_CHUNK * PERIOD_S)
    import inspect
    alloc = (ROOT / "tests/test_app_allocation.py").read_text(encoding="utf-8")
    n1, n2 = grab(text, r"after a warm-up, ([\d ]+) whole cycles in RUNNING.*?and ([\d ]+) cycles "
                        r"with every third IMU sample missing", 2)
    assert f"N_CYCLES = {int(n1.replace(' ', '')):_}" in alloc
    assert f"net_blocks(gappy, {int(n2.replace(' ', ''))}," in alloc
    proto = (ROOT / "tests/test_lockstep_protocol.py").read_text(encoding="utf-8")
    ms = grab(text, r"with a controller that sleeps (\d+) ms in every control step")[0]
    assert f"{int(ms) / 1000}" in proto or f"{int(ms)}e-3" in proto, ms
    hb, truth = grab(text, r"heartbeats at (\d+) Hz, plant truth at (\d+) Hz", 2)
    from etwrv_can.dbc import load_database
    db = load_database()
    assert int(hb) == 1000 // db.get_message_by_name("Axis0_Heartbeat").cycle_time
    assert int(truth) == 1000 // db.get_message_by_name("PLANT_TRUTH").cycle_time
    from etwrv_can import ids
    sync = grab(text, r"SIM_SYNC \((0x[0-9A-F]+), the sample number\)")[0]
    assert int(sync, 16) == ids.SIM_SYNC_ID
    cyc = db.get_message_by_name("CTRL_STATUS").get_signal_by_name("CYCLE_CNT").length
    assert int(grab(text, r"CYCLE_CNT = k \(mod (\d+)\)")[0]) == 2 ** cyc
    from firmware_py.loop import FixedStepLoop, apply_realtime_setup
    from plant_emulator import app as emu_app
    rt = inspect.signature(apply_realtime_setup).parameters
    c_prio, e_prio = grab(text, r"SCHED_FIFO \(controller (\d+), emulator (\d+)\)", 2)
    assert int(c_prio) == rt["priority"].default
    assert int(e_prio) == inspect.signature(emu_app.apply_realtime_priority).parameters[
        "priority"].default
    printed(grab(text, r"mlockall and (\d+) µs timer slack")[0],
            rt["timer_slack_ns"].default / 1000)
    printed(grab(text, r"an emulator stall longer than (\d+) ms pauses the plant")[0],
            1000 * emu_app.MAX_CATCH_UP_S)
    margin = inspect.signature(FixedStepLoop.__init__).parameters["deadline_margin"].default
    printed(grab(text, r"no sample within ([\d.]+) periods of the last cycle")[0], 1.0 + margin)
    quiet, n_row = grab(text, r"then (\d+) ms after (\d+) in a row\) the emulator takes frames", 2)
    printed(quiet, 1000 * e.stand_step_s)
    assert "missed_in_a_row < " + n_row in inspect.getsource(emu_app.EmulatorApp)
    printed(grab(text, r"until the bus has been quiet for (\d+) ms before it goes on")[0],
            1000 * e.stand_step_s)
    from etwrv_can import cliargs
    assert grab(text, r"a node beyond 0\.\.(\d+)")[0] == "63"
    assert "NODE_ID = int_range(0, 63)" in inspect.getsource(cliargs)
    assert "Rewritten every second while running" in text and a.flush_interval_s == 1.0
    wait = inspect.signature(FixedStepLoop.__init__).parameters["wait_interval_s"].default
    printed(grab(text, r"CTRL_STATUS \(INIT\) goes out every ([\d.]+) s")[0], wait)
    printed(grab(text, r"the stop's cycle runs within ([\d.]+) s")[0], wait)
    printed(grab(text, r"its axes heartbeat every (\d+) ms")[0],
            db.get_message_by_name("Axis0_Heartbeat").cycle_time)


def test_deployment_checklist_figures() -> None:
    text = page("docs/deployment.md")
    from firmware_py.app_config import AppConfig
    from firmware_py.odrive_client import OdriveClientConfig
    from plant_emulator.app import EmulatorConfig
    from plant_emulator.drive import DriveParams
    a, d = AppConfig(), DriveParams()
    occ = OdriveClientConfig(side="left", node_id=0)
    lim, _gain, low, cap = grab(text, r"sends a velocity limit of (\d+) turns/s for exactly this "
                                     r"reason \(with the default vel_gain of 1/(\d) "
                                     r"N·m/\(turn/s\), (\d+) turns/s would cap the torque at "
                                     r"([\d.]+) N·m\)", 4)
    printed(lim, a.vel_limit_turns_s)
    printed(cap, float(low) * d.vel_gain_nm_per_turn_s)
    wd, missed = grab(text, r"so ([\d.]+) s is (\d+) missed cycles before the axis goes IDLE", 2)
    printed(wd, EmulatorConfig().watchdog_timeout_s)
    printed(missed, float(wd) / (1.0 / a.rate_hz))
    printed(grab(text, r"gets its last torque again every (\d+) ms")[0],
            1000 * occ.keepalive_period_s)
    printed(grab(text, r"the controller's heartbeat timeout, ([\d.]+) s, assumes 100 ms")[0],
            occ.heartbeat_timeout_s)
    ilim, tq, kt = grab(text, r"\((\S+) A → (\d+) N·m motor torque at ([\d.]+) N·m/A;", 3)
    printed(ilim, d.current_limit_a)
    printed(kt, d.torque_constant_nm_per_a)
    printed(tq, d.current_limit_a * d.torque_constant_nm_per_a)
    printed(grab(text, r"torque constant \(([\d.]+) N·m/A by default\)")[0],
            d.torque_constant_nm_per_a)
    printed(grab(text, r"`axis\.config\.watchdog_timeout = ([\d.]+)` \(s\)")[0],
            EmulatorConfig().watchdog_timeout_s)
    from etwrv_can.dbc import load_database
    db = load_database()
    printed(grab(text, r"`axis\.config\.can\.encoder_rate_ms = (\d+)`")[0],
            db.get_message_by_name("Axis0_Get_Encoder_Estimates").cycle_time)
    printed(grab(text, r"`axis\.config\.can\.heartbeat_rate_ms = (\d+)`")[0],
            db.get_message_by_name("Axis0_Heartbeat").cycle_time)
    printed(grab(text, r"RIDER_CMD \(0x1A0\) at (\d+) Hz")[0],
            1000 / db.get_message_by_name("RIDER_CMD").cycle_time)
    tx = [int(x, 16) for x in grab(text, r"TX1–TX3 \((0x[0-9A-F]+)/(0x[0-9A-F]+)/(0x[0-9A-F]+)\)",
                                   3)]
    assert tx == [db.get_message_by_name(f"IMU_TX{i}").frame_id for i in (1, 2, 3)]


def test_readme_figures() -> None:
    text = page("README.md")
    from etwrv_can.busguard import BUS_LOAD_LIMIT
    assert "(1 Mbit/s: the bus budget at the 500 Hz loop does not fit 500 kbit/s" in text
    assert configured_bus_load(500.0, 500e3) > BUS_LOAD_LIMIT > configured_bus_load(500.0, 1e6)
    from firmware_py.app_config import AppConfig
    printed(grab(text, r"the controller's `--sync-timeout-s` \((\d+) s of wall time")[0],
            AppConfig().sync_timeout_s)


# ---- docs/faults.md: the shipped matrix -------------------------------------------------------

def _mags(cases: tuple, kind: str, target: str) -> list[str]:
    values = {c.magnitude for c in cases if c.kind == kind and c.target == target}
    return [f"{v:g}" for v in sorted(v for v in values if v is not None)] + (
        ["permanent"] if None in values else [])


def _listed(text: str) -> list[str]:
    return re.findall(r"\d+", text) + (["permanent"] if "permanent" in text else [])


def test_faults_matrix_counts_and_scenario_time() -> None:
    from etwrv.faults.matrix import case_scenario, load_matrix
    cases = load_matrix()
    text = page("docs/faults.md")
    printed(grab(text, r"The shipped one \((\d+) cases\)")[0], len(cases))
    total = sum(case_scenario(c).duration_s for c in cases)
    pre = sum(c.onset_s for c in cases)
    quick = [c for c in cases if c.quick]
    sc, n, pre_doc = grab(text, r"The shipped matrix is (\d+) s of scenario for its (\d+) "
                                r"cases; of it (\d+) s is the pre-fault part", 3)
    printed(sc, total)
    printed(n, len(cases))
    printed(pre_doc, pre)
    qn, qs = grab(text, r"`etwrv faults --quick` runs (\d+) cases, ([\d.]+) s of scenario", 2)
    printed(qn, len(quick))
    printed(qs, sum(case_scenario(c).duration_s for c in quick))
    # The magnitudes the page lists.
    gaps = grab(text, r"gaps of ([\d, ]+ ms and permanent) on IMU and encoders \(([\d, ]+ ms and "
                      r"permanent) on both\), heartbeat gaps of (\d+) and (\d+) ms", 4)
    assert _listed(gaps[0]) == _mags(cases, "gap", "imu") == _mags(cases, "gap", "encoders")
    assert _listed(gaps[1]) == _mags(cases, "gap", "sensors")
    assert gaps[2:] == _mags(cases, "gap", "heartbeats")
    for label, kind, target in (("loss of", "loss", "imu"), ("jitter of", "jitter", "imu"),
                                ("delay", "delay", "imu"), ("skew", "skew", "imu"),
                                ("CRC bursts of", "corrupt", "imu"),
                                ("controller stalls of", "stall", "controller")):
        listed = re.findall(re.escape(label) + r" ((?:\d+(?:, | and )?)+)", text)[0]
        assert _listed(listed) == [m for m in _mags(cases, kind, target) if m != "permanent"], label
    pushes = grab(text, r"pushes of ([\d/]+) N·m for [\d.-]+ s and (\d+) N·m", 2)
    assert [*pushes[0].split("/"), pushes[1]] == _mags(cases, "push", "vehicle")
    assert _mags(cases, "load", "vehicle") == [grab(text, r"\+(\d+) kg, controller stalls")[0]]
    assert _mags(cases, "hog", "host") == [grab(text, r"a (\d+) s hog on every core")[0]]
    assert {c.speed_rms_ratio for c in cases if c.kind == "loss"} == {
        float(grab(text, r"the loss and jitter cases: at most ([\d.]+)×")[0])}


def test_faults_case_timing() -> None:
    from etwrv.faults.matrix import load_matrix
    from plant_emulator.scenario import load_scenario
    cases = load_matrix()
    text = page("docs/faults.md")
    standing = {c.onset_s for c in cases if not c.riding}
    riding = {c.onset_s for c in cases if c.riding}
    st, rd = grab(text, r"speed command 0, the fault at ([\d.]+) s .*?the fault at ([\d.]+) s "
                        r"\(it", 2)
    assert standing == {float(st)} and riding == {float(rd)}
    assert {c.riding_speed_m_s for c in cases} == {0.8}
    fig3 = load_scenario("fig3")
    assert fig3.vehicle_params().load_mass_kg == 20.0
    assert fig3.vehicle_params().ground_friction == 0.03
    assert fig3.seed == 3 and (fig3.disturbance.f2, fig3.disturbance.f4) == (0.5, 0.5)
    assert {c.scenario for c in cases} == {"fig3"}
    # The next heartbeat (every 100 ms from the release) after the riding onset.
    wait_ms = (math.ceil(float(rd) / 0.1 - 1e-9) * 0.1 - float(rd)) * 1000
    printed(grab(text, r"a drive error is seen ~(\d+) ms later")[0], wait_ms)
    g1, g20 = grab(text, r"the unstable mode grows ×(\d+) in 1 s at the no-load pole, ×(\d+) with "
                         r"fig3's \+20 kg", 2)
    printed(g1, math.exp(pole(0)), tol=5)
    printed(g20, math.exp(pole(20)), tol=10)
    after = {}
    for c in cases:
        end = c.fault_end_s
        after.setdefault((c.expect, c.kind, end is None), set()).add(
            round(c.duration_s - (end if end is not None else c.onset_s), 6))
    one = float(grab(text, r"needs: (\d+) s past the fault window where the vehicle must "
                           r"balance")[0])
    assert set().union(*(v for (e, _k, _p), v in after.items() if e == "ride_through")) == {one}
    perm = float(grab(text, r"(\d+) s after a permanent IMU or encoder loss")[0])
    assert after[("degraded_stop", "gap", True)] == {perm}
    rider = float(grab(text, r"([\d.]+) s after the rider's command stops for good")[0])
    assert after[("controlled_stop", "rider", True)] == {rider}
    from lockstep_rig import run_lockstep  # deterministic, about 1 s
    run = run_lockstep(duration_s=1.0)
    printed(grab(text, r"rides at 0\.8 m/s from ~3\.0 s; ([\d.]+) m/s at 1 s")[0],
            float(run.speed_m_s[-1]))


# ---- docs/scenarios.md: the example file and the error lines ---------------------------------

def test_scenarios_example_and_error_lines(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from plant_emulator.scenario import load_scenario
    raw = (ROOT / "docs/scenarios.md").read_text(encoding="utf-8")
    example = re.search(r"## Layout\n\n```toml\n(.*?)```", raw, re.S).group(1)
    (tmp_path / "mine.toml").write_text(example, encoding="utf-8")
    monkeypatch.chdir(tmp_path)
    scen = load_scenario("mine.toml")  # the example is a valid file
    assert scen.yaw_ref_rad(0.0) == pytest.approx(-math.pi / 4)  # "an initial yaw error of pi/4"
    assert "value = -0.7853981633974483    # an initial yaw error of pi/4" in example
    lines = re.search(r"## Errors\n.*?```\n(.*?)```", raw, re.S).group(1).splitlines()
    bodies = {
        "plant.load_mas_kg": example.replace("load_mass_kg = 20.0", "load_mas_kg = 20.0"),
        "speed_cmd": re.sub(r"\[speed_cmd\].*?\n\n", "", example, flags=re.S),
        "initial.pitch_deg": example.replace("pitch_deg = -3.8", "pitch_deg = 45"),
    }
    assert len(lines) == len(bodies)
    for line, (key, body) in zip(lines, bodies.items(), strict=True):
        assert line.startswith(f"mine.toml: {key}: "), line
        (tmp_path / "mine.toml").write_text(body, encoding="utf-8")
        with pytest.raises(ValueError) as err:
            load_scenario("mine.toml")
        shown = line.replace("...)", "")
        assert str(err.value).startswith(shown), (str(err.value), line)


def test_can_value_tables_masks_and_emulator_limits() -> None:
    import inspect

    from etwrv_can import link
    from etwrv_can.dbc import load_database
    from plant_emulator import odrive_axis
    db = load_database()
    text = page("docs/can.md")

    def choices(msg: str, sig: str) -> list[tuple[int, str]]:
        return [(int(k), str(v)) for k, v in
                db.get_message_by_name(msg).get_signal_by_name(sig).choices.items()]

    def listed(pattern: str) -> list[tuple[int, str]]:
        return [(int(n), name) for n, name in
                re.findall(r"(\d+) ([A-Z_]+)", grab(text, pattern)[0])]

    assert listed(r"IMU status nibble \(ours: ([^)]*)\)") == choices("IMU_TX1", "YAW_RATE_STAT")
    assert listed(r"CTRL_STATUS\.STATE \(([^)]*)\)") == choices("CTRL_STATUS", "STATE")
    assert listed(r"and TILTBACK \(([^)]*)\)") == choices("CTRL_STATUS", "TILTBACK")
    assert int(grab(text, r"the node-ID mask (0x[0-9A-F]+)")[0], 16) == link.NODE_MASK
    gpio_hi, silent = grab(text, r"for GPIO 0…(\d+), silent for (\d+) and up", 2)
    assert int(gpio_hi) + 1 == int(silent) == odrive_axis.GPIO_COUNT
    assert "IDs 0…10 only (higher ones collide with the IMU frames" in text
    imu_lo = db.get_message_by_name("IMU_TX1").frame_id
    assert (10 << 5 | 0x1F) < imu_lo <= (11 << 5 | 0x1F)  # node 11 reaches the IMU's IDs
    assert "reboot_time_s: float = " + grab(text, r"`reboot_time_s` \(default ([\d.]+) s")[0] \
        in inspect.getsource(odrive_axis)


def test_faults_kind_defaults_and_error_lines() -> None:
    from plant_emulator.faults import KINDS, parse_fault_option, parse_faults
    text = page("docs/faults.md")
    err, _ = grab(text, r"\(`(faults\[2\]\.duration_s: must be >= 0 \(got -1\))`; `(--fault)", 2)
    with pytest.raises(ValueError, match=re.escape(err)):
        parse_faults([{"kind": "gap"}, {"kind": "gap"}, {"kind": "gap", "duration_s": -1}])
    opt = grab(text, r"`(--fault 'gap:imu': 'imu' is not key=value)`")[0]
    with pytest.raises(ValueError, match=re.escape(opt)):
        parse_fault_option("gap:imu")
    spoof_err, spoof_state = grab(text, r"`axis_error` \(default MOTOR_FAILED (0x[0-9A-F]+)\) in "
                                        r"`axis_state` \(default (\d+), CLOSED_LOOP\)", 2)
    assert KINDS["spoof"].params["axis_error"][1] == int(spoof_err, 16)
    assert KINDS["spoof"].params["axis_state"][1] == int(spoof_state)
    from etwrv_can.dbc import load_database
    hb = load_database().get_message_by_name("Axis0_Heartbeat")
    assert hb.get_signal_by_name("Axis_State").choices[int(spoof_state)] == "CLOSED_LOOP_CONTROL"
    assert hb.get_signal_by_name("Axis_Error").choices[int(spoof_err, 16)] == "MOTOR_FAILED"
    assert KINDS["drive_error"].params["axis_error"][1] == int(
        grab(text, r"the axis sets Axis_Error \(default (0x[0-9A-F]+)\)")[0], 16)
    assert KINDS["spike"].params["value"][1] == float(grab(text, r"`value = ([\d.]+)`")[0])
    assert KINDS["flood"].params["id"][1] == int(grab(text, r"\| `id = (\d+)` \|")[0])
    assert KINDS["hog"].params["workers"][1] == int(grab(text, r"\| `workers = (\d+)` \|")[0])
    import inspect

    from etwrv.commands import faults as faults_cmd
    retries = grab(text, r"\[--retries (\d+)\]")[0]
    cmd_src = inspect.getsource(faults_cmd)
    assert f'"--retries", type=int_range(0, 10), default={retries},' in cmd_src
    tests_src = (ROOT / "tests/test_faults_campaign.py").read_text(encoding="utf-8")
    bound = grab(text, r"with the drive-error row asserted \(FAULT within (\d+) ms")[0]
    assert f'reaction_ms"] <= {bound}.0' in tests_src


def test_ridethrough_figures_tool_rows_and_bad_argument(
        capsys: pytest.CaptureFixture[str]) -> None:
    """The command safety.md names: its rows cover the table's cases, a bad row name is exit 2
    with one line, and its observer poles are the ones checked above."""
    tool = load_tool("ridethrough_figures")
    names = [r.name for r in tool.ROWS]
    assert len(names) == len(set(names))
    for prefix in ("none", "gap-imu-500ms", "imu-lost", "delay-imu-34ms", "encoders-lost",
                   "rider-disable", "drive-error", "tiltback", "agreement", "observer"):
        assert any(n.startswith(prefix) for n in names), prefix
    assert tool.main(["no-such-row"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "no row starts with no-such-row" in err
    poles = tool.observer_poles_1_s(0.005)
    text = page("docs/safety.md")
    p1, p2, p3 = grab(text, r"observer poles ([−\-\d.]+), ([−\-\d.]+), ([−\-\d.]+) s⁻¹", 3)
    for doc, value in zip((p3, p2, p1), poles, strict=True):
        printed(doc, value)


def _encoder_loss_sets(text: str) -> dict[str, list[tuple[bool, float, int, float, float]]]:
    """The data file of the "Timing with the encoders lost" table: per set, each run's
    (pass, final speed, aged, sensor-to-torque p50, longest cycle gap before the onset)."""
    sets: dict[str, list[tuple[bool, float, int, float, float]]] = {}
    current = ""
    run = re.compile(r"run \d+: exit \d+, attempts \d, pass (\w+), .*?longest cycle gap before "
                     r"onset ([\d.]+) ms, aged (\d+), .*?final speed ([-\d.]+) m/s, "
                     r"sensor-to-torque p50/p99 (\d+)/\d+ us")
    for line in text.splitlines():
        if line.startswith("# set: "):
            current = line[len("# set: "):].split(",")[0]
            sets[current] = []
        elif (m := run.match(line)) is not None:
            sets[current].append((m.group(1) == "True", float(m.group(4)), int(m.group(3)),
                                  float(m.group(5)), float(m.group(2))))
    return sets


def test_safety_encoder_loss_timing_table_is_the_data_file() -> None:
    """Each row of the table: runs, passes, the largest |final speed|, the runs whose samples
    were nearly all carried forward (`aged` over 1000), the median sensor-to-torque p50, the
    range of the longest cycle gap before the fault."""
    text = page("docs/safety.md")
    name = grab(text, r"\[data/(realtime-repeat-gap-encoders-permanent-[\d-]+\.txt)\]")[0]
    sets = _encoder_loss_sets((ROOT / "docs/data" / name).read_text(encoding="utf-8"))
    raw = (ROOT / "docs/safety.md").read_text(encoding="utf-8")
    rows = re.findall(r"^\s*\| `(rr-[\w-]+)` \| \w+ \| \w+ \| (\d+) of (\d+) \| ([\d.]+) m/s "
                      r"\| (\d+) \| ([\d.]+) ms \| ([\d.]+)-([\d.]+) ms \|$", raw, flags=re.M)
    assert len(rows) == len(sets) == 18
    for key, passed, runs, speed, aged, p50, gap_lo, gap_hi in rows:
        got = sets[key]
        assert (int(passed), int(runs)) == (sum(r[0] for r in got), len(got)), key
        printed(speed, max(abs(r[1]) for r in got))
        assert int(aged) == sum(r[2] > 1000 for r in got), key
        printed(p50, float(np.median([r[3] for r in got])) / 1000.0)
        printed(gap_lo, min(r[4] for r in got))
        printed(gap_hi, max(r[4] for r in got))


def test_safety_encoder_loss_with_the_per_sample_pull_is_the_data_file() -> None:
    """The two `pull` sets against the sets of the firmware before it: passes, the largest
    |final speed|, and the chance of twenty passes in a row at one failure in 13."""
    text = page("docs/safety.md")
    name = grab(text, r"\[data/(realtime-repeat-gap-encoders-permanent-[\d-]+\.txt)\]")[0]
    sets = _encoder_loss_sets((ROOT / "docs/data" / name).read_text(encoding="utf-8"))
    idle, hog = sets["rr-encp-idle-pull"], sets["rr-encp-hog-pull"]
    got = grab(text, r"idle (\d+) of (\d+) \(at most ([\d.]+) m/s\), beside the hog (\d+) of "
                     r"(\d+) \(at most ([\d.]+) m/s\)\. Twenty runs", 6)
    for k, runs in enumerate((idle, hog)):
        assert (int(got[3 * k]), int(got[3 * k + 1])) == (sum(r[0] for r in runs), len(runs))
        printed(got[3 * k + 2], max(abs(r[1]) for r in runs))
    assert len(idle) + len(hog) == 20
    assert round((12 / 13) ** 20, 1) == 0.2  # "about one time in five"
    before = [r for k in ("rr-encp-idle-learn", "rr-encp-hog-learn", "rr-encp-idle-again",
                          "rr-encp-hog-again", "rr-encp-idle-sup") for r in sets[k]]
    failed, total = grab(text, r"bound failed in (\d+) of the (\d+) runs of the firmware before", 2)
    assert (int(failed), int(total)) == (sum(not r[0] for r in before), len(before))
    assert all(r[0] for r in idle + hog)  # "in none of the 20 since"


def test_safety_encoder_loss_drift_is_the_data_file() -> None:
    """The speed drift with the encoders lost is g times the pitch estimate's error: the fit,
    its correlation and the late pitch errors of the runs past the hold bound, recomputed from
    every run's line of tools/encoder_loss_drift.py's output."""
    text = page("docs/safety.md")
    name = grab(text, r"\[data/(encoder-loss-drift-[\d-]+\.txt)\]")[0]
    line = re.compile(r"\S+ run\d+: pitch error before [-+\d.]+ deg, late ([-+\d.]+) deg; "
                      r"speed error rate late ([-+\d.]+) m/s\^2; final speed ([-+\d.]+) m/s")
    runs = [(float(m.group(1)), float(m.group(2)), float(m.group(3)))
            for m in map(line.match, (ROOT / "docs/data" / name).read_text().splitlines()) if m]
    assert len(runs) == 20
    late = np.radians([r[0] for r in runs])
    rate = np.array([r[1] for r in runs])
    slope, intercept = np.polyfit(late, rate, 1)
    doc_slope, doc_offset, doc_r = grab(
        text, r"grows at ([\d.]+) m/s² per rad × \(the pitch estimate's error − ([\d.]+)°\), "
              r"correlation ([\d.]+) over the (?:\d+) runs", 3)
    printed(doc_slope, slope)
    printed(doc_offset, float(np.degrees(-intercept / slope)))
    printed(doc_r, float(np.corrcoef(late, rate)[0, 1]))
    assert abs(slope - 9.81) < 0.5, "the drift is g times the pitch error, within the fit"
    past = [r[0] for r in runs if abs(r[2]) > 0.10]
    rest = [r[0] for r in runs if abs(r[2]) <= 0.10]
    lo, hi, rest_lo, rest_hi = grab(
        text, r"rose furthest after the loss, to ([\d.]+)-([\d.]+)° \(([\d.]+)-([\d.]+)° in the "
              r"others\)", 4)
    printed(lo, min(past))
    printed(hi, max(past))
    printed(rest_lo, min(rest))
    printed(rest_hi, max(rest))
    printed(grab(text, r"has to stay put to 0\.05 / \(9\.81 · 7\.4\) rad = ([\d.]+)°")[0],
            float(np.degrees(0.05 / (9.81 * 7.4))))


def test_safety_disturbance_wander_is_the_data_file() -> None:
    """The learnt d_v under imperfect IMU timing, before (7ad6a94) and after learning across
    gaps: the ranges, spreads and held speeds safety.md states, from every line of
    tools/disturbance_wander.py's two runs."""
    text = page("docs/safety.md")
    name = grab(text, r"\[data/(disturbance-wander-[\d-]+\.txt)\]")[0]
    line = re.compile(r"(.+?)(?:, seed \d+)?: d_v at 3 s ([-+\d.]+) m/s\^2, std ([\d.]+); "
                      r"held speed ([\d.]+) m/s")
    runs: list[dict[str, list[tuple[float, float, float]]]] = []
    for raw in (ROOT / "docs/data" / name).read_text(encoding="utf-8").splitlines():
        if raw.startswith("# "):
            runs.append({})
        elif (m := line.match(raw)) is not None:
            runs[-1].setdefault(m.group(1), []).append(
                (float(m.group(2)), float(m.group(3)), float(m.group(4))))
    assert len(runs) == 2, "the run before the change and the run after it"
    before, after = runs
    kinds = ("3 ms jitter", "20 % of samples lost", "5 % of frames lost")
    assert all(len(r[k]) == 6 for r in runs for k in kinds)
    got = grab(text, r"d_v at 3 s was ([\d.]+)-([\d.]+) m/s² with 3 ms of IMU jitter, "
                     r"([\d.]+)-([\d.]+) with 20 % of the samples lost and ([\d.]+)-([\d.]+) "
                     r"with 5 % of the frames lost, against ([\d.]+) on time", 7)
    for i, kind in enumerate(kinds):
        printed(got[2 * i], min(r[0] for r in before[kind]))
        printed(got[2 * i + 1], max(r[0] for r in before[kind]))
    printed(got[6], before["no fault"][0][0])
    hi, on_time = grab(text, r"over 1\.5-3 s up to ([\d.]+) against ([\d.]+)\)", 2)
    printed(hi, max(r[1] for k in kinds for r in before[k]))
    printed(on_time, before["no fault"][0][1])
    held = grab(text, r"the held speed reached ([\d.]+), ([\d.]+) and ([\d.]+) m/s", 3)
    for doc, kind in zip(held, kinds, strict=True):
        printed(doc, max(r[2] for r in before[kind]))
    lo, hi, std = grab(text, r"The same cases: d_v at 3 s ([\d.]+)-([\d.]+) m/s² \(standard "
                             r"deviation at most ([\d.]+)\)", 3)
    printed(lo, min(r[0] for k in kinds for r in after[k]))
    printed(hi, max(r[0] for k in kinds for r in after[k]))
    printed(std, max(r[1] for k in kinds for r in after[k]))
    held = grab(text, r"held speed at most ([\d.]+), ([\d.]+) and ([\d.]+) m/s", 3)
    for doc, kind in zip(held, kinds, strict=True):
        printed(doc, max(r[2] for r in after[kind]))
    aged = grab(text, r"`aged` (\d+)-(\d+) of about 4600 cycles in the table's hog sets from "
                      r"2026-12-25, (\d+)-(\d+) idle", 4)
    sets = _encoder_loss_sets((ROOT / "docs/data" /
                               grab(text, r"\[data/(realtime-repeat-gap-encoders-permanent-"
                                          r"[\d-]+\.txt)\]")[0]).read_text(encoding="utf-8"))
    hog = [r[2] for k in ("rr-encp-hog-1225", "rr-encp-hog-learn", "rr-encp-hog-again")
           for r in sets[k]]
    idle = [r[2] for k in ("rr-encp-idle-1225", "rr-encp-idle-learn", "rr-encp-idle-again")
            for r in sets[k]]
    assert [int(a) for a in aged] == [min(hog), max(hog), min(idle), max(idle)]
    # The four sets of the current float firmware (learnt across gaps): how many pass.
    now_idle = sets["rr-encp-idle-learn"] + sets["rr-encp-idle-again"]
    now_hog = sets["rr-encp-hog-learn"] + sets["rr-encp-hog-again"]
    runs, passed, idle_pass, idle_runs, hog_pass, hog_runs = grab(
        text, r"Over the (\d+) runs of this firmware, (\d+) pass: (\d+) of (\d+) idle, "
              r"(\d+) of (\d+) beside the hog", 6)
    assert (int(idle_pass), int(idle_runs)) == (sum(r[0] for r in now_idle), len(now_idle))
    assert (int(hog_pass), int(hog_runs)) == (sum(r[0] for r in now_hog), len(now_hog))
    assert (int(passed), int(runs)) == (int(idle_pass) + int(hog_pass),
                                        int(idle_runs) + int(hog_runs))


def test_safety_realtime_speed_ratios_are_the_data_file() -> None:
    """The real-time speed-bar means safety.md compares (learnt across gaps against 7ad6a94),
    recomputed from every run's line of tools/realtime_speed_ratios.py's output."""
    text = page("docs/safety.md")
    name = grab(text, r"\[data/(realtime-speed-ratios-[\d-]+\.txt)\]")[0]
    runs: dict[str, list[dict[str, float]]] = {}
    for raw in (ROOT / "docs/data" / name).read_text(encoding="utf-8").splitlines():
        m = re.match(r"(new|old|new1hog|old1hog) \S+: code \w+, .*?mm/s; (.*)$", raw)
        if m:
            runs.setdefault(m.group(1), []).append(
                {c: float(v) for c, v in re.findall(r"([\w-]+) ([\d.]+)x", m.group(2))})
    n_new, n_old = grab(text, r"In real time, (\d+) runs of the subset with the disturbance "
                              r"learnt across gaps and (\d+) with it", 2)
    assert (int(n_new), int(n_old)) == (len(runs["new"]), len(runs["old"]))
    got = grab(text, r"loss 20 % at ([\d.]+)× against ([\d.]+)× on average, jitter 3 ms "
                     r"([\d.]+)× against ([\d.]+)×, loss 5 % ([\d.]+)× against ([\d.]+)×", 6)
    hog = grab(text, r"higher in all three: ([\d.]+)× against ([\d.]+)×, ([\d.]+)× against "
                     r"([\d.]+)× and ([\d.]+)× against ([\d.]+)×", 6)
    assert len(runs["new1hog"]) == len(runs["old1hog"]) == 5
    for i, case in enumerate(("loss-imu-20pct-riding", "jitter-imu-3ms-riding",
                              "loss-imu-5pct-riding")):
        for j, label in enumerate(("new", "old")):
            printed(got[2 * i + j], float(np.mean([r[case] for r in runs[label]])))
            printed(hog[2 * i + j], float(np.mean([r[case] for r in runs[label + "1hog"]])))
        assert float(hog[2 * i]) > float(hog[2 * i + 1])  # "higher in all three"
    spread = grab(text, r"the highest and the lowest run of each set ([\d.]+)-([\d.]+)× apart", 2)
    widths = [max(r[c] for r in runs[lb]) - min(r[c] for r in runs[lb]) for lb in ("new", "old")
              for c in ("loss-imu-20pct-riding", "jitter-imu-3ms-riding", "loss-imu-5pct-riding")]
    printed(spread[0], min(widths))
    printed(spread[1], max(widths))


def test_safety_per_sample_pull_is_the_data_file() -> None:
    """safety.md's real-time paragraph on the per-sample pull: the cycle intervals and the
    speed-bar means, over-bar counts and pair counts, recomputed from every line of
    tools/cycle_intervals.py's and tools/realtime_speed_ratios.py's output in the data file."""
    text = page("docs/safety.md")
    name = grab(text, r"\[data/(realtime-pull-per-sample-[\d-]+\.txt)\]")[0]
    sets: list[dict[str, list[dict[str, float]]]] = []
    means: list[dict[str, dict[str, tuple[float, float, float]]]] = []  # (mean, lo, hi)
    spans: dict[str, list[str]] = {}
    for raw in (ROOT / "docs/data" / name).read_text(encoding="utf-8").splitlines():
        if raw.startswith("# set "):
            sets.append({})
            means.append({})
        elif m := re.match(r"(base|exp|timer|slot), \d+ runs: (.*)$", raw):
            means[-1][m.group(1)] = {
                c: (float(a), float(lo), float(hi)) for c, a, lo, hi in re.findall(
                    r"([\w-]+) mean ([\d.]+)x \(([\d.]+)-([\d.]+)\)", m.group(2))}
        elif m := re.match(r"(base|exp|timer|slot) \S+: code .*?mm/s; (.*)$", raw):
            sets[-1].setdefault(m.group(1), []).append(
                {c: float(v) for c, v in re.findall(r"([\w-]+) ([\d.]+)x", m.group(2))})
        elif m := re.match(r"([\w-]+), (\d+) runs, .*? p1 ([\d.]+), .*? p99 ([\d.]+) ms, "
                           r"coefficient of variation ([\d.]+)", raw):
            spans[f"{m.group(1)}/{m.group(2)}"] = [m.group(3), m.group(4), m.group(5)]
    assert len(sets) == 3
    first, second, third = sets
    (n_runs,) = grab(text, r"Over (\d+) real-time runs at e2619c6")
    assert int(n_runs) == len(first["base"]) == len(first["exp"]) == 15
    got = grab(text, r"were ([\d.]+)-([\d.]+) ms after the cycle before \(p1-p99, coefficient "
                     r"of variation ([\d.]+)\) with 3 ms of jitter, ([\d.]+)-([\d.]+) ms "
                     r"\(([\d.]+)\) with 20 % of the frames lost, ([\d.]+)-([\d.]+) ms "
                     r"\(([\d.]+)\) with 1 ms of jitter", 9)
    assert got == (spans["jitter-imu-3ms-riding/15"] + spans["loss-imu-20pct-riding/15"]
                   + spans["jitter-imu-1ms-riding/15"])
    timer_span = grab(text, r"the cycles on a 2 ms grid, ([\d.]+)-([\d.]+) ms apart", 2)
    assert timer_span == spans["jitter-imu-3ms-riding/6"][:2]

    def over(runs: list[dict[str, float]], case: str) -> int:
        return sum(r[case] > 1.5 for r in runs)

    j3, l20, l5 = "jitter-imu-3ms-riding", "loss-imu-20pct-riding", "loss-imu-5pct-riding"
    l1, j1 = "loss-imu-1pct-riding", "jitter-imu-1ms-riding"
    base, exp = first["base"], first["exp"]
    v = grab(text, r"the mean ratios went ([\d.]+) → ([\d.]+)× with 3 ms of jitter \(runs over "
                   r"1.5×: (\d+) → (\d+) of 15\), ([\d.]+) → ([\d.]+)× with 20 % of the frames "
                   r"lost \((\d+) → (\d+)\), ([\d.]+) → ([\d.]+)× at 5 % \((\d+) → (\d+)\), "
                   r"([\d.]+) → ([\d.]+)× at 1 %, and ([\d.]+) → ([\d.]+)× with 1 ms of jitter", 16)
    for i, case in enumerate((j3, l20, l5)):
        assert (float(v[4 * i]), float(v[4 * i + 1])) == (means[0]["base"][case][0],
                                                          means[0]["exp"][case][0])
        assert (int(v[4 * i + 2]), int(v[4 * i + 3])) == (over(base, case), over(exp, case))
    for i, case in enumerate((l1, j1)):
        assert (float(v[12 + 2 * i]), float(v[13 + 2 * i])) == (means[0]["base"][case][0],
                                                                means[0]["exp"][case][0])
    lower = [sum(e[c] < b[c] for b, e in zip(base, exp, strict=True))
             for c in (j3, l20, l5, l1, j1)]
    lo, hi = grab(text, r"the per-sample rule was lower in (\d+)-(\d+) of the 15 pairs", 2)
    assert (int(lo), int(hi)) == (min(lower), max(lower))
    t = grab(text, r"read ([\d.]+)× with 3 ms of jitter \(([\d.]+)-([\d.]+)\) against "
                   r"([\d.]+)× \(([\d.]+)-([\d.]+)\) for the per-sample rule", 6)
    for j, label in enumerate(("timer", "exp")):
        assert len(second[label]) == 6
        assert tuple(float(x) for x in t[3 * j:3 * j + 3]) == means[1][label][j3]
    slot = grab(text, r"read ([\d.]+)× against ([\d.]+)× in four pairs, its cycles still "
                      r"([\d.]+)-([\d.]+) ms apart \(coefficient of variation ([\d.]+)\)", 5)
    assert len(third["slot"]) == len(third["exp"]) == 4
    assert (float(slot[0]), float(slot[1])) == (means[2]["slot"][j3][0], means[2]["exp"][j3][0])
    assert slot[2:] == spans["jitter-imu-3ms-riding/4"]


def _wander_sets(text: str, kind: str) -> tuple[list[str], list[dict[str, list[float]]]]:
    """The sets of the tools/disturbance_wander.py data file that safety.md links as
    disturbance-wander-KIND-DATE.txt: each set's commit and its held speeds by fault."""
    name = grab(text, rf"\[data/(disturbance-wander-{kind}-[\d-]+\.txt)\]")[0]
    line = re.compile(r"(.+?), seed \d+: d_v at 3 s [-+\d.]+ m/s\^2, std [\d.]+; "
                      r"held speed ([\d.]+) m/s")
    runs: list[dict[str, list[float]]] = []
    commits: list[str] = []
    for raw in (ROOT / "docs/data" / name).read_text(encoding="utf-8").splitlines():
        if raw.startswith("# "):
            runs.append({})
            commits.append(grab(raw, r"\(commit (\w+) of the working directory\)")[0])
        elif (m := line.match(raw)) is not None:
            runs[-1].setdefault(m.group(1), []).append(float(m.group(2)))
    return commits, runs


def test_safety_superseded_hold_is_the_data_file() -> None:
    """The held speed with 3 ms of IMU jitter and the encoders lost: without the superseded
    samples' pull, with it on every cycle, with it beside both encoders only (safety.md's
    means and counts over the bound, from every line of the three runs)."""
    text = page("docs/safety.md")
    commits, runs = _wander_sets(text, "superseded")
    assert commits[:2] == ["f516266", "64f8658"] and len(runs) == 3
    assert all(len(r[k]) == 18 for r in runs for k in r)
    got = grab(text, r"the held speed was ([\d.]+) m/s on average \((\d+) of 18 seeds over the "
                     r"0\.10 m/s hold bound\) without the pull, ([\d.]+) m/s \((\d+) of 18\) "
                     r"with it on every cycle, and ([\d.]+) m/s \((\d+) of 18\) with the rule", 6)
    for i, run in enumerate(runs):
        held = run["3 ms jitter"]
        printed(got[2 * i], float(np.mean(held)))
        assert int(got[2 * i + 1]) == sum(h > 0.10 for h in held)
    for kind in ("20 % of samples lost", "5 % of frames lost"):  # "the loss rows are the same"
        assert runs[0][kind] == runs[1][kind] == runs[2][kind]


def test_safety_partial_hold_is_the_data_file() -> None:
    """The held speed with 5 % of the IMU frames lost and the encoders lost, before partial
    samples (the superseded file's last set, 76cc8e7) and with them: safety.md's means and
    counts over the bound; the rows without lost frames unchanged."""
    text = page("docs/safety.md")
    old_commits, old_runs = _wander_sets(text, "superseded")
    _, new_runs = _wander_sets(text, "partial")
    assert old_commits[-1] == "76cc8e7" and len(new_runs) == 1
    before, after = old_runs[-1], new_runs[0]
    got = grab(text, r"the held speed was ([\d.]+) m/s on average with (\d+) of 18 seeds over the "
                     r"0\.10 m/s hold bound, against ([\d.]+) m/s and (\d+) of 18 at "
                     r"(\w+) \(the last set", 5)
    assert got[4] == old_commits[-1]
    for i, run in enumerate((after, before)):
        held = run["5 % of frames lost"]
        assert len(held) == 18
        printed(got[2 * i], float(np.mean(held)))
        assert int(got[2 * i + 1]) == sum(h > 0.10 for h in held)
    for kind in ("3 ms jitter", "20 % of samples lost"):  # "the same to the last digit"
        assert before[kind] == after[kind]

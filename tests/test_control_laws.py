"""Adaptation-law signs (eq 44 with Δ < 0) and bounded parameters over 10 simulated minutes."""

from __future__ import annotations

import dataclasses
import itertools
import random

import pytest

from firmware_py.control.config import ControlConfig
from firmware_py.control.fwnn import WaveletNetwork
from firmware_py.control.step import ControlStep
from firmware_py.signals import Commands, Measurements, TorqueOutput

# Linearisation of the Table I vehicle with +20 kg at the CG, b = 0.03 (plant_emulator.linearize).
A22, A23, A42, A43 = -0.03757, -32.315, 0.03189, 35.755
B2, B4, A66, B6 = 0.14648, -0.12982, -0.02720, 0.30224


def test_posture_law_sign_decreases_lyapunov() -> None:
    """Frozen plant Ṡ = Δ·(C_θ − f*), Δ < 0, C_θ = f̂ + K6·S; the law of eq 44 with only the
    sign of Δ (error signal −sgn(Δ)·S = S, |Δ| folded into the rate) must make
    V = S²/2 + |W̃|²/(2·r·|Δ|) non-increasing."""
    delta = -0.05
    x = [0.02, -0.1, 0.4, 0.5]
    ideal = WaveletNetwork(4, 5, (0.2, 1.0, 1.5, 1.5), seed=5, center_spread=0.5)
    est = WaveletNetwork(4, 5, (0.2, 1.0, 1.5, 1.5), seed=5, center_spread=0.5)
    rng = random.Random(2)
    for j in range(5):
        ideal.weights[j] = rng.uniform(-40.0, 40.0)
    f_star = ideal.evaluate(x)
    s, k6, dt, r_w = 0.3, 50.0, 4e-4, 200.0

    def lyap() -> float:
        w = sum((a - b) ** 2 for a, b in zip(ideal.weights, est.weights, strict=True))
        return 0.5 * s * s + w / (2.0 * r_w * abs(delta))

    values = [lyap()]
    for k in range(10000):
        torque = est.evaluate(x) + k6 * s
        s += dt * delta * (torque - f_star)
        est.adapt(s, dt, r_w, 0.0, 0.0)
        if k % 250 == 249:
            values.append(lyap())
    assert all(b <= a * (1 + 1e-9) for a, b in itertools.pairwise(values))
    assert values[-1] < values[0]
    assert abs(s) < 0.01  # the surface converges (W only along φ: no excitation at a fixed x)
    # The opposite sign (the paper's eq 44 read with Δ > 0) makes V grow.
    est.reset()
    s = 0.3
    v0 = lyap()
    for _ in range(10000):
        torque = est.evaluate(x) + k6 * s
        s += dt * delta * (torque - f_star)
        est.adapt(-s, dt, r_w, 0.0, 0.0)
    assert lyap() > v0


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["fwnn", "fbfn"])
def test_parameters_stay_bounded_over_ten_minutes_with_noise(controller: str) -> None:
    """10 simulated minutes at 200 Hz on the linear plant, noisy gyro/accel/encoders, speed
    command steps and yaw reference steps: every parameter stays in its box, torques finite."""
    cfg = dataclasses.replace(ControlConfig(), imu_mount_z_m=0.0)
    step = ControlStep(cfg, controller)
    rng = random.Random(11)
    meas, cmd, out = Measurements(), Commands(), TorqueOutput()
    dt = 0.005
    v = th = w = yaw = wy = dv = 0.0
    g = 9.80665
    r = cfg.wheel_radius_m
    for k in range(120000):
        t = k * dt
        cmd.speed_cmd_m_s = 0.5 if (t % 20.0) < 10.0 else 0.0
        cmd.yaw_ref_rad = 0.3 if (t % 30.0) < 15.0 else 0.0
        meas.gyro_y_rad_s = w + rng.gauss(0.0, 0.01)
        meas.gyro_z_rad_s = -wy + rng.gauss(0.0, 0.01)
        meas.accel_x_m_s2 = dv - g * th + rng.gauss(0.0, 0.05)  # mount at the axle
        meas.accel_z_m_s2 = g + rng.gauss(0.0, 0.05)
        rel = v / r - w
        meas.left_rel_rate_rad_s = rel + wy * 0.3 / r + rng.gauss(0.0, 0.02)
        meas.right_rel_rate_rad_s = rel - wy * 0.3 / r + rng.gauss(0.0, 0.02)
        step.update(meas, cmd, dt, out)
        c_th = out.torque_left_nm + out.torque_right_nm
        c_y = out.torque_left_nm - out.torque_right_nm
        for _ in range(4):
            h = dt / 4
            dv = A22 * v + A23 * th + B2 * c_th + 0.1
            dw = A42 * v + A43 * th + B4 * c_th + 0.1
            v += h * dv
            th += h * w
            w += h * dw
            wy += h * (A66 * wy + B6 * c_y)
            yaw += h * wy
        assert abs(out.torque_left_nm) <= 50.0 and abs(out.torque_right_nm) <= 50.0
        assert abs(th) < 0.5
    assert step.posture.net.within_bounds() and step.yaw.net.within_bounds()
    assert 0.0 <= step.posture.g_hat <= cfg.g_bound_nm
    assert 0.0 <= step.yaw.g_hat <= cfg.g_bound_nm


def _zero_dynamics_poles(r1: float, r2: float, kp2: float) -> list[complex]:
    """Poles of the (θ_p, ω_p) dynamics on S = 0 under the exact equivalent control, from the
    linearisation (v eliminated with S = 0, v* = 0): ω̇ = a·θ + b·ω with
    a = [r2·(A43·B2 − A23·B4) + r1·B4·A22·kp2]/Δ, b = −B4·r1·(kp2 − A22)/Δ."""
    import cmath

    delta = r1 * B4 + r2 * B2
    a = (r2 * (A43 * B2 - A23 * B4) + r1 * B4 * A22 * kp2) / delta
    b = -B4 * r1 * (kp2 - A22) / delta
    disc = cmath.sqrt(b * b + 4 * a)
    return [(b + disc) / 2, (b - disc) / 2]


def _simulate_equivalent_control(r1: float, r2: float, kp2: float, t_s: float) -> float:
    """Linear plant from θ_p = 1°, exact equivalent control C_θ = f (eq 32 without the switching
    term) plus K6·S; returns max |θ_p| [rad] over t_s."""
    th, w, v = 0.01745, 0.0, 0.0
    delta = r1 * B4 + r2 * B2
    dt = 1e-4
    peak = abs(th)
    for _ in range(int(t_s / dt)):
        s = r1 * (w + kp2 * th) + r2 * v
        f = -((r2 * A23 + r1 * A43) * th + r1 * kp2 * w + r2 * (A22 * v)) / delta
        c = f + 10.0 * s
        dv = A22 * v + A23 * th + B2 * c
        dw = A42 * v + A43 * th + B4 * c
        v += dt * dv
        th += dt * w
        w += dt * dw
        peak = max(peak, abs(th))
        if peak > 1.0:
            break
    return peak


def test_paper_surface_has_unstable_zero_dynamics() -> None:
    """The trap: r1 = 0.01, r2 = −15 gives a positive pitch stiffness on S = 0 (a real pole near
    +2.7/s), and the vehicle falls even with the exact equivalent control; 0 < r2/r1 < −B4/B2
    (= 0.886 here) is stable, and so is this project's design r2/r1 = 0.68."""
    paper = _zero_dynamics_poles(0.01, -15.0, 5.0)
    assert max(p.real for p in paper) > 2.0
    assert _simulate_equivalent_control(0.01, -15.0, 5.0, 2.0) > 0.5  # fallen (> 30°)
    bound = -B4 / B2
    assert bound == pytest.approx(0.886, abs=0.01)
    for ratio in (0.1, 0.5, 0.68, 0.85):
        assert max(p.real for p in _zero_dynamics_poles(1.0, ratio, 2.991)) < 0.0
        assert _simulate_equivalent_control(1.0, ratio, 2.991, 5.0) < 0.05
    for ratio in (-0.5, 0.95):
        assert max(p.real for p in _zero_dynamics_poles(1.0, ratio, 2.991)) > 0.0


def test_posture_law_adapts_along_phi_for_positive_surface() -> None:
    """PostureLaw uses −sgn(Δ)·S = +S (Δ < 0): a positive surface raises Σ W·φ and C_θ."""
    from firmware_py.control.laws import PostureLaw, YawLaw

    cfg = ControlConfig()
    law = PostureLaw(cfg, "mexican_hat")
    before = law.update(0.05, 0.2, 0.0, 0.0, 0.002)  # S > 0
    assert law.surface > cfg.adapt_dead_zone * cfg.posture_boundary_layer
    f_before = law.f_hat
    for _ in range(200):
        law.update(0.05, 0.2, 0.0, 0.0, 0.002)
    assert law.f_hat > f_before and law.g_hat > 0.0
    assert law.update(0.05, 0.2, 0.0, 0.0, 0.002, adapt=False) > before
    yaw = YawLaw(cfg, "mexican_hat")
    first = yaw.update(0.3, 0.0, 0.002)  # s_y > 0 → C_y < 0, and it grows in magnitude
    for _ in range(200):
        last = yaw.update(0.3, 0.0, 0.002)
    assert first < 0.0 and last < first


def test_yaw_surface_saturates_at_the_rate_limit() -> None:
    """s_y = ω_y + sat(K_y·θ_y,e, ±ω_lim): linear (K_y·e) for small errors, ω_lim beyond, so the
    commanded turn rate −sat(K_y·e) stays inside the gyro range; the fixed backend agrees."""
    from firmware_py.control.laws import YawLaw
    from firmware_py.fixed.laws import FixedYawLaw
    from firmware_py.fixed.qmath import FRAC24, to_float, to_q

    cfg = ControlConfig()
    lim = cfg.yaw_rate_limit_rad_s
    assert lim < cfg.gyro_saturation_rad_s
    law = YawLaw(cfg, "mexican_hat")
    fixed = FixedYawLaw(cfg, "mexican_hat")
    dt = to_q(0.002, FRAC24)
    for err, rate, expected in ((0.1, 0.2, 0.2 + cfg.ky * 0.1), (0.785, -0.5, -0.5 + lim),
                                (-2.0, 1.0, 1.0 - lim)):
        law.update(err, rate, 0.002, adapt=False)
        fixed.update(to_q(err, FRAC24), to_q(rate, FRAC24), dt, adapt=False)
        assert law.surface == pytest.approx(expected, abs=1e-12)
        assert to_float(fixed.surface, FRAC24) == pytest.approx(expected, abs=1e-6)

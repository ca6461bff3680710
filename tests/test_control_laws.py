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
    s, k6, dt, r_w = 0.3, 50.0, 1e-4, 200.0

    def lyap() -> float:
        w = sum((a - b) ** 2 for a, b in zip(ideal.weights, est.weights, strict=True))
        return 0.5 * s * s + w / (2.0 * r_w * abs(delta))

    values = [lyap()]
    for k in range(40000):
        torque = est.evaluate(x) + k6 * s
        s += dt * delta * (torque - f_star)
        est.adapt(s, dt, r_w, 0.0, 0.0)
        if k % 1000 == 999:
            values.append(lyap())
    assert all(b <= a * (1 + 1e-9) for a, b in itertools.pairwise(values))
    assert values[-1] < values[0]
    assert abs(s) < 0.01  # the surface converges (W only along φ: no excitation at a fixed x)
    # The opposite sign (the paper's eq 44 read with Δ > 0) makes V grow.
    est.reset()
    s = 0.3
    v0 = lyap()
    for _ in range(40000):
        torque = est.evaluate(x) + k6 * s
        s += dt * delta * (torque - f_star)
        est.adapt(-s, dt, r_w, 0.0, 0.0)
    assert lyap() > v0


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["fwnn", "fbfn"])
def test_parameters_stay_bounded_over_ten_minutes_with_noise(controller: str) -> None:
    """10 simulated minutes at 100 Hz on the linear plant, noisy gyro/accel/encoders, speed
    command steps and yaw reference steps: every parameter stays in its box, torques finite."""
    cfg = dataclasses.replace(ControlConfig(), imu_mount_z_m=0.0)
    step = ControlStep(cfg, controller)
    rng = random.Random(11)
    meas, cmd, out = Measurements(), Commands(), TorqueOutput()
    dt = 0.01
    v = th = w = yaw = wy = 0.0
    g = 9.80665
    r = cfg.wheel_radius_m
    for k in range(60000):
        t = k * dt
        cmd.speed_cmd_m_s = 0.5 if (t % 20.0) < 10.0 else 0.0
        cmd.yaw_ref_rad = 0.3 if (t % 30.0) < 15.0 else 0.0
        meas.gyro_y_rad_s = w + rng.gauss(0.0, 0.01)
        meas.gyro_z_rad_s = -wy + rng.gauss(0.0, 0.01)
        meas.accel_x_m_s2 = -g * th + rng.gauss(0.0, 0.05)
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

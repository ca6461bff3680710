"""The feasible speed reference's model numbers, its torque feed-forward and its bumpless start
(docs/control.md §4).

The reference (θ*, ω*, v*) and the feed-forward ΔC_θ = (ω̇* − A43·θ*)/B4 together are a
trajectory of the nominal linear model: with κ = −B2/B4 and k_a = A23 − A43·B2/B4, both
ω̇* = A43·θ* + B4·ΔC_θ and v̇* = A23·θ* + B2·ΔC_θ hold. Without the feed-forward the loop
supplies that torque from its errors (about 0.015 m/s of speed error during a braking ramp).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_py.control.config import ControlConfig
from firmware_py.control.step import ControlStep
from firmware_py.fixed.qmath import FRAC16, FRAC24, to_float
from firmware_py.fixed.step import FixedControlStep
from firmware_py.signals import Commands, Measurements, TorqueOutput
from plant_emulator.linearize import linearize
from plant_emulator.scenario import load_scenario

G_M_S2 = 9.80665
DT_S = 0.002


def test_reference_numbers_are_the_nominal_linearisation() -> None:
    """k_a, κ and the two feed-forward gains are those of fig3's +20 kg vehicle."""
    lin = linearize(load_scenario("fig3").vehicle_params())
    cfg = ControlConfig()
    assert cfg.ref_accel_per_lean_m_s2_rad == pytest.approx(
        lin.A23 - lin.A43 * lin.B2 / lin.B4, rel=0.005)
    assert cfg.ref_flat_rate_gain_m_rad == pytest.approx(-lin.B2 / lin.B4, rel=0.005)
    assert cfg.ref_torque_per_lean_nm_rad == pytest.approx(-lin.A43 / lin.B4, rel=0.005)
    assert cfg.ref_torque_per_pitch_accel_nm_s2_rad == pytest.approx(1.0 / lin.B4, rel=0.005)


def test_reference_with_its_feedforward_is_a_trajectory_of_the_nominal_model() -> None:
    """Along a 0 → 0.8 → 0 m/s command, the reference and ΔC_θ satisfy both equations of the
    linear model (friction terms aside) to within 3 % of the largest term (the explicit Euler
    step lags ω̇* by one cycle); 10 % off in either feed-forward gain breaks that."""
    lin = linearize(load_scenario("fig3").vehicle_params())

    def residuals(scale_lean: float, scale_accel: float) -> tuple[float, float]:
        cfg = ControlConfig()
        step = ControlStep(cfg)
        n = 4000
        v, th, w, wdot, dc = (np.zeros(n) for _ in range(5))
        for k in range(n):
            step._shape_reference(0.8 if k < 2000 else 0.0, DT_S)
            v[k], th[k] = step.speed_ref_m_s, step.pitch_ref_rad
            w[k], wdot[k] = step.pitch_rate_ref_rad_s, step.pitch_accel_ref_rad_s2
            dc[k] = (scale_lean * cfg.ref_torque_per_lean_nm_rad * th[k]
                     + scale_accel * cfg.ref_torque_per_pitch_accel_nm_s2_rad * wdot[k])
        assert np.abs(dc).max() > 10.0  # substantial: ≈ 11 N·m while braking
        v_dot = np.gradient(v, DT_S)
        w_dot = np.gradient(w, DT_S)
        inner = slice(5, n - 5)
        pitch = np.abs(w_dot - (lin.A43 * th + lin.B4 * dc))[inner].max()
        speed = np.abs(v_dot - (lin.A23 * th + lin.B2 * dc))[inner].max()
        return pitch / np.abs(w_dot).max(), speed / np.abs(v_dot).max()

    assert max(residuals(1.0, 1.0)) < 0.03
    assert max(residuals(0.9, 1.0)) > 0.03
    assert max(residuals(1.0, 0.9)) > 0.03


def _tilted(pitch_rad: float) -> Measurements:
    meas = Measurements()
    meas.accel_x_m_s2 = -G_M_S2 * math.sin(pitch_rad)
    meas.accel_z_m_s2 = G_M_S2 * math.cos(pitch_rad)
    return meas


@pytest.mark.parametrize("backend", ["float", "fixed"])
def test_reference_starts_at_the_estimated_state(backend: str) -> None:
    """Released at −3.8° (the fig3 start), the first cycle's lean reference is the estimate and
    the feed-forward is the torque that holds it; with the bumpless start off it is upright."""
    pitch = math.radians(-3.8)
    meas, cmd, out = _tilted(pitch), Commands(), TorqueOutput()
    cmd.speed_cmd_m_s = 0.8
    for start in (1, 0):
        cfg = ControlConfig(ref_start_from_state=start)
        step: ControlStep | FixedControlStep = (
            ControlStep(cfg) if backend == "float" else FixedControlStep(cfg))
        for _ in range(500):
            step.observe(meas, DT_S)
        step.update(meas, cmd, DT_S, out)
        if isinstance(step, ControlStep):
            pitch_ref, flat_ref = step.pitch_ref_rad, step.flat_ref_m_s
        else:
            pitch_ref = to_float(step.pitch_ref, FRAC24)
            flat_ref = to_float(step.flat_ref, FRAC24)
        assert step.pitch_rad == pytest.approx(pitch, abs=1e-4)
        if start:  # θ* = θ̂ exactly (ω̂ = 0), p* = v̂ + κ·ω̂ advanced by one cycle of ṗ* = k_a·θ̂
            assert pitch_ref == pytest.approx(step.pitch_rad, abs=1e-6)
            assert flat_ref == pytest.approx(
                step.speed_m_s + cfg.ref_accel_per_lean_m_s2_rad * pitch * DT_S, abs=1e-5)
        else:
            assert abs(pitch_ref) < 1e-5 and abs(flat_ref) < 1e-5
        step.reset()  # after a reset the next update starts from the state again
        for _ in range(500):
            step.observe(meas, DT_S)
        step.update(meas, cmd, DT_S, out)
        again = step.pitch_ref_rad if isinstance(step, ControlStep) else to_float(
            step.pitch_ref, FRAC24)
        assert again == pytest.approx(pitch_ref, abs=1e-6)


def test_fixed_backend_adds_the_same_feedforward() -> None:
    """The Q16.16 feed-forward gains are the float ones to an LSB, and the first-cycle torque of
    both backends agrees. Released at −3.8°, S starts at 0, so the torque is the feed-forward:
    275.4·θ* (−18 N·m) plus −7.70·ω̇*, the reference returning toward upright (−38 N·m)."""
    cfg = ControlConfig()
    fixed = FixedControlStep(cfg)
    assert to_float(fixed.ff_lean, FRAC16) == pytest.approx(cfg.ref_torque_per_lean_nm_rad,
                                                            abs=2e-5)
    assert to_float(fixed.ff_accel, FRAC16) == pytest.approx(
        cfg.ref_torque_per_pitch_accel_nm_s2_rad, abs=2e-5)
    meas, cmd = _tilted(math.radians(-3.8)), Commands()
    float_step = ControlStep(cfg)
    outs = []
    for step in (float_step, fixed):
        out = TorqueOutput()
        for _ in range(500):
            step.observe(meas, DT_S)
        step.update(meas, cmd, DT_S, out)
        outs.append(out.torque_left_nm + out.torque_right_nm)
    ff = (cfg.ref_torque_per_lean_nm_rad * float_step.pitch_ref_rad
          + cfg.ref_torque_per_pitch_accel_nm_s2_rad * float_step.pitch_accel_ref_rad_s2)
    assert ff < -50.0
    assert outs[0] == pytest.approx(ff, abs=3.0)  # K5·sat(S/Φ) and f̂ are a few N·m at most
    assert outs[1] == pytest.approx(outs[0], abs=0.05)

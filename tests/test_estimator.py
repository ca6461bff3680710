"""Estimator: axis mapping, tilt from the accelerometer corrected for the vehicle's acceleration."""

from __future__ import annotations

import math

import pytest

from firmware_py.control.config import ControlConfig
from firmware_py.control.estimator import StateEstimator
from firmware_py.signals import Measurements

G = 9.80665


def test_static_tilt_and_iso_axes() -> None:
    est = StateEstimator(ControlConfig())
    m = Measurements()
    th = math.radians(5.0)
    m.accel_x_m_s2, m.accel_z_m_s2 = -G * math.sin(th), G * math.cos(th)
    for _ in range(500):
        est.update(m, 0.002)
    assert est.pitch_rad == pytest.approx(th, abs=1e-6)  # leaning forward positive


def test_speed_and_yaw_rate_from_encoders_and_gyro() -> None:
    cfg = ControlConfig()
    est = StateEstimator(cfg)
    m = Measurements()
    m.gyro_y_rad_s = 0.1
    m.gyro_z_rad_s = -0.5  # ISO z up: turning right is negative
    m.left_rel_rate_rad_s = 2.0 + 0.5 * 0.3 / 0.2 - 0.1
    m.right_rel_rate_rad_s = 2.0 - 0.5 * 0.3 / 0.2 - 0.1
    est.update(m, 0.002)
    assert est.speed_m_s == pytest.approx(0.2 * 2.0)  # v = R·(ωL+ωR)/2 + R·ω_p
    assert est.yaw_rate_rad_s == pytest.approx(0.5)  # gyro and odometry agree
    assert est.yaw_rad == pytest.approx(0.5 * 0.002)


def test_accelerometer_corrected_for_vehicle_acceleration() -> None:
    """Upright, constant forward acceleration 1 m/s²: an uncorrected tilt would read −5.8°."""
    cfg = ControlConfig(imu_mount_z_m=0.0)
    est = StateEstimator(cfg)
    m = Measurements()
    dt = 0.002
    a = 1.0
    for k in range(2000):
        v = a * k * dt
        m.left_rel_rate_rad_s = m.right_rel_rate_rad_s = v / cfg.wheel_radius_m
        m.accel_x_m_s2 = a
        m.accel_z_m_s2 = G
        est.update(m, dt)
    assert abs(est.pitch_rad) < math.radians(0.3)


def test_gyro_integration_follows_fast_motion() -> None:
    est = StateEstimator(ControlConfig(tilt_time_constant_s=10.0, imu_mount_z_m=0.0))
    m = Measurements()
    est.update(m, 0.002)
    m.gyro_y_rad_s = 1.0
    for _ in range(50):
        est.update(m, 0.002)
    assert est.pitch_rad == pytest.approx(0.1, rel=0.02)


@pytest.mark.parametrize("backend", ["float", "fixed"])
def test_a_late_cycle_brings_one_sample_not_a_stalls_worth(backend: str) -> None:
    """After a host stall the cycle's dt is the stall (35 ms here): the gyro and the yaw
    integrate all of it, but the one sample moves the derivative filters and the
    accelerometer's pull by one filter_max_dt_s step at most. A real-time run (fig3 riding, a
    35 ms stall of the controller while the vehicle accelerated) moved the estimate by 0.8° in
    that cycle with the stall's dt in both: 17 samples' pull from one sample's accelerometer,
    whose dynamic error (a lagging v̇ and ω̇_p) is what the pull must not multiply."""
    from firmware_py.fixed.estimator import FixedStateEstimator
    from firmware_py.fixed.qmath import ONE24

    cfg = ControlConfig()
    th = math.radians(-5.6)
    # A sample whose accelerometer carries a large dynamic error: the axle accelerates at
    # 2.5 m/s² that the filtered v̇ has not seen (it read 0 until now).
    m = Measurements()
    m.accel_x_m_s2, m.accel_z_m_s2 = -G * math.sin(th), G * math.cos(th)

    def run(dt_last: float) -> tuple[float, float]:
        if backend == "float":
            est = StateEstimator(cfg)
            for _ in range(2000):
                est.update(m, 0.002)
            p0 = est.pitch_rad
            late = Measurements()
            late.accel_x_m_s2 = m.accel_x_m_s2 + 2.5 * math.cos(th)
            late.accel_z_m_s2 = m.accel_z_m_s2 + 2.5 * math.sin(th)
            est.update(late, dt_last)
            return p0, est.pitch_rad
        q = FixedStateEstimator(cfg)

        def q24(x: float) -> int:
            return round(x * ONE24)

        for _ in range(2000):
            q.update(0, 0, 0, q24(m.accel_x_m_s2), q24(m.accel_z_m_s2), 0, 0, q24(0.002))
        p0 = q.pitch / ONE24
        q.update(0, 0, 0, q24(m.accel_x_m_s2 + 2.5 * math.cos(th)),
                 q24(m.accel_z_m_s2 + 2.5 * math.sin(th)), 0, 0, q24(dt_last))
        return p0, q.pitch / ONE24

    p0, on_time = run(0.002)
    p0_late, late = run(0.035)
    _, at_cap = run(cfg.filter_max_dt_s)
    assert p0 == pytest.approx(th, abs=1e-5) and p0_late == pytest.approx(p0, abs=1e-12)
    assert on_time - p0 < -1e-4  # the sample does pull (an accelerating axle reads as a lean)
    assert cfg.filter_max_dt_s == pytest.approx(0.004)  # two 500 Hz periods: normal jitter
    # The 35 ms cycle pulls as a filter_max_dt_s one (with the stall's dt as the weight: 0.6°
    # here); the gyro reads 0, so the pitch moves by the pull alone.
    assert late - p0 == pytest.approx(at_cap - p0, rel=1e-6, abs=1e-9)
    assert abs(late - p0) < math.radians(0.1)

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

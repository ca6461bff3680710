"""IMU model: gravity, kinematics at the mount point, axes, noise, bias, quantisation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad

from plant_emulator.dynamics import Vehicle
from plant_emulator.imu import ACCEL_LSB_M_S2, RATE_LSB_RAD_S, ImuModel, ImuParams
from plant_emulator.params import VehicleParams

G = 9.80665


def _exact(**kw: float) -> ImuParams:
    return ImuParams(quantise=False, **kw)


def test_level_at_rest_reads_plus_one_g_on_z() -> None:
    veh = Vehicle(VehicleParams())
    veh.set_state()
    imu = ImuModel(ImuParams(), seed=1)
    imu.sample(veh)
    assert imu.accel_z_m_s2 == pytest.approx(G, abs=ACCEL_LSB_M_S2)
    assert imu.accel_z_m_s2 > 0
    assert imu.accel_x_m_s2 == 0.0 and imu.accel_y_m_s2 == 0.0
    assert (imu.gyro_x_rad_s, imu.gyro_y_rad_s, imu.gyro_z_rad_s) == (0.0, 0.0, 0.0)


def test_forward_lean_gives_negative_ax_and_positive_gyro_y() -> None:
    """Leaning forward by θ: AX = −g·sin θ (gravity part), gyro_y = +ω_p."""
    veh = Vehicle(VehicleParams())
    th = math.radians(10.0)
    veh.set_state(pitch_rad=th, pitch_rate_rad_s=0.2)
    # Hold the vehicle still (as on a stand) so only gravity and the rate act.
    veh.v_dot_m_s2 = veh.pitch_acc_rad_s2 = veh.yaw_acc_rad_s2 = 0.0
    imu = ImuModel(_exact(mount_z_m=0.0))
    imu.sample(veh)
    assert imu.accel_x_m_s2 == pytest.approx(-G * math.sin(th), rel=1e-12)
    assert imu.accel_z_m_s2 == pytest.approx(G * math.cos(th), rel=1e-12)
    assert imu.gyro_y_rad_s == pytest.approx(0.2)


def test_pure_turn_reads_the_yaw_rate_with_iso_sign() -> None:
    """Turning right in place at ω_y: gyro_z = −ω_y; off-axis mount sees the centripetal part."""
    veh = Vehicle(VehicleParams())
    veh.set_state(yaw_rate_rad_s=0.5)
    veh.v_dot_m_s2 = veh.pitch_acc_rad_s2 = veh.yaw_acc_rad_s2 = 0.0
    imu = ImuModel(ImuParams(mount_x_m=0.2, mount_y_m=0.0, mount_z_m=0.3), seed=0)
    imu.sample(veh)
    assert imu.gyro_z_rad_s == pytest.approx(-0.5, abs=RATE_LSB_RAD_S)
    assert imu.gyro_x_rad_s == 0.0 and imu.gyro_y_rad_s == 0.0
    assert imu.accel_x_m_s2 == pytest.approx(-0.2 * 0.25, abs=ACCEL_LSB_M_S2)
    assert imu.accel_y_m_s2 == pytest.approx(0.0, abs=ACCEL_LSB_M_S2)


def test_turn_right_while_driving_reads_rightward_acceleration() -> None:
    veh = Vehicle(VehicleParams())
    veh.set_state(v_m_s=2.0, yaw_rate_rad_s=0.5)
    veh.v_dot_m_s2 = veh.pitch_acc_rad_s2 = veh.yaw_acc_rad_s2 = 0.0
    imu = ImuModel(_exact(mount_z_m=0.0))
    imu.sample(veh)
    assert imu.accel_y_m_s2 == pytest.approx(-1.0)  # 1 m/s² to the right = −y (ISO, y left)


def _rot(psi: float, th: float) -> np.ndarray:
    rz = np.array(
        [[math.cos(psi), -math.sin(psi), 0], [math.sin(psi), math.cos(psi), 0], [0, 0, 1]]
    )
    ry = np.array([[math.cos(th), 0, math.sin(th)], [0, 1, 0], [-math.sin(th), 0, math.cos(th)]])
    return rz @ ry


def test_kinematics_match_finite_differences_of_the_mount_point_in_the_world() -> None:
    """Independent check of linear + tangential + centripetal + gravity in the sensor axes."""

    # A prescribed 3-D motion (not the dynamics): yaw right positive, heading ψ = −yaw.
    def yaw(t: float) -> float:
        return 0.3 + 0.7 * t + 0.4 * math.sin(1.3 * t)

    def yaw_d(t: float) -> float:
        return 0.7 + 0.52 * math.cos(1.3 * t)

    def yaw_dd(t: float) -> float:
        return -0.676 * math.sin(1.3 * t)

    def th(t: float) -> float:
        return 0.2 + 0.3 * math.sin(2.0 * t)

    def th_d(t: float) -> float:
        return 0.6 * math.cos(2.0 * t)

    def th_dd(t: float) -> float:
        return -1.2 * math.sin(2.0 * t)

    def v(t: float) -> float:
        return 0.5 + 0.4 * math.sin(1.5 * t)

    def v_d(t: float) -> float:
        return 0.6 * math.cos(1.5 * t)

    mount = np.array([0.12, -0.07, 0.35])

    def point(t: float) -> np.ndarray:
        x = quad(lambda s: v(s) * math.cos(-yaw(s)), 0.0, t, epsabs=1e-13, epsrel=1e-13)[0]
        y = quad(lambda s: v(s) * math.sin(-yaw(s)), 0.0, t, epsabs=1e-13, epsrel=1e-13)[0]
        return np.array([x, y, 0.2]) + _rot(-yaw(t), th(t)) @ mount

    veh = Vehicle(VehicleParams(), pitch_stop_rad=None)
    imu = ImuModel(_exact(mount_x_m=mount[0], mount_y_m=mount[1], mount_z_m=mount[2]))
    h = 1e-3
    for t0 in (0.4, 1.1, 2.7):
        acc_world = (point(t0 + h) - 2.0 * point(t0) + point(t0 - h)) / (h * h)
        rot = _rot(-yaw(t0), th(t0))
        f_body = rot.T @ (acc_world + np.array([0.0, 0.0, G]))
        omega_world = np.array([0.0, 0.0, -yaw_d(t0)]) + rot @ np.array([0.0, th_d(t0), 0.0])
        gyro_body = rot.T @ omega_world
        veh.set_state(
            v_m_s=v(t0),
            pitch_rad=th(t0),
            pitch_rate_rad_s=th_d(t0),
            yaw_rad=yaw(t0),
            yaw_rate_rad_s=yaw_d(t0),
        )
        veh.v_dot_m_s2, veh.pitch_acc_rad_s2, veh.yaw_acc_rad_s2 = v_d(t0), th_dd(t0), yaw_dd(t0)
        imu.sample(veh)
        got_f = (imu.accel_x_m_s2, imu.accel_y_m_s2, imu.accel_z_m_s2)
        got_w = (imu.gyro_x_rad_s, imu.gyro_y_rad_s, imu.gyro_z_rad_s)
        assert got_f == pytest.approx(tuple(f_body), abs=2e-5)
        assert got_w == pytest.approx(tuple(gyro_body), abs=1e-12)


def test_noise_is_reproducible_under_a_seed_and_has_the_set_spread() -> None:
    params = ImuParams(gyro_noise_rad_s=0.01, accel_noise_m_s2=0.05, quantise=False)
    veh = Vehicle(VehicleParams())

    def run(seed: int) -> list[tuple[float, ...]]:
        imu = ImuModel(params, seed=seed)
        out = []
        for _ in range(2000):
            imu.sample(veh)
            out.append((imu.gyro_x_rad_s, imu.gyro_z_rad_s, imu.accel_x_m_s2, imu.accel_z_m_s2))
        return out

    a, b, c = run(7), run(7), run(8)
    assert a == b
    assert a != c
    arr = np.array(a)
    assert np.std(arr[:, 0]) == pytest.approx(0.01, rel=0.1)
    assert np.std(arr[:, 2]) == pytest.approx(0.05, rel=0.1)
    assert np.mean(arr[:, 3]) == pytest.approx(G, abs=0.01)
    imu = ImuModel(params, seed=7)
    imu.sample(veh)
    first = imu.gyro_x_rad_s
    imu.reseed(7)
    imu.sample(veh)
    assert imu.gyro_x_rad_s == first


def test_bias_is_added_and_outputs_are_quantised_and_saturated() -> None:
    params = ImuParams(gyro_bias_rad_s=(0.01, -0.02, 0.03), accel_bias_m_s2=(0.1, 0.2, -0.3))
    veh = Vehicle(VehicleParams())
    veh.set_state(yaw_rate_rad_s=0.3)
    veh.v_dot_m_s2 = veh.pitch_acc_rad_s2 = veh.yaw_acc_rad_s2 = 0.0
    imu = ImuModel(ImuParams(gyro_noise_rad_s=0.003, accel_noise_m_s2=0.02), seed=3)
    imu.sample(veh)
    for value, lsb in (
        (imu.gyro_x_rad_s, RATE_LSB_RAD_S),
        (imu.gyro_z_rad_s, RATE_LSB_RAD_S),
        (imu.accel_x_m_s2, ACCEL_LSB_M_S2),
        (imu.accel_z_m_s2, ACCEL_LSB_M_S2),
    ):
        assert value / lsb == pytest.approx(round(value / lsb), abs=1e-6)
    imu = ImuModel(params)
    imu.sample(veh)
    assert imu.gyro_x_rad_s == pytest.approx(0.01, abs=RATE_LSB_RAD_S)
    assert imu.gyro_z_rad_s == pytest.approx(-0.3 + 0.03, abs=RATE_LSB_RAD_S)
    assert imu.accel_y_m_s2 == pytest.approx(0.2, abs=ACCEL_LSB_M_S2)
    assert imu.accel_z_m_s2 == pytest.approx(G - 0.3, abs=ACCEL_LSB_M_S2)
    veh.set_state(yaw_rate_rad_s=10.0)  # 573 °/s, beyond the ±163.84 °/s range
    veh.v_dot_m_s2 = veh.pitch_acc_rad_s2 = veh.yaw_acc_rad_s2 = 0.0
    imu.sample(veh)
    assert imu.gyro_z_rad_s == pytest.approx(-math.radians(163.84), abs=RATE_LSB_RAD_S)


@pytest.mark.parametrize(
    ("kw", "field"),
    [
        ({"mount_z_m": math.nan}, "mount_z_m"),
        ({"gyro_noise_rad_s": -1.0}, "gyro_noise_rad_s"),
        ({"accel_bias_m_s2": (0.0, math.inf, 0.0)}, "accel_bias_m_s2"),
        ({"gyro_bias_rad_s": (0.0, 0.0)}, "three components"),
        ({"rate_lsb_rad_s": 0.0}, "rate_lsb_rad_s"),
    ],
)
def test_bad_imu_parameters_are_rejected(kw: dict, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        ImuParams(**kw)

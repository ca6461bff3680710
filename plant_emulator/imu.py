"""IMU on the chassis (Bosch MM7.10 style): gyro rates and specific force at the mount point.

API:
    ImuParams(mount_x_m=0.0, mount_y_m=0.0, mount_z_m=0.3,
              gyro_bias_rad_s=(0, 0, 0), accel_bias_m_s2=(0, 0, 0),
              gyro_noise_rad_s=0.0, accel_noise_m_s2=0.0, quantise=True,
              rate_lsb_rad_s=0.005 °/s, accel_lsb_m_s2=0.000127465 g,
              rate_range_rad_s=±163.84 °/s, accel_range_m_s2=±4.1768 g)
    ImuModel(params: ImuParams | None = None, seed: int = 0)
    ImuModel.sample(vehicle: Vehicle) -> None
        fills gyro_x_rad_s, gyro_y_rad_s, gyro_z_rad_s, accel_x_m_s2, accel_y_m_s2, accel_z_m_s2
    ImuModel.reseed(seed) -> None

Axes: ISO 8855, fixed to the chassis, x forward, y left, z up at upright (docs/conventions.md).
The mount point is given in those axes relative to the axle midpoint. Kinematics (heading frame
h: forward, left, up; yaw rate r = −ω_y is counter-clockwise):

    chassis angular velocity Ω_h = (0, ω_p, r), Ω̇_h = (−r·ω_p, ω̇_p, ṙ)
    axle acceleration a0_h = (v̇, r·v, 0)
    a_p = a0 + Ω̇×p + Ω×(Ω×p)        (linear + tangential + centripetal)
    specific force f = a_p + g·ẑ, rotated into the sensor axes
    gyro = (−r·sin θ_p, ω_p, r·cos θ_p)

so at rest and level f_z = +g, leaning forward f_x = −g·sin θ_p, and gyro_z = −ω_y at upright.
Then bias + white Gaussian noise (random.Random(seed), reproducible), saturation to the frame
range and rounding to the CAN resolution.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

from plant_emulator.dynamics import PITCH_RAD, PITCH_RATE_RAD_S, V_M_S, YAW_RATE_RAD_S, Vehicle

G_STANDARD = 9.80665
RATE_LSB_RAD_S = math.radians(0.005)
ACCEL_LSB_M_S2 = 0.000127465 * G_STANDARD
RATE_RANGE_RAD_S = math.radians(163.84)
ACCEL_RANGE_M_S2 = 4.1768 * G_STANDARD


@dataclass
class ImuParams:
    """Mount point, errors and resolution of the IMU."""

    mount_x_m: float = 0.0
    mount_y_m: float = 0.0
    mount_z_m: float = 0.3
    # (x, y, z); checked for three components below (a typed 3-tuple would make a compiled
    # build raise a bare TypeError before the check could name the field).
    gyro_bias_rad_s: tuple[float, ...] = (0.0, 0.0, 0.0)
    accel_bias_m_s2: tuple[float, ...] = (0.0, 0.0, 0.0)
    gyro_noise_rad_s: float = 0.0
    accel_noise_m_s2: float = 0.0
    quantise: bool = True
    rate_lsb_rad_s: float = RATE_LSB_RAD_S
    accel_lsb_m_s2: float = ACCEL_LSB_M_S2
    rate_range_rad_s: float = RATE_RANGE_RAD_S
    accel_range_m_s2: float = ACCEL_RANGE_M_S2

    def __post_init__(self) -> None:
        values = [
            ("mount_x_m", self.mount_x_m),
            ("mount_y_m", self.mount_y_m),
            ("mount_z_m", self.mount_z_m),
        ]
        if len(self.gyro_bias_rad_s) != 3 or len(self.accel_bias_m_s2) != 3:
            raise ValueError("ImuParams: biases need three components (x, y, z)")
        values += [(f"gyro_bias_rad_s[{i}]", b) for i, b in enumerate(self.gyro_bias_rad_s)]
        values += [(f"accel_bias_m_s2[{i}]", b) for i, b in enumerate(self.accel_bias_m_s2)]
        for name, value in values:
            if not math.isfinite(value):
                raise ValueError(f"ImuParams.{name} must be finite, got {value!r}")
        for name in ("gyro_noise_rad_s", "accel_noise_m_s2"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"ImuParams.{name} must be >= 0, got {value!r}")
        for name in ("rate_lsb_rad_s", "accel_lsb_m_s2", "rate_range_rad_s", "accel_range_m_s2"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"ImuParams.{name} must be > 0, got {value!r}")


class ImuModel:
    """Samples the IMU from a Vehicle; outputs are attributes, filled in place."""

    def __init__(self, params: ImuParams | None = None, seed: int = 0) -> None:
        self.params = params if params is not None else ImuParams()
        self._rng = random.Random(seed)
        self.gyro_x_rad_s = 0.0
        self.gyro_y_rad_s = 0.0
        self.gyro_z_rad_s = 0.0
        self.accel_x_m_s2 = 0.0
        self.accel_y_m_s2 = 0.0
        self.accel_z_m_s2 = 0.0

    def reseed(self, seed: int) -> None:
        """Restart the noise sequence."""
        self._rng.seed(seed)

    def sample(self, vehicle: Vehicle) -> None:
        """Read the vehicle's current state and accelerations into the six outputs."""
        p = self.params
        st = vehicle.state
        v = st[V_M_S]
        th = st[PITCH_RAD]
        wp = st[PITCH_RATE_RAD_S]
        r = -st[YAW_RATE_RAD_S]  # counter-clockwise yaw rate
        v_dot, wp_dot, wy_dot = vehicle.accelerations()
        r_dot = -wy_dot
        s = math.sin(th)
        c = math.cos(th)
        px_b, py, pz_b = p.mount_x_m, p.mount_y_m, p.mount_z_m
        # Mount point in the heading frame.
        px = px_b * c + pz_b * s
        pz = -px_b * s + pz_b * c
        # Tangential Ω̇ × p, with Ω̇ = (ax, ay, az).
        ax, ay, az = -r * wp, wp_dot, r_dot
        tx = ay * pz - az * py
        ty = az * px - ax * pz
        tz = ax * py - ay * px
        # Centripetal Ω × (Ω × p), with Ω = (0, wp, r).
        ux = wp * pz - r * py
        uy = r * px
        uz = -wp * px
        cx = wp * uz - r * uy
        cy = r * ux
        cz = -wp * ux
        fx = v_dot + tx + cx
        fy = r * v + ty + cy
        fz = tz + cz + vehicle.params.gravity_m_s2
        gb = p.gyro_bias_rad_s
        ab = p.accel_bias_m_s2
        gauss = self._rng.gauss
        gn = p.gyro_noise_rad_s
        an = p.accel_noise_m_s2
        gx = -r * s + gb[0]
        gy = wp + gb[1]
        gz = r * c + gb[2]
        sx = c * fx - s * fz + ab[0]
        sy = fy + ab[1]
        sz = s * fx + c * fz + ab[2]
        if gn > 0.0:
            gx += gauss(0.0, gn)
            gy += gauss(0.0, gn)
            gz += gauss(0.0, gn)
        if an > 0.0:
            sx += gauss(0.0, an)
            sy += gauss(0.0, an)
            sz += gauss(0.0, an)
        self.gyro_x_rad_s = _sensor(gx, p.rate_range_rad_s, p.rate_lsb_rad_s, p.quantise)
        self.gyro_y_rad_s = _sensor(gy, p.rate_range_rad_s, p.rate_lsb_rad_s, p.quantise)
        self.gyro_z_rad_s = _sensor(gz, p.rate_range_rad_s, p.rate_lsb_rad_s, p.quantise)
        self.accel_x_m_s2 = _sensor(sx, p.accel_range_m_s2, p.accel_lsb_m_s2, p.quantise)
        self.accel_y_m_s2 = _sensor(sy, p.accel_range_m_s2, p.accel_lsb_m_s2, p.quantise)
        self.accel_z_m_s2 = _sensor(sz, p.accel_range_m_s2, p.accel_lsb_m_s2, p.quantise)


def _sensor(value: float, limit: float, lsb: float, quantise: bool) -> float:
    """Saturate to ±limit, then round to a multiple of lsb when quantise is set."""
    if value > limit:
        value = limit
    elif value < -limit:
        value = -limit
    if quantise:
        value = round(value / lsb) * lsb
    return value

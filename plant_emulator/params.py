"""Physical parameters of the two-wheeled vehicle (paper Table I) and their derived constants.

API:
    VehicleParams(...)                       frozen dataclass, validated in __post_init__
    VehicleParams.with_load(mass_kg, height_m=None) -> VehicleParams
    MassProperties.from_params(params)       the constants the equations of motion use

Meaning of the fields (SI units, names carry them):

- chassis_mass_kg (M_P), cg_height_m (L: axle to chassis CG, along the chassis axis).
- pitch_inertia_kg_m2 (J_Pθ), yaw_inertia_kg_m2 (J_Pδ), roll_inertia_kg_m2: principal moments
  of the chassis about its own CG (pitch about an axis parallel to the axle, yaw about the chassis
  axis that is vertical at upright, roll about the forward axis).
- wheel_inertia_kg_m2 (J_RL = J_RR): spin inertia of one wheel with its rotor, about the axle.
  wheel_diameter_inertia_kg_m2: inertia of one wheel about a diameter (enters the yaw inertia).
- wheel_mass_kg: mass of one wheel (M_RL = M_RR), wheel_radius_m (R), track_width_m (D).
- ground_friction (the paper's b) [N·m·s/rad]: viscous rolling friction of each wheel against
  the ground, a torque −b·φ̇ on the wheel, φ̇ its absolute spin rate. It makes A22 and A66
  negative. axle_friction [N·m·s/rad]: viscous friction in each hub between wheel and chassis,
  a torque −b_a·(φ̇ − θ̇_p) on the wheel and its reaction on the chassis (default 0; when it is
  not zero the linearisation also has A24, A42, A44).
- load_mass_kg, load_height_m: an extra point mass on the chassis axis (rider's load); height
  above the axle, None = at the chassis CG. It is merged into the chassis (mass, CG, inertias).
- gear_ratio: motor turns per wheel turn. The dynamics do not use it (wheel_inertia_kg_m2
  already includes the rotor's reflected inertia, gear²·J_rotor); the drive and encoder model
  take theirs from DriveParams.gear_ratio, which should be set to the same value.
- gravity_m_s2.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

_POSITIVE_FIELDS = (
    "chassis_mass_kg",
    "cg_height_m",
    "pitch_inertia_kg_m2",
    "yaw_inertia_kg_m2",
    "roll_inertia_kg_m2",
    "wheel_inertia_kg_m2",
    "wheel_mass_kg",
    "wheel_radius_m",
    "track_width_m",
    "gear_ratio",
    "gravity_m_s2",
)
_NON_NEGATIVE_FIELDS = (
    "wheel_diameter_inertia_kg_m2",
    "ground_friction",
    "axle_friction",
    "load_mass_kg",
)


@dataclass(frozen=True)
class VehicleParams:
    """Table I vehicle; every field is checked when the object is built (ValueError names it)."""

    chassis_mass_kg: float = 135.0
    cg_height_m: float = 1.0
    pitch_inertia_kg_m2: float = 27.6
    yaw_inertia_kg_m2: float = 3.478
    roll_inertia_kg_m2: float = 27.6
    wheel_inertia_kg_m2: float = 0.11
    wheel_diameter_inertia_kg_m2: float = 0.0
    wheel_mass_kg: float = 5.5
    wheel_radius_m: float = 0.2
    track_width_m: float = 0.6
    ground_friction: float = 0.03
    axle_friction: float = 0.0
    load_mass_kg: float = 0.0
    load_height_m: float | None = None
    gear_ratio: float = 1.0
    gravity_m_s2: float = 9.80665

    def __post_init__(self) -> None:
        for name in (*_POSITIVE_FIELDS, *_NON_NEGATIVE_FIELDS):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"VehicleParams.{name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"VehicleParams.{name} must be finite, got {value!r}")
        for name in _POSITIVE_FIELDS:
            if getattr(self, name) <= 0.0:
                raise ValueError(f"VehicleParams.{name} must be > 0, got {getattr(self, name)!r}")
        for name in _NON_NEGATIVE_FIELDS:
            if getattr(self, name) < 0.0:
                raise ValueError(f"VehicleParams.{name} must be >= 0, got {getattr(self, name)!r}")
        h = self.load_height_m
        if h is not None and (
            isinstance(h, bool) or not isinstance(h, int | float) or not math.isfinite(h)
        ):
            raise ValueError(f"VehicleParams.load_height_m must be a finite number, got {h!r}")
        if MassProperties.from_params(self).cg_height_m <= 0.0:
            raise ValueError(
                "VehicleParams.load_height_m puts the combined chassis CG at or below the axle"
            )

    def with_load(self, mass_kg: float, height_m: float | None = None) -> VehicleParams:
        """A copy carrying an extra point mass `mass_kg` at `height_m` above the axle."""
        return dataclasses.replace(self, load_mass_kg=mass_kg, load_height_m=height_m)


@dataclass(frozen=True)
class MassProperties:
    """Constants of the equations of motion, with the load merged into the chassis.

    m11 = M + 2·m_w + 2·J_w/R² (forward), m12 = M·L (forward–pitch coupling, × cos θ_p),
    jp = J_Pθ + M·L² (chassis pitch inertia about the axle); yaw inertia
    I_y(θ_p) = yaw0 + k_yaw·sin²θ_p with yaw0 = J_Pδ + m_w·D²/2 + 2·J_wd + J_w·D²/(2R²) and
    k_yaw = J_roll − J_Pδ + M·L².
    """

    mass_kg: float
    cg_height_m: float
    pitch_inertia_kg_m2: float
    yaw_inertia_kg_m2: float
    roll_inertia_kg_m2: float
    m11: float
    m12: float
    jp: float
    yaw0: float
    k_yaw: float

    @staticmethod
    def from_params(p: VehicleParams) -> MassProperties:
        """Merge the load into the chassis (parallel-axis theorem) and form the constants."""
        m_c, l_c = p.chassis_mass_kg, p.cg_height_m
        m_l = p.load_mass_kg
        h_l = l_c if p.load_height_m is None else p.load_height_m
        m = m_c + m_l
        l_cg = (m_c * l_c + m_l * h_l) / m
        # Both CGs lie on the chassis axis, so the yaw (axial) moment does not change.
        shift = m_c * (l_c - l_cg) ** 2 + m_l * (h_l - l_cg) ** 2
        i_pitch = p.pitch_inertia_kg_m2 + shift
        i_roll = p.roll_inertia_kg_m2 + shift
        i_yaw = p.yaw_inertia_kg_m2
        r, d = p.wheel_radius_m, p.track_width_m
        jw, mw = p.wheel_inertia_kg_m2, p.wheel_mass_kg
        return MassProperties(
            mass_kg=m,
            cg_height_m=l_cg,
            pitch_inertia_kg_m2=i_pitch,
            yaw_inertia_kg_m2=i_yaw,
            roll_inertia_kg_m2=i_roll,
            m11=m + 2.0 * mw + 2.0 * jw / (r * r),
            m12=m * l_cg,
            jp=i_pitch + m * l_cg * l_cg,
            yaw0=i_yaw
            + 0.5 * mw * d * d
            + 2.0 * p.wheel_diameter_inertia_kg_m2
            + 0.5 * jw * d * d / (r * r),
            k_yaw=i_roll - i_yaw + m * l_cg * l_cg,
        )

"""Linearisation at upright, steady lean, and the paper's disturbance mapping.

API:
    linearize(params: VehicleParams) -> Linearization
    Linearization.as_dict() -> dict[str, float]
    paper_disturbance_to_physical(params, f2, f4, f6) -> (f_dRL, f_dRR, f_dP)
    steady_lean_torque_nm(params, pitch_rad, speed_m_s=0.0) -> float
    steady_lean_acceleration_m_s2(params, pitch_rad, speed_m_s=0.0) -> float

The reduced model (paper eqs 4/6/7/8, signs in docs/conventions.md):

    v̇   = A22·v + A23·θ_p + A24·ω_p + B2·C_θ + B23·f_dRL + B24·f_dRR + B25·f_dP
    ω̇_p = A42·v + A43·θ_p + A44·ω_p + B4·C_θ + B43·f_dRL + B44·f_dRR + B45·f_dP
    ω̇_y = A66·ω_y + B6·C_y + B63·f_dRL + B64·f_dRR

C_θ = C_L + C_R, C_y = C_L − C_R. A24 and A44 come from axle friction only (0 by default);
A42 (friction at speed also pitches the chassis) is small and left out by the paper.
B43 = B44 ≠ 0: a torque on a wheel also pitches the chassis through the M·L·cos θ_p coupling;
the paper's eq 2 omits it (recorded as a correction in docs/physics.md). Everything is derived
from the same MassProperties as the nonlinear model, for any parameter set.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from plant_emulator.params import MassProperties, VehicleParams

CONVENTION = (
    "SI; v fwd+, theta_p fwd lean+, omega_y right turn+; C_theta=C_L+C_R, C_y=C_L-C_R; "
    "f_dRL/f_dRR wheel torques [N m] wheel-fwd+, f_dP chassis torque [N m] fwd-lean+; "
    "docs/conventions.md"
)


@dataclass(frozen=True)
class Linearization:
    """Coefficients of the reduced model at upright (SI units, see the module docstring)."""

    A22: float
    A23: float
    A24: float
    A42: float
    A43: float
    A44: float
    A66: float
    B2: float
    B4: float
    B6: float
    B23: float
    B24: float
    B25: float
    B43: float
    B44: float
    B45: float
    B63: float
    B64: float

    def as_dict(self) -> dict[str, float]:
        """All coefficients by name."""
        return asdict(self)


def linearize(params: VehicleParams) -> Linearization:
    """Linearise the nonlinear model at upright, at rest, with zero inputs."""
    mp = MassProperties.from_params(params)
    r = params.wheel_radius_m
    d = params.track_width_m
    b = params.ground_friction
    ba = params.axle_friction
    m11, m12, jp = mp.m11, mp.m12, mp.jp
    det = m11 * jp - m12 * m12
    # Inverse of the 2×2 mass matrix at θ_p = 0.
    i11, i12, i22 = jp / det, -m12 / det, m11 / det
    # Generalized-force sensitivities (forward row, pitch row).
    qv_v, qv_wp = -2.0 * (b + ba) / (r * r), 2.0 * ba / r
    qp_th, qp_v, qp_wp = m12 * params.gravity_m_s2, 2.0 * ba / r, 0.0 - 2.0 * ba
    qv_c, qp_c = 1.0 / r, -1.0  # per unit C_θ
    qv_w = 1.0 / r  # per unit wheel disturbance (no pitch component)
    yaw0 = mp.yaw0
    return Linearization(
        A22=i11 * qv_v + i12 * qp_v,
        A23=i12 * qp_th,
        A24=i11 * qv_wp + i12 * qp_wp,
        A42=i12 * qv_v + i22 * qp_v,
        A43=i22 * qp_th,
        A44=i12 * qv_wp + i22 * qp_wp,
        A66=-(b + ba) * d * d / (2.0 * r * r * yaw0),
        B2=i11 * qv_c + i12 * qp_c,
        B4=i12 * qv_c + i22 * qp_c,
        B6=d / (2.0 * r * yaw0),
        B23=i11 * qv_w,
        B24=i11 * qv_w,
        B25=i12,
        B43=i12 * qv_w,
        B44=i12 * qv_w,
        B45=i22,
        B63=d / (2.0 * r * yaw0),
        B64=-d / (2.0 * r * yaw0),
    )


def paper_disturbance_to_physical(
    params: VehicleParams, f2: float, f4: float, f6: float
) -> tuple[float, float, float]:
    """Physical disturbances (f_dRL, f_dRR, f_dP) [N·m] whose linearised effect at upright is the
    paper's additive accelerations f2 [m/s²] in v̇, f4 [rad/s²] in ω̇_p, f6 [rad/s²] in ω̇_y.

    Solves the full 3×3 input map (including B43 = B44, which the paper leaves out), so the
    nonlinear plant driven by the result reproduces f2, f4, f6 exactly at upright.
    """
    for name, value in (("f2", f2), ("f4", f4), ("f6", f6)):
        if not math.isfinite(value):
            raise ValueError(f"paper_disturbance_to_physical: {name} must be finite")
    lin = linearize(params)
    # Symmetric/antisymmetric split: f_dRL = s + a, f_dRR = s − a.
    a = f6 / (2.0 * lin.B63)
    # [f2; f4] = [[2·B23, B25], [2·B43, B45]] · [s; f_dP]
    m00, m01, m10, m11 = 2.0 * lin.B23, lin.B25, 2.0 * lin.B43, lin.B45
    det = m00 * m11 - m01 * m10
    s = (m11 * f2 - m01 * f4) / det
    f_dp = (m00 * f4 - m10 * f2) / det
    return s + a, s - a, f_dp


def steady_lean_torque_nm(params: VehicleParams, pitch_rad: float, speed_m_s: float = 0.0) -> float:
    """Total wheel torque C_θ [N·m] that holds a constant lean θ_p (ω_p = ω̇_p = 0, no yaw).

    From the nonlinear equations with θ̈_p = 0: m11·v̇ = Q_v and m12·cos θ·v̇ = m12·g·sin θ + Q_θ,
    which gives C_θ = [m12·g·s + 2·b_a·v/R + m12·c·2(b+b_a)·v/(m11·R²)] / (1 + m12·c/(m11·R)).
    The vehicle then accelerates at steady_lean_acceleration_m_s2 (frictionless:
    v̇ = m12·g·sin θ / (m11·R + m12·cos θ), i.e. ≈ g·L·sin θ/(R + L·cos θ) for light wheels: the
    resultant ground force passes through the system CG). With friction C_θ depends on v.
    """
    if not (math.isfinite(pitch_rad) and math.isfinite(speed_m_s)):
        raise ValueError("steady_lean_torque_nm: pitch_rad and speed_m_s must be finite")
    mp = MassProperties.from_params(params)
    r = params.wheel_radius_m
    b, ba = params.ground_friction, params.axle_friction
    s, c = math.sin(pitch_rad), math.cos(pitch_rad)
    m11, m12 = mp.m11, mp.m12
    num = (
        m12 * params.gravity_m_s2 * s
        + 2.0 * ba * speed_m_s / r
        + m12 * c * 2.0 * (b + ba) * speed_m_s / (m11 * r * r)
    )
    return num / (1.0 + m12 * c / (m11 * r))


def steady_lean_acceleration_m_s2(
    params: VehicleParams, pitch_rad: float, speed_m_s: float = 0.0
) -> float:
    """Forward acceleration v̇ [m/s²] while steady_lean_torque_nm holds the lean θ_p."""
    mp = MassProperties.from_params(params)
    r = params.wheel_radius_m
    b, ba = params.ground_friction, params.axle_friction
    c_theta = steady_lean_torque_nm(params, pitch_rad, speed_m_s)
    return (c_theta / r - 2.0 * (b + ba) * speed_m_s / (r * r)) / mp.m11

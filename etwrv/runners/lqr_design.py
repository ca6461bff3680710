"""LQR baseline design on the plant's linearisation (full knowledge of the parameters).

Posture and speed: state [∫v_e, v_e, θ_p, ω_p] (the integral gives zero steady-state speed error
under constant disturbances, as the sliding laws' integral term does), input C_θ:
    d/dt ∫v_e = v_e,  v̇ = A22·v + A23·θ + A24·ω + B2·C_θ,  θ̇ = ω,
    ω̇ = A42·v + A43·θ + A44·ω + B4·C_θ
Yaw: state [θ_y,e, ω_y], ω̇_y = A66·ω_y + B6·C_y. u = −K·x; the gains go into
ControlConfig.lqr_posture_gains / lqr_yaw_gains (firmware_py cannot import plant_emulator).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from plant_emulator.linearize import linearize
from plant_emulator.params import VehicleParams

# Weights (Bryson: the deviation that costs one unit): 0.01 m of integrated speed error, 0.08 m/s,
# 0.1 rad of pitch, 0.3 rad/s of pitch rate; 20 N·m of C_θ (chosen by a sweep on fig3, docs).
# Yaw: 0.15 rad, 0.8 rad/s; 20 N·m
# (keeps the peak yaw rate of fig4 inside the gyro range).
POSTURE_Q = np.diag([1 / 0.01**2, 1 / 0.08**2, 1 / 0.1**2, 1 / 0.3**2])
POSTURE_R = np.array([[1 / 20.0**2]])
YAW_Q = np.diag([1 / 0.15**2, 1 / 0.8**2])
YAW_R = np.array([[1 / 20.0**2]])


def _lqr(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
    p = scipy.linalg.solve_continuous_are(a, b, q, r)
    return np.linalg.solve(r, b.T @ p)


def posture_matrices(params: VehicleParams) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of the posture-and-speed subsystem with the speed-error integral."""
    lin = linearize(params)
    a = np.array(
        [
            [0.0, 1.0, 0.0, 0.0],
            [0.0, lin.A22, lin.A23, lin.A24],
            [0.0, 0.0, 0.0, 1.0],
            [0.0, lin.A42, lin.A43, lin.A44],
        ]
    )
    b = np.array([[0.0], [lin.B2], [0.0], [lin.B4]])
    return a, b


def lqr_gains(
    params: VehicleParams,
) -> tuple[tuple[float, float, float, float], tuple[float, float]]:
    """(K_posture, K_yaw) for u = −K·x on the linearisation of `params`."""
    a, b = posture_matrices(params)
    k_p = _lqr(a, b, POSTURE_Q, POSTURE_R)[0]
    lin = linearize(params)
    a_y = np.array([[0.0, 1.0], [0.0, lin.A66]])
    b_y = np.array([[0.0], [lin.B6]])
    k_y = _lqr(a_y, b_y, YAW_Q, YAW_R)[0]
    return (
        (float(k_p[0]), float(k_p[1]), float(k_p[2]), float(k_p[3])),
        (float(k_y[0]), float(k_y[1])),
    )

"""How fast can fig3's vehicle brake from 0.8 m/s inside |θ_p| ≤ bound? (docs/control.md §7)

A lower bound for any controller: open-loop optimal torque with perfect knowledge of the
linearised plant (+20 kg, b = 0.03) and of the f2 = f4 = 0.5 disturbance, |C_θ| ≤ 100 N·m,
starting at rest in the 0.8 m/s cruise equilibrium and ending in the equilibrium at rest; the
settle time is the first T after which |v| ≤ 0.04 m/s holds (1 s checked). Feasibility of a
given T is a linear program (states and torques as variables, ZOH steps of 20 ms); the minimum T
is found by bisection on the 20 ms grid: 2.00 s at 10°, 2.58 s at 9.5° (docs/control.md
checks its figures against this program: tests/test_doc_numbers_control.py). So the 10° /
3.0 s pair of targets is not excluded by physics, but the margin is small for a feedback law
that does not know the disturbance (the shipped design's figures: docs/control.md §7).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg
import scipy.optimize
import scipy.sparse

from plant_emulator.linearize import linearize
from plant_emulator.scenario import load_scenario

DT_S = 0.02
HOLD_STEPS = 50  # 1 s inside the band after T
F_PAPER = (0.5, 0.5)  # f2 [m/s²], f4 [rad/s²]


def _plant() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    lin = linearize(load_scenario("fig3").vehicle_params())
    a = np.array([[lin.A22, lin.A23, lin.A24], [0.0, 0.0, 1.0], [lin.A42, lin.A43, lin.A44]])
    b = np.array([lin.B2, 0.0, lin.B4])
    f = np.array([F_PAPER[0], 0.0, F_PAPER[1]])
    big = np.zeros((5, 5))
    big[:3, :3] = a
    big[:3, 3] = b
    big[:3, 4] = f
    m = scipy.linalg.expm(big * DT_S)
    # Equilibria (v fixed, ω = 0): A23·θ + B2·C = −(A22·v + f2), A43·θ + B4·C = −(A42·v + f4).
    eq = np.array([[lin.A23, lin.B2], [lin.A43, lin.B4]])
    x_start = np.array([0.8, np.linalg.solve(eq, -np.array([lin.A22 * 0.8 + f[0],
                                                            lin.A42 * 0.8 + f[2]]))[0], 0.0])
    x_end = np.array([0.0, np.linalg.solve(eq, -np.array([f[0], f[2]]))[0], 0.0])
    return m[:3, :3], m[:3, 3], m[:3, 4], x_start, x_end


def braking_feasible(settle_s: float, pitch_bound_rad: float) -> bool:
    """True if some torque sequence settles within settle_s keeping |θ_p| ≤ the bound."""
    ad, bd, fd, x_start, x_end = _plant()
    k_settle = round(settle_s / DT_S)
    n = k_settle + HOLD_STEPS
    n_x = 3 * (n + 1)
    rows: list[int] = []
    cols: list[int] = []
    vals: list[float] = []
    rhs: list[float] = []

    def row(entries: list[tuple[int, float]], value: float) -> None:
        r = len(rhs)
        for col, v in entries:
            rows.append(r)
            cols.append(col)
            vals.append(v)
        rhs.append(value)

    for i in range(3):
        row([(i, 1.0)], float(x_start[i]))
        row([(3 * n + i, 1.0)], float(x_end[i]))
    for k in range(n):
        for i in range(3):
            row([(3 * (k + 1) + i, 1.0), *((3 * k + j, -ad[i, j]) for j in range(3)),
                 (n_x + k, -bd[i])], float(fd[i]))
    a_eq = scipy.sparse.csr_matrix((vals, (rows, cols)), shape=(len(rhs), n_x + n))
    bounds: list[tuple[float | None, float | None]] = []
    for k in range(n + 1):
        band = (-0.04, 0.04) if k >= k_settle else (None, None)
        bounds += [band, (-pitch_bound_rad, pitch_bound_rad), (None, None)]
    bounds += [(-100.0, 100.0)] * n
    res = scipy.optimize.linprog(np.zeros(n_x + n), A_eq=a_eq, b_eq=np.array(rhs),
                                 bounds=bounds, method="highs")
    return bool(res.status == 0)


def minimum_settle_s(pitch_bound_deg: float) -> float:
    """Bisection on braking_feasible to 20 ms."""
    lo, hi = 0.5, 4.0
    bound = math.radians(pitch_bound_deg)
    assert braking_feasible(hi, bound)
    while hi - lo > DT_S:
        mid = 0.5 * (lo + hi)
        if braking_feasible(mid, bound):
            hi = mid
        else:
            lo = mid
    return hi


def test_the_disturbance_needs_the_documented_lean() -> None:
    _, _, _, x_start, x_end = _plant()
    for lean_rad in (x_start[1], x_end[1]):  # cruising at 0.8 m/s and at rest
        assert -7.7 < math.degrees(lean_rad) < -7.5  # docs/control.md §3: −7.6°


def test_ten_degrees_and_three_seconds_are_not_excluded_by_physics() -> None:
    t10 = minimum_settle_s(10.0)
    t95 = minimum_settle_s(9.5)
    assert t10 < 3.0  # 2.00 s (docs/control.md)
    assert t10 < t95 < 3.0  # a tighter lean budget costs time (2.58 s at 9.5°)
    assert not braking_feasible(1.0, math.radians(10.0))

"""Q-format primitives: saturation at every operation, C division semantics, and the stated error
bounds of the table exp, sin/cos and atan2 (firmware_py.fixed.qmath, docs/fixed_point.md)."""

from __future__ import annotations

import math
import random

import pytest
from hypothesis import given
from hypothesis import strategies as st

from firmware_py.fixed import qmath as q
from firmware_py.fixed.qmath import (
    ATAN_ERROR_BOUND,
    EXP_ERROR_BOUND,
    FRAC16,
    FRAC24,
    ONE24,
    Q_MAX,
    Q_MIN,
    SIN_ERROR_BOUND,
)

int32 = st.integers(min_value=Q_MIN, max_value=Q_MAX)


@given(int32, int32)
def test_add_sub_mul_saturate_to_int32(a: int, b: int) -> None:
    for r in (q.add(a, b), q.sub(a, b), q.mul24(a, b), q.mul16(a, b), q.div(a, b or 1, FRAC24)):
        assert Q_MIN <= r <= Q_MAX
    exact = a + b
    assert q.add(a, b) == max(Q_MIN, min(Q_MAX, exact))
    prod = (a * b + (1 << 23)) >> 24
    assert q.mul24(a, b) == max(Q_MIN, min(Q_MAX, prod))


def test_saturation_at_the_limits() -> None:
    assert q.add(Q_MAX, 1) == Q_MAX
    assert q.sub(Q_MIN, 1) == Q_MIN
    assert q.mul24(Q_MAX, Q_MAX) == Q_MAX
    assert q.mul24(Q_MAX, Q_MIN) == Q_MIN
    assert -Q_MIN == Q_MAX  # symmetric range: negation never overflows
    assert q.to_q(1e12, FRAC24) == Q_MAX
    assert q.to_q(-1e12, FRAC16) == Q_MIN


def test_division_truncates_toward_zero_like_c() -> None:
    one = ONE24
    assert q.div(-one, 3 * one, FRAC24) == -(one // 3)  # C: -5592405, floor would be ...406
    assert q.div(one, -3 * one, FRAC24) == -(one // 3)
    assert q.div(7, 2, 0) == 3 and q.div(-7, 2, 0) == -3
    assert q.div(one, 0, FRAC24) == Q_MAX and q.div(-one, 0, FRAC24) == Q_MIN
    assert q.div(0, 0, FRAC24) == 0


def test_rounding_of_products_is_to_nearest() -> None:
    half = q.to_q(0.5, FRAC24)
    assert q.mul24(3, half) == 2  # 1.5 LSB rounds up
    assert q.mul24(-3, half) == -1  # −1.5 LSB: +half then arithmetic shift (ties toward +inf)


def test_check_fits_names_the_setting() -> None:
    with pytest.raises(ValueError, match=r"ControlConfig\.k6_nm_s_rad"):
        q.check_fits("k6_nm_s_rad", 1e6, FRAC16)
    assert q.check_fits("r1", 1.0, FRAC24) == ONE24


def test_exp_error_bound() -> None:
    worst = 0.0
    for i in range(0, 40001):
        x = i * 5e-4  # 0 .. 20, beyond which e^-x < 2e-9
        worst = max(worst, abs(q.exp_neg(q.to_q(x, FRAC24)) / ONE24 - math.exp(-x)))
    assert worst <= EXP_ERROR_BOUND
    assert q.exp_neg(0) == ONE24
    assert q.exp_neg(-5) == ONE24  # only non-positive exponents are used
    assert q.exp_neg(Q_MAX) == 0


def test_sin_cos_error_bound() -> None:
    worst = 0.0
    for i in range(-30000, 30001):
        a = i * 2.5e-4  # ±7.5 rad: more than a turn each way, every quadrant
        qa = q.to_q(a, FRAC24)
        worst = max(worst, abs(q.sin24(qa) / ONE24 - math.sin(a)),
                    abs(q.cos24(qa) / ONE24 - math.cos(a)))
    assert worst <= SIN_ERROR_BOUND


def test_atan2_error_bound_in_every_octant() -> None:
    rng = random.Random(3)
    worst = 0.0
    for _ in range(20000):
        y, x = rng.uniform(-20.0, 20.0), rng.uniform(-20.0, 20.0)
        got = q.atan2_24(q.to_q(y, FRAC24), q.to_q(x, FRAC24)) / ONE24
        worst = max(worst, abs(got - math.atan2(y, x)))
    for y, x in ((0.0, 1.0), (1.0, 0.0), (0.0, -1.0), (-1.0, 0.0), (1.0, 1.0), (-1.0, -1.0)):
        got = q.atan2_24(q.to_q(y, FRAC24), q.to_q(x, FRAC24)) / ONE24
        worst = max(worst, abs(got - math.atan2(y, x)))
    assert worst <= ATAN_ERROR_BOUND
    assert q.atan2_24(0, 0) == 0


def test_tilt_range_accuracy() -> None:
    """The estimator's use: atan2(−f_x, f_z) near upright with f in m/s² (Q8.24)."""
    for deg in range(-40, 41):
        th = math.radians(deg)
        fx, fz = -9.80665 * math.sin(th), 9.80665 * math.cos(th)
        got = q.atan2_24(q.to_q(-fx, FRAC24), q.to_q(fz, FRAC24)) / ONE24
        assert abs(got - th) <= ATAN_ERROR_BOUND

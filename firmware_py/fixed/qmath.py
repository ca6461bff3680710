"""Saturating Q-format arithmetic on int32 values with int64 intermediates (MCU-style).

Two formats cover every quantity of the control step (docs/fixed_point.md has the table):

* **Q8.24** (``FRAC24 = 24`` fraction bits, range ±128, resolution 5.96e-8): angles, rates,
  speeds, accelerations, dt, sliding surfaces, network inputs, centres, dilations, memberships
  and their derivatives, filter coefficients;
* **Q16.16** (``FRAC16 = 16``, range ±32768, resolution 1.53e-5): torques, network weights, ĝ,
  torque gains, adaptation rates.

Every value is a Python ``int`` that always lies in ``[Q_MIN, Q_MAX]`` = ±(2³¹ − 1): the
symmetric int32 range, so that negation and ``abs`` can never overflow (as with ARM's
saturating ``QSUB``/``SSAT``). Python ints are unbounded, so every operation here clamps its
result explicitly, exactly where a C port would saturate. Only shifts, multiplies, adds,
compares, integer division (truncating, as C does) and table lookups are used.

Products: ``mul(a, b, fb)`` = sat((a·b + 2^(fb−1)) >> fb): the int64 product rounded to
nearest, in the format of ``a`` when ``b`` has ``fb`` fraction bits. (a·b of two int32 always
fits int64.)

Transcendentals (tables are built once at import, as a C port would keep them in flash):

* ``exp_neg(q)`` = e^(−q) for q ≥ 0 in Q8.24: q·log₂e = n + f, 2^(−f) from a 257-entry Q30
  table with linear interpolation, then a right shift by n. Error ≤ ``EXP_ERROR_BOUND``
  (1.5e-6 absolute; analysis in docs/fixed_point.md, checked in tests/test_fixed_qmath.py).
* ``sin_cos(a)`` for an angle in Q8.24 rad: quadrant reduction and a 257-entry quarter-wave
  table, linear interpolation. Error ≤ ``SIN_ERROR_BOUND`` (6e-6).
* ``atan2(y, x)`` in Q8.24 rad: octant reduction, one division, a 257-entry table of atan on
  [0, 1], linear interpolation. Error ≤ ``ATAN_ERROR_BOUND`` (2e-6 rad).
"""

from __future__ import annotations

import math

Q_MAX = (1 << 31) - 1
Q_MIN = -Q_MAX
FRAC24 = 24
FRAC16 = 16
ONE24 = 1 << FRAC24
ONE16 = 1 << FRAC16
HALF24 = 1 << (FRAC24 - 1)
HALF16 = 1 << (FRAC16 - 1)
_MASK24 = ONE24 - 1

EXP_ERROR_BOUND = 1.5e-6
SIN_ERROR_BOUND = 6e-6
ATAN_ERROR_BOUND = 2e-6

TABLE_BITS = 8  # 256 segments, 257 entries per table
_SEG = 1 << TABLE_BITS
_SEG_SHIFT = FRAC24 - TABLE_BITS  # fraction bits left for the interpolation weight
_SEG_MASK = (1 << _SEG_SHIFT) - 1
_HALF_SEG = 1 << (_SEG_SHIFT - 1)


def sat(x: int) -> int:
    """Clamp to the symmetric int32 range."""
    return Q_MAX if x > Q_MAX else (Q_MIN if x < Q_MIN else x)


def to_q(value: float, frac_bits: int) -> int:
    """Float → Q (round to nearest, saturate). Only at the boundary (bus values, config)."""
    scaled = math.floor(value * (1 << frac_bits) + 0.5)
    return Q_MAX if scaled > Q_MAX else (Q_MIN if scaled < Q_MIN else int(scaled))


def to_float(q: int, frac_bits: int) -> float:
    """Q → float (exact for int32 values)."""
    return q / (1 << frac_bits)


def check_fits(name: str, value: float, frac_bits: int) -> int:
    """Convert a configuration value, refusing one that the format cannot hold."""
    limit = Q_MAX / (1 << frac_bits)
    if not -limit <= value <= limit:
        raise ValueError(
            f"ControlConfig.{name}: {value} does not fit Q{31 - frac_bits}.{frac_bits} "
            f"(|x| < {limit:.0f}) in the fixed backend"
        )
    return to_q(value, frac_bits)


def add(a: int, b: int) -> int:
    """Saturating a + b."""
    s = a + b
    return Q_MAX if s > Q_MAX else (Q_MIN if s < Q_MIN else s)


def sub(a: int, b: int) -> int:
    """Saturating a − b."""
    s = a - b
    return Q_MAX if s > Q_MAX else (Q_MIN if s < Q_MIN else s)


def mul24(a: int, b: int) -> int:
    """a·b with b in Q8.24; the result has a's format (rounded, saturated)."""
    p = (a * b + HALF24) >> FRAC24
    return Q_MAX if p > Q_MAX else (Q_MIN if p < Q_MIN else p)


def mul16(a: int, b: int) -> int:
    """a·b with b in Q16.16; the result has a's format (rounded, saturated)."""
    p = (a * b + HALF16) >> FRAC16
    return Q_MAX if p > Q_MAX else (Q_MIN if p < Q_MIN else p)


def div(num: int, den: int, frac_bits: int) -> int:
    """(num << frac_bits) / den truncated toward zero (C semantics), saturated; the result has
    num's format when den has frac_bits fraction bits. den = 0 saturates by num's sign."""
    if den == 0:
        return 0 if num == 0 else (Q_MAX if num > 0 else Q_MIN)
    n = num << frac_bits
    neg = (n < 0) != (den < 0)
    q = (n if n >= 0 else -n) // (den if den > 0 else -den)
    if neg:
        q = -q
    return Q_MAX if q > Q_MAX else (Q_MIN if q < Q_MIN else q)


def clamp(x: int, lo: int, hi: int) -> int:
    """x limited to [lo, hi]."""
    return lo if x < lo else (hi if x > hi else x)


# --- tables (flash constants in a C port) ------------------------------------------------
_EXP2_FRAC = 30  # 2^(−t) for t in [0, 1] in Q2.30
EXP2_TABLE = tuple(to_q(2.0 ** (-i / _SEG), _EXP2_FRAC) for i in range(_SEG + 1))
SIN_TABLE = tuple(to_q(math.sin(0.5 * math.pi * i / _SEG), FRAC24) for i in range(_SEG + 1))
ATAN_TABLE = tuple(to_q(math.atan(i / _SEG), FRAC24) for i in range(_SEG + 1))
LOG2E24 = to_q(1.0 / math.log(2.0), FRAC24)
TWO_OVER_PI24 = to_q(2.0 / math.pi, FRAC24)
PI24 = to_q(math.pi, FRAC24)
HALF_PI24 = to_q(0.5 * math.pi, FRAC24)
_EXP_ZERO_SHIFT = FRAC24 + 2  # 2^(−n) below half an LSB of Q8.24 → 0


def _interp(table: tuple[int, ...], frac: int) -> int:
    """Linear interpolation in a 257-entry table; frac in [0, ONE24] selects the position."""
    idx = frac >> _SEG_SHIFT
    if idx >= _SEG:
        return table[_SEG]
    rem = frac & _SEG_MASK
    t0 = table[idx]
    return t0 + (((table[idx + 1] - t0) * rem + _HALF_SEG) >> _SEG_SHIFT)


def exp_neg(q: int) -> int:
    """e^(−q) in Q8.24 for q ≥ 0 in Q8.24 (q < 0 is treated as 0: the kernel only needs
    non-positive exponents)."""
    if q <= 0:
        return ONE24
    y = mul24(q, LOG2E24)  # q·log2(e), Q8.24
    n = y >> FRAC24
    if n >= _EXP_ZERO_SHIFT:
        return 0
    m = _interp(EXP2_TABLE, y & _MASK24)  # 2^(−f), Q2.30
    shift = n + (_EXP2_FRAC - FRAC24)
    return (m + (1 << (shift - 1))) >> shift


def _sin_quarter(quadrant: int, frac: int) -> int:
    if quadrant == 0:
        return _interp(SIN_TABLE, frac)
    if quadrant == 1:
        return _interp(SIN_TABLE, ONE24 - frac)
    if quadrant == 2:
        return -_interp(SIN_TABLE, frac)
    return -_interp(SIN_TABLE, ONE24 - frac)


def sin24(a: int) -> int:
    """sin(a), a and result in Q8.24."""
    u = mul24(a, TWO_OVER_PI24)  # quarter turns
    return _sin_quarter((u >> FRAC24) & 3, u & _MASK24)


def cos24(a: int) -> int:
    """cos(a) = sin(a + π/2), a and result in Q8.24."""
    u = mul24(a, TWO_OVER_PI24)
    return _sin_quarter(((u >> FRAC24) + 1) & 3, u & _MASK24)


def atan2_24(y: int, x: int) -> int:
    """atan2(y, x) in Q8.24 rad for y, x in any common Q format; atan2(0, 0) = 0."""
    ax = x if x >= 0 else -x
    ay = y if y >= 0 else -y
    if ax == 0 and ay == 0:
        return 0
    if ay <= ax:
        angle = _interp(ATAN_TABLE, div(ay, ax, FRAC24))
    else:
        angle = HALF_PI24 - _interp(ATAN_TABLE, div(ax, ay, FRAC24))
    if x < 0:
        angle = PI24 - angle
    return -angle if y < 0 else angle

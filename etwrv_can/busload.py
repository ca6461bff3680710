"""Bus-load arithmetic for classic CAN frames (used by docs/can.md and the run metrics).

A classic data frame with an 11-bit ID and ``dlc`` data bytes is 44 + 8·dlc bits from SOF to the
end of EOF, plus 3 bits of interframe space: 47 + 8·dlc. Bit stuffing applies to the 34 + 8·dlc
bits from SOF to the end of the CRC field and adds at most ⌊(34 + 8·dlc − 1) / 4⌋ bits
(worst case); 29-bit IDs add 20 bits to both. The ``nominal`` figure has no stuffing.
"""

from __future__ import annotations

from collections.abc import Iterable


def frame_bits(dlc: int, extended: bool = False, worst_case: bool = False) -> int:
    """Bits one frame occupies on the bus, interframe space included."""
    if not 0 <= dlc <= 8:
        raise ValueError(f"classic CAN dlc is 0..8, got {dlc}")
    extra = 20 if extended else 0
    bits = 47 + 8 * dlc + extra
    if worst_case:
        bits += (34 + 8 * dlc + extra - 1) // 4
    return bits


def bus_load(frames: Iterable[tuple[float, int]], bitrate_bit_s: float,
             worst_case: bool = False) -> float:
    """Fraction of the bus used by ``frames`` = (frames per second, dlc) pairs, 11-bit IDs."""
    if not bitrate_bit_s > 0:
        raise ValueError("bitrate must be > 0")
    bits_s = sum(rate * frame_bits(dlc, worst_case=worst_case) for rate, dlc in frames)
    return bits_s / bitrate_bit_s

"""CRC-8/SAE-J1850 (poly 0x1D, init 0xFF, xorout 0xFF, not reflected; check("123456789") = 0x4B).

Used over bytes 0..6 of the IMU and rider frames, the CRC in byte 7. Bosch does not publish the
MM7.10's CRC; this choice is the project's own (docs/can.md). Table-driven, allocation-free.
"""

from __future__ import annotations

POLY = 0x1D
INIT = 0xFF
XOROUT = 0xFF


def _make_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ POLY) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


TABLE: tuple[int, ...] = _make_table()


def crc8_sae_j1850(data: bytes | bytearray, length: int = 7) -> int:
    """CRC over ``data[0:length]`` (default: the first 7 bytes of a frame). Real-time safe."""
    crc = INIT
    table = TABLE
    for i in range(length):
        crc = table[crc ^ data[i]]
    return crc ^ XOROUT

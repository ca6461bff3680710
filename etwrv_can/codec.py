"""Compiled codec: every DBC message turned once into a precomputed layout.

cantools parses etwrv.dbc at start-up; :class:`Codec` then compiles each message into shifts,
masks, scale/offset pairs and ``struct.Struct`` objects. At run time a :class:`FrameCodec`

* encodes from its ``values`` slots into the preallocated ``bytearray`` of its own reused
  ``can.Message`` (no dicts, no new objects of ours per frame), saturating every value first
  (NaN -> the signal's default, +/-inf and out-of-range -> the nearest limit, as moteus'
  ``saturate()`` does) so that ``encode()`` never raises for numeric input;
* decodes a frame's data into the same ``values`` slots and reports a wrong length by returning
  False instead of raising.

cantools is the judge of both directions (tests/test_codec.py). Limits: Intel byte order only,
no multiplexing, floats byte-aligned and unscaled (all that this DBC uses; anything else is
refused at compile time with a clear error).

Real-time safety: ``FrameCodec.encode``/``decode``/``in_range`` are allocation-free apart from
the Python ints and floats they must produce; everything else happens in ``Codec.__init__``.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import can
from cantools.database.can import Database
from cantools.database.can import Message as DbcMessage

from etwrv_can.dbc import shared_database

FLT_MAX = 3.4028234663852886e38  # largest finite IEEE float32
ODRIVE_CMD_BITS = 5  # CAN Simple: arbitration ID = node_id << 5 | cmd_id
ODRIVE_CMD_MASK = (1 << ODRIVE_CMD_BITS) - 1
ODRIVE_TEMPLATE_PREFIX = "Axis0_"  # the ODrive layouts are compiled from node 0's messages

# Kinds of integer conversion, mirroring cantools' conversion classes exactly.
_IDENTITY = 0  # scale 1, offset 0: the raw int
_LINEAR_INT = 1  # integer scale and offset: int arithmetic (cantools' LinearIntegerConversion)
_LINEAR = 2  # anything else: float arithmetic

_INT_PACKERS = {1: struct.Struct("<B"), 2: struct.Struct("<H"), 4: struct.Struct("<I"),
                8: struct.Struct("<Q")}


class SignalValues:
    """Base of the per-message value classes; each subclass has ``__slots__`` = its signals.

    Attribute names are the DBC signal names exactly (``values.Axis_State``). Integer signals
    hold ``int`` (raw or integer-scaled), scaled and float signals hold ``float``.
    """

    __slots__ = ()

    if TYPE_CHECKING:  # the slots are generated per message; tell the type checker so

        def __getattr__(self, name: str) -> Any: ...

        def __setattr__(self, name: str, value: Any) -> None: ...


class Layout:
    """The compiled, immutable layout of one DBC message (shared by all its FrameCodecs)."""

    def __init__(self, msg: DbcMessage) -> None:
        if msg.is_multiplexed():
            raise ValueError(f"{msg.name}: multiplexed messages are not supported")
        self.name: str = msg.name
        self.frame_id: int = msg.frame_id
        self.length: int = msg.length
        self.is_extended_id: bool = msg.is_extended_frame
        self.cycle_time_ms: int = int(msg.cycle_time or 0)
        self.signal_names: tuple[str, ...] = tuple(s.name for s in msg.signals)
        int_enc: list[tuple[Any, ...]] = []
        int_dec: list[tuple[Any, ...]] = []
        float_enc: list[tuple[Any, ...]] = []
        float_dec: list[tuple[Any, ...]] = []
        ranges: list[tuple[str, float, float]] = []
        defaults: list[tuple[str, float | int]] = []
        for sig in msg.signals:
            if sig.byte_order != "little_endian":
                raise ValueError(f"{msg.name}.{sig.name}: only Intel byte order is supported")
            if sig.start + sig.length > 8 * msg.length:
                raise ValueError(f"{msg.name}.{sig.name}: signal exceeds the frame length")
            if sig.is_float:
                if sig.start % 8 or sig.length not in (32, 64):
                    raise ValueError(f"{msg.name}.{sig.name}: float must be byte-aligned 32/64")
                if sig.scale != 1 or sig.offset != 0:
                    raise ValueError(f"{msg.name}.{sig.name}: scaled floats are not supported")
                st = struct.Struct("<f" if sig.length == 32 else "<d")
                big = FLT_MAX if sig.length == 32 else 1.7976931348623157e308
                lo = float(sig.minimum) if sig.minimum is not None else -big
                hi = float(sig.maximum) if sig.maximum is not None else big
                default = min(max(0.0, lo), hi)
                float_enc.append((sig.name, st.pack_into, sig.start // 8, lo, hi, default))
                float_dec.append((sig.name, st.unpack_from, sig.start // 8))
                ranges.append((sig.name, lo, hi))
                defaults.append((sig.name, default))
                continue
            mask = (1 << sig.length) - 1
            sign_bit = (1 << (sig.length - 1)) if sig.is_signed else 0
            raw_lo = -sign_bit if sig.is_signed else 0
            raw_hi = (sign_bit - 1) if sig.is_signed else mask
            scale, offset = sig.scale, sig.offset
            if scale == 1 and offset == 0:
                kind = _IDENTITY
            elif float(scale).is_integer() and float(offset).is_integer():
                kind = _LINEAR_INT  # cantools' LinearIntegerConversion: exact int arithmetic
                scale, offset = int(scale), int(offset)
            else:
                kind = _LINEAR
            phys_a = raw_lo * scale + offset
            phys_b = raw_hi * scale + offset
            lo_phys, hi_phys = min(phys_a, phys_b), max(phys_a, phys_b)
            lo = sig.minimum if sig.minimum is not None else lo_phys
            hi = sig.maximum if sig.maximum is not None else hi_phys
            if kind != _LINEAR:  # keep exact ints (64-bit bit fields lose precision as floats)
                lo = math.ceil(lo)
                hi = math.floor(hi)
            default = min(max(0, lo), hi)
            int_enc.append((sig.name, sig.start, mask, lo, hi, default, scale, offset, kind,
                            raw_lo, raw_hi))
            int_dec.append((sig.name, sig.start, mask, sign_bit, scale, offset, kind))
            ranges.append((sig.name, lo, hi))
            defaults.append((sig.name, default))
        self.int_enc = tuple(int_enc)
        self.int_dec = tuple(int_dec)
        self.float_enc = tuple(float_enc)
        self.float_dec = tuple(float_dec)
        self.ranges = tuple(ranges)
        self.defaults = tuple(defaults)
        packer = _INT_PACKERS.get(self.length)
        self.pack_int: Callable[[bytearray, int, int], None]
        if packer is not None:
            self.pack_int = packer.pack_into
        else:
            n = self.length

            def _pack(buf: bytearray, _offset: int, u: int) -> None:
                buf[0:n] = u.to_bytes(n, "little")

            self.pack_int = _pack
        self.values_type: type[SignalValues] = type(
            f"{msg.name}_Values", (SignalValues,), {"__slots__": self.signal_names}
        )

    def signal_range(self, name: str) -> tuple[float, float]:
        """(minimum, maximum) the encoder saturates ``name`` to (DBC range or raw range)."""
        for sig_name, lo, hi in self.ranges:
            if sig_name == name:
                return lo, hi
        raise KeyError(f"{self.name} has no signal {name!r}")


class FrameCodec:
    """One message's codec with its own values slots and reused ``can.Message``.

    ``values``: the signal slots (DBC names). ``message``: the frame ``encode()`` fills and
    returns; hand it to ``bus.send``. Create these at start-up via :class:`Codec`.
    """

    __slots__ = ("_data", "_float_dec", "_float_enc", "_int_dec", "_int_enc", "_pack_int",
                 "layout", "length", "message", "values")

    def __init__(self, layout: Layout, arbitration_id: int | None = None) -> None:
        self.layout = layout
        self.length = layout.length
        self._int_enc = layout.int_enc
        self._int_dec = layout.int_dec
        self._float_enc = layout.float_enc
        self._float_dec = layout.float_dec
        self._pack_int = layout.pack_int
        self._data = bytearray(layout.length)
        self.message = can.Message(
            arbitration_id=layout.frame_id if arbitration_id is None else arbitration_id,
            is_extended_id=layout.is_extended_id,
            dlc=layout.length,
            data=self._data,
        )
        self.values: SignalValues = layout.values_type()
        self.reset_values()

    @property
    def arbitration_id(self) -> int:
        """The CAN ID this codec's message carries."""
        return int(self.message.arbitration_id)

    def set_arbitration_id(self, arbitration_id: int) -> None:
        """Change the ID of the reused message (ODrive node ID changed at run time)."""
        if not 0 <= arbitration_id <= 0x7FF:
            raise ValueError(f"standard 11-bit ID expected, got {arbitration_id:#x}")
        self.message.arbitration_id = arbitration_id

    def reset_values(self) -> None:
        """Set every slot to its default (0 clipped into the signal's range)."""
        for name, default in self.layout.defaults:
            setattr(self.values, name, default)

    def encode(self) -> can.Message:
        """Write ``values`` into the reused message, saturating each value; return it.

        Real-time safe. NaN -> default, out of range (incl. +/-inf) -> nearest limit; never
        raises for int/float slot contents.
        """
        values = self.values
        buf = self._data
        if self._int_enc:
            u = 0
            for name, shift, mask, lo, hi, default, scale, offset, kind, raw_lo, raw_hi in (
                self._int_enc
            ):
                x = getattr(values, name)
                if x != x:
                    x = default
                elif x > hi:
                    x = hi
                elif x < lo:
                    x = lo
                if kind == _IDENTITY:
                    raw = round(x)
                elif kind == _LINEAR:
                    raw = round((x - offset) / scale)
                else:  # same arithmetic as cantools' LinearIntegerConversion
                    q, r = divmod(x - offset, scale)
                    raw = round(q) if r == 0 else round((x - offset) / scale)
                if raw > raw_hi:
                    raw = raw_hi
                elif raw < raw_lo:
                    raw = raw_lo
                u |= (raw & mask) << shift
            self._pack_int(buf, 0, u)
        for name, pack_into, offset, lo, hi, default in self._float_enc:
            x = getattr(values, name)
            if x != x:
                x = default
            elif x > hi:
                x = hi
            elif x < lo:
                x = lo
            pack_into(buf, offset, x)
        return self.message

    def decode(self, data: bytes | bytearray) -> bool:
        """Fill ``values`` from a frame's data. False (values untouched) if the length is wrong.

        Real-time safe; never raises for bytes-like input. Floats may come out NaN/inf: check
        with :meth:`in_range` or ``math.isfinite`` before use.
        """
        if len(data) != self.length:
            return False
        values = self.values
        if self._int_dec:
            u = int.from_bytes(data, "little")
            for name, shift, mask, sign_bit, scale, offset, kind in self._int_dec:
                raw = (u >> shift) & mask
                if sign_bit and raw & sign_bit:
                    raw -= mask + 1
                setattr(values, name, raw if kind == _IDENTITY else raw * scale + offset)
        for name, unpack_from, offset in self._float_dec:
            setattr(values, name, unpack_from(data, offset)[0])
        return True

    def in_range(self) -> bool:
        """True when every slot lies within its range (False for NaN). Real-time safe."""
        values = self.values
        for name, lo, hi in self.layout.ranges:
            x = getattr(values, name)
            if not lo <= x <= hi:
                return False
        return True


class Codec:
    """All messages of the DBC, compiled once. Build one per process at start-up."""

    def __init__(self, db: Database | None = None) -> None:
        self.database: Database = db if db is not None else shared_database()
        self.layouts: dict[str, Layout] = {m.name: Layout(m) for m in self.database.messages}
        self.odrive_layouts: dict[str, Layout] = {
            name[len(ODRIVE_TEMPLATE_PREFIX):]: lay
            for name, lay in self.layouts.items()
            if name.startswith(ODRIVE_TEMPLATE_PREFIX)
        }
        odrive_ids = {lay.frame_id for lay in self.layouts.values()
                      if lay.name.startswith("Axis")}
        other_ids = [lay.frame_id for lay in self.layouts.values()
                     if lay.frame_id not in odrive_ids]
        # Highest node whose whole ID block (node << 5 .. node << 5 | 31) is free of our frames.
        node = 0
        while node < 64 and not any(fid >> ODRIVE_CMD_BITS == node for fid in other_ids):
            node += 1
        self.max_odrive_node_id: int = node - 1

    def frame(self, name: str) -> FrameCodec:
        """A new codec (own slots and message) for the DBC message ``name``, e.g. "IMU_TX1"."""
        try:
            return FrameCodec(self.layouts[name])
        except KeyError:
            raise KeyError(f"no message {name!r} in the DBC") from None

    def odrive(self, cmd_name: str, node_id: int) -> FrameCodec:
        """A new codec for ODrive command ``cmd_name`` (e.g. "Heartbeat") of ``node_id``."""
        try:
            layout = self.odrive_layouts[cmd_name]
        except KeyError:
            raise KeyError(f"no ODrive command {cmd_name!r} in the DBC") from None
        return FrameCodec(layout, odrive_arbitration_id(self, node_id, layout.frame_id))

    def odrive_cmd_id(self, cmd_name: str) -> int:
        """The 5-bit CAN Simple command ID of ``cmd_name``."""
        return self.odrive_layouts[cmd_name].frame_id & ODRIVE_CMD_MASK


def odrive_arbitration_id(codec: Codec, node_id: int, cmd_id: int) -> int:
    """``node_id << 5 | cmd_id``, refusing nodes whose IDs would collide with other frames."""
    if not 0 <= node_id <= codec.max_odrive_node_id:
        raise ValueError(
            f"ODrive node_id {node_id} out of range 0..{codec.max_odrive_node_id} "
            "(higher nodes collide with the IMU/rider/status frames of this DBC)"
        )
    return node_id << ODRIVE_CMD_BITS | (cmd_id & ODRIVE_CMD_MASK)

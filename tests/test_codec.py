"""The compiled codec against cantools, the judge, for every message of etwrv.dbc."""

from __future__ import annotations

import math
import tracemalloc

import pytest
from cantools.database.can import Database, Signal
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from etwrv_can.codec import FLT_MAX, Codec
from etwrv_can.dbc import load_database

DB = load_database()
CODEC = Codec(DB)
NAMES = [m.name for m in DB.messages]


def _raw_bounds(sig: Signal) -> tuple[int, int]:
    if sig.is_signed:
        return -(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1
    return 0, (1 << sig.length) - 1


def _value_strategy(sig: Signal) -> st.SearchStrategy[float | int]:
    """Valid physical values for ``sig`` (inside its DBC range and its raw range)."""
    if sig.is_float:
        lo = sig.minimum if sig.minimum is not None else -FLT_MAX
        hi = sig.maximum if sig.maximum is not None else FLT_MAX
        return st.floats(lo, hi, width=32, allow_nan=False, allow_infinity=False)
    raw_lo, raw_hi = _raw_bounds(sig)
    if sig.scale == 1 and sig.offset == 0:
        lo = raw_lo if sig.minimum is None else max(raw_lo, math.ceil(sig.minimum))
        hi = raw_hi if sig.maximum is None else min(raw_hi, math.floor(sig.maximum))
        return st.integers(lo, hi)
    phys_lo, phys_hi = raw_lo * sig.scale + sig.offset, raw_hi * sig.scale + sig.offset
    lo = phys_lo if sig.minimum is None else max(phys_lo, sig.minimum)
    hi = phys_hi if sig.maximum is None else min(phys_hi, sig.maximum)
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


@pytest.mark.parametrize("name", NAMES)
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_encode_matches_cantools(name: str, data: st.DataObject) -> None:
    msg = DB.get_message_by_name(name)
    values = data.draw(st.fixed_dictionaries({s.name: _value_strategy(s) for s in msg.signals}))
    fc = CODEC.frame(msg.name)
    for key, val in values.items():
        setattr(fc.values, key, val)
    out = fc.encode()
    expected = msg.encode(values, scaling=True, padding=False, strict=True)
    assert bytes(out.data) == expected
    assert out.dlc == msg.length
    assert out.arbitration_id == msg.frame_id
    assert not out.is_extended_id


@pytest.mark.parametrize("name", NAMES)
@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_decode_matches_cantools(name: str, data: st.DataObject) -> None:
    msg = DB.get_message_by_name(name)
    frame = data.draw(st.binary(min_size=msg.length, max_size=msg.length))
    fc = CODEC.frame(msg.name)
    assert fc.decode(frame)
    expected = msg.decode(frame, decode_choices=False, scaling=True)
    assert isinstance(expected, dict)
    for sig_name, want in expected.items():
        got = getattr(fc.values, sig_name)
        assert type(got) is type(want), sig_name
        if isinstance(want, float) and math.isnan(want):
            assert isinstance(got, float) and math.isnan(got)
        else:
            assert got == want, sig_name


@pytest.mark.parametrize("name", NAMES)
def test_decode_rejects_wrong_length(name: str) -> None:
    fc = CODEC.frame(name)
    before = [getattr(fc.values, s) for s in fc.layout.signal_names]
    assert not fc.decode(bytes(fc.length + 1))
    if fc.length:
        assert not fc.decode(bytes(fc.length - 1))
    assert [getattr(fc.values, s) for s in fc.layout.signal_names] == before


@pytest.mark.parametrize("name", NAMES)
def test_encode_saturates_nan_inf_and_out_of_range(name: str) -> None:
    """Never raises; NaN -> default, +/-inf -> limits; cantools agrees on the clipped values."""
    msg = DB.get_message_by_name(name)
    fc = CODEC.frame(name)
    for bad in (math.nan, math.inf, -math.inf, 1e300, -1e300):
        for s in msg.signals:
            setattr(fc.values, s.name, bad)
        out = fc.encode()
        assert len(out.data) == msg.length
        clipped = {}
        for s in msg.signals:
            lo, hi = fc.layout.signal_range(s.name)
            clipped[s.name] = (min(max(0, lo), hi) if math.isnan(bad)
                               else (hi if bad > 0 else lo))
        assert bytes(out.data) == msg.encode(clipped, strict=True), (name, bad)


def test_odrive_node_id_only_changes_the_id() -> None:
    for cmd in CODEC.odrive_layouts:
        a = CODEC.odrive(cmd, 0)
        b = CODEC.odrive(cmd, 1)
        assert a.layout is b.layout
        assert b.arbitration_id == (1 << 5) | CODEC.odrive_cmd_id(cmd)
        # Node 1's layout in the DBC is bit-identical to the compiled node-0 template.
        m1 = DB.get_message_by_name("Axis1_" + cmd)
        assert m1.frame_id == b.arbitration_id
        assert [(s.name, s.start, s.length, s.is_signed, s.is_float, s.scale, s.offset)
                for s in m1.signals] == [
            (s.name, s.start, s.length, s.is_signed, s.is_float, s.scale, s.offset)
            for s in DB.get_message_by_name("Axis0_" + cmd).signals]
    c = CODEC.odrive("Set_Input_Torque", 3)
    c.set_arbitration_id(7 << 5 | 0x0E)
    assert c.message.arbitration_id == 0xEE


def test_odrive_node_ids_that_collide_are_refused() -> None:
    assert CODEC.max_odrive_node_id == 10  # node 11 = 0x160..0x17F holds the IMU frames
    with pytest.raises(ValueError, match="out of range"):
        CODEC.odrive("Heartbeat", 11)
    with pytest.raises(ValueError):
        CODEC.odrive("Heartbeat", -1)
    with pytest.raises(KeyError):
        CODEC.odrive("No_Such_Cmd", 0)
    with pytest.raises(KeyError):
        CODEC.frame("NO_SUCH_FRAME")


def test_in_range_flags_nan_and_sna() -> None:
    tx1 = CODEC.frame("IMU_TX1")
    assert tx1.decode(bytes(8))
    assert tx1.in_range()
    assert tx1.decode(b"\xff\xff" + bytes(6))  # raw 0xFFFF = signal not available
    assert not tx1.in_range()
    enc = CODEC.odrive("Get_Encoder_Estimates", 0)
    assert enc.decode(b"\x00\x00\xc0\x7f" + bytes(4))  # NaN
    assert not enc.in_range()


def test_hot_path_allocates_nothing_of_ours() -> None:
    enc = CODEC.odrive("Get_Encoder_Estimates", 1)
    dec = CODEC.odrive("Get_Encoder_Estimates", 1)
    tx1 = CODEC.frame("IMU_TX1")
    msg_ids = (id(enc.message), id(enc.message.data))
    for _ in range(200):  # warm up
        enc.values.Pos_Estimate = 1.5
        dec.decode(enc.encode().data)
        tx1.decode(tx1.encode().data)
    tracemalloc.start()
    snap0 = tracemalloc.take_snapshot()
    for i in range(5000):
        enc.values.Pos_Estimate = i * 0.001
        dec.decode(enc.encode().data)
        tx1.values.YAW_RATE = 0.01 * (i % 100)
        tx1.decode(tx1.encode().data)
    snap1 = tracemalloc.take_snapshot()
    tracemalloc.stop()
    grown = sum(s.size_diff for s in snap1.compare_to(snap0, "filename")
                if "etwrv_can" in str(s.traceback) and s.size_diff > 0)
    assert grown < 1024  # no per-frame growth (5000 frames would be >> 1 kB)
    assert (id(enc.message), id(enc.message.data)) == msg_ids


_BAD_DBC = """VERSION ""
BS_:
BU_: A
BO_ 1 M: 8 A
 SG_ S : {layout} (1,0) [0|0] "" A
{extra}
"""


@pytest.mark.parametrize(("layout", "extra", "match"), [
    ("7|16@0+", "", "Intel"),
    ("4|32@1+", "SIG_VALTYPE_ 1 S : 1;", "byte-aligned"),
])
def test_unsupported_layouts_refused_at_compile_time(layout: str, extra: str,
                                                     match: str) -> None:
    import cantools

    db = cantools.database.load_string(_BAD_DBC.format(layout=layout, extra=extra), "dbc")
    assert isinstance(db, Database)
    with pytest.raises(ValueError, match=match):
        Codec(db)

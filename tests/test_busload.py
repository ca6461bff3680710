"""Bus-load arithmetic and the codec benchmark's report (no timing asserted)."""

from __future__ import annotations

import pytest

from etwrv_can.bench import BENCH_VALUES, codec_benchmark
from etwrv_can.busload import bus_load, frame_bits


def test_frame_bits() -> None:
    assert frame_bits(8) == 111  # 1+11+1+1+1+4+64+15+1+2+7 + 3 IFS
    assert frame_bits(8, worst_case=True) == 111 + 24
    assert frame_bits(0) == 47 and frame_bits(0, worst_case=True) == 55
    assert frame_bits(8, extended=True) == 131
    with pytest.raises(ValueError):
        frame_bits(9)


def test_bus_load_of_the_500hz_cycle() -> None:
    frames = [(1000, 8), (1000, 8), (1500, 8), (20, 8), (50, 8), (100, 8), (100, 8)]
    assert bus_load(frames, 1e6) == pytest.approx(3770 * 111 / 1e6)
    assert bus_load(frames, 5e5, worst_case=True) > 1.0  # does not fit at 500 kbit/s
    with pytest.raises(ValueError):
        bus_load(frames, 0)


def test_benchmark_reports_every_message() -> None:
    res = codec_benchmark(n=20, repeats=1)
    assert set(res) == {*BENCH_VALUES, "mean"}
    for name in BENCH_VALUES:
        r = res[name]
        assert r["ours_total"] > 0 and r["cantools_total"] > 0
        assert r["speedup"] == pytest.approx(r["cantools_total"] / r["ours_total"])

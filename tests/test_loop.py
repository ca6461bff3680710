"""The fixed-step loop on a simulated clock: deadlines, late wake-ups, skipped cycles, sync."""

from __future__ import annotations

import logging
import tracemalloc

import pytest

from firmware_py.loop import (
    TRIGGER_SYNC,
    TRIGGER_TIMER,
    FixedStepLoop,
    apply_realtime_setup,
)


class SimClock:
    """A clock that only moves when recv blocks or when work 'takes time'."""

    def __init__(self) -> None:
        self.now_s = 100.0

    def __call__(self) -> float:
        return self.now_s


class FakeBus:
    """recv(timeout) advances the simulated clock; frames are released at scheduled times."""

    def __init__(self, clock: SimClock, frames: list[tuple[float, object]] | None = None) -> None:
        self.clock = clock
        self.frames = sorted(frames or [], key=lambda f: f[0])
        self.recv_calls = 0
        self.timeouts: list[float] = []

    def recv(self, timeout_s: float) -> object | None:
        self.recv_calls += 1
        self.timeouts.append(timeout_s)
        deadline = self.clock.now_s + timeout_s
        if self.frames and self.frames[0][0] <= deadline:
            t, frame = self.frames.pop(0)
            self.clock.now_s = max(self.clock.now_s, t)
            return frame
        self.clock.now_s = deadline
        return None


def make_timer_loop(
    clock: SimClock, bus: FakeBus, work_s: list[float], n_cycles: int
) -> tuple[FixedStepLoop, list[float]]:
    """A 500 Hz timer loop whose cycle k 'takes' work_s[k] of simulated time."""
    wakes: list[float] = []
    holder: dict[str, FixedStepLoop] = {}

    def on_cycle(now_s: float, cycle: int) -> None:
        wakes.append(now_s)
        clock.now_s += work_s[cycle] if cycle < len(work_s) else 0.0
        if cycle + 1 >= n_cycles:
            holder["loop"].request_stop()

    loop = FixedStepLoop(
        recv=bus.recv,
        on_frame=lambda frame, now: None,
        on_cycle=on_cycle,
        period_s=0.002,
        trigger=TRIGGER_TIMER,
        clock=clock,
        freeze_gc=False,
    )
    holder["loop"] = loop
    return loop, wakes


def test_deadlines_are_absolute_and_do_not_drift() -> None:
    clock = SimClock()
    bus = FakeBus(clock)
    # Work of 1.5 ms every cycle: a sleep(period)-after-work loop would run at 3.5 ms.
    loop, wakes = make_timer_loop(clock, bus, [0.0015] * 1000, 1000)
    start = clock.now_s
    stats = loop.run()
    assert stats.cycles == 1000
    assert stats.missed_cycles == 0
    for k, wake in enumerate(wakes):
        assert wake == pytest.approx(start + 0.002 * (k + 1), abs=1e-9)


def test_overrun_skips_missed_cycles_and_logs_once_per_second(
    caplog: pytest.LogCaptureFixture,
) -> None:
    clock = SimClock()
    bus = FakeBus(clock)
    work = [0.0] * 2000
    for k in range(10, 2000, 100):
        work[k] = 0.0051  # ends 5.1 ms after its deadline: the next two deadlines passed
    loop, wakes = make_timer_loop(clock, bus, work, 1500)
    with caplog.at_level(logging.WARNING, logger="firmware_py.loop"):
        stats = loop.run()
    overruns = len(range(10, 1500, 100))
    assert stats.overruns == overruns
    assert stats.missed_cycles == 2 * overruns
    # Every wake-up stays on the original grid (skip ahead, never run late cycles back to back).
    grid = [(w - wakes[0]) / 0.002 for w in wakes]
    assert all(abs(g - round(g)) < 1e-6 for g in grid)
    # The run lasts ~3.1 s of simulated time: at most one log line per second.
    lines = [r for r in caplog.records if "overrun" in r.getMessage()]
    assert 1 <= len(lines) <= 4


def test_late_wakeup_is_counted() -> None:
    clock = SimClock()

    class LateBus(FakeBus):
        def recv(self, timeout_s: float) -> object | None:
            out = super().recv(timeout_s)
            if self.recv_calls == 5:
                self.clock.now_s += 0.0009  # the OS woke us 0.9 ms late
            return out

    bus = LateBus(clock)
    loop, _ = make_timer_loop(clock, bus, [0.0] * 20, 20)
    stats = loop.run()
    assert stats.late_wakeups == 1
    assert stats.max_lateness_s == pytest.approx(0.0009, abs=1e-9)


def test_frames_are_delivered_before_the_cycle_and_recv_blocks() -> None:
    clock = SimClock()
    frames = [(100.0005, "a"), (100.0011, "b"), (100.0031, "c")]
    bus = FakeBus(clock, frames)
    seen: list[tuple[str, int]] = []
    cycles: list[int] = []
    holder: dict[str, FixedStepLoop] = {}

    def on_cycle(now_s: float, cycle: int) -> None:
        cycles.append(cycle)
        if cycle == 2:
            holder["loop"].request_stop()

    loop = FixedStepLoop(
        recv=bus.recv,
        on_frame=lambda frame, now: seen.append((str(frame), len(cycles))),
        on_cycle=on_cycle,
        period_s=0.002,
        clock=clock,
        freeze_gc=False,
    )
    holder["loop"] = loop
    loop.run()
    assert seen == [("a", 0), ("b", 0), ("c", 1)]
    # Never a busy spin: every recv had a positive timeout no longer than one period.
    assert all(0.0 < t <= 0.002 + 1e-12 for t in bus.timeouts)
    assert bus.recv_calls <= 3 * 2 + 3


def test_sync_trigger_runs_once_per_complete_sample_and_on_timeout() -> None:
    clock = SimClock()
    # Samples of three frames each; the third completes the sample. Then silence.
    frames: list[tuple[float, object]] = []
    for k in range(5):
        for j in range(3):
            frames.append((100.0 + 0.001 * k + 0.0001 * j, (k, j)))
    bus = FakeBus(clock, frames)
    parts: list[int] = []
    ready_flags: list[bool] = []
    holder: dict[str, FixedStepLoop] = {}

    def on_frame(frame: object, now_s: float) -> None:
        assert isinstance(frame, tuple)
        parts.append(frame[1])

    def sample_ready() -> bool:
        return len(parts) == 3

    def on_cycle(now_s: float, cycle: int) -> None:
        ready_flags.append(sample_ready())
        parts.clear()
        if cycle == 6:
            holder["loop"].request_stop()

    loop = FixedStepLoop(
        recv=bus.recv,
        on_frame=on_frame,
        on_cycle=on_cycle,
        period_s=0.002,
        trigger=TRIGGER_SYNC,
        sample_ready=sample_ready,
        sync_timeout_s=0.05,
        clock=clock,
        freeze_gc=False,
    )
    holder["loop"] = loop
    stats = loop.run()
    assert ready_flags == [True] * 5 + [False, False]
    assert stats.sync_timeouts == 2
    assert stats.cycles == 7


def test_sync_clock_starts_with_the_first_sample_and_announces_until_then() -> None:
    """No cycle (and no sync timeout) before the first sample; on_wait every wait_interval_s."""
    clock = SimClock()
    first = 100.35  # the sample source starts 0.35 s after the loop
    frames = [(first + 0.001 * k + 0.0001 * j, (k, j)) for k in range(3) for j in range(3)]
    bus = FakeBus(clock, frames)
    parts: list[int] = []
    waits: list[float] = []
    cycles: list[tuple[float, int]] = []
    holder: dict[str, FixedStepLoop] = {}

    def on_frame(frame: object, now_s: float) -> None:
        assert isinstance(frame, tuple)
        parts.append(frame[1])

    def on_cycle(now_s: float, cycle: int) -> None:
        assert len(parts) == 3  # every cycle here has its complete sample
        cycles.append((now_s, cycle))
        parts.clear()
        if cycle == 2:
            holder["loop"].request_stop()

    loop = FixedStepLoop(
        recv=bus.recv, on_frame=on_frame, on_cycle=on_cycle, period_s=0.002,
        trigger=TRIGGER_SYNC, sample_ready=lambda: len(parts) == 3, sync_timeout_s=0.05,
        clock=clock, freeze_gc=False, on_wait=waits.append, wait_interval_s=0.1,
    )
    holder["loop"] = loop
    stats = loop.run()
    assert waits == pytest.approx([100.0, 100.1, 100.2, 100.3])
    assert [c for _, c in cycles] == [0, 1, 2]
    assert cycles[0][0] == pytest.approx(first + 0.0002)  # at once, on its third frame
    assert stats.sync_timeouts == 0


def test_bad_configuration_is_refused() -> None:
    def nothing(*_: object) -> None:
        return None

    with pytest.raises(ValueError, match="period_s"):
        FixedStepLoop(lambda t: None, nothing, nothing, period_s=0.0)
    with pytest.raises(ValueError, match="trigger"):
        FixedStepLoop(lambda t: None, nothing, nothing, period_s=0.002, trigger="spin")
    with pytest.raises(ValueError, match="sample_ready"):
        FixedStepLoop(lambda t: None, nothing, nothing, period_s=0.002, trigger=TRIGGER_SYNC)


def test_loop_allocates_nothing_per_cycle() -> None:
    clock = SimClock()

    def recv(timeout_s: float) -> None:
        clock.now_s += timeout_s

    def on_cycle(now_s: float, cycle: int) -> None:
        if cycle + 1 >= 3000:
            loop.request_stop()

    loop = FixedStepLoop(
        recv=recv,
        on_frame=lambda frame, now: None,
        on_cycle=on_cycle,
        period_s=0.002,
        clock=clock,
        freeze_gc=False,
    )
    tracemalloc.start()
    loop.run()
    snapshot = tracemalloc.take_snapshot()
    tracemalloc.stop()
    ours = [
        s for s in snapshot.statistics("filename")
        if s.traceback[0].filename.endswith("firmware_py/loop.py")
    ]
    # Live memory left by 3000 cycles: a few floats in the counters, nothing that grows.
    assert sum(s.size for s in ours) < 1024


def test_realtime_setup_reports_refusals_and_never_raises(
    caplog: pytest.LogCaptureFixture,
) -> None:
    with caplog.at_level(logging.INFO, logger="firmware_py.loop"):
        denied = apply_realtime_setup(priority=0, lock_memory=False, timer_slack_ns=50_000)
    assert isinstance(denied, list)
    assert any("real-time set-up" in r.getMessage() for r in caplog.records)


def make_sample_loop(clock: SimClock, bus: FakeBus, n_cycles: int, stall_at: int = -1,
                     stall_s: float = 0.0) -> tuple[FixedStepLoop, list[tuple[float, int]]]:
    """A sample-triggered 500 Hz loop; a frame is a sample counter (int), complete at once."""
    cycles: list[tuple[float, int]] = []
    newest = {"seen": -1, "used": -1}
    holder: dict[str, FixedStepLoop] = {}

    def on_frame(frame: object, now_s: float) -> None:
        assert isinstance(frame, int)
        newest["seen"] = max(newest["seen"], frame)

    def on_cycle(now_s: float, cycle: int) -> None:
        cycles.append((now_s, newest["seen"] if newest["seen"] != newest["used"] else -1))
        newest["used"] = newest["seen"]
        if cycle == stall_at:
            clock.now_s += stall_s  # the controller itself is late (descheduled)
        if cycle + 1 >= n_cycles:
            holder["loop"].request_stop()

    loop = FixedStepLoop(
        recv=bus.recv, on_frame=on_frame, on_cycle=on_cycle, period_s=0.002,
        trigger=TRIGGER_TIMER, sample_ready=lambda: newest["seen"] != newest["used"],
        sample_triggered=True, clock=clock, freeze_gc=False,
    )
    holder["loop"] = loop
    return loop, cycles


def test_sample_triggered_cycle_starts_on_the_sample_not_the_deadline() -> None:
    clock = SimClock()
    # Samples every 2 ms, 0.7 ms after the loop's own grid would put its deadlines.
    frames = [(100.0007 + 0.002 * k, k) for k in range(50)]
    bus = FakeBus(clock, frames)
    loop, cycles = make_sample_loop(clock, bus, 40)
    stats = loop.run()
    for (t, k), (ft, fk) in zip(cycles, frames, strict=False):
        assert k == fk and t == pytest.approx(ft)  # the cycle starts at the arrival
    assert stats.sample_cycles == 40 and stats.late_wakeups == 0


def test_missing_sample_gives_a_deadline_cycle_then_the_sensor_is_the_clock_again() -> None:
    clock = SimClock()
    frames = [(100.001 + 0.002 * k, k) for k in range(30) if k not in (10, 11, 12)]
    bus = FakeBus(clock, frames)
    loop, cycles = make_sample_loop(clock, bus, 30)
    loop.run()
    ks = [k for _, k in cycles]
    i = ks.index(9)
    # After sample 9 (t9): a predicted cycle at t9 + 3 ms (1.5 periods), then one per period
    # until sample 13 arrives, which starts its own cycle at once.
    t9 = cycles[i][0]
    assert ks[i + 1] == -1 and cycles[i + 1][0] == pytest.approx(t9 + 0.003)
    assert ks[i + 2] == -1 and cycles[i + 2][0] == pytest.approx(t9 + 0.005)
    assert 13 in ks[i + 3: i + 5]
    j = ks.index(13)
    assert cycles[j][0] == pytest.approx(100.001 + 0.002 * 13)
    assert ks[j:] == list(range(13, 13 + len(ks) - j))


def test_after_a_stall_the_newest_sample_is_used_and_the_queue_not_replayed() -> None:
    clock = SimClock()
    frames = [(100.001 + 0.002 * k, k) for k in range(80)]
    bus = FakeBus(clock, frames)
    loop, cycles = make_sample_loop(clock, bus, 30, stall_at=5, stall_s=0.05)
    loop.run()
    ks = [k for _, k in cycles]
    assert ks[:6] == [0, 1, 2, 3, 4, 5]
    # 50 ms later 25 samples wait in the queue: one cycle on the newest of them, not 25.
    assert ks[6] == 30 and ks[7] == 31

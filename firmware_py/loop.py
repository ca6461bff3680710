"""The controller's fixed-step loop: absolute deadlines, two triggers, real-time set-up.

The loop owns no protocol knowledge. It is given three callables:

* ``recv(timeout_s)`` — returns one received frame or ``None`` (python-can's ``bus.recv``);
* ``on_frame(frame, now_s)`` — hands a frame to the adapters (drive clients, IMU reader, ...);
* ``on_cycle(now_s, cycle)`` — one control cycle (read slots, step, send frames).

With the ``timer`` trigger the loop keeps its own clock: deadlines are absolute on
``time.monotonic`` (``next += period``), the time until the next deadline is spent blocked in
``recv`` (never busy-spinning, never ``sleep(period)`` after the work), a wake-up later than
``late_threshold_s`` after its deadline is counted, and when the work overran one or more whole
periods those cycles are skipped (counted as missed) instead of run back to back. An overrun is
logged at most once a second.

Sample-triggered timer (``sample_triggered``, what the controller runs): the sensor is the
clock. While waiting for the deadline, a cycle starts as soon as ``sample_ready()`` turns true
(after the frames already queued are taken, so that the newest sample is used and a queue left
by a stall is never replayed); the next deadline is then ``deadline_margin`` periods beyond one
period after that cycle. No sample by the deadline: the cycle runs anyway (the application
runs it on a prediction) and the deadlines continue on the period from there.

With the ``sync`` trigger one cycle runs per complete sensor sample (``sample_ready()`` turns
true); this is the lockstep mode, where the emulator is the clock. If no complete sample arrives
within ``sync_timeout_s`` of wall time, a cycle runs anyway (``sample_ready`` false) so that the
safety logic sees the missing samples. The clock starts with the first complete sample: until
then no cycle runs (a sample source that has not started is not a sample lost), and
``on_wait(now_s)``, when given, is called every ``wait_interval_s`` (the controller announces
itself, so that a lockstep emulator knows it is listening before it publishes sample 0).

Real-time safe: after ``run`` starts, the loop allocates nothing of its own per cycle (the
garbage collector is frozen and disabled while it runs, when asked).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import logging
import os
import time
from collections.abc import Callable
from enum import StrEnum
from typing import Any

LOG = logging.getLogger(__name__)

class Trigger(StrEnum):
    """What starts a cycle: ``timer`` (the sample, the timer the deadline) or ``sync`` (one cycle
    per SIM_SYNC marker: lockstep)."""

    TIMER = "timer"
    SYNC = "sync"


TRIGGER_TIMER = Trigger.TIMER
TRIGGER_SYNC = Trigger.SYNC
TRIGGERS: tuple[str, ...] = tuple(t.value for t in Trigger)

_MCL_CURRENT = 1
_MCL_FUTURE = 2
_PR_SET_TIMERSLACK = 29


def apply_realtime_setup(
    priority: int = 50,
    lock_memory: bool = True,
    timer_slack_ns: int = 1000,
) -> list[str]:
    """Ask the OS for real-time treatment; return what was *not* permitted (and log it once).

    Tries SCHED_FIFO at ``priority`` (``priority <= 0`` skips it), ``mlockall(MCL_CURRENT |
    MCL_FUTURE)`` and ``prctl(PR_SET_TIMERSLACK)``. Each refusal is collected, and one log line
    says what was granted and what was not; nothing here raises.
    """
    denied: list[str] = []
    granted: list[str] = []
    if priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            granted.append(f"SCHED_FIFO {priority}")
        except (OSError, AttributeError) as exc:
            denied.append(f"SCHED_FIFO ({exc.__class__.__name__}: {exc})")
    libc_name = ctypes.util.find_library("c")
    libc: Any = None
    if libc_name:
        try:
            libc = ctypes.CDLL(libc_name, use_errno=True)
        except OSError:
            libc = None
    if lock_memory:
        if libc is not None and libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) == 0:
            granted.append("mlockall")
        else:
            err = ctypes.get_errno() if libc is not None else 0
            denied.append(f"mlockall ({os.strerror(err) if err else 'no libc'})")
    if timer_slack_ns > 0:
        if libc is not None and libc.prctl(_PR_SET_TIMERSLACK, timer_slack_ns, 0, 0, 0) == 0:
            granted.append(f"timer slack {timer_slack_ns} ns")
        else:
            denied.append("timer slack (prctl failed)")
    LOG.info(
        "real-time set-up: granted [%s]; not permitted [%s]",
        ", ".join(granted) or "nothing",
        ", ".join(denied) or "nothing",
    )
    return denied


class LoopStats:
    """Counters the loop keeps (read them at any time; written only by the loop)."""

    __slots__ = (
        "cycles",
        "late_wakeups",
        "max_lateness_s",
        "missed_cycles",
        "overruns",
        "sample_cycles",
        "sync_timeouts",
    )

    def __init__(self) -> None:
        self.cycles = 0
        self.late_wakeups = 0
        self.missed_cycles = 0
        self.overruns = 0
        self.sync_timeouts = 0
        self.sample_cycles = 0  # sample-triggered timer: cycles started by a sample
        self.max_lateness_s = 0.0

    def as_dict(self) -> dict[str, float]:
        """The counters as a plain dict (for the stats file; not real-time safe)."""
        return {name: getattr(self, name) for name in self.__slots__}


class FixedStepLoop:
    """Runs ``on_cycle`` at a fixed rate or once per sensor sample; see the module docstring."""

    def __init__(
        self,
        recv: Callable[[float], Any],
        on_frame: Callable[[Any, float], None],
        on_cycle: Callable[[float, int], None],
        period_s: float,
        trigger: str = TRIGGER_TIMER,
        sample_ready: Callable[[], bool] | None = None,
        sync_timeout_s: float = 0.5,
        late_threshold_s: float | None = None,
        clock: Callable[[], float] = time.monotonic,
        overrun_log_interval_s: float = 1.0,
        freeze_gc: bool = True,
        on_wait: Callable[[float], None] | None = None,
        wait_interval_s: float = 0.1,
        sample_triggered: bool = False,
        deadline_margin: float = 0.5,
    ) -> None:
        if not (period_s > 0.0 and period_s < 10.0):
            raise ValueError(f"period_s must be in (0, 10) s, got {period_s!r}")
        if trigger not in TRIGGERS:
            raise ValueError(f"trigger must be one of {TRIGGERS}, got {trigger!r}")
        if (trigger == TRIGGER_SYNC or sample_triggered) and sample_ready is None:
            raise ValueError("the sync trigger and the sample-triggered timer need sample_ready()")
        if not 0.0 <= deadline_margin <= 10.0:
            raise ValueError(f"deadline_margin must be in [0, 10] periods, got {deadline_margin!r}")
        if not sync_timeout_s > 0.0:
            raise ValueError(f"sync_timeout_s must be > 0, got {sync_timeout_s!r}")
        if not wait_interval_s > 0.0:
            raise ValueError(f"wait_interval_s must be > 0, got {wait_interval_s!r}")
        self._recv = recv
        self._on_frame = on_frame
        self._on_cycle = on_cycle
        self._sample_ready = sample_ready
        self._on_wait = on_wait
        self.wait_interval_s = float(wait_interval_s)
        self.period_s = float(period_s)
        self.trigger = trigger
        self.sync_timeout_s = float(sync_timeout_s)
        # A wake-up this much after its deadline counts as late (default: a fifth of a period).
        self.late_threshold_s = (
            0.2 * self.period_s if late_threshold_s is None else float(late_threshold_s)
        )
        self._clock = clock
        self._overrun_log_interval_s = float(overrun_log_interval_s)
        self._last_overrun_log_s = -1e30
        self._freeze_gc = freeze_gc
        self.sample_triggered = bool(sample_triggered)
        self.deadline_margin = float(deadline_margin)
        self.stats = LoopStats()
        self._stop = False
        self._cycle_now = False

    def request_stop(self) -> None:
        """Ask the loop to return after the current cycle (safe from a signal handler)."""
        self._stop = True

    def request_cycle(self) -> None:
        """Sync trigger: run the next cycle within ``wait_interval_s`` without its sample (safe
        from a signal handler), so that an orderly stop does not wait for the sync timeout."""
        self._cycle_now = True

    @property
    def stopping(self) -> bool:
        """True once a stop was requested."""
        return self._stop

    def _drain_until(self, deadline_s: float) -> bool:
        """Hand every frame received before ``deadline_s`` to ``on_frame`` (blocking in recv);
        True when the sample-triggered timer saw a complete sample first.

        When the deadline has already passed (a late wake-up), the frames already queued are
        still taken (``recv(0)``) so that the cycle uses the newest sample.
        """
        clock = self._clock
        recv = self._recv
        on_frame = self._on_frame
        ready = self._sample_ready if self.sample_triggered else None
        while not self._stop:
            remaining = deadline_s - clock()
            frame = recv(remaining if remaining > 0.0 else 0.0)
            if frame is not None:
                on_frame(frame, clock())
                if ready is not None and ready():
                    self._take_queued()
                    return True
            elif clock() >= deadline_s:
                return False
        return False

    def _take_queued(self, limit: int = 256) -> None:
        """Take what is already queued (recv(0)), at most ``limit`` frames: the newest wins."""
        recv = self._recv
        on_frame = self._on_frame
        clock = self._clock
        for _ in range(limit):
            frame = recv(0.0)
            if frame is None:
                return
            on_frame(frame, clock())

    def _run_timer(self) -> None:
        clock = self._clock
        period = self.period_s
        stats = self.stats
        next_deadline = clock() + period
        anchor = period * (1.0 + self.deadline_margin)
        while not self._stop:
            by_sample = self._drain_until(next_deadline)
            if self._stop:
                return
            wake = clock()
            lateness = wake - next_deadline  # negative for a sample-triggered cycle
            if by_sample:
                stats.sample_cycles += 1
            else:
                if lateness > self.late_threshold_s:
                    stats.late_wakeups += 1
                if lateness > stats.max_lateness_s:
                    stats.max_lateness_s = lateness
            self._on_cycle(wake, stats.cycles)
            stats.cycles += 1
            if by_sample:
                next_deadline = wake + anchor
            else:
                next_deadline += period
            done = clock()
            if done >= next_deadline:
                # The work overran: skip the cycles whose deadlines already passed.
                skipped = int((done - next_deadline) // period) + 1
                next_deadline += skipped * period
                stats.missed_cycles += skipped
                stats.overruns += 1
                if done - self._last_overrun_log_s >= self._overrun_log_interval_s:
                    self._last_overrun_log_s = done
                    LOG.warning(
                        "overrun: cycle %d woke %.2f ms late and took %.2f ms (period %.2f ms);"
                        " %d cycles missed so far",
                        stats.cycles - 1,
                        max(lateness, 0.0) * 1e3,
                        (done - wake) * 1e3,
                        period * 1e3,
                        stats.missed_cycles,
                    )

    def _run_sync(self) -> None:
        clock = self._clock
        recv = self._recv
        on_frame = self._on_frame
        ready = self._sample_ready
        assert ready is not None
        stats = self.stats
        timeout = self.sync_timeout_s
        if stats.cycles == 0:
            # Before the first complete sample: frames, no cycles, on_wait at once and then
            # every wait_interval_s; the first sample's cycle runs as soon as it is complete.
            on_wait = self._on_wait
            interval = self.wait_interval_s
            next_wait = clock()
            while not self._stop and not ready():
                now = clock()
                if now >= next_wait:
                    if on_wait is not None:
                        on_wait(now)
                    next_wait = now + interval
                frame = recv(min(interval, max(0.0, next_wait - now)))
                if frame is not None:
                    on_frame(frame, clock())
            if not self._stop:
                self._on_cycle(clock(), stats.cycles)
                stats.cycles += 1
        give_up = clock() + timeout
        interval = self.wait_interval_s  # how soon a request_cycle() is seen
        while not self._stop:
            now = clock()
            remaining = give_up - now
            if remaining > 0.0:
                frame = recv(remaining if remaining < interval else interval)
                now = clock()
                if frame is not None:
                    on_frame(frame, now)
                if not ready() and not self._cycle_now:
                    continue
            elif not self._cycle_now:
                stats.sync_timeouts += 1
            self._cycle_now = False
            self._on_cycle(now, stats.cycles)
            stats.cycles += 1
            give_up = clock() + timeout

    def run(self) -> LoopStats:
        """Run until ``request_stop``; return the counters. The GC is off while it runs."""
        self._stop = False
        gc_was_enabled = gc.isenabled()
        if self._freeze_gc:
            gc.collect()
            gc.freeze()
            gc.disable()
        try:
            if self.trigger == TRIGGER_TIMER:
                self._run_timer()
            else:
                self._run_sync()
        finally:
            if self._freeze_gc:
                gc.unfreeze()
                if gc_was_enabled:
                    gc.enable()
        return self.stats

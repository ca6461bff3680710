"""Real time at the control rate: the firmware's loop against a naive ``sleep(period)`` loop.

Both loops do the same cycle on the same bus, with a publisher process (etwrv.bench.echo
``publish``) sending the five sensor frames every period on its own clock, as the emulator and
the IMU do in real-time mode:

* frames are decoded by the compiled codec as they arrive (IMU TX3 completes a sample and
  timestamps it); each cycle converts the newest sample to Measurements, runs the control step
  and encodes and sends both Set_Input_Torque frames;
* **ours**: firmware_py.loop.FixedStepLoop, periodic timer (absolute deadlines, frames received
  while waiting, missed cycles skipped), then the same loop sample-triggered (the firmware's
  timer trigger: the cycle starts when TX3 completes the sample, the timer is the deadline;
  ``sample_trigger_latency_us``), both with the firmware's real-time set-up
  (apply_realtime_setup: SCHED_FIFO, mlockall, timer slack, where permitted) and the GC
  frozen; **naive**: receive what is there, work, ``time.sleep(period)``, as
  moteus' examples/multiservo.py does, with no set-up.

Measured: period jitter = |wake_k − wake_(k−1) − period| (p50/p99/p99.9, µs); deadline-miss rate
(ours) = (late wake-ups beyond a fifth of a period + skipped cycles) / scheduled cycles; and
sensor-to-torque latency = time from the arrival of the sample's IMU TX3 to both torque frames
sent (p50/p99, µs; from the kernel's receive timestamp of TX3 to the wall clock after the
second send, so a loop that reads its socket late pays for it; includes the wait for the next
deadline, up to one period, since the publisher's clock is not the loop's).

The sample-triggered latency is split where the frame reaches our code: **bus** = kernel
timestamp of TX3 → python-can's ``recv`` handing it over (the OS wake-up, the frames queued
before it, python-can's own unpacking: the bus adapter's share, ours only in that our loop
was busy), **ours** = that → both torque frames sent (decode, the cycle, encode, two sends).
The baseline run in the same command is the **receive floor**: a loop that only receives
(python-can ``recv``, the same real-time set-up, no decoding, no cycle, no sends) the same
publisher for a third of the duration, the bus share with no control work at all.

Runs in its own process (``python -m etwrv.bench.realtime --duration-s S``; last stdout line
JSON) so that SCHED_FIFO and mlockall never leak into the caller.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from typing import Any

import can
import numpy as np

from etwrv.bench.echo import start_helper, stop_helper
from etwrv.runners.busconfig import open_config_bus, run_bus_config
from etwrv_can.codec import Codec
from etwrv_can.ids import IMU_TX3_ID
from firmware_py.control.config import ControlConfig
from firmware_py.fixed.select import make_control_step
from firmware_py.loop import FixedStepLoop, apply_realtime_setup
from firmware_py.signals import Commands, Measurements, TorqueOutput

DEG = math.pi / 180.0
G = 9.80665
TWO_PI = 2.0 * math.pi


class BenchCycle:
    """The per-cycle work both loops run (preallocated; records into fixed-size buffers)."""

    def __init__(self, bus: can.BusABC, period_s: float, max_cycles: int,
                 backend: str = "float") -> None:
        codec = Codec()
        self.bus = bus
        self.period_s = period_s
        self.enc = (codec.odrive("Get_Encoder_Estimates", 0),
                    codec.odrive("Get_Encoder_Estimates", 1))
        self.imu = (codec.frame("IMU_TX1"), codec.frame("IMU_TX2"), codec.frame("IMU_TX3"))
        self.by_id = {fc.arbitration_id: fc for fc in (*self.enc, *self.imu)}
        self.torque = (codec.odrive("Set_Input_Torque", 0), codec.odrive("Set_Input_Torque", 1))
        self.step = make_control_step(ControlConfig(), "fwnn", backend)
        self.meas = Measurements()
        self.cmd = Commands()
        self.out = TorqueOutput()
        self.wake = [0.0] * max_cycles
        self.latency = [0.0] * max_cycles
        self.n = 0
        self.n_latency = 0
        self.sample_s = -1.0
        self.rx_s = -1.0  # wall clock when TX3 reached on_frame (split: bus | ours)
        self.bus_part = [0.0] * max_cycles
        self.our_part = [0.0] * max_cycles
        self.max_cycles = max_cycles

    def on_frame(self, msg: can.Message, now_s: float) -> None:
        """Decode a sensor frame; TX3 completes (and timestamps) a sample."""
        rx_s = time.time()
        fc = self.by_id.get(msg.arbitration_id)
        if fc is not None and fc.decode(msg.data) and msg.arbitration_id == IMU_TX3_ID:
            # The kernel's receive timestamp (wall clock): the same for both loops, however
            # late a loop gets round to reading its socket.
            self.sample_s = float(msg.timestamp)
            self.rx_s = rx_s

    def on_cycle(self, now_s: float, cycle: int) -> None:
        """One control cycle: newest sample → step → two torque frames on the bus."""
        n = self.n
        if n < self.max_cycles:
            self.wake[n] = now_s
            self.n = n + 1
        m = self.meas
        tx1, tx2, tx3 = self.imu[0].values, self.imu[1].values, self.imu[2].values
        m.gyro_x_rad_s = tx2.ROLL_RATE * DEG
        m.gyro_y_rad_s = tx3.PITCH_RATE * DEG
        m.gyro_z_rad_s = tx1.YAW_RATE * DEG
        m.accel_x_m_s2 = tx2.AX * G
        m.accel_y_m_s2 = tx1.AY * G
        m.accel_z_m_s2 = tx3.AZ * G + G  # the publisher's frames hold AZ = 0 (level is +1 g)
        left, right = self.enc[0].values, self.enc[1].values
        m.left_rel_rate_rad_s = left.Vel_Estimate * TWO_PI
        m.right_rel_rate_rad_s = right.Vel_Estimate * TWO_PI
        self.step.update(m, self.cmd, self.period_s, self.out)
        self.torque[0].values.Input_Torque = self.out.torque_left_nm
        self.torque[1].values.Input_Torque = self.out.torque_right_nm
        self.bus.send(self.torque[0].encode())
        self.bus.send(self.torque[1].encode())
        if self.sample_s >= 0.0:
            k = self.n_latency
            if k < self.max_cycles:
                sent_s = time.time()
                self.latency[k] = sent_s - self.sample_s
                self.bus_part[k] = self.rx_s - self.sample_s
                self.our_part[k] = sent_s - self.rx_s
                self.n_latency = k + 1
            self.sample_s = -1.0

    def jitter_us(self) -> dict[str, float]:
        """Period jitter percentiles (µs)."""
        wake = np.asarray(self.wake[: self.n])
        if wake.size < 3:
            return {"p50": math.nan, "p99": math.nan, "p999": math.nan}
        dev = np.abs(np.diff(wake) - self.period_s) * 1e6
        return {"p50": float(np.percentile(dev, 50)), "p99": float(np.percentile(dev, 99)),
                "p999": float(np.percentile(dev, 99.9))}

    def latency_us(self, part: str = "latency") -> dict[str, float]:
        """Sensor-to-torque latency percentiles (µs): the whole (``latency``), or its
        ``bus_part`` (kernel → our on_frame) or ``our_part`` (on_frame → both sent)."""
        return _percentiles_us(getattr(self, part)[: self.n_latency])


def _percentiles_us(values_s: list[float]) -> dict[str, float]:
    lat = np.asarray(values_s) * 1e6
    if lat.size == 0:
        return {"p50": math.nan, "p99": math.nan}
    return {"p50": float(np.percentile(lat, 50)), "p99": float(np.percentile(lat, 99))}


def _run_receive_floor(bus: can.BusABC, duration_s: float, max_frames: int) -> dict[str, float]:
    """The baseline: only receive the publisher's frames (no decode, no cycle, no send); TX3's
    kernel timestamp → python-can's recv returning it."""
    delays = [0.0] * max_frames
    n = 0
    clock = time.monotonic
    end = clock() + duration_s
    while n < max_frames:
        remaining = end - clock()
        if remaining <= 0.0:
            break
        msg = bus.recv(remaining)
        if msg is not None and msg.arbitration_id == IMU_TX3_ID:
            delays[n] = time.time() - float(msg.timestamp)
            n += 1
    return _percentiles_us(delays[:n])


def _run_naive(work: BenchCycle, duration_s: float) -> None:
    bus = work.bus
    clock = time.monotonic
    end = clock() + duration_s
    cycle = 0
    while True:
        now = clock()
        if now >= end:
            return
        msg = bus.recv(0.0)
        while msg is not None:
            work.on_frame(msg, clock())
            msg = bus.recv(0.0)
        work.on_cycle(now, cycle)
        cycle += 1
        time.sleep(work.period_s)


def _run_ours(work: BenchCycle, duration_s: float, sample_triggered: bool = False
              ) -> dict[str, Any]:
    clock = time.monotonic
    end = clock() + duration_s
    loop: FixedStepLoop

    def on_cycle(now_s: float, cycle: int) -> None:
        work.on_cycle(now_s, cycle)
        if now_s >= end:
            loop.request_stop()

    loop = FixedStepLoop(work.bus.recv, work.on_frame, on_cycle, work.period_s,
                         sample_ready=lambda: work.sample_s >= 0.0,
                         sample_triggered=sample_triggered)
    stats = loop.run()
    scheduled = stats.cycles + stats.missed_cycles
    misses = stats.late_wakeups + stats.missed_cycles
    return {"deadline_miss_rate": misses / scheduled if scheduled else math.nan,
            "cycles": stats.cycles, "missed_cycles": stats.missed_cycles,
            "sample_cycles": stats.sample_cycles,
            "late_wakeups": stats.late_wakeups}


def realtime_benchmark(duration_s: float, rate_hz: float = 500.0,
                       bus_config: dict[str, Any] | None = None,
                       backend: str = "float") -> dict[str, Any]:
    """Both loops for ``duration_s`` each (naive first, before any real-time set-up)."""
    if not (duration_s > 0.0 and rate_hz > 0.0):
        raise ValueError("duration and rate must be > 0")
    config = run_bus_config(bus_config)
    period = 1.0 / rate_hz
    max_cycles = int(duration_s * rate_hz * 1.2) + 100
    bus = open_config_bus(config)
    try:
        helper = start_helper("publish", config, bus, period_s=period)
        try:
            naive = BenchCycle(bus, period, max_cycles, backend)
            _run_naive(naive, duration_s)
            denied = apply_realtime_setup()
            ours = BenchCycle(bus, period, max_cycles, backend)
            counts = _run_ours(ours, duration_s)
            sampled = BenchCycle(bus, period, max_cycles, backend)
            sampled_counts = _run_ours(sampled, duration_s, sample_triggered=True)
            floor = _run_receive_floor(bus, duration_s / 3.0, max_cycles)  # 10,000 at 60 s
        finally:
            stop_helper(helper, bus)
    finally:
        bus.shutdown()
    return {
        "rate_hz": rate_hz,
        "deadline_miss_rate": counts["deadline_miss_rate"],
        "jitter_us": ours.jitter_us(),
        "latency_us": ours.latency_us(),
        "naive_jitter_us": naive.jitter_us(),
        "naive_latency_us": naive.latency_us(),
        "naive_rate_hz": (naive.n - 1) / (naive.wake[naive.n - 1] - naive.wake[0])
        if naive.n > 1 else math.nan,
        "cycles": counts["cycles"],
        "missed_cycles": counts["missed_cycles"],
        "late_wakeups": counts["late_wakeups"],
        # The firmware's trigger: the cycle starts on the sample, the timer is the deadline.
        "sample_trigger_latency_us": sampled.latency_us(),
        "sample_trigger_split_us": {"bus": sampled.latency_us("bus_part"),
                                    "ours": sampled.latency_us("our_part")},
        "receive_floor_us": floor,
        "sample_trigger_deadline_cycles": sampled_counts["cycles"] - int(
            sampled_counts["sample_cycles"]),
        "realtime_not_permitted": denied,
    }


def main(argv: list[str] | None = None) -> int:
    """Entry point: run both loops, print the result as JSON on the last line."""
    parser = argparse.ArgumentParser(prog="python -m etwrv.bench.realtime")
    parser.add_argument("--duration-s", type=float, default=60.0)
    parser.add_argument("--rate-hz", type=float, default=500.0)
    parser.add_argument("--backend", choices=("float", "fixed"), default="float")
    args = parser.parse_args(argv)
    print(json.dumps(realtime_benchmark(args.duration_s, args.rate_hz, backend=args.backend)))
    return 0


if __name__ == "__main__":
    sys.exit(main())

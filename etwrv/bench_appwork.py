"""Our own code's share of a lockstep cycle: the two processes' apps back to back, no bus.

A lockstep cycle is in series: the emulator publishes sample k (models, codec, sends), the
controller takes the frames, runs its cycle and sends the torques, the emulator takes them and
integrates one period. Over a bus that is the raw echo's cycle (etwrv.bench_echo: python-can,
msgpack, the sockets, the same frames) plus what our code does on each side. ``app_work_us``
runs exactly our side of it: the calls ``EmulatorApp.run_lockstep`` and the controller's sync
loop make per sample, with the frames handed over through in-memory queues instead of a bus.
It returns the median µs per cycle of each side, so that a run of ``etwrv bench`` says how much
of the lockstep cycle is ours and how much the bus stack's.

Not a real-time path and not a test of behaviour: the closed loop it drives is checked only
for having run (both axes released, the controller RUNNING, a cycle per sample).
"""

from __future__ import annotations

import statistics
import time
from collections import deque
from typing import Any

import can

from etwrv.inprocess import default_control_config
from firmware_py.app import AppConfig, ControllerApp
from firmware_py.loop import TRIGGER_SYNC
from firmware_py.safety import LifeState
from plant_emulator.app import EmulatorApp, EmulatorConfig
from plant_emulator.scenario import load_scenario


class _Queue:
    """One direction of the in-memory "bus": send appends, recv pops (never blocks)."""

    def __init__(self) -> None:
        self.frames: deque[can.Message] = deque()

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.frames.append(msg)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        return self.frames.popleft() if self.frames else None


class _Bus:
    """A bus end: sends into one queue, receives from the other."""

    def __init__(self, tx: _Queue, rx: _Queue) -> None:
        self.send = tx.send
        self.recv = rx.recv


def app_work_us(scenario_name: str = "fig4", samples: int = 2500,
                warmup: int = 500) -> dict[str, float]:
    """Median µs per lockstep sample of the emulator's and the controller's own code.

    ``warmup`` samples (the stand and the release) are not counted. Raises RuntimeError when
    the closed loop did not run (the numbers would describe something else).
    """
    scenario = load_scenario(scenario_name)
    to_ctrl, to_emu = _Queue(), _Queue()
    emu = EmulatorApp(_Bus(to_ctrl, to_emu), scenario,  # type: ignore[arg-type]
                      EmulatorConfig(mode="lockstep"))
    ctrl = ControllerApp(_Bus(to_emu, to_ctrl), AppConfig(  # type: ignore[arg-type]
        rate_hz=scenario.control_rate_hz, trigger=TRIGGER_SYNC,
        control=default_control_config(scenario, "fwnn")))
    clock = time.perf_counter
    emu_s: list[float] = []
    ctrl_s: list[float] = []
    cycles = 0
    inbox, outbox = to_ctrl.frames, to_emu.frames
    for k in range(warmup + samples):
        t0 = clock()
        emu.publish_sample()
        t1 = clock()
        while inbox:
            ctrl.on_frame(inbox.popleft(), 0.0)
        if ctrl.sample_ready():
            ctrl.on_cycle(0.0, cycles)
            cycles += 1
        t2 = clock()
        while outbox:
            emu.on_frame(outbox.popleft())
        emu.finish_sample(0.0)
        t3 = clock()
        if k >= warmup:
            emu_s.append((t1 - t0) + (t3 - t2))
            ctrl_s.append(t2 - t1)
    if not (emu.sim.released and ctrl.safety.state == LifeState.RUNNING
            and cycles == warmup + samples):
        raise RuntimeError(
            f"the closed loop did not run: released {emu.sim.released}, controller "
            f"{LifeState(ctrl.safety.state).name}, {cycles} cycles for {warmup + samples} samples")
    emulator = statistics.median(emu_s) * 1e6
    controller = statistics.median(ctrl_s) * 1e6
    return {"emulator": emulator, "controller": controller, "sum": emulator + controller}


def describe(work: dict[str, Any]) -> str:
    """One line for the benchmark's report."""
    return (f"our code per lockstep cycle (no bus): emulator {work['emulator']:.1f} us, "
            f"controller {work['controller']:.1f} us, both {work['sum']:.1f} us")

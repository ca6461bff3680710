"""Our own code's share of a lockstep cycle: the two processes' apps back to back, no bus.

A lockstep cycle is in series: the emulator publishes sample k (models, codec, sends), the
controller takes the frames, runs its cycle and sends the torques, the emulator takes them and
integrates one period. Over a bus that is the raw echo's cycle (etwrv.bench.echo: python-can,
msgpack, the sockets, the same frames) plus what our code does on each side. ``app_work_us``
runs exactly our side of it: the calls ``EmulatorApp.run_lockstep`` and the controller's sync
loop make per sample, with the frames handed over through python-can's in-process ``virtual``
bus; the time that bus takes (its send copies each frame, its recv is outside the timed
windows) is measured and taken out, so the figures are our code's.
It returns the median µs per cycle of each side, so that a run of ``etwrv bench`` says how much
of the lockstep cycle is ours and how much the bus stack's.

Not a real-time path and not a test of behaviour: the closed loop it drives is checked only
for having run (both axes released, the controller RUNNING, a cycle per sample).
"""

from __future__ import annotations

import statistics
import time
import uuid
from typing import Any

import can
from can.interfaces.virtual import VirtualBus

from etwrv.runners.controlconfig import default_control_config
from firmware_py.app import AppConfig, ControllerApp
from firmware_py.loop import TRIGGER_SYNC
from firmware_py.safety import LifeState
from plant_emulator.app import EmulatorApp, EmulatorConfig
from plant_emulator.scenario import load_scenario


class _TimedVirtualBus(VirtualBus):
    """python-can's in-process ``virtual`` bus, adding up the time its send() takes (a copy of
    the frame per receiver: the bus's work, not ours, so it is taken out of the figures)."""

    def __init__(self, channel: str) -> None:
        super().__init__(channel=channel, receive_own_messages=False)
        self.send_s = 0.0

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        t0 = time.perf_counter()
        super().send(msg, timeout)
        self.send_s += time.perf_counter() - t0


def _drain(bus: can.BusABC) -> list[can.Message]:
    frames: list[can.Message] = []
    while (msg := bus.recv(0.0)) is not None:
        frames.append(msg)
    return frames


def app_work_us(scenario_name: str = "fig4", samples: int = 2500,
                warmup: int = 500) -> dict[str, float]:
    """Median µs per lockstep sample of the emulator's and the controller's own code.

    ``warmup`` samples (the stand and the release) are not counted. Raises RuntimeError when
    the closed loop did not run (the numbers would describe something else).
    """
    scenario = load_scenario(scenario_name)
    channel = f"etwrv-appwork-{uuid.uuid4().hex}"
    emu_bus, ctrl_bus = _TimedVirtualBus(channel), _TimedVirtualBus(channel)
    try:
        emu = EmulatorApp(emu_bus, scenario, EmulatorConfig(mode="lockstep"))
        ctrl = ControllerApp(ctrl_bus, AppConfig(
            rate_hz=scenario.control_rate_hz, trigger=TRIGGER_SYNC,
            control=default_control_config(scenario, "fwnn")))
        clock = time.perf_counter
        emu_s: list[float] = []
        ctrl_s: list[float] = []
        cycles = 0
        for k in range(warmup + samples):
            sent_emu, sent_ctrl = emu_bus.send_s, ctrl_bus.send_s
            t0 = clock()
            emu.publish_sample()
            t1 = clock()
            inbox = _drain(ctrl_bus)  # the bus's work: not timed
            t2 = clock()
            for msg in inbox:
                ctrl.on_frame(msg, 0.0)
            if ctrl.sample_ready():
                ctrl.on_cycle(0.0, cycles)
                cycles += 1
            t3 = clock()
            outbox = _drain(emu_bus)
            t4 = clock()
            for msg in outbox:
                emu.on_frame(msg)
            emu.finish_sample(0.0)
            t5 = clock()
            if k >= warmup:
                emu_s.append((t1 - t0) + (t5 - t4) - (emu_bus.send_s - sent_emu))
                ctrl_s.append((t3 - t2) - (ctrl_bus.send_s - sent_ctrl))
        released = emu.sim.released
        state = ctrl.safety.state
    finally:
        emu_bus.shutdown()
        ctrl_bus.shutdown()
    if not (released and state == LifeState.RUNNING and cycles == warmup + samples):
        raise RuntimeError(
            f"the closed loop did not run: released {released}, controller "
            f"{LifeState(state).name}, {cycles} cycles for {warmup + samples} samples")
    emulator = statistics.median(emu_s) * 1e6
    controller = statistics.median(ctrl_s) * 1e6
    return {"emulator": emulator, "controller": controller, "sum": emulator + controller}


def describe(work: dict[str, Any]) -> str:
    """One line for the benchmark's report."""
    return (f"our code per lockstep cycle (no bus): emulator {work['emulator']:.1f} us, "
            f"controller {work['controller']:.1f} us, both {work['sum']:.1f} us")

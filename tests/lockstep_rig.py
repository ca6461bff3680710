"""Both apps back to back in one process (lockstep, in-memory queues), with the emulator's
fault injector: a closed-loop, bus-level run of the controller's fault reactions without a bus
stack. One cycle per SIM_SYNC, as the controller's sync trigger runs over a real bus."""

from __future__ import annotations

import dataclasses
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import can
import numpy as np

from etwrv.runners.controlconfig import default_control_config
from firmware_py.app import AppConfig, ControllerApp
from firmware_py.loop import TRIGGER_SYNC
from firmware_py.safety import LifeState, SafetyConfig
from plant_emulator.app import EmulatorApp, EmulatorConfig
from plant_emulator.faults import FaultSpec, parse_fault_option
from plant_emulator.scenario import Scenario, load_scenario


class _Queue:
    def __init__(self) -> None:
        self.frames: deque[can.Message] = deque()

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.frames.append(msg)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        return self.frames.popleft() if self.frames else None


class _Bus:
    def __init__(self, tx: _Queue, rx: _Queue) -> None:
        self.send = tx.send
        self.recv = rx.recv


@dataclass
class RunResult:
    """Plant truth and controller state per sample after the release."""

    t_s: np.ndarray
    pitch_rad: np.ndarray
    speed_m_s: np.ndarray
    state: np.ndarray
    torque_nm: np.ndarray  # commanded wheel torques (left, right) per sample
    ctrl: ControllerApp

    @property
    def max_abs_pitch_deg(self) -> float:
        return float(np.degrees(np.max(np.abs(self.pitch_rad))))

    def states_seen(self) -> set[str]:
        return {LifeState(int(s)).name for s in np.unique(self.state)}


def run_lockstep(scenario_name: str = "fig3", faults: tuple[str, ...] = (),
                 duration_s: float = 4.0, backend: str = "float",
                 rider_disable_at_s: float | None = None,
                 safety: SafetyConfig | None = None,
                 speed_high_m_s: float | None = None,
                 scenario: Scenario | None = None,
                 on_cycle: Callable[[EmulatorApp, ControllerApp], None] | None = None,
                 ) -> RunResult:
    """Run ``duration_s`` of the scenario after the release with the given ``--fault`` texts
    (``speed_high_m_s``: the square wave's high speed instead of the scenario's, held for the
    whole run; ``scenario``: this one instead of ``scenario_name``'s; ``on_cycle``: called
    after every controller cycle, an observer: it must not change either app)."""
    scenario = dataclasses.replace(scenario or load_scenario(scenario_name),
                                   duration_s=duration_s)
    if speed_high_m_s is not None:
        scenario = dataclasses.replace(scenario, speed_cmd=dataclasses.replace(
            scenario.speed_cmd, high=speed_high_m_s, period_s=4.0 * duration_s))
    specs: tuple[FaultSpec, ...] = tuple(parse_fault_option(f) for f in faults)
    to_ctrl, to_emu = _Queue(), _Queue()
    emu = EmulatorApp(_Bus(to_ctrl, to_emu), scenario,  # type: ignore[arg-type]
                      EmulatorConfig(mode="lockstep"), faults=specs)
    ctrl = ControllerApp(_Bus(to_emu, to_ctrl), AppConfig(  # type: ignore[arg-type]
        rate_hz=scenario.control_rate_hz, trigger=TRIGGER_SYNC, backend=backend,
        control=default_control_config(scenario, "fwnn"),
        safety=safety if safety is not None else SafetyConfig()))
    inbox, outbox = to_ctrl.frames, to_emu.frames
    disabled = [False]  # the rider's ENABLE = 0 from rider_disable_at_s on
    encode = emu.rider_tx.encode

    def rider_encode(speed: float, yaw: float, enable: bool) -> can.Message:
        return encode(speed, yaw, enable and not disabled[0])

    emu.rider_tx.encode = rider_encode  # type: ignore[method-assign]
    rows: list[tuple[float, ...]] = []
    cycles = 0
    sim = emu.sim
    stand_limit = 5000
    for k in range(stand_limit + round(duration_s / emu.dt_s)):
        emu.publish_sample()
        while inbox:
            ctrl.on_frame(inbox.popleft(), 0.0)
        if ctrl.sample_ready():
            ctrl.on_cycle(0.0, cycles)
            if on_cycle is not None:
                on_cycle(emu, ctrl)
            cycles += 1
            ctrl.loop.stats.cycles = cycles  # as the loop counts them
        while outbox:
            emu.on_frame(outbox.popleft())
        if sim.released:
            st = sim.vehicle.state
            rows.append((sim.t_s, st[2], st[1], float(ctrl.safety.state),
                         ctrl.out.torque_left_nm, ctrl.out.torque_right_nm))
            if sim.t_s >= duration_s:
                break
            if rider_disable_at_s is not None and sim.t_s >= rider_disable_at_s:
                disabled[0] = True
        emu.finish_sample(0.0)
        if k == stand_limit and not sim.released:
            raise RuntimeError("the vehicle was never released")
    arr = np.array(rows)
    return RunResult(arr[:, 0], arr[:, 1], arr[:, 2], arr[:, 3], arr[:, 4:6], ctrl)

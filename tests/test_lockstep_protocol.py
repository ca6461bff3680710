"""The lockstep handshake: the controller's acknowledgements (sync trigger) and an emulator run
that does not depend on how long the controller takes.

The lockstep emulator publishes sample k and integrates only once the controller's cycle k is
over: a CTRL_STATUS acknowledgement with CYCLE_CNT = k, or, once the controller has said
RUNNING, both Set_Input_Torque frames. Timing heuristics in their place ("wait until the bus
has been quiet for 2 ms") made a slow controller (Python in the SocketCAN VM, 50-100x slower)
miss stand samples and the release cycle's law torque, so two lockstep runs differed there.
"""

from __future__ import annotations

import threading
import time
import uuid

import can
import pytest
from test_controller_app import Rig

from etwrv_can.codec import Codec
from etwrv_can.link import CTRL_STATUS_ID, controller_filters, emulator_filters
from etwrv_can.odrive import Cmd
from firmware_py.app import AppConfig, ControllerApp
from firmware_py.app_stats import app_stats
from firmware_py.safety import LifeState
from plant_emulator.app import EmulatorApp, EmulatorConfig
from plant_emulator.plant_sim import TRACE_COLUMNS
from plant_emulator.scenario import load_scenario

TORQUE_IDS = {n << 5 | Cmd.SET_INPUT_TORQUE for n in (0, 1)}
STATUS = Codec().frame("CTRL_STATUS")


def _status(msg: can.Message) -> tuple[int, int]:
    assert STATUS.decode(msg.data)
    return int(STATUS.values.STATE), int(STATUS.values.CYCLE_CNT)


def _last_status(rig: Rig) -> tuple[int, int] | None:
    """(STATE, CYCLE_CNT) when the cycle's last frame is CTRL_STATUS, else None."""
    if not rig.from_ctrl or rig.from_ctrl[-1].arbitration_id != CTRL_STATUS_ID:
        return None
    return _status(rig.from_ctrl[-1])


def test_sync_cycles_end_with_an_acknowledgement_until_the_law_has_run_once() -> None:
    rig = Rig(trigger="sync")
    first_law = None
    for k in range(200):
        rig.cycle()
        sent = [m.arbitration_id for m in rig.from_ctrl]
        law = rig.app.safety.state == LifeState.RUNNING and set(sent) >= TORQUE_IDS
        if first_law is None:
            ack = _last_status(rig)
            assert ack is not None, (k, sent)  # every cycle up to the first law cycle
            assert ack[0] != LifeState.INIT and ack[1] == k & 0xFFF
            if law:
                first_law = k
                assert ack[0] == LifeState.RUNNING
        elif k % 5 != 0:  # a plain RUNNING cycle: the torque pair is the last frame
            assert rig.app.safety.state == LifeState.RUNNING
            assert set(sent[-2:]) == TORQUE_IDS and CTRL_STATUS_ID not in sent, (k, sent)
    assert first_law is not None and first_law > 0
    # No sample: the safety logic trips, and the SAFE cycles still end with an acknowledgement.
    rig.imu_on = False
    for _ in range(10):
        rig.cycle()
        ack = _last_status(rig)
        assert ack is not None and ack[1] == (rig.k - 1) & 0xFFF
    assert rig.app.safety.latched



def test_a_lost_cycles_partial_sample_is_not_the_last_sample() -> None:
    """The SocketCAN tier once killed the emulator between a sample's IMU frames and its
    SIM_SYNC: the sync-lost cycle read a new IMU sample and latched SAFE, and the stats said 0
    cycles from the last sample to the latch. A partial sample of a lost cycle is not used
    (every age is infinite), so the last sample is the cycle before."""
    rig = Rig(trigger="sync", markers=True)
    rig.run(200)
    assert rig.app.safety.state == LifeState.RUNNING
    rig.marker_on = False  # the sample's frames arrive, its marker never does
    rig.cycle()
    stats = app_stats(rig.app)
    assert rig.app.safety.latched and rig.app.hw.imu_new
    assert stats["latched_cycle"] == rig.k - 1
    assert stats["cycles_from_last_sample_to_latched"] == 1

def test_timer_cycles_send_status_at_its_rate_only() -> None:
    rig = Rig(trigger="timer")
    statuses = 0
    for _ in range(300):
        rig.cycle()
        statuses += sum(m.arbitration_id == CTRL_STATUS_ID for m in rig.from_ctrl)
    assert statuses == 300 // 5  # 100 Hz of 500 Hz, nothing per cycle


class _SlowStep:
    """The control step with a sleep in the middle of the cycle, like a much slower CPU."""

    def __init__(self, step: object, delay_s: float) -> None:
        self._step = step
        self._delay_s = delay_s

    def __getattr__(self, name: str) -> object:
        return getattr(self._step, name)

    def observe(self, *args: object) -> None:
        time.sleep(self._delay_s)
        self._step.observe(*args)  # type: ignore[attr-defined]

    def update(self, *args: object) -> None:
        time.sleep(self._delay_s)
        self._step.update(*args)  # type: ignore[attr-defined]


def _lockstep_rows(delay_s: float, duration_s: float = 0.3) -> tuple[list[list[str]], dict]:
    """One short fig4 lockstep run, controller in a thread on a virtual bus; the emulator's
    trace rows without the wall-clock column, and its summary."""
    channel = f"lockstep-{uuid.uuid4().hex}"
    ctrl_bus = can.Bus(interface="virtual", channel=channel,
                       can_filters=controller_filters((0, 1)))
    emu_filters = [*emulator_filters((0, 1)),
                   {"can_id": CTRL_STATUS_ID, "can_mask": 0x7FF, "extended": False}]
    emu_bus = can.Bus(interface="virtual", channel=channel, can_filters=emu_filters)
    try:
        app = ControllerApp(ctrl_bus, AppConfig(trigger="sync", record_trace=False))
        if delay_s > 0.0:
            app.step = _SlowStep(app.step, delay_s)  # type: ignore[assignment]
        ctrl = threading.Thread(target=app.run, daemon=True)
        ctrl.start()
        plan = load_scenario("fig4")
        emu = EmulatorApp(emu_bus, plan, EmulatorConfig(mode="lockstep", duration_s=duration_s,
                                                        stand_timeout_s=20.0))
        assert emu.run() == 0
        app.loop.request_stop()
        ctrl.join(timeout=10.0)
        assert not ctrl.is_alive()
    finally:
        ctrl_bus.shutdown()
        emu_bus.shutdown()
    mono = TRACE_COLUMNS.index("mono_s")
    rows = [[repr(v) for i, v in enumerate(row) if i != mono] for row in emu.rows]
    return rows, emu.summary()


@pytest.mark.slow
def test_a_slow_controller_gives_the_same_lockstep_run() -> None:
    fast, fast_summary = _lockstep_rows(0.0)
    slow, slow_summary = _lockstep_rows(0.006)  # 3 periods per cycle, inside the cycle
    assert fast_summary["lockstep_timeouts"] == slow_summary["lockstep_timeouts"] == 0
    assert fast_summary["samples"] == slow_summary["samples"]
    assert len(fast) == len(slow) == round(0.3 / 0.002)
    assert fast == slow  # bit for bit (as text: NaN columns too)

"""The whole controller cycle allocates nothing of ours: tracemalloc over many ControllerApp
cycles (frames in through the IMU/encoder/rider readers and both ODrive clients, the safety
monitor, the predictor, the control step, Set_Input_Torque and CTRL_STATUS encoding, the trace
row), after a warm-up, with the probe of tests/test_allocation.py (etwrv.bench.alloc.net_blocks:
project files only, the replaced numeric state told apart from growth).

The app is brought up to RUNNING against emulated axes (tests/test_controller_app.py's Rig,
untraced); the traced cycles then replay a pre-encoded stream of 96 samples (MSG_CNT and
ALIVE_CNT continue across the wrap; the IMU, the wheels and the rider's command vary), so that
nothing of the plant side runs while tracing. Frames sent go to a FrameIO that keeps nothing.

What allocates by design, and is therefore kept out of the traced window (docs/processes.md,
"Real-time safety of the cycle"): a new trace block every 30 000 cycles (60 s at 500 Hz; the
test rewinds the trace row before the block fills), and the first cycle of a new life state
(logging on the way to SAFE).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import can
import pytest
from test_allocation import COMPILED
from test_controller_app import DT, Rig

from etwrv.bench.alloc import net_blocks, process_blocks
from etwrv_can.codec import Codec
from etwrv_can.ids import IMU_IDS
from firmware_py.app import ControllerApp
from firmware_py.odrive_client import ClientState
from firmware_py.safety import LifeState
from plant_emulator.imu import ImuModel

PERIOD = 96  # samples in the replayed stream: a multiple of MSG_CNT's 16 and of 16 rider frames
RIDER_EVERY = PERIOD // 16
HEARTBEAT_EVERY = PERIOD // 2
N_CYCLES = 20_000
WARMUP = 500


def _copy(msg: can.Message) -> can.Message:
    return can.Message(arbitration_id=msg.arbitration_id, data=bytes(msg.data),
                       is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
                       dlc=msg.dlc)


def _stream(rig: Rig) -> list[list[can.Message]]:
    """PERIOD samples of input frames, encoded once by the emulator's own encoders."""
    codec = Codec()
    enc = [codec.odrive("Get_Encoder_Estimates", n) for n in (0, 1)]
    imu = ImuModel()
    out: list[list[can.Message]] = []
    for k in range(PERIOD):
        phase = 2.0 * math.pi * k / PERIOD
        frames: list[can.Message] = []
        if k % HEARTBEAT_EVERY == 0:
            rig.to_ctrl.clear()
            for axis in rig.axes:
                axis.publish_heartbeat()  # CLOSED_LOOP_CONTROL, no error
            frames.extend(_copy(m) for m in rig.to_ctrl)
        for n, fc in enumerate(enc):
            fc.values.Pos_Estimate = 0.02 * math.sin(phase + n)
            fc.values.Vel_Estimate = 0.02 * 2.0 * math.pi / (PERIOD * DT) * math.cos(phase + n)
            frames.append(_copy(fc.encode()))
        imu.gyro_x_rad_s = 0.002 * math.sin(3.0 * phase)
        imu.gyro_y_rad_s = 0.01 * math.sin(phase)
        imu.gyro_z_rad_s = 0.003 * math.cos(phase)
        imu.accel_x_m_s2 = 0.05 * math.sin(phase)
        imu.accel_y_m_s2 = 0.02 * math.cos(2.0 * phase)
        imu.accel_z_m_s2 = 9.80665 + 0.01 * math.sin(phase)
        frames.extend(_copy(m) for m in rig.imu_tx.encode(imu))
        if k % RIDER_EVERY == 0:
            speed = 0.4 if k >= PERIOD // 2 else 0.0  # the command switches every half loop
            frames.append(_copy(rig.rider_tx.encode(speed, 0.05 * math.sin(phase), True)))
        out.append(frames)
    return out


class _NullIO:
    """Keeps nothing but a count (FrameIO; this file's ints are not project blocks)."""

    def __init__(self) -> None:
        self.sent = 0

    def send(self, msg: can.Message) -> None:
        self.sent += 1

    def recv(self, timeout: float) -> can.Message | None:
        return None


def _driver() -> tuple[ControllerApp, Callable[[], None], _NullIO]:
    rig = Rig()
    rig.run(200)
    app = rig.app
    assert app.safety.state == LifeState.RUNNING
    stream = _stream(rig)
    # From here on nothing answers: the clients' send functions and the status go nowhere.
    null = _NullIO()
    for client in (app.left, app.right):
        client._send_fn = null.send
    app.hw.io = null
    t0 = rig.k * DT
    state = [0, rig.k]  # replay index, cycle

    def one() -> None:
        i, cycle = state
        t = t0 + (cycle - rig.k) * DT
        for msg in stream[i]:
            app.on_frame(msg, t)
        app.on_cycle(t, cycle)
        state[0] = i + 1 if i + 1 < PERIOD else 0
        state[1] = cycle + 1
        if app._row >= 29_000:  # the trace as a ring: a new 60 s block is no per-cycle cost
            app._row = 0

    return app, one, null


@pytest.mark.slow
@pytest.mark.skipif(COMPILED, reason="compiled build: tracemalloc cannot attribute its blocks")
def test_whole_controller_cycle_allocates_nothing_of_ours() -> None:
    app, one, io = _driver()
    calls = [0]

    def counted() -> None:
        calls[0] += 1
        one()

    traced = net_blocks(counted, N_CYCLES, warmup=WARMUP, roots=[app])
    assert traced == 0
    assert calls[0] == N_CYCLES + WARMUP  # the count the test names
    # The cycles were the real thing: still RUNNING, a torque pair every cycle and CTRL_STATUS
    # at 100 Hz, every sample taken (but at the switch to the replayed stream).
    assert app.safety.state == LifeState.RUNNING and app.safety.fault == 0
    assert app.left.state == app.right.state == ClientState.RUNNING
    assert io.sent >= 2 * calls[0] + calls[0] // 5
    # The switch from the rig to the replay is a jump the wheel/IMU agreement check rejects (5
    # samples, measured) and the predictor rides through; after it, nothing more is rejected.
    assert app.imu.errors_total == 0 and app.implausible_total() <= 6
    assert app.predicted_cycles <= 6
    seen = (app.implausible_total(), app.predicted_cycles)
    for _ in range(2 * PERIOD):
        one()
    assert (app.implausible_total(), app.predicted_cycles) == seen


def test_the_driver_sees_an_allocation_of_ours_per_cycle() -> None:
    """Not vacuous: the same driver keeping one project-made dict per cycle is caught."""
    app, one, _ = _driver()
    kept: list[object] = []

    def leaky() -> None:
        one()
        kept.append(app.loop.stats.as_dict())  # firmware_py/loop.py builds the dict

    assert net_blocks(leaky, 2000, warmup=100, roots=[app]) >= 2000


@pytest.mark.slow
def test_whole_controller_cycle_leaves_the_interpreter_block_count_flat() -> None:
    """The same without tracing (any build, compiled too): the interpreter's whole count."""
    app, one, _ = _driver()
    whole = process_blocks(one, N_CYCLES, warmup=WARMUP)  # 32: etwrv.bench.alloc's noise bound
    assert abs(whole) <= 32, whole
    assert app.safety.state == LifeState.RUNNING


@pytest.mark.skipif(COMPILED, reason="compiled build: tracemalloc cannot attribute its blocks")
def test_predicted_cycles_allocate_nothing_of_ours() -> None:
    """Every third IMU sample missing: the predictor's fill/learn paths and the FAULT_PREDICTED
    status run on most cycles, and still nothing of ours is left per cycle."""
    app, one, _ = _driver()
    calls = [0]
    original = app.on_frame

    def gappy() -> None:
        calls[0] += 1
        if calls[0] % 3 == 0:
            app.on_frame = _drop_imu  # type: ignore[method-assign]
        one()
        app.on_frame = original  # type: ignore[method-assign]

    def _drop_imu(msg: can.Message, mono_s: float) -> None:
        if msg.arbitration_id not in IMU_IDS:
            original(msg, mono_s)

    predicted = app.predicted_cycles
    traced = net_blocks(gappy, 3000, warmup=300, roots=[app])
    assert traced == 0
    assert app.predicted_cycles - predicted >= 1000  # a third of 3300 cycles
    assert app.safety.state == LifeState.RUNNING and app.safety.fault == 0

"""The controller's cycle without a bus: bring-up to RUNNING against emulated axes, the safe
state on the bus, the controlled stop, and no allocation of ours per cycle (tracemalloc)."""

from __future__ import annotations

import json
import tracemalloc
from pathlib import Path
from typing import Any

import can
import pytest

from etwrv_can.codec import Codec
from etwrv_can.odrive import AxisState, Cmd
from firmware_py.app import TRACE_COLUMNS, AppConfig, ControllerApp
from firmware_py.flush import Flusher
from firmware_py.safety import LifeState
from firmware_py.signals import (
    FAULT_ENCODER_TIMEOUT,
    FAULT_IMU_TIMEOUT,
    FAULT_INTERNAL,
    FAULT_PREDICTED,
    FAULT_RIDER_LOST,
    FAULT_RIDER_WARNING,
)
from plant_emulator.drive import DriveModel
from plant_emulator.imu import ImuModel
from plant_emulator.imu_tx import ImuTx
from plant_emulator.odrive_axis import OdriveAxisEmulator
from plant_emulator.rider_tx import RiderTx

DT = 0.002


class Rig:
    """A ControllerApp wired to two emulated axes and an IMU/rider sender, cycle by cycle."""

    def __init__(self, trigger: str = "timer", markers: bool = False) -> None:
        self.to_ctrl: list[can.Message] = []
        self.from_ctrl: list[can.Message] = []
        rig = self

        class Bus:
            def send(self, msg: can.Message) -> None:
                rig.from_ctrl.append(msg)

            def recv(self, timeout: float) -> None:
                return None

        self.app = ControllerApp(Bus(), AppConfig(trigger=trigger))  # type: ignore[arg-type]
        codec = Codec()
        self.axes = [
            OdriveAxisEmulator(codec, n, DriveModel(), self.to_ctrl.append,
                               heartbeat_period_s=0.0, encoder_period_s=0.0)
            for n in (0, 1)
        ]
        self.imu_tx = ImuTx(codec)
        self.rider_tx = RiderTx(codec)
        # Lockstep: the emulator's end-of-sample marker after each sample (``marker_on``).
        self.markers = markers
        self.marker_on = True
        self._sync = codec.frame("SIM_SYNC")
        self.imu = ImuModel()
        self.imu.accel_z_m_s2 = 9.80665
        self.k = 0
        self.imu_on = True
        self.enc_on = True
        self.rider_on = True

    def cycle(self) -> None:
        k = self.k
        t = k * DT
        self.to_ctrl.clear()
        if k % 50 == 0:
            for axis in self.axes:
                axis.publish_heartbeat()
        if self.enc_on:
            for axis in self.axes:
                axis.publish_estimates()
        if self.imu_on:
            self.to_ctrl.extend(self.imu_tx.encode(self.imu))
        if self.rider_on and k % 10 == 0:
            self.to_ctrl.append(self.rider_tx.encode(0.0, 0.0, True))
        if self.markers and self.marker_on:
            self._sync.values.SAMPLE_CNT = k
            self.to_ctrl.append(self._sync.encode())
        for msg in self.to_ctrl:
            self.app.on_frame(msg, t)
        self.from_ctrl.clear()
        self.app.on_cycle(t, k)
        for msg in self.from_ctrl:
            for axis in self.axes:
                axis.on_frame(msg, t)
        for axis in self.axes:
            axis.poll(t)
        self.k += 1

    def run(self, n: int) -> None:
        for _ in range(n):
            self.cycle()


def running_rig() -> Rig:
    rig = Rig()
    rig.run(200)
    assert rig.app.safety.state == LifeState.RUNNING
    assert all(a.state == AxisState.CLOSED_LOOP_CONTROL for a in rig.axes)
    return rig


def test_bring_up_reaches_running_and_sends_torque_every_cycle() -> None:
    rig = running_rig()
    rig.cycle()
    torque_ids = {n << 5 | Cmd.SET_INPUT_TORQUE for n in (0, 1)}
    assert {m.arbitration_id for m in rig.from_ctrl} >= torque_ids


def status_values(sent: list[tuple[int, bytes]]) -> Any:
    status = Codec().frame("CTRL_STATUS")
    status.decode([d for aid, d in sent if aid == 0x300][-1])
    return status.values


def torque_ids() -> set[int]:
    return {n << 5 | Cmd.SET_INPUT_TORQUE for n in (0, 1)}


def test_the_imu_sample_starts_the_cycle_whatever_the_encoders_do() -> None:
    """The sensor is the clock: a complete IMU sample starts the timer trigger's cycle even
    when the encoders' estimates did not come (a drive gone, a late estimate). Waiting for
    them held every cycle to its deadline when the encoders were lost for good (real time:
    `aged` 4541 of 4528 cycles, p50 sensor-to-torque 1.14 ms, and beside a CPU hog the
    speed swung +-1 m/s); the encoders' newest estimates are used as they are."""
    rig = running_rig()
    app = rig.app
    t = rig.k * DT
    for axis in rig.axes:  # encoders alone: no cycle yet
        axis.publish_estimates()
    for msg in rig.to_ctrl:
        app.on_frame(msg, t)
    rig.to_ctrl.clear()
    assert not app.sample_ready()
    frames = rig.imu_tx.encode(rig.imu)
    for msg in frames[:-1]:  # an IMU sample still incomplete: no cycle
        app.on_frame(msg, t)
    assert not app.sample_ready()
    app.on_frame(frames[-1], t)
    assert app.sample_ready()
    rig.enc_on = False  # the encoders gone: every cycle is still the IMU's
    for _ in range(5):
        rig.cycle()
        frames = rig.imu_tx.encode(rig.imu)
        for msg in frames:
            app.on_frame(msg, rig.k * DT)
        assert app.sample_ready()


def test_imu_gap_is_ridden_through_then_degraded_never_torque_off() -> None:
    rig = running_rig()
    app = rig.app
    ride_cycles = round(app.config.safety.imu_ride_through_s / DT)
    rig.imu_on = False
    for _ in range(ride_cycles):
        rig.cycle()
        assert app.safety.state == LifeState.RUNNING  # on the prediction
        assert {m.arbitration_id for m in rig.from_ctrl} >= torque_ids()
    assert app.predicted_cycles == ride_cycles
    sent: list[tuple[int, bytes]] = []
    for _ in range(10):
        rig.cycle()
        sent += [(m.arbitration_id, bytes(m.data)) for m in rig.from_ctrl]
        assert {m.arbitration_id for m in rig.from_ctrl} >= torque_ids()  # still balancing
    assert app.safety.state == LifeState.DEGRADED and app.safety.cause == FAULT_IMU_TIMEOUT
    values = status_values(sent)
    assert values.STATE == LifeState.DEGRADED
    assert values.FAULT_CODE & FAULT_IMU_TIMEOUT and values.FAULT_CODE & FAULT_RIDER_WARNING
    assert values.FAULT_CODE & FAULT_PREDICTED
    rig.imu_on = True  # the IMU returns: used again, the ride still ends (latched DEGRADED)
    rig.run(20)
    assert app.safety.state == LifeState.DEGRADED
    assert app.safety.cmd_out.speed_cmd_m_s == 0.0


def test_both_sensors_lost_beyond_their_interval_is_safe_torque_zero_idle() -> None:
    rig = running_rig()
    rig.imu_on = False
    rig.enc_on = False
    sent: list[tuple[int, bytes]] = []
    app = rig.app
    for _ in range(200):
        rig.cycle()
        sent += [(m.arbitration_id, bytes(m.data)) for m in rig.from_ctrl]
        if app.safety.latched:
            break
        assert app.safety.state == LifeState.RUNNING
    ride_cycles = round(app.config.safety.imu_ride_through_s / DT)
    assert app.safety.state == LifeState.SAFE
    assert app.safety.cause == FAULT_IMU_TIMEOUT | FAULT_ENCODER_TIMEOUT
    assert app.latched_cycle - app.last_sample_cycle == ride_cycles + 1
    db_ids = [aid for aid, _ in sent]
    for n in (0, 1):
        assert n << 5 | Cmd.SET_AXIS_STATE in db_ids  # IDLE requested
    values = status_values(sent)  # sent at once on entering SAFE
    assert values.STATE == LifeState.SAFE and values.FAULT_CODE & FAULT_IMU_TIMEOUT
    rig.run(60)  # the axes confirm IDLE; no torque is sent any more
    assert all(a.state == AxisState.IDLE for a in rig.axes)
    assert not any(m.arbitration_id & 0x1F == Cmd.SET_INPUT_TORQUE for m in rig.from_ctrl)


def test_lost_rider_keeps_balancing_and_says_so() -> None:
    rig = running_rig()
    rig.rider_on = False
    rig.run(80)
    assert rig.app.safety.state == LifeState.STOPPING
    assert rig.app.safety.fault & FAULT_RIDER_LOST
    assert rig.app.safety.torque_allowed
    rig.rider_on = True
    rig.run(20)
    assert rig.app.safety.state == LifeState.RUNNING


def test_stop_request_is_orderly() -> None:
    rig = running_rig()
    rig.app.request_stop()
    rig.cycle()
    assert rig.app.safety.state == LifeState.SAFE and rig.app.safety.cause == 0
    assert rig.app.loop.stopping


@pytest.mark.slow
def test_cycle_allocates_nothing_of_ours() -> None:
    rig = running_rig()
    rig.run(200)
    tracemalloc.start()
    before = tracemalloc.take_snapshot()
    rig.run(3000)
    after = tracemalloc.take_snapshot()
    tracemalloc.stop()
    grown = [
        s for s in after.compare_to(before, "filename")
        if "/firmware_py/" in s.traceback[0].filename and s.size_diff > 0
    ]
    assert sum(s.size_diff for s in grown) < 4096, [str(s) for s in grown]


def test_receive_exception_is_counted_and_the_loop_goes_on() -> None:
    app: ControllerApp

    class FlakyBus:
        def __init__(self) -> None:
            self.calls = 0

        def send(self, msg: can.Message) -> None:
            pass

        def recv(self, timeout: float) -> can.Message | None:
            self.calls += 1
            if self.calls >= 400:
                app.request_stop()
            if self.calls % 2:
                raise can.CanOperationError("datagram of 7 bytes for DLC 8")
            return None

    bus = FlakyBus()
    app = ControllerApp(bus, AppConfig())  # type: ignore[arg-type]
    assert app.run() == 0  # ended by the stop request, not by the exceptions
    assert app.rx_errors == 200
    assert app.stats()["rx_errors"] == 200


def test_a_controller_exception_is_said_on_the_bus_and_in_the_log(
        caplog: pytest.LogCaptureFixture) -> None:
    rig = running_rig()
    app = rig.app

    def broken(mono_s: float, cycle: int) -> None:
        raise ZeroDivisionError("a bug")

    app.loop._on_cycle = broken
    app.loop._recv = lambda timeout: None
    assert app.run() == 3
    assert app.safety.state == LifeState.FAULT and app.safety.cause & FAULT_INTERNAL
    values = status_values([(m.arbitration_id, bytes(m.data)) for m in rig.from_ctrl])
    assert values.STATE == LifeState.FAULT and values.FAULT_CODE & FAULT_INTERNAL
    assert "controller failed" in caplog.text


@pytest.mark.slow
def test_predicted_cycles_allocate_nothing_of_ours() -> None:
    rig = running_rig()

    def run_with_gaps(n: int) -> None:
        for k in range(n):
            rig.imu_on = k % 60 >= 30  # 60 ms IMU gaps (ride-through, predicted cycles)
            rig.enc_on = k % 45 >= 10  # 20 ms encoder gaps, overlapping sometimes
            rig.cycle()

    run_with_gaps(300)
    predicted = rig.app.predicted_cycles
    tracemalloc.start()
    before = tracemalloc.take_snapshot()
    run_with_gaps(3000)
    after = tracemalloc.take_snapshot()
    tracemalloc.stop()
    assert rig.app.safety.state == LifeState.RUNNING
    assert rig.app.predicted_cycles - predicted > 1500  # the prediction paths ran
    grown = [
        s for s in after.compare_to(before, "filename")
        if "/firmware_py/" in s.traceback[0].filename and s.size_diff > 0
    ]
    assert sum(s.size_diff for s in grown) < 4096, [str(s) for s in grown]


def test_stats_and_trace_are_flushed_while_running(tmp_path: Path) -> None:
    stats_path, trace_path = tmp_path / "stats.json", tmp_path / "trace.csv"
    rig = Rig()
    app = ControllerApp(rig.app.bus, AppConfig(stats_path=stats_path, trace_path=trace_path,
                                              flush_interval_s=0.01))
    rig.app = app
    flusher = Flusher(app, stats_path, trace_path, 0.01)
    flusher.start()
    rig.run(300)  # the cycles run here, in this thread; the flusher writes meanwhile
    flusher.flush()
    rows = trace_path.read_text().splitlines()
    assert rows[0].split(",") == list(TRACE_COLUMNS) and len(rows) == 1 + 300
    assert json.loads(stats_path.read_text())["state"] == "RUNNING"  # written mid-run
    rig.run(50)
    flusher.stop()
    assert len(trace_path.read_text().splitlines()) == 1 + 350
    assert flusher.flushes >= 2


WARM_FLUSH_PROBE = """
import sys, tempfile
from pathlib import Path
sys.path.insert(0, {tests!r})
from test_controller_app import Rig
from firmware_py.flush import Flusher
rig = Rig()
d = Path(tempfile.mkdtemp())
flusher = Flusher(rig.app, d / "stats.json", d / "trace.csv", 1.0)
flusher.start()
flusher._stop.set()  # no periodic flush: this probe calls it
rig.run(300)
before = set(sys.modules)
flusher.flush()
print(",".join(sorted(set(sys.modules) - before)))
"""


def test_the_first_flush_in_the_loop_imports_nothing() -> None:
    """The warm-up: a flush while the real-time loop runs holds the GIL; the first one used
    to import numpy.ma (np.percentile) and compile patterns, 10-45 ms with the GIL held, the
    longest cycle gap before the fault in every real-time run (9-26 ms on an idle host, 1 s
    in). Flusher.start() runs every path of a flush first. A fresh interpreter, so that other
    tests' imports do not hide one."""
    import subprocess
    import sys

    tests = str(Path(__file__).resolve().parent)
    out = subprocess.run([sys.executable, "-c", WARM_FLUSH_PROBE.format(tests=tests)],
                         capture_output=True, text=True, check=True, timeout=120)
    assert out.stdout.strip() == "", f"imported in the loop's first flush: {out.stdout}"


def test_the_flush_thread_holds_the_gil_briefly_while_the_controller_runs(
        tmp_path: Path) -> None:
    """While the flush thread runs, the interpreter's switch interval is GIL_SWITCH_INTERVAL_S
    (0.5 ms, not CPython's 5 ms: how long the cycle can wait for the GIL while a flush
    formats rows), and it is given back when the controller returns."""
    import sys

    from firmware_py.flush import GIL_SWITCH_INTERVAL_S

    rig = Rig()
    app = ControllerApp(rig.app.bus, AppConfig(stats_path=tmp_path / "stats.json",
                                              trace_path=tmp_path / "trace.csv"))
    seen: list[float] = []
    app.loop.run = lambda: seen.append(sys.getswitchinterval())  # type: ignore[method-assign]
    default = sys.getswitchinterval()
    assert default > GIL_SWITCH_INTERVAL_S
    app.run()
    assert seen == [GIL_SWITCH_INTERVAL_S]
    assert sys.getswitchinterval() == default

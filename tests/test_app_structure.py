"""The controller app's structure: read / update / write apart, a FrameIO instead of a bus, the
named trace columns, and the lockstep sync timeout's default."""

from __future__ import annotations

import can
import numpy as np

from etwrv_can.frameio import FrameIO
from etwrv_can.ids import CTRL_STATUS_ID
from firmware_py import app_config
from firmware_py.__main__ import build_parser
from firmware_py.app import ControllerApp
from firmware_py.app_config import TRACE_COLUMNS, AppConfig, fill_trace_row
from firmware_py.hw import ControllerHardware
from firmware_py.loop import TRIGGER_SYNC, FixedStepLoop


class ListIO:
    """A FrameIO that is no python-can bus: two lists."""

    def __init__(self) -> None:
        self.sent: list[can.Message] = []
        self.inbox: list[can.Message] = []

    def send(self, msg: can.Message) -> None:
        self.sent.append(msg)

    def recv(self, timeout: float) -> can.Message | None:
        return self.inbox.pop(0) if self.inbox else None


def test_a_fake_with_send_and_recv_is_a_frameio() -> None:
    io = ListIO()
    frame_io: FrameIO = io  # mypy checks this line (no type: ignore needed)
    app = ControllerApp(frame_io, AppConfig())
    assert isinstance(app.hw, ControllerHardware) and app.hw.io is io
    app.send_status(7)
    assert [m.arbitration_id for m in io.sent] == [CTRL_STATUS_ID]


def test_trace_column_indices_name_the_columns() -> None:
    indices = {name: getattr(app_config, name) for name in dir(app_config)
               if name.startswith("COL_")}
    assert sorted(indices.values()) == list(range(len(TRACE_COLUMNS)))
    for name, i in indices.items():
        assert name.removeprefix("COL_").lower() == TRACE_COLUMNS[i], name


def test_trace_row_filler_puts_each_value_in_its_column() -> None:
    row = np.zeros(len(TRACE_COLUMNS))
    values = dict(mono_s=1.5, cycle=7, state=2, pitch_rad=0.1, speed_m_s=0.2, yaw_rad=0.3,
                  fault=4, torque_left_nm=5.0, torque_right_nm=-6.0, latency_s=7e-4,
                  imu_age_s=1.2e-3)
    fill_trace_row(row, **values)  # type: ignore[arg-type]
    assert dict(zip(TRACE_COLUMNS, row.tolist(), strict=True)) == {
        "mono_s": 1.5, "cycle": 7, "state": 2, "est_pitch_rad": 0.1, "est_speed_m_s": 0.2,
        "est_yaw_rad": 0.3, "fault": 4, "torque_left_nm": 5.0, "torque_right_nm": -6.0,
        "latency_s": 7e-4, "imu_age_s": 1.2e-3}


def test_the_hardware_side_reads_ages_and_the_update_side_writes_nothing_itself() -> None:
    """read() takes the sample flags and ages; update() sends no frame (write() does)."""
    io = ListIO()
    app = ControllerApp(io, AppConfig())
    hw = app.hw
    hw.read(0.25, 3, lost=False)
    assert not (hw.imu_new or hw.left_new or hw.right_new)
    assert hw.imu_age_s == 0.25 and hw.enc_age_s == 0.25
    hw.read(0.5, 4, lost=True)
    assert hw.imu_age_s == hw.enc_age_s == float("inf")
    io.sent.clear()
    assert app.update(0.5, 0.002, 4) is False  # INIT -> ARMING: no torque pair
    assert io.sent == []


def test_lockstep_sync_timeout_default_outlasts_a_stalled_host() -> None:
    """The sync trigger's wall-clock timeout only means "the emulator is gone": its default is
    long (5 s; 0.5 s latched SAFE on a loaded 2-core host), the CLI reads it from AppConfig and
    says so in its help."""
    cfg = AppConfig(trigger=TRIGGER_SYNC)
    assert cfg.sync_timeout_s == 5.0
    parser = build_parser()
    assert parser.parse_args([]).sync_timeout_s == AppConfig().sync_timeout_s
    action = next(a for a in parser._actions if "--sync-timeout-s" in a.option_strings)
    assert action.help is not None and "lockstep" in action.help
    assert action.default == 5.0
    app = ControllerApp(ListIO(), cfg)
    assert app.loop.sync_timeout_s == 5.0


def _sync_loop(request_at_s: float | None) -> tuple[FixedStepLoop, list[float]]:
    """A sync-trigger loop on its own clock (each wait runs out, nothing arrives after the first
    sample); ``request_at_s``: when recv asks for a cycle as ControllerApp.request_stop does
    from SIGTERM (None: never). Two cycles, then it stops."""
    clock_s = [0.0]
    cycles: list[float] = []
    ready = [True]  # the first sample is complete: its cycle runs, then nothing more arrives

    def recv(timeout: float) -> can.Message | None:
        clock_s[0] += timeout  # the loop's clock (not wall time)
        if request_at_s is not None and clock_s[0] >= request_at_s and len(cycles) == 1:
            loop.request_cycle()
        return None

    def on_cycle(now_s: float, cycle: int) -> None:
        cycles.append(now_s)
        ready[0] = False
        if cycle == 1:
            loop.request_stop()

    loop = FixedStepLoop(recv=recv, on_frame=lambda msg, t: None, on_cycle=on_cycle,
                         period_s=0.002, trigger=TRIGGER_SYNC, sample_ready=lambda: ready[0],
                         clock=lambda: clock_s[0], sync_timeout_s=5.0, freeze_gc=False)
    loop.run()
    return loop, cycles


def test_a_stop_in_lockstep_does_not_wait_for_the_sync_timeout() -> None:
    """request_cycle() (an orderly stop under the sync trigger) runs the next cycle within
    wait_interval_s of the loop's clock, not after sync_timeout_s, and is no sync timeout."""
    loop, cycles = _sync_loop(1.0)
    assert len(cycles) == 2
    assert 1.0 <= cycles[1] <= 1.0 + loop.wait_interval_s + 1e-9
    assert loop.stats.sync_timeouts == 0


def test_the_sync_timeout_still_fires_without_a_request() -> None:
    loop, cycles = _sync_loop(None)
    assert len(cycles) == 2 and abs(cycles[1] - cycles[0] - 5.0) < 1e-6
    assert loop.stats.sync_timeouts == 1


def test_selectors_are_strenums_of_their_owners() -> None:
    from firmware_py.control.config import CONTROLLERS, Controller
    from firmware_py.fixed.select import BACKENDS, Backend
    from firmware_py.loop import TRIGGERS, Trigger

    cfg = AppConfig(trigger="sync", controller="lqr", backend="fixed")  # type: ignore[arg-type]
    assert cfg.trigger is Trigger.SYNC and cfg.controller is Controller.LQR
    assert cfg.backend is Backend.FIXED
    assert CONTROLLERS == ("fwnn", "fbfn", "lqr") and BACKENDS == ("float", "fixed")
    assert TRIGGERS == ("timer", "sync")
    args = build_parser().parse_args(["--controller", "fbfn"])
    assert AppConfig(controller=args.controller).controller is Controller.FBFN
    for name, bad in (("controller", "pid"), ("backend", "double"), ("trigger", "irq")):
        try:
            AppConfig(**{name: bad})  # type: ignore[arg-type]
        except ValueError as exc:
            assert name in str(exc) and bad in str(exc)
        else:
            raise AssertionError(f"{name}={bad!r} accepted")


def test_control_config_owns_the_limits() -> None:
    import dataclasses
    import math

    import pytest

    from firmware_py.control.config import ControlConfig
    from firmware_py.safety import SafetyConfig

    control = ControlConfig(torque_limit_nm=30.0, fall_limit_rad=math.radians(20.0))
    app = ControllerApp(ListIO(), AppConfig(control=control))
    assert app.torque_limit_nm == 30.0
    assert app.safety.fall_limit_rad == control.fall_limit_rad
    # SafetyConfig has no limit of its own to disagree with.
    fields = {f.name for f in dataclasses.fields(SafetyConfig)}
    assert not fields & {"torque_limit_nm", "fall_limit_rad"}
    with pytest.raises(TypeError):
        SafetyConfig(torque_limit_nm=20.0)  # type: ignore[call-arg]

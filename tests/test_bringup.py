"""Bring-up that survives a retry: while one axis needs a second closed-loop request, the axis
already in closed loop is fed (OdriveClient keep-alive), so no drive watchdog expires because of
the controller. One test per case of issue 17; each reaches RUNNING or FAULTs naming the cause.

The rig is tests/test_controller_app.py's: the real ControllerApp cycle by cycle against two
OdriveAxisEmulator nodes (watchdog 0.1 s, checked in every state as 0.5.6 does).
"""

from __future__ import annotations

from collections.abc import Callable

import can
from test_controller_app import Rig

from etwrv_can.odrive import AxisError, AxisState, Cmd
from firmware_py.odrive_client import ClientState
from firmware_py.safety import LifeState
from firmware_py.signals import FAULT_DRIVE_ERROR

WATCHDOG = AxisError.WATCHDOG_TIMER_EXPIRED
MAX_CYCLES = 2500  # 5 s, the arming timeout


def _frame(node: int, cmd: int, data: bytes = b"") -> can.Message:
    return can.Message(arbitration_id=node << 5 | cmd, data=data, is_extended_id=False)


def _run(rig: Rig, hook: Callable[[Rig], None] | None = None) -> list[tuple[int, int]]:
    """Cycle until RUNNING or latched; return every (cycle, node) where a watchdog bit rose."""
    rises: list[tuple[int, int]] = []
    before = [a.axis_error & WATCHDOG for a in rig.axes]
    for _ in range(MAX_CYCLES):
        if hook is not None:
            hook(rig)
        rig.cycle()
        for i, axis in enumerate(rig.axes):
            now = axis.axis_error & WATCHDOG
            if now and not before[i]:
                rises.append((rig.k, i))
            before[i] = now
        if rig.app.safety.state != LifeState.ARMING and rig.k > 1:
            break
    return rises


def _assert_running(rig: Rig, rises: list[tuple[int, int]]) -> None:
    assert rises == []  # no watchdog fired on either axis
    assert rig.app.safety.state == LifeState.RUNNING, LifeState(rig.app.safety.state).name
    assert all(a.state == AxisState.CLOSED_LOOP_CONTROL and a.axis_error == 0 for a in rig.axes)
    rig.run(100)  # and it keeps running on the control law's torques
    assert rig.app.safety.state == LifeState.RUNNING


def test_power_on_error_on_one_axis() -> None:
    rig = Rig()
    rig.axes[1].axis_error = AxisError.ENCODER_FAILED  # reported by its first heartbeat
    rises = _run(rig)
    _assert_running(rig, rises)
    assert rig.app.right.attempts == 0 and rig.app.left.keepalives > 0


def test_power_on_watchdog_error_of_an_unattended_drive() -> None:
    rig = Rig()
    right = rig.axes[1]  # powered 0.3 s before the controller: its watchdog fired in IDLE
    right._last_feed_s = -0.3
    right.poll(0.0)
    assert rig.axes[1].axis_error == WATCHDOG
    rises = _run(rig)
    assert rig.app.safety.state == LifeState.RUNNING and rises == []


def test_estop_latched_on_one_axis() -> None:
    rig = Rig()
    rig.axes[1].on_frame(_frame(1, Cmd.ESTOP), 0.0)
    assert rig.axes[1].axis_error == AxisError.ESTOP_REQUESTED
    _assert_running(rig, _run(rig))


def test_refused_first_request() -> None:
    rig = Rig()
    right = rig.axes[1]
    right.calibrated = False  # the first closed-loop request is refused with INVALID_STATE

    def finish_calibration(r: Rig) -> None:
        if right.axis_error & AxisError.INVALID_STATE:
            right.calibrated = True

    rises = _run(rig, finish_calibration)
    _assert_running(rig, rises)
    assert rig.app.right.attempts >= 1  # it did need the retry


def test_drive_reboots_during_bring_up() -> None:
    rig = Rig()
    rebooted: list[int] = []

    def reboot_once(r: Rig) -> None:
        if not rebooted and r.app.right.state == ClientState.CONFIRMING and r.k > 5:
            r.axes[1].on_frame(_frame(1, Cmd.REBOOT), r.k * 0.002)
            rebooted.append(r.k)

    rises = _run(rig, reboot_once)
    assert rebooted and rig.axes[1].reboots == 1
    _assert_running(rig, rises)


def test_partner_reboots_after_closed_loop_faults_naming_the_drive() -> None:
    """An axis that was already confirmed and then reboots is a drive gone: FAULT, drive error
    named, and still no watchdog caused by the controller on the other axis."""
    rig = Rig()
    rig.axes[1].calibrated = False  # keeps the right axis in bring-up for a while

    def reboot_left(r: Rig) -> None:
        if r.app.left.state == ClientState.RUNNING and not r.axes[0].reboots:
            r.axes[0].on_frame(_frame(0, Cmd.REBOOT), r.k * 0.002)

    rises = _run(rig, reboot_left)
    assert rig.app.safety.state == LifeState.FAULT
    assert rig.app.safety.fault & FAULT_DRIVE_ERROR
    assert [node for _, node in rises] == []


def test_without_keepalive_the_waiting_axis_trips_its_watchdog() -> None:
    """The check above can fail: with the keep-alive off, the race of issue 17 comes back."""
    rig = Rig()
    rig.app.left.config.keepalive_period_s = 1e9
    rig.app.right.config.keepalive_period_s = 1e9
    right = rig.axes[1]
    right.calibrated = False  # as test_refused_first_request

    def finish_calibration(r: Rig) -> None:
        if right.axis_error & AxisError.INVALID_STATE:
            right.calibrated = True

    rises = _run(rig, finish_calibration)
    assert rises and rises[0][1] == 0  # the left axis, in closed loop, was starved
    assert rig.app.safety.state == LifeState.FAULT

"""OdriveClient against the emulated drive over python-can buses: bring-up, torque, faults."""

from __future__ import annotations

import math
import tracemalloc
from collections.abc import Iterator

import can
import pytest
from odrive_rig import CODEC, INTERFACES, Rig

from etwrv_can.odrive import AxisError, AxisState, ControlMode, InputMode
from firmware_py.odrive_client import ClientState, OdriveClient, OdriveClientConfig
from firmware_py.signals import FAULT_DRIVE_ERROR, FAULT_HEARTBEAT_LOST, Measurements


@pytest.fixture(params=INTERFACES)
def rig(request: pytest.FixtureRequest) -> Iterator[Rig]:
    r = Rig(str(request.param))
    yield r
    r.close()


def test_bring_up_sequence(rig: Rig) -> None:
    rig.bring_up()
    assert rig.client.state == ClientState.RUNNING and rig.client.fault_bits == 0
    assert rig.emu.state == AxisState.CLOSED_LOOP_CONTROL
    assert (rig.emu.control_mode, rig.emu.input_mode) == (ControlMode.TORQUE_CONTROL,
                                                          InputMode.PASSTHROUGH)
    assert rig.drives[0].current_limit_a == pytest.approx(62.5)
    assert rig.drives[0].vel_limit_turns_s == pytest.approx(400.0)
    # Mode and limits went out before the closed-loop request, torque 0 before it too.
    cmds = [m.arbitration_id & 0x1F for m in rig.drive_rx]
    i_state = cmds.index(0x07)
    assert 0x0B in cmds[:i_state] and 0x0F in cmds[:i_state] and 0x0E in cmds[:i_state]


def test_waits_for_heartbeat() -> None:
    r = Rig()
    try:
        r.run(0.5, drive=False)
        assert r.client.state == ClientState.WAIT_HEARTBEAT
        assert not r.drive_rx  # nothing sent to a drive that is not there
        assert r.client.fault_bits == 0
    finally:
        r.close()


@pytest.mark.parametrize("direction", [1, -1])
def test_torque_and_encoder_units(direction: int) -> None:
    r = Rig(directions=(direction,), gear_ratio=2.0)
    try:
        r.bring_up()
        r.wheel_rel_angle_rad[0] = 0.7
        r.run(0.05, torque_nm=10.0)
        assert r.client.motor_torque_cmd_nm == pytest.approx(10.0 / (2.0 * direction))
        assert r.emu.input_torque_nm == pytest.approx(5.0 * direction)
        assert r.torques[0] == pytest.approx(10.0, rel=1e-3)  # back to wheel torque
        assert r.meas.left_rel_angle_rad == pytest.approx(0.7, abs=2 * math.pi / 8192)
        assert r.client.encoder_seq > 10
    finally:
        r.close()


def test_torque_saturated_and_nan_safe(rig: Rig) -> None:
    rig.bring_up()
    assert rig.client.set_torque(1e9) == pytest.approx(50.0)
    assert rig.client.set_torque(-math.inf) == pytest.approx(-50.0)
    assert rig.client.set_torque(math.nan) == 0.0
    rig.pump_drive()
    assert rig.emu.input_torque_nm == 0.0


def test_watchdog_expiry_reported(rig: Rig) -> None:
    rig.bring_up()
    rig.run(0.15, torque_nm=None, host=False)  # host silent: nothing feeds the watchdog
    assert rig.emu.state == AxisState.IDLE
    assert rig.emu.axis_error & AxisError.WATCHDOG_TIMER_EXPIRED
    rig.run(0.2)
    assert rig.client.fault_bits & FAULT_DRIVE_ERROR
    assert not rig.client.running
    assert rig.client.axis_error & AxisError.WATCHDOG_TIMER_EXPIRED
    assert rig.client.set_torque(5.0) == 0.0  # nothing more is commanded


def test_heartbeat_lost(rig: Rig) -> None:
    rig.bring_up()
    rig.run(0.5, drive=False)
    assert rig.client.fault_bits & FAULT_HEARTBEAT_LOST
    assert not rig.client.running


def test_estop_then_restart(rig: Rig) -> None:
    rig.bring_up()
    rig.client.estop()
    rig.run(0.25)
    assert rig.emu.state == AxisState.IDLE
    assert rig.client.axis_error & AxisError.ESTOP_REQUESTED
    assert rig.client.fault_bits & FAULT_DRIVE_ERROR
    rig.client.restart(rig.t)  # clears the drive's errors and brings it up again
    rig.bring_up()
    assert rig.emu.axis_error == 0 and rig.emu.state == AxisState.CLOSED_LOOP_CONTROL


def test_refused_closed_loop_retries_then_fails() -> None:
    r = Rig(calibrated=False)
    try:
        r.run(4.0)
        assert r.client.state == ClientState.FAILED
        assert r.client.fault_bits & FAULT_DRIVE_ERROR
        assert r.client.axis_error & AxisError.INVALID_STATE
        assert r.client.attempts == r.client.config.retries + 1
        assert r.emu.state == AxisState.IDLE
    finally:
        r.close()


def test_shutdown_torque_zero_then_idle(rig: Rig) -> None:
    rig.bring_up()
    rig.run(0.02, torque_nm=3.0)
    rig.drive_rx.clear()
    rig.client.shutdown(rig.t)
    rig.run(0.3, torque_nm=None)
    first = rig.drive_rx[:2]
    assert [m.arbitration_id & 0x1F for m in first] == [0x0E, 0x07]
    assert CODEC.odrive("Set_Input_Torque", 0).decode(first[0].data)
    assert rig.client.state == ClientState.STOPPED
    # Nobody feeds an IDLE drive after an orderly stop: 0.5.6 checks the watchdog in every state,
    # so WATCHDOG_TIMER_EXPIRED is the only error it may show (and it is IDLE).
    assert rig.emu.state == AxisState.IDLE
    assert rig.emu.axis_error & ~AxisError.WATCHDOG_TIMER_EXPIRED == 0


def test_error_details_requested_by_rtr(rig: Rig) -> None:
    rig.bring_up()
    rig.emu.motor_error = 0x1000  # CURRENT_LIMIT_VIOLATION, as a fault would set it
    rig.emu.encoder_error = 0x4
    rig.emu.controller_error = 0x1
    rig.run(0.25)
    assert rig.client.fault_bits & FAULT_DRIVE_ERROR  # heartbeat flags show the errors
    assert (rig.client.motor_error, rig.client.encoder_error,
            rig.client.controller_error) == (0x1000, 0x4, 0x1)


def test_two_axes_mirrored() -> None:
    r = Rig(directions=(1, -1))
    try:
        r.bring_up()
        r.wheel_rel_angle_rad[:] = [0.3, -0.2]
        r.run(0.05, torque_nm=4.0)
        assert r.emus[0].input_torque_nm == pytest.approx(4.0)
        assert r.emus[1].input_torque_nm == pytest.approx(-4.0)
        assert r.torques == pytest.approx([4.0, 4.0], rel=1e-3)
        assert r.meas.left_rel_angle_rad == pytest.approx(0.3, abs=1e-3)
        assert r.meas.right_rel_angle_rad == pytest.approx(-0.2, abs=1e-3)
    finally:
        r.close()


def test_foreign_error_remote_and_bad_frames_are_safe() -> None:
    meas = Measurements()
    sent: list[can.Message] = []
    c = OdriveClient(CODEC, OdriveClientConfig(node_id=0, side="left"), meas, sent.append)
    assert not c.on_frame(can.Message(is_error_frame=True), 0.0)
    assert not c.on_frame(can.Message(arbitration_id=0x21, data=bytes(8), is_extended_id=False), 0)
    assert not c.on_frame(can.Message(arbitration_id=0x01, data=bytes(8), is_extended_id=True), 0)
    assert not c.on_frame(can.Message(arbitration_id=0x09, is_remote_frame=True,
                                      is_extended_id=False), 0.0)
    assert not c.on_frame(can.Message(arbitration_id=0x1F, data=bytes(8), is_extended_id=False), 0)
    assert c.on_frame(can.Message(arbitration_id=0x01, data=bytes(3), is_extended_id=False), 0.0)
    assert c.rx_bad_dlc == 1 and c.heartbeats == 0
    nan_est = b"\x00\x00\xc0\x7f" + b"\x00\x00\x80\x3f"
    meas.left_rel_angle_rad = 0.25
    assert c.on_frame(can.Message(arbitration_id=0x09, data=nan_est, is_extended_id=False), 0.0)
    assert c.rx_nonfinite == 1 and meas.left_rel_angle_rad == 0.25 and c.encoder_seq == 0
    assert not sent


def test_send_errors_counted_not_raised() -> None:
    def failing_send(msg: can.Message) -> None:
        raise can.CanOperationError("tx buffer full")

    c = OdriveClient(CODEC, OdriveClientConfig(node_id=0, side="left"), Measurements(),
                     failing_send)
    c.estop()
    c.shutdown(0.0)
    assert c.tx_errors == 3


def test_config_validation() -> None:
    with pytest.raises(ValueError):
        OdriveClientConfig(node_id=0, side="middle")
    with pytest.raises(ValueError):
        OdriveClientConfig(node_id=0, side="left", direction=2)
    with pytest.raises(ValueError):
        OdriveClientConfig(node_id=0, side="left", gear_ratio=math.nan)
    with pytest.raises(ValueError):
        OdriveClient(CODEC, OdriveClientConfig(node_id=11, side="left"), Measurements(),
                     lambda m: None)


def test_running_cycle_allocates_nothing_of_ours() -> None:
    r = Rig()
    try:
        r.bring_up()
        r.run(0.2, torque_nm=1.0)
        c = r.client
        enc = r.host_rx[-1] if r.host_rx[-1].arbitration_id == 0x09 else None
        assert enc is not None
        sink: list[can.Message] = []
        c._send_fn = sink.append  # collect instead of the bus
        tracemalloc.start()
        snap0 = tracemalloc.take_snapshot()
        for i in range(3000):
            c.on_frame(enc, r.t + i * 0.002)
            c.poll(r.t)
            c.set_torque(0.001 * i)
            sink.clear()
        snap1 = tracemalloc.take_snapshot()
        tracemalloc.stop()
        grown = sum(s.size_diff for s in snap1.compare_to(snap0, "filename")
                    if ("odrive_client" in str(s.traceback) or "codec" in str(s.traceback))
                    and s.size_diff > 0)
        assert grown < 1024
    finally:
        r.close()

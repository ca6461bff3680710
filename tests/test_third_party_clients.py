"""Third-party ODrive clients from PyPI against the emulated axis (issue 17).

* ``odrive-can`` (roxautomation, 2.1.0): takes a python-can bus object; it ships the official
  0.5.6 DBC next to its default 0.6.10 one, and the 0.5.6 file is selected through its module
  global ``odrive_can.odrive.dbc`` (the package's own ``get_dbc(name)``).
* ``pyodrivecan`` (0.1.3): opens ``can.interface.Bus(canBusID, bustype=canBusType)`` itself, so a
  ``virtual`` channel works. Its constructor would run ``candump`` and ``sudo ip link`` (a
  Raspberry Pi set-up) unless ``ODriveCAN.can_setup_done`` is already True; the test sets it.
  It is written for firmware 0.6: Set_Axis_State goes out with DLC 1, Clear_Errors with DLC 1
  (the 0.6 "identify" byte), Set_Input_Torque with DLC 4, and Reboot with an "action" byte;
  0.5.6 reads the zero-filled buffer and acts on all of them, and so does the emulator.

Each client brings the axis (an OdriveAxisEmulator on a virtual bus, run by tests/odrive_rig.py's
ThreadedAxis in real time) to closed loop, sends torque, reads estimates, lets the watchdog
trip, sends Estop and clears it. Only relations are asserted (state reached, sign of the
velocity, error bits), never how long anything took.
"""

from __future__ import annotations

import asyncio
import json
import time
import uuid
from collections.abc import Callable
from pathlib import Path

import can
import pytest
from odrive_rig import ThreadedAxis

from etwrv.runners.busconfig import embedded_bus_config
from etwrv_can.odrive import AxisError, AxisState, Cmd

odrive_can = pytest.importorskip("odrive_can")
pyodrivecan = pytest.importorskip("pyodrivecan")


def _channel() -> str:
    return f"third-party-{uuid.uuid4().hex}"


# The same session on python-can's in-process bus and on the embedded bus of `etwrv run`
# (udp_multicast, a group and port of the test's own).
INTERFACES = ("virtual", "udp_multicast")


def _bus_config(interface: str) -> dict[str, object]:
    if interface == "virtual":
        return {"interface": "virtual", "channel": _channel()}
    return embedded_bus_config()


def _wait(axis: ThreadedAxis, cond: Callable[[], bool], timeout_s: float = 5.0) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        with axis.lock:
            if cond():
                return True
        time.sleep(0.01)
    return False


# ---------------------------------------------------------------------- odrive-can
@pytest.mark.parametrize("interface", INTERFACES)
def test_odrive_can_full_cycle(interface: str) -> None:
    import odrive_can.odrive as od

    od.dbc = od.get_dbc("odrive-cansimple-0.5.6")  # the package's own copy of the 0.5.6 DBC
    config = _bus_config(interface)
    # Estimates on request only (encoder_rate_ms = 0): odrive-can matches an answer by its ID
    # alone, so a cyclic estimate that lands in its one-slot answer queue would be taken as the
    # answer of the next request (a race of the library, seen as KeyError 'Iq_Setpoint').
    bus = can.Bus(**config)  # type: ignore[arg-type]
    with ThreadedAxis(bus, encoder_period_s=0.0) as axis:
        asyncio.run(_odrive_can_session(od, can.Bus(**config), axis))  # type: ignore[arg-type]


async def _feed(drv: object, torque_nm: float, seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        drv.set_input_torque(torque_nm)  # type: ignore[attr-defined]
        await asyncio.sleep(0.01)


async def _odrive_can_session(od: object, bus: can.BusABC, axis: ThreadedAxis) -> None:
    drv = od.ODriveCAN(axis_id=0, can_bus=bus)  # type: ignore[attr-defined]
    await drv.start()  # waits for the first heartbeat
    emu = axis.emu
    drv.clear_errors()  # a drive nobody fed may show WATCHDOG_TIMER_EXPIRED at power-on
    drv.set_controller_mode("TORQUE_CONTROL", "PASSTHROUGH")
    drv.set_input_torque(0.0)
    await drv.set_axis_state("CLOSED_LOOP_CONTROL")  # returns when a heartbeat shows it
    assert drv.axis_state == "CLOSED_LOOP_CONTROL"
    await _feed(drv, 0.4, 0.3)
    with axis.lock:
        assert emu.state == AxisState.CLOSED_LOOP_CONTROL
        assert emu.input_torque_nm == pytest.approx(0.4)
    est = await drv.get_encoder_estimates()
    assert est["Vel_Estimate"] > 0.0 and est["Pos_Estimate"] > 0.0  # the wheel turns forward
    iq = await drv.get_iq()
    assert iq["Iq_Setpoint"] == pytest.approx(0.4 / 0.8, rel=1e-3)  # torque / Kt
    # Every getter of the 0.5.6 DBC answers.
    count = await drv.get_encoder_count()
    with axis.lock:
        assert count["Shadow_Count"] == pytest.approx(axis.drive.count, abs=500)
    assert (await drv.get_sensorless_estimates())["Sensorless_Vel_Estimate"] == 0.0
    # (error words come back through the DBC's value tables: 0 is "NONE")
    assert (await drv.get_sensorless_error())["Sensorless_Error"] == "NONE"
    assert (await drv.get_bus_voltage_current())["Bus_Voltage"] == 48.0
    assert (await drv.get_adc_voltage())["ADC_Voltage"] == 0.0
    assert (await drv.get_controller_error())["Controller_Error"] == "NONE"
    assert (await drv.get_motor_error())["Motor_Error"] == "NONE"
    assert (await drv.get_encoder_error())["Encoder_Error"] == "NONE"
    # Watchdog: stop sending; the drive drops to IDLE with WATCHDOG_TIMER_EXPIRED.
    assert _wait(axis, lambda: emu.axis_error & AxisError.WATCHDOG_TIMER_EXPIRED != 0)
    await drv.wait_for_heartbeat()
    await drv.wait_for_heartbeat()
    assert drv.axis_state == "IDLE"
    with pytest.raises(od.DriveError, match="WATCHDOG_TIMER_EXPIRED"):  # type: ignore[attr-defined]
        drv.check_errors()
    # Back to closed loop, then Estop (not in the 0.5.6 DBC: a zero-length frame 0x02).
    drv.clear_errors()
    await drv.set_axis_state("CLOSED_LOOP_CONTROL")
    bus.send(can.Message(arbitration_id=0 << 5 | Cmd.ESTOP, data=b"", is_extended_id=False))
    assert _wait(axis, lambda: emu.axis_error & AxisError.ESTOP_REQUESTED != 0)
    await drv.wait_for_heartbeat()
    await drv.wait_for_heartbeat()
    assert drv.axis_state == "IDLE"
    drv.clear_errors()
    assert _wait(axis, lambda: emu.axis_error == 0)
    await drv.wait_for_heartbeat()
    drv.check_errors()  # raises if the heartbeat still shows an error
    drv.stop()


# ---------------------------------------------------------------------- pyodrivecan
@pytest.mark.parametrize("interface", INTERFACES)
def test_pyodrivecan_full_cycle(interface: str, tmp_path: Path,
                                monkeypatch: pytest.MonkeyPatch) -> None:
    config = _bus_config(interface)
    if "port" in config:  # pyodrivecan cannot pass a port: python-can's CAN_CONFIG can
        monkeypatch.setenv("CAN_CONFIG", json.dumps({"port": config["port"]}))
    pyodrivecan.ODriveCAN.can_setup_done = True  # skip its Raspberry Pi `sudo ip link` set-up
    axis = ThreadedAxis(can.Bus(**config))  # type: ignore[arg-type]
    with axis:
        emu = axis.emu
        od = pyodrivecan.ODriveCAN(nodeID=0, canBusID=config["channel"], canBusType=interface,
                                   database=str(tmp_path / "odrive_data.db"))
        od.clear_errors()  # DLC 1 (0.6's identify byte): 0.5.6 clears all the same
        od.set_controller_mode("torque_control")
        od.setAxisState("closed_loop_control")  # DLC 1; blocks until a heartbeat answers
        assert _wait(axis, lambda: emu.state == AxisState.CLOSED_LOOP_CONTROL)
        dlcs = {m.arbitration_id & 0x1F: len(m.data) for m in axis.received}
        assert dlcs[Cmd.SET_AXIS_STATE] == 1 and dlcs[Cmd.CLEAR_ERRORS] == 1
        # Torque with DLC 4, fed every 10 ms while its receive loop reads the estimates.
        end = time.monotonic() + 0.3
        while time.monotonic() < end:
            od.set_torque(0.4)
            while (msg := od.canBus.recv(timeout=0.0)) is not None:
                od.process_can_message(msg)
            time.sleep(0.01)
        with axis.lock:
            assert emu.state == AxisState.CLOSED_LOOP_CONTROL
            assert emu.input_torque_nm == pytest.approx(0.4)
            assert emu.rx_short > 0
        assert od.velocity is not None and od.velocity > 0.0 and od.position > 0.0
        # Watchdog: nothing sent for longer than the timeout.
        assert _wait(axis, lambda: emu.axis_error & AxisError.WATCHDOG_TIMER_EXPIRED != 0)
        od.flush_can_buffer()  # is_odrive_idle() reads the next heartbeat, not the newest
        assert od.is_odrive_idle()
        # Clear, closed loop again, Estop, clear.
        od.clear_errors()
        od.setAxisState("closed_loop_control")
        assert _wait(axis, lambda: emu.state == AxisState.CLOSED_LOOP_CONTROL)
        od.estop()
        assert _wait(axis, lambda: emu.axis_error & AxisError.ESTOP_REQUESTED != 0)
        od.flush_can_buffer()  # is_odrive_idle() reads the next heartbeat, not the newest
        assert od.is_odrive_idle()
        od.clear_errors()
        assert _wait(axis, lambda: emu.axis_error == 0)
        # 0.6's "save configuration" is Reboot with action byte 1: on 0.5.6 any 0x16 reboots.
        od.reboot_save("save")
        assert _wait(axis, lambda: emu.reboots == 1)
        od.bus_shutdown()

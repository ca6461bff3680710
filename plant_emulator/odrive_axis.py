"""Drive end of ODrive CAN Simple 0.5.6: one emulated axis on top of ``DriveModel``. I/O-free.

Every message of the official 0.5.6 DBC is handled as the 0.5.6 firmware does
(Firmware/communication/can/can_simple.cpp, MotorControl/axis.cpp and main.cpp at fw-v0.5.6);
the deliberate differences are the table in docs/can.md.

* Every frame addressed to the node feeds the watchdog (``do_command`` calls
  ``watchdog_feed()`` first). The watchdog is checked on every tick in every state (main.cpp
  ``watchdog_check``): expiry sets Axis_Error WATCHDOG_TIMER_EXPIRED and the axis is IDLE, so a
  powered drive that nobody talks to shows that error. Timeout 0 disables it.
* Setters read their signals from a zero-filled 8-byte buffer and check no length (can_simple.cpp
  ``can_getSignal``): Set_Axis_State with DLC 1 and Set_Input_Torque with DLC 4 act. Set_Input_Vel
  and Set_Input_Pos also write the torque setpoint (their feed-forward), as in 0.5.6.
* Getters: 0x03 0x04 0x05 0x09 0x0A 0x14 0x15 0x17 answer a remote (RTR) or zero-length frame;
  0x1C (GPIO number in byte 0; GPIO >= 17 is silent) and 0x1D answer any frame. No sensorless
  estimator is modelled: Sensorless_Error 0, estimates 0.0. Get_Encoder_Count is the encoder
  model's shadow count and count in CPR (int32 on the wire).
* Set_Axis_State: every request clears INVALID_STATE first (axis.cpp); CLOSED_LOOP_CONTROL is
  refused while an axis error is present (the axis stays IDLE, the error stays) and with
  INVALID_STATE when the axis is not calibrated. IDLE is always honoured; calibrations, homing and
  unknown numbers set INVALID_STATE (not modelled). UNDEFINED (0) is "no request".
* Torque reaches the motor only in CLOSED_LOOP_CONTROL with TORQUE_CONTROL + PASSTHROUGH (no
  velocity/position loop is modelled). Non-finite setpoints are ignored and counted.
* Estop -> ESTOP_REQUESTED, IDLE. Clear_Errors clears this axis' error words, state kept.
  Set_Axis_Node_ID moves the node (frames, answers and heartbeats on the new ID at once).
  Reboot -> silent for ``reboot_time_s`` (no heartbeat, estimate or answer, frames ignored), then
  the power-on state: IDLE, no errors, the configured node ID, start-up modes and limits, linear
  count 0 (an incremental encoder restarts from 0).
* Heartbeat every ``heartbeat_period_s``, encoder estimates every ``encoder_period_s`` (0 = only
  on request or through ``publish_estimates``).

Driving it: the emulator main calls ``on_frame(msg, now_s)`` for each received frame,
``poll(now_s)`` for periodic frames and the watchdog, ``update(dt_s)`` for the applied wheel
torque and ``measure(wheel_rel_angle_rad, dt_s)`` for the encoder. Frames leave through ``send``.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import can

from etwrv_can.codec import Codec, FrameCodec, SignalValues
from etwrv_can.ids import odrive_id
from etwrv_can.odrive import (
    ALWAYS_ANSWERED,
    CMD_NAMES,
    RTR_ANSWERED,
    AxisError,
    AxisState,
    Cmd,
    ControlMode,
    InputMode,
)
from plant_emulator.drive import DriveModel

TWO_PI = 2.0 * math.pi
GPIO_COUNT = 17  # ODrive v3 board.h: GPIO0 (dummy) .. GPIO16
SendFn = Callable[[can.Message], None]
_ZERO8 = bytes(8)
_GETTERS = (Cmd.GET_MOTOR_ERROR, Cmd.GET_ENCODER_ERROR, Cmd.GET_SENSORLESS_ERROR,
            Cmd.GET_ENCODER_COUNT, Cmd.GET_IQ, Cmd.GET_SENSORLESS_ESTIMATES,
            Cmd.GET_BUS_VOLTAGE_CURRENT, Cmd.GET_ADC_VOLTAGE, Cmd.GET_CONTROLLER_ERROR)
_SETTERS = (Cmd.SET_AXIS_NODE_ID, Cmd.SET_AXIS_STATE, Cmd.SET_CONTROLLER_MODE, Cmd.SET_INPUT_POS,
            Cmd.SET_INPUT_VEL, Cmd.SET_INPUT_TORQUE, Cmd.SET_LIMITS, Cmd.SET_TRAJ_VEL_LIMIT,
            Cmd.SET_TRAJ_ACCEL_LIMITS, Cmd.SET_TRAJ_INERTIA, Cmd.SET_LINEAR_COUNT,
            Cmd.SET_POS_GAIN, Cmd.SET_VEL_GAINS)
# Controller/trajectory settings stored but not modelled: signal name -> 0.5.6 default.
_STORED_DEFAULTS = {"Traj_Vel_Limit": 2.0, "Traj_Accel_Limit": 0.5, "Traj_Decel_Limit": 0.5,
                    "Traj_Inertia": 0.0, "Pos_Gain": 20.0, "Vel_Gain": 1.0 / 6.0,
                    "Vel_Integrator_Gain": 1.0 / 3.0}
_STORED_BY_CMD: dict[int, tuple[str, ...]] = {Cmd.SET_TRAJ_VEL_LIMIT: ("Traj_Vel_Limit",),
                  Cmd.SET_TRAJ_ACCEL_LIMITS: ("Traj_Accel_Limit", "Traj_Decel_Limit"),
                  Cmd.SET_TRAJ_INERTIA: ("Traj_Inertia",), Cmd.SET_POS_GAIN: ("Pos_Gain",),
                  Cmd.SET_VEL_GAINS: ("Vel_Gain", "Vel_Integrator_Gain")}


class OdriveAxisEmulator:
    """One ODrive axis answering like firmware 0.5.6 (see the module docstring)."""

    def __init__(
        self,
        codec: Codec,
        node_id: int,
        drive: DriveModel,
        send: SendFn,
        heartbeat_period_s: float = 0.1,
        encoder_period_s: float = 0.002,
        watchdog_timeout_s: float = 0.1,
        calibrated: bool = True,
        bus_voltage_v: float = 48.0,
        reboot_time_s: float = 0.2,
        startup_control_mode: ControlMode = ControlMode.POSITION_CONTROL,
        startup_input_mode: InputMode = InputMode.PASSTHROUGH,
        adc_voltage_v: float = 0.0,
    ) -> None:
        for name, value in (
            ("heartbeat_period_s", heartbeat_period_s),
            ("encoder_period_s", encoder_period_s),
            ("watchdog_timeout_s", watchdog_timeout_s),
            ("reboot_time_s", reboot_time_s),
        ):
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        self._max_node_id = codec.max_odrive_node_id
        self.configured_node_id = node_id  # the node after power-on (Set_Axis_Node_ID is not saved)
        self.node_id = node_id
        self.drive = drive
        self._send_fn = send
        self.heartbeat_period_s = heartbeat_period_s
        self.encoder_period_s = encoder_period_s
        self.watchdog_timeout_s = watchdog_timeout_s
        self.calibrated = calibrated
        self.bus_voltage_v = bus_voltage_v
        self.adc_voltage_v = adc_voltage_v
        self.reboot_time_s = reboot_time_s
        self._startup_modes = (startup_control_mode, startup_input_mode)
        self._startup_limits = (drive.current_limit_a, drive.vel_limit_turns_s)
        self._hb = codec.odrive("Heartbeat", node_id)
        self._enc = codec.odrive("Get_Encoder_Estimates", node_id)
        self._answers: dict[int, FrameCodec] = {
            c: codec.odrive(CMD_NAMES[c], node_id) for c in _GETTERS}
        self._rx: dict[int, FrameCodec] = {c: codec.odrive(CMD_NAMES[c], node_id) for c in _SETTERS}
        self._tx_codecs = (self._hb, self._enc, *self._answers.values())
        self._rxbuf = bytearray(8)
        self.stored: dict[str, float] = dict(_STORED_DEFAULTS)
        self.tx_errors = 0
        self.rx_bad_dlc = 0  # frames longer than 8 bytes (classic CAN cannot carry them)
        self.rx_short = 0  # setters shorter than 8 bytes, read zero-filled as 0.5.6 does
        self.rx_rtr_setters = 0  # remote frames of setters: ignored (docs/can.md)
        self.rejected_inputs = 0
        self.frames_handled = 0
        self.anticogging_requests = 0
        self.reboots = 0
        self._power_on(0.0)

    def _power_on(self, now_s: float) -> None:
        self._move_to(self.configured_node_id)
        self.state = AxisState.IDLE
        self.axis_error = 0
        self.motor_error = 0
        self.encoder_error = 0
        self.controller_error = 0
        self.sensorless_error = 0
        self.control_mode, self.input_mode = self._startup_modes
        self.input_torque_nm = 0.0
        self.input_vel_turns_s = 0.0
        self.input_pos_turns = 0.0
        self.stored.update(_STORED_DEFAULTS)
        self.drive.set_current_limit_a(self._startup_limits[0])
        self.drive.set_vel_limit_turns_s(self._startup_limits[1])
        self.drive.command(0.0)
        self.drive.enabled = False
        self._booting_until_s = -math.inf
        self._last_feed_s = now_s  # Axis::apply_config feeds the watchdog at start-up
        self._next_heartbeat_s = now_s
        self._next_encoder_s = now_s

    # ------------------------------------------------------------------ helpers
    def _send(self, msg: can.Message) -> None:
        try:
            self._send_fn(msg)
        except can.CanError:
            self.tx_errors += 1

    def _move_to(self, node_id: int) -> None:
        self.node_id = node_id
        for fc in self._tx_codecs:
            fc.set_arbitration_id(odrive_id(node_id, fc.arbitration_id))

    def _go_idle(self) -> None:
        self.state = AxisState.IDLE
        self.drive.enabled = False

    def _set_axis_error(self, bits: int) -> None:
        self.axis_error |= bits
        self._go_idle()

    def _apply_command(self) -> None:
        """Torque reaches the drive only in closed loop, TORQUE_CONTROL + PASSTHROUGH."""
        active = (
            self.state == AxisState.CLOSED_LOOP_CONTROL
            and self.control_mode == ControlMode.TORQUE_CONTROL
            and self.input_mode == InputMode.PASSTHROUGH
        )
        self.drive.enabled = self.state == AxisState.CLOSED_LOOP_CONTROL
        self.drive.command(self.input_torque_nm if active else 0.0)

    @property
    def booting(self) -> bool:
        """True while a reboot is in progress (the node is silent)."""
        return self._booting_until_s != -math.inf

    # ------------------------------------------------------------------ receive
    def on_frame(self, msg: can.Message, now_s: float) -> bool:
        """Handle a frame addressed to this node; True when it was (even if refused)."""
        if msg.is_error_frame or msg.is_extended_id:
            return False
        arb = msg.arbitration_id
        if arb >> 5 != self.node_id or self.booting:
            return False
        cmd = arb & 0x1F
        self._last_feed_s = now_s  # every frame to the axis feeds the watchdog
        self.frames_handled += 1
        rtr = msg.is_remote_frame
        data = msg.data
        n = 0 if rtr or data is None else len(data)
        if cmd in RTR_ANSWERED:
            if rtr or n == 0:
                self._answer(cmd)
            return True
        if cmd in ALWAYS_ANSWERED:
            if cmd != Cmd.GET_ADC_VOLTAGE or (data[0] if n else 0) < GPIO_COUNT:
                self._answer(cmd)
            return True
        if cmd == Cmd.ESTOP:
            self._set_axis_error(AxisError.ESTOP_REQUESTED)
        elif cmd == Cmd.CLEAR_ERRORS:
            self.axis_error = self.motor_error = self.encoder_error = 0
            self.controller_error = self.sensorless_error = 0
        elif cmd == Cmd.REBOOT:
            self._power_on(now_s)
            self._booting_until_s = now_s + self.reboot_time_s
            self.reboots += 1
        elif cmd == Cmd.START_ANTICOGGING:
            self.anticogging_requests += 1  # calibration not modelled (docs/can.md)
        elif cmd in self._rx:
            if rtr:
                self.rx_rtr_setters += 1
                return True
            if n > 8:
                self.rx_bad_dlc += 1
                return True
            buf = self._rxbuf
            if n < 8:
                buf[0:8] = _ZERO8
                self.rx_short += 1
            buf[0:n] = data
            fc = self._rx[cmd]
            fc.decode(buf)
            self._on_setter(cmd, fc.values, now_s)
        self._apply_command()
        return True

    def _on_setter(self, cmd: int, v: SignalValues, now_s: float) -> None:
        if cmd == Cmd.SET_INPUT_TORQUE:
            self._set_torque(v.Input_Torque)
        elif cmd == Cmd.SET_AXIS_STATE:
            self._request_state(int(v.Axis_Requested_State), now_s)
        elif cmd == Cmd.SET_CONTROLLER_MODE:
            control, inp = v.Control_Mode, v.Input_Mode
            if control not in (0, 1, 2, 3) or not 0 <= inp <= 8:
                self.controller_error |= 0x2  # INVALID_INPUT_MODE
                if self.state == AxisState.CLOSED_LOOP_CONTROL:
                    self._set_axis_error(AxisError.CONTROLLER_FAILED)
                return
            self.control_mode = ControlMode(control)
            self.input_mode = InputMode(inp)
        elif cmd == Cmd.SET_LIMITS:
            vel, cur = v.Velocity_Limit, v.Current_Limit
            if math.isfinite(cur) and cur >= 0.0:
                self.drive.set_current_limit_a(cur)
            else:
                self.rejected_inputs += 1
            if vel > 0.0 and not math.isnan(vel):
                self.drive.set_vel_limit_turns_s(vel)
            else:
                self.rejected_inputs += 1
        elif cmd == Cmd.SET_INPUT_VEL:
            self._set_vel(v.Input_Vel)
            self._set_torque(v.Input_Torque_FF)
        elif cmd == Cmd.SET_INPUT_POS:
            if math.isfinite(v.Input_Pos):
                self.input_pos_turns = v.Input_Pos
            else:
                self.rejected_inputs += 1
            self._set_vel(v.Vel_FF)
            self._set_torque(v.Torque_FF)
        elif cmd == Cmd.SET_AXIS_NODE_ID:
            node = v.Axis_Node_ID
            if 0 <= node <= self._max_node_id:
                self._move_to(node)
            else:  # 0.5.6 takes any number and becomes unreachable; refused here
                self.rejected_inputs += 1
        elif cmd == Cmd.SET_LINEAR_COUNT:
            self.drive.set_linear_count(int(v.Position))
        else:
            for name in _STORED_BY_CMD[cmd]:
                x = getattr(v, name)
                if math.isfinite(x):
                    self.stored[name] = x
                else:
                    self.rejected_inputs += 1

    def _set_torque(self, torque_nm: float) -> None:
        if math.isfinite(torque_nm):
            self.input_torque_nm = torque_nm
        else:
            self.rejected_inputs += 1

    def _set_vel(self, vel_turns_s: float) -> None:
        if math.isfinite(vel_turns_s):
            self.input_vel_turns_s = vel_turns_s
        else:
            self.rejected_inputs += 1

    def _request_state(self, requested: int, now_s: float) -> None:
        if requested == AxisState.UNDEFINED:
            return
        self.axis_error &= ~AxisError.INVALID_STATE  # axis.cpp: auto-clear on a new request
        if requested == AxisState.IDLE:
            self._go_idle()
        elif requested == AxisState.CLOSED_LOOP_CONTROL:
            if not self.calibrated:
                self._set_axis_error(AxisError.INVALID_STATE)
            elif self.axis_error:
                self._go_idle()  # the closed-loop checks fail at once; error stays
            else:
                self.state = AxisState.CLOSED_LOOP_CONTROL
                self._last_feed_s = now_s
        else:  # calibration, homing, lock-in spin, ... are not modelled; unknown numbers invalid
            self._set_axis_error(AxisError.INVALID_STATE)

    # ------------------------------------------------------------------ transmit
    def _answer(self, cmd: int) -> None:
        if cmd == Cmd.GET_ENCODER_ESTIMATES:
            self.publish_estimates()
            return
        fc = self._answers[cmd]
        v = fc.values
        drive = self.drive
        if cmd == Cmd.GET_MOTOR_ERROR:
            v.Motor_Error = self.motor_error
        elif cmd == Cmd.GET_ENCODER_ERROR:
            v.Encoder_Error = self.encoder_error
        elif cmd == Cmd.GET_SENSORLESS_ERROR:
            v.Sensorless_Error = self.sensorless_error
        elif cmd == Cmd.GET_CONTROLLER_ERROR:
            v.Controller_Error = self.controller_error
        elif cmd == Cmd.GET_ENCODER_COUNT:  # int32 two's complement on the wire
            v.Shadow_Count = drive.count & 0xFFFFFFFF
            v.Count_in_CPR = drive.count_in_cpr
        elif cmd == Cmd.GET_IQ:
            v.Iq_Setpoint = drive.iq_setpoint_a
            v.Iq_Measured = drive.iq_measured_a
        elif cmd == Cmd.GET_SENSORLESS_ESTIMATES:
            v.Sensorless_Pos_Estimate = 0.0
            v.Sensorless_Vel_Estimate = 0.0
        elif cmd == Cmd.GET_ADC_VOLTAGE:
            v.ADC_Voltage = self.adc_voltage_v
        else:
            power_w = drive.torque_estimate_nm * drive.vel_estimate_turns_s * TWO_PI
            v.Bus_Voltage = self.bus_voltage_v
            v.Bus_Current = power_w / self.bus_voltage_v if self.bus_voltage_v > 0 else 0.0
        self._send(fc.encode())

    def publish_heartbeat(self) -> None:
        """Send one heartbeat now (nothing while rebooting)."""
        if self.booting:
            return
        v = self._hb.values
        v.Axis_Error = self.axis_error
        v.Axis_State = self.state
        v.Motor_Error_Flag = 1 if self.motor_error else 0
        v.Encoder_Error_Flag = 1 if self.encoder_error else 0
        v.Controller_Error_Flag = 1 if self.controller_error else 0
        v.Trajectory_Done_Flag = 1
        self._send(self._hb.encode())

    def publish_estimates(self) -> None:
        """Send one Get_Encoder_Estimates now (lockstep publishes sample k with this; nothing
        while rebooting)."""
        if self.booting:
            return
        v = self._enc.values
        v.Pos_Estimate = self.drive.pos_estimate_turns
        v.Vel_Estimate = self.drive.vel_estimate_turns_s
        self._send(self._enc.encode())

    def poll(self, now_s: float) -> None:
        """Watchdog, reboot completion and the periodic frames due at ``now_s``."""
        if self.booting:
            if now_s < self._booting_until_s:
                return
            self._power_on(now_s)
            self.drive.set_linear_count(0)
        if (
            self.watchdog_timeout_s > 0.0
            and now_s - self._last_feed_s > self.watchdog_timeout_s
            and not self.axis_error & AxisError.WATCHDOG_TIMER_EXPIRED
        ):
            self._set_axis_error(AxisError.WATCHDOG_TIMER_EXPIRED)
            self._apply_command()
        if self.heartbeat_period_s > 0.0 and now_s >= self._next_heartbeat_s:
            self.publish_heartbeat()
            self._next_heartbeat_s += self.heartbeat_period_s
            if self._next_heartbeat_s <= now_s:  # fell behind: skip, do not burst
                self._next_heartbeat_s = now_s + self.heartbeat_period_s
        if self.encoder_period_s > 0.0 and now_s >= self._next_encoder_s:
            self.publish_estimates()
            self._next_encoder_s += self.encoder_period_s
            if self._next_encoder_s <= now_s:
                self._next_encoder_s = now_s + self.encoder_period_s

    # ------------------------------------------------------------------ physics
    def update(self, dt_s: float) -> float:
        """Advance the drive's current loop; the applied wheel torque [N·m] (0 unless armed)."""
        return self.drive.update(dt_s)

    def measure(self, wheel_rel_angle_rad: float, dt_s: float) -> None:
        """Feed the wheel angle relative to the chassis to the encoder model."""
        self.drive.measure(wheel_rel_angle_rad, dt_s)

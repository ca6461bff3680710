"""Drive end of ODrive CAN Simple 0.5.6: one emulated axis on top of ``DriveModel``. I/O-free.

Behaviour follows the 0.5.6 firmware (Firmware/communication/can/can_simple.cpp, axis.cpp):

* every frame addressed to the node feeds the watchdog (``do_command`` calls
  ``watchdog_feed()`` first); the watchdog is checked in CLOSED_LOOP_CONTROL only, and expiry
  sets Axis_Error WATCHDOG_TIMER_EXPIRED and drops the axis to IDLE. Timeout 0 disables it.
* Set_Axis_State CLOSED_LOOP_CONTROL is refused while an axis error is present (the axis stays
  IDLE, the error stays), and with INVALID_STATE when the axis is not calibrated. IDLE is always
  honoured. States this emulation does not model (calibrations, homing, ...) and unknown numbers
  are refused with INVALID_STATE. UNDEFINED (0) is "no request".
* Set_Input_Torque stores the setpoint in any state (as the firmware does); torque reaches the
  motor only in CLOSED_LOOP_CONTROL with TORQUE_CONTROL + PASSTHROUGH. In other control or input
  modes the emulation applies no torque (it has no velocity/position loop; documented limit).
  A non-finite setpoint is ignored and counted (``rejected_inputs``).
* Set_Limits -> DriveModel current and velocity limits (non-finite/negative ignored, counted).
* Estop -> Axis_Error ESTOP_REQUESTED, IDLE. Clear_Errors clears all error words, state kept.
  Reboot -> silent for ``reboot_time_s``, then power-on state (IDLE, no errors, start-up modes
  and limits). Note: on a real two-axis board Clear_Errors and Reboot act on both axes.
* Heartbeat every ``heartbeat_period_s`` (100 ms), encoder estimates every
  ``encoder_period_s`` (default 2 ms = the control rate; 0 = only on request or through
  ``publish_estimates``) and answers to remote (RTR) or zero-length requests of the Get_* commands.

Driving it: the emulator main calls ``on_frame(msg, now_s)`` for each received frame,
``poll(now_s)`` for periodic frames and the watchdog, ``update(dt_s)`` for the applied wheel
torque and ``measure(wheel_rel_angle_rad, dt_s)`` for the encoder. Frames leave through ``send``.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import can

from etwrv_can.codec import Codec, FrameCodec, SignalValues
from etwrv_can.odrive import RTR_ANSWERED, AxisError, AxisState, Cmd, ControlMode, InputMode
from plant_emulator.drive import DriveModel

TWO_PI = 2.0 * math.pi
SendFn = Callable[[can.Message], None]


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
    ) -> None:
        for name, value in (
            ("heartbeat_period_s", heartbeat_period_s),
            ("encoder_period_s", encoder_period_s),
            ("watchdog_timeout_s", watchdog_timeout_s),
            ("reboot_time_s", reboot_time_s),
        ):
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        self.node_id = node_id
        self.drive = drive
        self._send_fn = send
        self.heartbeat_period_s = heartbeat_period_s
        self.encoder_period_s = encoder_period_s
        self.watchdog_timeout_s = watchdog_timeout_s
        self.calibrated = calibrated
        self.bus_voltage_v = bus_voltage_v
        self.reboot_time_s = reboot_time_s
        self._startup_modes = (startup_control_mode, startup_input_mode)
        self._startup_limits = (drive.current_limit_a, drive.vel_limit_turns_s)
        self._hb = codec.odrive("Heartbeat", node_id)
        self._enc = codec.odrive("Get_Encoder_Estimates", node_id)
        self._answers: dict[int, FrameCodec] = {
            Cmd.GET_MOTOR_ERROR: codec.odrive("Get_Motor_Error", node_id),
            Cmd.GET_ENCODER_ERROR: codec.odrive("Get_Encoder_Error", node_id),
            Cmd.GET_CONTROLLER_ERROR: codec.odrive("Get_Controller_Error", node_id),
            Cmd.GET_IQ: codec.odrive("Get_Iq", node_id),
            Cmd.GET_BUS_VOLTAGE_CURRENT: codec.odrive("Get_Bus_Voltage_Current", node_id),
        }
        self._rx: dict[int, FrameCodec] = {
            Cmd.SET_AXIS_STATE: codec.odrive("Set_Axis_State", node_id),
            Cmd.SET_CONTROLLER_MODE: codec.odrive("Set_Controller_Mode", node_id),
            Cmd.SET_INPUT_TORQUE: codec.odrive("Set_Input_Torque", node_id),
            Cmd.SET_INPUT_VEL: codec.odrive("Set_Input_Vel", node_id),
            Cmd.SET_LIMITS: codec.odrive("Set_Limits", node_id),
        }
        self.tx_errors = 0
        self.rx_bad_dlc = 0
        self.rejected_inputs = 0
        self.frames_handled = 0
        self._power_on(0.0)

    def _power_on(self, now_s: float) -> None:
        self.state = AxisState.IDLE
        self.axis_error = 0
        self.motor_error = 0
        self.encoder_error = 0
        self.controller_error = 0
        self.control_mode, self.input_mode = self._startup_modes
        self.input_torque_nm = 0.0
        self.input_vel_turns_s = 0.0
        self.drive.set_current_limit_a(self._startup_limits[0])
        self.drive.set_vel_limit_turns_s(self._startup_limits[1])
        self.drive.command(0.0)
        self.drive.enabled = False
        self._booting_until_s = -math.inf
        self._last_feed_s = now_s
        self._next_heartbeat_s = now_s
        self._next_encoder_s = now_s

    # ------------------------------------------------------------------ helpers
    def _send(self, msg: can.Message) -> None:
        try:
            self._send_fn(msg)
        except can.CanError:
            self.tx_errors += 1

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
        if cmd in RTR_ANSWERED:
            if msg.is_remote_frame or msg.dlc == 0:
                self._answer(cmd)
            return True
        if msg.is_remote_frame:
            return True
        if cmd == Cmd.ESTOP:
            self._set_axis_error(AxisError.ESTOP_REQUESTED)
        elif cmd == Cmd.CLEAR_ERRORS:
            self.axis_error = self.motor_error = self.encoder_error = self.controller_error = 0
        elif cmd == Cmd.REBOOT:
            self._power_on(now_s)
            self._booting_until_s = now_s + self.reboot_time_s
        elif cmd in self._rx:
            fc = self._rx[cmd]
            if not fc.decode(msg.data):
                self.rx_bad_dlc += 1
                return True
            self._on_setter(cmd, fc.values, now_s)
        self._apply_command()
        return True

    def _on_setter(self, cmd: int, v: SignalValues, now_s: float) -> None:
        if cmd == Cmd.SET_INPUT_TORQUE:
            torque = v.Input_Torque
            if math.isfinite(torque):
                self.input_torque_nm = torque
            else:
                self.rejected_inputs += 1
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
            vel = v.Input_Vel
            if math.isfinite(vel):
                self.input_vel_turns_s = vel

    def _request_state(self, requested: int, now_s: float) -> None:
        if requested == AxisState.UNDEFINED:
            return
        if requested == AxisState.IDLE:
            self._go_idle()
            return
        if requested == AxisState.CLOSED_LOOP_CONTROL:
            if not self.calibrated:
                self._set_axis_error(AxisError.INVALID_STATE)
            elif self.axis_error:
                self._go_idle()  # the closed-loop checks fail at once; error stays
            else:
                self.state = AxisState.CLOSED_LOOP_CONTROL
                self._last_feed_s = now_s
            return
        # Calibration, homing, lock-in spin, ... are not modelled; unknown numbers are invalid.
        self._set_axis_error(AxisError.INVALID_STATE)

    # ------------------------------------------------------------------ transmit
    def _answer(self, cmd: int) -> None:
        if cmd == Cmd.GET_ENCODER_ESTIMATES:
            self.publish_estimates()
            return
        fc = self._answers[cmd]
        v = fc.values
        if cmd == Cmd.GET_MOTOR_ERROR:
            v.Motor_Error = self.motor_error
        elif cmd == Cmd.GET_ENCODER_ERROR:
            v.Encoder_Error = self.encoder_error
        elif cmd == Cmd.GET_CONTROLLER_ERROR:
            v.Controller_Error = self.controller_error
        elif cmd == Cmd.GET_IQ:
            v.Iq_Setpoint = self.drive.iq_setpoint_a
            v.Iq_Measured = self.drive.iq_measured_a
        else:
            power_w = self.drive.torque_estimate_nm * self.drive.vel_estimate_turns_s * TWO_PI
            v.Bus_Voltage = self.bus_voltage_v
            v.Bus_Current = power_w / self.bus_voltage_v if self.bus_voltage_v > 0 else 0.0
        self._send(fc.encode())

    def publish_heartbeat(self) -> None:
        """Send one heartbeat now."""
        v = self._hb.values
        v.Axis_Error = self.axis_error
        v.Axis_State = self.state
        v.Motor_Error_Flag = 1 if self.motor_error else 0
        v.Encoder_Error_Flag = 1 if self.encoder_error else 0
        v.Controller_Error_Flag = 1 if self.controller_error else 0
        v.Trajectory_Done_Flag = 1
        self._send(self._hb.encode())

    def publish_estimates(self) -> None:
        """Send one Get_Encoder_Estimates now (lockstep mode publishes sample k with this)."""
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
        if (
            self.state == AxisState.CLOSED_LOOP_CONTROL
            and self.watchdog_timeout_s > 0.0
            and now_s - self._last_feed_s > self.watchdog_timeout_s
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

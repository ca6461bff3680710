"""Host end of ODrive CAN Simple 0.5.6, one :class:`OdriveClient` per axis. I/O-free.

The loop owns the bus; it hands every received frame to :meth:`OdriveClient.on_frame` and calls
:meth:`OdriveClient.poll` once per cycle. Frames to send go out through the ``send`` callable
given at construction (python-can's ``bus.send``); a ``can.CanError`` from it is counted in
``tx_errors``, never raised.

Bring-up, a non-blocking state machine stepped by ``poll(now_s)``::

    WAIT_HEARTBEAT --heartbeat--> (CLEARING if Axis_Error != 0) --> CONFIGURING
    CONFIGURING: Set_Controller_Mode(TORQUE_CONTROL, PASSTHROUGH), Set_Limits, Set_Input_Torque(0),
                 Set_Axis_State(CLOSED_LOOP_CONTROL) --> CONFIRMING
    CONFIRMING: torque 0 every poll (feeds the drive watchdog) until a heartbeat received after
                the request shows CLOSED_LOOP_CONTROL --> RUNNING
                heartbeat with an error, or no confirmation within step_timeout_s --> retry
                (Clear_Errors, configure again), at most `retries` times --> FAILED
    CLEARING: torque 0 every poll as well: 0.5.6 checks its watchdog in every state, so a drive
              left unfed while its errors are cleared would latch WATCHDOG_TIMER_EXPIRED again.
    RUNNING: set_torque() every cycle. A heartbeat showing another state than CLOSED_LOOP_CONTROL
             (the drive acted) --> FAULT bits at once; an error while the drive still reports
             CLOSED_LOOP_CONTROL contradicts itself: counted (``hb_implausible``) and acted on
             only when the next heartbeat confirms the same error.
             Keep-alive: when no torque went out for keepalive_period_s (the other axis is
             still being brought up, so the loop sends no control torque yet), poll() sends the
             last torque again (0 until the control law runs), so the watchdog of an axis
             already in closed loop never expires while its partner retries.
    shutdown(): torque 0, Set_Axis_State(IDLE) --> STOPPING --heartbeat IDLE--> STOPPED

Plausibility of the estimates (RUNNING and before): non-finite values are dropped
(``rx_nonfinite``); a wheel rate beyond ``max_wheel_rate_rad_s`` or changing faster than
``max_wheel_accel_rad_s2`` (about 5x what ±50 N·m and the falling chassis can do) since the
last accepted estimate (+ ``wheel_rate_noise_rad_s``) is dropped as ``implausible`` (a missing
sample for the ride-through); after ``resync_after`` such rejections in a row the rate of
change is not checked for the next estimate (a real step cannot be rejected for ever; the range
always is).

What the safety logic reads: ``fault_bits`` (FAULT_DRIVE_ERROR, latched until ``restart``;
FAULT_HEARTBEAT_LOST, set while no heartbeat came for ``heartbeat_timeout_s``),
``running``, ``axis_error``, ``axis_state``, ``encoder_stamp_s``, ``encoder_seq``.
Units: the client applies direction (+1/-1, motor-positive -> wheel-forward) and gear ratio:
wheel torque = direction * gear * motor torque, wheel-relative angle = 2*pi*Pos_Estimate /
(direction * gear) (docs/conventions.md).

Real-time safe after construction: on_frame, poll and set_torque allocate nothing of ours.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from enum import IntEnum

import can

from etwrv_can.codec import Codec, FrameCodec
from etwrv_can.ids import odrive_id
from etwrv_can.odrive import AxisState, Cmd, ControlMode, InputMode
from firmware_py.signals import FAULT_DRIVE_ERROR, FAULT_HEARTBEAT_LOST, Measurements

TWO_PI = 2.0 * math.pi
SendFn = Callable[[can.Message], None]


class ClientState(IntEnum):
    """Bring-up / run state of one axis client."""

    WAIT_HEARTBEAT = 0
    CLEARING = 1
    CONFIGURING = 2
    CONFIRMING = 3
    RUNNING = 4
    FAILED = 5
    STOPPING = 6
    STOPPED = 7


@dataclass
class OdriveClientConfig:
    """Per-axis settings. ``side`` is "left" or "right" (which Measurements slots to fill)."""

    node_id: int
    side: str
    direction: int = 1
    gear_ratio: float = 1.0
    torque_constant_nm_per_a: float = 0.8
    current_limit_a: float = 62.5
    # In torque mode ODrive also clamps torque to vel_gain·(vel_limit − |vel|) (vel_gain 1/6
    # N·m/(turn/s) by default): 400 turns/s keeps that clamp (66 N·m at rest) above the torque
    # limit; a "sensible" 50 turns/s would silently cap the torque at 8.3 N·m.
    velocity_limit_turns_s: float = 400.0
    heartbeat_timeout_s: float = 0.35  # 3.5 heartbeat periods at the 100 ms default
    step_timeout_s: float = 0.5  # per bring-up step before a retry
    retries: int = 3
    # RUNNING without set_torque() for this long -> the last torque again (module docstring);
    # well inside the drive watchdog (0.1 s here), well above one control period (2 ms).
    keepalive_period_s: float = 0.02
    # Estimate plausibility (wheel relative to chassis). Physics: C_θ ≤ 100 N·m accelerates the
    # vehicle by ≤ B2·100 + |A23|·0.5 ≈ 31 m/s² (155 rad/s² at R = 0.2 m) and the chassis by
    # ≤ |B4|·100 + A43·0.5 ≈ 31 rad/s²: ~190 rad/s²; a lifted wheel spins up faster, hence 5x.
    max_wheel_rate_rad_s: float = 150.0  # 30 m/s at R = 0.2 m
    max_wheel_accel_rad_s2: float = 1000.0
    wheel_rate_noise_rad_s: float = 1.0
    resync_after: int = 5

    def __post_init__(self) -> None:
        if self.side not in ("left", "right"):
            raise ValueError(f"side must be 'left' or 'right', got {self.side!r}")
        if self.direction not in (1, -1):
            raise ValueError(f"direction must be +1 or -1, got {self.direction!r}")
        for name in ("gear_ratio", "torque_constant_nm_per_a", "current_limit_a",
                     "velocity_limit_turns_s", "heartbeat_timeout_s", "step_timeout_s",
                     "keepalive_period_s", "max_wheel_rate_rad_s", "max_wheel_accel_rad_s2",
                     "wheel_rate_noise_rad_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"OdriveClientConfig.{name} must be finite and > 0, got {value!r}")
        if self.retries < 0:
            raise ValueError("retries must be >= 0")
        if self.resync_after < 1:
            raise ValueError("resync_after must be >= 1")

    @property
    def torque_limit_nm(self) -> float:
        """Motor torque limit the client saturates to [N·m] = current limit × torque constant."""
        return self.current_limit_a * self.torque_constant_nm_per_a


class OdriveClient:
    """One ODrive axis seen from the controller (see the module docstring)."""

    def __init__(self, codec: Codec, config: OdriveClientConfig, meas: Measurements,
                 send: SendFn) -> None:
        self.config = config
        n = config.node_id
        self._send_fn = send
        self._meas = meas
        self._angle_slot = f"{config.side}_rel_angle_rad"
        self._rate_slot = f"{config.side}_rel_rate_rad_s"
        self._motor_per_wheel = config.direction * config.gear_ratio
        self._torque_limit_nm = config.torque_limit_nm
        # Receive codecs.
        self._hb = codec.odrive("Heartbeat", n)
        self._enc = codec.odrive("Get_Encoder_Estimates", n)
        self._motor_err = codec.odrive("Get_Motor_Error", n)
        self._encoder_err = codec.odrive("Get_Encoder_Error", n)
        self._ctrl_err = codec.odrive("Get_Controller_Error", n)
        self._iq = codec.odrive("Get_Iq", n)
        # Transmit codecs (their messages are reused for every send).
        self._torque = codec.odrive("Set_Input_Torque", n)
        self._state_req = codec.odrive("Set_Axis_State", n)
        self._mode = codec.odrive("Set_Controller_Mode", n)
        self._mode.values.Control_Mode = ControlMode.TORQUE_CONTROL
        self._mode.values.Input_Mode = InputMode.PASSTHROUGH
        self._mode.encode()
        self._limits = codec.odrive("Set_Limits", n)
        self._limits.values.Velocity_Limit = config.velocity_limit_turns_s
        self._limits.values.Current_Limit = config.current_limit_a
        self._limits.encode()
        self._clear = codec.odrive("Clear_Errors", n).encode()
        self._estop = codec.odrive("Estop", n).encode()
        self._rtr: dict[int, can.Message] = {
            cmd: can.Message(arbitration_id=odrive_id(n, cmd), is_extended_id=False,
                             is_remote_frame=True, dlc=8)
            for cmd in (Cmd.GET_MOTOR_ERROR, Cmd.GET_ENCODER_ERROR, Cmd.GET_CONTROLLER_ERROR)
        }
        self.state = ClientState.WAIT_HEARTBEAT
        self.fault_bits = 0
        self.attempts = 0  # retries used so far
        self.tx_errors = 0
        self.rx_bad_dlc = 0
        self.rx_nonfinite = 0
        self.implausible = 0  # estimates dropped by the plausibility check
        self.hb_implausible = 0  # heartbeats with an error while reporting CLOSED_LOOP_CONTROL
        self._implausible_run = 0
        self._last_error_hb = 0  # the error word of the previous heartbeat (confirmation)
        self.axis_error = 0
        self.axis_state = AxisState.UNDEFINED
        self.motor_error = 0
        self.encoder_error = 0
        self.controller_error = 0
        self.error_flags = 0  # motor | encoder << 1 | controller << 2 from the heartbeat
        self.iq_setpoint_a = 0.0
        self.iq_measured_a = 0.0
        self.last_heartbeat_s = -math.inf
        self.heartbeats = 0
        self.encoder_stamp_s = -math.inf
        self.encoder_seq = 0
        self.wheel_rel_angle_rad = 0.0
        self.wheel_rel_rate_rad_s = 0.0
        self.motor_torque_cmd_nm = 0.0
        self.keepalives = 0  # keep-alive torque frames sent in RUNNING
        self._torque_sent_s = -math.inf
        self._now_s = 0.0
        self._step_start_s = 0.0
        self._hb_since_step = False

    # ------------------------------------------------------------------ status
    @property
    def running(self) -> bool:
        """True in RUNNING with the drive confirmed in closed loop and no fault."""
        return self.state == ClientState.RUNNING and not self.fault_bits

    # ------------------------------------------------------------------ receive
    def on_frame(self, msg: can.Message, now_s: float) -> bool:
        """Take a received frame; True when it was this axis' drive -> host frame."""
        if msg.is_error_frame or msg.is_extended_id or msg.is_remote_frame:
            return False
        arb = msg.arbitration_id
        if arb >> 5 != self.config.node_id:
            return False
        cmd = arb & 0x1F
        if cmd == Cmd.HEARTBEAT:
            self._on_heartbeat(msg, now_s)
        elif cmd == Cmd.GET_ENCODER_ESTIMATES:
            self._on_estimates(msg, now_s)
        elif cmd == Cmd.GET_MOTOR_ERROR:
            if self._decode(self._motor_err, msg):
                self.motor_error = self._motor_err.values.Motor_Error
        elif cmd == Cmd.GET_ENCODER_ERROR:
            if self._decode(self._encoder_err, msg):
                self.encoder_error = self._encoder_err.values.Encoder_Error
        elif cmd == Cmd.GET_CONTROLLER_ERROR:
            if self._decode(self._ctrl_err, msg):
                self.controller_error = self._ctrl_err.values.Controller_Error
        elif cmd == Cmd.GET_IQ:
            if self._decode(self._iq, msg):
                self.iq_setpoint_a = self._iq.values.Iq_Setpoint
                self.iq_measured_a = self._iq.values.Iq_Measured
        else:
            return False
        return True

    def _decode(self, fc: FrameCodec, msg: can.Message) -> bool:
        if fc.decode(msg.data):
            return True
        self.rx_bad_dlc += 1
        return False

    def _on_heartbeat(self, msg: can.Message, now_s: float) -> None:
        hb = self._hb
        if not self._decode(hb, msg):
            return
        v = hb.values
        self.axis_error = v.Axis_Error
        self.axis_state = v.Axis_State
        self.error_flags = ((1 if v.Motor_Error_Flag else 0) | (2 if v.Encoder_Error_Flag else 0)
                            | (4 if v.Controller_Error_Flag else 0))
        self.last_heartbeat_s = now_s
        self.heartbeats += 1
        self.fault_bits &= ~FAULT_HEARTBEAT_LOST
        self._hb_since_step = True
        error = self.axis_error | (self.error_flags << 32)
        confirmed = error != 0 and error == self._last_error_hb
        self._last_error_hb = error
        if self.state != ClientState.RUNNING or self.fault_bits & FAULT_DRIVE_ERROR:
            return
        if self.axis_state != AxisState.CLOSED_LOOP_CONTROL:
            acted = True  # the drive left closed loop: it acted, no torque reaches the wheel
        elif error:
            self.hb_implausible += 1  # an error while in closed loop: wait for confirmation
            acted = confirmed
        else:
            acted = False
        if acted:
            self.fault_bits |= FAULT_DRIVE_ERROR  # latched until restart()
            self.request_error_details()

    def _on_estimates(self, msg: can.Message, now_s: float) -> None:
        enc = self._enc
        if not self._decode(enc, msg):
            return
        pos_turns = enc.values.Pos_Estimate
        vel_turns_s = enc.values.Vel_Estimate
        if not (math.isfinite(pos_turns) and math.isfinite(vel_turns_s)):
            self.rx_nonfinite += 1
            return
        k = TWO_PI / self._motor_per_wheel
        rate = vel_turns_s * k
        cfg = self.config
        implausible = not -cfg.max_wheel_rate_rad_s <= rate <= cfg.max_wheel_rate_rad_s
        if self.encoder_seq and self._implausible_run < cfg.resync_after:
            step = (cfg.max_wheel_accel_rad_s2 * (now_s - self.encoder_stamp_s)
                    + cfg.wheel_rate_noise_rad_s)
            change = rate - self.wheel_rel_rate_rad_s
            implausible = implausible or change > step or change < -step
        if implausible:
            self.implausible += 1
            self._implausible_run += 1
            return
        self._implausible_run = 0
        self.wheel_rel_angle_rad = pos_turns * k
        self.wheel_rel_rate_rad_s = rate
        setattr(self._meas, self._angle_slot, self.wheel_rel_angle_rad)
        setattr(self._meas, self._rate_slot, self.wheel_rel_rate_rad_s)
        self.encoder_stamp_s = now_s
        self.encoder_seq += 1

    # ------------------------------------------------------------------ transmit
    def _send(self, msg: can.Message) -> None:
        try:
            self._send_fn(msg)
        except can.CanError:
            self.tx_errors += 1

    def set_torque(self, wheel_torque_nm: float) -> float:
        """Send Set_Input_Torque for a wheel torque; returns the motor torque sent [N·m].

        Only in RUNNING (otherwise 0 is sent while confirming, nothing in other states).
        NaN/inf -> 0; saturated to ±torque_limit_nm (motor side).
        """
        if self.state == ClientState.RUNNING and not self.fault_bits:
            motor = wheel_torque_nm / self._motor_per_wheel
            if motor != motor:
                motor = 0.0
            lim = self._torque_limit_nm
            motor = lim if motor > lim else (-lim if motor < -lim else motor)
        elif self.state == ClientState.CONFIRMING:
            motor = 0.0
        else:
            return 0.0
        self._send_torque(motor)
        return motor

    def _send_torque(self, motor_torque_nm: float) -> None:
        self._torque_sent_s = self._now_s
        self.motor_torque_cmd_nm = motor_torque_nm
        self._torque.values.Input_Torque = motor_torque_nm
        self._send(self._torque.encode())

    def _request_state(self, state: AxisState) -> None:
        self._state_req.values.Axis_Requested_State = state
        self._send(self._state_req.encode())

    def request_error_details(self) -> None:
        """Ask the drive for its motor, encoder and controller error words (RTR)."""
        for msg in self._rtr.values():
            self._send(msg)

    def estop(self) -> None:
        """Send Estop (the drive goes IDLE with ESTOP_REQUESTED)."""
        self._send(self._estop)

    def clear_errors(self) -> None:
        """Send Clear_Errors."""
        self._send(self._clear)

    def shutdown(self, now_s: float) -> None:
        """Torque 0, then request IDLE; ``poll`` confirms by heartbeat (-> STOPPED)."""
        self._send_torque(0.0)
        self._request_state(AxisState.IDLE)
        self.state = ClientState.STOPPING
        self._begin_step(now_s)

    def restart(self, now_s: float) -> None:
        """Start bring-up again (after FAILED or STOPPED), faults cleared."""
        self.fault_bits = 0
        self.attempts = 0
        self.state = ClientState.WAIT_HEARTBEAT
        self._begin_step(now_s)

    # ------------------------------------------------------------------ state machine
    def _begin_step(self, now_s: float) -> None:
        self._step_start_s = now_s
        self._hb_since_step = False

    def poll(self, now_s: float) -> None:
        """Advance bring-up/shutdown and the heartbeat watchdog. Call once per cycle."""
        self._now_s = now_s
        if self.heartbeats and now_s - self.last_heartbeat_s > self.config.heartbeat_timeout_s:
            self.fault_bits |= FAULT_HEARTBEAT_LOST
        state = self.state
        if state == ClientState.WAIT_HEARTBEAT:
            if self.heartbeats and not self.fault_bits & FAULT_HEARTBEAT_LOST:
                if self.axis_error:
                    self.clear_errors()
                    self.state = ClientState.CLEARING
                    self._begin_step(now_s)
                else:
                    self._configure(now_s)
        elif state == ClientState.RUNNING:
            if (not self.fault_bits
                    and now_s - self._torque_sent_s >= self.config.keepalive_period_s):
                self.keepalives += 1
                self._send_torque(self.motor_torque_cmd_nm)
        elif state == ClientState.CLEARING:
            self._send_torque(0.0)
            if self._hb_since_step and not self.axis_error:
                self._configure(now_s)
            elif now_s - self._step_start_s > self.config.step_timeout_s:
                self._retry(now_s)
        elif state == ClientState.CONFIRMING:
            self._send_torque(0.0)
            if self._hb_since_step:
                if self.axis_state == AxisState.CLOSED_LOOP_CONTROL and not self.axis_error:
                    self.state = ClientState.RUNNING
                    return
                if self.axis_error:
                    self._retry(now_s)
                    return
            if now_s - self._step_start_s > self.config.step_timeout_s:
                self._retry(now_s)
        elif state == ClientState.STOPPING:
            if self._hb_since_step and self.axis_state == AxisState.IDLE:
                self.state = ClientState.STOPPED
            elif now_s - self._step_start_s > self.config.step_timeout_s:
                self._request_state(AxisState.IDLE)
                self._begin_step(now_s)

    def _configure(self, now_s: float) -> None:
        self._send(self._mode.message)
        self._send(self._limits.message)
        self._send_torque(0.0)
        self._request_state(AxisState.CLOSED_LOOP_CONTROL)
        self.state = ClientState.CONFIRMING
        self._begin_step(now_s)

    def _retry(self, now_s: float) -> None:
        self.attempts += 1
        if self.attempts > self.config.retries:
            self.state = ClientState.FAILED
            self.fault_bits |= FAULT_DRIVE_ERROR
            self.request_error_details()
            return
        self.clear_errors()
        self.state = ClientState.CLEARING
        self._begin_step(now_s)

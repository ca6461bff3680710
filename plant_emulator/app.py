"""The emulator process: plant + two ODrive axes + IMU + rider on the bus, real time or lockstep.

Per sample k (one control period): heartbeats when due (every 100 ms), encoder estimates of both
axes, IMU TX1–TX3 (TX3 completes the sample), rider command every 20 ms, plant truth every 50 ms.

* ``lockstep``: the emulator is the clock, started when the controller is heard (its
  CTRL_STATUS). After publishing sample k it waits until the controller's cycle k is over,
  then integrates one period. The controller's sync trigger says so: a cycle that does not
  end with the control law's Set_Input_Torque pair ends with a CTRL_STATUS whose CYCLE_CNT is
  k (mod 4096), the acknowledgement; so does its first torque cycle (STATE RUNNING). Until
  that RUNNING acknowledgement (the stand, the bring-up, the release sample) only an
  acknowledgement ends a sample; after it, a Set_Input_Torque from every axis in closed loop
  does too. Nothing here depends on how long the controller takes: a slow controller gives the
  same run.
  ``lockstep_timeout_s`` bounds the wait (after 3 misses in a row ``stand_step_s``); a command
  that does not come is what a real drive would see: the setpoint is held and the drive's
  watchdog (in simulated time) expires.
* ``realtime``: absolute deadlines on time.monotonic (next += period); frames received until the
  deadline are applied at once (torque "as it arrives"), the physics advances one period per
  deadline; missed periods are integrated back to back and counted (``late_steps``).

The stand: held upright until a heartbeat reporting CLOSED_LOOP_CONTROL has gone out for both
axes (the controller goes RUNNING on it and its next torque is the control law's), then released
at the scenario's initial state with the sample of that very step.
"""

from __future__ import annotations

import json
import logging
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can

from etwrv_can.codec import Codec
from etwrv_can.ids import CTRL_STATUS_ID, LifeState
from etwrv_can.link import DRIVE_TO_HOST
from etwrv_can.odrive import AxisState, Cmd
from plant_emulator.dynamics import PITCH_RAD, V_M_S, YAW_RAD
from plant_emulator.fault_injector import FaultInjector
from plant_emulator.faults import FaultSpec
from plant_emulator.imu_tx import ImuTx
from plant_emulator.plant_sim import TRACE_COLUMNS, PlantSim
from plant_emulator.rider_tx import RiderTx, TruthTx
from plant_emulator.scenario import Scenario

LOG = logging.getLogger(__name__)

MODES = ("realtime", "lockstep")
_DRIVE_TO_HOST = frozenset(int(c) for c in DRIVE_TO_HOST)
HEARTBEAT_PERIOD_S = 0.1
RIDER_PERIOD_S = 0.02
TRUTH_PERIOD_S = 0.05  # a debug frame: 20 Hz keeps it off the control traffic's margin
MAX_CATCH_UP_S = 0.02  # real time: a stall longer than this pauses the plant


@dataclass(frozen=True)
class EmulatorConfig:
    """Settings of the emulator process (the CLI fills them)."""

    mode: str = "realtime"
    nodes: tuple[int, int] = (0, 1)
    directions: tuple[int, int] = (1, 1)
    watchdog_timeout_s: float = 0.1
    # Wall time the emulator waits for the controller's cycle before stepping without it: long
    # enough that a loaded host's stall of a process (0.5 s was exceeded at load 20 on the 2-core
    # VM, and the run was no longer deterministic) does not change a lockstep run; after 3
    # misses in a row it steps every stand_step_s, so a dead controller costs 3 waits once.
    lockstep_timeout_s: float = 2.0
    stand_step_s: float = 0.002
    stand_timeout_s: float = 30.0
    duration_s: float | None = None
    send_truth: bool = True
    tail_s: float = 0.0  # keep publishing after the scenario (tests of the controller's end)
    announce_release: bool = False  # one stdout line at the release (etwrv's process faults)

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        if self.nodes[0] == self.nodes[1]:
            raise ValueError("the two node IDs must differ")


def apply_realtime_priority(priority: int = 40) -> str:
    """SCHED_FIFO for the real-time mode where permitted; returns what was not permitted.

    One step below the controller's 50, so that on a busy machine the controller runs first.
    """
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as exc:
        LOG.info("real-time set-up: SCHED_FIFO not permitted (%s)", exc)
        return f"SCHED_FIFO ({exc})"
    LOG.info("real-time set-up: SCHED_FIFO %d granted", priority)
    return ""


class EmulatorApp:
    """The wired-up emulator; ``run()`` returns the exit code."""

    def __init__(self, bus: can.BusABC, plan: Scenario, config: EmulatorConfig,
                 faults: Sequence[FaultSpec] = ()) -> None:
        self.bus = bus
        self.plan = plan
        self.config = config
        codec = Codec()
        self.sim = PlantSim(plan, codec, self._send, config.nodes, config.directions,
                            config.watchdog_timeout_s)
        self._lockstep = config.mode == "lockstep"
        self._sync = codec.frame("SIM_SYNC")  # contract 1: the lockstep sample marker
        self.rx_errors = 0  # frames the interface could not deliver (malformed datagrams)
        self._dead = [False, False]
        self.injector: FaultInjector | None = None
        if any(f.in_emulator for f in faults):
            self.injector = FaultInjector(
                faults, self.sim.dt_s, config.nodes, self._bus_send, self,
                self._lockstep, send_raw=self._raw_sender())
        self.imu_tx = ImuTx(codec)
        self.rider_tx = RiderTx(codec)
        self.truth_tx = TruthTx(codec)
        self.dt_s = self.sim.dt_s
        self.duration_s = config.duration_s if config.duration_s is not None else plan.duration_s
        self._torque_seen = [False, False]
        self._status = codec.frame("CTRL_STATUS")
        self._acked = False  # the controller acknowledged the current sample
        self._controller_running = False  # it said RUNNING: a torque pair ends a sample too
        self.last_frame_sim_s: list[float | None] = [None, None]
        self._hb_every = max(1, round(HEARTBEAT_PERIOD_S / self.dt_s))
        self._rider_every = max(1, round(RIDER_PERIOD_S / self.dt_s))
        self._truth_every = max(1, round(TRUTH_PERIOD_S / self.dt_s))
        self.sim_s = 0.0  # emulator clock (stand included): the axes' time base
        self.k = 0
        self.rows: list[list[float]] = []
        self.release_sim_s: float | None = None
        self.release_mono_s: float | None = None
        self.late_steps = 0
        self.stalls = 0
        self.max_behind_s = 0.0
        self.lockstep_timeouts = 0
        self.tx_errors = 0
        self.end_reason = ""
        self.stop_requested = False
        self.run_wall_s: float | None = None  # first sample to the last (lockstep: its speed)

    # ------------------------------------------------------------------ bus
    def _send(self, msg: can.Message) -> None:
        inj = self.injector
        if inj is not None and inj.intercepting:
            inj.on_send(msg, time.monotonic())
            return
        try:
            self.bus.send(msg)
        except can.CanError:
            self.tx_errors += 1

    def _bus_send(self, msg: can.Message) -> None:
        """Past the fault injector (its own output, SIM_SYNC)."""
        try:
            self.bus.send(msg)
        except can.CanError:
            self.tx_errors += 1

    def _raw_sender(self) -> Any:
        """udp_multicast: send a raw datagram to the group (python-can internals), else None."""
        multicast = getattr(self.bus, "_multicast", None)
        send = getattr(multicast, "send", None)
        return send if callable(send) else None

    def _recv(self, timeout_s: float) -> can.Message | None:
        """bus.recv that survives what the interface cannot decode (counted in rx_errors)."""
        try:
            return self.bus.recv(timeout_s)
        except can.CanError:
            self.rx_errors += 1
            return None

    # ------------------------------------------------------------------ fault hooks
    def fail_axis(self, side: int, axis_error: int) -> None:
        """drive_error: the axis reports the error and drops to IDLE (as ODrive does)."""
        axis = self.sim.axes[side]
        axis.axis_error |= axis_error
        axis.state = AxisState.IDLE
        axis.drive.enabled = False
        axis.drive.command(0.0)

    def set_axis_dead(self, side: int, dead: bool) -> None:
        """drive_dead: silent (the injector drops its frames) and IDLE; back: powered on."""
        self._dead[side] = dead
        if dead:
            self.fail_axis(side, 0)

    def set_push_nm(self, pitch_moment_nm: float) -> None:
        """push: an extra pitch moment on top of the scenario's disturbance (0 ends it)."""
        self.sim.set_pitch_moment_nm(pitch_moment_nm)

    def add_load_kg(self, mass_kg: float) -> None:
        """load: mass added to the chassis now (the plant keeps its state)."""
        self.sim.add_load_kg(mass_kg)

    def on_frame(self, msg: can.Message) -> None:
        """Take one received frame: a command to an axis, or the controller's CTRL_STATUS."""
        aid = msg.arbitration_id
        if aid == CTRL_STATUS_ID:
            self._on_status(msg)
            return
        if (aid & 0x1F) in _DRIVE_TO_HOST and not msg.is_remote_frame and len(msg.data) == 8:
            # A drive's own heartbeat, estimates or answer (udp_multicast loops our own frames
            # back; they are all 8 bytes): not a command, so it must not feed the watchdog.
            return
        for i, axis in enumerate(self.sim.axes):
            if self._dead[i] and aid >> 5 == self.config.nodes[i]:
                return  # drive_dead: nobody listens
            if axis.on_frame(msg, self.sim_s):
                self.last_frame_sim_s[i] = self.sim_s
                if aid & 0x1F == Cmd.SET_INPUT_TORQUE:  # the node may have moved
                    self._torque_seen[i] = True
                return

    def _on_status(self, msg: can.Message) -> None:
        """CTRL_STATUS: the lockstep acknowledgement of sample k (STATE not INIT, CYCLE_CNT k
        mod 4096; INIT is the controller announcing itself before its first sample)."""
        if not self._status.decode(msg.data):
            return
        state = self._status.values.STATE
        if state == LifeState.INIT:
            return
        if state == LifeState.RUNNING:
            self._controller_running = True
        acked_cycle = self._status.values.CYCLE_CNT
        if acked_cycle == self.k & 0xFFF:
            self._acked = True

    # ------------------------------------------------------------------ one sample
    def publish_sample(self) -> None:
        """Publish sample k (releasing the vehicle when both axes went closed loop)."""
        sim = self.sim
        k = self.k
        inj = self.injector
        if inj is not None:
            inj.begin_sample(k, sim.t_s if sim.released else None, time.monotonic())
        for axis in sim.axes:
            axis.poll(self.sim_s)  # watchdog, reboot
        if k % self._hb_every == 0:
            for axis in sim.axes:
                axis.publish_heartbeat()
            if not sim.released and sim.both_closed_loop:
                sim.release()
                self.release_sim_s = self.sim_s
                self.release_mono_s = time.monotonic()
                if self.config.announce_release:
                    print(f"released sample={k} mono_s={self.release_mono_s:.6f}", flush=True)
        for axis in sim.axes:
            axis.publish_estimates()
        sim.imu.sample(sim.vehicle)
        for msg in self.imu_tx.encode(sim.imu):  # TX1, TX2, TX3: TX3 completes the sample
            self._send(msg)
        t = sim.t_s
        if k % self._rider_every == 0:
            self._send(self.rider_tx.encode(
                self.plan.speed_cmd.value_at(t), self.plan.yaw_ref.value_at(t), True))
        if self.config.send_truth and k % self._truth_every == 0:
            st = sim.vehicle.state
            self._send(self.truth_tx.encode(st[PITCH_RAD], st[V_M_S], st[YAW_RAD]))
        if inj is not None:
            inj.end_sample(time.monotonic())
        if self._lockstep:  # contract 1: every frame of sample k is out
            self._sync.values.SAMPLE_CNT = k & 0xFFFFFFFF
            self._bus_send(self._sync.encode())
        self._torque_seen[0] = self._torque_seen[1] = False
        self._acked = False

    def finish_sample(self, mono_s: float) -> None:
        """Close sample k: one trace row, integrate one period, k + 1."""
        sim = self.sim
        if sim.released and sim.t_s < self.duration_s - 0.5 * self.dt_s:
            row = [float("nan")] * len(TRACE_COLUMNS)
            sim.trace_row(row, mono_s)
            self.rows.append(row)
        sim.advance()
        sim.note_idle(self.sim_s)
        self.k += 1
        self.sim_s = self.k * self.dt_s

    def _done(self) -> bool:
        sim = self.sim
        if self.stop_requested:
            return True
        if sim.released:
            return sim.t_s >= self.duration_s + self.config.tail_s - 0.5 * self.dt_s
        if self.sim_s > self.config.stand_timeout_s:
            self.end_reason = "controller never armed"
            return True
        return False

    # ------------------------------------------------------------------ modes
    def _wait_cycle(self, timeout_s: float) -> bool:
        """Wait until the controller's cycle for the current sample is over (module docstring):
        its acknowledgement, or once it is RUNNING a Set_Input_Torque from every axis in closed
        loop (none from an IDLE one: a dead controller does not slow the emulator down once the
        drives' watchdogs fired)."""
        deadline = time.monotonic() + timeout_s
        recv = self._recv
        axes = self.sim.axes
        seen = self._torque_seen
        closed = AxisState.CLOSED_LOOP_CONTROL
        while not (self._acked or (self._controller_running
                                   and (seen[0] or axes[0].state != closed)
                                   and (seen[1] or axes[1].state != closed))):
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                return False
            msg = recv(remaining)
            if msg is not None:
                self.on_frame(msg)
        return True

    def _drain(self) -> None:
        recv = self._recv
        msg = recv(0.0)
        while msg is not None:
            self.on_frame(msg)
            msg = recv(0.0)

    def _quiet(self, silence_s: float, limit_s: float = 0.5) -> None:
        """Take frames until the bus has been silent for ``silence_s`` (at most ``limit_s``).

        Re-aligns the lockstep pairing: afterwards every frame the controller sends answers a
        sample published later, so "both torques after sample k" are those of cycle k.
        """
        recv = self._recv
        end = time.monotonic() + limit_s
        while time.monotonic() < end:
            msg = recv(silence_s)
            if msg is None:
                return
            self.on_frame(msg)

    def _await_controller(self) -> bool:
        """Lockstep: hold the clock at sample 0 until the controller is heard on the bus.

        A controller with the sync trigger sends CTRL_STATUS while it waits for its first
        sample; before that it may not be listening yet, and the samples it missed would make
        its estimator start elsewhere (a lockstep run would not be repeatable). Meanwhile the
        axes send their heartbeats every 100 ms of wall time, as powered drives do (so that a
        "drives present" check, e.g. the compose healthcheck, sees them). Bounded by
        ``stand_timeout_s`` of wall time."""
        recv = self._recv
        now = time.monotonic()
        end = now + self.config.stand_timeout_s
        next_heartbeat = now
        while not self.stop_requested:
            now = time.monotonic()
            if now >= end:
                self.end_reason = "no controller on the bus"
                return False
            if now >= next_heartbeat:
                for axis in self.sim.axes:
                    axis.publish_heartbeat()
                next_heartbeat = now + HEARTBEAT_PERIOD_S
            msg = recv(max(0.0, min(end, next_heartbeat) - now))
            if msg is not None and msg.arbitration_id == CTRL_STATUS_ID:
                return True
        return False

    def run_lockstep(self) -> None:
        """The emulator is the clock (see the module docstring)."""
        cfg = self.config
        missed_in_a_row = 0
        if not self._await_controller():
            return
        start_s = time.monotonic()
        while not self._done():
            mono = time.monotonic()  # before publishing: the controller's cycle comes after it
            self.publish_sample()
            timeout = cfg.lockstep_timeout_s if missed_in_a_row < 3 else cfg.stand_step_s
            if self._wait_cycle(timeout):
                missed_in_a_row = 0
            else:
                self.lockstep_timeouts += 1
                missed_in_a_row += 1
                self._quiet(cfg.stand_step_s)
            self._drain()
            self.finish_sample(mono)
        self.run_wall_s = time.monotonic() - start_s

    def run_realtime(self) -> None:
        """Physics on its own clock, torque applied as it arrives."""
        recv = self._recv
        clock = time.monotonic
        period = self.dt_s
        inj = self.injector
        next_deadline = start_s = clock()
        while not self._done():
            mono = clock()
            self.publish_sample()
            next_deadline += period
            # Receive until the deadline; when late, still take what is already queued, so that
            # catch-up steps see the commands that arrived meanwhile (and feed the watchdog).
            while True:
                now = clock()
                remaining = next_deadline - now
                if inj is not None and inj.next_release_mono_s < next_deadline:
                    inj.release_due(now)  # frames held back by a delay fault
                    remaining = min(remaining, inj.next_release_mono_s - now)
                msg = recv(remaining if remaining > 0.0 else 0.0)
                if msg is not None:
                    self.on_frame(msg)
                elif clock() >= next_deadline:
                    break
            behind = clock() - next_deadline
            if behind > self.max_behind_s:
                self.max_behind_s = behind
            if behind > period:
                self.late_steps += 1
                if behind > MAX_CATCH_UP_S:
                    # A long stall: the plant pauses with the emulator (as in lockstep) instead
                    # of integrating the lost time back to back.
                    next_deadline = clock()
                    self.stalls += 1
            self.finish_sample(mono)
        self.run_wall_s = clock() - start_s

    def run(self) -> int:
        """Run the scenario; 0 when it played to the end, 3 when the controller never armed."""
        if self.config.mode == "lockstep":
            self.run_lockstep()
        else:
            self.run_realtime()
        for axis in self.sim.axes:
            axis.poll(self.sim_s)
        if not self.end_reason:
            self.end_reason = "end of scenario"
        return 0 if self.sim.released else 3

    # ------------------------------------------------------------------ results
    def write_outputs(self, out_dir: Path) -> None:
        """emulator_trace.csv (TRACE_COLUMNS) and emulator.json (summary)."""
        out_dir.mkdir(parents=True, exist_ok=True)
        with (out_dir / "emulator_trace.csv").open("w", encoding="utf-8") as fh:
            fh.write(",".join(TRACE_COLUMNS) + "\n")
            fault_i = TRACE_COLUMNS.index("fault")
            for row in self.rows:
                fh.write(",".join(
                    ("0" if i == fault_i else repr(v)) for i, v in enumerate(row)
                ) + "\n")
        (out_dir / "emulator.json").write_text(json.dumps(self.summary(), indent=1))
        if self.injector is not None:
            with (out_dir / "faults.log").open("w", encoding="utf-8") as fh:
                for e in self.injector.events:
                    fh.write(f"t_s={e['t_s']} sample={e['sample']} mono_s={e['mono_s']} "
                             f"{e['event']} {e['fault']} frames={e['frames']}\n")

    def summary(self) -> dict[str, Any]:
        """What happened, for the orchestrator and the tests."""
        sim = self.sim
        return {
            "mode": self.config.mode,
            "end_reason": self.end_reason,
            "samples": self.k,
            "run_wall_s": None if self.run_wall_s is None else round(self.run_wall_s, 6),
            "rows": len(self.rows),
            "release_sim_s": self.release_sim_s,
            "release_mono_s": self.release_mono_s,
            "idle_sim_s": sim.idle_times_s,
            "last_frame_sim_s": self.last_frame_sim_s,
            "axis_state": [AxisState(a.state).name for a in sim.axes],
            "axis_error": [int(a.axis_error) for a in sim.axes],
            "watchdog_timeout_s": self.config.watchdog_timeout_s,
            "late_steps": self.late_steps,
            "stalls": self.stalls,
            "max_behind_s": round(self.max_behind_s, 6),
            "lockstep_timeouts": self.lockstep_timeouts,
            "tx_errors": self.tx_errors,
            "rx_errors": self.rx_errors,
            "faults": [] if self.injector is None else self.injector.summary(),
            "fault_events": [] if self.injector is None else self.injector.events,
        }

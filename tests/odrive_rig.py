"""Test rig: OdriveClient(s) and OdriveAxisEmulator(s) talking over two python-can buses.

Runs on python-can's ``virtual`` interface (two Bus objects on one channel, in one process);
with TEST_SOCKETCAN=1 the same tests also run on SocketCAN vcan0. Time is simulated: every
``step`` advances ``t`` by ``dt_s`` (no wall clock anywhere).
"""

from __future__ import annotations

import os
import uuid

import can

from etwrv_can.codec import Codec
from etwrv_can.link import DRIVE_TO_HOST, controller_filters, emulator_filters
from firmware_py.odrive_client import OdriveClient, OdriveClientConfig
from firmware_py.signals import Measurements
from plant_emulator.drive import DriveModel, DriveParams
from plant_emulator.odrive_axis import OdriveAxisEmulator

CODEC = Codec()
_DRIVE_TO_HOST = frozenset(int(c) for c in DRIVE_TO_HOST)
INTERFACES = ["virtual"] + (["socketcan"] if os.environ.get("TEST_SOCKETCAN") == "1" else [])


def open_pair(interface: str, nodes: list[int]) -> tuple[can.BusABC, can.BusABC]:
    """(host bus, drive bus) on one channel, each with its side's receive filters."""
    channel = f"etwrv-{uuid.uuid4().hex}" if interface == "virtual" else "vcan0"
    host = can.Bus(interface=interface, channel=channel, can_filters=controller_filters(nodes))
    drive = can.Bus(interface=interface, channel=channel, can_filters=emulator_filters(nodes))
    return host, drive


class Rig:
    """Client(s) + emulator(s); ``step`` = one 2 ms cycle of both ends."""

    def __init__(self, interface: str = "virtual", directions: tuple[int, ...] = (1,),
                 watchdog_timeout_s: float = 0.1, calibrated: bool = True,
                 gear_ratio: float = 1.0) -> None:
        nodes = list(range(len(directions)))
        self.host_bus, self.drive_bus = open_pair(interface, nodes)
        self.meas = Measurements()
        self.drives: list[DriveModel] = []
        self.emus: list[OdriveAxisEmulator] = []
        self.clients: list[OdriveClient] = []
        for node, direction in zip(nodes, directions, strict=True):
            drive = DriveModel(DriveParams(direction=direction, gear_ratio=gear_ratio))
            self.drives.append(drive)
            self.emus.append(OdriveAxisEmulator(CODEC, node, drive, self.drive_bus.send,
                                                watchdog_timeout_s=watchdog_timeout_s,
                                                calibrated=calibrated))
            cfg = OdriveClientConfig(node_id=node, side="left" if node == 0 else "right",
                                     direction=direction, gear_ratio=gear_ratio)
            self.clients.append(OdriveClient(CODEC, cfg, self.meas, self.host_bus.send))
        self.t = 0.0
        self.wheel_rel_angle_rad = [0.0] * len(nodes)
        self.host_rx: list[can.Message] = []
        self.drive_rx: list[can.Message] = []

    @property
    def client(self) -> OdriveClient:
        return self.clients[0]

    @property
    def emu(self) -> OdriveAxisEmulator:
        return self.emus[0]

    def pump_host(self) -> None:
        while (msg := self.host_bus.recv(timeout=0.0)) is not None:
            self.host_rx.append(msg)
            for c in self.clients:
                c.on_frame(msg, self.t)

    def pump_drive(self) -> None:
        while (msg := self.drive_bus.recv(timeout=0.0)) is not None:
            self.drive_rx.append(msg)
            for e in self.emus:
                e.on_frame(msg, self.t)

    def step(self, torque_nm: float | None = 0.0, dt_s: float = 0.002, host: bool = True,
             drive: bool = True) -> None:
        """One cycle. ``torque_nm`` None = the host sends no torque; host/drive False = silent."""
        self.t += dt_s
        if drive:
            for e in self.emus:
                e.poll(self.t)
        self.pump_host()
        if host:
            for c in self.clients:
                c.poll(self.t)
                if torque_nm is not None:
                    c.set_torque(torque_nm)
        self.pump_drive()
        self.torques = []
        for e, angle in zip(self.emus, self.wheel_rel_angle_rad, strict=True):
            self.torques.append(e.update(dt_s))
            e.measure(angle, dt_s)

    def run(self, seconds: float, **kw: object) -> None:
        for _ in range(round(seconds / 0.002)):
            self.step(**kw)  # type: ignore[arg-type]

    def bring_up(self, max_s: float = 2.0) -> None:
        for _ in range(round(max_s / 0.002)):
            self.step()
            if all(c.running for c in self.clients):
                return
        raise AssertionError(f"bring-up failed: {[c.state.name for c in self.clients]}")

    def close(self) -> None:
        self.host_bus.shutdown()
        self.drive_bus.shutdown()


class ThreadedAxis:
    """One emulated axis on its own bus, driven in real time by a small loop in a thread.

    For clients that block or run their own event loop (third-party ODrive libraries): every
    ``dt_s`` of wall time the loop hands the received frames to the axis, polls it (heartbeat,
    estimates, watchdog), advances the drive and turns a free wheel of inertia
    ``inertia_kg_m2`` with the applied torque, whose angle the encoder then measures.
    """

    def __init__(self, bus: can.BusABC, node_id: int = 0, watchdog_timeout_s: float = 0.5,
                 encoder_period_s: float = 0.01, inertia_kg_m2: float = 0.05,
                 dt_s: float = 0.002) -> None:
        import threading

        self.bus = bus
        self.drive = DriveModel(DriveParams())
        self.emu = OdriveAxisEmulator(CODEC, node_id, self.drive, bus.send,
                                      encoder_period_s=encoder_period_s,
                                      watchdog_timeout_s=watchdog_timeout_s)
        self.lock = threading.Lock()  # hold it to read or change the axis from the test
        self._inertia = inertia_kg_m2
        self._dt = dt_s
        self.angle_rad = 0.0
        self.rate_rad_s = 0.0
        self.received: list[can.Message] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="emulated-axis", daemon=True)

    def __enter__(self) -> ThreadedAxis:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.bus.shutdown()

    def _run(self) -> None:
        import time

        t0 = time.monotonic()
        next_s = t0
        while not self._stop.is_set():
            next_s += self._dt
            while (msg := self.bus.recv(timeout=max(0.0, next_s - time.monotonic()))) is not None:
                if (msg.arbitration_id & 0x1F in _DRIVE_TO_HOST and not msg.is_remote_frame
                        and len(msg.data) == 8):
                    continue  # our own answer looped back by udp_multicast (as plant_emulator)
                with self.lock:
                    self.received.append(msg)
                    self.emu.on_frame(msg, time.monotonic() - t0)
                if time.monotonic() >= next_s:
                    break
            with self.lock:
                self.emu.poll(time.monotonic() - t0)
                torque = self.emu.update(self._dt)
                self.rate_rad_s += torque / self._inertia * self._dt
                self.angle_rad += self.rate_rad_s * self._dt
                self.emu.measure(self.angle_rad, self._dt)

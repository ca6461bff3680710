"""Record the whole bus of a run to a log file that python-can and cantools read.

The format follows the file name, as python-can's ``can.Logger`` chooses it: ``.log`` is the
candump text format (the default: ``cantools decode`` and ``candump``-style tools read it),
``.asc`` Vector ASCII, ``.blf`` Vector binary. The recorder runs in a thread of the orchestrating
process with its own bus handle, so it hears every frame both processes send.

Timestamps: a realtime run keeps the wall time of reception. A lockstep run (``sample_period_s``
given) is stamped with scenario time instead: sample k at k × period, and every frame with its
sample's time, so ``can.player`` replays it at the speed of the vehicle and ``cantools plot``
shows scenario time. The recorder finds the samples in the emulator's publishing order
(plant_emulator/app.py ``publish_sample``): heartbeats when due, the encoder estimates, IMU
TX1-TX3 (TX3 completes the sample), rider and truth frames; then the controller's frames for that
sample. So a heartbeat, an estimate or an IMU TX1 after the TX3 of sample k opens sample k + 1.
Limit: an encoder-estimate answer to a remote request after TX3 would open a sample early (the
project's controller sends none).
"""

from __future__ import annotations

import socket
import threading
from collections import Counter
from pathlib import Path
from typing import Any

import can

from etwrv_can.ids import IMU_TX1_ID as _TX1_ID
from etwrv_can.ids import IMU_TX3_ID as _TX3_ID
from etwrv_can.odrive import Cmd

_OPENING_CMDS = (Cmd.HEARTBEAT, Cmd.GET_ENCODER_ESTIMATES)


class BusRecorder:
    """A thread that writes every received frame to ``path`` until :meth:`stop`."""

    def __init__(self, bus: can.BusABC, path: str | Path,
                 sample_period_s: float | None = None) -> None:
        if sample_period_s is not None and not sample_period_s > 0.0:
            raise ValueError(f"sample_period_s must be > 0, got {sample_period_s!r}")
        self.path = Path(path)
        self.sample_period_s = sample_period_s
        self.sample = 0  # lockstep: the sample the last frame belonged to
        self._tx3_seen = False
        self._bus = bus
        self.receive_buffer_bytes = _enlarge_receive_buffer(bus)
        self._writer: Any = can.Logger(str(self.path))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="bus-recorder", daemon=True)
        self.frames = 0
        self._by_id: Counter[int] = Counter()
        self.error: BaseException | None = None

    def start(self) -> None:
        """Start recording."""
        self._thread.start()

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                msg = self._bus.recv(0.05)
                if msg is not None:
                    if self.sample_period_s is not None:
                        msg.timestamp = self.stamp(msg.arbitration_id)
                    self._writer.on_message_received(msg)
                    self.frames += 1
                    self._by_id[msg.arbitration_id] += 1
        except Exception as exc:  # reported by stop(); the run goes on without a log
            self.error = exc

    def stamp(self, arbitration_id: int) -> float:
        """Lockstep: the scenario time of the next frame (module docstring); updates the sample."""
        period = self.sample_period_s
        assert period is not None
        opens = arbitration_id == _TX1_ID or (
            arbitration_id < _TX1_ID and arbitration_id & 0x1F in _OPENING_CMDS)
        if opens and self._tx3_seen:
            self.sample += 1
            self._tx3_seen = False
        elif arbitration_id == _TX3_ID:
            self._tx3_seen = True
        return self.sample * period

    def stop(self) -> int:
        """Stop, flush and close the log; return the number of frames written."""
        self._stop.set()
        self._thread.join(timeout=5.0)
        self._writer.stop()
        return self.frames

    def frames_of(self, arbitration_id: int) -> int:
        """Frames recorded so far with this arbitration ID (for a progress display)."""
        return self._by_id[arbitration_id]

    def close_bus(self) -> None:
        """Shut the recorder's bus handle down (after :meth:`stop`)."""
        self._bus.shutdown()


def _enlarge_receive_buffer(bus: can.BusABC, size_bytes: int = 4 << 20) -> int | None:
    """Give a udp_multicast recorder a large socket buffer (it drops frames when it falls
    behind: ~256 frames fit the default). Uses python-can internals (``_multicast._socket``)
    when present; returns the buffer size granted, or None when not applicable."""
    sock = getattr(getattr(bus, "_multicast", None), "_socket", None)
    if not isinstance(sock, socket.socket):
        return None
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, size_bytes)
    except OSError:
        return None
    return int(sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF))

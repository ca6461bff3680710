"""``FrameIO``: the two calls a protocol end needs from a bus (send, recv), as a Protocol.

``can.BusABC`` satisfies it, and so does any fake with those two methods (a test's list, an
in-process queue): the firmware and the emulator type their bus as ``FrameIO`` wherever they only
send and receive, so that a test double needs no ``type: ignore`` and nothing else of python-can's
bus (filters, state, shutdown) is assumed.
"""

from __future__ import annotations

from typing import Protocol

import can


class FrameIO(Protocol):
    """Send and receive CAN frames (``can.BusABC`` is one)."""

    def send(self, msg: can.Message, /) -> None:
        """Queue one frame for transmission; raises ``can.CanError`` when it cannot."""

    def recv(self, timeout: float, /) -> can.Message | None:
        """The next frame, or None after ``timeout`` seconds."""

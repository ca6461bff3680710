"""Controller-status frame builder (CTRL_STATUS). I/O-free, real-time safe.

``StatusTx.encode(state, fault_bits, cycle, overruns, pitch_rad, speed_m_s, tiltback)`` -> the
reused frame. ``state``: 0 INIT, 1 ARMING, 2 RUNNING, 3 SAFE, 4 FAULT, 5 STOPPING, 6 DEGRADED
(the DBC value table: etwrv_can.ids.LifeState). ``fault_bits``: the FAULT_* bits of
firmware_py.signals. ``tiltback``: the TILTBACK status bit (firmware_py/tiltback.py acting).
``cycle`` goes out modulo 4096, ``overruns`` saturates at its field's maximum (127), pitch
(±2.047 rad, 1 mrad) and speed (±20.47 m/s, 1 cm/s) saturate to their fields; NaN goes out as 0.
"""

from __future__ import annotations

import can

from etwrv_can.codec import Codec


class StatusTx:
    """Builds CTRL_STATUS frames."""

    def __init__(self, codec: Codec) -> None:
        self._fc = codec.frame("CTRL_STATUS")
        sig = codec.database.get_message_by_name("CTRL_STATUS").get_signal_by_name(
            "OVERRUN_CNT")
        self.overrun_max = (1 << sig.length) - 1

    def encode(self, state: int, fault_bits: int, cycle: int, overruns: int, pitch_rad: float,
               speed_m_s: float, tiltback: bool = False) -> can.Message:
        """Fill and return the reused status frame."""
        v = self._fc.values
        v.STATE = state
        v.FAULT_CODE = fault_bits & 0xFFFF
        v.CYCLE_CNT = cycle & 0xFFF
        v.OVERRUN_CNT = overruns if overruns < self.overrun_max else self.overrun_max
        v.TILTBACK = 1 if tiltback else 0
        v.EST_PITCH = pitch_rad
        v.EST_SPEED = speed_m_s
        return self._fc.encode()

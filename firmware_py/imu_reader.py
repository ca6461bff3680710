"""IMU end on the controller side: validate the three MM7.10-layout frames and assemble one
sample into ``Measurements``. I/O-free; never raises on bad input.

Sensor errors, per frame, in this order, each counted by name and the frame dropped (these, and
only these, feed the safety logic's error budget, ``errors_total``): ``bad_dlc`` (length != 8),
``bad_crc`` (CRC-8/SAE-J1850 over bytes 0..6 != byte 7), ``bad_status`` (a status nibble != 0),
``out_of_range`` (a raw value outside the DBC range, e.g. 0xFFFF "not available").

Timing anomalies, counted apart (``timing_total``; never an error): the frames of one sample
are assembled by MSG_CNT in ``ASSEMBLY_SLOTS`` slots, so reordered frames of interleaved
samples still make their samples; ``duplicate`` (a frame of a sample already held), ``late``
(a frame of a sample older than the newest accepted, within ``counter_window_s`` of it; beyond
that window the 4-bit counter is ambiguous and a frame counts as new), ``repeated_counter`` (the
MSG_CNT of the newest accepted sample again: a frozen sensor), ``abandoned`` (a partly
assembled sample pushed out by a newer one), ``skewed`` (a complete sample whose frames arrived
more than ``max_skew_s`` apart: still used, its values belong together). Only a complete sample
newer than the last one reaches ``Measurements`` (rad/s, m/s², ISO 8855 axes exactly as on the
bus); ``sample_seq`` then increments and ``sample_stamp_s`` is the arrival time of its last
frame.

Age (``sample_period_s`` given: the sensor's own period): the sensor is periodic, so a sample's
measurement time is the previous one's plus MSG_CNT's advance times the period. The advance is
known modulo 16; the reader takes the largest advance that is not later than the arrival (the
freshest reading consistent with causality: right for any gap, and for a delay of up to 15
periods, 30 ms at 500 Hz; a longer delay aliases by 16 periods, docs/safety.md). The estimate
never runs ahead of the arrival and creeps forward by ``clock_tolerance`` (a sensor clock slower
than ours) so it re-anchors on every on-time sample. The arrival (``receive_stamps``, where
``now_s`` is a real clock) is the frame's receive time stamp (python-can's
``Message.timestamp``: the kernel's on SocketCAN and udp_multicast) on our clock (the two
clocks read back to back, so that a preemption after the hand-over does not date the frame
early) when it is plausible (under ``ARRIVAL_LAG_PLAUSIBLE_S`` old), else the time the loop
handed the frame over.
A backlog read in one burst (after start-up or a stall) would otherwise anchor the estimate at
the read, later than the measurement by up to the backlog's length, and the next counter jump
could alias by 16 periods and leave every later sample looking old for the rest of the run
(docs/safety.md, "Late samples"). A silence of a counter cycle (16 periods) or more after which
no whole number of periods fits the arrival within half a period is a moved sensor time base (a
sensor paused or restarted; the emulator pauses its plant and its sensor after a stall of more
than 20 ms): the reader re-anchors on that sample (``regrid``, a timing anomaly) instead of
taking it for 16 lost samples and a delay at once, which would leave every later sample looking
old (measured in real time before this: ages of 17 ms for the rest of a run, every sample
carried forward, the predictor's disturbance no longer learnt). ``sample_age_s`` = the hand-over
− the measurement time of the newest accepted sample: about 0 for an on-time stream read
promptly, the delay for a delayed one, plus our own lateness in reading it. A sample older than
``max_age_s`` is not used (``too_old``, a timing anomaly: the ride-through predicts instead); a
used sample older than half a period is counted ``aged`` (the predictor carries it forward to
now, firmware_py/predictor.py).

Plausibility: a complete sample whose pitch rate changed faster than
``max_pitch_accel_rad_s2`` (about 6x what ±50 N·m and gravity can do to the chassis, 31 rad/s²)
since the last accepted one (over their measurement times, + ``pitch_rate_noise_rad_s``) is
dropped as ``implausible`` (a missing sample for the ride-through; after ``resync_after`` in a
row the next is taken).
Counter jumps are counted as ``missed_samples`` (informational). Remote frames on IMU IDs
are counted in ``remote`` and ignored. A sample replaced by a newer one before a cycle read it
(``mark_read``) is ``superseded`` (informational: its values were real and are still used):
``superseded`` (firmware_py.signals.SupersededSamples) holds how many and the mean of their
specific force, for the tilt filter's pull (firmware_py/control/estimator.py).

Partial samples: a cycle that finds no complete sample since its last read (at its deadline)
takes, with ``take_partial``, the newest sample within ``counter_window_s`` that has its TX2
(the x specific force, the accelerometer's tilt axis, and the roll rate): the values of a
missing TX1 (yaw rate, y specific force) or TX3 (pitch rate, z specific force) are the last
sample's, and ``pitch_rate_held`` says the pitch rate is (the predictor then replaces it by
its prediction, firmware_py/predictor.py). Counted ``partial_samples`` (informational; lost
frames are not sensor errors). Its age is that of a sample completed by its newest frame. A
missing frame of it that arrives afterwards was late, not lost: it counts ``late``, its values
become the ones the next partial sample holds, and for ``partial_holdoff_s`` no partial sample
is taken, so a delayed or skewed stream (TX3 two periods after TX1, say) is read as whole
samples, carried forward over their age, and never as a run of partial ones. With frames lost
independently, the tilt filter then misses a sample only when TX2 is lost.

Real-time safe after construction: ``on_frame`` allocates nothing of ours.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import can

from etwrv_can.codec import Codec
from etwrv_can.crc import crc8_sae_j1850
from etwrv_can.ids import IMU_TX1_ID, IMU_TX2_ID, IMU_TX3_ID
from firmware_py.signals import Measurements, SupersededSamples

G_STANDARD = 9.80665
RAD_PER_DEG = math.pi / 180.0
REJECTIONS = ("bad_dlc", "bad_crc", "bad_status", "out_of_range")
TIMING = ("duplicate", "late", "repeated_counter", "abandoned", "skewed", "aged", "too_old",
          "regrid")
COUNTER_MODULO = 16  # MSG_CNT is 4 bits
ASSEMBLY_SLOTS = 4  # samples assembled at once (slot = MSG_CNT mod 4)
# A frame's receive time stamp counts as its arrival when it is this recent or less (an
# interface without kernel time stamps, a replayed log, an in-memory queue: the read time).
ARRIVAL_LAG_PLAUSIBLE_S = 1.0


class ImuReader:
    """Assembles IMU samples from TX1/TX2/TX3 (see the module docstring)."""

    def __init__(self, codec: Codec, meas: Measurements, max_skew_s: float = 0.0015,
                 counter_window_s: float = 0.008, max_pitch_accel_rad_s2: float = 200.0,
                 pitch_rate_noise_rad_s: float = 0.2, resync_after: int = 5,
                 sample_period_s: float | None = None, max_age_s: float = math.inf,
                 clock_tolerance: float = 2e-4, receive_stamps: bool = False,
                 partial_holdoff_s: float = 0.1,
                 wall_clock: Callable[[], float] = time.time,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if not (math.isfinite(max_skew_s) and max_skew_s > 0.0):
            raise ValueError(f"max_skew_s must be finite and > 0, got {max_skew_s!r}")
        if not (math.isfinite(counter_window_s) and counter_window_s > 0.0):
            raise ValueError(f"counter_window_s must be finite and > 0, got {counter_window_s!r}")
        if sample_period_s is not None and not (math.isfinite(sample_period_s)
                                                and sample_period_s > 0.0):
            raise ValueError(f"sample_period_s must be finite and > 0, got {sample_period_s!r}")
        if not max_age_s > 0.0:
            raise ValueError(f"max_age_s must be > 0, got {max_age_s!r}")
        if not (math.isfinite(clock_tolerance) and 0.0 <= clock_tolerance < 0.1):
            raise ValueError(f"clock_tolerance must be in [0, 0.1), got {clock_tolerance!r}")
        if not (math.isfinite(partial_holdoff_s) and partial_holdoff_s >= 0.0):
            raise ValueError(f"partial_holdoff_s must be finite and >= 0, "
                             f"got {partial_holdoff_s!r}")
        self.partial_holdoff_s = partial_holdoff_s
        self._meas = meas
        self.sample_period_s = sample_period_s
        self.max_age_s = max_age_s
        self.clock_tolerance = clock_tolerance
        # Receive time stamps as arrivals: only where ``now_s`` is a real clock (not lockstep's
        # sample clock); ``wall_clock`` is the stamps' clock (python-can's: time.time), ``clock``
        # the one ``now_s`` is read from (the loop's: time.monotonic).
        self.receive_stamps = receive_stamps
        self._wall_clock = wall_clock
        self._clock = clock
        self.sample_age_s = 0.0  # of the newest accepted sample (see the module docstring)
        self.sample_time_s = -math.inf  # its estimated measurement time
        self.aged = 0
        self.too_old = 0
        self.regrid = 0
        self.max_pitch_accel_rad_s2 = max_pitch_accel_rad_s2
        self.pitch_rate_noise_rad_s = pitch_rate_noise_rad_s
        self.resync_after = resync_after
        self.implausible = 0
        self._implausible_run = 0
        self.pitch_rate_rad_s = 0.0  # of the last accepted sample
        self.max_skew_s = max_skew_s
        self.counter_window_s = counter_window_s
        self._fc = (codec.frame("IMU_TX1"), codec.frame("IMU_TX2"), codec.frame("IMU_TX3"))
        for fc, fid in zip(self._fc, (IMU_TX1_ID, IMU_TX2_ID, IMU_TX3_ID), strict=True):
            if fc.arbitration_id != fid:
                raise ValueError(f"{fc.layout.name}: DBC ID {fc.arbitration_id:#x} != {fid:#x}")
        # Sensor errors (REJECTIONS), timing anomalies (TIMING), informational counters.
        self.bad_dlc = 0
        self.bad_crc = 0
        self.bad_status = 0
        self.out_of_range = 0
        self.duplicate = 0
        self.late = 0
        self.repeated_counter = 0
        self.abandoned = 0
        self.skewed = 0
        self.missed_samples = 0
        self.superseded_samples = 0
        self.partial_samples = 0
        self._partial_cnt = -1  # MSG_CNT of the last sample if take_partial took it
        self._partial_missing = 0  # the frames it lacked (bit i: TX(i+1))
        self._partial_holdoff_until_s = -math.inf
        # The last sample's values (yaw/-/pitch rate, y/-/z specific force), for a partial one.
        self._last_rate = [0.0, 0.0, 0.0]
        self._last_acc = [0.0, 0.0, 0.0]
        self.pitch_rate_held = False  # the newest sample lacked TX3 (take_partial)
        self.remote = 0
        self.frames_ok = 0
        # Samples being assembled, one slot per MSG_CNT mod ASSEMBLY_SLOTS.
        n = ASSEMBLY_SLOTS
        self._slot_cnt = [-1] * n
        self._slot_have = [0] * n
        self._slot_first_s = [0.0] * n
        self._slot_last_s = [0.0] * n  # arrival of the newest frame (take_partial's age)
        self._slot_last_now_s = [0.0] * n  # its hand-over
        self._slot_rate = [[0.0, 0.0, 0.0] for _ in range(n)]  # yaw (z), roll (x), pitch (y)
        self._slot_acc = [[0.0, 0.0, 0.0] for _ in range(n)]  # ay, ax, az in m/s²
        # Samples written but not yet read by a cycle, beyond the newest (see mark_read).
        self.superseded = SupersededSamples()
        self._read_seq = 0
        # Last accepted sample.
        self.sample_seq = 0
        self.sample_stamp_s = -math.inf
        self.last_counter = -1
        self.temperature_c = math.nan
        self.hw_index = -1

    @property
    def errors_total(self) -> int:
        """Sum of the sensor errors (what the safety logic budgets)."""
        return self.bad_dlc + self.bad_crc + self.bad_status + self.out_of_range

    @property
    def timing_total(self) -> int:
        """Sum of the timing anomalies (counted apart, never an error)."""
        return (self.duplicate + self.late + self.repeated_counter + self.abandoned
                + self.skewed + self.aged + self.too_old + self.regrid)

    @property
    def rejected(self) -> int:
        """Same as ``errors_total`` (the name firmware_py.app reads)."""
        return self.errors_total

    @property
    def samples(self) -> int:
        """Same as ``sample_seq``: complete samples accepted so far."""
        return self.sample_seq

    def mark_read(self) -> None:
        """A cycle took the newest sample (and ``superseded``); a later sample starts anew."""
        self._read_seq = self.sample_seq

    def rejections(self) -> dict[str, int]:
        """The sensor-error counters by name (for statistics; allocates, not for the hot path)."""
        return {name: getattr(self, name) for name in REJECTIONS}

    def timing(self) -> dict[str, int]:
        """The timing-anomaly counters by name (for statistics; allocates)."""
        return {name: getattr(self, name) for name in TIMING}

    def on_frame(self, msg: can.Message, now_s: float) -> bool:
        """Take a frame; True when it carried an IMU ID (accepted or rejected)."""
        if msg.is_error_frame or msg.is_extended_id:
            return False
        arb = msg.arbitration_id
        if arb == IMU_TX1_ID:
            index = 0
        elif arb == IMU_TX2_ID:
            index = 1
        elif arb == IMU_TX3_ID:
            index = 2
        else:
            return False
        if msg.is_remote_frame:
            self.remote += 1
            return True
        data = msg.data
        fc = self._fc[index]
        if not fc.decode(data):  # checks the length (8) first
            self.bad_dlc += 1
            return True
        if crc8_sae_j1850(data) != data[7]:
            self.bad_crc += 1
            return True
        v = fc.values
        if index == 0:
            rate, rate_stat, acc, acc_stat = v.YAW_RATE, v.YAW_RATE_STAT, v.AY, v.AY_STAT
        elif index == 1:
            rate, rate_stat, acc, acc_stat = v.ROLL_RATE, v.ROLL_RATE_STAT, v.AX, v.AX_STAT
        else:
            rate, rate_stat, acc, acc_stat = v.PITCH_RATE, v.PITCH_RATE_STAT, v.AZ, v.AZ_STAT
        if rate_stat or acc_stat:
            self.bad_status += 1
            return True
        if not fc.in_range():
            self.out_of_range += 1
            return True
        self.frames_ok += 1
        arrival_s = now_s
        stamp = msg.timestamp
        if self.receive_stamps and stamp > 0.0:
            # The stamp on our clock, both clocks read here back to back: ``now_s`` was read
            # before this call, and a process preempted in between (a loaded host: 4-7 ms)
            # would otherwise date the frame that much too early, and the age estimate,
            # which never runs ahead of an arrival, would stay that much too old for seconds.
            mono = self._clock()
            wall = self._wall_clock()
            if self._clock() - mono < 1e-4:  # not preempted between the two reads
                lag = now_s - (stamp - (wall - mono))  # kernel receive time -> the hand-over
                if 0.0 <= lag < ARRIVAL_LAG_PLAUSIBLE_S:
                    arrival_s = now_s - lag
        self._assemble(index, v.MSG_CNT, rate, acc, now_s, arrival_s)
        if index == 0:
            self.temperature_c = v.TEMPERATURE
        elif index == 2:
            self.hw_index = v.HW_INDEX
        return True

    def _assemble(self, index: int, cnt: int, rate_deg_s: float, acc_g: float,
                  now_s: float, arrival_s: float) -> None:
        last = self.last_counter
        if last >= 0:
            ahead = (cnt - last) & 0xF
            if ahead == 0:
                if cnt == self._partial_cnt and self._partial_missing & (1 << index):
                    self.late += 1  # a frame a partial sample was taken without: not lost
                    self._partial_missing &= ~(1 << index)
                    self._last_rate[index] = rate_deg_s * RAD_PER_DEG
                    self._last_acc[index] = acc_g * G_STANDARD
                    self._partial_holdoff_until_s = now_s + self.partial_holdoff_s
                else:
                    self.repeated_counter += 1  # frozen sensor: never a new sample
                return
            if ahead >= 8 and now_s - self.sample_stamp_s < self.counter_window_s:
                self.late += 1  # older than the newest sample: the newest wins
                return
        slot = cnt & (ASSEMBLY_SLOTS - 1)
        bit = 1 << index
        have = self._slot_have[slot]
        if have and self._slot_cnt[slot] != cnt:
            self.abandoned += 1  # a partly assembled older sample gives way
            have = 0
        elif have & bit:
            self.duplicate += 1
            return
        if not have:
            self._slot_cnt[slot] = cnt
            self._slot_first_s[slot] = now_s
        have |= bit
        self._slot_rate[slot][index] = rate_deg_s * RAD_PER_DEG
        self._slot_acc[slot][index] = acc_g * G_STANDARD
        self._slot_last_s[slot] = arrival_s
        self._slot_last_now_s[slot] = now_s
        if have != 0b111:
            self._slot_have[slot] = have
            return
        self._slot_have[slot] = 0
        self._accept(slot, cnt, now_s, arrival_s, False)

    def take_partial(self, now_s: float) -> bool:
        """No complete sample since the last read (a cycle at its deadline): take the newest
        sample that has its TX2 (the module docstring, "Partial samples"), counted
        ``partial_samples``. True when one was taken. At 5 % frame loss a whole sample is lost
        with 1 - 0.95³ = 14 %, its TX2 with 5 %."""
        if (self.sample_seq == 0 or self.sample_seq != self._read_seq
                or now_s < self._partial_holdoff_until_s):
            return False
        best = -1
        best_ahead = 0
        last = self.last_counter
        slot = 0
        while slot < ASSEMBLY_SLOTS:
            if (self._slot_have[slot] & 0b010
                    and now_s - self._slot_first_s[slot] < self.counter_window_s):
                ahead = (self._slot_cnt[slot] - last) & 0xF
                if 0 < ahead < 8 and ahead > best_ahead:
                    best = slot
                    best_ahead = ahead
            slot += 1
        if best < 0:
            return False
        have = self._slot_have[best]
        self._slot_have[best] = 0
        rate = self._slot_rate[best]
        acc = self._slot_acc[best]
        if not have & 0b001:
            rate[0] = self._last_rate[0]
            acc[0] = self._last_acc[0]
        if not have & 0b100:
            rate[2] = self._last_rate[2]
            acc[2] = self._last_acc[2]
        seq = self.sample_seq
        self._accept(best, self._slot_cnt[best], self._slot_last_now_s[best],
                     self._slot_last_s[best], True)
        if self.sample_seq == seq:
            return False
        self.partial_samples += 1
        self._partial_cnt = self.last_counter
        self._partial_missing = 0b111 & ~have
        self.pitch_rate_held = not have & 0b100
        return True

    def _accept(self, slot: int, cnt: int, now_s: float, arrival_s: float,
                partial: bool) -> None:
        """A sample assembled in ``slot`` (``partial``: taken by take_partial, its missing
        values filled in): the plausibility check, its age, then ``Measurements``."""
        last = self.last_counter
        rate = self._slot_rate[slot]
        meas_s = self._measurement_time(0 if last < 0 else (cnt - last) & 0xF, arrival_s)
        if self.sample_seq and self._implausible_run < self.resync_after:
            # Over the larger of the measurement and arrival intervals (lenient both ways).
            elapsed = meas_s - self.sample_time_s
            if elapsed < now_s - self.sample_stamp_s:
                elapsed = now_s - self.sample_stamp_s
            step = self.max_pitch_accel_rad_s2 * elapsed + self.pitch_rate_noise_rad_s
            change = rate[2] - self.pitch_rate_rad_s
            if change > step or change < -step:
                self.implausible += 1
                self._implausible_run += 1
                return
        self._implausible_run = 0
        if not partial and now_s - self._slot_first_s[slot] > self.max_skew_s:
            self.skewed += 1  # late frames, values still of one sample: used
        if last >= 0:
            self.missed_samples += (cnt - last - 1) & 0xF
        self.last_counter = cnt
        self._partial_cnt = -1
        age = now_s - meas_s
        self.sample_time_s = meas_s
        if age > self.max_age_s:
            self.too_old += 1  # too old to carry forward: ride through on the prediction
            return
        if self.sample_period_s is not None and age > 0.5 * self.sample_period_s:
            self.aged += 1
        self.sample_age_s = age
        acc = self._slot_acc[slot]
        self.pitch_rate_rad_s = rate[2]
        m = self._meas
        sup = self.superseded
        if self.sample_seq != self._read_seq:  # the sample in ``m`` never reached a cycle
            n = sup.n + 1
            sup.accel_x_m_s2 += (m.accel_x_m_s2 - sup.accel_x_m_s2) / n
            sup.accel_z_m_s2 += (m.accel_z_m_s2 - sup.accel_z_m_s2) / n
            sup.n = n
            self.superseded_samples += 1
        else:
            sup.n = 0
        last_rate = self._last_rate
        last_acc = self._last_acc
        last_rate[0] = rate[0]
        last_rate[2] = rate[2]
        last_acc[0] = acc[0]
        last_acc[2] = acc[2]
        self.pitch_rate_held = False
        m.gyro_z_rad_s = rate[0]
        m.gyro_x_rad_s = rate[1]
        m.gyro_y_rad_s = rate[2]
        m.accel_y_m_s2 = acc[0]
        m.accel_x_m_s2 = acc[1]
        m.accel_z_m_s2 = acc[2]
        self.sample_seq += 1
        self.sample_stamp_s = now_s

    def _measurement_time(self, ahead: int, arrival_s: float) -> float:
        """The measurement time of a sample whose MSG_CNT advanced by ``ahead`` and whose last
        frame arrived at ``arrival_s`` (module docstring, "Age"); the arrival time without a
        sensor period or a previous sample."""
        period = self.sample_period_s
        prev = self.sample_time_s
        if period is None or ahead == 0 or prev == -math.inf:
            return arrival_s
        # The largest advance ≡ ahead (mod 16) not later than the arrival (+ half a period).
        slack = (arrival_s - prev) / period + 0.5 - ahead
        elapsed = ahead + COUNTER_MODULO * (int(slack // COUNTER_MODULO) if slack > 0 else 0)
        meas_s = prev + elapsed * period * (1.0 + self.clock_tolerance)
        if meas_s > arrival_s:
            return arrival_s
        if elapsed >= COUNTER_MODULO and arrival_s - meas_s > 0.5 * period:
            # A silence of a counter cycle or more that no whole number of periods fits: the
            # sensor's time base moved (a paused or restarted sensor), not 16 lost samples
            # and a delay at once. Re-anchor here, or every later sample would look old.
            self.regrid += 1
            return arrival_s
        return meas_s

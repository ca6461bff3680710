"""Tilt-back: the speed command is capped smoothly near the torque or speed limit, released
after a quiet second; the cap never jumps and never goes negative."""

from __future__ import annotations

import itertools

import pytest

from firmware_py.signals import Commands
from firmware_py.tiltback import TiltBack, TiltBackConfig

DT = 0.002


def test_sustained_high_torque_caps_the_speed_command_smoothly() -> None:
    tb = TiltBack(TiltBackConfig(), speed_limit_m_s=3.0, torque_total_limit_nm=100.0)
    caps = []
    for _ in range(400):  # 85 N·m demanded for 0.8 s at 2 m/s
        tb.update(85.0, 2.0, DT)
        caps.append(tb.cap_m_s)
    first = next(i for i, c in enumerate(caps) if c < 3.0)
    assert abs(first + 1 - round(0.2 / DT)) <= 1  # after hold_s: a momentary peak is tolerated
    assert tb.active and tb.activations == 1
    assert caps[first] == pytest.approx(2.0 - 0.5 * DT)  # capped at the speed, then lowered
    assert all(b <= a for a, b in itertools.pairwise(caps[first:]))
    cmd = Commands()
    cmd.speed_cmd_m_s = 3.0
    tb.apply(cmd)
    assert cmd.speed_cmd_m_s == tb.cap_m_s < 2.0
    cmd.speed_cmd_m_s = -3.0
    tb.apply(cmd)
    assert cmd.speed_cmd_m_s == -tb.cap_m_s


def test_over_speed_caps_and_the_cap_recovers_after_a_quiet_second() -> None:
    tb = TiltBack(TiltBackConfig(), speed_limit_m_s=3.0, torque_total_limit_nm=100.0)
    tb.update(10.0, 3.2, DT)  # beyond the 3 m/s the rider can command (downhill)
    assert tb.active and tb.cap_m_s < 3.0
    cap = tb.cap_m_s
    for _ in range(round(1.0 / DT) - 1):
        tb.update(10.0, 1.0, DT)
    assert tb.cap_m_s == cap  # not before a quiet second
    for _ in range(round(8.0 / DT)):
        tb.update(10.0, 1.0, DT)
    assert not tb.active and tb.cap_m_s == 3.0


def test_the_cap_never_goes_negative_and_bad_config_names_the_field() -> None:
    tb = TiltBack(TiltBackConfig(hold_s=0.0), speed_limit_m_s=3.0, torque_total_limit_nm=100.0)
    for _ in range(5000):
        tb.update(99.0, 0.01, DT)
    assert tb.cap_m_s == 0.0
    with pytest.raises(ValueError, match="torque_fraction"):
        TiltBackConfig(torque_fraction=1.5)


def test_a_3_m_s_command_on_fig3_does_not_saturate_the_torque(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Bus level, lockstep; every CTRL_STATUS frame decoded by cantools: the tilt-back is said
    on its own bit (TILTBACK), not as RIDER_WARNING (that one means DEGRADED)."""
    import numpy as np
    from lockstep_rig import run_lockstep

    from etwrv_can.dbc import load_database
    from firmware_py.signals import FAULT_RIDER_WARNING
    from firmware_py.status_tx import StatusTx

    db = load_database().get_message_by_name("CTRL_STATUS")
    frames: list[dict[str, float]] = []
    encode = StatusTx.encode

    def recorded(self: StatusTx, *args: object, **kw: object) -> object:
        msg = encode(self, *args, **kw)  # type: ignore[arg-type]
        frames.append(db.decode(bytes(msg.data), decode_choices=False))  # type: ignore[arg-type]
        return msg

    monkeypatch.setattr(StatusTx, "encode", recorded)
    run = run_lockstep(duration_s=12.0, speed_high_m_s=3.0)  # bus level, lockstep
    saturated = np.abs(run.torque_nm).max(axis=1) >= 49.9
    assert run.states_seen() == {"RUNNING"}
    assert saturated.sum() <= 3 and run.max_abs_pitch_deg < 12.0
    assert run.speed_m_s.max() > 2.5  # it did ride fast
    assert run.ctrl.tiltback.activations >= 1
    tilted = [f for f in frames if f["TILTBACK"] == 1]
    assert tilted, "the tilt-back acted but no CTRL_STATUS said so"
    assert all(int(f["FAULT_CODE"]) & FAULT_RIDER_WARNING == 0 for f in frames)

"""OdriveClient's plausibility: an error heartbeat is acted on when the drive acts or when it is
confirmed; a finite but absurd estimate is a missing sample, counted by name."""

from __future__ import annotations

import can

from etwrv_can.codec import Codec
from etwrv_can.odrive import AxisState
from firmware_py.odrive_client import ClientState, OdriveClient, OdriveClientConfig
from firmware_py.signals import FAULT_DRIVE_ERROR, Measurements

CODEC = Codec()


def running_client() -> tuple[OdriveClient, Measurements]:
    meas = Measurements()
    client = OdriveClient(CODEC, OdriveClientConfig(node_id=0, side="left"), meas,
                          lambda msg: None)
    client.state = ClientState.RUNNING  # bring-up is tested elsewhere (test_odrive_client)
    return client, meas


def heartbeat(axis_error: int, state: AxisState) -> can.Message:
    fc = CODEC.odrive("Heartbeat", 0)
    fc.values.Axis_Error = axis_error
    fc.values.Axis_State = int(state)
    return fc.encode()


def estimate(vel_turns_s: float, pos_turns: float = 0.0) -> can.Message:
    fc = CODEC.odrive("Get_Encoder_Estimates", 0)
    fc.values.Pos_Estimate = pos_turns
    fc.values.Vel_Estimate = vel_turns_s
    return fc.encode()


def test_one_error_heartbeat_in_closed_loop_is_implausible_not_a_fault() -> None:
    client, _ = running_client()
    client.on_frame(heartbeat(0, AxisState.CLOSED_LOOP_CONTROL), 0.0)
    client.on_frame(heartbeat(0x40, AxisState.CLOSED_LOOP_CONTROL), 0.1)  # spoofed
    assert client.fault_bits == 0 and client.hb_implausible == 1
    client.on_frame(heartbeat(0, AxisState.CLOSED_LOOP_CONTROL), 0.2)
    assert client.fault_bits == 0 and client.running


def test_the_same_error_in_two_heartbeats_is_confirmed() -> None:
    client, _ = running_client()
    client.on_frame(heartbeat(0x40, AxisState.CLOSED_LOOP_CONTROL), 0.1)
    client.on_frame(heartbeat(0x40, AxisState.CLOSED_LOOP_CONTROL), 0.2)
    assert client.fault_bits & FAULT_DRIVE_ERROR and not client.running


def test_a_drive_that_leaves_closed_loop_is_acted_on_at_once() -> None:
    client, _ = running_client()
    client.on_frame(heartbeat(0x40, AxisState.IDLE), 0.1)
    assert client.fault_bits & FAULT_DRIVE_ERROR


def test_absurd_velocity_is_dropped_and_counted() -> None:
    client, meas = running_client()
    client.on_frame(estimate(0.5), 0.000)
    seq = client.encoder_seq
    client.on_frame(estimate(1000.0), 0.002)  # 1000 turns/s in 2 ms
    assert client.implausible == 1 and client.encoder_seq == seq
    assert abs(meas.left_rel_rate_rad_s - 0.5 * 6.283185307179586) < 1e-9
    client.on_frame(estimate(0.52), 0.004)
    assert client.encoder_seq == seq + 1


def test_out_of_range_velocity_is_never_taken_even_persistent() -> None:
    client, _ = running_client()
    client.on_frame(estimate(0.5), 0.0)
    for k in range(20):
        client.on_frame(estimate(1000.0), 0.002 * (k + 1))
    assert client.implausible == 20 and client.encoder_seq == 1


def test_a_real_step_is_taken_after_resync() -> None:
    client, meas = running_client()
    client.on_frame(estimate(0.0), 0.0)
    for k in range(10):  # 10 turns/s at once (63 rad/s), in range: plausible after a resync
        client.on_frame(estimate(10.0), 0.002 * (k + 1))
    assert client.implausible == client.config.resync_after
    assert abs(meas.left_rel_rate_rad_s - 10.0 * 6.283185307179586) < 1e-9

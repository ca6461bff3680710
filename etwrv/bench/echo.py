"""The stack's own limits for the benchmark: a raw echo and a 500 Hz sensor publisher.

Both run as a second process on the same bus as the measuring process (python -m
etwrv.bench.echo ROLE BUS-OPTIONS):

* ``echo``: the controller's side of a lockstep cycle with all the work taken out. It waits
  for IMU_TX3 (the frame that completes a sensor sample) and answers at once with the two
  Set_Input_Torque frames. :func:`echo_cycles_per_s` plays the emulator's side: per cycle the
  same five sensor frames the emulator sends (both Get_Encoder_Estimates, IMU TX1–TX3), then it
  waits for both torque frames. No codec, no physics, no control law: what python-can and the
  bus cost for the lockstep frame set.
* ``publish``: the emulator's real-time side without the physics: the five sensor frames every
  period on absolute deadlines, until the stop frame. The real-time benchmark's controller
  receives them (etwrv.bench.realtime).

Start-up handshake: the measuring side sends RIDER_CMD until the helper answers with
CTRL_STATUS (so neither side starts before the other listens); PLANT_TRUTH stops the helper.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from typing import Any

import can

from etwrv.runners.busconfig import bus_arguments, open_config_bus
from etwrv_can.codec import Codec
from etwrv_can.ids import (
    CTRL_STATUS_ID,
    IMU_TX1_ID,
    IMU_TX2_ID,
    IMU_TX3_ID,
    PLANT_TRUTH_ID,
    RIDER_CMD_ID,
    odrive_id,
)
from etwrv_can.link import add_bus_arguments, open_bus_from_args
from etwrv_can.odrive import Cmd

_ENC = Cmd.GET_ENCODER_ESTIMATES
SENSOR_IDS = (odrive_id(0, _ENC), odrive_id(1, _ENC), IMU_TX1_ID, IMU_TX2_ID, IMU_TX3_ID)
TORQUE_IDS = (odrive_id(0, Cmd.SET_INPUT_TORQUE), odrive_id(1, Cmd.SET_INPUT_TORQUE))


def sensor_frames(codec: Codec | None = None) -> list[can.Message]:
    """The five sensor frames of one cycle, encoded once with representative values."""
    codec = codec if codec is not None else Codec()
    frames = []
    for name, node in (("Get_Encoder_Estimates", 0), ("Get_Encoder_Estimates", 1)):
        fc = codec.odrive(name, node)
        fc.values.Pos_Estimate = 1.5
        fc.values.Vel_Estimate = -0.25
        frames.append(_copy(fc.encode()))
    for name in ("IMU_TX1", "IMU_TX2", "IMU_TX3"):
        frames.append(_copy(codec.frame(name).encode()))
    return frames


def torque_frames(codec: Codec | None = None) -> list[can.Message]:
    """The two torque frames of one cycle."""
    codec = codec if codec is not None else Codec()
    out = []
    for node in (0, 1):
        fc = codec.odrive("Set_Input_Torque", node)
        fc.values.Input_Torque = 0.5
        out.append(_copy(fc.encode()))
    return out


def _copy(msg: can.Message) -> can.Message:
    return can.Message(arbitration_id=msg.arbitration_id, is_extended_id=False,
                       dlc=msg.dlc, data=bytes(msg.data))


def _control(arbitration_id: int) -> can.Message:
    return can.Message(arbitration_id=arbitration_id, is_extended_id=False, dlc=8, data=bytes(8))


def _helper_main(role: str, bus: can.BusABC, period_s: float) -> int:
    """The helper process: answer the handshake, then echo or publish until PLANT_TRUTH."""
    sensors = sensor_frames()
    torques = torque_frames()
    status = _control(CTRL_STATUS_ID)
    while True:  # handshake
        msg = bus.recv(1.0)
        if msg is None:
            continue
        if msg.arbitration_id == RIDER_CMD_ID:
            bus.send(status)
            break
        if msg.arbitration_id == PLANT_TRUTH_ID:
            return 0
    send = bus.send
    recv = bus.recv
    if role == "echo":
        while True:
            msg = recv(5.0)
            if msg is None:
                return 1
            aid = msg.arbitration_id
            if aid == IMU_TX3_ID:
                send(torques[0])
                send(torques[1])
            elif aid == PLANT_TRUTH_ID:
                return 0
    clock = time.monotonic
    deadline = clock() + period_s
    while True:
        remaining = deadline - clock()
        while remaining > 0.0:
            msg = recv(remaining)
            if msg is not None and msg.arbitration_id == PLANT_TRUTH_ID:
                return 0
            remaining = deadline - clock()
        for frame in sensors:
            send(frame)
        deadline += period_s
        now = clock()
        if now > deadline:  # fell behind: skip, do not burst
            deadline += ((now - deadline) // period_s + 1) * period_s


def start_helper(role: str, config: dict[str, Any], bus: can.BusABC,
                 period_s: float = 0.002, timeout_s: float = 20.0) -> subprocess.Popen[bytes]:
    """Start the helper process and complete the handshake on ``bus``."""
    cmd = [sys.executable, "-m", "etwrv.bench.echo", role, "--period-s", repr(period_s),
           *bus_arguments(config)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    ping = _control(RIDER_CMD_ID)
    give_up = time.monotonic() + timeout_s
    while time.monotonic() < give_up:
        if proc.poll() is not None:
            err = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
            raise OSError(f"bench helper {role} exited ({proc.returncode}): {err[-500:]}")
        bus.send(ping)
        msg = bus.recv(0.05)
        while msg is not None:
            if msg.arbitration_id == CTRL_STATUS_ID:
                return proc
            msg = bus.recv(0.0)
    stop_helper(proc, bus)
    raise OSError(f"bench helper {role} did not answer within {timeout_s:.0f} s")


def stop_helper(proc: subprocess.Popen[bytes], bus: can.BusABC) -> None:
    """Send the stop frame; wait, then kill if needed."""
    stop = _control(PLANT_TRUTH_ID)
    for _ in range(3):
        try:
            bus.send(stop)
        except can.CanError:
            break
        try:
            proc.wait(timeout=1.0)
            return
        except subprocess.TimeoutExpired:
            continue
    proc.kill()
    proc.wait()


def echo_cycles_per_s(config: dict[str, Any], cycles: int = 2000) -> float:
    """Lockstep cycles per second of the raw echo (sensor frames out, two torques back)."""
    bus = open_config_bus(config)
    try:
        proc = start_helper("echo", config, bus)
        try:
            sensors = sensor_frames()
            send = bus.send
            recv = bus.recv
            while recv(0.0) is not None:  # drain handshake leftovers
                pass
            t0 = time.perf_counter()
            for _ in range(cycles):
                for frame in sensors:
                    send(frame)
                got = 0
                while got < 2:
                    msg = recv(1.0)
                    if msg is None:
                        raise OSError("echo: a torque frame did not come back within 1 s")
                    if msg.arbitration_id in TORQUE_IDS:
                        got += 1
            elapsed = time.perf_counter() - t0
        finally:
            stop_helper(proc, bus)
    finally:
        bus.shutdown()
    return cycles / elapsed


def main(argv: list[str] | None = None) -> int:
    """Entry point of the helper process."""
    parser = argparse.ArgumentParser(prog="python -m etwrv.bench.echo")
    parser.add_argument("role", choices=("echo", "publish"))
    parser.add_argument("--period-s", type=float, default=0.002)
    add_bus_arguments(parser)
    args = parser.parse_args(argv)
    bus = open_bus_from_args(args)
    try:
        return _helper_main(args.role, bus, args.period_s)
    finally:
        bus.shutdown()


if __name__ == "__main__":
    sys.exit(main())

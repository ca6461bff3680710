#!/usr/bin/env python3
"""The OS floor of a sensor frame's delivery on this machine, without python-can.

    python tools/udp_floor.py [--seconds 12] [--multicast] [--fifo]

A sender process sends a burst of 4 + 1 UDP datagrams every 2 ms (the four frames before IMU
TX3, then one carrying time.time()); this process blocks in ``recv`` and records, for the last
datagram of each burst, time.time() on return minus the sender's time. Prints p50/p90/p99/max
in µs. ``--multicast``: a group of its own (239.7.7.7 and a port of its own), as python-can's
udp_multicast uses; ``--fifo``: this receiver under SCHED_FIFO 50 (as the firmware's
real-time set-up asks). The bench's receive floor (`etwrv bench`, `receive_floor_us`) is the
same measurement through python-can; the difference is python-can's receive path.
"""

from __future__ import annotations

import argparse
import os
import socket
import struct
import subprocess
import sys
import time

import numpy as np

PORT = 47124
GROUP = "239.7.7.7"
PERIOD_S = 0.002


def _send(seconds: float, multicast: bool) -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    if multicast:
        s.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
        s.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
    where = (GROUP if multicast else "127.0.0.1", PORT)
    nxt = time.monotonic()
    end = nxt + seconds
    while nxt < end:
        nxt += PERIOD_S
        wait = nxt - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        for _ in range(4):
            s.sendto(b"x" * 16, where)
        s.sendto(struct.pack("d", time.time()), where)
    s.sendto(b"end", where)
    return 0


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="python tools/udp_floor.py")
    p.add_argument("--seconds", type=float, default=12.0)
    p.add_argument("--multicast", action="store_true")
    p.add_argument("--fifo", action="store_true")
    p.add_argument("--send", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.send:
        return _send(args.seconds, args.multicast)
    r = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    if args.multicast:
        r.bind(("", PORT))
        r.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
                     struct.pack("4s4s", socket.inet_aton(GROUP), socket.inet_aton("0.0.0.0")))
    else:
        r.bind(("127.0.0.1", PORT))
    if args.fifo:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
    cmd = [sys.executable, __file__, "--send", "--seconds", str(args.seconds)]
    sender = subprocess.Popen(cmd + (["--multicast"] if args.multicast else []))
    delays = []
    while True:
        data = r.recv(64)
        now = time.time()
        if data == b"end":
            break
        if len(data) == 8:
            delays.append(now - struct.unpack("d", data)[0])
    sender.wait()
    a = np.asarray(delays[100:]) * 1e6  # past the start-up
    print(f"udp_floor: {'multicast' if args.multicast else 'unicast'}"
          f"{', SCHED_FIFO' if args.fifo else ''}: last of 5 datagrams, n={a.size}: "
          f"p50 {np.percentile(a, 50):.1f}, p90 {np.percentile(a, 90):.1f}, "
          f"p99 {np.percentile(a, 99):.1f}, max {a.max():.0f} µs")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

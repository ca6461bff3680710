"""Mechanics check of a real SocketCAN vcan0 with python-can (run by tools/vm-test in the VM).

Opens two python-can socketcan buses on the channel, sends frames from one and receives them on
the other (the kernel loops vcan frames back to every other socket), checks that a kernel-side
filter drops what it should, and prints the time of each step. Exit 0 when every check holds.
Not a pytest file: it runs before the test suite so that a broken VM set-up is told apart from a
failing test.
"""

from __future__ import annotations

import argparse
import sys
import time


def main(argv: list[str] | None = None) -> int:
    """Run the checks on CHANNEL; return 0 on success, 1 on any failed check."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--channel", default="vcan0")
    parser.add_argument("--frames", type=int, default=200)
    args = parser.parse_args(argv)

    t0_s = time.monotonic()
    import can  # the import alone takes seconds in an emulated VM: measure it

    t_import_s = time.monotonic() - t0_s
    t1_s = time.monotonic()
    tx = can.Bus(interface="socketcan", channel=args.channel)
    rx = can.Bus(interface="socketcan", channel=args.channel)
    filtered = can.Bus(
        interface="socketcan",
        channel=args.channel,
        can_filters=[{"can_id": 0x0E, "can_mask": 0x1F, "extended": False}],
    )
    t_open_s = time.monotonic() - t1_s
    failures: list[str] = []
    try:
        t2_s = time.monotonic()
        received = 0
        for i in range(args.frames):
            arbitration_id = (i % 4) << 5 | (0x0E if i % 2 else 0x09)
            tx.send(can.Message(arbitration_id=arbitration_id, data=i.to_bytes(2, "little"),
                                is_extended_id=False))
            msg = rx.recv(timeout=2.0)
            if msg is not None and msg.arbitration_id == arbitration_id \
                    and int.from_bytes(msg.data, "little") == i:
                received += 1
        t_roundtrip_s = time.monotonic() - t2_s
        if received != args.frames:
            failures.append(f"received {received}/{args.frames} frames")
        # The filter passes only command 0x0E (Set_Input_Torque) of any node: half the frames.
        kept = 0
        while (msg := filtered.recv(timeout=0.2)) is not None:
            if msg.arbitration_id & 0x1F != 0x0E:
                failures.append(f"filter let 0x{msg.arbitration_id:03X} through")
                break
            kept += 1
        if kept != args.frames // 2:
            failures.append(f"filtered bus kept {kept}, expected {args.frames // 2}")
    finally:
        for bus in (tx, rx, filtered):
            bus.shutdown()
    print(f"vcan smoke: import can {t_import_s:.1f} s, open 3 buses {t_open_s:.2f} s, "
          f"{args.frames} send/recv {t_roundtrip_s:.2f} s", flush=True)
    for failure in failures:
        print(f"vcan smoke: FAIL {failure}", flush=True)
    print("vcan smoke: " + ("OK" if not failures else "FAILED"), flush=True)
    return 0 if not failures else 1


if __name__ == "__main__":
    sys.exit(main())

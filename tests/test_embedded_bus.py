"""The embedded bus of `etwrv run` (udp_multicast): every run its own group AND its own port.

Why the port matters (docs/processes.md): python-can's udp_multicast binds its socket to the
wildcard address and the port (``bind(("", port))``), and on Linux such a socket receives every
multicast datagram sent to that port on the host, whatever group it joined (IP_MULTICAST_ALL is
on by default). Two runs on different groups but one port would hear each other; the last test
shows it on this kernel.
"""

from __future__ import annotations

import sys

import can
import pytest

from etwrv.runners.busconfig import bus_arguments, embedded_bus_config


def test_each_run_gets_its_own_group_and_port() -> None:
    a, b = embedded_bus_config(seed=1), embedded_bus_config(seed=2)
    assert a["interface"] == b["interface"] == "udp_multicast"
    assert a["channel"] != b["channel"] and a["port"] != b["port"]
    assert a["channel"].startswith("239.")  # administratively scoped IPv4 groups
    assert 20000 <= a["port"] <= 60000
    assert embedded_bus_config(seed=1) == a  # a seed reproduces the choice
    # and the child processes are told the port, not only the group
    assert bus_arguments(a)[-2:] == ["--bus-kwargs", f"port={a['port']}"]


@pytest.mark.skipif(sys.platform != "linux", reason="the multicast delivery rule is Linux's")
def test_a_group_alone_does_not_isolate_two_buses_on_one_port() -> None:
    cfg = embedded_bus_config(seed=7)
    port = cfg["port"]
    sender = can.Bus(interface="udp_multicast", channel="239.11.12.13", port=port)
    other_group = can.Bus(interface="udp_multicast", channel="239.21.22.23", port=port)
    other_port = can.Bus(interface="udp_multicast", channel="239.11.12.13", port=port + 1)
    try:
        sender.send(can.Message(arbitration_id=0x123, data=b"run A", is_extended_id=False))
        heard = other_group.recv(2.0)
        assert heard is not None and bytes(heard.data) == b"run A"  # crosstalk on one port
        assert other_port.recv(0.3) is None  # another port: isolated
    finally:
        for bus in (sender, other_group, other_port):
            bus.shutdown()

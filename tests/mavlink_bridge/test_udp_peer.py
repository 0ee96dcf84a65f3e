"""The endpoint's client is whoever sent it a valid packet, never a sender of garbage.

Issue 15: the endpoint used to answer whoever sent the last datagram, valid or not, so a
flood of junk at an aircraft's port redirected its telemetry away from its guidance node.
"""

from __future__ import annotations

import socket

from pymavlink.dialects.v20 import ardupilotmega as mavlink
from sitl_thread import SitlThread

from mavlink_bridge.autopilot.sitl import SitlConfig
from mavlink_bridge.autopilot.standin_fleet import line_abreast
from tests.polling import wait_until


def heartbeat() -> bytes:
    gcs = mavlink.MAVLink(None, 255, 190)
    return bytes(gcs.heartbeat_encode(6, 8, 0, 0, 4, 3).pack(gcs))


def test_junk_from_another_sender_neither_takes_the_link_nor_gets_an_answer() -> None:
    with (
        SitlThread(line_abreast(1), SitlConfig(base_port=0, speedup=4.0)) as sitl,
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as client,
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as junk,
    ):
        address = ("127.0.0.1", sitl.ports[0])
        client.bind(("127.0.0.1", 0))
        junk.bind(("127.0.0.1", 0))
        client.sendto(heartbeat(), address)
        protocol = sitl.runner.protocols[0]
        wait_until(lambda: protocol.peer == client.getsockname(), 5, "the client taken")
        # In bursts that the socket's buffer holds, each counted before the next.
        for burst in range(10):
            for k in range(50):
                junk.sendto(b"\xfd\x09junk" + bytes([burst, k]) + b"\x00" * 20, address)
            counted = 50 * (burst + 1)
            wait_until(lambda n=counted: protocol.ignored_datagrams == n, 10, "the junk counted")
        assert protocol.peer == client.getsockname()
        # The client still gets its telemetry; the junk's sender gets nothing.
        client.settimeout(5.0)
        assert client.recv(4096)
        junk.setblocking(False)
        try:
            got = junk.recv(4096)
        except BlockingIOError:
            got = b""
        assert got == b""
        # A valid packet from a new sender does take the link (a restarted node).
        junk.sendto(heartbeat(), address)
        wait_until(lambda: protocol.peer == junk.getsockname(), 5, "the new client taken")

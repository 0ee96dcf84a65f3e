"""The node's UDP link takes datagrams only from its autopilot (issue 15).

``udpout:`` used to bind 0.0.0.0 and hand the link whatever arrived from anyone, so with
signing off any host could feed a node positions; ``udpin:`` answered whoever sent last,
garbage included. Real sockets on 127.0.0.1, free ports; conditions polled with timeouts.
"""

from __future__ import annotations

import asyncio
import logging
import socket
from collections.abc import Awaitable, Callable

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge.companion.connection import parse_connection
from mavlink_bridge.companion.transport import UdpLink
from mavlink_bridge.wire.peer import UdpPeer

pytestmark = pytest.mark.network

TIMEOUT_S = 5.0


def heartbeat(sysid: int) -> bytes:
    encoder = mavlink.MAVLink(None, sysid, 1)
    return bytes(encoder.heartbeat_encode(1, 3, 0, 0, 4, 3).pack(encoder))


def udp_socket() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(TIMEOUT_S)
    return sock


async def wait_for(condition: Callable[[], bool], what: str) -> None:
    loop = asyncio.get_running_loop()
    deadline = loop.time() + TIMEOUT_S
    while not condition():
        if loop.time() > deadline:
            raise AssertionError(f"timed out after {TIMEOUT_S} s waiting for {what}")
        await asyncio.sleep(0.01)


def run(test: Callable[[], Awaitable[None]]) -> None:
    asyncio.run(asyncio.wait_for(test(), 4 * TIMEOUT_S))


def test_udpout_takes_only_its_remote_and_counts_the_rest(
    caplog: pytest.LogCaptureFixture,
) -> None:
    async def body() -> None:
        with udp_socket() as autopilot, udp_socket() as stranger:
            port = autopilot.getsockname()[1]
            stranger_port = stranger.getsockname()[1]
            got: list[bytes] = []
            link = UdpLink(parse_connection(f"udpout:127.0.0.1:{port}"), got.append)
            await link.open()
            try:
                local = link.local_address
                assert local is not None and local[0] == "127.0.0.1"  # loopback remote
                link.send([heartbeat(255)])
                _, node_address = autopilot.recvfrom(4096)  # the node's address, as seen
                for _ in range(3):
                    stranger.sendto(heartbeat(1), node_address)  # valid, but not the remote
                await wait_for(lambda: link.peer.ignored_datagrams == 3, "3 counted")
                autopilot.sendto(heartbeat(1), node_address)
                await wait_for(lambda: len(got) == 1, "the autopilot's datagram")
                assert got == [heartbeat(1)]
                assert link.peer.ignored_datagrams == 3
            finally:
                await link.close()
        drops = [r.getMessage() for r in caplog.records if "dropped a datagram" in r.getMessage()]
        assert drops == [
            f"udpout:127.0.0.1:{port}: dropped a datagram from 127.0.0.1:{stranger_port} (not "
            f"the remote 127.0.0.1:{port}); further ones are only counted"
        ]

    with caplog.at_level(logging.WARNING, logger="mavlink_bridge.wire.peer"):
        run(body)


def test_udpin_binds_its_host_and_garbage_does_not_take_the_peer() -> None:
    async def body() -> None:
        with udp_socket() as probe:
            port = probe.getsockname()[1]
        got: list[bytes] = []
        link = UdpLink(parse_connection(f"udpin:127.0.0.1:{port}"), got.append)
        await link.open()
        with udp_socket() as autopilot, udp_socket() as junk:
            try:
                assert link.local_address == ("127.0.0.1", port)  # exactly the host given
                junk.sendto(b"\xfd\x09junk" + b"\x00" * 20, ("127.0.0.1", port))
                await wait_for(lambda: link.peer.ignored_datagrams == 1, "the junk counted")
                assert link.problem is not None and got == []  # no peer yet, nothing passed
                autopilot.sendto(heartbeat(1), ("127.0.0.1", port))
                await wait_for(lambda: link.problem is None, "the autopilot pinned")
                junk.sendto(b"\xfe\x05garbage", ("127.0.0.1", port))
                await wait_for(lambda: link.peer.ignored_datagrams == 2, "more junk counted")
                # Answers still go to the autopilot, not to the last sender.
                link.send([heartbeat(255)])
                assert autopilot.recvfrom(4096)[0] == heartbeat(255)
                assert got == [heartbeat(1)]
            finally:
                await link.close()

    run(body)


def test_a_new_sender_of_a_valid_packet_replaces_a_pinned_peer() -> None:
    # An autopilot or router restarted on another port must be answered again.
    peer = UdpPeer("udpin:test")
    assert peer.admit(("10.0.0.1", 5000), heartbeat(1))
    assert not peer.admit(("10.0.0.2", 6000), b"\x00garbage")
    assert peer.peer == ("10.0.0.1", 5000)
    assert peer.admit(("10.0.0.1", 5001), heartbeat(1))
    assert peer.peer == ("10.0.0.1", 5001)
    assert peer.ignored_datagrams == 1

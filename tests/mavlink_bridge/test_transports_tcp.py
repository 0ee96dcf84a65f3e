"""The node's TCP links against a scripted MAVLink peer in the test: drop, back-off, return.

The peer is an asyncio TCP server (or client, for ``tcpin:``) on 127.0.0.1 that sends an
autopilot's HEARTBEAT (system 1, component 1) and records what the node sends. Every wait
is a condition polled with a timeout; no assertion depends on how long anything took.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from guidance.gain_cache import designed_gains
from guidance.mission import formation_law, load_mission
from guidance.node import GuidanceNode, NodeConfig
from mavlink_bridge.companion.connection import TcpConnection
from mavlink_bridge.companion.link import (
    COMPANION_COMPONENT_ID,
    AutopilotNotFoundError,
    GuidanceLink,
    LinkConfig,
    LinkPhase,
)
from mavlink_bridge.companion.profiles import VehicleLimits
from mavlink_bridge.companion.stream_link import BackoffConfig, ReconnectingLink
from mavlink_bridge.companion.transport import open_link, run_link
from mavlink_bridge.wire.framing import StreamSplitter, decode_datagram
from mavlink_bridge.wire.tlog import read_tlog

pytestmark = pytest.mark.network

REPO = Path(__file__).resolve().parents[2]
MISSION = REPO / "missions" / "j3cub-triangle.yaml"
CACHE = REPO / ".formation-cache" / "gains"
TIMEOUT_S = 20.0


async def until(condition: Callable[[], bool], what: str, timeout_s: float = TIMEOUT_S) -> None:
    """Poll ``condition`` on the running loop until it holds (AssertionError if not)."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    while not condition():
        if loop.time() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        await asyncio.sleep(0.01)


def make_link(heartbeat_timeout_s: float = 30.0) -> GuidanceLink:
    mission = load_mission(MISSION)
    law = formation_law(mission, designed_gains(mission, CACHE))
    node = GuidanceNode(NodeConfig(0, law.agent_gains(0), mission.law, mission.plan))
    config = LinkConfig(
        target_system=1,
        fallback_limits=VehicleLimits(math.radians(33.0), 24.0, 38.0),
        heartbeat_timeout_s=heartbeat_timeout_s,
    )
    return GuidanceLink(config, node, time.time())  # run_link feeds the wall clock


class ScriptedAutopilot(asyncio.Protocol):
    """One connection of the peer: HEARTBEATs out every 20 ms, messages in recorded."""

    def __init__(self, received: list[mavlink.MAVLink_message]) -> None:
        self.received = received
        self.transport: asyncio.Transport | None = None
        self._splitter = StreamSplitter()
        self._parser = mavlink.MAVLink(None)
        self._mav = mavlink.MAVLink(None, 1, 1)
        self._task: asyncio.Task[None] | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]
        self._task = asyncio.get_running_loop().create_task(self._beat())

    async def _beat(self) -> None:
        while self.transport is not None and not self.transport.is_closing():
            heartbeat = self._mav.heartbeat_encode(
                mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 7, 4
            )
            # Written in two pieces: the node must put them back together.
            packet = heartbeat.pack(self._mav)
            self.transport.write(packet[:5])
            await asyncio.sleep(0)
            if self.transport is not None and not self.transport.is_closing():
                self.transport.write(packet[5:])
            await asyncio.sleep(0.02)

    def data_received(self, data: bytes) -> None:
        chunk = self._splitter.feed(data)
        self.received += decode_datagram(self._parser, chunk.data).messages

    def connection_lost(self, exc: Exception | None) -> None:
        self.transport = None
        if self._task is not None:
            self._task.cancel()


def node_heartbeats(received: list[mavlink.MAVLink_message]) -> int:
    return sum(
        1
        for m in received
        if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == COMPANION_COMPONENT_ID
    )


def messages(caplog: pytest.LogCaptureFixture, text: str) -> list[str]:
    return [r.getMessage() for r in caplog.records if text in r.getMessage()]


def test_tcp_link_survives_a_server_restart_reconnects_with_backoff_and_says_so(
    caplog: pytest.LogCaptureFixture, tmp_path: Path
) -> None:
    caplog.set_level(logging.INFO, logger="mavlink_bridge")
    tlog_path = tmp_path / "node.tlog"

    async def scenario() -> None:
        loop = asyncio.get_running_loop()
        received: list[mavlink.MAVLink_message] = []
        peers: list[ScriptedAutopilot] = []

        def factory() -> ScriptedAutopilot:
            peers.append(ScriptedAutopilot(received))
            return peers[-1]

        server = await loop.create_server(factory, "127.0.0.1", 0)
        port = server.sockets[0].getsockname()[1]
        connection = f"tcp:127.0.0.1:{port}"
        link = make_link()
        stop = asyncio.Event()
        task = asyncio.create_task(run_link(link, connection, stop, tlog_path=tlog_path))
        try:
            await until(lambda: link.phase is not LinkPhase.WAIT_HEARTBEAT, "the HEARTBEAT")
            await until(lambda: node_heartbeats(received) >= 1, "the node's HEARTBEAT")

            # The autopilot side goes away: listening socket and connection alike.
            server.close()
            assert peers[0].transport is not None
            peers[0].transport.close()
            await server.wait_closed()
            await until(lambda: bool(messages(caplog, "link lost")), "the loss to be logged")
            # Refused twice: the second wait is longer than the first (back-off).
            await until(
                lambda: len(messages(caplog, "next attempt in")) >= 2, "two failed attempts"
            )
            before = node_heartbeats(received)
            server = await loop.create_server(factory, "127.0.0.1", port)
            await until(lambda: bool(messages(caplog, "link back after")), "the return")
            await until(lambda: node_heartbeats(received) > before, "HEARTBEATs again")
            assert not task.done()  # the link survived the drop
        finally:
            stop.set()
            await task
            server.close()
            await server.wait_closed()

    asyncio.run(scenario())
    lost = messages(caplog, "link lost")
    assert lost[0].startswith("tcp:127.0.0.1:") and "reconnecting" in lost[0]
    attempts = messages(caplog, "next attempt in")
    assert "refused" in attempts[0].lower()
    delays = [float(m.rsplit("next attempt in ", 1)[1].split()[0]) for m in attempts]
    assert delays[:2] == [0.25, 0.5]
    assert "attempts)" in messages(caplog, "link back after")[0]
    # The .tlog holds the autopilot's packets and the node's, as over UDP.
    sources = {
        mavlink.MAVLink(None).decode(bytearray(p)).get_srcComponent()
        for _, p in read_tlog(tlog_path)
    }
    assert sources == {1, COMPANION_COMPONENT_ID}


def test_no_tcp_server_is_reported_with_the_refusal_not_just_a_missing_heartbeat() -> None:
    async def scenario() -> None:
        # A port that was free a moment ago and is closed now: nothing listens there.
        server = await asyncio.get_running_loop().create_server(asyncio.Protocol, "127.0.0.1", 0)
        port = server.sockets[0].getsockname()[1]
        server.close()
        await server.wait_closed()
        await run_link(make_link(heartbeat_timeout_s=0.5), f"tcp:127.0.0.1:{port}", asyncio.Event())

    with pytest.raises(
        AutopilotNotFoundError, match=r"tcp:127\.0\.0\.1:\d+: cannot open: .*refused"
    ):
        asyncio.run(scenario())


def test_tcpin_serves_one_client_and_a_new_one_replaces_it(
    caplog: pytest.LogCaptureFixture,
) -> None:
    caplog.set_level(logging.INFO, logger="mavlink_bridge")
    mav = mavlink.MAVLink(None, 1, 1)
    packet = mav.heartbeat_encode(1, 3, 0, 15, 4).pack(mav)

    async def scenario() -> None:
        arrived: list[bytes] = []
        server = await open_link("tcpin:127.0.0.1:0", arrived.append)
        try:
            port = server.port  # type: ignore[union-attr]
            assert server.problem == "no client has connected"
            reader1, writer1 = await asyncio.open_connection("127.0.0.1", port)
            # One packet in three writes: handed on whole, once.
            for piece in (packet[:3], packet[3:9], packet[9:]):
                writer1.write(piece)
                await writer1.drain()
            await until(lambda: len(arrived) == 1, "the packet")
            assert arrived == [packet]
            server.send([b"\xfe\x00to-client-1"])
            assert await reader1.readexactly(13) == b"\xfe\x00to-client-1"

            reader2, writer2 = await asyncio.open_connection("127.0.0.1", port)
            await until(lambda: bool(messages(caplog, "replaces")), "the replacement")
            assert await reader1.read() == b""  # the first client was closed
            server.send([b"two"])
            assert await reader2.readexactly(3) == b"two"
            writer2.write(packet)
            await until(lambda: len(arrived) == 2, "the second client's packet")
            for writer in (writer1, writer2):
                writer.close()
        finally:
            await server.close()

    asyncio.run(scenario())


def test_reconnecting_link_resets_the_splitter_so_a_cut_packet_does_not_corrupt_the_next() -> None:
    mav = mavlink.MAVLink(None, 1, 1)
    packet = mav.heartbeat_encode(1, 3, 0, 15, 4).pack(mav)

    async def scenario() -> None:
        loop = asyncio.get_running_loop()
        connections: list[asyncio.Transport] = []

        class Peer(asyncio.Protocol):
            def connection_made(self, transport: asyncio.BaseTransport) -> None:
                connections.append(transport)  # type: ignore[arg-type]

        server = await loop.create_server(Peer, "127.0.0.1", 0)
        port = server.sockets[0].getsockname()[1]
        arrived: list[bytes] = []
        link = ReconnectingLink(
            TcpConnection("client", "127.0.0.1", port, f"tcp:127.0.0.1:{port}"),
            arrived.append,
            BackoffConfig(first_delay_s=0.05, max_delay_s=0.05),
        )
        await link.open()
        try:
            await until(lambda: len(connections) == 1, "the first connection")
            connections[0].write(packet[:7])  # cut mid-packet by the drop
            connections[0].close()
            await until(lambda: len(connections) == 2, "the reconnection")
            connections[1].write(packet)
            await until(lambda: len(arrived) == 1, "the packet")
            assert arrived == [packet]
            assert link.connections == 2
        finally:
            await link.close()
            server.close()
            await server.wait_closed()

    asyncio.run(scenario())

"""The SITL endpoint's TCP ports with real clients, and a serial link through a pty pair.

STAND-IN fleet (mavlink_bridge.autopilot.standin_fleet) in a SitlThread, since these tests
are about the transport: a pymavlink client on ``tcp:`` as MAVProxy ``--master tcp:...``
would be, a second one that ArduPilot would not serve, and the node's own link over
``serial:/dev/pts/N`` with the pty's other end relayed to the SITL's TCP port.
"""

from __future__ import annotations

import asyncio
import math
import socket
import time
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from sitl_thread import SitlThread

from guidance.gain_cache import designed_gains
from guidance.mission import formation_law, load_mission
from guidance.node import GuidanceNode, NodeConfig
from mavlink_bridge.autopilot.serial_pty import PtyTcpBridge
from mavlink_bridge.autopilot.sitl import SitlConfig
from mavlink_bridge.autopilot.standin_fleet import line_abreast
from mavlink_bridge.companion.link import GuidanceLink, LinkConfig, LinkPhase
from mavlink_bridge.companion.profiles import VehicleLimits
from mavlink_bridge.companion.transport import run_link
from mavlink_bridge.wire.modes import PlaneMode
from mavlink_bridge.wire.tlog import read_tlog
from tests.polling import wait_until

pytestmark = pytest.mark.network

REPO = Path(__file__).resolve().parents[2]
MISSION = REPO / "missions" / "j3cub-triangle.yaml"
CACHE = REPO / ".formation-cache" / "gains"


def _heartbeats(conn: mavutil.mavfile, count: int, timeout_s: float = 10.0) -> None:
    """Read until ``count`` HEARTBEATs of system 1 have come (AssertionError if not)."""
    seen = 0
    deadline = time.monotonic() + timeout_s
    while seen < count:
        if time.monotonic() > deadline:
            raise AssertionError(f"{seen} of {count} HEARTBEATs within {timeout_s} s")
        msg = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
        if msg is not None and msg.get_srcSystem() == 1:
            seen += 1


def _has_bytes(conn: mavutil.mavfile) -> bool:
    try:
        return bool(conn.port.recv(1, socket.MSG_DONTWAIT))
    except BlockingIOError:
        return False


def test_pymavlink_over_tcp_and_a_second_client_gets_nothing(tmp_path: Path) -> None:
    config = SitlConfig(base_port=0, tcp_base_port=0, speedup=5.0, tlog_dir=tmp_path)
    with SitlThread(line_abreast(2), config) as sitl:
        strings = sitl.runner.tcp_connection_strings()
        assert len(strings) == 2 and strings[0].startswith("tcp:127.0.0.1:")
        server = sitl.runner.tcp_servers[0]
        first = mavutil.mavlink_connection(
            strings[0], source_system=255, source_component=190, dialect="ardupilotmega"
        )
        try:
            # No need to send first over TCP: the connection is the peer.
            msg = first.recv_match(type="HEARTBEAT", blocking=True, timeout=10.0)
            assert msg is not None and msg.get_srcSystem() == 1
            assert msg.custom_mode == PlaneMode.CRUISE
            first.mav.heartbeat_send(6, 8, 0, 0, 0)

            second = mavutil.mavlink_connection(
                strings[0], source_system=254, source_component=190, dialect="ardupilotmega"
            )
            try:
                wait_until(lambda: len(server.waiting) == 1, 10.0, "the second client")
                second.mav.heartbeat_send(6, 8, 0, 0, 0)
                # Three more HEARTBEATs reach the first client meanwhile...
                _heartbeats(first, 3)
                # ...and none of their bytes reached the second (the port never wrote to it).
                assert not _has_bytes(second)
                assert server.client is not None and server.waiting

                # When the first goes, the second is served, as ArduPilot's port would.
                first.close()
                wait_until(lambda: not server.waiting, 10.0, "the hand-over")
                _heartbeats(second, 1)
            finally:
                second.close()
        finally:
            first.close()
    # The tlog has the autopilot's telemetry (sent on TCP only) and both clients' HEARTBEATs,
    # the waiting client's read once it was served.
    sources = set()
    for _, packet in read_tlog(tmp_path / "sysid1.tlog"):
        sources.add(packet[5] if packet[0] == 0xFD else packet[3])
    assert {1, 254, 255} <= sources


def _guidance_link() -> GuidanceLink:
    mission = load_mission(MISSION)
    law = formation_law(mission, designed_gains(mission, CACHE))
    node = GuidanceNode(NodeConfig(0, law.agent_gains(0), mission.law, mission.plan))
    config = LinkConfig(
        target_system=1, fallback_limits=VehicleLimits(math.radians(33.0), 24.0, 38.0)
    )
    return GuidanceLink(config, node, time.time())


def test_node_flies_over_a_serial_pty_to_the_sitl(tmp_path: Path) -> None:
    config = SitlConfig(base_port=0, tcp_base_port=0, speedup=5.0)
    with SitlThread(line_abreast(3, spacing_m=100.0, airspeed_m_s=26.0), config) as sitl:
        endpoint = sitl.runner.endpoints[0]
        tcp_port = sitl.runner.tcp_servers[0].port
        assert tcp_port is not None
        bridge = PtyTcpBridge()
        link = _guidance_link()
        tlog_path = tmp_path / "node.tlog"

        async def scenario() -> None:
            stop = asyncio.Event()
            relay = asyncio.create_task(bridge.relay("127.0.0.1", tcp_port, stop))
            node = asyncio.create_task(
                run_link(link, f"serial:{bridge.device}:115200", stop, tlog_path=tlog_path)
            )
            loop = asyncio.get_running_loop()
            deadline = loop.time() + 30.0
            try:
                while not (
                    link.phase is LinkPhase.STEERING
                    and endpoint.mode == PlaneMode.GUIDED
                    and link.counters.steering_messages >= 10
                ):
                    assert not node.done(), "the node's link ended"
                    if loop.time() > deadline:
                        raise AssertionError(f"not steering over the pty: {link.phase}")
                    await asyncio.sleep(0.02)
            finally:
                stop.set()
                await node
                await relay

        try:
            asyncio.run(scenario())
        finally:
            bridge.close()
        assert link.node.own is not None  # GLOBAL_POSITION_INT came over the serial link
        command = endpoint.command(sitl.runner.fleet.time_s)
        assert command.bank_rad is not None  # the roll-only attitude target arrived
        assert bridge.to_tcp_bytes > 0 and bridge.to_pty_bytes > 0
    kinds = {mavlink.MAVLink(None).decode(bytearray(p)).get_type() for _, p in read_tlog(tlog_path)}
    assert {"HEARTBEAT", "GLOBAL_POSITION_INT", "SET_ATTITUDE_TARGET"} <= kinds

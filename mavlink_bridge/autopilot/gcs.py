"""One ground-station port for the whole fleet, as mavlink-router in front of an ArduPilot
SITL swarm: QGroundControl, Mission Planner or MAVProxy sees every vehicle on one link.

- Every packet an endpoint sends (telemetry, HEARTBEAT, STATUSTEXT, its replies to its
  guidance peer) also goes to the ground station, unchanged.
- Every packet from the ground station goes to the endpoint of its ``target_system``
  (a message without one, or target 0, to every endpoint), into the same receive path
  as the guidance link's, so a mode change from the ground station is a pilot's mode
  change as the guidance node sees it. The endpoint's replies go to the ground station
  only.
- The guidance links are not disturbed: the ground station never becomes an endpoint's
  peer (:class:`~mavlink_bridge.autopilot.udp.EndpointProtocol` answers its own guidance
  peer), and its REQUEST_DATA_STREAM (which MAVProxy, QGroundControl and Mission Planner
  send every few seconds, MAV_DATA_STREAM_ALL at 4 Hz by default) may raise a stream's
  rate but never lowers what the guidance node asked for. Unlike a real autopilot, whose
  stream rates are per serial port, a ground station's SET_MESSAGE_INTERVAL does reach
  the endpoint as it is (QGroundControl uses it for a few messages only).

:class:`GcsRouter` is the sans-I/O core (fed datagrams and simulated time, returns the
datagrams for the ground station); :class:`GcsProtocol` its asyncio UDP adapter, one socket
for the fleet: ``udpout:HOST:PORT`` sends to a ground station listening there (QGroundControl
and Mission Planner listen on 14550) and takes datagrams from that address only;
``udpin:HOST:PORT`` binds and answers the last address that sent a valid packet.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import cast

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge.autopilot.endpoint import AutopilotEndpoint
from mavlink_bridge.autopilot.streams import DATA_STREAM_GROUPS
from mavlink_bridge.autopilot.udp import EndpointProtocol
from mavlink_bridge.errors import MavlinkBridgeError
from mavlink_bridge.wire.framing import decode_datagram

logger = logging.getLogger(__name__)

Address = tuple[str, int]

DEFAULT_GCS_CONNECTION = "udpout:127.0.0.1:14550"
"""Where QGroundControl and Mission Planner listen by default."""


class GcsConnectionError(MavlinkBridgeError, ValueError):
    """A ground-station connection string that cannot be used."""


@dataclass(frozen=True)
class GcsAddress:
    """A parsed ground-station connection string."""

    mode: str
    """"out": send to the address (the ground station listens); "in": bind it."""
    host: str
    port: int


def parse_gcs_connection(text: str) -> GcsAddress:
    """Parse ``udpout:HOST:PORT``, or ``udpin:HOST:PORT`` / ``udp:HOST:PORT`` (bind)."""
    parts = text.split(":")
    if len(parts) != 3 or parts[0] not in ("udpout", "udpin", "udp"):
        raise GcsConnectionError(
            f"ground station {text!r}: expected udpout:HOST:PORT (e.g. "
            f"{DEFAULT_GCS_CONNECTION}) or udpin:HOST:PORT"
        )
    kind, host, port_text = parts
    host = host.removeprefix("//")
    try:
        port = int(port_text)
    except ValueError as err:
        raise GcsConnectionError(
            f"ground station {text!r}: port {port_text!r} is not a number"
        ) from err
    if not 0 <= port <= 65535 or (kind == "udpout" and port == 0):
        raise GcsConnectionError(f"ground station {text!r}: port {port} out of range")
    if not host:
        raise GcsConnectionError(f"ground station {text!r}: no host")
    return GcsAddress("out" if kind == "udpout" else "in", host, port)


@dataclass
class GcsCounters:
    """What the router did."""

    packets_routed: int = 0
    """Packets from the ground station delivered to an endpoint (once per endpoint)."""
    unknown_target: int = 0
    """Packets addressed to a system id that is not in the fleet (dropped)."""
    stream_requests: int = 0
    """REQUEST_DATA_STREAM from the ground station, applied as raise-only."""
    datagrams_dropped: int = 0
    """Datagrams with no valid packet, or from an address that is not the ground station."""


class GcsRouter:
    """Routes a ground station's packets to the endpoints (sans-I/O)."""

    def __init__(self, endpoints: Sequence[AutopilotEndpoint]) -> None:
        self._endpoints = {e.system_id: e for e in endpoints}
        # Only frames and CRCs are checked here: each endpoint checks signatures itself.
        self._parser = mavlink.MAVLink(None)
        self.counters = GcsCounters()

    def receive(self, data: bytes, now_s: float) -> tuple[list[bytes], bool]:
        """Route one datagram from the ground station at simulated time ``now_s``.

        Returns the endpoints' replies (for the ground station only) and whether the
        datagram held any valid packet.
        """
        decoded = decode_datagram(self._parser, data)
        replies: list[bytes] = []
        for message in decoded.messages:
            packet = bytes(message.get_msgbuf())
            target = int(getattr(message, "target_system", 0))
            if target == 0:
                targets = list(self._endpoints.values())
            elif target in self._endpoints:
                targets = [self._endpoints[target]]
            else:
                self.counters.unknown_target += 1
                continue
            for endpoint in targets:
                if message.get_msgId() == mavlink.MAVLINK_MSG_ID_REQUEST_DATA_STREAM:
                    self._raise_streams(endpoint, message, now_s)
                    continue
                replies.extend(endpoint.receive(packet, now_s).replies)
                self.counters.packets_routed += 1
        return replies, bool(decoded.messages)

    def _raise_streams(
        self, endpoint: AutopilotEndpoint, message: mavlink.MAVLink_message, now_s: float
    ) -> None:
        self.counters.stream_requests += 1
        group = DATA_STREAM_GROUPS.get(int(message.req_stream_id))
        if group is None or not message.start_stop:
            return  # stopping streams the guidance link may need is not the GCS's to do
        endpoint.raise_stream_rates(group, float(message.req_message_rate), now_s)


class GcsProtocol(asyncio.DatagramProtocol):
    """The fleet's one ground-station socket (see the module docstring)."""

    def __init__(
        self, router: GcsRouter, address: GcsAddress, sim_time_s: Callable[[], float]
    ) -> None:
        self.router = router
        self.address = address
        self._sim_time_s = sim_time_s
        self._transport: asyncio.DatagramTransport | None = None
        self.remote: Address | None = (
            (address.host, address.port) if address.mode == "out" else None
        )
        self.datagrams_sent = 0
        self.send_errors = 0

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self._transport = cast(asyncio.DatagramTransport, transport)

    def connection_lost(self, exc: Exception | None) -> None:
        self._transport = None

    def error_received(self, exc: Exception) -> None:
        # Nobody listening on the ground-station port yet (ICMP port unreachable): keep
        # sending, as a router does, so a ground station started later sees the fleet.
        self.send_errors += 1

    def datagram_received(self, data: bytes, addr: Address) -> None:
        sender = (addr[0], addr[1])
        if self.address.mode == "out" and sender != self.remote:
            self.router.counters.datagrams_dropped += 1
            return
        replies, valid = self.router.receive(data, self._sim_time_s())
        if not valid:
            self.router.counters.datagrams_dropped += 1
            return
        if sender != self.remote:
            logger.info("ground station at %s:%d", *sender)
            self.remote = sender
        self.send(replies)

    def send(self, packets: Iterable[bytes]) -> None:
        """Send packets to the ground station (dropped while there is none)."""
        transport, remote = self._transport, self.remote
        if transport is None or remote is None:
            return
        for packet in packets:
            transport.sendto(packet, remote)
            self.datagrams_sent += 1

    @property
    def port(self) -> int | None:
        """The socket's own UDP port (None before it exists)."""
        if self._transport is None:
            return None
        return int(self._transport.get_extra_info("sockname")[1])

    def close(self) -> None:
        """Close the socket."""
        if self._transport is not None:
            self._transport.close()


async def open_gcs(
    connection: str, protocols: Sequence[EndpointProtocol], sim_time_s: Callable[[], float]
) -> GcsProtocol:
    """Open the ground-station socket and make every endpoint's output go there too."""
    address = parse_gcs_connection(connection)
    loop = asyncio.get_running_loop()
    gcs = GcsProtocol(GcsRouter([p.endpoint for p in protocols]), address, sim_time_s)
    if address.mode == "out":
        local_host = "::" if ":" in address.host else "0.0.0.0"
        if address.host in ("127.0.0.1", "localhost"):
            local_host = "127.0.0.1"
        await loop.create_datagram_endpoint(lambda: gcs, local_addr=(local_host, 0))
    else:
        await loop.create_datagram_endpoint(lambda: gcs, local_addr=(address.host, address.port))
    for protocol in protocols:
        protocol.mirror = gcs.send
    logger.info(
        "ground station: %s (every vehicle's telemetry, commands by target system)", connection
    )
    return gcs

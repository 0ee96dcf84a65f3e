"""Asyncio UDP adapter: moves datagrams between a socket and one sans-I/O endpoint.

Like ArduPilot SITL's "udp in" ports, the endpoint binds a port and answers to whatever
address last sent to it; until a client has sent something, telemetry is dropped.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable, Iterable
from typing import cast

from mavlink_bridge.autopilot.endpoint import AutopilotEndpoint
from mavlink_bridge.wire.tlog import TlogWriter

logger = logging.getLogger(__name__)

Address = tuple[str, int]


class EndpointProtocol(asyncio.DatagramProtocol):
    """One UDP socket in front of one :class:`AutopilotEndpoint`."""

    def __init__(
        self,
        endpoint: AutopilotEndpoint,
        sim_time_s: Callable[[], float],
        log_time_us: Callable[[float], int],
        tlog: TlogWriter | None = None,
    ) -> None:
        """``sim_time_s`` reads the simulation clock; ``log_time_us`` maps it to tlog time."""
        self.endpoint = endpoint
        self._sim_time_s = sim_time_s
        self._log_time_us = log_time_us
        self._tlog = tlog
        self._transport: asyncio.DatagramTransport | None = None
        self.peer: Address | None = None
        self.mirror: Callable[[list[bytes]], None] | None = None
        """A second output that gets every packet sent (a ground station); never the peer."""
        self.on_received: Callable[[], None] | None = None
        """Called after each datagram is handled (the lockstep barrier waits on it)."""
        self.ignored_datagrams = 0
        """Datagrams from another sender than the client that held no valid packet."""
        self.datagrams_sent = 0
        self.bytes_sent = 0
        self.send_errors = 0

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self._transport = cast(asyncio.DatagramTransport, transport)

    def datagram_received(self, data: bytes, addr: Address) -> None:
        now_s = self._sim_time_s()
        received = self.endpoint.receive(data, now_s)
        sender = (addr[0], addr[1])
        if sender != self.peer:
            # Only a sender of a well-formed packet (its CRC held) becomes the client, so
            # garbage cannot redirect the telemetry of the aircraft. With signing on, an
            # unsigned sender still gets telemetry (as ArduPilot's ports do) but its
            # commands are refused by the endpoint.
            if not received.packets:
                self.ignored_datagrams += 1
                return
            logger.info("sysid %d: client at %s:%d", self.endpoint.system_id, *addr[:2])
            self.peer = sender
        if self._tlog is not None:
            # A .tlog holds packets, not raw datagrams: garbage would desynchronise its
            # readers, so only well-formed packets are recorded (the rest is counted).
            stamp_us = self._log_time_us(now_s)
            for packet in received.packets:
                self._tlog.write(stamp_us, packet)
        self.send(received.replies, now_s)
        if self.on_received is not None:
            self.on_received()

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable after a client went away: keep serving, it may come back.
        self.send_errors += 1
        logger.debug("sysid %d: UDP error %s", self.endpoint.system_id, exc)

    def connection_lost(self, exc: Exception | None) -> None:
        self._transport = None

    def send(self, packets: Iterable[bytes], now_s: float) -> None:
        """Send packets to the current peer (dropped while there is none) and the mirror."""
        if self.mirror is not None:
            packets = list(packets)
            self.mirror(packets)
        transport, peer = self._transport, self.peer
        if transport is None or peer is None:
            return
        stamp_us = self._log_time_us(now_s)
        for packet in packets:
            transport.sendto(packet, peer)
            self.datagrams_sent += 1
            self.bytes_sent += len(packet)
            if self._tlog is not None:
                self._tlog.write(stamp_us, packet)

    @property
    def port(self) -> int | None:
        """Bound UDP port (None before the socket exists)."""
        if self._transport is None:
            return None
        return int(self._transport.get_extra_info("sockname")[1])

    def close(self) -> None:
        """Close the socket."""
        if self._transport is not None:
            self._transport.close()

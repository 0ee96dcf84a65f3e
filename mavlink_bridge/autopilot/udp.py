"""Asyncio UDP adapter: moves datagrams between a socket and one sans-I/O endpoint.

Like ArduPilot SITL's "udp in" ports, the endpoint binds a port and answers its client;
until a client has sent something, telemetry is dropped. Who the client is, and how much
one sender may make the port parse, is decided by :mod:`mavlink_bridge.autopilot.peer_guard`
(only a sender of a valid packet, signed where signing is on, takes the telemetry; a
flood is rate-limited per source, on the simulated clock).

Faults (:mod:`mavlink_bridge.network.faults`): with ``up``/``down`` channels set, the
adapter injects the link's faults itself, as the in-memory network does: a datagram from
the socket goes through ``up`` before the endpoint sees it, a packet to the client through
``down``; a copy delayed past the current simulated time waits until :meth:`release` is
called at a later step. The endpoint's tlog records what it sent before the ``down``
faults and what it received after the ``up`` faults, as the in-memory network's does.
"""

from __future__ import annotations

import asyncio
import heapq
import logging
import socket
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import cast

from mavlink_bridge.autopilot.endpoint import AutopilotEndpoint
from mavlink_bridge.autopilot.peer_guard import FloodLimit, FloodLimiter
from mavlink_bridge.network.faults import FaultChannel
from mavlink_bridge.wire.peer import Address, Admission, PeerSelector
from mavlink_bridge.wire.tlog import TlogWriter

logger = logging.getLogger(__name__)

MAX_DRAIN = 512
"""Datagrams read per readiness of a socket before the loop does anything else."""
MAX_DATAGRAM_BYTES = 65535
RECEIVE_BUFFER_BYTES = 4 * 1024 * 1024
"""Receive buffer asked for each endpoint socket (Linux caps it at net.core.rmem_max)."""


@dataclass(frozen=True)
class UdpCounters:
    """What one aircraft's UDP port refused before or instead of handling, since start."""

    ignored_datagrams: int
    """From another sender than the client, with no valid packet."""
    refused_unsigned: int
    """From another sender, unsigned, while a signed client holds the port."""
    refused_bad_signature: int
    """From another sender, wrongly signed, while a signed client holds the port."""
    rate_limited: int
    """Dropped unparsed by the flood limit, all sources."""
    rate_limited_by_source: dict[str, int]
    """The same by ``host:port``."""


@dataclass(order=True)
class _Held:
    """A datagram the faults delayed past the current simulated time."""

    due_s: float
    order: int
    data: bytes = field(compare=False)
    sender: Address | None = field(compare=False)
    """Who sent it (up); None: a packet for the client (down)."""


class EndpointProtocol(asyncio.DatagramProtocol):
    """One UDP socket in front of one :class:`AutopilotEndpoint`."""

    def __init__(
        self,
        endpoint: AutopilotEndpoint,
        sim_time_s: Callable[[], float],
        log_time_us: Callable[[float], int],
        tlog: TlogWriter | None = None,
        flood_limit: FloodLimit | None = None,
    ) -> None:
        """``sim_time_s`` reads the simulation clock; ``log_time_us`` maps it to tlog time;
        ``flood_limit``: the per-source rate limit (None: the default one)."""
        self.endpoint = endpoint
        self._sim_time_s = sim_time_s
        self._log_time_us = log_time_us
        self._tlog = tlog
        self._transport: asyncio.DatagramTransport | None = None
        self.selector = PeerSelector(signing=endpoint.config.signing is not None)
        self.limiter = FloodLimiter(flood_limit or FloodLimit())
        self.mirror: Callable[[list[bytes]], None] | None = None
        """A second output that gets every packet sent (a ground station); never the peer."""
        self.on_received: Callable[[], None] | None = None
        """Called after each datagram is handled (the lockstep barrier waits on it)."""
        self.up: FaultChannel | None = None
        """Faults on datagrams from the socket (node to autopilot); None: none."""
        self.down: FaultChannel | None = None
        """Faults on packets to the client (autopilot to node); None: none."""
        self.exempt_up: Callable[[bytes], bool] | None = None
        """Datagrams that pass ``up`` unfaulted (the lockstep barrier's TIMESYNC answers)."""
        self._held: list[_Held] = []
        self._order = 0
        self.datagrams_sent = 0
        self.bytes_sent = 0
        self.send_errors = 0

    @property
    def peer(self) -> Address | None:
        """The client: where telemetry goes (None until one has sent a valid packet)."""
        return self.selector.peer

    @property
    def ignored_datagrams(self) -> int:
        """Datagrams from another sender than the client that held no valid packet."""
        return self.selector.invalid

    @property
    def counters(self) -> UdpCounters:
        """Snapshot of what the port refused."""
        s = self.selector
        return UdpCounters(
            ignored_datagrams=s.invalid,
            refused_unsigned=s.refused_unsigned,
            refused_bad_signature=s.refused_bad_signature,
            rate_limited=self.limiter.dropped,
            rate_limited_by_source=dict(self.limiter.dropped_by_source),
        )

    @property
    def held(self) -> int:
        """Datagrams the faults are still delaying (both directions)."""
        return len(self._held)

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self._transport = cast(asyncio.DatagramTransport, transport)

    def datagram_received(self, data: bytes, addr: Address) -> None:
        now_s = self._sim_time_s()
        sender = (addr[0], addr[1])
        # Before anything is parsed: a flood costs a dictionary look-up per datagram.
        if not self.limiter.allow(sender, now_s):
            return
        up = self.up
        if up is not None and up.active and not (self.exempt_up and self.exempt_up(data)):
            for due_s, copy in up.send(data, now_s):
                if due_s <= now_s:
                    self._deliver(copy, sender, now_s)
                else:
                    self._hold(due_s, copy, sender)
            return
        self._deliver(data, sender, now_s)

    def _deliver(self, data: bytes, sender: Address, now_s: float) -> None:
        received = self.endpoint.receive(data, now_s)
        admission = self.selector.admit(sender, received.packets, received.verified)
        if admission is Admission.INVALID:
            return
        if admission is Admission.PINNED:
            logger.info("sysid %d: client at %s:%d", self.endpoint.system_id, *sender)
        elif not admission.handled:
            # Its packets were counted by the endpoint (and any command refused there);
            # they are not the client's conversation, so they stay out of its tlog.
            if self.on_received is not None:
                self.on_received()
            return
        if self._tlog is not None:
            # A .tlog holds packets, not raw datagrams: garbage would desynchronise its
            # readers, so only well-formed packets are recorded (the rest is counted).
            stamp_us = self._log_time_us(now_s)
            for packet in received.packets:
                self._tlog.write(stamp_us, packet)
        self.send(received.replies, now_s)
        if self.on_received is not None:
            self.on_received()

    def _hold(self, due_s: float, data: bytes, sender: Address | None) -> None:
        self._order += 1
        heapq.heappush(self._held, _Held(due_s, self._order, data, sender))

    def release(self, now_s: float) -> None:
        """Deliver what the faults delayed until ``now_s`` (simulated), in order of arrival."""
        held = self._held
        while held and held[0].due_s <= now_s + 1e-12:
            item = heapq.heappop(held)
            if item.sender is None:
                self._transmit([item.data])
            else:
                self._deliver(item.data, item.sender, now_s)

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable after a client went away: keep serving, it may come back.
        self.send_errors += 1
        logger.debug("sysid %d: UDP error %s", self.endpoint.system_id, exc)

    def connection_lost(self, exc: Exception | None) -> None:
        self._transport = None

    def send(self, packets: Iterable[bytes], now_s: float, *, faults: bool = True) -> None:
        """Send packets to the current peer (dropped while there is none) and the mirror;
        ``faults=False``: past the ``down`` faults (the lockstep barrier's own requests)."""
        if self.mirror is not None:
            packets = list(packets)
            self.mirror(packets)
        if self._transport is None or self.peer is None:
            return
        packets = list(packets)
        if self._tlog is not None:
            stamp_us = self._log_time_us(now_s)
            for packet in packets:
                self._tlog.write(stamp_us, packet)
        down = self.down
        if not faults or down is None or not down.active:
            self._transmit(packets)
            return
        for packet in packets:
            for due_s, copy in down.send(packet, now_s):
                if due_s <= now_s:
                    self._transmit([copy])
                else:
                    self._hold(due_s, copy, None)

    def _transmit(self, packets: Iterable[bytes]) -> None:
        transport, peer = self._transport, self.peer
        if transport is None or peer is None:
            return
        for packet in packets:
            transport.sendto(packet, peer)
            self.datagrams_sent += 1
            self.bytes_sent += len(packet)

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


class DrainingDatagramTransport(asyncio.DatagramTransport):
    """A non-blocking UDP socket that reads every waiting datagram when it is readable.

    asyncio's own datagram transport reads one datagram per turn of the event loop, so a
    flood of 10,000 datagrams/s needs 10,000 turns/s of the whole SITL loop (fleet steps
    included) just to be read; when the loop falls behind, the kernel's buffer fills and
    drops the client's datagrams with the junk, before any rate limit can tell them apart.
    This one drains up to :data:`MAX_DRAIN` datagrams per readiness, so a rate-limited
    source costs a ``recvfrom`` and a dictionary look-up per datagram.
    """

    def __init__(
        self,
        loop: asyncio.AbstractEventLoop,
        sock: socket.socket,
        protocol: asyncio.DatagramProtocol,
    ) -> None:
        super().__init__()
        self._loop = loop
        self._sock = sock
        self._protocol = protocol
        self._closing = False
        loop.add_reader(sock.fileno(), self._read_ready)

    def _read_ready(self) -> None:
        for _ in range(MAX_DRAIN):
            if self._closing:
                return
            try:
                data, addr = self._sock.recvfrom(MAX_DATAGRAM_BYTES)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:  # ICMP errors of earlier sends surface here
                self._protocol.error_received(exc)
                continue
            self._protocol.datagram_received(data, addr)

    def sendto(self, data: bytes | bytearray | memoryview, addr: object = None) -> None:
        if self._closing:
            return
        try:
            self._sock.sendto(data, addr)  # type: ignore[call-overload]
        except (BlockingIOError, InterruptedError) as exc:
            self._protocol.error_received(exc)  # the send buffer is full: dropped, as UDP
        except OSError as exc:
            self._protocol.error_received(exc)

    def get_extra_info(self, name: str, default: object = None) -> object:
        if name == "sockname":
            return self._sock.getsockname()
        if name == "socket":
            return self._sock
        return default

    def is_closing(self) -> bool:
        return self._closing

    def close(self) -> None:
        if self._closing:
            return
        self._closing = True
        self._loop.remove_reader(self._sock.fileno())
        self._sock.close()
        self._protocol.connection_lost(None)

    def abort(self) -> None:
        self.close()


async def open_endpoint_socket(
    protocol: asyncio.DatagramProtocol, host: str, port: int
) -> DrainingDatagramTransport:
    """Bind ``host:port`` (0: any free port) for ``protocol``, with a receive buffer of
    :data:`RECEIVE_BUFFER_BYTES` (capped by the kernel's net.core.rmem_max) so that a burst
    waits in the kernel rather than being dropped while a fleet step runs."""
    loop = asyncio.get_running_loop()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)
        sock.bind((host, port))
        sock.setblocking(False)
    except OSError:
        sock.close()
        raise
    transport = DrainingDatagramTransport(loop, sock, protocol)
    protocol.connection_made(transport)
    return transport

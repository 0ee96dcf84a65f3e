"""Asyncio TCP adapter: one listening port in front of one sans-I/O endpoint.

ArduPilot SITL offers its MAVLink ports over TCP (5760 + 10 * instance; MAVProxy
``--master tcp:127.0.0.1:5760``), and so does the SITL runner when asked
(:attr:`mavlink_bridge.autopilot.sitl.SitlConfig.tcp_base_port`). The bytes of the stream
are cut into whole packets by :class:`~mavlink_bridge.wire.framing.StreamSplitter` and fed
to the same :class:`AutopilotEndpoint` the UDP port feeds, so both ports reach one
autopilot: a command over TCP, a mode change over UDP, the same state.

One client at a time, as ArduPilot: a second client's connection is accepted by the
kernel (its connect succeeds), but it gets no data and what it sends is not read until
the first client has gone; then the oldest waiting client takes over, and what it sent
meanwhile is read. Telemetry goes to the TCP client and to the UDP peer alike (the
endpoint keeps one set of stream rates; ArduPilot keeps one per port). A client that
stops reading has packets dropped once 4 KiB are queued, as a full ArduPilot UART does.

The aircraft's .tlog records every packet once: what arrived on either port, the replies
to it, and the telemetry (recorded by the UDP adapter when it has a peer, else here).
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable, Iterable

from mavlink_bridge.autopilot.endpoint import AutopilotEndpoint
from mavlink_bridge.autopilot.udp import EndpointProtocol
from mavlink_bridge.wire.stream_protocol import PacketStreamProtocol
from mavlink_bridge.wire.tlog import TlogWriter

logger = logging.getLogger(__name__)


class EndpointTcpServer:
    """One TCP port of one :class:`AutopilotEndpoint`: start with :meth:`start`."""

    def __init__(
        self,
        endpoint: AutopilotEndpoint,
        sim_time_s: Callable[[], float],
        log_time_us: Callable[[float], int],
        tlog: TlogWriter | None = None,
        udp: EndpointProtocol | None = None,
    ) -> None:
        """``sim_time_s`` reads the simulation clock; ``log_time_us`` maps it to tlog time;
        ``udp`` is the same endpoint's UDP adapter, whose sent telemetry is in the tlog."""
        self.endpoint = endpoint
        self._sim_time_s = sim_time_s
        self._log_time_us = log_time_us
        self._tlog = tlog
        self._udp = udp
        self._server: asyncio.Server | None = None
        self._host = ""
        self.client: PacketStreamProtocol | None = None
        """The client served now (None: none connected)."""
        self.waiting: list[PacketStreamProtocol] = []
        """Clients connected while another is served: not read, not sent to."""
        self.packets_sent = 0
        self.bytes_sent = 0

    async def start(self, host: str, port: int) -> None:
        """Listen on ``host:port`` (0: any free port); OSError when it is taken."""
        loop = asyncio.get_running_loop()
        self._host = host
        self._server = await loop.create_server(
            lambda: PacketStreamProtocol(self._data, self._lost, self._made), host, port
        )

    @property
    def port(self) -> int | None:
        """Bound TCP port (None before :meth:`start` or after :meth:`close`)."""
        if self._server is None or not self._server.sockets:
            return None
        return int(self._server.sockets[0].getsockname()[1])

    @property
    def connection_string(self) -> str:
        """``tcp:HOST:PORT`` for pymavlink, MAVProxy and ``formation guide``."""
        return f"tcp:{self._host}:{self.port}"

    def send(self, packets: list[bytes], now_s: float) -> None:
        """Send telemetry to the client (dropped while there is none)."""
        if self._tlog is not None and (self._udp is None or self._udp.peer is None):
            stamp_us = self._log_time_us(now_s)
            for packet in packets:
                self._tlog.write(stamp_us, packet)
        self._send_to_client(packets)

    def _send_to_client(self, packets: Iterable[bytes]) -> None:
        client = self.client
        if client is None:
            return
        packets = list(packets)
        dropped = client.send(packets)
        self.packets_sent += len(packets) - dropped
        self.bytes_sent += sum(len(p) for p in packets[: len(packets) - dropped])

    def close(self) -> None:
        """Stop listening and close every connection."""
        if self._server is not None:
            self._server.close()
            self._server = None
        for protocol in [self.client, *self.waiting]:
            if protocol is not None:
                protocol.close()

    def _made(self, protocol: PacketStreamProtocol) -> None:
        system_id = self.endpoint.system_id
        if self.client is None:
            self.client = protocol
            logger.info("sysid %d: TCP client %s", system_id, protocol.peer)
            return
        if protocol.transport is not None:
            protocol.transport.pause_reading()
        self.waiting.append(protocol)
        logger.info(
            "sysid %d: TCP client %s waits: the port serves %s (one client at a time)",
            system_id,
            protocol.peer,
            self.client.peer,
        )

    def _data(self, protocol: PacketStreamProtocol, data: bytes) -> None:
        if protocol is not self.client:
            return
        now_s = self._sim_time_s()
        received = self.endpoint.receive(data, now_s)
        if self._tlog is not None:
            stamp_us = self._log_time_us(now_s)
            for packet in received.packets:
                self._tlog.write(stamp_us, packet)
            for packet in received.replies:
                self._tlog.write(stamp_us, packet)
        self._send_to_client(received.replies)

    def _lost(self, protocol: PacketStreamProtocol, exc: Exception | None) -> None:
        if protocol in self.waiting:
            self.waiting.remove(protocol)
            return
        if protocol is not self.client:
            return
        logger.info(
            "sysid %d: TCP client %s gone (%s)",
            self.endpoint.system_id,
            protocol.peer,
            exc or "closed",
        )
        self.client = None
        if self.waiting:
            self.client = self.waiting.pop(0)
            transport = self.client.transport
            if transport is not None:
                transport.resume_reading()
            logger.info("sysid %d: TCP client %s", self.endpoint.system_id, self.client.peer)

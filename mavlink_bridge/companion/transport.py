"""Asyncio adapter of :class:`~mavlink_bridge.companion.link.GuidanceLink`: every link.

:func:`run_link` opens the autopilot's link (and the optional shared network) from a
connection string (forms: :mod:`mavlink_bridge.companion.connection`), feeds the link
what arrives with the local time, polls its timers and sends what it returns:

- UDP (:class:`UdpLink`): ``udpout:HOST:PORT`` sends to HOST:PORT and takes datagrams
  only from that address and port, as resolved at start (the SITL endpoint and
  ArduPilot's ``udpin`` ports; the node sends first, its HEARTBEAT); any other sender's are
  dropped and counted. It binds an ephemeral port on loopback when HOST is a loopback
  address, else on every address. ``udpin:HOST:PORT`` / ``udp:HOST:PORT`` binds exactly
  HOST:PORT and answers the sender of the latest datagram that held a valid (CRC-checked)
  packet (an autopilot or a router sending to this port, e.g. ArduPilot
  ``--serial1 udpclient:...`` or mavlink-router): garbage neither redirects the answers
  nor reaches the link (:class:`~mavlink_bridge.wire.peer.UdpPeer`). Each datagram goes
  to the link whole.
- TCP and serial (:mod:`mavlink_bridge.companion.stream_link`): ``tcp:`` (client, kept up
  with back-off), ``tcpin:`` (server, one client at a time) and serial ports; the stream
  is cut into whole packets, so the link decodes them exactly as it decodes a datagram.

The .tlog and the command log are written here, the same for every transport: the
packets the link accepted and the packets it sent, on the local clock. That clock is the
wall clock (Unix seconds), so the .tlog carries the usual Unix microsecond stamps and a
replay can feed the same times.
"""

from __future__ import annotations

import asyncio
import contextlib
import ipaddress
import logging
import socket
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Protocol, TextIO, cast

from guidance.node import Decision
from mavlink_bridge.companion.connection import (
    Connection,
    ConnectionStringError,
    LinkOpenError,
    TcpConnection,
    UdpConnection,
    parse_connection,
)
from mavlink_bridge.companion.link import AutopilotNotFoundError, GuidanceLink, LinkOutput
from mavlink_bridge.companion.stream_link import ReconnectingLink, TcpServerLink
from mavlink_bridge.wire import units
from mavlink_bridge.wire.peer import UdpPeer
from mavlink_bridge.wire.tlog import TlogWriter

__all__ = [
    "CommandLog",
    "ConnectionStringError",
    "LinkOpenError",
    "LinkTransport",
    "UdpLink",
    "open_link",
    "parse_connection",
    "run_link",
]

logger = logging.getLogger(__name__)

POLL_INTERVAL_S = 0.01
"""Wall time between polls of the link's timers, s."""
Address = tuple[str, int]


class LinkTransport(Protocol):
    """What :func:`run_link` needs of a link, whatever carries it."""

    @property
    def problem(self) -> str | None:
        """What keeps the link from carrying packets now; None when it can."""

    def send(self, packets: Iterable[bytes]) -> None:
        """Send packets to the peer (dropped while there is none)."""

    async def close(self) -> None:
        """Close the link."""


class _Datagrams(asyncio.DatagramProtocol):
    def __init__(self, on_datagram: Callable[[bytes], None], peer: UdpPeer) -> None:
        self._on_datagram = on_datagram
        self.transport: asyncio.DatagramTransport | None = None
        self.peer = peer

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = cast(asyncio.DatagramTransport, transport)

    def datagram_received(self, data: bytes, addr: Address) -> None:
        if self.peer.admit((addr[0], addr[1]), data):
            self._on_datagram(data)

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable while the autopilot is not up yet: keep trying.
        logger.debug("UDP error %s", exc)


class UdpLink:
    """``udpout:`` (fixed peer, only its datagrams taken) or ``udpin:`` (answers the sender
    of the latest valid packet)."""

    def __init__(self, connection: UdpConnection, on_data: Callable[[bytes], None]) -> None:
        """``on_data`` receives each datagram taken."""
        self.connection = connection
        self.peer = UdpPeer(connection.text)
        """Which sender is taken and answered; its ``ignored_datagrams`` counts the rest."""
        self._protocol = _Datagrams(on_data, self.peer)

    @property
    def problem(self) -> str | None:
        """None once a peer is known (udpout: always); else what is missing."""
        if self.peer.peer is None:
            return f"nothing valid received on port {self.connection.port}"
        return None

    @property
    def local_address(self) -> Address | None:
        """The bound (host, port); None before :meth:`open`."""
        transport = self._protocol.transport
        if transport is None:
            return None
        sockname = transport.get_extra_info("sockname")
        return str(sockname[0]), int(sockname[1])

    async def open(self) -> None:
        """Resolve and bind (raises LinkOpenError naming the connection string)."""
        loop = asyncio.get_running_loop()
        connection = self.connection
        try:
            if connection.mode == "out":
                # Resolved once here: sendto() would resolve a name on every datagram.
                infos = await loop.getaddrinfo(
                    connection.host, connection.port, type=socket.SOCK_DGRAM
                )
                family, _, _, _, address = infos[0]
                remote = (str(address[0]), int(address[1]))
                # Replies are taken from the remote alone (a host that is not it cannot
                # feed the node positions); a loopback remote is answered from loopback.
                # 0.0.0.0 (or ::) as a destination is this host, which replies from loopback.
                ip = ipaddress.ip_address(remote[0].partition("%")[0])
                loopback = ip.is_loopback or ip.is_unspecified
                v6 = family == socket.AF_INET6
                if ip.is_unspecified:
                    remote = ("::1" if v6 else "127.0.0.1", remote[1])
                if v6:
                    local = ("::1" if loopback else "::", 0)
                else:
                    local = ("127.0.0.1" if loopback else "0.0.0.0", 0)
                self.peer.fixed = self.peer.peer = remote
                await loop.create_datagram_endpoint(lambda: self._protocol, local_addr=local)
            else:
                await loop.create_datagram_endpoint(
                    lambda: self._protocol, local_addr=(connection.host, connection.port)
                )
        except socket.gaierror as err:
            raise LinkOpenError(
                f"cannot resolve host {connection.host!r} in {connection.text}: {err.strerror}"
            ) from err
        except OSError as err:
            raise LinkOpenError(f"cannot open {connection.text}: {err.strerror or err}") from err

    def send(self, packets: Iterable[bytes]) -> None:
        """Send each packet as one datagram to the peer."""
        transport = self._protocol.transport
        target = self.peer.peer
        if transport is None or target is None:
            return
        for packet in packets:
            transport.sendto(packet, target)

    async def close(self) -> None:
        """Close the socket."""
        if self._protocol.transport is not None:
            self._protocol.transport.close()


async def open_link(
    connection: str | Connection, on_data: Callable[[bytes], None]
) -> UdpLink | ReconnectingLink | TcpServerLink:
    """Open the link a connection string names; ``on_data`` gets what arrives (a datagram,
    or a stream chunk's whole packets). Raises ConnectionStringError or LinkOpenError."""
    parsed = parse_connection(connection) if isinstance(connection, str) else connection
    link: UdpLink | ReconnectingLink | TcpServerLink
    if isinstance(parsed, UdpConnection):
        link = UdpLink(parsed, on_data)
    elif isinstance(parsed, TcpConnection) and parsed.mode == "server":
        link = TcpServerLink(parsed, on_data)
    else:
        link = ReconnectingLink(parsed, on_data)
    await link.open()
    return link


class CommandLog:
    """CSV of every decision: autopilot time, mode, v, omega, stale neighbours."""

    HEADER = "time_s,mode,speed_m_s,omega_enu_rad_s,stale_neighbours\n"

    def __init__(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self._file: TextIO = path.open("w", encoding="utf-8")
        self._file.write(self.HEADER)

    def write(self, decision: Decision) -> None:
        stale = " ".join(str(j) for j in decision.stale_neighbours)
        self._file.write(
            f"{decision.time_s:.3f},{decision.mode.value},{decision.speed_m_s:.4f},"
            f"{decision.omega_enu_rad_s:.6f},{stale}\n"
        )

    def flush(self) -> None:
        self._file.flush()

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()


def _local_time() -> tuple[int, float]:
    """The wall clock as (Unix us, the same in s): the link is fed exactly the time its
    .tlog records, so a replay on the log's stamps sees the same times, to the bit."""
    stamp_us = units.s_to_us(time.time())
    return stamp_us, units.us_to_s(stamp_us)


async def _pump(
    link: GuidanceLink,
    stop: asyncio.Event,
    dispatch: Callable[[LinkOutput, int], None],
    tlog: TlogWriter | None,
    commands: CommandLog | None,
) -> None:
    """Start the link, then poll its timers until ``stop`` is set."""
    stamp, now = _local_time()
    dispatch(link.start(now), stamp)
    last_flush = now
    while not stop.is_set():
        with contextlib.suppress(asyncio.TimeoutError):
            await asyncio.wait_for(stop.wait(), POLL_INTERVAL_S)
        stamp, now = _local_time()
        dispatch(link.poll(now), stamp)
        if now - last_flush > 0.5:
            if tlog is not None:
                tlog.flush()
            if commands is not None:
                commands.flush()
            last_flush = now


async def _finish(link: GuidanceLink, dispatch: Callable[[LinkOutput, int], None]) -> None:
    """After ``stop``: let the link set back what it changed on the autopilot (bounded by
    the link's own timeout), the transports still open so that the answers arrive."""
    stamp, now = _local_time()
    dispatch(link.finish(now), stamp)
    while not link.finished(now):
        await asyncio.sleep(POLL_INTERVAL_S)
        stamp, now = _local_time()
        dispatch(link.finish(now), stamp)


async def run_link(
    link: GuidanceLink,
    connection: str,
    stop: asyncio.Event,
    shared: str | None = None,
    tlog_path: Path | None = None,
    command_log_path: Path | None = None,
) -> None:
    """Move packets between the link and its transports until ``stop`` is set.

    Raises what the link raises (e.g. AutopilotNotFoundError at start-up, its message
    then also saying what the transport saw, e.g. a TCP connection refused), and
    ConnectionStringError or LinkOpenError for a connection that cannot be used.
    """
    autopilot_connection = parse_connection(connection)
    shared_connection = parse_connection(shared) if shared is not None else None
    tlog = TlogWriter(tlog_path) if tlog_path is not None else None
    commands = CommandLog(command_log_path) if command_log_path is not None else None
    failure: list[BaseException] = []
    autopilot: LinkTransport | None = None
    shared_link: LinkTransport | None = None

    def dispatch(out: LinkOutput, stamp: int) -> None:
        if tlog is not None:
            for packet in out.received_packets:
                tlog.write(stamp, packet)
            for packet in out.to_autopilot:
                tlog.write(stamp, packet)
        if autopilot is not None:
            autopilot.send(out.to_autopilot)
        if shared_link is not None and out.to_shared:
            shared_link.send(out.to_shared)
        if commands is not None:
            for decision in out.decisions:
                commands.write(decision)

    def guarded(fn: Callable[[bytes, float], LinkOutput]) -> Callable[[bytes], None]:
        def handler(data: bytes) -> None:
            stamp, now = _local_time()
            try:
                dispatch(fn(data, now), stamp)
            except Exception as exc:  # handed to run_link's caller, not swallowed
                failure.append(exc)
                stop.set()

        return handler

    try:
        autopilot = await open_link(autopilot_connection, guarded(link.receive))
        if shared_connection is not None:
            shared_link = await open_link(shared_connection, guarded(link.receive_shared))
        try:
            await _pump(link, stop, dispatch, tlog, commands)
        except AutopilotNotFoundError as err:
            problem = autopilot.problem
            if problem is None:
                raise
            raise AutopilotNotFoundError(f"{err} ({connection}: {problem})") from err
        if not failure:
            await _finish(link, dispatch)
    finally:
        for transport in (autopilot, shared_link):
            if transport is not None:
                await transport.close()
        if tlog is not None:
            tlog.close()
        if commands is not None:
            commands.close()
    if failure:
        raise failure[0]

"""Asyncio UDP adapter of :class:`~mavlink_bridge.companion.link.GuidanceLink`.

Connection strings (pymavlink's spelling):

- ``udpout:HOST:PORT``: send to HOST:PORT and take replies from there (the SITL endpoint
  and ArduPilot's ``udpin`` ports; the node sends first, its HEARTBEAT).
- ``udpin:HOST:PORT`` (or ``udp:HOST:PORT``): bind HOST:PORT and answer whoever sent
  last (an autopilot or a router configured to send to this port, e.g. ArduPilot
  ``--serial1 udpclient:...`` or mavlink-router).

TCP and serial links are not implemented (a stream needs its own packet framing): put
mavlink-router or MAVProxy in front of such a link and give the node a UDP port.

The local clock is the wall clock (Unix seconds), so the optional .tlog written here
carries the usual Unix microsecond stamps and a replay can feed the same times.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO, cast

from guidance.node import Decision
from mavlink_bridge.companion.link import GuidanceLink, LinkOutput
from mavlink_bridge.errors import MavlinkBridgeError
from mavlink_bridge.wire import units
from mavlink_bridge.wire.tlog import TlogWriter

logger = logging.getLogger(__name__)

POLL_INTERVAL_S = 0.01
"""Wall time between polls of the link's timers, s."""
Address = tuple[str, int]


class ConnectionStringError(MavlinkBridgeError, ValueError):
    """A connection string the node cannot use."""


@dataclass(frozen=True)
class UdpAddress:
    """A parsed UDP connection string."""

    mode: str
    """"out" (send to the address) or "in" (bind the address)."""
    host: str
    port: int


def parse_connection(text: str) -> UdpAddress:
    """Parse ``udpout:HOST:PORT``, ``udpin:HOST:PORT`` or ``udp:HOST:PORT``."""
    parts = text.split(":")
    if len(parts) != 3 or parts[0] not in ("udpout", "udpin", "udp"):
        raise ConnectionStringError(
            f"unsupported connection {text!r}: expected udpout:HOST:PORT or udpin:HOST:PORT "
            "(TCP and serial: put mavlink-router or MAVProxy in front and use UDP)"
        )
    kind, host, port_text = parts
    host = host.removeprefix("//")
    try:
        port = int(port_text)
    except ValueError as err:
        raise ConnectionStringError(f"{text!r}: port {port_text!r} is not a number") from err
    if not 0 <= port <= 65535:
        raise ConnectionStringError(f"{text!r}: port {port} out of range")
    return UdpAddress("out" if kind == "udpout" else "in", host or "0.0.0.0", port)


class _Datagrams(asyncio.DatagramProtocol):
    def __init__(self, on_datagram: Callable[[bytes, Address], None]) -> None:
        self._on_datagram = on_datagram
        self.transport: asyncio.DatagramTransport | None = None
        self.peer: Address | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = cast(asyncio.DatagramTransport, transport)

    def datagram_received(self, data: bytes, addr: Address) -> None:
        self.peer = (addr[0], addr[1])
        self._on_datagram(data, addr)

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable while the autopilot is not up yet: keep trying.
        logger.debug("UDP error %s", exc)

    def send(self, packets: list[bytes], fixed: Address | None) -> None:
        target = fixed or self.peer
        if self.transport is None or target is None:
            return
        for packet in packets:
            self.transport.sendto(packet, target)


async def _open(
    address: UdpAddress, on_datagram: Callable[[bytes, Address], None]
) -> tuple[_Datagrams, Address | None]:
    loop = asyncio.get_running_loop()
    protocol = _Datagrams(on_datagram)
    if address.mode == "out":
        await loop.create_datagram_endpoint(lambda: protocol, local_addr=("0.0.0.0", 0))
        return protocol, (address.host, address.port)
    await loop.create_datagram_endpoint(lambda: protocol, local_addr=(address.host, address.port))
    return protocol, None


class CommandLog:
    """CSV of every decision: autopilot time, mode, v, omega, stale neighbours."""

    HEADER = "time_s,mode,speed_m_s,turn_rate_rad_s,stale_neighbours\n"

    def __init__(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self._file: TextIO = path.open("w", encoding="utf-8")
        self._file.write(self.HEADER)

    def write(self, decision: Decision) -> None:
        stale = " ".join(str(j) for j in decision.stale_neighbours)
        self._file.write(
            f"{decision.time_s:.3f},{decision.mode.value},{decision.speed_m_s:.4f},"
            f"{decision.turn_rate_rad_s:.6f},{stale}\n"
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


async def run_link(
    link: GuidanceLink,
    connection: str,
    stop: asyncio.Event,
    shared: str | None = None,
    tlog_path: Path | None = None,
    command_log_path: Path | None = None,
) -> None:
    """Move datagrams between the link and its sockets until ``stop`` is set.

    Raises what the link raises (e.g. AutopilotNotFoundError at start-up).
    """
    autopilot_address = parse_connection(connection)
    shared_address = parse_connection(shared) if shared is not None else None
    tlog = TlogWriter(tlog_path) if tlog_path is not None else None
    commands = CommandLog(command_log_path) if command_log_path is not None else None
    failure: list[BaseException] = []
    autopilot: _Datagrams | None = None
    shared_socket: _Datagrams | None = None
    autopilot_target: Address | None = None
    shared_target: Address | None = None

    def dispatch(out: LinkOutput, stamp: int) -> None:
        if tlog is not None:
            for packet in out.received_packets:
                tlog.write(stamp, packet)
            for packet in out.to_autopilot:
                tlog.write(stamp, packet)
        if autopilot is not None:
            autopilot.send(out.to_autopilot, autopilot_target)
        if shared_socket is not None and out.to_shared:
            shared_socket.send(out.to_shared, shared_target)
        if commands is not None:
            for decision in out.decisions:
                commands.write(decision)

    def guarded(fn: Callable[[bytes, float], LinkOutput]) -> Callable[[bytes, Address], None]:
        def handler(data: bytes, addr: Address) -> None:
            stamp, now = _local_time()
            try:
                dispatch(fn(data, now), stamp)
            except Exception as exc:  # handed to run_link's caller, not swallowed
                failure.append(exc)
                stop.set()

        return handler

    try:
        autopilot, autopilot_target = await _open(autopilot_address, guarded(link.receive))
        if shared_address is not None:
            shared_socket, shared_target = await _open(shared_address, guarded(link.receive_shared))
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
    finally:
        for sock in (autopilot, shared_socket):
            if sock is not None and sock.transport is not None:
                sock.transport.close()
        if tlog is not None:
            tlog.close()
        if commands is not None:
            commands.close()
    if failure:
        raise failure[0]

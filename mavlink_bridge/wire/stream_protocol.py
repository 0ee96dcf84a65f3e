"""An asyncio protocol that turns a MAVLink byte stream (TCP, serial) into whole packets.

Shared by the companion's stream links (:mod:`mavlink_bridge.companion.stream_link`) and
the SITL endpoint's TCP ports (:mod:`mavlink_bridge.autopilot.tcp`). It holds no MAVLink
logic: the bytes go through :class:`~mavlink_bridge.wire.framing.StreamSplitter`, and
every chunk's complete packets are handed on back to back, as one datagram, so that the
sans-I/O cores decode a stream exactly as they decode UDP.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable, Iterable
from typing import cast

from mavlink_bridge.wire.framing import DropReason, StreamSplitter

logger = logging.getLogger(__name__)

MAX_WRITE_BUFFER_BYTES = 4096
"""Bytes queued for a peer beyond which new packets are dropped, not queued: a slow
radio or a peer that stopped reading must not turn into seconds of stale commands (an
ArduPilot serial port drops when its buffer is full, too). 4 KiB is about 0.7 s at
57600 baud, and more than a second of the node's or the endpoint's traffic on TCP."""


class PacketStreamProtocol(asyncio.Protocol):
    """One stream connection: packets out of received bytes, packets into sent bytes."""

    def __init__(
        self,
        on_data: Callable[[PacketStreamProtocol, bytes], None],
        on_lost: Callable[[PacketStreamProtocol, Exception | None], None],
        on_made: Callable[[PacketStreamProtocol], None] | None = None,
    ) -> None:
        """``on_data`` gets the whole packets of each chunk back to back; ``on_lost`` the
        reason the connection ended (None: closed by the peer or by us)."""
        self._on_data = on_data
        self._on_lost = on_lost
        self._on_made = on_made
        self.splitter = StreamSplitter()
        self.transport: asyncio.Transport | None = None
        self.peer = "?"
        """The peer's address (``HOST:PORT``) or device, for messages."""
        self.drops: dict[DropReason, int] = {}
        """What the splitter dropped, by reason."""
        self.send_dropped = 0
        """Packets dropped because :data:`MAX_WRITE_BUFFER_BYTES` were queued."""

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = cast(asyncio.Transport, transport)
        peer = transport.get_extra_info("peername")
        if isinstance(peer, tuple) and len(peer) >= 2:
            self.peer = f"{peer[0]}:{peer[1]}"
        else:
            serial = getattr(transport, "serial", None)  # serial_asyncio_fast's transport
            self.peer = str(getattr(serial, "port", None) or "serial port")
        if self._on_made is not None:
            self._on_made(self)

    def data_received(self, data: bytes) -> None:
        chunk = self.splitter.feed(data)
        for reason in chunk.drops:
            self.drops[reason] = self.drops.get(reason, 0) + 1
        if chunk.packets:
            self._on_data(self, chunk.data)

    def connection_lost(self, exc: Exception | None) -> None:
        self.transport = None
        self._on_lost(self, exc)

    @property
    def connected(self) -> bool:
        """Whether the connection is open."""
        return self.transport is not None and not self.transport.is_closing()

    def send(self, packets: Iterable[bytes]) -> int:
        """Queue packets for the peer; returns how many were dropped (buffer full)."""
        transport = self.transport
        if transport is None or transport.is_closing():
            return 0
        dropped = 0
        for packet in packets:
            if transport.get_write_buffer_size() > MAX_WRITE_BUFFER_BYTES:
                dropped += 1
                continue
            transport.write(packet)
        if dropped:
            if self.send_dropped == 0:
                logger.warning(
                    "%s: the peer does not keep up, packets dropped (more than %d bytes queued)",
                    self.peer,
                    MAX_WRITE_BUFFER_BYTES,
                )
            self.send_dropped += dropped
        return dropped

    def close(self) -> None:
        """Close the connection (``on_lost`` follows from the event loop)."""
        if self.transport is not None:
            self.transport.close()

"""A shared MAVLink network on one UDP port: every datagram goes to every other member.

Stands in for a telemetry mesh (or mavlink-router with several outputs) in SITL: each
guidance node with telemetry neighbours sends its autopilot's GLOBAL_POSITION_INT here
(``--shared udpout:HOST:PORT``) and receives the others'. A member is any address that
has sent something. Bytes are relayed unchanged, never decoded.
"""

from __future__ import annotations

import asyncio
import logging
from typing import cast

logger = logging.getLogger(__name__)

Address = tuple[str, int]


class SharedNetworkHub(asyncio.DatagramProtocol):
    """The relay (bind it with ``loop.create_datagram_endpoint``)."""

    def __init__(self) -> None:
        self.members: list[Address] = []
        self.transport: asyncio.DatagramTransport | None = None
        self.relayed = 0

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = cast(asyncio.DatagramTransport, transport)

    def datagram_received(self, data: bytes, addr: Address) -> None:
        sender = (addr[0], addr[1])
        if sender not in self.members:
            self.members.append(sender)
            logger.info("shared network: member %s:%d", *sender)
        if self.transport is None:
            return
        for member in self.members:
            if member != sender:
                self.transport.sendto(data, member)
                self.relayed += 1

    def error_received(self, exc: Exception) -> None:
        logger.debug("shared network: %s", exc)

    @property
    def port(self) -> int | None:
        """Bound port (None before binding)."""
        if self.transport is None:
            return None
        return int(self.transport.get_extra_info("sockname")[1])


async def serve_hub(host: str, port: int, stop: asyncio.Event, on_bound: object = None) -> None:
    """Relay on ``host:port`` until ``stop`` is set; ``on_bound(port)`` once bound."""
    loop = asyncio.get_running_loop()
    hub = SharedNetworkHub()
    transport, _ = await loop.create_datagram_endpoint(lambda: hub, local_addr=(host, port))
    try:
        if callable(on_bound):
            on_bound(hub.port)
        await stop.wait()
    finally:
        transport.close()

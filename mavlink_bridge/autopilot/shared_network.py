"""A shared MAVLink network on one UDP port: every datagram goes to every other member.

Stands in for a telemetry mesh (or mavlink-router with several outputs) in SITL: each
guidance node with telemetry neighbours sends its autopilot's GLOBAL_POSITION_INT here
(``--shared udpout:HOST:PORT``) and receives the others'. A member is any address that
has sent something. Bytes are relayed unchanged, never decoded.

With :class:`SharedFaults`, the relay injects the mission's faults on the shared network
(``link: shared``) as the in-memory network does: a datagram from member i goes through
the "up" channel of agent i, and each copy that arrives goes to every other member j
through the "down" channel of agent j (delivered as it comes out, as in memory). A
member's agent is its packets' system id less one. The relay has no clock of its own: its
simulated time is the newest ``time_boot_ms`` of the GLOBAL_POSITION_INT it relayed (the
autopilots boot at simulated time 0), and a copy delayed past it waits until a later
datagram moves that clock on.
"""

from __future__ import annotations

import asyncio
import heapq
import logging
import struct
from dataclasses import dataclass, field
from typing import cast

from mavlink_bridge.network.faults import FaultCounters, LinkChannels
from mavlink_bridge.wire.framing import V1_MARKER, V2_MARKER, first_message_id

logger = logging.getLogger(__name__)

Address = tuple[str, int]

GLOBAL_POSITION_INT_ID = 33


def system_id(datagram: bytes) -> int | None:
    """The system id in the header of the packet that starts ``datagram``."""
    if len(datagram) >= 10 and datagram[0] == V2_MARKER:
        return datagram[5]
    if len(datagram) >= 6 and datagram[0] == V1_MARKER:
        return datagram[3]
    return None


def position_time_s(datagram: bytes) -> float | None:
    """The ``time_boot_ms`` of a GLOBAL_POSITION_INT that starts ``datagram``, s."""
    if first_message_id(datagram) != GLOBAL_POSITION_INT_ID:
        return None
    header = 10 if datagram[0] == V2_MARKER else 6
    # time_boot_ms, a uint32, is the payload's first field (MAVLink 2 trims trailing zeros).
    raw = datagram[header : header + min(4, datagram[1])].ljust(4, b"\x00")
    return float(struct.unpack("<I", raw)[0]) / 1000.0


@dataclass(order=True)
class _Held:
    due_s: float
    order: int
    agent: int = field(compare=False)
    data: bytes = field(compare=False)


class SharedFaults:
    """The shared network's faults (sans-I/O): fed each datagram with its sender's agent,
    returns the (receiving agent, bytes) that arrive now."""

    def __init__(self, channels: LinkChannels) -> None:
        self._up = channels.shared_up
        self._down = channels.shared_down
        self.clock_s = 0.0
        """The relay's simulated time: the newest position time relayed, s."""
        self._held: list[_Held] = []
        self._order = 0

    @property
    def counters(self) -> dict[str, FaultCounters]:
        """Counters of the channels with faults, by name."""
        return {c.name: c.counters for c in (*self._up, *self._down) if c.active}

    @property
    def held(self) -> int:
        """Copies still delayed."""
        return len(self._held)

    def relay(self, sender: int | None, data: bytes, members: list[int]) -> list[tuple[int, bytes]]:
        """What arrives, now, of ``data`` from agent ``sender`` (None: not an agent, relayed
        unfaulted) and of earlier delayed copies, to ``members`` (agents) other than the
        sender."""
        stamp = position_time_s(data)
        if stamp is not None:
            self.clock_s = max(self.clock_s, stamp)
        now_s = self.clock_s
        out: list[tuple[int, bytes]] = []
        while self._held and self._held[0].due_s <= now_s + 1e-12:
            item = heapq.heappop(self._held)
            out += self._fan_out(item.agent, item.data, members, now_s)
        if sender is None or not 0 <= sender < len(self._up):
            return out + [(m, data) for m in members if m != sender]
        for due_s, copy in self._up[sender].send(data, now_s):
            if due_s <= now_s:
                out += self._fan_out(sender, copy, members, now_s)
            else:
                self._order += 1
                heapq.heappush(self._held, _Held(due_s, self._order, sender, copy))
        return out

    def _fan_out(
        self, sender: int, data: bytes, members: list[int], now_s: float
    ) -> list[tuple[int, bytes]]:
        out = []
        for member in members:
            if member == sender:
                continue
            if 0 <= member < len(self._down):
                out += [(member, copy) for _, copy in self._down[member].send(data, now_s)]
            else:
                out.append((member, data))
        return out


class SharedNetworkHub(asyncio.DatagramProtocol):
    """The relay (bind it with ``loop.create_datagram_endpoint``)."""

    def __init__(self, faults: SharedFaults | None = None) -> None:
        self.members: list[Address] = []
        self.transport: asyncio.DatagramTransport | None = None
        self.relayed = 0
        self.faults = faults
        self._agents: dict[Address, int | None] = {}

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = cast(asyncio.DatagramTransport, transport)

    def datagram_received(self, data: bytes, addr: Address) -> None:
        sender = (addr[0], addr[1])
        if sender not in self.members:
            self.members.append(sender)
            logger.info("shared network: member %s:%d", *sender)
        if self.transport is None:
            return
        if self.faults is not None:
            self._relay_faulted(sender, data)
            return
        for member in self.members:
            if member != sender:
                self.transport.sendto(data, member)
                self.relayed += 1

    def _relay_faulted(self, sender: Address, data: bytes) -> None:
        assert self.faults is not None and self.transport is not None
        if self._agents.get(sender) is None:
            sysid = system_id(data)
            self._agents[sender] = None if sysid is None else sysid - 1
        agents = [self._agents.get(m) for m in self.members]
        by_agent = {a: m for m, a in zip(self.members, agents, strict=True) if a is not None}
        for agent, copy in self.faults.relay(self._agents[sender], data, list(by_agent)):
            self.transport.sendto(copy, by_agent[agent])
            self.relayed += 1

    def error_received(self, exc: Exception) -> None:
        logger.debug("shared network: %s", exc)

    @property
    def port(self) -> int | None:
        """Bound port (None before binding)."""
        if self.transport is None:
            return None
        return int(self.transport.get_extra_info("sockname")[1])


async def serve_hub(
    host: str,
    port: int,
    stop: asyncio.Event,
    on_bound: object = None,
    faults: SharedFaults | None = None,
) -> None:
    """Relay on ``host:port`` until ``stop`` is set; ``on_bound(port)`` once bound."""
    loop = asyncio.get_running_loop()
    hub = SharedNetworkHub(faults)
    transport, _ = await loop.create_datagram_endpoint(lambda: hub, local_addr=(host, port))
    try:
        if callable(on_bound):
            on_bound(hub.port)
        await stop.wait()
    finally:
        transport.close()

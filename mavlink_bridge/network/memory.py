"""An in-memory network: autopilot endpoints and guidance links in one process, one clock.

The same sans-I/O objects that ``formation sitl`` and ``formation guide`` put behind
sockets (:class:`~mavlink_bridge.autopilot.endpoint.AutopilotEndpoint`,
:class:`~mavlink_bridge.companion.link.GuidanceLink`) exchange the same bytes here through
a virtual network on the simulated clock: no sockets, no threads, nothing read from the
wall clock, so a run is a pure function of its inputs and seeds, and runs as fast as the
CPU allows.

Clocks: the fleet's simulated time ``t``; every node's local clock reads
``unix_time_at_start_s + t`` in whole microseconds (what a node's .tlog stamps), and every
endpoint stamps its .tlog with the same mapping, as the UDP runner does.

Order within one step of ``step_s`` (the SITL runner's): datagrams due by ``t`` are
delivered in order of arrival time (ties in order of sending), each reply entering the
network at ``t``; then every link is polled; then the fleet takes the endpoints' commands,
steps, and every endpoint's telemetry of the new time enters the network. A datagram sent
at ``t`` without faults arrives at ``t`` and is handled in the next step's delivery, so each
hop costs at most one step, as a fast local socket does.

Faults (:mod:`mavlink_bridge.network.faults`) act on each agent's autopilot link ("up":
node to autopilot, "down": autopilot to node) and on the shared network that carries
telemetry neighbours ("up": node to the network, "down": network to the node).
"""

from __future__ import annotations

import heapq
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, NamedTuple

import numpy as np

from guidance.mission import LinkFault
from guidance.node import Decision
from mavlink_bridge.autopilot.adsb import Traffic
from mavlink_bridge.autopilot.endpoint import AutopilotEndpoint
from mavlink_bridge.autopilot.vehicle import AutopilotCommand, VehicleFleet, aircraft_states
from mavlink_bridge.companion.link import GuidanceLink, LinkOutput
from mavlink_bridge.network.faults import FaultChannel, FaultCounters, link_channels
from mavlink_bridge.wire import units
from mavlink_bridge.wire.tlog import TlogWriter

Destination = Literal["endpoint", "link", "shared"]


@dataclass(frozen=True)
class MemoryLogs:
    """Where the in-memory run writes what the UDP run would."""

    endpoint_tlog_dir: Path | None = None
    """One sysid<N>.tlog per aircraft (the autopilot side); None: none."""
    link_tlog_paths: Sequence[Path] | None = None
    """One .tlog per guidance link (the node side), by agent; None: none."""


@dataclass
class MemoryStats:
    """What an in-memory run did."""

    sim_time_s: float = 0.0
    steps: int = 0
    datagrams: int = 0
    """Datagrams that entered the network."""
    channels: dict[str, FaultCounters] = field(default_factory=dict)
    """Fault counters by channel name, for the channels that had faults."""


class _InFlight(NamedTuple):
    """A datagram on its way; ordered by arrival, then by sending (``order`` is unique, so
    the comparison never reaches the fields after it). A tuple: compared in C."""

    arrival_s: float
    order: int
    destination: Destination
    agent: int
    data: bytes


class MemoryNetwork:
    """A fleet, its endpoints and one guidance link per aircraft, stepped together."""

    def __init__(
        self,
        fleet: VehicleFleet,
        endpoints: Sequence[AutopilotEndpoint],
        links: Sequence[GuidanceLink],
        *,
        step_s: float,
        unix_time_at_start_s: float,
        faults: Sequence[LinkFault] = (),
        rng: np.random.Generator | None = None,
        logs: MemoryLogs | None = None,
        on_decisions: Callable[[int, list[Decision]], None] | None = None,
    ) -> None:
        """``links[i]`` flies ``endpoints[i]``'s aircraft; ``rng`` draws the faults (one
        child generator per channel, so adding a channel does not change the others)."""
        if len(endpoints) != len(links):
            raise ValueError(f"{len(endpoints)} endpoints but {len(links)} links")
        self.fleet = fleet
        self.endpoints = list(endpoints)
        self.links = list(links)
        self.step_s = step_s
        self._unix_start_s = unix_time_at_start_s
        self._sim_start_s = fleet.time_s
        self._queue: list[_InFlight] = []
        self._order = 0
        self._last_commands: list[AutopilotCommand | None] = [None] * len(endpoints)
        self._peer_known = [False] * len(endpoints)
        self.on_decisions = on_decisions
        """Called with (agent, decisions) as each link decides (e.g. a command log)."""
        self.stats = MemoryStats()
        n = len(endpoints)
        channels = link_channels(faults, n, rng or np.random.default_rng(0))
        self._up, self._down = channels.up, channels.down
        self._shared_up, self._shared_down = channels.shared_up, channels.shared_down
        for ch in channels.all():
            if ch.active:
                self.stats.channels[ch.name] = ch.counters
        logs = logs or MemoryLogs()
        self._endpoint_tlogs: list[TlogWriter | None] = [
            None
            if logs.endpoint_tlog_dir is None
            else TlogWriter(logs.endpoint_tlog_dir / f"sysid{e.system_id}.tlog")
            for e in self.endpoints
        ]
        paths = logs.link_tlog_paths
        if paths is not None and len(paths) != n:
            raise ValueError(f"{len(paths)} link tlog paths for {n} links")
        self._link_tlogs: list[TlogWriter | None] = [
            None if paths is None else TlogWriter(paths[i]) for i in range(n)
        ]
        self._started = False

    # -- clocks ---------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        """Simulated time, s."""
        return self.fleet.time_s

    def local_time_us(self, sim_time_s: float) -> int:
        """The nodes' local clock (and every tlog's stamp) at ``sim_time_s``, Unix us."""
        return units.s_to_us(self._unix_start_s + sim_time_s - self._sim_start_s)

    def in_flight(self, destination: Destination, agent: int) -> int:
        """Datagrams sent towards ``destination`` of ``agent`` that have not arrived yet."""
        return len(self.datagrams_in_flight(destination, agent))

    def datagrams_in_flight(self, destination: Destination, agent: int) -> list[bytes]:
        """The datagrams :meth:`in_flight` counts, as they will arrive (corrupted ones
        included)."""
        return [d.data for d in self._queue if d.destination == destination and d.agent == agent]

    # -- the network ----------------------------------------------------------------------
    def _send(
        self, ch: FaultChannel, destination: Destination, agent: int, data: bytes, now_s: float
    ) -> None:
        self.stats.datagrams += 1
        for arrival_s, copy in ch.send(data, now_s):
            self._order += 1
            heapq.heappush(self._queue, _InFlight(arrival_s, self._order, destination, agent, copy))

    def _from_endpoint(self, agent: int, packets: list[bytes], now_s: float) -> None:
        if not self._peer_known[agent]:
            return  # as over UDP: an endpoint answers only once its client has spoken
        tlog = self._endpoint_tlogs[agent]
        stamp = self.local_time_us(now_s)
        for packet in packets:
            if tlog is not None:
                tlog.write(stamp, packet)
            self._send(self._down[agent], "link", agent, packet, now_s)

    def _from_link(self, agent: int, out: LinkOutput, now_s: float, stamp_us: int) -> None:
        tlog = self._link_tlogs[agent]
        if tlog is not None:
            for packet in out.received_packets:
                tlog.write(stamp_us, packet)
            for packet in out.to_autopilot:
                tlog.write(stamp_us, packet)
        for packet in out.to_autopilot:
            self._send(self._up[agent], "endpoint", agent, packet, now_s)
        for packet in out.to_shared:
            # The shared network relays to every other member (as autopilot.shared_network).
            self.stats.datagrams += 1
            for arrival_s, copy in self._shared_up[agent].send(packet, now_s):
                for other in range(len(self.links)):
                    if other != agent:
                        self._order += 1
                        heapq.heappush(
                            self._queue, _InFlight(arrival_s, self._order, "shared", other, copy)
                        )
        if out.decisions and self.on_decisions is not None:
            self.on_decisions(agent, out.decisions)

    def _deliver(self, item: _InFlight, now_s: float) -> None:
        agent = item.agent
        if item.destination == "endpoint":
            self._peer_known[agent] = True
            received = self.endpoints[agent].receive(item.data, now_s)
            tlog = self._endpoint_tlogs[agent]
            if tlog is not None:
                stamp = self.local_time_us(now_s)
                for packet in received.packets:
                    tlog.write(stamp, packet)
            self._from_endpoint(agent, received.replies, now_s)
            return
        stamp = self.local_time_us(now_s)
        local_s = units.us_to_s(stamp)
        if item.destination == "link":
            self._from_link(agent, self.links[agent].receive(item.data, local_s), now_s, stamp)
            return
        # The shared network's relay hop: its faults act on the way to each member.
        for _arrival, copy in self._shared_down[agent].send(item.data, now_s):
            out = self.links[agent].receive_shared(copy, local_s)
            self._from_link(agent, out, now_s, stamp)

    # -- the loop -------------------------------------------------------------------------
    def start(self) -> None:
        """The links' first packets (HEARTBEAT) at the start time (idempotent)."""
        if self._started:
            return
        self._started = True
        now_s = self.time_s
        stamp = self.local_time_us(now_s)
        for agent, link in enumerate(self.links):
            self._from_link(agent, link.start(units.us_to_s(stamp)), now_s, stamp)

    def step(self) -> None:
        """One step of ``step_s``: deliver, poll, then fly and publish."""
        self.start()
        now_s = self.time_s
        while self._queue and self._queue[0].arrival_s <= now_s + 1e-12:
            self._deliver(heapq.heappop(self._queue), now_s)
        stamp = self.local_time_us(now_s)
        for agent, link in enumerate(self.links):
            self._from_link(agent, link.poll(units.us_to_s(stamp)), now_s, stamp)
        for agent, endpoint in enumerate(self.endpoints):
            command = endpoint.command(now_s)
            if command != self._last_commands[agent]:
                self.fleet.set_command(agent, command)
                self._last_commands[agent] = command
        self.fleet.step(self.step_s)
        now_s = self.time_s
        states = aircraft_states(self.fleet.state())
        traffic = Traffic(states)
        for agent, endpoint in enumerate(self.endpoints):
            self._from_endpoint(agent, endpoint.tick(now_s, states[agent], traffic), now_s)
        self.stats.steps += 1
        self.stats.sim_time_s = now_s - self._sim_start_s

    def run(
        self,
        duration_s: float,
        stop: Callable[[float], bool] | None = None,
        progress: Callable[[float], None] | None = None,
    ) -> MemoryStats:
        """Step until ``duration_s`` of simulated time or until ``stop(t)`` says so.

        ``progress(t)`` is called after every step (keep it cheap). The tlogs are flushed
        when it returns (readable at once) and stay open for another run; :meth:`close`
        closes them.
        """
        end_s = self.time_s + duration_s
        try:
            while self.time_s < end_s - 1e-9:
                self.step()
                if progress is not None:
                    progress(self.time_s)
                if stop is not None and stop(self.time_s):
                    break
        finally:
            self.flush()
        return self.stats

    def flush(self) -> None:
        """Push every tlog's buffered records to the operating system."""
        for tlog in (*self._endpoint_tlogs, *self._link_tlogs):
            if tlog is not None:
                tlog.flush()

    def close(self) -> None:
        """Flush and close every tlog (idempotent)."""
        for tlog in (*self._endpoint_tlogs, *self._link_tlogs):
            if tlog is not None:
                tlog.close()

"""Lockstep: the SITL advances simulated time only when every guidance node has answered.

The barrier uses what MAVLink already carries. After each step's telemetry the runner
sends every endpoint's client a TIMESYNC request (tc1 = 0) whose ts1 is a fresh token; a
MAVLink component answers such a request with the same ts1 (the timesync protocol, which
ArduPilot, PX4 and MAVSDK follow, and so does the guidance link). A node handles its
datagrams in order and sends what a datagram causes before it reads the next one, so
when its answer arrives, everything it sent in reaction to the telemetry before the
request has arrived too (loopback UDP keeps order). If the endpoint sent anything while
waiting (a PARAM_VALUE, an ACK: replies the node will react to), the barrier asks again,
until a round passes in which the endpoint sent nothing but the request: then the chain of
causes that the step started is closed, and the next step may begin. The node does not
know that it is in lockstep, and flies a real autopilot unchanged.

Before the first step the runner waits until every endpoint has a client (each node's
first HEARTBEAT), so that every node starts at simulated time 0.

With link faults (:mod:`mavlink_bridge.network.faults`), the barrier's own exchange is
not faulted: its requests go past the downlink's faults and the answers to them
(:func:`is_timesync_answer`) past the uplink's. They are the simulator's clock, not the
link's traffic (the in-memory network, which needs no barrier, has none of them); the
node's own TIMESYNC requests, and the endpoint's answers to them, are faulted as any packet.

A node that does not answer within ``deadline_s`` of wall time is a stall: counted per
agent, logged with the agent, the simulated time and the reason, and the run goes on
without waiting for it (as it would against a real autopilot, whose clock does not wait).
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from mavlink_bridge.autopilot.udp import EndpointProtocol
from mavlink_bridge.wire.framing import V1_MARKER, V2_MARKER, first_message_id

logger = logging.getLogger(__name__)

TIMESYNC_ID = 111
"""MAVLINK_MSG_ID_TIMESYNC."""
MAX_ROUNDS_PER_STEP = 50
"""Barrier rounds in one step before the step is taken as stalled (a reply loop)."""


def is_timesync_answer(datagram: bytes) -> bool:
    """Whether ``datagram`` starts with a TIMESYNC answer (tc1 != 0). The endpoints send no
    TIMESYNC requests of their own, so from a node these answer the barrier's."""
    if first_message_id(datagram) != TIMESYNC_ID:
        return False
    header = 10 if datagram[0] == V2_MARKER else 6 if datagram[0] == V1_MARKER else 0
    # tc1, an int64, is the payload's first field (MAVLink 2 trims trailing zero bytes).
    tc1 = datagram[header : header + min(8, datagram[1])]
    return any(tc1)


@dataclass
class LockstepStats:
    """What the barrier waited for."""

    rounds: int = 0
    """TIMESYNC rounds, all agents together."""
    stalls: dict[int, int] = field(default_factory=dict)
    """Agent index -> steps on which it did not answer within the deadline."""
    never_connected: list[int] = field(default_factory=list)
    """Agents whose node had not spoken when the run started."""


class Lockstep:
    """The barrier of one runner: call :meth:`wait_for_clients` once, :meth:`barrier` per step."""

    def __init__(
        self, protocols: Sequence[EndpointProtocol], deadline_s: float, connect_s: float
    ) -> None:
        """``deadline_s``: wall time a node may take to answer a step; ``connect_s``: wall
        time to wait for every node's first datagram before the first step."""
        self._protocols = list(protocols)
        self.deadline_s = deadline_s
        self.connect_s = connect_s
        self.stats = LockstepStats()
        self._event = asyncio.Event()
        self._token = 0
        self._dead: dict[int, int] = {}
        """Agents that stalled -> the token last sent to them: not waited for until they
        answer it (then they rejoin)."""
        for protocol in self._protocols:
            protocol.on_received = self._event.set

    async def _wait_until(self, done: Callable[[], bool], timeout_s: float) -> bool:
        loop = asyncio.get_running_loop()
        end = loop.time() + timeout_s
        while not done():
            remaining = end - loop.time()
            if remaining <= 0:
                return False
            self._event.clear()
            try:
                await asyncio.wait_for(self._event.wait(), remaining)
            except TimeoutError:
                return bool(done())
        return True

    async def wait_for_clients(self) -> None:
        """Hold simulated time at its start until every endpoint has heard its client."""
        protocols = self._protocols
        connected = await self._wait_until(
            lambda: all(p.peer is not None for p in protocols), self.connect_s
        )
        if not connected:
            missing = [i for i, p in enumerate(protocols) if p.peer is None]
            self.stats.never_connected = missing
            self._dead.update(dict.fromkeys(missing, 0))
            logger.warning(
                "lockstep: agents %s had no guidance node after %.0f s; running without "
                "waiting for them",
                missing,
                self.connect_s,
            )

    async def barrier(self, now_s: float) -> None:
        """After the step at simulated time ``now_s``: wait until every node has answered."""
        for agent, token in list(self._dead.items()):
            protocol = self._protocols[agent]
            if token and protocol.endpoint.timesync_answered >= token:
                del self._dead[agent]
                logger.info("lockstep: agent %d answers again at t = %.2f s", agent, now_s)
        waiting = {
            i for i, p in enumerate(self._protocols) if p.peer is not None and i not in self._dead
        }
        self._probe_dead(now_s)
        rounds = 0
        while waiting and rounds < MAX_ROUNDS_PER_STEP:
            rounds += 1
            self._token += 1
            token = self._token
            sent_after_request: dict[int, int] = {}
            for agent in waiting:
                protocol = self._protocols[agent]
                protocol.send(protocol.endpoint.timesync_request(token), now_s, faults=False)
                sent_after_request[agent] = protocol.datagrams_sent
            self.stats.rounds += len(waiting)

            def answered(group: set[int] = waiting, t: int = token) -> bool:
                return all(self._protocols[a].endpoint.timesync_answered >= t for a in group)

            await self._wait_until(answered, self.deadline_s)
            again = set()
            for agent in waiting:
                protocol = self._protocols[agent]
                if protocol.endpoint.timesync_answered < token:
                    self._stall(agent, now_s, token, "no TIMESYNC answer")
                elif protocol.datagrams_sent > sent_after_request[agent]:
                    again.add(agent)  # replies went out meanwhile: wait for their effects
            waiting = again
        for agent in waiting:
            self._stall(agent, now_s, self._token, f"still exchanging after {rounds} rounds")

    def _probe_dead(self, now_s: float) -> None:
        """Ask each stalled node once per step, without waiting, so it can rejoin."""
        for agent in self._dead:
            protocol = self._protocols[agent]
            if protocol.peer is None:
                continue
            self._token += 1
            self._dead[agent] = self._token
            protocol.send(protocol.endpoint.timesync_request(self._token), now_s, faults=False)

    def _stall(self, agent: int, now_s: float, token: int, reason: str) -> None:
        self._dead[agent] = token
        self.stats.stalls[agent] = self.stats.stalls.get(agent, 0) + 1
        logger.warning(
            "lockstep: agent %d did not answer at t = %.2f s within %.1f s (%s); "
            "going on without waiting for it until it answers",
            agent,
            now_s,
            self.deadline_s,
            reason,
        )

"""Fault injection on one direction of one link, with Linux netem's meanings.

A :class:`FaultChannel` is fed each datagram with the simulated time it was sent and
returns the copies that arrive, each with its arrival time: none (lost), one, or two
(duplicated), possibly with a flipped bit (corrupted) and a delay. It is sans-I/O and
draws from the ``numpy.random.Generator`` it is given, so a run with the same seed injects
the same faults into the same packets, over UDP or in memory.

The stages, in netem's order, for each :class:`guidance.mission.LinkFault` that matches
the datagram (by its first message's type when the fault names messages):

1. cut windows: every packet sent in ``[start, end)`` is lost;
2. loss: independent (``loss_percent``), then Gilbert-Elliott (``burst``: p, r, 1-h, 1-k
   as ``netem loss gemodel``), the chain stepping once per matching packet;
3. corruption: one uniformly chosen bit of the datagram flipped (``corrupt_percent``);
4. duplication: a second copy (``duplicate_percent``), delayed on its own;
5. delay: ``delay_ms`` plus a uniform jitter of +- ``jitter_ms`` (never below 0), except
   that ``reorder_percent`` of the packets go at once and so overtake delayed ones (netem:
   "reorder needs a delay").

Several faults on one channel apply one after the other. :class:`FaultCounters` counts what
was done, per channel, so a run can report what it injected.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from guidance.mission import FaultDirection, LinkFault
from mavlink_bridge.errors import MavlinkBridgeError
from mavlink_bridge.wire.framing import first_message_id


class FaultConfigError(MavlinkBridgeError, ValueError):
    """A fault names something the MAVLink dialect does not have."""


@dataclass
class FaultCounters:
    """What one channel did to the datagrams it was given."""

    datagrams: int = 0
    """Datagrams sent into the channel."""
    delivered: int = 0
    """Copies that came out (duplicates count twice)."""
    cut: int = 0
    """Lost in a cut window."""
    lost: int = 0
    """Lost by independent loss."""
    burst_lost: int = 0
    """Lost by burst loss."""
    corrupted: int = 0
    duplicated: int = 0
    reordered: int = 0
    """Sent at once past a delay."""
    delayed: int = 0
    """Copies that arrived later than they were sent."""

    @property
    def dropped(self) -> int:
        """Datagrams that never arrived."""
        return self.cut + self.lost + self.burst_lost

    def as_dict(self) -> dict[str, int]:
        """The counts by name, for metrics.json."""
        return {
            "datagrams": self.datagrams,
            "delivered": self.delivered,
            "dropped": self.dropped,
            "cut": self.cut,
            "lost": self.lost,
            "burst_lost": self.burst_lost,
            "corrupted": self.corrupted,
            "duplicated": self.duplicated,
            "reordered": self.reordered,
            "delayed": self.delayed,
        }


@dataclass
class _Stage:
    fault: LinkFault
    message_ids: frozenset[int] | None
    bad_state: bool = False
    """The Gilbert-Elliott chain's state."""


@dataclass
class FaultChannel:
    """One direction of one link; ``name`` says which (for reports)."""

    name: str
    faults: Sequence[LinkFault]
    rng: np.random.Generator
    counters: FaultCounters = field(default_factory=FaultCounters)

    def __post_init__(self) -> None:
        self._stages = [_Stage(f, _message_ids(f)) for f in self.faults]

    @property
    def active(self) -> bool:
        """Whether any fault applies on this channel."""
        return bool(self._stages)

    def send(self, datagram: bytes, now_s: float) -> list[tuple[float, bytes]]:
        """The copies of ``datagram`` (sent at ``now_s``) that arrive, as (time s, bytes)."""
        counters = self.counters
        counters.datagrams += 1
        if not self._stages:
            counters.delivered += 1
            return [(now_s, datagram)]
        copies = [(now_s, datagram)]
        for stage in self._stages:
            if stage.message_ids is not None and (
                not datagram or first_message_id(datagram) not in stage.message_ids
            ):
                continue
            copies = [out for t, d in copies for out in self._apply(stage, t, d, now_s)]
            if not copies:
                break
        self.counters.delivered += len(copies)
        self.counters.delayed += sum(1 for t, _ in copies if t > now_s)
        return copies

    def _apply(
        self, stage: _Stage, at_s: float, datagram: bytes, sent_s: float
    ) -> list[tuple[float, bytes]]:
        fault, rng, c = stage.fault, self.rng, self.counters
        if any(start <= sent_s < end for start, end in fault.cuts_s):
            c.cut += 1
            return []
        if fault.loss_percent > 0 and rng.random() * 100.0 < fault.loss_percent:
            c.lost += 1
            return []
        burst = fault.burst
        if burst is not None:
            if stage.bad_state:
                stage.bad_state = not rng.random() * 100.0 < burst.leave_bad_percent
            else:
                stage.bad_state = rng.random() * 100.0 < burst.enter_bad_percent
            loss = burst.loss_bad_percent if stage.bad_state else burst.loss_good_percent
            if loss > 0 and rng.random() * 100.0 < loss:
                c.burst_lost += 1
                return []
        if fault.corrupt_percent > 0 and datagram and rng.random() * 100.0 < fault.corrupt_percent:
            bit = int(rng.integers(len(datagram) * 8))
            flipped = bytearray(datagram)
            flipped[bit // 8] ^= 1 << (bit % 8)
            datagram = bytes(flipped)
            c.corrupted += 1
        copies = [datagram]
        if fault.duplicate_percent > 0 and rng.random() * 100.0 < fault.duplicate_percent:
            copies.append(datagram)
            c.duplicated += 1
        out = []
        for copy in copies:
            delay_s = fault.delay_ms / 1000.0
            if fault.jitter_ms > 0:
                delay_s += rng.uniform(-fault.jitter_ms, fault.jitter_ms) / 1000.0
            if (
                delay_s > 0
                and fault.reorder_percent > 0
                and rng.random() * 100.0 < fault.reorder_percent
            ):
                delay_s = 0.0
                c.reordered += 1
            out.append((at_s + max(0.0, delay_s), copy))
        return out


def _message_ids(fault: LinkFault) -> frozenset[int] | None:
    if fault.messages is None:
        return None
    ids = set()
    for name in fault.messages:
        message_id = getattr(mavlink, f"MAVLINK_MSG_ID_{name}", None)
        if not isinstance(message_id, int):
            raise FaultConfigError(f"links.faults: messages: unknown MAVLink message {name!r}")
        ids.add(message_id)
    return frozenset(ids)


def applies(fault: LinkFault, link: str, direction: FaultDirection, agent: int | None) -> bool:
    """Whether ``fault`` acts on ``direction`` ("up" or "down") of ``link`` for ``agent``."""
    if fault.link != link or fault.direction not in (direction, "both"):
        return False
    return agent is None or fault.agents is None or agent in fault.agents


FAULT_SPAWN_INDEX = 2
"""Without a fault seed, the faults are drawn from child 2 of ``default_rng(seed)`` (the
fleet's turbulence is child 0, the ADS-B noise child 1)."""


def fault_generator(fault_seed: int | None, seed: int) -> np.random.Generator:
    """The generator of a run's faults: ``default_rng(fault_seed)`` (``links.fault_seed``,
    ``--fault-seed``) if set, else child :data:`FAULT_SPAWN_INDEX` of ``default_rng(seed)``
    (``--seed``). The in-memory network and ``formation sitl`` both draw theirs here."""
    if fault_seed is not None:
        return np.random.default_rng(fault_seed)
    return np.random.default_rng(seed).spawn(FAULT_SPAWN_INDEX + 1)[FAULT_SPAWN_INDEX]


@dataclass(frozen=True)
class LinkChannels:
    """The fault channels of a fleet's links, index = agent index."""

    up: list[FaultChannel]
    """Autopilot link, node to autopilot."""
    down: list[FaultChannel]
    """Autopilot link, autopilot to node (telemetry, ADS-B, replies)."""
    shared_up: list[FaultChannel]
    """Shared network, node to the network."""
    shared_down: list[FaultChannel]
    """Shared network, network to the node."""

    def all(self) -> list[FaultChannel]:
        """Every channel, in the order above."""
        return [*self.up, *self.down, *self.shared_up, *self.shared_down]


def link_channels(
    faults: Sequence[LinkFault], agents: int, rng: np.random.Generator
) -> LinkChannels:
    """Every channel of ``agents`` aircraft, one child generator of ``rng`` each, spawned in
    the order of :class:`LinkChannels` (adding a fault never changes another channel's
    draws). The in-memory network and the SITL over UDP both build theirs here, so a seed
    injects the same faults into the same packets in either."""
    n = agents
    generators = rng.spawn(4 * n)
    return LinkChannels(
        up=[channel(faults, "autopilot", "up", i, generators[i]) for i in range(n)],
        down=[channel(faults, "autopilot", "down", i, generators[n + i]) for i in range(n)],
        shared_up=[channel(faults, "shared", "up", i, generators[2 * n + i]) for i in range(n)],
        shared_down=[channel(faults, "shared", "down", i, generators[3 * n + i]) for i in range(n)],
    )


def channel(
    faults: Sequence[LinkFault],
    link: str,
    direction: FaultDirection,
    agent: int | None,
    rng: np.random.Generator,
) -> FaultChannel:
    """The channel of ``direction`` of ``link`` (of ``agent``) with the faults that act on it."""
    who = "" if agent is None else f" agent {agent}"
    return FaultChannel(
        f"{link}{who} {direction}",
        [f for f in faults if applies(f, link, direction, agent)],
        rng,
    )

"""Who an aircraft's UDP port answers, and how much any one sender may make it parse.

Sans-I/O: fed the sender's address and the simulated time, reading no clock and no
socket (:mod:`mavlink_bridge.autopilot.udp` puts them behind the socket).

:class:`~mavlink_bridge.wire.peer.PeerSelector` (in the wire room, shared with the node's
``udpin:`` links) decides whether a datagram's sender becomes the client that gets
the aircraft's telemetry. Only a sender of a well-formed packet (its CRC held) qualifies,
so junk never redirects telemetry. With signing on, the rule follows ArduPilot, which
keeps sending telemetry to unsigned listeners and requires only commands to be signed:
an unsigned sender may become the client while no validly signed sender has been seen;
once one has, only another validly signed sender may take the telemetry over (a restarted
node), and unsigned or wrongly signed packets from anyone else are refused, counted by
reason, and never re-pin the link (issue 15: an unsigned pymavlink client stole the
telemetry of the signed guidance node).

:class:`FloodLimiter` is a token bucket per source address ``(host, port)``: a datagram
from a source whose bucket is empty is dropped before it is parsed, and counted per
source. The buckets fill on the **simulated** clock. A guidance node's traffic is paced
by the telemetry it answers, which is paced by simulated time, so its rate per simulated
second is the same at 1x, at 10x or in lockstep, and one limit fits every clock. A flood
comes in wall time: in lockstep, the more it slows the loop, the less simulated time
passes and the fewer of its datagrams get through; while simulated time stands still
(before the first lockstep step) a source gets only its burst.
"""

from __future__ import annotations

import logging
from collections import OrderedDict
from dataclasses import dataclass

from mavlink_bridge.errors import MavlinkBridgeError

logger = logging.getLogger(__name__)

Address = tuple[str, int]

DEFAULT_FLOOD_RATE_HZ = 500.0
"""Datagrams per simulated second a source may send on average. A guidance node of the
J3Cub triangle sent at most 51 per simulated second in lockstep (its commands, HEARTBEAT
and TIMESYNC, plus an answer to the barrier every 20 ms step) and 16 free-running
(benchmarks/bench_flood.py): ten times that leaves room for a busier profile."""
DEFAULT_FLOOD_BURST = 500
"""Datagrams a source may send at once (its bucket's size): a node's whole configuration
exchange fits, even before the first lockstep step, while simulated time stands still."""
MAX_TRACKED_SOURCES = 256
"""Buckets kept; past this, the source heard from least recently is forgotten (it starts
again with a full bucket, which only ever favours it)."""
OTHER_SOURCES = "other"
"""Key of the drop counts of sources past MAX_TRACKED_SOURCES reported ones."""


class PeerGuardConfigError(MavlinkBridgeError, ValueError):
    """A flood limit is out of range."""


@dataclass(frozen=True)
class FloodLimit:
    """The per-source token bucket of an aircraft's UDP port."""

    rate_hz: float = DEFAULT_FLOOD_RATE_HZ
    """Datagrams per simulated second a source may send on average (math.inf: no limit)."""
    burst: int = DEFAULT_FLOOD_BURST
    """Datagrams a source may send at once."""

    def __post_init__(self) -> None:
        if not self.rate_hz > 0:
            raise PeerGuardConfigError(f"flood rate_hz must be > 0, got {self.rate_hz}")
        if self.burst < 1:
            raise PeerGuardConfigError(f"flood burst must be >= 1, got {self.burst}")


@dataclass
class _Bucket:
    tokens: float
    last_s: float


class FloodLimiter:
    """Token buckets by source address, filled on the simulated clock."""

    def __init__(self, limit: FloodLimit, max_sources: int = MAX_TRACKED_SOURCES) -> None:
        self.limit = limit
        self._max_sources = max_sources
        self._buckets: OrderedDict[Address, _Bucket] = OrderedDict()
        self.dropped_by_source: dict[str, int] = {}
        """Datagrams dropped unparsed, by ``host:port`` (at most ``max_sources`` keys, the
        rest under :data:`OTHER_SOURCES`)."""
        self.dropped = 0

    def allow(self, source: Address, now_s: float) -> bool:
        """Take a token of ``source``'s bucket at simulated time ``now_s``; False: drop."""
        limit = self.limit
        bucket = self._buckets.get(source)
        if bucket is None:
            if len(self._buckets) >= self._max_sources:
                self._buckets.popitem(last=False)
            bucket = self._buckets[source] = _Bucket(float(limit.burst), now_s)
        else:
            self._buckets.move_to_end(source)
            # Simulated time never runs back; a restarted clock just refills nothing.
            elapsed_s = max(0.0, now_s - bucket.last_s)
            bucket.tokens = min(float(limit.burst), bucket.tokens + elapsed_s * limit.rate_hz)
            bucket.last_s = now_s
        if bucket.tokens >= 1.0:
            bucket.tokens -= 1.0
            return True
        self.dropped += 1
        key = f"{source[0]}:{source[1]}"
        if key not in self.dropped_by_source and len(self.dropped_by_source) >= self._max_sources:
            key = OTHER_SOURCES
        if self.dropped_by_source.get(key, 0) == 0:
            logger.warning("flood from %s: dropping its datagrams past the rate limit", key)
        self.dropped_by_source[key] = self.dropped_by_source.get(key, 0) + 1
        return False

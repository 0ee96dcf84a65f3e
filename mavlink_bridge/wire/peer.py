"""Which remote a UDP socket takes datagrams from and answers (sans-I/O, no socket here).

A fixed peer (the node's ``udpout:HOST:PORT``, resolved once): only its datagrams are
taken; anyone else's are dropped and counted, the first one logged with its sender. A
pinned peer (``udpin:``, answering whoever sends to the port): only the sender of a
datagram that holds a well-formed packet (its CRC held) becomes the peer, so garbage can
neither redirect the answers nor reach the link; a new sender of a valid packet replaces
the peer (an autopilot or router that restarted on another port), logged.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

from mavlink_bridge.wire.framing import holds_valid_packet

logger = logging.getLogger(__name__)

Address = tuple[str, int]
"""(host, port) of a UDP sender, as the socket reports it (IPv6 scope fields dropped)."""


class UdpPeer:
    """The remote of one UDP socket: decides which datagrams are taken."""

    def __init__(self, name: str, fixed: Address | None = None) -> None:
        """``name`` (e.g. the connection string) prefixes the log lines; ``fixed``: the
        only remote accepted, else the peer is pinned by the first valid packet."""
        self.name = name
        self.fixed = fixed
        self.peer: Address | None = fixed
        """Where answers go; None until a valid packet arrived (pinned mode)."""
        self.ignored_datagrams = 0
        """Datagrams dropped: from another sender than the fixed remote, or holding no
        valid packet from another sender than the pinned peer."""
        self._logged = False

    def admit(
        self, sender: Address, data: bytes, is_valid: Callable[[bytes], bool] = holds_valid_packet
    ) -> bool:
        """Whether the datagram ``data`` from ``sender`` is taken (the peer's always are;
        ``is_valid`` is asked only about another sender's)."""
        if sender == self.peer:
            return True
        if self.fixed is not None or not is_valid(data):
            self.ignored_datagrams += 1
            if not self._logged:
                self._logged = True
                logger.warning(
                    "%s: dropped a datagram from %s:%d (%s); further ones are only counted",
                    self.name,
                    sender[0],
                    sender[1],
                    f"not the remote {self.fixed[0]}:{self.fixed[1]}"
                    if self.fixed is not None
                    else "no valid MAVLink packet in it",
                )
            return False
        if self.peer is not None:
            logger.info(
                "%s: peer %s:%d replaced by %s:%d", self.name, *self.peer, sender[0], sender[1]
            )
        else:
            logger.info("%s: peer %s:%d", self.name, sender[0], sender[1])
        self.peer = sender
        return True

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
from enum import Enum

from mavlink_bridge.wire.framing import holds_valid_packet
from mavlink_bridge.wire.signing import is_signed

logger = logging.getLogger(__name__)

Address = tuple[str, int]
"""(host, port) of a UDP sender, as the socket reports it (IPv6 scope fields dropped)."""


class Admission(Enum):
    """What :meth:`PeerSelector.admit` made of a datagram from a sender."""

    PEER = "peer"
    """From the current client: handled as usual."""
    PINNED = "pinned"
    """Its sender is the client from now on."""
    INVALID = "invalid"
    """No well-formed packet: not a client, not recorded."""
    UNSIGNED = "unsigned"
    """Signing on, a signed client already pinned, and this sender's packets unsigned."""
    BAD_SIGNATURE = "bad_signature"
    """Signing on, a signed client already pinned, and this sender's signatures failed."""

    @property
    def handled(self) -> bool:
        """Whether the datagram came from the client (as it is now)."""
        return self in (Admission.PEER, Admission.PINNED)


class PeerSelector:
    """The client of one aircraft's UDP port (see the module docstring)."""

    def __init__(self, signing: bool) -> None:
        """``signing``: whether the endpoint requires signed commands."""
        self.signing = signing
        self.peer: Address | None = None
        self.signed_peer_seen = False
        """A sender whose signature verified has been the client (signing on only)."""
        self.refused_unsigned = 0
        """Datagrams of unsigned packets refused as a client (a signed one is pinned)."""
        self.refused_bad_signature = 0
        """Datagrams of wrongly signed packets refused as a client (a signed one is pinned)."""
        self.invalid = 0
        """Datagrams from another sender than the client that held no well-formed packet."""

    def admit(self, sender: Address, packets: list[bytes], verified: int) -> Admission:
        """Decide on a datagram from ``sender``: ``packets`` are its well-formed packets
        (CRC held), ``verified`` how many of its messages carried a verified signature."""
        if sender == self.peer:
            if self.signing and verified:
                self.signed_peer_seen = True
            return Admission.PEER
        if not packets:
            self.invalid += 1
            return Admission.INVALID
        if self.signing and not verified:
            if self.signed_peer_seen:
                if any(is_signed(p) for p in packets):
                    self.refused_bad_signature += 1
                    return Admission.BAD_SIGNATURE
                self.refused_unsigned += 1
                return Admission.UNSIGNED
        elif self.signing:
            self.signed_peer_seen = True
        self.peer = sender
        return Admission.PINNED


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
        valid = self.fixed is None and is_valid(data)
        if not valid:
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
        # PeerSelector's rule without signing (the link verifies signatures itself).
        if self.peer is not None:
            logger.info(
                "%s: peer %s:%d replaced by %s:%d", self.name, *self.peer, sender[0], sender[1]
            )
        else:
            logger.info("%s: peer %s:%d", self.name, sender[0], sender[1])
        self.peer = sender
        return True

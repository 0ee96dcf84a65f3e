"""Splitting a UDP datagram into MAVLink packets and decoding them, never raising.

pymavlink's streaming parser keeps state between calls, so a truncated packet in one
datagram would swallow the start of the next. A datagram is a closed unit here: it is
framed on its own, each candidate packet is decoded with ``MAVLink.decode`` (which checks
the CRC), signatures are checked by :class:`~mavlink_bridge.wire.signing.SignatureVerifier`,
and anything that fails is counted and skipped by resynchronising on the next marker.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge.wire.signing import UNSIGNED_ALLOWED_MESSAGE_IDS, SignatureVerifier

V1_MARKER = 0xFE
V2_MARKER = 0xFD
_V1_OVERHEAD = 6 + 2
_V2_OVERHEAD = 10 + 2
_SIGNATURE_LEN = 13
_IFLAG_SIGNED = 0x01


class DropReason(Enum):
    """Why bytes of a datagram did not become a message."""

    GARBAGE = "garbage"
    """Bytes before or between packets that start no packet."""
    TRUNCATED = "truncated"
    """A packet header announces more bytes than the datagram holds."""
    BAD_PACKET = "bad_packet"
    """CRC, length or header check failed."""
    BAD_FLAGS = "bad_flags"
    """MAVLink 2 incompatibility flags this implementation does not know."""
    BAD_SIGNATURE = "bad_signature"
    """Signing is on and the packet is unsigned or its signature does not verify."""
    UNKNOWN_MESSAGE = "unknown_message"
    """A message id that the dialect does not define."""


@dataclass
class DecodeResult:
    """The messages of one datagram and what was dropped from it."""

    messages: list[mavlink.MAVLink_message] = field(default_factory=list)
    drops: list[DropReason] = field(default_factory=list)
    packets: list[bytes] = field(default_factory=list)
    """Bytes of every packet whose frame and CRC held (signature failures included)."""


def _message_id(packet: bytes) -> int:
    if packet[0] == V2_MARKER:
        return packet[7] | (packet[8] << 8) | (packet[9] << 16)
    return packet[5]


def first_message_id(data: bytes) -> int:
    """The message id in the header of the packet that starts ``data``; -1 if none does."""
    if len(data) >= 10 and data[0] == V2_MARKER:
        return _message_id(data)
    if len(data) >= 6 and data[0] == V1_MARKER:
        return _message_id(data)
    return -1


def decode_datagram(
    parser: mavlink.MAVLink, data: bytes, verifier: SignatureVerifier | None = None
) -> DecodeResult:
    """Decode every packet of one datagram.

    ``parser`` must have no signing key of its own; with a ``verifier`` every packet but
    RADIO_STATUS must carry a valid signature.
    """
    result = DecodeResult()
    i, n = 0, len(data)
    in_garbage = False
    while i < n:
        marker = data[i]
        if marker == V2_MARKER:
            if n - i < 3:
                result.drops.append(DropReason.TRUNCATED)
                break
            flags = data[i + 2]
            total = _V2_OVERHEAD + data[i + 1] + (_SIGNATURE_LEN if flags & _IFLAG_SIGNED else 0)
        elif marker == V1_MARKER:
            if n - i < 2:
                result.drops.append(DropReason.TRUNCATED)
                break
            flags = 0
            total = _V1_OVERHEAD + data[i + 1]
        else:
            if not in_garbage:
                result.drops.append(DropReason.GARBAGE)
                in_garbage = True
            i += 1
            continue
        in_garbage = False
        if i + total > n:
            result.drops.append(DropReason.TRUNCATED)
            i += 1  # the length byte may be the corrupted one: resynchronise
            continue
        if flags & ~_IFLAG_SIGNED:
            result.drops.append(DropReason.BAD_FLAGS)
            i += 1
            continue
        packet = bytes(data[i : i + total])
        try:
            message = parser.decode(bytearray(packet))
        except mavlink.MAVError:
            result.drops.append(DropReason.BAD_PACKET)
            i += 1
            continue
        if isinstance(message, mavlink.MAVLink_unknown):
            # decode() does not check the CRC of unknown ids, so the framing is not trusted.
            result.drops.append(DropReason.UNKNOWN_MESSAGE)
            i += 1
            continue
        i += total
        result.packets.append(packet)
        if verifier is not None and not (
            verifier.verify(packet) or _message_id(packet) in UNSIGNED_ALLOWED_MESSAGE_IDS
        ):
            result.drops.append(DropReason.BAD_SIGNATURE)
            continue
        result.messages.append(message)
    return result

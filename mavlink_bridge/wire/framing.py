"""Splitting MAVLink bytes into packets and decoding them, never raising.

pymavlink's streaming parser keeps state between calls, so a truncated packet in one
datagram would swallow the start of the next. A datagram is a closed unit here: it is
framed on its own, each candidate packet is decoded by
:func:`~mavlink_bridge.wire.codec.decode_packet` (pymavlink's ``MAVLink.decode`` to the
byte, which checks the CRC), signatures are checked by
:class:`~mavlink_bridge.wire.signing.SignatureVerifier`, and anything that fails is
counted and skipped by resynchronising on the next marker.

A byte stream (TCP, serial) has no datagram boundaries: :class:`StreamSplitter` keeps a
partial packet across chunks, checks each complete frame's CRC so that a false marker in
line noise cannot swallow real packets, and hands on whole packets, which then go through
:func:`decode_datagram` exactly as a datagram's do.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge.wire.codec import decode_packet, frame_crc, stored_crc
from mavlink_bridge.wire.signing import UNSIGNED_ALLOWED_MESSAGE_IDS, SignatureVerifier

V1_MARKER = 0xFE
V2_MARKER = 0xFD
_V1_OVERHEAD = 6 + 2
_V2_OVERHEAD = 10 + 2
_SIGNATURE_LEN = 13
_IFLAG_SIGNED = 0x01
_MARKERS = (V1_MARKER, V2_MARKER)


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


def _frame(data: bytes | bytearray, i: int, n: int) -> tuple[int, int] | None:
    """(total length, incompatibility flags) of the packet whose marker is at ``data[i]``;
    None while its header is incomplete."""
    if data[i] == V2_MARKER:
        if n - i < 3:
            return None
        flags = data[i + 2]
        return _V2_OVERHEAD + data[i + 1] + (_SIGNATURE_LEN if flags & _IFLAG_SIGNED else 0), flags
    if n - i < 2:
        return None
    return _V1_OVERHEAD + data[i + 1], 0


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
        if data[i] not in _MARKERS:
            if not in_garbage:
                result.drops.append(DropReason.GARBAGE)
                in_garbage = True
            i += 1
            continue
        in_garbage = False
        frame = _frame(data, i, n)
        if frame is None:
            result.drops.append(DropReason.TRUNCATED)
            break
        total, flags = frame
        if i + total > n:
            result.drops.append(DropReason.TRUNCATED)
            i += 1  # the length byte may be the corrupted one: resynchronise
            continue
        if flags & ~_IFLAG_SIGNED:
            result.drops.append(DropReason.BAD_FLAGS)
            i += 1
            continue
        # A datagram is usually one whole packet: no copy then.
        whole = i == 0 and total == n and type(data) is bytes
        packet = data if whole else bytes(data[i : i + total])
        try:
            message = decode_packet(parser, packet)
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


@dataclass
class StreamChunk:
    """The whole packets that one chunk of a stream completed, and what was dropped."""

    packets: list[bytes] = field(default_factory=list)
    """Packets whose frame and CRC held, in stream order (signatures not checked yet)."""
    drops: list[DropReason] = field(default_factory=list)
    """GARBAGE (once per run of bytes that start no packet), BAD_PACKET (a CRC that
    failed: resynchronised one byte on), BAD_FLAGS, UNKNOWN_MESSAGE (no CRC to check)."""

    @property
    def data(self) -> bytes:
        """The packets back to back, as one datagram for :func:`decode_datagram`."""
        return b"".join(self.packets)


class StreamSplitter:
    """Cuts a MAVLink byte stream into whole packets (sans-I/O: fed chunks, never raising).

    A packet split across chunks is kept until its last byte arrives. A frame is handed
    on only when its CRC (with the message's CRC_EXTRA) holds, so garbage that happens to
    contain a marker costs at most a wait for the bytes it announces, never a real packet:
    on a bad CRC the splitter resynchronises one byte after the false marker. Messages
    the dialect does not know cannot be checked and are skipped the same way.
    """

    def __init__(self) -> None:
        self._buffer = bytearray()
        self._in_garbage = False

    @property
    def pending_bytes(self) -> int:
        """Bytes held back: the start of a packet whose end has not arrived."""
        return len(self._buffer)

    def reset(self) -> None:
        """Forget a partial packet (the stream was closed and a new one opened)."""
        self._buffer.clear()
        self._in_garbage = False

    def feed(self, data: bytes) -> StreamChunk:
        """Add the next chunk of the stream; returns the packets it completed."""
        chunk = StreamChunk()
        buffer = self._buffer
        buffer += data
        i, n = 0, len(buffer)
        while i < n:
            if buffer[i] not in _MARKERS:
                if not self._in_garbage:
                    chunk.drops.append(DropReason.GARBAGE)
                    self._in_garbage = True
                i += 1
                continue
            self._in_garbage = False
            frame = _frame(buffer, i, n)
            if frame is None:
                break
            total, flags = frame
            if flags & ~_IFLAG_SIGNED:
                chunk.drops.append(DropReason.BAD_FLAGS)
                i += 1
                continue
            if i + total > n:
                break
            packet = bytes(buffer[i : i + total])
            reason = _check_crc(packet)
            if reason is not None:
                chunk.drops.append(reason)
                i += 1
                continue
            chunk.packets.append(packet)
            i += total
        del buffer[:i]
        return chunk


def _check_crc(packet: bytes) -> DropReason | None:
    """None when the packet's CRC holds, else why it cannot be accepted."""
    message_type = mavlink.mavlink_map.get(_message_id(packet))
    if message_type is None:
        return DropReason.UNKNOWN_MESSAGE
    header = 10 if packet[0] == V2_MARKER else 6
    end = header + packet[1]
    if frame_crc(packet, 0, end, bytes((message_type.crc_extra,))) != stored_crc(packet, end):
        return DropReason.BAD_PACKET
    return None


def holds_valid_packet(data: bytes) -> bool:
    """True when a datagram holds at least one packet whose frame and CRC hold (its
    signature not checked): what makes a sender worth answering."""
    return bool(StreamSplitter().feed(data).packets)

"""The one MAVLink 2 packet encoder and decoder of the project, pymavlink's to the byte.

pymavlink's ``MAVLink.decode`` and ``MAVLink_message.pack`` are general: they re-derive a
message's layout on every call and build header objects that are thrown away. A closed
loop of n aircraft encodes and decodes tens of packets per aircraft and simulated second,
so that generality is most of its cost. Here each message class's layout (the struct,
the order of the fields on the wire, the arrays and strings, CRC_EXTRA) is derived once,
from pymavlink's own class attributes, and the CRC (X.25 / MCRF4XX, seeded with CRC_EXTRA)
is computed by ``fastcrc`` when pymavlink found it, else by a table over bytes.

Both functions return exactly what pymavlink does: :func:`pack_message` the bytes of
``message.pack(encoder)``, :func:`decode_packet` a message equal to
``parser.decode(bytearray(packet))`` (same class, fields, header, CRC and buffer), raising
the same ``MAVError`` on a bad CRC or length. Signed output, signature checks (a parser
with a key), MAVLink 1 and anything unusual go to pymavlink itself, so the fast path is
never the only implementation of a rule. ``tests/mavlink_bridge/test_wire_codec.py``
checks both against pymavlink for every message of the dialect.
"""

from __future__ import annotations

import operator
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink
from pymavlink.dialects.v20.ardupilotmega import MAVLink_message as Message

_V2_MARKER = 0xFD
_V2_HEADER_LEN = 10
_SIGNATURE_LEN = 13
_IFLAG_SIGNED = 0x01
_HEADER = struct.Struct("<BBBBBBBHB")


def _crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        tmp = byte
        tmp ^= tmp << 4
        tmp &= 0xFF
        crc = (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)
        table.append(crc & 0xFFFF)
    return tuple(table)


_TABLE = _crc_table()


def _crc_by_table(data: bytes | bytearray, crc: int = 0xFFFF) -> int:
    """X.25 (CRC-16/MCRF4XX) of ``data`` continued from ``crc``, by a byte table."""
    table = _TABLE
    for byte in data:
        crc = (crc >> 8) ^ table[(crc ^ byte) & 0xFF]
    return crc


_mcrf4xx: Callable[[bytes | bytearray, int], int] | None = getattr(mavlink, "mcrf4xx", None)
crc16: Callable[[bytes | bytearray, int], int] = _mcrf4xx if _mcrf4xx is not None else _crc_by_table
"""X.25 / CRC-16/MCRF4XX of bytes continued from a CRC (start with 0xFFFF), as MAVLink
computes it: ``fastcrc`` (the C extension pymavlink uses when it is installed), else the
table."""


def frame_crc(data: bytes | bytearray, start: int, end: int, crc_extra: bytes) -> int:
    """The CRC of the MAVLink frame starting at ``data[start]`` whose CRC field sits at
    ``end``: over the bytes after the start marker, then the message's CRC_EXTRA byte."""
    return crc16(crc_extra, crc16(data[start + 1 : end], 0xFFFF))


def stored_crc(data: bytes | bytearray, end: int) -> int:
    """The CRC field of a frame at ``data[end]`` (little-endian)."""
    return data[end] | (data[end + 1] << 8)


@dataclass(frozen=True)
class _Layout:
    """How one message class goes on the wire (derived from pymavlink's attributes)."""

    message_class: type[Message]
    crc_extra: bytes
    """CRC_EXTRA as one byte."""
    struct_: struct.Struct
    """The payload's struct, fields in wire order (largest type first)."""
    wire_values: Callable[[Any], Sequence[Any]]
    """A message's payload values in wire order (arrays expanded, raw strings)."""
    fields: tuple[tuple[int, int, bool, bool], ...]
    """Per constructor argument (``fieldnames`` order): its first struct item, its length,
    whether it is an array kept as a list, and whether it is a string to terminate."""
    simple: tuple[int, ...] | None
    """Struct item per constructor argument when the message has no array and no
    string; None otherwise."""
    wire_names: tuple[str, ...]
    """The fields in wire order (``ordered_fieldnames``)."""
    template: dict[str, Any] | None
    """For a message without arrays and strings, whose constructor only stores its
    arguments: the attributes of an instance built with zeros, which a decoded message
    takes with its own field values (what the constructor would have stored, without
    calling it); None otherwise."""


def _layout(message_class: type[Message]) -> _Layout:
    ordered = list(message_class.ordered_fieldnames)
    lengths = list(message_class.array_lengths)
    types = dict(zip(message_class.fieldnames, message_class.fieldtypes, strict=True))
    names: list[str] = []
    array_lengths: list[int] = []
    for name, length in zip(ordered, lengths, strict=True):
        # pymavlink packs a string from its raw bytes and an array item by item.
        names.append(f"_{name}_raw" if length and types[name] == "char" else name)
        array_lengths.append(0 if types[name] == "char" else length)
    wire_values = _accessor(names, array_lengths)
    len_map = list(message_class.lengths)
    order_map = list(message_class.orders)
    fields = []
    for i in range(len(order_map)):
        order = order_map[i]
        length = len_map[order]
        tip = sum(len_map[:order])
        name = ordered[order]
        is_string = types[name] == "char"
        fields.append((tip, length, length != 1 and not is_string, is_string))
    simple = None
    template = None
    if sum(len_map) == len(len_map) and not any(f[3] for f in fields):
        simple = tuple(order_map)
        template = dict(message_class(*([0] * len(order_map))).__dict__)
    return _Layout(
        message_class=message_class,
        crc_extra=bytes((message_class.crc_extra,)),
        struct_=message_class.unpacker,
        wire_values=wire_values,
        fields=tuple(fields),
        simple=simple,
        wire_names=tuple(ordered),
        template=template,
    )


def _accessor(names: list[str], array_lengths: list[int]) -> Callable[[Any], Sequence[Any]]:
    """A function from a message to its payload values in wire order."""
    # attrgetter of one name returns the value itself, of several a tuple: always ask
    # for two or more, so that it is a tuple (a single field is read twice, one dropped).
    get = (
        operator.attrgetter(*names, *names[:1]) if len(names) == 1 else operator.attrgetter(*names)
    )
    if not any(array_lengths):
        return get if len(names) > 1 else lambda message: get(message)[:1]
    arrays = [(i, length) for i, length in enumerate(array_lengths) if length][::-1]

    def values(message: Any) -> list[Any]:
        items = list(get(message))[: len(names)]
        for i, length in arrays:
            items[i : i + 1] = items[i][:length]
        return items

    return values


_LAYOUTS: dict[int, _Layout] = {}


def _layout_of(message_id: int) -> _Layout | None:
    layout = _LAYOUTS.get(message_id)
    if layout is None:
        message_class = mavlink.mavlink_map.get(message_id)
        if message_class is None:
            return None
        layout = _LAYOUTS[message_id] = _layout(message_class)
    return layout


def pack_message(encoder: mavlink.MAVLink, message: Message) -> bytes:
    """The packet ``message.pack(encoder)`` gives (MAVLink 2, the encoder's seq and ids),
    byte for byte; the caller advances ``encoder.seq`` as before. Signed output goes
    through pymavlink (which also advances the signing timestamp). Unlike pymavlink,
    the message object is not changed."""
    layout = _layout_of(message.get_msgId())
    if encoder.signing.sign_outgoing or layout is None or type(message) is not layout.message_class:
        return bytes(message.pack(encoder))
    return _framed(encoder, message.get_msgId(), layout, _payload(layout, message))


def pack_payload(message: Message) -> bytes:
    """The payload of ``message`` as MAVLink 2 sends it (trailing zeros dropped): what
    :func:`frame_payload` frames for any sender, so that a message sent by many senders
    (one aircraft's ADS-B report to every other) is packed once."""
    layout = _layout_of(message.get_msgId())
    if layout is None or type(message) is not layout.message_class:
        raise ValueError(f"no wire layout for {message.get_type()} ({type(message).__name__})")
    return _payload(layout, message)


def frame_payload(encoder: mavlink.MAVLink, message_id: int, payload: bytes) -> bytes:
    """The unsigned packet of a :func:`pack_payload` payload from ``encoder`` (its seq and
    ids): byte for byte :func:`pack_message` of the message. The caller advances
    ``encoder.seq``; an encoder that signs must use :func:`pack_message`."""
    layout = _layout_of(message_id)
    if encoder.signing.sign_outgoing or layout is None:
        raise ValueError(f"frame_payload: message id {message_id} needs pack_message")
    return _framed(encoder, message_id, layout, payload)


def _payload(layout: _Layout, message: Message) -> bytes:
    payload = layout.struct_.pack(*layout.wire_values(message))
    # MAVLink 2 drops the payload's trailing zeros, keeping at least one byte.
    return payload.rstrip(b"\x00") or payload[:1]


def _framed(encoder: mavlink.MAVLink, message_id: int, layout: _Layout, payload: bytes) -> bytes:
    packet = (
        _HEADER.pack(
            _V2_MARKER,
            len(payload),
            0,
            0,
            encoder.seq,
            encoder.srcSystem,
            encoder.srcComponent,
            message_id & 0xFFFF,
            message_id >> 16,
        )
        + payload
    )
    crc = frame_crc(packet, 0, len(packet), layout.crc_extra)
    return packet + bytes((crc & 0xFF, crc >> 8))


def decode_packet(parser: mavlink.MAVLink, packet: bytes | bytearray) -> Message:
    """``parser.decode(bytearray(packet))``: the message of one whole packet, with its
    header, CRC and buffer as pymavlink sets them; ``MAVLink_unknown`` for an id the dialect
    does not define (its CRC unchecked, as pymavlink does). Raises ``mavlink.MAVError`` on a
    bad length or CRC."""
    n = len(packet)
    if (
        n < _V2_HEADER_LEN + 2
        or packet[0] != _V2_MARKER
        or parser.signing.secret_key is not None
        or packet[2] & ~_IFLAG_SIGNED
    ):
        return parser.decode(bytearray(packet))
    mlen = packet[1]
    flags = packet[2]
    signature_len = _SIGNATURE_LEN if flags & _IFLAG_SIGNED else 0
    end = _V2_HEADER_LEN + mlen
    message_id = packet[7] | (packet[8] << 8) | (packet[9] << 16)
    layout = _layout_of(message_id)
    if layout is None or n != end + 2 + signature_len:
        return parser.decode(bytearray(packet))
    crc = stored_crc(packet, end)
    if crc != frame_crc(packet, 0, end, layout.crc_extra) and not (mavlink.MAVLINK_IGNORE_CRC):
        return parser.decode(bytearray(packet))  # raises pymavlink's own MAVError
    if signature_len:
        parser.signing.sig_count += 1
    size = layout.struct_.size
    body = packet[_V2_HEADER_LEN:end]
    if mlen < size:
        body = bytes(body) + bytes(size - mlen)
    elif mlen > size:
        body = body[:size]
    values = layout.struct_.unpack(body)
    buffer = bytearray(packet)
    header = mavlink.MAVLink_header(
        message_id, flags, packet[3], mlen, packet[4], packet[5], packet[6]
    )
    if layout.template is not None:
        # The constructor of such a message only stores its arguments: store them here.
        message = object.__new__(layout.message_class)
        state = layout.template.copy()
        state.update(zip(layout.wire_names, values, strict=True))
        state["_msgbuf"] = buffer
        state["_payload"] = buffer[6 : n - 2 - signature_len]
        state["_crc"] = crc
        state["_header"] = header
        message.__dict__ = state
        return message
    args: list[Any] = []
    for tip, length, as_list, is_string in layout.fields:
        value: Any = list(values[tip : tip + length]) if as_list else values[tip]
        if is_string:
            value = value.rstrip(b"\x00")
        args.append(value)
    try:
        message = layout.message_class(*args)
    except Exception as err:  # pymavlink wraps every constructor failure the same way
        raise mavlink.MAVError(
            f"Unable to instantiate MAVLink message of type {layout.message_class} : {err}"
        ) from err
    message._signed = False
    message._msgbuf = buffer
    message._payload = buffer[6 : n - 2 - signature_len]
    message._crc = crc
    message._header = header
    return message

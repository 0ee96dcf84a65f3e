"""The fast encoder and decoder (mavlink_bridge.wire.codec) against pymavlink's own.

Every message class of the dialect, with field values drawn by hypothesis over each
field's whole type range: the packed bytes must be pymavlink's to the byte, and the decoded
message pymavlink's in class, fields, header, CRC and buffer; a corrupted packet must be
refused (or accepted) exactly as pymavlink does.
"""

from __future__ import annotations

import math
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge.wire import codec

_INTS = {
    "uint8_t": (0, 2**8 - 1),
    "int8_t": (-(2**7), 2**7 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint64_t": (0, 2**64 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
}
MESSAGE_CLASSES = sorted(mavlink.mavlink_map.values(), key=lambda c: c.id)
HOT = [
    mavlink.MAVLink_global_position_int_message,
    mavlink.MAVLink_attitude_message,
    mavlink.MAVLink_vfr_hud_message,
    mavlink.MAVLink_adsb_vehicle_message,
    mavlink.MAVLink_set_attitude_target_message,
    mavlink.MAVLink_timesync_message,
    mavlink.MAVLink_heartbeat_message,
]


def _scalar(kind: str) -> st.SearchStrategy[Any]:
    if kind == "float":
        return st.floats(width=32)
    if kind == "double":
        return st.floats()
    low, high = _INTS[kind]
    # Small values too, so that payloads end in zeros (MAVLink 2 truncation).
    return st.one_of(st.integers(low, high), st.just(0))


def _value(kind: str, length: int) -> st.SearchStrategy[Any]:
    if kind == "char":
        return st.binary(max_size=max(length, 1))
    if length:
        return st.lists(_scalar(kind), min_size=length, max_size=length)
    return _scalar(kind)


def _message(message_class: type[Any]) -> st.SearchStrategy[Any]:
    lengths = dict(zip(message_class.ordered_fieldnames, message_class.array_lengths, strict=True))
    values = [
        _value(kind, lengths[name])
        for name, kind in zip(message_class.fieldnames, message_class.fieldtypes, strict=True)
    ]
    return st.tuples(*values).map(lambda args: message_class(*args))


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return bool(type(a) is type(b) and a == b)


def _assert_same_message(fast: Any, slow: Any) -> None:
    assert type(fast) is type(slow)
    assert fast.__dict__.keys() == slow.__dict__.keys()
    for name, value in slow.__dict__.items():
        if name == "_header":
            assert fast._header.__dict__ == value.__dict__
        else:
            assert _same(fast.__dict__[name], value), name


def _encoders(seq: int, system: int, component: int) -> tuple[Any, Any]:
    pair = (mavlink.MAVLink(None, system, component), mavlink.MAVLink(None, system, component))
    for encoder in pair:
        encoder.seq = seq
    return pair


@pytest.mark.parametrize("message_class", MESSAGE_CLASSES, ids=lambda c: c.msgname)
@settings(max_examples=8, deadline=None)
@given(data=st.data(), seq=st.integers(0, 255), system=st.integers(0, 255))
def test_every_message_packs_and_decodes_as_pymavlink(
    message_class: type[Any], data: st.DataObject, seq: int, system: int
) -> None:
    message = data.draw(_message(message_class))
    fast_encoder, slow_encoder = _encoders(seq, system, 1)
    packet = codec.pack_message(fast_encoder, message)
    # Packed once and framed per sender (a shared ADS-B report): the same bytes.
    payload = codec.pack_payload(message)
    assert codec.frame_payload(fast_encoder, message_class.id, payload) == packet
    assert packet == message.pack(slow_encoder)
    fast = codec.decode_packet(mavlink.MAVLink(None), packet)
    slow = mavlink.MAVLink(None).decode(bytearray(packet))
    _assert_same_message(fast, slow)


@pytest.mark.parametrize("message_class", HOT, ids=lambda c: c.msgname)
@settings(max_examples=100, deadline=None)
@given(data=st.data(), position=st.integers(0, 10_000), bit=st.integers(0, 7))
def test_a_corrupted_hot_packet_is_refused_or_accepted_as_pymavlink(
    message_class: type[Any], data: st.DataObject, position: int, bit: int
) -> None:
    message = data.draw(_message(message_class))
    packet = bytearray(codec.pack_message(mavlink.MAVLink(None, 7, 1), message))
    packet[position % len(packet)] ^= 1 << bit
    try:
        slow = mavlink.MAVLink(None).decode(bytearray(packet))
    except mavlink.MAVError as err:
        with pytest.raises(mavlink.MAVError) as fast_err:
            codec.decode_packet(mavlink.MAVLink(None), bytes(packet))
        assert str(fast_err.value) == str(err)
        return
    _assert_same_message(codec.decode_packet(mavlink.MAVLink(None), bytes(packet)), slow)


def test_the_crc_table_is_pymavlinks_x25() -> None:
    for data in (b"", b"\x00", b"123456789", bytes(range(256))):
        assert codec._crc_by_table(data) == mavlink.x25crc(data).crc
    assert codec._crc_by_table(b"123456789") == 0x6F91  # CRC-16/MCRF4XX check value


def test_a_signing_encoder_cannot_frame_a_shared_payload() -> None:
    encoder = mavlink.MAVLink(None, 1, 1)
    encoder.signing.secret_key = bytes(32)
    encoder.signing.sign_outgoing = True
    payload = codec.pack_payload(mavlink.MAVLink_heartbeat_message(1, 3, 0, 0, 4, 3))
    with pytest.raises(ValueError, match="needs pack_message"):
        codec.frame_payload(encoder, mavlink.MAVLINK_MSG_ID_HEARTBEAT, payload)


def test_signed_output_goes_through_pymavlink() -> None:
    fast_encoder, slow_encoder = _encoders(3, 1, 1)
    for encoder in (fast_encoder, slow_encoder):
        encoder.signing.secret_key = bytes(32)
        encoder.signing.link_id = 2
        encoder.signing.timestamp = 1000
        encoder.signing.sign_outgoing = True
    message = mavlink.MAVLink_heartbeat_message(1, 2, 3, 4, 5, 3)
    assert codec.pack_message(fast_encoder, message) == message.pack(slow_encoder)
    assert fast_encoder.signing.timestamp == slow_encoder.signing.timestamp == 1001

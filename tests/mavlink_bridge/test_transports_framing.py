"""The wire stream splitter: a TCP or serial byte stream cut back into whole packets.

Every case checks that the splitter yields exactly the packets that went in, in order,
whatever the chunking, and that what it yields decodes as a datagram would.
"""

from __future__ import annotations

import hashlib
import itertools

from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge.wire.framing import DropReason, StreamSplitter, decode_datagram
from mavlink_bridge.wire.signing import SignatureVerifier, SigningConfig


def _packets() -> list[bytes]:
    """A mixed sample: MAVLink 2 (short and long payloads), a MAVLink 1 packet."""
    mav = mavlink.MAVLink(None, 1, 1)
    packets = [
        mav.heartbeat_encode(1, 3, 0, 15, 4).pack(mav),
        mav.global_position_int_encode(
            1234, 515000000, -1000000, 100000, 50000, 10, -20, 0, 9000
        ).pack(mav),
        mav.statustext_encode(6, b"a statustext with a \xfd and a \xfe in it").pack(mav),
        mav.param_value_encode(b"ROLL_LIMIT_DEG", 65.0, 9, 300, 12).pack(mav),
    ]
    v1 = mavlink.MAVLink(None, 2, 1)
    v1.WIRE_PROTOCOL_VERSION = "1.0"
    packets.append(v1.system_time_encode(1, 2).pack(v1, force_mavlink1=True))
    return packets


PACKETS = _packets()
STREAM = b"".join(PACKETS)


def _split(chunks: list[bytes]) -> tuple[list[bytes], list[DropReason], StreamSplitter]:
    splitter = StreamSplitter()
    packets: list[bytes] = []
    drops: list[DropReason] = []
    for chunk in chunks:
        result = splitter.feed(chunk)
        packets += result.packets
        drops += result.drops
    return packets, drops, splitter


def test_concatenated_packets_in_one_chunk_come_out_whole() -> None:
    packets, drops, splitter = _split([STREAM])
    assert packets == PACKETS
    assert drops == []
    assert splitter.pending_bytes == 0


def test_every_split_point_keeps_the_partial_packet() -> None:
    for cut in range(1, len(STREAM)):
        packets, drops, _ = _split([STREAM[:cut], STREAM[cut:]])
        assert packets == PACKETS, f"cut at byte {cut}"
        assert drops == []


def test_byte_by_byte() -> None:
    packets, drops, _ = _split([bytes([b]) for b in STREAM])
    assert packets == PACKETS
    assert drops == []


def test_partial_packet_is_held_until_its_last_byte() -> None:
    splitter = StreamSplitter()
    first = PACKETS[1]
    assert splitter.feed(first[:-1]).packets == []
    assert splitter.pending_bytes == len(first) - 1
    assert splitter.feed(first[-1:]).packets == [first]
    assert splitter.pending_bytes == 0


def test_garbage_before_between_and_inside_a_false_marker_is_skipped() -> None:
    # Line noise before the stream, including a false MAVLink 2 marker that announces a
    # 200-byte payload: the splitter waits for those bytes (as pymavlink's parser does),
    # the CRC fails, and it resynchronises on the real packets inside them.
    noise = b"\x00\x11garbage\xfd\xc8\x00\x00\x01\x01\x01\x00\x00\x00"
    stream = noise + PACKETS[0] + b"\xfe\x01junk" + b"".join(PACKETS[1:])
    assert len(stream) < len(noise) + 212  # the false frame's end is not there yet
    packets, drops, splitter = _split([stream[i : i + 7] for i in range(0, len(stream), 7)])
    assert packets == []  # held: the false frame could still be a real one
    flush = PACKETS[0] * 10
    packets, drops, splitter = _split([stream, flush])
    assert packets == PACKETS + [PACKETS[0]] * 10
    assert DropReason.GARBAGE in drops
    assert DropReason.BAD_PACKET in drops  # the false markers
    assert splitter.pending_bytes == 0


def test_corrupted_packet_is_dropped_and_the_next_one_survives() -> None:
    broken = bytearray(PACKETS[1])
    broken[12] ^= 0xFF  # a payload byte: the CRC fails
    packets, drops, _ = _split([bytes(broken) + PACKETS[2]])
    assert packets == [PACKETS[2]]
    assert DropReason.BAD_PACKET in drops


def test_reset_forgets_a_partial_packet_of_a_closed_connection() -> None:
    splitter = StreamSplitter()
    splitter.feed(PACKETS[1][:10])
    splitter.reset()
    assert splitter.feed(PACKETS[0]).packets == [PACKETS[0]]


def test_chunk_decodes_as_a_datagram() -> None:
    chunk = StreamSplitter().feed(STREAM)
    result = decode_datagram(mavlink.MAVLink(None), chunk.data)
    assert [m.get_type() for m in result.messages] == [
        "HEARTBEAT",
        "GLOBAL_POSITION_INT",
        "STATUSTEXT",
        "PARAM_VALUE",
        "SYSTEM_TIME",
    ]
    assert result.drops == []


def test_signed_packets_pass_whole_and_verify() -> None:
    key = hashlib.sha256(b"formation").digest()
    signer = mavlink.MAVLink(None, 1, 1)
    signer.signing.secret_key = key
    signer.signing.sign_outgoing = True
    signer.signing.timestamp = 1
    signed = [signer.heartbeat_encode(1, 3, 0, 15, 4).pack(signer) for _ in range(3)]
    packets, drops, _ = _split([b"".join(signed)[i : i + 5] for i in range(0, 200, 5)])
    assert packets == signed
    verifier = SignatureVerifier(SigningConfig(key))
    result = decode_datagram(mavlink.MAVLink(None), b"".join(packets), verifier)
    assert len(result.messages) == 3
    assert drops == []


@settings(max_examples=200, deadline=None)
@given(
    cuts=st.lists(st.integers(min_value=0, max_value=len(STREAM)), max_size=12),
    garbage=st.binary(max_size=40).filter(lambda b: b"\xfd" not in b and b"\xfe" not in b),
)
def test_any_chunking_with_leading_garbage_yields_every_packet(
    cuts: list[int], garbage: bytes
) -> None:
    stream = garbage + STREAM
    points = sorted({0, len(stream), *(c + len(garbage) for c in cuts)})
    chunks = [stream[a:b] for a, b in itertools.pairwise(points)]
    packets, drops, splitter = _split(chunks)
    assert packets == PACKETS
    assert set(drops) <= {DropReason.GARBAGE}
    assert splitter.pending_bytes == 0


@settings(max_examples=100, deadline=None)
@given(noise=st.binary(min_size=1, max_size=300), cut=st.integers(min_value=1, max_value=50))
def test_arbitrary_noise_before_the_stream_never_costs_a_packet_after_it(
    noise: bytes, cut: int
) -> None:
    # Noise may hold false markers announcing up to 280 bytes; a flush of heartbeats after
    # the stream gives the splitter the bytes to reject them. Noise can at most look like a
    # packet of its own (a valid CRC by chance), never swallow a real one.
    flush = PACKETS[0] * 12
    stream = noise + STREAM + flush
    chunks = [stream[i : i + cut] for i in range(0, len(stream), cut)]
    packets, _, _ = _split(chunks)
    tail = PACKETS + [PACKETS[0]] * 12
    assert packets[-len(tail) :] == tail

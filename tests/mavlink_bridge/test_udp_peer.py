"""The endpoint's client is whoever sent it a valid packet, never a sender of garbage.

Issue 15: the endpoint used to answer whoever sent the last datagram, valid or not, so a
flood of junk at an aircraft's port redirected its telemetry away from its guidance node.
"""

from __future__ import annotations

import socket
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink
from sitl_thread import SitlThread

from mavlink_bridge.autopilot.sitl import SitlConfig
from mavlink_bridge.autopilot.standin_fleet import line_abreast
from mavlink_bridge.wire.peer import Admission, PeerSelector
from mavlink_bridge.wire.signing import current_signing_timestamp, load_key
from tests.polling import wait_until


def heartbeat() -> bytes:
    gcs = mavlink.MAVLink(None, 255, 190)
    return bytes(gcs.heartbeat_encode(6, 8, 0, 0, 4, 3).pack(gcs))


def test_junk_from_another_sender_neither_takes_the_link_nor_gets_an_answer() -> None:
    with (
        SitlThread(line_abreast(1), SitlConfig(base_port=0, speedup=4.0)) as sitl,
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as client,
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as junk,
    ):
        address = ("127.0.0.1", sitl.ports[0])
        client.bind(("127.0.0.1", 0))
        junk.bind(("127.0.0.1", 0))
        client.sendto(heartbeat(), address)
        protocol = sitl.runner.protocols[0]
        wait_until(lambda: protocol.peer == client.getsockname(), 5, "the client taken")
        # In bursts that the socket's buffer holds, each counted before the next.
        for burst in range(10):
            for k in range(50):
                junk.sendto(b"\xfd\x09junk" + bytes([burst, k]) + b"\x00" * 20, address)
            counted = 50 * (burst + 1)
            wait_until(lambda n=counted: protocol.ignored_datagrams == n, 10, "the junk counted")
        assert protocol.peer == client.getsockname()
        # The client still gets its telemetry; the junk's sender gets nothing.
        client.settimeout(5.0)
        assert client.recv(4096)
        junk.setblocking(False)
        try:
            got = junk.recv(4096)
        except BlockingIOError:
            got = b""
        assert got == b""
        # A valid packet from a new sender does take the link (a restarted node).
        junk.sendto(heartbeat(), address)
        wait_until(lambda: protocol.peer == junk.getsockname(), 5, "the new client taken")


def _signer(key: bytes, system_id: int) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(None, system_id, 190)
    mav.signing.secret_key = key
    mav.signing.link_id = 1
    mav.signing.timestamp = current_signing_timestamp()
    mav.signing.sign_outgoing = True
    return mav


def _pack(mav: mavlink.MAVLink, message: mavlink.MAVLink_message) -> bytes:
    packet = bytes(message.pack(mav))
    mav.seq = (mav.seq + 1) % 256
    return packet


def _drain(sock: socket.socket) -> int:
    sock.setblocking(False)
    count = 0
    while True:
        try:
            sock.recv(4096)
        except BlockingIOError:
            return count
        count += 1


def test_with_signing_an_unsigned_client_never_takes_the_signed_nodes_telemetry(
    tmp_path: Path,
) -> None:
    """Issue 15: a pymavlink client without the key received the telemetry and made the
    signed node go stale twice. Telemetry still flows to an unsigned listener while no
    signed client is there (as ArduPilot's), but once a signed client holds the port,
    unsigned or wrongly signed packets never redirect it (counted by reason)."""
    key_file = tmp_path / "key"
    key_file.write_text("formation secret\n")
    key = load_key(key_file)
    config = SitlConfig(base_port=0, speedup=4.0, signing_key_file=key_file)
    with (
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as signed,
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as plain,
    ):
        for sock in (signed, plain):
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            sock.bind(("127.0.0.1", 0))
        with SitlThread(line_abreast(1), config) as sitl:
            address = ("127.0.0.1", sitl.ports[0])
            protocol = sitl.runner.protocols[0]
            endpoint = sitl.runner.endpoints[0]
            # Alone, the unsigned client is the client (ArduPilot-like).
            plain.sendto(heartbeat(), address)
            wait_until(lambda: protocol.peer == plain.getsockname(), 5, "the unsigned client")
            # A validly signed client takes over...
            node = _signer(key, 2)
            signed.sendto(_pack(node, node.heartbeat_encode(18, 8, 0, 0, 4, 3)), address)
            wait_until(lambda: protocol.peer == signed.getsockname(), 5, "the signed client")
            sent_before = protocol.datagrams_sent
            # (loopback queues a datagram in the receiver's buffer before sendto returns)
            to_plain = _drain(plain)
            # ...and neither unsigned nor wrongly signed packets take it back (the endpoint
            # counts them as bad signatures, the first unsigned HEARTBEAT included).
            forger = _signer(bytes(32), 255)
            for k in range(20):
                plain.sendto(heartbeat(), address)
                plain.sendto(_pack(forger, forger.heartbeat_encode(6, 8, 0, 0, 4, 3)), address)
                wait_until(
                    lambda n=2 * k + 3: endpoint.counters.bad_signatures == n,
                    5,
                    "the packets counted",
                )
            assert protocol.peer == signed.getsockname()
            assert protocol.counters.refused_unsigned == 20
            assert protocol.counters.refused_bad_signature == 20
            wait_until(lambda: protocol.datagrams_sent >= sent_before + 3, 10, "more telemetry")
        # The SITL has stopped: what its port sent since the signed client pinned went to
        # that client, none of it to the unsigned one.
        assert _drain(plain) == 0
        assert to_plain + _drain(signed) == protocol.datagrams_sent


def test_selector_pins_signed_senders_and_refuses_unsigned_ones_after() -> None:
    selector = PeerSelector(signing=True)
    a, b, c = ("127.0.0.1", 1), ("127.0.0.1", 2), ("127.0.0.1", 3)
    assert selector.admit(a, [b"\xfd"], verified=0) is Admission.PINNED  # none signed yet
    assert selector.admit(b, [b"\xfd"], verified=1) is Admission.PINNED
    # A whole packet's length (header, payload, CRC and the 13-byte signature block): the
    # incompat flag 0x01 alone marks a signed packet.
    assert selector.admit(a, [b"\xfd\x09\x00" + bytes(30)], verified=0) is Admission.UNSIGNED
    signed = b"\xfd\x09\x01" + bytes(30)
    assert selector.admit(a, [signed], verified=0) is Admission.BAD_SIGNATURE
    assert selector.admit(a, [], verified=0) is Admission.INVALID
    assert selector.admit(c, [b"\xfd"], verified=2) is Admission.PINNED  # a restarted node
    assert selector.peer == c
    assert (selector.refused_unsigned, selector.refused_bad_signature, selector.invalid) == (
        1,
        1,
        1,
    )
    unsigned_only = PeerSelector(signing=False)
    assert unsigned_only.admit(a, [b"\xfd"], verified=0) is Admission.PINNED
    assert unsigned_only.admit(b, [b"\xfd"], verified=0) is Admission.PINNED

"""A flood at an aircraft's UDP port is rate-limited per source and counted, and the
client's own datagrams all get through (issue 15: 10,000 junk datagrams/s at one port left
its node 38 position reports instead of about 2,000 and the aircraft in failsafe).

Sans-I/O: the adapter is fed datagrams by hand, with a fake transport and a clock that the
test sets (dyadic steps, so the token arithmetic is exact).
"""

from __future__ import annotations

import asyncio
import socket

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavlink_bridge.autopilot.peer_guard import FloodLimit, FloodLimiter, PeerGuardConfigError
from mavlink_bridge.autopilot.sitl import SitlConfig, build_endpoints
from mavlink_bridge.autopilot.standin_fleet import line_abreast
from mavlink_bridge.autopilot.udp import MAX_DRAIN, EndpointProtocol, open_endpoint_socket
from mavlink_bridge.autopilot.vehicle import aircraft_states

STEP_S = 1 / 64
RATE_HZ = 512.0
BURST = 512
CLIENT = ("127.0.0.1", 40000)
JUNK = ("127.0.0.1", 40001)


class FakeTransport:
    def __init__(self) -> None:
        self.sent: list[tuple[tuple[str, int], bytes]] = []

    def sendto(self, data: bytes, addr: tuple[str, int]) -> None:
        self.sent.append((addr, data))

    def get_extra_info(self, name: str) -> object:
        return ("127.0.0.1", 15500)

    def close(self) -> None:
        pass


def test_a_junk_flood_is_dropped_unparsed_past_its_rate_and_the_client_is_untouched() -> None:
    fleet = line_abreast(1)
    endpoint = build_endpoints(fleet, SitlConfig(), 0.0, None, None)[0]
    clock = [0.0]
    protocol = EndpointProtocol(
        endpoint, lambda: clock[0], lambda t: int(t * 1e6), None, FloodLimit(RATE_HZ, BURST)
    )
    transport = FakeTransport()
    protocol.connection_made(transport)  # type: ignore[arg-type]
    gcs = mavlink.MAVLink(None, 255, 190)
    steps, junk_per_step = 1280, 128  # 20 s of 8,192 junk datagrams/s
    for k in range(steps):
        clock[0] = k * STEP_S
        for j in range(junk_per_step):
            protocol.datagram_received(b"\xfd\x09junk" + bytes([k % 256, j]), JUNK)
            if j == junk_per_step // 2:  # the client's own datagram, in the thick of it
                packet = gcs.heartbeat_encode(18, 8, 0, 0, 4, 3).pack(gcs)
                gcs.seq = (gcs.seq + 1) % 256
                protocol.datagram_received(bytes(packet), CLIENT)
        protocol.send(endpoint.tick(clock[0], aircraft_states(fleet.state())[0]), clock[0])
    # What passed is the bucket's burst plus its rate over the simulated time.
    passed = BURST + int(RATE_HZ * (steps - 1) * STEP_S)
    dropped = steps * junk_per_step - passed
    counters = protocol.counters
    assert counters.rate_limited == dropped
    assert counters.rate_limited_by_source == {"127.0.0.1:40001": dropped}
    assert counters.ignored_datagrams == passed  # parsed, found to be junk, not the client
    assert endpoint.counters.datagrams_received == passed + steps
    assert endpoint.counters.messages_handled == steps  # every one of the client's
    assert protocol.peer == CLIENT
    assert transport.sent and all(addr == CLIENT for addr, _ in transport.sent)


def test_sources_are_limited_apart_and_the_table_stays_bounded() -> None:
    limiter = FloodLimiter(FloodLimit(rate_hz=10.0, burst=2), max_sources=3)
    a, b = ("10.0.0.1", 1), ("10.0.0.1", 2)
    assert [limiter.allow(a, 0.0) for _ in range(3)] == [True, True, False]
    assert limiter.allow(b, 0.0)  # a's flood costs b nothing
    assert not limiter.allow(a, 0.05)  # half a token
    assert limiter.allow(a, 0.1)
    for port in range(100, 110):  # sprayed ports: old buckets are forgotten, not kept
        limiter.allow(("10.0.0.2", port), 0.1)
    assert len(limiter._buckets) == 3
    assert limiter.dropped_by_source == {"10.0.0.1:1": 2}


@pytest.mark.parametrize(("rate_hz", "burst"), [(0.0, 10), (-1.0, 10), (10.0, 0)])
def test_flood_limits_out_of_range_are_errors(rate_hz: float, burst: int) -> None:
    with pytest.raises(PeerGuardConfigError):
        FloodLimit(rate_hz, burst)


class Counting(asyncio.DatagramProtocol):
    def __init__(self) -> None:
        self.received: list[bytes] = []

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.received.append(data)


def test_one_readiness_drains_what_waits_so_a_flood_does_not_fill_the_kernel_buffer() -> None:
    """asyncio's datagram transport reads one datagram per turn of the loop: a SITL loop
    busy with fleet steps fell behind a 10,000/s flood, and the kernel dropped the node's
    datagrams with the junk (lockstep stalls of the flooded agent in bench_flood.py)."""

    async def scenario() -> tuple[int, int]:
        protocol = Counting()
        transport = await open_endpoint_socket(protocol, "127.0.0.1", 0)
        try:
            port = int(transport.get_extra_info("sockname")[1])  # type: ignore[index]
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
                for k in range(MAX_DRAIN + 88):
                    sender.sendto(k.to_bytes(2, "big"), ("127.0.0.1", port))
            transport._read_ready()  # what the loop calls once the socket is readable
            first = len(protocol.received)
            transport._read_ready()
            return first, len(protocol.received)
        finally:
            transport.close()

    assert asyncio.run(scenario()) == (MAX_DRAIN, MAX_DRAIN + 88)

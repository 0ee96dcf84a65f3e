"""The own-position stream kept alive when it thins out (issue 15), on the in-memory network.

A lost SET_MESSAGE_INTERVAL leaves the autopilot streaming at its default rate: positions
still come, so the re-request for a stream that stopped never fired, and the node steered
on a fifth of the telemetry it asked for.
"""

from __future__ import annotations

import logging
import re

import pytest
from link_network import one_link_network
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from guidance.mission import LinkFault
from mavlink_bridge.companion.link import LinkOutput, LinkPhase
from mavlink_bridge.network.memory import MemoryNetwork
from mavlink_bridge.wire.framing import first_message_id

LOGGER = "mavlink_bridge.companion.link"
THIN = re.compile(r"position stream at (\d+\.\d) Hz of 20 Hz requested: asking again")


def _own_rate_hz(net: MemoryNetwork, duration_s: float) -> float:
    """Own positions the link received per second of the autopilot's clock, over the next
    ``duration_s`` of the run."""
    link = net.links[0]
    receive = link.receive
    positions = 0

    def counting(data: bytes, local_s: float) -> LinkOutput:
        nonlocal positions
        out = receive(data, local_s)
        positions += sum(
            1
            for packet in out.received_packets
            if first_message_id(packet) == mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
        )
        return out

    before_s = link.clock.latest_autopilot_s
    link.receive = counting  # type: ignore[method-assign]
    try:
        net.run(duration_s)
    finally:
        link.receive = receive  # type: ignore[method-assign]
    after_s = link.clock.latest_autopilot_s
    assert before_s is not None and after_s is not None
    return positions / (after_s - before_s)


def test_a_thinned_position_stream_is_asked_for_again(caplog: pytest.LogCaptureFixture) -> None:
    # The node's first stream requests are lost; the autopilot streams at its default 4 Hz.
    lost = LinkFault("autopilot", "up", messages=("COMMAND_LONG",), cuts_s=((0.0, 3.0),))
    net = one_link_network(None, None, faults=(lost,), initial_stream_rate_hz=4.0)
    with caplog.at_level(logging.WARNING, logger=LOGGER):
        net.run(15.0)
    assert net.links[0].phase is LinkPhase.STEERING
    rates = [float(m.group(1)) for r in caplog.records if (m := THIN.search(r.getMessage()))]
    assert len(rates) == 1 and rates[0] == pytest.approx(4.0, abs=0.3)
    assert _own_rate_hz(net, 5.0) == pytest.approx(20.0, rel=0.05)


def test_a_stream_that_stays_thin_is_asked_for_with_back_off(
    caplog: pytest.LogCaptureFixture,
) -> None:
    # 80 % of the positions lost on the way: asking again cannot cure it, so the link
    # asks less and less often (5, 10, 20, 40 s...) instead of every window.
    lossy = LinkFault("autopilot", "down", messages=("GLOBAL_POSITION_INT",), loss_percent=80)
    net = one_link_network(None, None, faults=(lossy,))
    with caplog.at_level(logging.WARNING, logger=LOGGER):
        net.run(125.0)
    rates = [float(m.group(1)) for r in caplog.records if (m := THIN.search(r.getMessage()))]
    assert 4 <= len(rates) <= 6  # every window (5 s) would be 24
    assert all(2.0 < rate < 6.0 for rate in rates)


def test_a_full_stream_is_not_asked_for_again(caplog: pytest.LogCaptureFixture) -> None:
    net = one_link_network(None, None)
    with caplog.at_level(logging.WARNING, logger=LOGGER):
        net.run(30.0)
    assert not [r for r in caplog.records if THIN.search(r.getMessage())]

"""The shared network's relay injects links.faults (``link: shared``) over UDP as the
in-memory network does. Before, a UDP run flew without them (with a warning).

Sans-I/O: :class:`SharedFaults` is fed GLOBAL_POSITION_INT packets whose ``time_boot_ms``
is the relay's clock.
"""

from __future__ import annotations

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from guidance.mission import LinkFault
from mavlink_bridge.autopilot.shared_network import SharedFaults, position_time_s, system_id
from mavlink_bridge.network.faults import link_channels


def position(agent: int, time_s: float) -> bytes:
    mav = mavlink.MAVLink(None, agent + 1, 1)
    message = mav.global_position_int_encode(round(time_s * 1000), 0, 0, 0, 0, 0, 0, 0, 0)
    return bytes(message.pack(mav))


def test_positions_carry_the_relays_clock_and_the_senders_agent() -> None:
    packet = position(4, 12.345)
    assert position_time_s(packet) == 12.345
    assert system_id(packet) == 5
    assert position_time_s(b"\xfd\x00") is None


def test_shared_faults_act_per_sender_on_the_way_up_and_per_member_on_the_way_down() -> None:
    faults = (
        LinkFault("shared", direction="up", agents=(0,), loss_percent=100.0),
        LinkFault("shared", direction="up", agents=(1,), delay_ms=100.0),
        LinkFault("shared", direction="down", agents=(2,), loss_percent=100.0),
    )
    shared = SharedFaults(link_channels(faults, 4, np.random.default_rng(1)))
    members = [0, 1, 2, 3]
    assert shared.relay(0, position(0, 1.0), members) == []  # lost on the way up
    late = position(1, 1.0)
    assert shared.relay(1, late, members) == []  # held: due at 1.1 s
    assert shared.held == 1
    on_time = position(3, 1.05)
    # Agent 3's report goes to 0 and 1 (2's downlink loses everything), 1's still waits.
    assert shared.relay(3, on_time, members) == [(0, on_time), (1, on_time)]
    assert shared.relay(3, position(3, 1.1), members)[:2] == [(0, late), (3, late)]
    counters = shared.counters
    assert sorted(counters) == ["shared agent 0 up", "shared agent 1 up", "shared agent 2 down"]
    assert counters["shared agent 0 up"].lost == 1
    assert counters["shared agent 1 up"].delayed == 1
    assert counters["shared agent 2 down"].lost == 3  # agent 3's two reports, 1's late one

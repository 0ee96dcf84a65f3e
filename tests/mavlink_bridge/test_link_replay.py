"""The link's core replays offline: the same inbound packets on the same clock give the
same commands (what `formation replay` of the recorded-logs issue relies on)."""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink
from test_link_endpoint import CACHE, FALLBACK, MISSION, Loop, _loop

from guidance.gain_cache import designed_gains
from guidance.mission import formation_law, load_mission
from guidance.node import GuidanceNode, NodeConfig
from mavlink_bridge.companion.link import GuidanceLink, LinkConfig, LinkOutput


def _attitude_targets(packets: list[bytes]) -> list[tuple[int, tuple[float, ...]]]:
    parser = mavlink.MAVLink(None, 255, 0)
    out = []
    for packet in packets:
        message = parser.decode(bytearray(packet))
        if message.get_type() == "SET_ATTITUDE_TARGET":
            out.append((int(message.time_boot_ms), tuple(message.q)))
    return out


def test_replaying_the_inbound_packets_reproduces_the_commands() -> None:
    loop: Loop = _loop()
    inbound: list[tuple[float, bytes]] = []
    live_out: list[bytes] = []
    original = loop.link.receive

    def receive(data: bytes, local_s: float) -> LinkOutput:
        inbound.append((local_s, data))
        out = original(data, local_s)
        live_out.extend(out.to_autopilot)
        return out

    loop.link.receive = receive  # type: ignore[method-assign]
    loop.run_for(20.0)
    live = _attitude_targets(live_out)
    assert len(live) > 150

    mission = load_mission(MISSION)
    law = formation_law(mission, designed_gains(mission, CACHE))
    node = GuidanceNode(NodeConfig(0, law.agent_gains(0), mission.law, mission.plan))
    replay = GuidanceLink(
        LinkConfig(target_system=1, fallback_limits=FALLBACK), node, inbound[0][0]
    )
    replayed: list[bytes] = []
    last_poll = None
    for local_s, data in inbound:
        if local_s != last_poll:
            replay.poll(local_s)  # poll times are not recorded: poll at each new packet time
            last_poll = local_s
        replayed.extend(replay.receive(data, local_s).to_autopilot)
    again = dict(_attitude_targets(replayed))
    matched = [(ms, q) for ms, q in live if ms in again]
    # Engagement may shift by a poll; from then on every command is identical.
    assert len(matched) >= len(live) - 3
    assert all(again[ms] == q for ms, q in matched)

"""Delay and loss on the node's link (issue 15): late packets keep their own time, the
command latency is measured on the autopilot's clock, a new speed does not wait for the
ACK of a stale one. Sans-I/O: packets built here, fed on a clock the test sets."""

from __future__ import annotations

import math
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from guidance.gain_cache import designed_gains
from guidance.mission import load_mission
from guidance.node import Decision, GuidanceNode, OwnState, SteeringMode
from mavlink_bridge.companion import mission_config
from mavlink_bridge.companion.link import GuidanceLink
from mavlink_bridge.companion.profiles import (
    MAV_CMD_GUIDED_CHANGE_SPEED,
    SteeringProfile,
    VehicleLimits,
    VehicleView,
)
from mavlink_bridge.wire import units
from mavlink_bridge.wire.messages import ICAO_ADDRESS_BASE

REPO = Path(__file__).resolve().parents[2]
MISSION = REPO / "missions" / "j3cub-triangle.yaml"
GRID_20 = REPO / "missions" / "j3cub-grid-20.yaml"
CACHE = REPO / ".formation-cache" / "gains"


def _link(agent: int = 0, mission_path: Path = MISSION) -> GuidanceLink:
    mission = load_mission(mission_path)
    design = designed_gains(mission, CACHE)
    node = GuidanceNode(mission_config.node_config(mission, design, agent))
    return GuidanceLink(mission_config.link_config(mission, agent), node, 0.0)


def _autopilot(system: int = 1) -> mavlink.MAVLink:
    return mavlink.MAVLink(None, system, mavlink.MAV_COMP_ID_AUTOPILOT1)


def _position(encoder: mavlink.MAVLink, seq: int, time_s: float) -> bytes:
    encoder.seq = seq
    message = encoder.global_position_int_encode(
        units.s_to_ms(time_s), -353632610, 1491652300, 400000, 400000, 0, 3000, 0, 9000
    )
    return bytes(message.pack(encoder))


def _adsb(encoder: mavlink.MAVLink, seq: int, agent: int) -> bytes:
    encoder.seq = seq
    message = encoder.adsb_vehicle_encode(
        ICAO_ADDRESS_BASE + agent + 1,
        -353640000,
        1491640000,
        mavlink.ADSB_ALTITUDE_TYPE_GEOMETRIC,
        400000,
        9000,
        3000,
        0,
        b"UAV",
        mavlink.ADSB_EMITTER_TYPE_UAV,
        0,
        mavlink.ADSB_FLAGS_VALID_COORDS | mavlink.ADSB_FLAGS_VALID_VELOCITY,
        0,
    )
    return bytes(message.pack(encoder))


def test_a_late_adsb_report_keeps_the_time_it_was_sent_at() -> None:
    """The bug: an ADSB_VEHICLE was stamped with the newest autopilot time received, so one
    that a jittery link delivered after the next position report was dated 0.1 s too late
    (3 m at 30 m/s). It is now dated by the time-stamped packet sent next to it."""
    link = _link()
    neighbour = link.node.config.gains.neighbours[0]
    autopilot = _autopilot()
    link.receive(_position(autopilot, 10, 5.0), 100.0)
    link.receive(_position(autopilot, 13, 5.1), 100.1)  # overtook the ADS-B report (seq 11)
    link.receive(_adsb(autopilot, 11, neighbour), 100.12)
    report = link.node._neighbours[neighbour]
    assert report.time_s == 5.0


def test_a_run_of_reports_in_sequence_is_dated_by_the_stamp_before_it() -> None:
    """An autopilot sends its reports of one instant after that instant's telemetry: every
    report of an unbroken run after a stamped packet takes its time (found without a search
    from the second report on); a gap sends the next report to the search, which then
    prefers the stamped packet after it when nothing between them is missing."""
    link = _link()
    first, second = link.node.config.gains.neighbours[:2]
    autopilot = _autopilot()
    link.receive(_position(autopilot, 250, 5.0), 100.0)
    for seq in range(251, 256):
        link.receive(_adsb(autopilot, seq, first if seq % 2 else second), 100.01)
    for seq in range(0, 20):  # the sequence number wraps inside the run
        link.receive(_adsb(autopilot, seq, first if seq % 2 else second), 100.02)
        assert link.node._neighbours[first].time_s == 5.0
        assert link.node._neighbours[second].time_s == 5.0
    link.receive(_position(autopilot, 20, 5.1), 100.1)
    # 21 is lost; 22 arrives after the next stamped packet, 23.
    link.receive(_position(autopilot, 23, 5.2), 100.2)
    link.receive(_adsb(autopilot, 22, first), 100.21)
    assert link.node._neighbours[first].time_s == 5.2


def test_a_report_of_an_aircraft_the_node_does_not_use_is_counted_not_kept() -> None:
    """On a 20-aircraft grid a node hears every aircraft in ADS-B range and uses its few
    neighbours' reports (no safety filter, no member-loss watch): the rest are counted and
    dropped before they are dated and converted."""
    link = _link(mission_path=GRID_20)
    node = link.node
    others = [j for j in range(20) if j != node.config.agent and not node.listens_to(j)]
    assert len(others) == 19 - len(node.config.gains.neighbours) > 0
    autopilot = _autopilot()
    link.receive(_position(autopilot, 1, 5.0), 100.0)
    before = link.counters.neighbour_reports
    for seq, agent in enumerate([*node.config.gains.neighbours, *others], start=2):
        link.receive(_adsb(autopilot, seq, agent), 100.01)
    assert link.counters.neighbour_reports == before + len(node.config.gains.neighbours) + len(
        others
    )
    assert set(node._neighbours) == set(node.config.gains.neighbours)


def test_a_late_own_position_does_not_trigger_a_decision_in_the_past() -> None:
    link = _link()
    autopilot = _autopilot()
    assert link.node.observe_own(OwnState(5.1, -0.6, 2.6, 400.0, 0.0, 30.0, 1.5))
    assert not link.node.observe_own(OwnState(5.0, -0.6, 2.6, 400.0, 0.0, 30.0, 1.5))
    out = link.receive(_position(autopilot, 3, 5.0), 100.0)
    assert out.decisions == [] and link.node.own is not None and link.node.own.time_s == 5.1


def test_the_command_latency_is_measured_by_timesync_on_the_autopilot_clock() -> None:
    """ts1 carries the autopilot time of the state decided on, tc1 the autopilot's clock
    when the request (sent with the commands) arrived: the median of the latest differences
    is what the node predicts over."""
    link = _link()
    autopilot = _autopilot()
    for ts1_s, tc1_s in [(1.0, 3.0), (2.0, 4.2), (3.0, 4.9), (4.0, 50.0), (5.0, 7.1)]:
        answer = autopilot.timesync_encode(units.s_to_ns(tc1_s), units.s_to_ns(ts1_s))
        link.receive(bytes(answer.pack(autopilot)), 10.0)
    # Samples 2.0, 2.2, 1.9, 2.1 (46 s is no sample): the upper median of four.
    assert math.isclose(link.node.latency_s, 2.1)


def test_a_new_speed_goes_at_once_while_the_previous_awaits_its_ack() -> None:
    """The bug: GUIDED_CHANGE_SPEED waited for the ACK of the previous speed (1 s), so on
    a lossy link the aircraft held a stale speed for the whole ACK timeout."""
    profile = SteeringProfile("ardupilot", 1, VehicleLimits(math.radians(35.0), 24.0, 38.0))
    encoder = mavlink.MAVLink(None, 1, 191)
    own = OwnState(5.0, -0.6, 2.6, 400.0, 25.0, 8.0, 0.3)

    def speeds(v: float, t: float) -> list[float]:
        decision = Decision(t, SteeringMode.FORMATION, v, 0.0, own)
        return [
            m.param2
            for m in profile.steer(encoder, decision, VehicleView(None, None), t)
            if m.get_type() == "COMMAND_LONG" and m.command == MAV_CMD_GUIDED_CHANGE_SPEED
        ]

    assert speeds(30.0, 5.0) == [30.0]
    assert speeds(30.05, 5.1) == []  # within the threshold of the one in flight
    assert speeds(33.0, 5.2) == [33.0]  # no ACK yet, but a new speed

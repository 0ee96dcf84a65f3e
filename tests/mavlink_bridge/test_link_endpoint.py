"""The sans-I/O guidance link against the real sans-I/O autopilot endpoint, no sockets.

Three STAND-IN aircraft (mavlink_bridge.autopilot.standin_fleet) behind AutopilotEndpoints; the
link of agent 0 is fed the endpoint's datagrams on the simulated clock (local time =
simulated time, as a replay on the log's clock would be) and its output goes back.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from bridge_harness import Harness, make_harness
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from guidance.frames import geodetic_to_ned_flat_m
from guidance.gain_cache import designed_gains
from guidance.mission import formation_law, load_mission
from guidance.node import GuidanceNode, NodeConfig, SteeringMode
from mavlink_bridge.autopilot.adsb import Traffic
from mavlink_bridge.autopilot.endpoint import AutopilotEndpoint
from mavlink_bridge.autopilot.loiter import distance_to_centre_m
from mavlink_bridge.autopilot.vehicle import aircraft_states
from mavlink_bridge.companion.link import (
    AutopilotNotFoundError,
    GuidanceLink,
    LinkConfig,
    LinkOutput,
    LinkPhase,
)
from mavlink_bridge.companion.profiles import (
    DEFAULT_REPOSITION_PERIOD_S,
    ProfileName,
    VehicleLimits,
    loiter_radius_m,
)
from mavlink_bridge.wire.modes import PlaneMode

MISSION = Path(__file__).resolve().parents[2] / "missions" / "j3cub-triangle.yaml"
CACHE = Path(__file__).resolve().parents[2] / ".formation-cache" / "gains"
FALLBACK = VehicleLimits(math.radians(33.0), 24.0, 38.0)


@dataclass
class Loop:
    harness: Harness
    link: GuidanceLink
    connected: bool = True
    """False: the link's packets are dropped (a dead guidance process)."""
    sent: list[mavlink.MAVLink_message] = field(default_factory=list)
    rx: mavlink.MAVLink = field(default_factory=lambda: mavlink.MAVLink(None, 255, 0))

    def deliver(self, out: LinkOutput) -> None:
        pending = list(out.to_autopilot)
        while pending and self.connected:
            packet = pending.pop(0)
            self.sent.append(self.rx.decode(bytearray(packet)))
            endpoint = self.harness.endpoints[0]
            for reply in endpoint.receive_datagram(packet, self.harness.now_s):
                pending += self.link.receive(reply, self.harness.now_s).to_autopilot

    def step(self) -> None:
        h = self.harness
        for i, endpoint in enumerate(h.endpoints):
            command = endpoint.command(h.now_s)
            if command != h.applied[i]:
                h.fleet.set_command(i, command)
                h.applied[i] = command
        h.fleet.step(h.step_s)
        states = aircraft_states(h.fleet.state())
        traffic = Traffic(states)
        for i, endpoint in enumerate(h.endpoints):
            datagrams = endpoint.tick(h.now_s, states[i], traffic)
            if i == 0:
                for datagram in datagrams:
                    self.deliver(self.link.receive(datagram, h.now_s))
        self.deliver(self.link.poll(h.now_s))

    def run_for(self, duration_s: float) -> None:
        for _ in range(round(duration_s / self.harness.step_s)):
            self.step()

    def count(self, kind: str, since: int = 0) -> int:
        return sum(1 for m in self.sent[since:] if m.get_type() == kind)


def _loop(
    profile: ProfileName = "ardupilot",
    roll_limit_deg: float | None = None,
    reposition_period_s: float = DEFAULT_REPOSITION_PERIOD_S,
) -> Loop:
    mission = load_mission(MISSION)
    law = formation_law(mission, designed_gains(mission, CACHE))
    harness = make_harness(3, spacing_m=100.0)
    if roll_limit_deg is not None:
        harness.endpoints[0].params.set("ROLL_LIMIT_DEG", roll_limit_deg)
    node = GuidanceNode(NodeConfig(0, law.agent_gains(0), mission.law, mission.plan))
    config = LinkConfig(
        target_system=1,
        profile=profile,
        fallback_limits=FALLBACK,
        reposition_period_s=reposition_period_s,
    )
    link = GuidanceLink(config, node, harness.now_s)
    loop = Loop(harness, link)
    loop.deliver(link.start(harness.now_s))
    return loop


def test_ardupilot_link_engages_guided_and_streams_roll_at_the_node_rate() -> None:
    loop = _loop(roll_limit_deg=20.0)
    loop.run_for(3.0)
    endpoint = loop.harness.endpoints[0]
    assert endpoint.mode == PlaneMode.GUIDED
    assert loop.link.phase is LinkPhase.STEERING
    # The roll limit came from the autopilot's parameter, not the mission's fallback.
    assert loop.link.profile is not None
    assert loop.link.profile.limits.roll_limit_rad == pytest.approx(math.radians(20.0))
    # The stand-in's AIRSPEED_MAX (30) bounds the mission's v_max (38).
    assert loop.link.profile.limits.airspeed_max_m_s == 30.0
    mark = len(loop.sent)
    loop.run_for(5.0)
    attitude = loop.count("SET_ATTITUDE_TARGET", mark)
    assert 48 <= attitude <= 52  # 10 Hz of the autopilot clock
    speed = [m for m in loop.sent[mark:] if m.get_type() == "COMMAND_LONG" and m.command == 43000]
    # Only when the command moves by more than the threshold (0.1 m/s by default, the
    # command line's too), not with every decision.
    assert len(speed) < attitude / 2
    command = endpoint.command(loop.harness.now_s)
    assert command.bank_rad is not None and abs(command.bank_rad) <= math.radians(20.0) + 1e-6
    assert not endpoint.failsafe_active
    # Neighbours come from ADS-B: the formation term is on.
    assert loop.link.last_decision is not None
    assert loop.link.last_decision.mode is SteeringMode.FORMATION


def test_velocity_link_turn_sign_reaches_the_aircraft() -> None:
    loop = _loop("velocity")
    loop.run_for(4.0)
    decision = loop.link.last_decision
    assert decision is not None and decision.steering
    command = loop.harness.endpoints[0].command(loop.harness.now_s)
    # The endpoint's turn rate is positive to the right; the node's omega to the left.
    assert command.turn_rate_ned_rad_s is not None
    assert command.turn_rate_ned_rad_s == pytest.approx(-decision.omega_enu_rad_s, abs=1e-6)
    # Kept 1 cm/s inside 24..30 m/s (mission v_min, stand-in AIRSPEED_MAX): VELOCITY_MARGIN_M_S.
    expected = min(29.99, max(24.01, decision.speed_m_s))
    assert command.airspeed_m_s == pytest.approx(expected, rel=1e-6)


def test_dead_link_lets_the_endpoint_failsafe_and_a_new_link_resumes() -> None:
    loop = _loop()
    loop.run_for(3.0)
    endpoint = loop.harness.endpoints[0]
    loop.connected = False
    loop.run_for(3.5)
    assert endpoint.failsafe_active  # GUIDED without steering for 3 s: loiter
    # A restarted node finds GUIDED already selected and steers at once.
    fresh = _loop()
    fresh.harness = loop.harness
    fresh.link = GuidanceLink(fresh.link.config, fresh.link.node, loop.harness.now_s)
    fresh.deliver(fresh.link.start(loop.harness.now_s))
    fresh.run_for(2.0)
    assert fresh.link.phase is LinkPhase.STEERING
    assert not endpoint.failsafe_active


def test_mode_changed_by_someone_else_stops_steering() -> None:
    loop = _loop()
    loop.run_for(5.0)
    assert loop.harness.set_mode(PlaneMode.LOITER) == mavlink.MAV_RESULT_ACCEPTED
    loop.run_for(2.5)
    assert loop.link.phase is LinkPhase.PAUSED
    mark = len(loop.sent)
    loop.run_for(2.0)
    assert loop.count("SET_ATTITUDE_TARGET", mark) == 0
    assert loop.count("COMMAND_LONG", mark) == 0  # no attempt to take GUIDED back
    assert loop.harness.endpoints[0].mode == PlaneMode.LOITER


def test_no_heartbeat_is_a_clear_error() -> None:
    mission = load_mission(MISSION)
    law = formation_law(mission, designed_gains(mission, CACHE))
    node = GuidanceNode(NodeConfig(0, law.agent_gains(0), mission.law, mission.plan))
    link = GuidanceLink(LinkConfig(target_system=1, heartbeat_timeout_s=5.0), node, 100.0)
    out = link.start(100.0)
    assert len(out.to_autopilot) == 1  # our HEARTBEAT
    link.poll(104.0)
    with pytest.raises(AutopilotNotFoundError, match="no HEARTBEAT from system 1"):
        link.poll(105.5)


def test_ardupilot_link_keeps_the_guided_destination_ahead_along_p() -> None:
    loop = _loop()
    loop.run_for(3.0)
    mark = len(loop.sent)
    loop.run_for(10.0)
    reposition = [m for m in loop.sent[mark:] if getattr(m, "command", None) == 192]
    assert 4 <= len(reposition) <= 6  # every 2 s of the autopilot clock
    assert all(m.get_type() == "COMMAND_INT" for m in reposition)  # never COMMAND_LONG
    assert loop.link.counters.acks_refused == 0  # the endpoint ACCEPTED each
    limits = load_mission(MISSION).law.limits
    assert reposition[-1].param3 == pytest.approx(
        loiter_radius_m(limits.v_max_m_s, limits.omega_max_rad_s)
    )
    # The destination is the last one sent: ahead of the aircraft along p (north here).
    endpoint = loop.harness.endpoints[0]
    dest = endpoint.guided_destination
    state = loop.harness.states()[0]
    north_m, _, _ = geodetic_to_ned_flat_m(
        dest.latitude_rad, dest.longitude_rad, 0.0, state.latitude_rad, state.longitude_rad, 0.0
    )
    assert 0.0 < north_m <= 5.0 * 40.0  # at most the 5 s lead at the fastest ground speed


@pytest.mark.parametrize(
    ("reposition_period_s", "near"),
    [
        (DEFAULT_REPOSITION_PERIOD_S, True),  # the node's repositioning: a loiter nearby
        (0.0, False),  # off: back to where GUIDED was engaged, as the issue saw in a flight
    ],
)
def test_a_lapse_ends_in_a_loiter_near_where_the_aircraft_was(
    reposition_period_s: float, near: bool
) -> None:
    loop = _loop(reposition_period_s=reposition_period_s)
    loop.run_for(40.0)  # 1 km or so of steering
    assert loop.link.phase is LinkPhase.STEERING
    stopped_at = loop.harness.states()[0]
    loop.connected = False  # the node stops
    loop.run_for(120.0)
    endpoint = loop.harness.endpoints[0]
    assert endpoint.mode == PlaneMode.GUIDED and endpoint.failsafe_active
    dest = endpoint.guided_destination
    # Circling the destination...
    for _ in range(20):
        loop.run_for(1.0)
        distance = distance_to_centre_m(dest, loop.harness.states()[0])
        assert distance == pytest.approx(dest.radius_m, rel=0.15)
    # ...which is near where the node stopped, or else far behind.
    from_stop = distance_to_centre_m(dest, stopped_at)
    if near:
        assert from_stop < 300.0
    else:
        assert from_stop > 800.0


def _reboot(loop: Loop) -> None:
    """Autopilot 0 reboots: a fresh endpoint, its boot clock from 0, in CRUISE, streaming
    nothing until asked (as ArduPlane SITL)."""
    h = loop.harness
    old = h.endpoints[0]
    config = dataclasses.replace(old.config, initial_stream_rate_hz=0.0)
    h.endpoints[0] = AutopilotEndpoint(config, h.states()[0], h.now_s)


def test_reboot_is_reported_resynced_and_steering_waits_for_the_pilot(
    caplog: pytest.LogCaptureFixture,
) -> None:
    loop = _loop()
    loop.run_for(20.0)
    assert loop.link.phase is LinkPhase.STEERING
    _reboot(loop)
    mark = len(loop.sent)
    with caplog.at_level(logging.WARNING):
        loop.run_for(10.0)
    assert loop.link.reboots == 1
    assert re.search(
        r"autopilot rebooted: boot clock went back from 2\d\.\d s to \d\.\d s", caplog.text
    )
    assert loop.link.phase is LinkPhase.PAUSED
    # Never re-engages by itself, and sends no steering meanwhile...
    assert not [m for m in loop.sent[mark:] if getattr(m, "command", None) == 176]
    assert loop.count("SET_ATTITUDE_TARGET", mark) == 0
    assert loop.harness.endpoints[0].mode == PlaneMode.CRUISE
    # ...but its clock follows the new one at once (telemetry asked for again).
    own = loop.link.node.own
    assert own is not None and own.time_s < 10.0
    # A pilot selects GUIDED: steering resumes within one decision period of the link
    # seeing it (the next HEARTBEAT), not before.
    assert loop.harness.set_mode(PlaneMode.GUIDED) == mavlink.MAV_RESULT_ACCEPTED
    mark = len(loop.sent)
    seen_at = None
    for _ in range(200):
        loop.step()
        if seen_at is None and loop.link.phase is LinkPhase.STEERING:
            seen_at = loop.harness.now_s
            assert loop.count("SET_ATTITUDE_TARGET", mark) == 0
            mark = len(loop.sent)
        if seen_at is not None and loop.count("SET_ATTITUDE_TARGET", mark):
            break
    assert seen_at is not None
    period = loop.link.node.config.period_s
    assert loop.harness.now_s - seen_at <= period + loop.harness.step_s
    assert loop.harness.endpoints[0].failsafe_active is False


def test_mode_change_is_logged_with_both_names(caplog: pytest.LogCaptureFixture) -> None:
    loop = _loop()
    loop.run_for(5.0)
    with caplog.at_level(logging.WARNING):
        assert loop.harness.set_mode(PlaneMode.LOITER) == mavlink.MAV_RESULT_ACCEPTED
        loop.run_for(2.5)
    assert "mode changed from GUIDED to LOITER by someone else" in caplog.text


def test_autopilot_version_is_asked_once_and_logged(caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.INFO):
        loop = _loop()
        loop.run_for(5.0)
    asks = [m for m in loop.sent if getattr(m, "command", None) == 512]
    assert len(asks) == 1 and asks[0].param1 == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION
    assert "autopilot version 4.5.7 (official)" in caplog.text


def test_lost_own_positions_do_not_skip_decisions() -> None:
    """The bug of issue 15: only an arriving own position triggered a decision, so every
    position lost (50 % loss) or overtaken (1 s +- 200 ms of jitter) skipped a tick, and the
    node decided about 7 times a second instead of 10. A tick of the running grid is now
    taken when another packet stamped on the autopilot's clock (SYSTEM_TIME) arrives, from
    the latest own state predicted to it."""
    loop = _loop()
    loop.run_for(5.0)
    assert loop.link.phase is LinkPhase.STEERING
    receive = loop.link.receive
    parser = mavlink.MAVLink(None)

    def without_positions(data: bytes, local_s: float) -> LinkOutput:
        message = parser.decode(bytearray(data))
        if message.get_type() == "GLOBAL_POSITION_INT":
            return LinkOutput()  # lost on the way
        return receive(data, local_s)

    loop.link.receive = without_positions  # type: ignore[method-assign]
    mark = len(loop.sent)
    last_own = loop.link.node.own
    loop.run_for(0.6)  # well inside the 1 s own-state timeout
    assert loop.link.node.own is last_own
    # The 10 Hz grid went on: 6 ticks in 0.6 s (5 or more, whatever the phase of the grid).
    assert loop.count("SET_ATTITUDE_TARGET", mark) >= 5
    assert loop.harness.endpoints[0].failsafe_active is False

"""The px4 profile against the SITL endpoint's PX4 personality, and that personality
against what PX4's source (main 752ecd3d1b) and the flight of issue 14 say PX4 does.

The expected values are PX4's, written out here, not taken from the profile: custom_mode
393216 for OFFBOARD (issue 14's HEARTBEAT), ``direction = -v x a`` with positive
curvature clockwise (FixedWingModeManager.cpp), ``cruising_speed = NAN; // ignored``.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from bridge_harness import Harness, make_harness
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from guidance.gain_cache import designed_gains
from guidance.mission import formation_law, load_mission
from guidance.node import GuidanceNode, NodeConfig
from mavlink_bridge.autopilot.endpoint import AutopilotEndpoint
from mavlink_bridge.autopilot.px4_personality import Px4Endpoint, px4_curvature_per_m
from mavlink_bridge.autopilot.standin_fleet import line_abreast
from mavlink_bridge.autopilot.vehicle import aircraft_states
from mavlink_bridge.companion.link import (
    GuidanceLink,
    LinkConfig,
    LinkOutput,
    LinkPhase,
    WrongAutopilotError,
)
from mavlink_bridge.companion.profiles import ProfileName, VehicleLimits

MISSION = Path(__file__).resolve().parents[2] / "missions" / "j3cub-triangle.yaml"
CACHE = Path(__file__).resolve().parents[2] / ".formation-cache" / "gains"
FALLBACK = VehicleLimits(math.radians(33.0), 24.0, 38.0)
OFFBOARD_CUSTOM_MODE = 393216
"""HEARTBEAT custom_mode of OFFBOARD on the real PX4 (issue 14): 6 << 16."""
POSCTL_CUSTOM_MODE = 3 << 16
"""PX4_CUSTOM_MAIN_MODE_POSCTL in bits 16..23, sub mode 0."""


def _px4_harness(n: int = 3) -> Harness:
    plane = make_harness(n, spacing_m=100.0)
    fleet = line_abreast(n, spacing_m=100.0)
    states = aircraft_states(fleet.state())
    endpoints: list[AutopilotEndpoint] = [
        Px4Endpoint(e.config, states[i], fleet.time_s) for i, e in enumerate(plane.endpoints)
    ]
    return Harness(fleet, endpoints, received=[[] for _ in range(n)], applied=[None] * n)


@dataclass
class Loop:
    harness: Harness
    link: GuidanceLink
    connected: bool = True
    sent: list[mavlink.MAVLink_message] = field(default_factory=list)
    heard: list[mavlink.MAVLink_message] = field(default_factory=list)
    rx: mavlink.MAVLink = field(default_factory=lambda: mavlink.MAVLink(None, 255, 0))
    rx_ap: mavlink.MAVLink = field(default_factory=lambda: mavlink.MAVLink(None, 254, 0))

    def deliver(self, out: LinkOutput) -> None:
        pending = list(out.to_autopilot)
        while pending and self.connected:
            packet = pending.pop(0)
            self.sent.append(self.rx.decode(bytearray(packet)))
            endpoint = self.harness.endpoints[0]
            for reply in endpoint.receive_datagram(packet, self.harness.now_s):
                self.heard.append(self.rx_ap.decode(bytearray(reply)))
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
        for i, endpoint in enumerate(h.endpoints):
            datagrams = endpoint.tick(h.now_s, states[i])
            if i == 0:
                for datagram in datagrams:
                    self.heard.append(self.rx_ap.decode(bytearray(datagram)))
                    if self.connected:
                        self.deliver(self.link.receive(datagram, h.now_s))
        if self.connected:
            self.deliver(self.link.poll(h.now_s))

    def run_for(self, duration_s: float) -> None:
        for _ in range(round(duration_s / self.harness.step_s)):
            self.step()

    def texts(self) -> list[str]:
        return [m.text for m in self.heard if m.get_type() == "STATUSTEXT"]


def _loop(harness: Harness, profile: ProfileName = "px4") -> Loop:
    mission = load_mission(MISSION)
    law = formation_law(mission, designed_gains(mission, CACHE))
    node = GuidanceNode(NodeConfig(0, law.agent_gains(0), mission.law, mission.plan))
    config = LinkConfig(
        target_system=1, profile=profile, fallback_limits=FALLBACK, neighbours="telemetry"
    )
    link = GuidanceLink(config, node, harness.now_s)
    loop = Loop(harness, link)
    loop.deliver(link.start(harness.now_s))
    return loop


def _setpoints_sent(loop: Loop) -> int:
    return sum(m.get_type() == "SET_POSITION_TARGET_LOCAL_NED" for m in loop.sent)


def _endpoint(loop: Loop) -> Px4Endpoint:
    endpoint = loop.harness.endpoints[0]
    assert isinstance(endpoint, Px4Endpoint)
    return endpoint


# ---- PX4's convention, as its source states it


@pytest.mark.parametrize(
    ("velocity", "acceleration", "expected_per_m"),
    [
        # North at 20 m/s, 2 m/s^2 east (its right): v^ = (1, 0), a_n^ = (0, 1),
        # v^ x a_n^ = 1 * 1 - 0 * 0 = 1, direction = -1, loiter_radius = -200 m:
        # anticlockwise, a left turn.
        ((20.0, 0.0), (0.0, 2.0), -1.0 / 200.0),
        # West (its left): direction = +1, clockwise: the mirrored turn of issue 14.
        ((20.0, 0.0), (0.0, -2.0), 1.0 / 200.0),
        # East at 10 m/s, 1 m/s^2 south (its right): v^ = (0, 1), a_n^ = (-1, 0),
        # v^ x a_n^ = 0 * 0 - 1 * (-1) = 1, direction = -1: anticlockwise.
        ((0.0, 10.0), (-1.0, 0.0), -1.0 / 100.0),
        # The along-track part is removed before the radius is taken.
        ((20.0, 0.0), (5.0, -2.0), 1.0 / 200.0),
        ((20.0, 0.0), (3.0, 0.0), 0.0),  # no normal part: NaN radius, curvature 0
    ],
)
def test_curvature_is_pxs_direction_minus_v_cross_a(
    velocity: tuple[float, float], acceleration: tuple[float, float], expected_per_m: float
) -> None:
    assert px4_curvature_per_m(velocity, acceleration) == pytest.approx(expected_per_m)


def test_heartbeat_and_offboard_custom_modes_are_px4s() -> None:
    loop = _loop(_px4_harness())
    loop.run_for(0.5)
    beat = next(m for m in loop.heard if m.get_type() == "HEARTBEAT")
    assert beat.autopilot == mavlink.MAV_AUTOPILOT_PX4
    assert beat.custom_mode == POSCTL_CUSTOM_MODE
    loop.run_for(6.0)
    assert loop.link.phase is LinkPhase.STEERING
    assert _endpoint(loop).custom_mode == OFFBOARD_CUSTOM_MODE
    beats = [m for m in loop.heard if m.get_type() == "HEARTBEAT"]
    assert beats[-1].custom_mode == OFFBOARD_CUSTOM_MODE


def _set_mode(endpoint: Px4Endpoint, now_s: float, main: int, sub: int = 0) -> int:
    gcs = mavlink.MAVLink(None, 255, 190)
    command = gcs.command_long_encode(
        1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, main, sub, 0, 0, 0, 0
    )
    rx = mavlink.MAVLink(None, 254, 0)
    acks = [rx.decode(bytearray(r)) for r in endpoint.receive_datagram(command.pack(gcs), now_s)]
    return next(a.result for a in acks if a.get_type() == "COMMAND_ACK")


def test_offboard_needs_a_setpoint_stream_and_guided_changes_nothing() -> None:
    harness = _px4_harness(1)
    endpoint = harness.endpoints[0]
    assert isinstance(endpoint, Px4Endpoint)
    # Commander: no offboard signal -> TRANSITION_DENIED -> TEMPORARILY_REJECTED.
    assert _set_mode(endpoint, 0.0, 6) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    # ArduPlane's GUIDED (15) is no PX4 main mode: ACCEPTED, mode unchanged (issue 14).
    assert _set_mode(endpoint, 0.0, 15) == mavlink.MAV_RESULT_ACCEPTED
    assert endpoint.custom_mode == POSCTL_CUSTOM_MODE
    assert _set_mode(endpoint, 0.0, 4, 3) == mavlink.MAV_RESULT_ACCEPTED
    assert endpoint.custom_mode == 4 << 16 | 3 << 24  # AUTO.LOITER


def _setpoint_packet(velocity: tuple[float, float], acceleration: tuple[float, float]) -> bytes:
    mav = mavlink.MAVLink(None, 1, 191)
    message = mav.set_position_target_local_ned_encode(
        0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 3072,
        0.0, 0.0, -400.0, velocity[0], velocity[1], 0.0, acceleration[0], acceleration[1],
        0.0, 0.0, 0.0,
    )  # fmt: skip
    return bytes(message.pack(mav))


def test_setpoint_speed_is_ignored_and_trim_is_flown() -> None:
    harness = _px4_harness(1)
    endpoint = harness.endpoints[0]
    assert isinstance(endpoint, Px4Endpoint)
    endpoint.receive_datagram(_setpoint_packet((11.0, 0.0), (0.0, 0.0)), 0.0)
    assert _set_mode(endpoint, 0.0, 6) == mavlink.MAV_RESULT_ACCEPTED
    endpoint.receive_datagram(_setpoint_packet((11.0, 0.0), (0.0, 0.0)), 0.1)
    trim = endpoint.params["FW_AIRSPD_TRIM"]
    assert endpoint.command(0.1).airspeed_m_s == trim != 11.0
    # DO_CHANGE_SPEED is ACKed, and ignored in OFFBOARD.
    gcs = mavlink.MAVLink(None, 255, 190)
    change = gcs.command_long_encode(
        1, 1, mavlink.MAV_CMD_DO_CHANGE_SPEED, 0, 0, 25, -1, 0, 0, 0, 0
    )
    endpoint.receive_datagram(change.pack(gcs), 0.1)
    assert endpoint.command(0.1).airspeed_m_s == trim
    # PARAM_SET FW_AIRSPD_TRIM is what moves TECS's airspeed setpoint.
    endpoint.params.set("FW_AIRSPD_TRIM", 27.0)
    assert endpoint.command(0.1).airspeed_m_s == 27.0


def test_acceleration_to_the_left_turns_right_as_on_the_real_px4() -> None:
    """Issue 14's flight: the old profile's left acceleration turned the aircraft right."""
    harness = _px4_harness(1)
    endpoint = harness.endpoints[0]
    state = aircraft_states(harness.fleet.state())[0]
    vn, ve, _ = state.velocity_ned_m_s
    left = (ve * 0.1, -vn * 0.1)  # 90 degrees anticlockwise of the velocity
    endpoint.receive_datagram(_setpoint_packet((vn, ve), left), 0.0)
    assert _set_mode(endpoint, 0.0, 6) == mavlink.MAV_RESULT_ACCEPTED
    endpoint.receive_datagram(_setpoint_packet((vn, ve), left), 0.0)
    command = endpoint.command(0.0)
    assert command.turn_rate_ned_rad_s is not None and command.turn_rate_ned_rad_s > 0  # right


# ---- the profile against the personality


def test_px4_profile_reads_px4s_limits_and_turns_the_way_the_law_says() -> None:
    loop = _loop(_px4_harness())
    loop.run_for(8.0)
    assert loop.link.phase is LinkPhase.STEERING
    profile = loop.link.profile
    assert profile is not None
    endpoint = _endpoint(loop)
    # FW_R_LIM and FW_AIRSPD_MIN/MAX, not the fallback (the stand-in's 30 m/s bounds 38).
    assert profile.limits.roll_limit_rad == pytest.approx(
        min(math.radians(endpoint.params["FW_R_LIM"]), FALLBACK.roll_limit_rad), abs=1e-6
    )
    assert profile.limits.airspeed_max_m_s == endpoint.params["FW_AIRSPD_MAX"] == 30.0
    signs = []
    for _ in range(30):
        loop.run_for(0.2)
        decision = loop.link.last_decision
        assert decision is not None and decision.steering
        command = endpoint.command(loop.harness.now_s)
        assert command.turn_rate_ned_rad_s is not None
        if abs(decision.omega_enu_rad_s) > 0.02:
            # omega is ENU (left positive); the aircraft's turn rate is NED (right positive).
            signs.append(
                math.copysign(1.0, -command.turn_rate_ned_rad_s)
                == math.copysign(1.0, decision.omega_enu_rad_s)
            )
    assert signs and all(signs)
    # The speed command reached TECS through FW_AIRSPD_TRIM (within its limits).
    decision = loop.link.last_decision
    assert decision is not None
    expected = min(30.0, max(24.0, decision.speed_m_s))
    assert endpoint.params["FW_AIRSPD_TRIM"] == pytest.approx(expected, abs=0.15)
    assert profile.speed_commands_refused == 0


def test_stopped_node_fails_safe_to_position_mode_and_px4_regains_offboard() -> None:
    loop = _loop(_px4_harness())
    loop.run_for(8.0)
    endpoint = _endpoint(loop)
    assert endpoint.custom_mode == OFFBOARD_CUSTOM_MODE
    loop.connected = False
    loop.run_for(0.9)
    assert endpoint.custom_mode == OFFBOARD_CUSTOM_MODE  # COM_OF_LOSS_T is 1 s
    loop.run_for(0.4)
    assert endpoint.offboard_failsafe and endpoint.custom_mode == POSCTL_CUSTOM_MODE
    assert any(t.startswith("Failsafe activated") for t in loop.texts())
    command = endpoint.command(loop.harness.now_s)
    assert command.turn_rate_ned_rad_s is not None and abs(command.turn_rate_ned_rad_s) < 0.05
    loop.run_for(5.0)  # straight on
    # A restarted node streams setpoints: PX4 goes back to OFFBOARD by itself, about 1 s
    # after the first one (0.95 s on the real PX4 SITL, before the node's DO_SET_MODE).
    fresh = _loop(loop.harness)
    fresh.heard = loop.heard
    first_setpoint_s = regained_s = None
    for _ in range(round(8.0 / loop.harness.step_s)):
        fresh.step()
        if first_setpoint_s is None and _setpoints_sent(fresh):
            first_setpoint_s = loop.harness.now_s
        if regained_s is None and endpoint.custom_mode == OFFBOARD_CUSTOM_MODE:
            regained_s = loop.harness.now_s
    assert first_setpoint_s is not None and regained_s is not None
    assert 0.9 <= regained_s - first_setpoint_s <= 1.1
    assert not any(
        m.get_type() == "COMMAND_LONG" and m.command == mavlink.MAV_CMD_DO_SET_MODE
        for m in fresh.sent
    )
    assert endpoint.custom_mode == OFFBOARD_CUSTOM_MODE and not endpoint.offboard_failsafe
    assert "Onboard controller regained" in fresh.texts()
    assert fresh.link.phase is LinkPhase.STEERING


def test_stopping_node_sets_fw_airspd_trim_back_to_its_start_up_value(
    caplog: pytest.LogCaptureFixture,
) -> None:
    """The node wrote its speed commands to FW_AIRSPD_TRIM; on a clean exit it writes back
    the value PX4 reported at start-up, checked by PX4's echo (the real PX4 of issue 14
    kept the last command, 14.84 m/s for a trim of 15, after the old node stopped)."""
    loop = _loop(_px4_harness())
    endpoint = _endpoint(loop)
    at_start = endpoint.params["FW_AIRSPD_TRIM"]
    loop.run_for(8.0)
    assert loop.link.phase is LinkPhase.STEERING
    assert abs(endpoint.params["FW_AIRSPD_TRIM"] - at_start) > 0.1  # the law moved it
    setpoints = _setpoints_sent(loop)
    with caplog.at_level(logging.INFO):
        loop.deliver(loop.link.finish(loop.harness.now_s))
        for _ in range(60):  # the restore waits 2.5 s after the last write, then its echo
            if loop.link.finished(loop.harness.now_s):
                break
            loop.run_for(0.1)
            loop.deliver(loop.link.finish(loop.harness.now_s))
    assert loop.link.finished(loop.harness.now_s)
    assert endpoint.params["FW_AIRSPD_TRIM"] == pytest.approx(at_start, abs=1e-4)
    assert f"FW_AIRSPD_TRIM set back to {at_start:.2f} m/s" in caplog.text
    assert _setpoints_sent(loop) == setpoints  # no steering once stopping


def test_stopping_node_gives_up_on_a_silent_autopilot_with_a_warning(
    caplog: pytest.LogCaptureFixture,
) -> None:
    loop = _loop(_px4_harness())
    loop.run_for(8.0)
    loop.connected = False
    start = loop.harness.now_s
    with caplog.at_level(logging.WARNING):
        loop.link.finish(start)
        assert not loop.link.finished(start + 5.9)
        assert loop.link.finished(start + 6.1)
    assert "did not confirm FW_AIRSPD_TRIM back" in caplog.text


# ---- bad input


def test_px4_profile_refuses_an_autopilot_that_is_not_px4() -> None:
    with pytest.raises(WrongAutopilotError, match=r"px4 profile steers PX4 only.*ARDUPILOTMEGA"):
        loop = _loop(make_harness(3, spacing_m=100.0))
        loop.run_for(1.0)


def test_velocity_profile_refuses_px4() -> None:
    with pytest.raises(WrongAutopilotError, match="velocity profile cannot fly PX4"):
        loop = _loop(_px4_harness(), "velocity")
        loop.run_for(1.0)


class _Px4WithoutRollLimit(Px4Endpoint):
    """A PX4 that does not know FW_R_LIM: PX4 does not answer a read of an unknown name."""

    def _on_param_request_read(self, message: mavlink.MAVLink_message, now_s: float) -> None:
        if message.param_id != "FW_R_LIM":
            super()._on_param_request_read(message, now_s)


def test_missing_px4_parameter_is_named_and_the_fallback_used(
    caplog: pytest.LogCaptureFixture,
) -> None:
    harness = _px4_harness()
    first = harness.endpoints[0]
    harness.endpoints[0] = _Px4WithoutRollLimit(
        first.config, aircraft_states(harness.fleet.state())[0], harness.now_s
    )
    with caplog.at_level(logging.WARNING):
        loop = _loop(harness)
        loop.run_for(7.0)
    assert "PX4 did not report FW_R_LIM within 5 s" in caplog.text
    assert loop.link.profile is not None
    assert loop.link.profile.limits.roll_limit_rad == FALLBACK.roll_limit_rad
    assert loop.link.phase is LinkPhase.STEERING


class _Px4WithoutOffboard(Px4Endpoint):
    """A PX4 whose offboard signal never counts (Commander: TRANSITION_DENIED)."""

    def _offboard_available(self, now_s: float) -> bool:
        return False


def test_refused_offboard_is_named(caplog: pytest.LogCaptureFixture) -> None:
    harness = _px4_harness()
    first = harness.endpoints[0]
    harness.endpoints[0] = _Px4WithoutOffboard(
        first.config, aircraft_states(harness.fleet.state())[0], harness.now_s
    )
    with caplog.at_level(logging.WARNING):
        loop = _loop(harness)
        loop.run_for(8.0)
    assert "refused OFFBOARD (DO_SET_MODE result MAV_RESULT_TEMPORARILY_REJECTED)" in caplog.text
    assert loop.link.phase is LinkPhase.ENGAGE

"""The ardupilot profile flies an altitude layer: GUIDED_CHANGE_ALTITUDE once when steering
starts and again until ACCEPTED; DO_REPOSITION at the layer; the other profiles send none.
End to end, on the in-memory network, every aircraft climbs to its own layer."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from closed_loop.mavlink_memory import memory_network
from closed_loop.mission_fleet import build_fleet
from guidance.gain_cache import designed_gains
from guidance.mission import load_mission
from guidance.node import Decision, OwnState, SteeringMode
from mavlink_bridge.autopilot.fleet_vehicle import FdmFleetVehicle
from mavlink_bridge.companion import mission_config
from mavlink_bridge.companion.link import LinkPhase
from mavlink_bridge.companion.profiles import (
    ProfileError,
    RepositionSettings,
    SteeringProfile,
    VehicleLimits,
    VehicleView,
)
from mavlink_bridge.wire.ardupilot import MAV_CMD_GUIDED_CHANGE_ALTITUDE
from tests.conftest import MISSIONS_DIR

LIMITS = VehicleLimits(math.radians(35.0), 24.0, 38.0)
NO_VIEW = VehicleView(None, None)
LAYER_M = 437.5


def _encoder() -> mavlink.MAVLink:
    return mavlink.MAVLink(None, 1, 191)


def _decision(time_s: float) -> Decision:
    own = OwnState(time_s, math.radians(-35.0), math.radians(149.0), 400.0, 0.0, 20.0, 1.5)
    return Decision(time_s, SteeringMode.FORMATION, 30.0, 0.0, own, direction_enu=(1.0, 0.0))


def _wire(messages: list[mavlink.MAVLink_message]) -> list[mavlink.MAVLink_message]:
    """What goes on the wire (float32, scaled integers)."""
    encoder = _encoder()
    return [mavlink.MAVLink(None, 255, 0).decode(bytearray(m.pack(encoder))) for m in messages]


def _altitude_commands(messages: list[mavlink.MAVLink_message]) -> list[mavlink.MAVLink_message]:
    return [m for m in _wire(messages) if m.get_type().startswith("COMMAND") and m.command == 43001]


def _ack(result: int) -> mavlink.MAVLink_command_ack_message:
    return mavlink.MAVLink_command_ack_message(MAV_CMD_GUIDED_CHANGE_ALTITUDE, result, 0, 0, 1, 191)


def test_change_altitude_is_a_global_command_int_with_param3_zero_sent_once() -> None:
    profile = SteeringProfile("ardupilot", 1, LIMITS, altitude_msl_m=LAYER_M)
    (cmd,) = _altitude_commands(profile.steer(_encoder(), _decision(10.0), NO_VIEW, 10.0))
    assert cmd.get_type() == "COMMAND_INT"
    assert cmd.frame == mavlink.MAV_FRAME_GLOBAL  # z above MSL, as DO_REPOSITION's
    assert cmd.z == pytest.approx(LAYER_M)
    assert cmd.param3 == 0.0  # a climb rate > 0 hardly moves ArduPlane (reference)
    assert (cmd.target_system, cmd.target_component) == (1, 1)
    profile.on_ack(_ack(mavlink.MAV_RESULT_ACCEPTED), 10.05)
    sent = [
        _altitude_commands(profile.steer(_encoder(), _decision(t), NO_VIEW, t))
        for t in np.arange(10.1, 30.0, 0.1)
    ]
    assert not any(sent)
    assert (profile.altitude_commands_sent, profile.altitude_commands_refused) == (1, 0)


@pytest.mark.parametrize(
    ("result", "answered"),
    [
        (mavlink.MAV_RESULT_FAILED, True),  # not in GUIDED (yet)
        (mavlink.MAV_RESULT_DENIED, True),
        (None, False),  # the ACK was lost: sent again after the ACK timeout
    ],
)
def test_change_altitude_is_sent_again_until_accepted(result: int | None, answered: bool) -> None:
    profile = SteeringProfile("ardupilot", 1, LIMITS, altitude_msl_m=LAYER_M)
    profile.steer(_encoder(), _decision(10.0), NO_VIEW, 10.0)
    if result is not None:
        profile.on_ack(_ack(result), 10.05)
    times = [
        round(t, 6)
        for t in np.arange(10.1, 13.05, 0.1)
        if _altitude_commands(profile.steer(_encoder(), _decision(t), NO_VIEW, t))
    ]
    assert times == [11.1, 12.2]  # once per ACK timeout (1 s), not at every decision
    assert profile.altitude_commands_refused == (1 if answered else 0)
    profile.on_ack(_ack(mavlink.MAV_RESULT_ACCEPTED), 12.25)
    assert not _altitude_commands(profile.steer(_encoder(), _decision(13.5), NO_VIEW, 13.5))


def test_a_mode_change_sends_it_again_and_do_reposition_stays_at_the_layer() -> None:
    settings = RepositionSettings(2.0, 5.0, 300.0)
    profile = SteeringProfile("ardupilot", 1, LIMITS, reposition=settings, altitude_msl_m=LAYER_M)
    wire = _wire(profile.steer(_encoder(), _decision(10.0), NO_VIEW, 10.0))
    (reposition,) = [m for m in wire if m.get_type() == "COMMAND_INT" and m.command == 192]
    assert reposition.z == pytest.approx(LAYER_M)  # not the 400 m the aircraft is at
    profile.on_ack(_ack(mavlink.MAV_RESULT_ACCEPTED), 10.05)
    profile.mode_changed()  # ArduPlane resets the altitude target at every mode change
    assert len(_altitude_commands(profile.steer(_encoder(), _decision(10.2), NO_VIEW, 10.2))) == 1


def test_only_the_ardupilot_profile_sends_it_and_a_layer_must_be_finite() -> None:
    for name in ("velocity", "px4"):
        profile = SteeringProfile(name, 1, LIMITS, altitude_msl_m=LAYER_M)  # type: ignore[arg-type]
        assert not _altitude_commands(profile.steer(_encoder(), _decision(1.0), NO_VIEW, 1.0))
    without = SteeringProfile("ardupilot", 1, LIMITS)
    assert not _altitude_commands(without.steer(_encoder(), _decision(1.0), NO_VIEW, 1.0))
    with pytest.raises(ProfileError, match="finite"):
        SteeringProfile("ardupilot", 1, LIMITS, altitude_msl_m=math.nan)


def test_the_link_of_each_agent_carries_its_layer() -> None:
    layered = load_mission(MISSIONS_DIR / "j3cub-triangle-layers.yaml")
    assert [mission_config.link_config(layered, i).altitude_msl_m for i in range(6)] == [
        400.0 + 10.0 * i for i in range(6)
    ]
    flat = load_mission(MISSIONS_DIR / "j3cub-triangle.yaml")
    assert mission_config.link_config(flat, 3).altitude_msl_m is None


@pytest.mark.slow
def test_every_aircraft_climbs_to_its_layer_over_mavlink_in_memory(tmp_path: Path) -> None:
    """The fleet starts level at 400 m (built from the mission without layers), so only the
    node's GUIDED_CHANGE_ALTITUDE can bring each aircraft to its layer."""
    flat = load_mission(MISSIONS_DIR / "j3cub-triangle.yaml")
    layered = load_mission(MISSIONS_DIR / "j3cub-triangle-layers.yaml")
    design = designed_gains(layered, tmp_path / "gains")
    fleet = FdmFleetVehicle(build_fleet(flat, rng=np.random.default_rng(0)))
    network = memory_network(layered, design, fleet=fleet)
    network.run(50.0)
    assert all(link.phase is LinkPhase.STEERING for link in network.links)
    profiles = [link.profile for link in network.links]
    assert all(p is not None and p.altitude_commands_refused == 0 for p in profiles)
    altitude = fleet.state().altitude_msl_m
    np.testing.assert_allclose(altitude, 400.0 + 10.0 * np.arange(6), atol=2.0)

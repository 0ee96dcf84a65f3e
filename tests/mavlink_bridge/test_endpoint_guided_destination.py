"""The endpoint's GUIDED destination, as ArduPlane keeps it: where the aircraft goes when
steering lapses, moved by DO_REPOSITION (COMMAND_INT only) and MISSION_ITEM_INT current = 2.

Sans-I/O, on the simulated clock, with the kinematic stand-in fleet (bank limit 45 deg,
20 m/s, WP_LOITER_RAD 80 m).
"""

from __future__ import annotations

import math

import pytest
from bridge_harness import Harness, make_harness
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from guidance.frames import geodetic_to_ned_flat_m, ned_offset_to_geodetic_flat_rad
from mavlink_bridge.autopilot.loiter import LoiterTarget, distance_to_centre_m
from mavlink_bridge.wire import units
from mavlink_bridge.wire.modes import PlaneMode

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
DENIED = mavlink.MAV_RESULT_DENIED
FAILED = mavlink.MAV_RESULT_FAILED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
REPOSITION = mavlink.MAV_CMD_DO_REPOSITION


def _offset_degE7(h: Harness, north_m: float, east_m: float) -> tuple[int, int]:
    """degE7 of a point north_m, east_m from aircraft 0's current position."""
    s = h.states()[0]
    lat, lon = ned_offset_to_geodetic_flat_rad(north_m, east_m, s.latitude_rad, s.longitude_rad)
    return units.rad_to_degE7(lat), units.rad_to_degE7(lon)


def _ned_of(h: Harness, target: LoiterTarget) -> tuple[float, float]:
    """The target's centre relative to aircraft 0, north and east, m."""
    s = h.states()[0]
    n, e, _ = geodetic_to_ned_flat_m(
        target.latitude_rad, target.longitude_rad, 0.0, s.latitude_rad, s.longitude_rad, 0.0
    )
    return n, e


def _reposition(
    h: Harness,
    north_m: float,
    east_m: float,
    altitude_msl_m: float = 700.0,
    radius_m: float = 0.0,
    flags: float = 0.0,
) -> int:
    lat, lon = _offset_degE7(h, north_m, east_m)
    ack = h.command_int(REPOSITION, (-1.0, flags, radius_m, 0.0), lat, lon, altitude_msl_m)
    return int(ack.result)


def _circles(h: Harness, target: LoiterTarget, radius_m: float) -> bool:
    """Aircraft 0 has flown 30 s within 10 % of the circle and turned at V / R."""
    for _ in range(30):
        h.run_for(1.0)
        if abs(distance_to_centre_m(target, h.states()[0]) - radius_m) > 0.1 * radius_m:
            return False
    rate = h.states()[0].airspeed_m_s / radius_m
    return bool(h.fleet.turn_rate_ned_rad_s[0] == pytest.approx(rate, rel=0.1))


def test_a_lapse_flies_back_to_where_guided_was_engaged_and_circles_it() -> None:
    """Fails on the old behaviour (a turn in place, 3 s after the last attitude target):
    ArduPlane returns to its GUIDED destination, here 300 m behind, banking at its limit."""
    h = make_harness()
    assert h.set_mode(PlaneMode.GUIDED) == ACCEPTED
    engaged = h.endpoints[0].guided_destination
    h.run_for(12.0, every_step=lambda: h.bank(0.0))
    assert distance_to_centre_m(engaged, h.states()[0]) > 200.0
    rolls: list[float] = []
    # The forced roll lapses after 3 s: the turn back begins, at the roll limit.
    h.run_for(10.0, every_step=lambda: rolls.append(abs(h.states()[0].roll_rad)))
    limit = math.radians(h.endpoints[0].params["ROLL_LIMIT_DEG"])
    assert max(rolls) > 0.95 * limit
    h.run_for(60.0)
    radius = h.endpoints[0].params["WP_LOITER_RAD"]
    assert _circles(h, engaged, radius)
    assert h.states()[0].airspeed_m_s == pytest.approx(20.0, abs=0.2)


def test_lapse_keeps_the_last_commanded_speed() -> None:
    h = make_harness()
    assert h.set_mode(PlaneMode.GUIDED) == ACCEPTED
    assert h.command_long(43000, 0, 26.0).result == ACCEPTED
    h.run_for(5.0, every_step=lambda: h.bank(0.1))
    h.run_for(60.0)
    assert h.states()[0].airspeed_m_s == pytest.approx(26.0, abs=0.2)


def test_do_reposition_as_command_long_is_unsupported_as_on_arduplane() -> None:
    h = make_harness()
    assert h.set_mode(PlaneMode.GUIDED) == ACCEPTED
    before = h.endpoints[0].guided_destination
    lat, lon = _offset_degE7(h, 500.0, 0.0)
    ack = h.command_long(REPOSITION, -1, 0, 100, 0, lat / 1e7, lon / 1e7, 700)
    assert ack.result == UNSUPPORTED
    assert h.endpoints[0].guided_destination == before


def test_do_reposition_as_command_int_moves_the_destination_radius_and_altitude() -> None:
    h = make_harness()
    assert h.set_mode(PlaneMode.GUIDED) == ACCEPTED
    assert _reposition(h, 400.0, 100.0, altitude_msl_m=720.0, radius_m=120.0) == ACCEPTED
    dest = h.endpoints[0].guided_destination
    north, east = _ned_of(h, dest)
    assert north == pytest.approx(400.0, abs=0.5) and east == pytest.approx(100.0, abs=0.5)
    assert dest.radius_m == 120.0 and dest.clockwise
    assert dest.altitude_msl_m == 720.0
    assert h.endpoints[0].mode == PlaneMode.GUIDED
    h.run_for(90.0)
    assert _circles(h, dest, 120.0)
    assert h.states()[0].altitude_msl_m == pytest.approx(720.0, abs=1.0)


def test_do_reposition_without_radius_keeps_it_and_relative_frames_add_home() -> None:
    h = make_harness()
    assert h.set_mode(PlaneMode.GUIDED) == ACCEPTED
    lat, lon = _offset_degE7(h, 300.0, 0.0)
    rel = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    ack = h.command_int(REPOSITION, (-1, 0, math.nan, math.nan), lat, lon, 30.0, frame=rel)
    assert ack.result == ACCEPTED
    dest = h.endpoints[0].guided_destination
    assert dest.radius_m == h.endpoints[0].params["WP_LOITER_RAD"]
    assert dest.altitude_msl_m == pytest.approx(730.0)  # home is at 700 m
    ack = h.command_int(REPOSITION, (-1, 0, 0, 1), lat, lon, 30.0, frame=rel)
    assert not h.endpoints[0].guided_destination.clockwise  # param4 != 0: anticlockwise


@pytest.mark.parametrize(
    ("x", "y", "frame", "why"),
    [
        (0, 0, mavlink.MAV_FRAME_GLOBAL, "0, 0 is no place (Location::sanitize)"),
        (91 * 10**7, 0, mavlink.MAV_FRAME_GLOBAL, "latitude beyond the pole"),
        (-353632610, 1491652300, mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT, "no terrain model"),
        (-353632610, 1491652300, mavlink.MAV_FRAME_LOCAL_NED, "not a global frame"),
    ],
)
def test_do_reposition_to_no_sane_place_is_denied(x: int, y: int, frame: int, why: str) -> None:
    h = make_harness()
    assert h.set_mode(PlaneMode.GUIDED) == ACCEPTED
    before = h.endpoints[0].guided_destination
    assert h.command_int(REPOSITION, (-1, 0, 0, 0), x, y, 700.0, frame=frame).result == DENIED
    assert h.endpoints[0].guided_destination == before, why


def test_do_reposition_outside_guided_fails_unless_it_may_change_the_mode() -> None:
    h = make_harness()
    assert h.endpoints[0].mode == PlaneMode.CRUISE
    assert _reposition(h, 500.0, 0.0) == FAILED
    assert h.endpoints[0].mode == PlaneMode.CRUISE
    change_mode = float(mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE)
    assert _reposition(h, 500.0, 0.0, flags=change_mode) == ACCEPTED
    assert h.endpoints[0].mode == PlaneMode.GUIDED
    north, _ = _ned_of(h, h.endpoints[0].guided_destination)
    assert north == pytest.approx(500.0, abs=0.5)


def test_do_reposition_in_guided_keeps_the_forced_roll_and_the_speed_target() -> None:
    """ArduPlane's set_mode(GUIDED) returns early in GUIDED: no Mode::enter(), so neither
    the forced roll nor GUIDED_CHANGE_SPEED's target is reset by a reposition."""
    h = make_harness()
    assert h.set_mode(PlaneMode.GUIDED) == ACCEPTED
    assert h.command_long(43000, 0, 25.0).result == ACCEPTED
    bank = math.radians(15.0)
    h.run_for(3.0, every_step=lambda: h.bank(bank))
    assert _reposition(h, -2000.0, 0.0) == ACCEPTED  # far behind: it would turn back
    h.run_for(2.0)  # within the forced roll's 3 s
    assert h.states()[0].roll_rad == pytest.approx(bank, abs=math.radians(0.5))
    assert h.endpoints[0].command(h.now_s).airspeed_m_s == 25.0


def test_do_reposition_cancels_a_heading_hold() -> None:
    h = make_harness()
    assert h.set_mode(PlaneMode.GUIDED) == ACCEPTED
    assert h.command_long(43002, 0, 90.0, 5.0).result == ACCEPTED
    assert h.endpoints[0].command(h.now_s).turn_rate_ned_rad_s is not None
    assert _reposition(h, 0.0, -500.0) == ACCEPTED
    command = h.endpoints[0].command(h.now_s)
    assert command.bank_rad is not None  # navigating to the destination


def test_mission_item_int_current_2_moves_the_destination_in_guided_only() -> None:
    h = make_harness()
    lat, lon = _offset_degE7(h, 600.0, 0.0)

    def item(current: int) -> int:
        replies = h.send(
            h.gcs.mission_item_int_encode(
                1, 1, 0, mavlink.MAV_FRAME_GLOBAL, 16, current, 0, 0, 0, 0, 0, lat, lon, 710.0
            )
        )
        (ack,) = [m for m in replies if m.get_type() == "MISSION_ACK"]
        return int(ack.type)

    before = h.endpoints[0].guided_destination
    assert item(2) == mavlink.MAV_MISSION_ERROR  # CRUISE takes no guided waypoint
    assert h.endpoints[0].guided_destination == before
    assert h.set_mode(PlaneMode.GUIDED) == ACCEPTED
    assert item(2) == mavlink.MAV_MISSION_ACCEPTED
    dest = h.endpoints[0].guided_destination
    north, _ = _ned_of(h, dest)
    assert north == pytest.approx(600.0, abs=0.5)
    assert dest.altitude_msl_m == 710.0
    assert item(0) == mavlink.MAV_MISSION_ERROR  # an item without an upload


def test_loiter_circles_the_point_where_it_was_entered() -> None:
    h = make_harness()
    assert h.set_mode(PlaneMode.LOITER) == ACCEPTED
    entered = h.endpoints[0].guided_destination
    h.run_for(40.0)
    assert _circles(h, entered, h.endpoints[0].params["WP_LOITER_RAD"])

"""Property tests: unit conversions round-trip, and framing never raises."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from guidance import frames
from mavlink_bridge.wire import units
from mavlink_bridge.wire.framing import decode_datagram

latitudes = st.floats(min_value=-math.radians(85), max_value=math.radians(85))
longitudes = st.floats(min_value=-math.pi, max_value=math.pi)
angles = st.floats(min_value=-10 * math.pi, max_value=10 * math.pi)


@given(latitudes)
def test_degE7_round_trip_within_half_a_unit(angle_rad: float) -> None:
    back = units.degE7_to_rad(units.rad_to_degE7(angle_rad))
    assert abs(math.degrees(back - angle_rad)) <= 0.5e-7 + 1e-15


@given(angles)
def test_heading_cdeg_is_in_range_and_close(heading_rad: float) -> None:
    cdeg = units.heading_rad_to_cdeg(heading_rad)
    assert 0 <= cdeg < 36000
    error_deg = (cdeg / 100.0 - math.degrees(heading_rad) + 180.0) % 360.0 - 180.0
    assert abs(error_deg) <= 0.005 + 1e-9


@given(
    st.floats(min_value=-math.radians(80), max_value=math.radians(80)),
    st.floats(min_value=-math.radians(80), max_value=math.radians(80)),
    st.floats(min_value=-math.pi + 1e-6, max_value=math.pi - 1e-6),
)
def test_quaternion_euler_round_trip(roll: float, pitch: float, yaw: float) -> None:
    q = units.euler_to_quaternion(roll, pitch, yaw)
    assert math.isclose(sum(c * c for c in q), 1.0, rel_tol=1e-12)
    r2, p2, y2 = units.quaternion_to_euler_rad(q)
    assert math.isclose(r2, roll, abs_tol=1e-9)
    assert math.isclose(p2, pitch, abs_tol=1e-9)
    assert abs(units.wrap_pi(y2 - yaw)) < 1e-9


@given(
    latitudes,
    longitudes,
    st.floats(min_value=-5000, max_value=5000),
    st.floats(min_value=-5000, max_value=5000),
)
def test_ned_offset_round_trip(lat: float, lon: float, north_m: float, east_m: float) -> None:
    lat2, lon2 = frames.ned_offset_to_geodetic_flat_rad(north_m, east_m, lat, lon)
    n2, e2, d2 = frames.geodetic_to_ned_flat_m(lat2, lon2, 100.0, lat, lon, 100.0)
    assert math.isclose(n2, north_m, abs_tol=1e-6)
    assert math.isclose(e2, east_m, abs_tol=1e-6)
    assert d2 == 0.0


@settings(max_examples=500)
@given(st.binary(max_size=600))
def test_framing_never_raises_on_arbitrary_bytes(data: bytes) -> None:
    parser = mavlink.MAVLink(None, 1, 1)
    result = decode_datagram(parser, data)
    assert len(result.messages) <= len(data) // 12


def test_framing_decodes_back_to_back_packets_and_skips_corruption() -> None:
    enc = mavlink.MAVLink(None, 9, 1)
    a = enc.heartbeat_encode(6, 8, 0, 0, 4, 3).pack(enc)
    b = bytearray(enc.timesync_encode(0, 5).pack(enc))
    b[-1] ^= 0xFF  # CRC broken
    c = enc.system_time_encode(1, 2).pack(enc)
    result = decode_datagram(mavlink.MAVLink(None, 1, 1), a + b"junk" + bytes(b) + c)
    assert [m.get_type() for m in result.messages] == ["HEARTBEAT", "SYSTEM_TIME"]
    assert result.packets == [a, c]
    assert result.drops  # the junk and the broken packet were counted

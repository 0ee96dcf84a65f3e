"""The shared traffic picture of one step (mavlink_bridge.autopilot.adsb.Traffic): its
vectorised ranges are the flat-earth distance of every pair, the targets listed are the
nearest within the radius without the receiver, and a report packed once is the packet
each receiver would have packed itself."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from guidance import frames
from mavlink_bridge.autopilot.adsb import AdsbConfig, AdsbTraffic, Traffic, target_report
from mavlink_bridge.autopilot.vehicle import VehicleState
from mavlink_bridge.wire.codec import frame_payload, pack_message


def _state(latitude_rad: float, longitude_rad: float, course_rad: float = 0.3) -> VehicleState:
    return VehicleState(
        latitude_rad=latitude_rad,
        longitude_rad=longitude_rad,
        altitude_msl_m=400.0,
        velocity_ned_m_s=(22.0 * math.cos(course_rad), 22.0 * math.sin(course_rad), -0.5),
        roll_rad=0.0,
        pitch_rad=0.0,
        yaw_rad=course_rad,
        body_rates_rad_s=(0.0, 0.0, 0.0),
        airspeed_m_s=22.0,
        groundspeed_m_s=22.0,
        throttle=0.5,
    )


def _fleet(n: int, seed: int) -> list[VehicleState]:
    rng = np.random.default_rng(seed)
    # Within about 5 km of a point near the antimeridian, so that longitudes wrap too.
    lat = -0.617 + rng.uniform(-8e-4, 8e-4, n)
    lon = math.pi - 4e-4 + rng.uniform(-8e-4, 8e-4, n)
    lon = (lon + math.pi) % (2 * math.pi) - math.pi
    return [
        _state(float(a), float(b), float(c))
        for a, b, c in zip(lat, lon, rng.uniform(-3, 3, n), strict=True)
    ]


def test_the_ranges_are_the_flat_earth_distance_of_every_pair() -> None:
    states = _fleet(30, seed=1)
    traffic = Traffic(states)
    for own in states[:5]:
        expected = [
            frames.horizontal_distance_flat_m(
                own.latitude_rad, own.longitude_rad, s.latitude_rad, s.longitude_rad
            )
            for s in states
        ]
        assert traffic.ranges_m(own) == pytest.approx(expected, rel=1e-12, abs=1e-9)


def test_the_list_is_the_nearest_within_the_radius_without_the_receiver() -> None:
    states = _fleet(40, seed=2)
    traffic = Traffic(states)
    own_id = 7
    own = states[own_id - 1]
    distances = [
        frames.horizontal_distance_flat_m(
            own.latitude_rad, own.longitude_rad, s.latitude_rad, s.longitude_rad
        )
        for s in states
    ]
    radius_m = float(np.median(distances))
    expected = sorted(
        (i for i, d in enumerate(distances) if d <= radius_m and i != own_id - 1),
        key=lambda i: distances[i],
    )
    scheduler = AdsbTraffic(AdsbConfig(), rng=None)
    listed = scheduler.due_targets(0.0, own_id, own, traffic, radius_m, 5.0, 8)
    assert listed == expected[:8] and len(listed) == 8
    assert scheduler.due_targets(0.1, own_id, own, traffic, radius_m, 5.0, 8) == []  # cycle
    assert scheduler.due_targets(0.2, own_id, own, traffic, radius_m, 5.0, 8) == expected[:8]


def test_a_report_packed_once_is_each_receivers_own_packet() -> None:
    states = _fleet(4, seed=3)
    traffic = Traffic(states)
    for sender_id in (1, 2, 3):
        encoder = mavlink.MAVLink(None, sender_id, mavlink.MAV_COMP_ID_AUTOPILOT1)
        for index, target in enumerate(traffic.targets):
            encoder.seq = 17 * sender_id + index
            own = pack_message(
                encoder, encoder.adsb_vehicle_encode(*target_report(target.state, target.system_id))
            )
            shared = frame_payload(
                encoder, mavlink.MAVLINK_MSG_ID_ADSB_VEHICLE, traffic.payload(index)
            )
            assert shared == own


def test_a_noisy_receiver_builds_its_own_report() -> None:
    states = _fleet(3, seed=4)
    traffic = Traffic(states)
    noisy = AdsbTraffic(AdsbConfig(position_noise_m=5.0), rng=np.random.default_rng(0))
    assert noisy.noisy and not AdsbTraffic(AdsbConfig(), rng=None).noisy
    clean = target_report(traffic.targets[1].state, 2)
    report = noisy.report(traffic.targets[1])
    assert report[0] == clean[0] and (report[1], report[2]) != (clean[1], clean[2])

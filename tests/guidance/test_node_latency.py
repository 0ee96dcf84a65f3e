"""The node's compensation of a measured command latency (issue 15), against closed forms."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from guidance.frames import ned_offset_to_geodetic_flat_rad
from guidance.gain_cache import designed_gains
from guidance.mission import load_mission
from guidance.node import (
    GuidanceNode,
    NeighbourReport,
    NodeConfig,
    OwnState,
    relative_positions_in_own_frame,
)
from mavlink_bridge.companion import mission_config

REPO = Path(__file__).resolve().parents[2]
MISSION = REPO / "missions" / "j3cub-triangle.yaml"
LAT, LON = math.radians(-35.363261), math.radians(149.165230)


def _config() -> NodeConfig:
    mission = load_mission(MISSION)
    return mission_config.node_config(
        mission, designed_gains(mission, REPO / ".formation-cache" / "gains"), 0
    )


def test_a_neighbour_turning_is_predicted_along_its_arc() -> None:
    """At 30 m/s east turning left at 0.1 rad/s, after 2 s it is at
    (v/w) (sin wt, 1 - cos wt) = (59.60, 5.98) m ENU; seen from a UAV at its start heading
    north (x north, y west) that is (5.98, -59.60)."""
    own = OwnState(0.0, LAT, LON, 400.0, 0.0, 0.0, 0.0)
    neighbour = NeighbourReport(1, 0.0, LAT, LON, 400.0, 0.0, 30.0)
    relative = relative_positions_in_own_frame(own, [neighbour], 2.0, np.zeros(2), np.array([0.1]))
    radius = 30.0 / 0.1
    expected = [radius * (1 - math.cos(0.2)), -radius * math.sin(0.2)]
    np.testing.assert_allclose(relative[0], expected, atol=1e-3)


def test_a_measured_latency_is_flown_as_the_state_it_will_be() -> None:
    """Flying straight east at 30 m/s with a latency of 1 s, the decision on the state of
    time 0 is the decision on the state 30 m further east at time 1 without latency."""
    config = _config()
    mission = load_mission(MISSION)
    offsets = mission.formation.positions_m  # (n, 2) east, north; p east
    reports = [
        NeighbourReport(
            j,
            0.0,
            *ned_offset_to_geodetic_flat_rad(
                offsets[j, 1] - offsets[0, 1] + 4.0, offsets[j, 0] - offsets[0, 0] + 10.0, LAT, LON
            ),
            400.0,
            0.0,
            0.0,
        )
        for j in config.gains.neighbours
    ]
    late = GuidanceNode(config)
    late.set_latency(1.0)
    late.observe_own(OwnState(0.0, LAT, LON, 400.0, 0.0, 30.0, math.pi / 2))
    ahead = GuidanceNode(config)
    lat1, lon1 = ned_offset_to_geodetic_flat_rad(0.0, 30.0, LAT, LON)
    ahead.observe_own(OwnState(1.0, lat1, lon1, 400.0, 0.0, 30.0, math.pi / 2))
    for report in reports:
        late.observe_neighbour(report)
        ahead.observe_neighbour(report)
    compensated, reference = late.decide(0.0), ahead.decide(1.0)
    # Equal but for the flat-earth offsets of the test (millimetres at 30 m).
    assert compensated.speed_m_s == pytest.approx(reference.speed_m_s, abs=0.01)
    assert compensated.omega_enu_rad_s == pytest.approx(reference.omega_enu_rad_s, abs=1e-3)
    without = GuidanceNode(config)
    without.observe_own(OwnState(0.0, LAT, LON, 400.0, 0.0, 30.0, math.pi / 2))
    for report in reports:
        without.observe_neighbour(report)
    uncompensated = without.decide(0.0)
    assert abs(uncompensated.speed_m_s - reference.speed_m_s) > 0.1


def test_the_own_heading_is_predicted_from_the_commands_in_flight() -> None:
    """A turn commanded on the state of time 0 acts from time 0 + latency: a decision at
    time 1 with a latency of 2 s predicts the heading turned by that command for 1 s."""
    config = _config()
    node = GuidanceNode(config)
    node.set_latency(2.0)
    node.observe_own(OwnState(0.0, LAT, LON, 400.0, 0.0, 30.0, math.pi / 2))
    first = node.decide(0.0)
    node.observe_own(OwnState(1.0, LAT, LON, 400.0, 0.0, 30.0, math.pi / 2))
    _, heading = node._predict_own(node.own, 3.0)  # type: ignore[arg-type]
    # From 1 to 3 s the decisions of state times -1..1 act: before time 0 none (measured
    # rate 0), then the first decision's turn rate (ENU) for 1 s (compass sense flips).
    assert heading == pytest.approx(math.pi / 2 - first.omega_enu_rad_s * 1.0, abs=0.01)

"""The node's compensation of a measured command latency (issue 15), against closed forms."""

from __future__ import annotations

import dataclasses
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
    NodeConfigError,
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


def test_beyond_the_reference_latency_the_formation_term_is_scaled_down() -> None:
    """A formation term acting on states L old keeps its delay margin while gain x L stays
    put: beyond the mission's reference (1 s by default) the node flies the gains scaled by
    reference / L, which for the free-scale law is the law with scaled gain blocks."""
    config = _config()
    assert config.latency_reference_s == 1.0
    mission = load_mission(MISSION)
    offsets = mission.formation.positions_m
    reports = [
        NeighbourReport(
            j,
            0.0,
            *ned_offset_to_geodetic_flat_rad(
                offsets[j, 1] - offsets[0, 1] + 9.0, offsets[j, 0] - offsets[0, 0] - 6.0, LAT, LON
            ),
            400.0,
            0.0,
            30.0,
        )
        for j in config.gains.neighbours
    ]
    halved = dataclasses.replace(
        config,
        gains=dataclasses.replace(config.gains, blocks=0.5 * config.gains.blocks),
        latency_reference_s=None,
    )
    scheduled, designed = GuidanceNode(config), GuidanceNode(halved)
    for node in (scheduled, designed):
        node.set_latency(2.0)
        node.observe_own(OwnState(0.0, LAT, LON, 400.0, 0.0, 30.0, math.pi / 2))
        for report in reports:
            node.observe_neighbour(report)
    assert scheduled.formation_gain == 0.5 and designed.formation_gain == 1.0
    a, b = scheduled.decide(0.0), designed.decide(0.0)
    assert a.speed_m_s == pytest.approx(b.speed_m_s, abs=1e-9)
    assert a.omega_enu_rad_s == pytest.approx(b.omega_enu_rad_s, abs=1e-12)
    full = GuidanceNode(dataclasses.replace(config, latency_reference_s=None))
    full.set_latency(2.0)
    full.observe_own(OwnState(0.0, LAT, LON, 400.0, 0.0, 30.0, math.pi / 2))
    for report in reports:
        full.observe_neighbour(report)
    assert abs(full.decide(0.0).speed_m_s - a.speed_m_s) > 0.05


@pytest.mark.parametrize(
    ("latency_s", "gain"), [(0.0, 1.0), (0.4, 1.0), (1.0, 1.0), (1.6, 0.625), (9.0, 1 / 3)]
)
def test_the_formation_gain_of_a_latency(latency_s: float, gain: float) -> None:
    """min(1, reference / L), L clipped to max_latency_s (3 s) as the prediction is."""
    node = GuidanceNode(_config())
    node.set_latency(latency_s)
    assert node.formation_gain == pytest.approx(gain)


def test_a_reference_latency_must_be_positive() -> None:
    with pytest.raises(NodeConfigError, match="latency_reference_s"):
        dataclasses.replace(_config(), latency_reference_s=0.0)

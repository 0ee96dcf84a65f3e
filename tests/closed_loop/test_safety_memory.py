"""The safety filter on aircraft, end to end over MAVLink in memory: the start of
missions/j3cub-triangle-safety.yaml puts agents 1 and 2 on a collision course (about 1 m at
48.6 s without the filter); with the mission's filter (in each node, against the lead states of
the J3Cub's entry rates) no two aircraft come within the 30 m the mission is sized for."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from closed_loop.mavlink_memory import memory_network
from closed_loop.mission_fleet import enu_state
from guidance.gain_cache import designed_gains
from guidance.metrics import closest_approach
from guidance.mission import Mission, load_mission
from tests.conftest import MISSIONS_DIR

WANTED_M = 30.0
"""The separation the mission's D = 60 m is meant to keep on JSBSim (docs/safety.md)."""
FLOWN_S = 60.0


def _closest_approach_m(mission: Mission, gains_dir: Path) -> float:
    network = memory_network(mission, designed_gains(mission, gains_dir))
    assert mission.aircraft is not None
    positions = []
    while network.time_s < FLOWN_S - 1e-9:
        network.run(0.1)
        positions.append(enu_state(network.fleet.state(), mission.aircraft.origin).position_m)
    network.close()
    closest = closest_approach(np.array(positions)[..., :2])
    assert closest is not None
    return closest.distance_m


@pytest.mark.slow
def test_the_filter_keeps_aircraft_apart_on_a_collision_course(tmp_path: Path) -> None:
    mission = load_mission(MISSIONS_DIR / "j3cub-triangle-safety.yaml")
    assert mission.safety is not None and mission.safety.distance_m == 2 * WANTED_M
    off = _closest_approach_m(dataclasses.replace(mission, safety=None), tmp_path)
    on = _closest_approach_m(mission, tmp_path)
    assert off < 5.0
    assert on > WANTED_M

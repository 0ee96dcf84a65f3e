"""aircraft.altitude_layers_m: each agent's altitude, and the errors that name the key."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from closed_loop.mission_fleet import mission_start_poses
from guidance.errors import MissionError
from guidance.mission import load_mission
from tests.conftest import MISSIONS_DIR


def _mission(tmp_path: Path, layers: Any) -> Path:
    data = yaml.safe_load((MISSIONS_DIR / "j3cub-triangle.yaml").read_text())
    data["aircraft"]["altitude_layers_m"] = layers
    path = tmp_path / "layers.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_a_spacing_stacks_the_agents_up_from_the_mission_altitude(tmp_path: Path) -> None:
    aircraft = load_mission(_mission(tmp_path, {"spacing_m": 10.0})).aircraft
    assert aircraft is not None
    np.testing.assert_array_equal(aircraft.altitudes_msl_m(6), 400.0 + 10.0 * np.arange(6))
    assert aircraft.altitude_of(5) == 450.0


def test_a_list_gives_each_agent_its_altitude_and_the_fleet_starts_there(tmp_path: Path) -> None:
    layers = [400.0, 430.0, 415.0, 460.0, 445.0, 475.0]
    mission = load_mission(_mission(tmp_path, layers))
    assert mission.aircraft is not None
    assert mission.aircraft.layers_msl_m == tuple(layers)
    assert [p.altitude_msl_m for p in mission_start_poses(mission)] == layers


def test_without_layers_every_agent_flies_the_mission_altitude() -> None:
    mission = load_mission(MISSIONS_DIR / "j3cub-triangle.yaml")
    assert mission.aircraft is not None and mission.aircraft.layers_msl_m is None
    np.testing.assert_array_equal(mission.aircraft.altitudes_msl_m(6), np.full(6, 400.0))
    assert {p.altitude_msl_m for p in mission_start_poses(mission)} == {400.0}


@pytest.mark.parametrize(
    ("layers", "key", "message"),
    [
        ({"spacing_m": 0.0}, "aircraft.altitude_layers_m.spacing_m", "must be positive"),
        ({"spacing_m": -5.0}, "aircraft.altitude_layers_m.spacing_m", "must be positive"),
        ({"spacing": 10.0}, "aircraft.altitude_layers_m.spacing_m", "missing"),
        ({"spacing_m": 10, "step_m": 1}, "aircraft.altitude_layers_m.step_m", "unknown key"),
        ([400.0, 410.0], "aircraft.altitude_layers_m", r"one altitude per agent \(6\), got 2"),
        ([400.0] * 7, "aircraft.altitude_layers_m", r"one altitude per agent \(6\), got 7"),
        ([400, 410, "x", 430, 440, 450], r"aircraft.altitude_layers_m\[2\]", "expected a number"),
        (10.0, "aircraft.altitude_layers_m", "expected {spacing_m: s} or a list"),
    ],
)
def test_bad_layers_name_the_key(tmp_path: Path, layers: Any, key: str, message: str) -> None:
    with pytest.raises(MissionError, match=rf"layers\.yaml: {key}: .*{message}"):
        load_mission(_mission(tmp_path, layers))


@pytest.mark.parametrize("name", ["j3cub-triangle-layers", "j3cub-triangle-turbulence-layers"])
def test_shipped_layer_missions_load(name: str) -> None:
    mission = load_mission(MISSIONS_DIR / f"{name}.yaml")
    assert mission.aircraft is not None
    assert mission.aircraft.layers_msl_m == (400.0, 410.0, 420.0, 430.0, 440.0, 450.0)
    base = load_mission(MISSIONS_DIR / f"{name.removesuffix('-layers')}.yaml")
    assert mission.design_hash() == base.design_hash()  # the same gains fly both

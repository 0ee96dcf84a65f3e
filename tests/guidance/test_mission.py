"""Mission files: the shipped ones load, and every malformation names the file and key."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from guidance.errors import MissionError
from guidance.mission import DEFAULT_LATENCY_REFERENCE_S, LinksConfig, load_mission
from tests.conftest import MISSIONS_DIR, PAPER_MISSIONS


def base_mission() -> dict[str, Any]:
    data = yaml.safe_load((MISSIONS_DIR / "triangle.yaml").read_text())
    assert isinstance(data, dict)
    return data


def write(tmp_path: Path, data: Any) -> Path:
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data) if not isinstance(data, str) else data)
    return path


@pytest.mark.parametrize("name", PAPER_MISSIONS)
def test_shipped_missions_load(name: str) -> None:
    mission = load_mission(MISSIONS_DIR / f"{name}.yaml")
    assert mission.name == name
    assert mission.agent_count in (6, 9)
    assert (mission.scale_term is not None) == name.endswith("fixed-scale")


@pytest.mark.parametrize("path", sorted(MISSIONS_DIR.glob("*.yaml")), ids=lambda p: p.stem)
def test_every_mission_file_loads_under_its_own_name(path: Path) -> None:
    mission = load_mission(path)
    assert mission.name == path.stem
    if path.stem.endswith("fixed-scale"):
        assert mission.scale_term is not None


def test_the_fixed_scale_20_agent_mission_is_the_free_one_with_a_scale_term() -> None:
    free = load_mission(MISSIONS_DIR / "j3cub-grid-20.yaml")
    fixed = load_mission(MISSIONS_DIR / "j3cub-grid-20-fixed-scale.yaml")
    np.testing.assert_array_equal(fixed.formation.positions_m, free.formation.positions_m)
    np.testing.assert_array_equal(fixed.initial.poses, free.initial.poses)
    assert fixed.graph.edges == free.graph.edges
    assert fixed.duration_s == free.duration_s


def test_paper_numbers_survive_the_heading_conversion() -> None:
    # The paper's theta0 of agent 1 is 5.6645 rad from +x; the file holds compass degrees.
    mission = load_mission(MISSIONS_DIR / "triangle.yaml")
    assert np.mod(mission.initial.poses[0, 2], 2 * np.pi) == pytest.approx(5.6645, abs=1e-6)
    np.testing.assert_allclose(mission.plan.directions([0]), [[1.0, 0.0]], atol=1e-12)


def test_fixed_scale_takes_each_edge_length() -> None:
    mission = load_mission(MISSIONS_DIR / "triangle-fixed-scale.yaml")
    assert mission.scale_term is not None
    lengths = sorted({round(d, 3) for d in mission.scale_term.edge_distances_m})
    assert lengths == [8.944, 10.0]


def set_path(data: dict[str, Any], path: str, value: Any) -> None:
    keys = path.split(".")
    node = data
    for k in keys[:-1]:
        node = node[k]
    if value is DELETE:
        del node[keys[-1]]
    else:
        node[keys[-1]] = value


DELETE = object()

CASES = [
    # (dotted key to change, new value, text the error must contain)
    ("guidance.speeed_m_s", 4.0, "guidance.speeed_m_s: unknown key"),  # misspelled option
    ("limits.v_min_m_s", "fast", "limits.v_min_m_s: expected a number"),
    ("limits.v_min_m_s", True, "limits.v_min_m_s: expected a number"),
    ("limits.omega_max_rad_s", DELETE, "limits.omega_max_rad_s: missing"),
    ("limits.v_max_m_s", 2.0, "limits: Dubins limits need 0 < v_min < v_max"),
    ("graph.edges", [[0, 1], [1, 6]], "graph.edges: edge 1 (1, 6): agent index 6 out of range"),
    (
        "graph.edges",
        [[0, 1], [2, 3], [3, 4], [4, 5], [2, 5]],
        "graph.edges: the sensing graph is disconnected",
    ),
    ("graph.edges", [[0, "a"]], "graph.edges[0]: expected [i, j] with integer indices"),
    (
        "formation.positions_m",
        [[0, 0], [1, 1], [0, 0], [2, 2], [3, 3], [4, 4]],
        "formation.positions_m: agents 0 and 2 have the same position",
    ),
    (
        "formation.positions_m",
        [[0, 0], [1]],
        "formation.positions_m[1]: expected a list of 2 numbers",
    ),
    ("initial.poses", [[0, 0, 0]], "initial.poses: expected 6 poses"),
    ("guidance.waypoints_m", [[0, 0], [10, 0]], "give exactly one of heading_deg or waypoints_m"),
    ("guidance.law", "fancy", "guidance.law: expected one of ['saturated', 'unsaturated']"),
    (
        "guidance.scale_term",
        {"shaping": "sigmoid", "gain_per_s": 1, "distances_m": 10},
        "guidance.scale_term.shaping",
    ),
    (
        "guidance.scale_term",
        {"shaping": "arctan", "gain_per_s": 1, "distances_m": [1, 2]},
        "guidance.scale_term.distances_m: expected one distance per edge (9)",
    ),
    ("design.form", "quaternion", "design.form: expected one of"),
    ("simulation.step_s", 500.0, "simulation.step_s: step 500.0 s exceeds duration"),
    ("simulation.duration_s", float("nan"), "simulation.duration_s: expected a finite number"),
    ("wind", {"north_m_s": 1, "east_m_s": 0, "down_m_s": 0, "gust": 3}, "wind.gust: unknown key"),
    ("links", {"base_prot": 15600}, "links.base_prot: unknown key"),
    ("links", {"base_port": 80}, "links.base_port: expected 1024..65530"),
    ("links", {"base_port": 15600.5}, "links.base_port: expected an integer"),
    ("links", {"adsb_rate_hz": 0}, "links.adsb_rate_hz: must be positive"),
    ("links", {"adsb_radius_m": -1.0}, "links.adsb_radius_m: must be >= 0"),
    ("links", {"adsb_noise_m": "big"}, "links.adsb_noise_m: expected a number"),
    ("links", {"signing_key_file": 7}, "links.signing_key_file: expected a string"),
    ("links", [15600], "links: expected a mapping"),
    ("guidance.latency_reference_s", 0.0, "guidance.latency_reference_s: must be positive"),
    ("guidance.latency_reference_s", "1 s", "guidance.latency_reference_s: expected a number"),
]


@pytest.mark.parametrize(("key", "value", "message"), CASES, ids=[c[2][:40] for c in CASES])
def test_malformed_missions_name_file_and_key(
    tmp_path: Path, key: str, value: Any, message: str
) -> None:
    data = base_mission()
    set_path(data, key, value)
    path = write(tmp_path, data)
    with pytest.raises(MissionError) as info:
        load_mission(path)
    assert str(path) in str(info.value)
    assert message in str(info.value)


def test_links_section_is_optional_and_keys_its_units(tmp_path: Path) -> None:
    data = base_mission()
    assert load_mission(write(tmp_path, data)).links is None
    data["links"] = {
        "base_port": 15600,
        "signing_key_file": "keys/fleet.key",
        "adsb_rate_hz": 1,
        "adsb_radius_m": 2000,
        "adsb_noise_m": 1.5,
    }
    links = load_mission(write(tmp_path, data)).links
    assert links == LinksConfig(15600, tmp_path / "keys" / "fleet.key", 1.0, 2000.0, 1.5)
    data["links"] = {"adsb_rate_hz": 2}
    assert load_mission(write(tmp_path, data)).links == LinksConfig(adsb_rate_hz=2.0)


def test_the_latency_reference_defaults_to_1_s_and_null_turns_it_off(tmp_path: Path) -> None:
    data = base_mission()
    assert load_mission(write(tmp_path, data)).latency_reference_s == DEFAULT_LATENCY_REFERENCE_S
    data["guidance"]["latency_reference_s"] = None
    assert load_mission(write(tmp_path, data)).latency_reference_s is None
    data["guidance"]["latency_reference_s"] = 0.4
    assert load_mission(write(tmp_path, data)).latency_reference_s == 0.4


def test_not_yaml_and_missing_files(tmp_path: Path) -> None:
    with pytest.raises(MissionError, match="not valid YAML"):
        load_mission(write(tmp_path, "name: [unclosed"))
    with pytest.raises(MissionError, match="cannot read"):
        load_mission(tmp_path / "absent.yaml")
    with pytest.raises(MissionError, match="expected a mapping"):
        load_mission(write(tmp_path, "- just\n- a list\n"))


def test_random_initial_poses_come_from_the_seed(tmp_path: Path) -> None:
    data = base_mission()
    random = {"seed": 42, "east_m": [0, 50], "north_m": [0, 50], "heading_deg": [0, 360]}
    data["initial"] = {"random": random}
    first = load_mission(write(tmp_path, data))
    second = load_mission(write(tmp_path, data))
    np.testing.assert_array_equal(first.initial.poses, second.initial.poses)
    assert first.initial.seed == 42
    data["initial"]["random"]["seed"] = 43
    third = load_mission(write(tmp_path, data))
    assert not np.array_equal(first.initial.poses, third.initial.poses)


def test_design_hash_ignores_what_the_design_does_not_depend_on(tmp_path: Path) -> None:
    data = base_mission()
    first = load_mission(write(tmp_path, data))
    data["guidance"]["speed_m_s"] = 3.5
    second = load_mission(write(tmp_path, data))
    assert first.design_hash() == second.design_hash()
    assert first.content_hash != second.content_hash
    data["design"]["norm_bound"] = 5.0
    assert load_mission(write(tmp_path, data)).design_hash() != first.design_hash()

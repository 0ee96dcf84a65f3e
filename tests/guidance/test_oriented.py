"""Oriented formations: the orientation term's equilibrium set, its limits, its missions."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from guidance.control_laws import (
    DubinsLimits,
    FormationLaw,
    LawParameters,
    OrientationTerm,
    agent_command,
    rotate_to_direction,
)
from guidance.errors import MissionError
from guidance.gain_design import design_gains
from guidance.gain_record import GainDesign
from guidance.kinematic_run import run_kinematic
from guidance.metrics import fit_formation, orientation_error_rad
from guidance.mission import Mission, formation_law, load_mission
from guidance.simulator import simulate_batch
from tests.conftest import MISSIONS_DIR

ORIENTED = MISSIONS_DIR / "j3cub-triangle-oriented.yaml"
ROUTE = MISSIONS_DIR / "j3cub-triangle-oriented-route.yaml"
LIMITS = DubinsLimits(24.0, 38.0, 0.15)


@pytest.fixture(scope="module")
def oriented() -> Mission:
    return load_mission(ORIENTED)


@pytest.fixture(scope="module")
def design(oriented: Mission) -> GainDesign:
    return design_gains(oriented.formation, oriented.graph, norm_bound=oriented.norm_bound)


def rotation(angle_rad: float) -> np.ndarray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s], [s, c]])


def affine_map(law: FormationLaw, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """u(q) = M q + b of the (linear, free-scale) oriented term: M (2n, 2n), b (2n,)."""
    n = law.agent_count
    directions = np.tile(p, (n, 1))
    b = law.formation_term(np.zeros((n, 2)), directions).reshape(-1)
    columns = [
        law.formation_term(np.eye(2 * n)[k].reshape(n, 2), directions).reshape(-1) - b
        for k in range(2 * n)
    ]
    return np.stack(columns, axis=1), b


@pytest.mark.parametrize("p_angle_rad", [0.0, 0.7, -2.4])
def test_the_oriented_formation_is_the_only_equilibrium_up_to_translation(
    oriented: Mission, design: GainDesign, p_angle_rad: float
) -> None:
    # u = (A - k_o L (x) I2)(q - R q*): a symmetric negative semidefinite M whose kernel is
    # the two translations only, and u vanishes on R(p) q* (not on q* nor on a scaling).
    law = formation_law(oriented, design)
    p = np.array([np.cos(p_angle_rad), np.sin(p_angle_rad)])
    m, b = affine_map(law, p)
    np.testing.assert_allclose(m, m.T, atol=1e-12)
    eigenvalues = np.linalg.eigvalsh(m)
    assert np.all(eigenvalues < 1e-9)
    assert np.sum(np.abs(eigenvalues) < 1e-9) == 2
    n = oriented.agent_count
    translations = np.stack([np.tile([1.0, 0.0], n), np.tile([0.0, 1.0], n)], axis=1)
    np.testing.assert_allclose(m @ translations, 0.0, atol=1e-9)  # so ker M = translations
    q_star = oriented.formation.positions_m
    oriented_q = q_star @ rotation(p_angle_rad).T + np.array([123.0, -45.0])
    directions = np.tile(p, (n, 1))
    np.testing.assert_allclose(law.formation_term(oriented_q, directions), 0.0, atol=1e-9)
    wrong = q_star @ rotation(p_angle_rad + 0.5).T
    assert np.max(np.abs(law.formation_term(wrong, directions))) > 0.1
    scaled = 1.3 * q_star @ rotation(p_angle_rad).T
    assert np.max(np.abs(law.formation_term(scaled, directions))) > 0.1
    assert np.max(np.abs(b)) > 0  # the term's offset: R(p) q* enters as a constant


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    gain=st.floats(1e-3, 1e3),
    spread_m=st.floats(1.0, 1e5),
)
def test_commands_stay_within_the_dubins_limits(
    design: GainDesign, oriented: Mission, seed: int, gain: float, spread_m: float
) -> None:
    # (21) saturates the whole formation term, so any orientation gain and any state keeps
    # v in [v_min, v_max] and |omega| <= omega_max.
    rng = np.random.default_rng(seed)
    params = LawParameters(30.0, LIMITS, orientation=OrientationTerm(gain), turn_gain_rad_per_m=1)
    law = FormationLaw(design.gains, params, formation_m=oriented.formation.positions_m)
    n = law.agent_count
    poses = np.column_stack([rng.uniform(-spread_m, spread_m, (n, 2)), rng.uniform(-4, 4, n)])
    angles = rng.uniform(-np.pi, np.pi, n)
    commands = law.commands(poses, np.column_stack([np.cos(angles), np.sin(angles)]))
    assert np.all(commands[:, 0] >= LIMITS.v_min_m_s)
    assert np.all(commands[:, 0] <= LIMITS.v_max_m_s)
    assert np.all(np.abs(commands[:, 1]) <= LIMITS.omega_max_rad_s)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_on_board_law_equals_the_vectorised_one_in_any_frame(
    oriented: Mission, design: GainDesign, seed: int
) -> None:
    # Each agent has its own p (agents on different legs of a route) and its own frame.
    rng = np.random.default_rng(seed)
    law = formation_law(oriented, design)
    n = law.agent_count
    poses = np.column_stack([rng.uniform(-300, 300, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
    angles = rng.uniform(-np.pi, np.pi, n)
    p = np.column_stack([np.cos(angles), np.sin(angles)])
    expected = law.commands(poses, p)
    for i in range(n):
        rot = rotation(rng.uniform(-np.pi, np.pi))
        offset = rng.uniform(-1e3, 1e3, 2)
        gains = law.agent_gains(i)
        rel = ((poses[list(gains.neighbours), :2] - offset) @ rot) - ((poses[i, :2] - offset) @ rot)
        heading = np.array([np.cos(poses[i, 2]), np.sin(poses[i, 2])]) @ rot
        v, omega = agent_command(rel, heading, p[i] @ rot, gains, oriented.law)
        assert v == pytest.approx(expected[i, 0], abs=1e-9)
        assert omega == pytest.approx(expected[i, 1], abs=1e-9)
        # In the ENU frame itself the two evaluate the same numbers.
        rel_enu = poses[list(gains.neighbours), :2] - poses[i, :2]
        heading_enu = np.array([np.cos(poses[i, 2]), np.sin(poses[i, 2])])
        v, omega = agent_command(rel_enu, heading_enu, p[i], gains, oriented.law)
        assert (v, omega) == pytest.approx(tuple(expected[i]), abs=1e-12)


def test_rotate_to_direction_is_the_rotation_to_p() -> None:
    d = np.array([[1.0, 2.0], [-3.0, 0.5]])
    np.testing.assert_allclose(rotate_to_direction(d, [0.0, 1.0]), [[-2.0, 1.0], [-0.5, -3.0]])


def test_a_rotated_start_converges_to_the_oriented_formation(
    oriented: Mission, design: GainDesign
) -> None:
    # Start in formation but turned by 150 deg against p (east), heading east: the free
    # law stays rotated, the oriented one turns the formation to R(p) q* at scale 1.
    q = oriented.formation.positions_m @ rotation(np.deg2rad(150.0)).T
    start = np.column_stack([q, np.zeros(oriented.agent_count)])
    mission = dataclasses.replace(
        oriented,
        initial=dataclasses.replace(oriented.initial, poses=start),
        duration_s=200.0,
    )
    results = {}
    for name, orientation in (("free", None), ("oriented", oriented.law.orientation)):
        law = dataclasses.replace(mission.law, orientation=orientation)
        run = run_kinematic(dataclasses.replace(mission, law=law), design)
        r = run.result
        error = orientation_error_rad(r.poses[-1, :, :2], mission.formation, r.directions[-1])
        results[name] = (np.rad2deg(error), run.fit)
    free_error, _ = results["free"]
    oriented_error, oriented_fit = results["oriented"]
    assert abs(free_error[0]) == pytest.approx(150.0, abs=2.0)
    assert abs(oriented_error[0]) < 0.5
    assert oriented_fit.relative_error[-1] < 0.01
    assert oriented_fit.scale[-1] == pytest.approx(1.0, abs=0.01)


def test_orientation_error_is_the_rotation_against_p(oriented: Mission) -> None:
    q = oriented.formation.positions_m @ rotation(0.9).T + 50.0
    p = np.tile([np.cos(0.3), np.sin(0.3)], (oriented.agent_count, 1))
    error = orientation_error_rad(q, oriented.formation, p)
    np.testing.assert_allclose(error, [0.6], atol=1e-12)
    assert fit_formation(q, oriented.formation, True).rotation_rad == pytest.approx(0.9)


def test_the_oriented_law_refuses_per_flight_gain_scales(
    oriented: Mission, design: GainDesign
) -> None:
    with pytest.raises(ValueError, match="per-flight"):
        simulate_batch(
            formation_law(oriented, design),
            oriented.plan,
            oriented.initial.poses[None],
            1.0,
            0.1,
            gain_scales=[1.0],
        )


def write(tmp_path: Path, data: dict[str, Any]) -> Path:
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def oriented_data(path: Path = ORIENTED) -> dict[str, Any]:
    data = yaml.safe_load(path.read_text())
    assert isinstance(data, dict)
    return data


def test_oriented_missions_load() -> None:
    for path in (ORIENTED, ROUTE):
        mission = load_mission(path)
        assert mission.law.orientation == OrientationTerm(0.05)
    assert load_mission(MISSIONS_DIR / "j3cub-triangle.yaml").law.orientation is None


@pytest.mark.parametrize(
    ("orientation", "match"),
    [
        ({"gain_per_s": -1.0}, r"guidance\.orientation\.gain_per_s: must be positive"),
        ({"gain_per_s": 0.1, "gain": 1}, r"guidance\.orientation\.gain: unknown key"),
        ({}, r"guidance\.orientation\.gain_per_s: missing"),
    ],
)
def test_bad_orientation_is_named(tmp_path: Path, orientation: dict[str, Any], match: str) -> None:
    data = oriented_data()
    data["guidance"]["orientation"] = orientation
    with pytest.raises(MissionError, match=r"bad\.yaml: " + match):
        load_mission(write(tmp_path, data))


@pytest.mark.parametrize(
    ("waypoints", "match"),
    [
        # A 135 deg corner needs 160 m tan(67.5 deg) = 386 m of each leg it joins.
        ([[0, 0], [3000, 0], [3000, 300], [0, 0]], r"leg 1 \(waypoints 1 -> 2\): 300\.0 m long"),
        # The first leg carries only the turn at its end: 160 m for 90 deg.
        ([[0, 0], [100, 0], [100, 3000]], r"leg 0 \(waypoints 0 -> 1\): 100\.0 m long"),
        # A reversal can never be flown.
        ([[0, 0], [3000, 0], [0, 0]], r"leg 0 \(waypoints 0 -> 1\).*shorter than the inf m"),
    ],
)
def test_a_leg_shorter_than_its_turns_is_a_mission_error(
    tmp_path: Path, waypoints: list[list[float]], match: str
) -> None:
    data = oriented_data(ROUTE)
    data["guidance"]["waypoints_m"] = waypoints
    with pytest.raises(MissionError, match=r"bad\.yaml: guidance\.waypoints_m: " + match):
        load_mission(write(tmp_path, data))

"""The barrier point offset to the right (SafetyConfig.right_offset_m): closed-form
constraint, the head-on case the plain point cannot turn in, validation, the mission key."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from guidance.control_laws import DubinsLimits
from guidance.errors import MissionError
from guidance.mission import load_mission
from guidance.safety import SafetyConfig, SafetyConfigError, barrier_constraints, filter_command

MISSIONS = Path(__file__).resolve().parents[2] / "missions"
LIMITS = DubinsLimits(24.0, 38.0, 0.15)
PLAIN = SafetyConfig(30.0, 15.0, 0.3)
RIGHT = SafetyConfig(30.0, 15.0, 0.3, right_offset_m=15.0)


def test_the_constraint_in_closed_form() -> None:
    # Traffic 100 m ahead, 20 m left, coming at 30 m/s: d = (100 - l, 20 + s) = (85, 35).
    a, b, barrier = barrier_constraints([[100.0, 20.0]], [[-30.0, 0.0]], RIGHT)
    radius = 30.0 + math.hypot(15.0, 15.0)
    assert barrier[0] == pytest.approx(85.0**2 + 35.0**2 - radius**2)
    np.testing.assert_allclose(a[0], [2 * 85.0, 2 * (15.0 * 35.0 + 15.0 * 85.0)])
    assert b[0] == pytest.approx(2 * 85.0 * -30.0 + 0.3 * barrier[0])
    # With no offset it is the Robotarium's: [2 d_x, 2 l d_y], d = (85, 20).
    a0, _, _ = barrier_constraints([[100.0, 20.0]], [[-30.0, 0.0]], PLAIN)
    np.testing.assert_allclose(a0[0], [170.0, 2 * 15.0 * 20.0])


def test_a_barrier_that_holds_keeps_the_distance() -> None:
    """B >= 0 implies |q_j - q_i| >= D: on random points, no counterexample."""
    rng = np.random.default_rng(3)
    r = rng.uniform(-200.0, 200.0, (20_000, 2))
    _, _, barrier = barrier_constraints(r, np.zeros_like(r), RIGHT)
    assert np.all(np.linalg.norm(r[barrier >= 0], axis=1) >= RIGHT.distance_m)


def test_head_on_on_the_line_the_offset_point_turns_right() -> None:
    """Exactly head-on the plain point's turn coefficient is 0: it can only slow down. The
    offset point's is 2 s (l + d_x) > 0, so the least change includes a right turn."""
    plain = filter_command(30.0, 0.0, [[400.0, 0.0]], [[-30.0, 0.0]], PLAIN, LIMITS)
    right = filter_command(30.0, 0.0, [[400.0, 0.0]], [[-30.0, 0.0]], RIGHT, LIMITS)
    assert plain.feasible and right.feasible
    assert plain.turn_rate_rad_s == 0.0 and plain.speed_m_s < 30.0
    assert right.turn_rate_rad_s < 0.0  # ENU: negative is a right turn


@pytest.mark.parametrize("bad", [-1.0, math.inf, math.nan])
def test_the_offset_must_be_finite_and_not_negative(bad: float) -> None:
    with pytest.raises(SafetyConfigError, match=r"safety\.right_offset_m"):
        SafetyConfig(30.0, 15.0, 0.3, right_offset_m=bad)


def test_the_mission_key_is_optional_and_checked(tmp_path: Path) -> None:
    data = yaml.safe_load((MISSIONS / "j3cub-triangle.yaml").read_text())
    data["safety"] = {"distance_m": 30.0, "lookahead_m": 15.0, "gamma_per_s": 0.3}
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(data))
    assert load_mission(path).safety == PLAIN
    data["safety"]["right_offset_m"] = 15.0
    path.write_text(yaml.safe_dump(data))
    assert load_mission(path).safety == RIGHT
    data["safety"]["right_offset_m"] = -2.0
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(MissionError, match=r"s\.yaml: safety\.right_offset_m: must be >= 0"):
        load_mission(path)

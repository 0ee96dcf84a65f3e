"""The course barrier of the safety filter (guidance.safety, ``barrier: course``): its backup,
its derivative, the feasibility of its halves, encounters, the simulator, the node, the mission."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from guidance.control_laws import DubinsLimits
from guidance.errors import MissionError
from guidance.gain_cache import designed_gains
from guidance.mission import formation_law, load_mission
from guidance.safety import (
    COURSE_MARGIN_M,
    SafetyConfig,
    barrier_constraints,
    course_backup,
    filter_command,
    filter_fleet,
    turn_radius_m,
)
from guidance.simulator import simulate_batch
from tests.guidance.safety_scenes import decide_with_traffic, mission_with

MISSIONS = Path(__file__).resolve().parents[2] / "missions"
LIMITS = DubinsLimits(24.0, 38.0, 0.15)
COURSE = SafetyConfig(distance_m=30.0, gamma_per_s=8.0, barrier="course")


def _barrier(poses: np.ndarray, course: float) -> tuple[np.ndarray, np.ndarray, float]:
    """A (2,), b and H of poses[1] seen from poses[0] ([east, north, yaw] each), p at
    ``course`` (ENU angle)."""
    c, s = np.cos(poses[0, 2]), np.sin(poses[0, 2])
    rot = np.array([[c, s], [-s, c]])
    relative = rot @ (poses[1, :2] - poses[0, :2])
    velocity = rot @ np.array([np.cos(poses[1, 2]), np.sin(poses[1, 2])])
    a, b, h = barrier_constraints(
        relative[None], velocity[None], COURSE, LIMITS, np.asarray(course - poses[0, 2])
    )
    return a[0], b[0], float(h[0])


def _random_pair(rng: np.random.Generator) -> np.ndarray:
    return np.column_stack([rng.uniform(-300, 300, (2, 2)), rng.uniform(-np.pi, np.pi, 2)])


def test_the_backup_turns_onto_the_course_the_shorter_way_and_then_flies_straight() -> None:
    radius = turn_radius_m(LIMITS)
    quarter = math.pi / 2 / LIMITS.omega_max_rad_s
    tau = np.array([[0.0, quarter, quarter + 10.0]])
    # Heading east, course north: a left quarter circle, then 10 s north at v_min.
    shift, _, rate = course_backup(np.array([0.0]), np.array([math.pi / 2]), tau, LIMITS)
    assert shift[0] == pytest.approx([0.0, radius + 1j * radius, radius + 1j * (radius + 240.0)])
    assert rate[0] == pytest.approx(LIMITS.omega_max_rad_s)
    # Course south: the same turn to the right.
    shift, _, rate = course_backup(np.array([0.0]), np.array([-math.pi / 2]), tau, LIMITS)
    assert shift[0, 1] == pytest.approx(radius - 1j * radius)
    assert rate[0] == pytest.approx(-LIMITS.omega_max_rad_s)
    # On course: straight on.
    shift, sensitivity, rate = course_backup(np.array([0.3]), np.array([0.3]), tau, LIMITS)
    assert shift[0] == pytest.approx(24.0 * tau[0] * np.exp(0.3j))
    assert np.all(sensitivity == 0) and rate[0] == 0.0


def test_side_by_side_on_course_the_barrier_is_the_distance_beyond_d_and_its_margin() -> None:
    poses = np.array([[0.0, 0.0, 0.4], [0.0, 0.0, 0.4]])
    poses[1, :2] = 100.0 * np.array([-np.sin(0.4), np.cos(0.4)])  # 100 m to the left
    _, _, h = _barrier(poses, 0.4)
    assert COURSE.formation_clearance_m(LIMITS) == 30.0 + COURSE_MARGIN_M
    assert h == pytest.approx(100.0 - 30.0 - COURSE_MARGIN_M)


def test_the_barrier_is_the_closest_approach_of_the_two_backups() -> None:
    # Brute force: both backups flown on a fine time grid, their least distance.
    rng = np.random.default_rng(11)
    tau = np.linspace(0.0, math.pi / LIMITS.omega_max_rad_s, 20_001)[None]
    for _ in range(100):
        poses, course = _random_pair(rng), rng.uniform(-np.pi, np.pi)
        paths = [
            complex(x, y) + course_backup(np.array([yaw]), np.array([course]), tau, LIMITS)[0][0]
            for x, y, yaw in poses
        ]
        closest = np.min(np.abs(paths[1] - paths[0]))
        _, _, h = _barrier(poses, course)
        assert h + 30.0 + COURSE_MARGIN_M == pytest.approx(closest, abs=0.05)


def test_the_barrier_is_symmetric_and_its_halves_sum_to_its_derivative() -> None:
    # Two unicycles on random commands: H seen by i equals H seen by j, and the central
    # difference of H equals L_i(z_i) + L_j(z_j) = -(A_i z_i) - (A_j z_j). The barrier is a
    # least distance over the backups' times: where two local least distances are almost
    # equal the closest one can jump, so the derivative is checked where it is smooth.
    rng = np.random.default_rng(8)
    step = 1e-5
    errors = []
    for _ in range(300):
        poses, course = _random_pair(rng), rng.uniform(-np.pi, np.pi)
        z = np.column_stack([rng.uniform(24.0, 38.0, 2), rng.uniform(-0.15, 0.15, 2)])
        a_i, _, h_i = _barrier(poses, course)
        a_j, _, h_j = _barrier(poses[::-1], course)
        assert h_i == pytest.approx(h_j, abs=1e-6)
        moved = step * np.column_stack(
            [z[:, 0] * np.cos(poses[:, 2]), z[:, 0] * np.sin(poses[:, 2]), z[:, 1]]
        )
        rate = (_barrier(poses + moved, course)[2] - _barrier(poses - moved, course)[2]) / (
            2 * step
        )
        errors.append(abs(rate - (-(a_i @ z[0]) - (a_j @ z[1]))) / (1.0 + abs(rate)))
    assert np.median(errors) < 1e-6
    assert np.percentile(errors, 95) < 1e-3


def test_the_two_backups_together_never_decrease_the_barrier() -> None:
    # The feasibility of the halves: with both on their backups, dH/dt = L_i(b_i) + L_j(b_j)
    # >= 0 (the least distance over what is left of the backups can only grow), so each
    # UAV's backup meets its half L_i >= L_i(b_i) - gamma H / 2 whenever H >= 0.
    rng = np.random.default_rng(5)
    backups = []
    for _ in range(1000):
        poses, course = _random_pair(rng), rng.uniform(-np.pi, np.pi)
        sums = 0.0
        for first in (poses, poses[::-1]):
            a, b, h = _barrier(first, course)
            turn = np.angle(np.exp(1j * (course - first[0, 2])))
            backup = np.array([LIMITS.v_min_m_s, np.sign(turn) * LIMITS.omega_max_rad_s])
            sums += -(a @ backup)
            assert b - a @ backup == pytest.approx(0.5 * COURSE.gamma_per_s * h)
        backups.append(sums)
    assert np.min(backups) >= -1e-3 * LIMITS.v_min_m_s


def test_fleet_filter_equals_the_on_board_filter() -> None:
    rng = np.random.default_rng(3)
    q = rng.uniform(-150.0, 150.0, (2, 4, 2))
    yaw = rng.uniform(-np.pi, np.pi, (2, 4))
    courses = rng.uniform(-np.pi, np.pi, (2, 1)) * np.ones((2, 4))
    nominal = np.stack([rng.uniform(24, 38, (2, 4)), rng.uniform(-0.15, 0.15, (2, 4))], -1)
    speed = rng.uniform(24.0, 38.0, (2, 4))
    fleet, _ = filter_fleet(q, yaw, nominal, speed, COURSE, LIMITS, courses)
    for f in range(2):
        for i in range(4):
            others = [j for j in range(4) if j != i]
            c, s = np.cos(yaw[f, i]), np.sin(yaw[f, i])
            rot = np.array([[c, s], [-s, c]])
            rel = (q[f, others] - q[f, i]) @ rot.T
            heading = np.stack([np.cos(yaw[f, others]), np.sin(yaw[f, others])], -1)
            vel = (speed[f, others, None] * heading) @ rot.T
            one = filter_command(
                *nominal[f, i], rel, vel, COURSE, LIMITS, courses[f, i] - yaw[f, i]
            )
            assert fleet[f, i] == pytest.approx([one.speed_m_s, one.omega_enu_rad_s], abs=1e-9)


def test_the_course_is_given_to_the_course_barrier_and_only_to_it() -> None:
    relative, velocity = np.array([[100.0, 0.0]]), np.array([[-30.0, 0.0]])
    with pytest.raises(ValueError, match="course_rad"):
        barrier_constraints(relative, velocity, COURSE, LIMITS)
    with pytest.raises(ValueError, match="course_rad"):
        barrier_constraints(relative, velocity, SafetyConfig(30.0, 8.0), LIMITS, np.asarray(0.0))
    with pytest.raises(ValueError, match="batch shape"):
        barrier_constraints(relative, velocity, COURSE, LIMITS, np.zeros(3))


@pytest.mark.parametrize("encounter", ["head-on", "crossing", "overtaking", "converging"])
def test_two_unicycles_keep_the_safety_distance(encounter: str) -> None:
    # Without the filter they pass within D; with it they keep D. The course is north for
    # the head-on pair (flying east and west, so both must turn) and east otherwise.
    poses, course = {
        "head-on": (np.array([[0.0, 0.0, 0.0], [1500.0, 0.0, np.pi]]), np.pi / 2),
        "crossing": (np.array([[0.0, 0.0, 0.0], [600.0, -600.0, np.pi / 2]]), 0.0),
        "overtaking": (np.array([[0.0, 0.0, 0.0], [200.0, 0.0, 0.0]]), 0.0),
        "converging": (np.array([[0.0, 0.0, 0.0], [0.0, 400.0, 0.0]]), 0.0),
    }[encounter]
    turn = 0.15 if encounter == "converging" else 0.0
    nominal = np.array([[30.0, turn], [30.0, -turn]])
    if encounter == "overtaking":
        nominal[:, 0] = [38.0, 24.0]
    courses = np.full((1, 2), course)
    step = 0.02
    gaps = {}
    for on in (False, True):
        x = poses.copy()
        speed = nominal[:, 0].copy()
        gap = math.inf
        for _ in range(round(120.0 / step)):
            command = nominal[None]
            if on:
                command, _ = filter_fleet(
                    x[None, :, :2], x[None, :, 2], nominal[None], speed[None], COURSE, LIMITS,
                    courses,
                )  # fmt: skip
            assert np.all(np.isfinite(command))
            speed = command[0, :, 0]
            x = x + step * np.column_stack(
                [speed * np.cos(x[:, 2]), speed * np.sin(x[:, 2]), command[0, :, 1]]
            )
            gap = min(gap, float(np.linalg.norm(x[0, :2] - x[1, :2])))
        gaps[on] = gap
    assert gaps[False] < COURSE.distance_m
    assert gaps[True] >= COURSE.distance_m


def test_simulator_with_the_course_filter_keeps_the_triangle_apart(tmp_path: Path) -> None:
    mission = load_mission(MISSIONS / "j3cub-triangle.yaml")
    law = formation_law(mission, designed_gains(mission, tmp_path))
    x0 = mission.initial.poses[None]
    off = simulate_batch(law, mission.plan, x0, 120.0, 0.1)
    on = simulate_batch(law, mission.plan, x0, 120.0, 0.1, safety=COURSE)
    lowest = {}
    for label, flight in (("off", off), ("on", on)):
        q = flight.poses[0, :, :, :2]
        gaps = np.linalg.norm(q[:, :, None] - q[:, None], axis=-1) + np.eye(6) * 1e9
        lowest[label] = float(np.min(gaps))
    assert lowest["on"] >= COURSE.distance_m
    assert not np.array_equal(on.commands, off.commands)
    assert np.all(np.isfinite(on.commands))
    limits = mission.law.limits
    assert np.all(on.commands[..., 0] >= limits.v_min_m_s)
    assert np.all(np.abs(on.commands[..., 1]) <= limits.omega_max_rad_s)


def test_mission_course_barrier_is_parsed_and_its_errors_name_the_key(tmp_path: Path) -> None:
    safety = {"distance_m": 30.0, "gamma_per_s": 8.0, "barrier": "course"}
    assert load_mission(mission_with(tmp_path, safety)).safety == COURSE
    # The triangle's closest pair is 89.4 m: 89 m plus the 1 m margin does not fit.
    with pytest.raises(MissionError, match=r"safety\.distance_m.*course barrier's margin"):
        load_mission(mission_with(tmp_path, {**safety, "distance_m": 89.0}))
    with pytest.raises(MissionError, match=r"safety\.lookahead_m"):
        load_mission(mission_with(tmp_path, {**safety, "lookahead_m": 15.0}))


def test_node_filters_with_the_course_of_its_decision(tmp_path: Path) -> None:
    # Agent 0 flies east, the mission's course; agent 5 (not a neighbour) comes head-on 150 m
    # ahead: the filter changes the command.
    off, on = (decide_with_traffic(tmp_path, safety, 150.0, 10.0) for safety in (None, COURSE))
    assert not off.safety_modified and on.safety_modified
    assert on.direction_enu == pytest.approx((1.0, 0.0))
    assert (on.speed_m_s, on.omega_enu_rad_s) != (off.speed_m_s, off.omega_enu_rad_s)
    assert math.isfinite(on.speed_m_s) and math.isfinite(on.omega_enu_rad_s)

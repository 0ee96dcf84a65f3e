"""The course barrier of the safety filter (guidance.safety, ``barrier: course``): its backup,
its derivative, the feasibility of its halves, encounters, the simulator, the node, the mission."""

from __future__ import annotations

import dataclasses
import logging
import math
from pathlib import Path

import numpy as np
import pytest

from guidance.control_laws import DubinsLimits
from guidance.errors import MissionError
from guidance.gain_cache import designed_gains
from guidance.mission import formation_law, load_mission
from guidance.node import GuidanceNode, NeighbourReport, NodeConfig, OwnState
from guidance.safety import (
    COURSE_CAPTURE_RAD,
    COURSE_LONGEST_TURN_RAD,
    COURSE_MARGIN_M,
    SafetyConfig,
    barrier_constraints,
    course_backup,
    course_turn_signs,
    filter_command,
    filter_fleet,
)
from guidance.simulator import simulate_batch
from mavlink_bridge.companion.mission_config import safety_entry_rates
from tests.guidance.safety_scenes import decide_with_traffic, mission_with

MISSIONS = Path(__file__).resolve().parents[2] / "missions"
LIMITS = DubinsLimits(24.0, 38.0, 0.15)
COURSE = SafetyConfig(distance_m=30.0, gamma_per_s=8.0, barrier="course")


def _barrier(
    poses: np.ndarray, course: float, signs: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, float]:
    """A (2,), b and H of poses[1] seen from poses[0] ([east, north, yaw] each), p at
    ``course`` (ENU angle); ``signs`` (2,) the backups' latched ways of turn (None: the
    shorter ways)."""
    c, s = np.cos(poses[0, 2]), np.sin(poses[0, 2])
    rot = np.array([[c, s], [-s, c]])
    relative = rot @ (poses[1, :2] - poses[0, :2])
    velocity = rot @ np.array([np.cos(poses[1, 2]), np.sin(poses[1, 2])])
    turns = None if signs is None else (np.asarray(signs[0]), np.asarray(signs[1:]))
    a, b, h = barrier_constraints(
        relative[None], velocity[None], COURSE, LIMITS, np.asarray(course - poses[0, 2]), turns
    )
    return a[0], b[0], float(h[0])


def _random_pair(rng: np.random.Generator) -> np.ndarray:
    return np.column_stack([rng.uniform(-300, 300, (2, 2)), rng.uniform(-np.pi, np.pi, 2)])


def _random_signs(
    rng: np.random.Generator, poses: np.ndarray, course: float, latched: bool
) -> np.ndarray | None:
    """Ways of turn (2,) the latch could hold (a turn up to COURSE_LONGEST_TURN_RAD either
    way), or None for the shorter ways."""
    if not latched:
        return None
    delta = np.angle(np.exp(1j * (course - poses[:, 2])))
    signs = rng.choice([-1.0, 1.0], 2)
    too_long = np.mod(signs * delta, 2 * np.pi) > COURSE_LONGEST_TURN_RAD
    return np.where(too_long, -signs, signs)


def _flown_backup(heading: float, course: float, sign: float, tau: np.ndarray) -> np.ndarray:
    """The course backup's displacement at the times tau (K,), by RK4 of its policy
    omega = sign min(omega_max, k A) (A the angle left to turn that way) in 1 ms steps."""
    k = LIMITS.omega_max_rad_s / COURSE_CAPTURE_RAD

    def rate(theta: float) -> float:
        left = np.mod(sign * (course - theta), 2 * np.pi)
        left = 0.0 if left > 2 * np.pi - 1e-9 else left  # reached p from the turn's side
        return sign * min(LIMITS.omega_max_rad_s, k * left)

    step, theta, z, out = 1e-3, heading, 0j, []
    for n in range(round(tau[-1] / step) + 1):
        if np.any(np.isclose(n * step, tau)):
            out.append(z)
        k1 = rate(theta)
        k2 = rate(theta + 0.5 * step * k1)
        k3 = rate(theta + 0.5 * step * k2)
        k4 = rate(theta + step * k3)
        mid = theta + 0.25 * step * (k1 + k2)
        end = theta + step * (k1 + 2 * k2 + 2 * k3 + k4) / 6
        z += (
            LIMITS.v_min_m_s
            * step
            * (np.exp(1j * theta) + 4 * np.exp(1j * mid) + np.exp(1j * end))
            / 6
        )
        theta = end
    return np.array(out)


@pytest.mark.parametrize(
    ("heading", "course", "sign"),
    [
        (0.0, math.pi / 2, None),  # left, the shorter way: an arc, then the capture
        (0.0, -math.pi / 2, None),  # right
        (-0.1, math.pi / 2, -1.0),  # latched right: almost three quarters of a turn
        (0.3, 0.45, None),  # within the capture from the start
        (2.0, 2.0, 1.0),  # on course
    ],
)
def test_the_backup_flies_its_policy_and_its_sensitivity_is_its_derivative(
    heading: float, course: float, sign: float | None
) -> None:
    tau = np.array([0.5, 3.0, 10.0, 25.0, 40.0])
    ways = None if sign is None else np.array([sign])
    shift, sensitivity, rate = course_backup(
        np.array([heading]), np.array([course]), tau[None], LIMITS, ways
    )
    way = (
        sign
        if sign is not None
        else (1.0 if np.angle(np.exp(1j * (course - heading))) >= 0 else -1.0)
    )
    assert shift[0] == pytest.approx(_flown_backup(heading, course, way, tau), abs=1e-5)
    left = np.mod(way * (course - heading), 2 * np.pi)
    k = LIMITS.omega_max_rad_s / COURSE_CAPTURE_RAD
    assert rate[0] == pytest.approx(way * min(LIMITS.omega_max_rad_s, k * left))
    if heading != course:  # on course a latched way is one side of its change (the latch's)
        e = 1e-6
        ahead, behind = (
            course_backup(np.array([heading + d]), np.array([course]), tau[None], LIMITS, ways)[0]
            for d in (e, -e)
        )
        assert sensitivity[0] == pytest.approx((ahead - behind)[0] / (2 * e), abs=1e-4)
    else:  # first order on course: v_min / k (1 - e^{-k tau}) to the left
        expected = 1j * np.exp(1j * heading) * LIMITS.v_min_m_s / k * (1 - np.exp(-k * tau))
        assert sensitivity[0] == pytest.approx(expected)
    # Long after, the backup flies along p at v_min.
    late = course_backup(
        np.array([heading]), np.array([course]), np.array([[60.0, 61.0]]), LIMITS, ways
    )[0]
    assert (late[0, 1] - late[0, 0]) == pytest.approx(
        LIMITS.v_min_m_s * np.exp(1j * course), abs=1e-3
    )


def test_side_by_side_on_course_the_barrier_is_the_distance_beyond_d_and_its_margin() -> None:
    poses = np.array([[0.0, 0.0, 0.4], [0.0, 0.0, 0.4]])
    poses[1, :2] = 100.0 * np.array([-np.sin(0.4), np.cos(0.4)])  # 100 m to the left
    _, _, h = _barrier(poses, 0.4)
    assert COURSE.formation_clearance_m(LIMITS) == 30.0 + COURSE_MARGIN_M
    assert h == pytest.approx(100.0 - 30.0 - COURSE_MARGIN_M)


@pytest.mark.parametrize("latched", [False, True])
def test_the_barrier_is_the_closest_approach_of_the_two_backups(latched: bool) -> None:
    # Brute force: both backups flown on a fine time grid, their least distance.
    rng = np.random.default_rng(11)
    tau = np.linspace(0.0, COURSE_LONGEST_TURN_RAD / LIMITS.omega_max_rad_s + 20.0, 40_001)[None]
    for _ in range(100):
        poses, course = _random_pair(rng), rng.uniform(-np.pi, np.pi)
        signs = _random_signs(rng, poses, course, latched)
        paths = [
            complex(x, y)
            + course_backup(
                np.array([yaw]),
                np.array([course]),
                tau,
                LIMITS,
                None if signs is None else signs[k : k + 1],
            )[0][0]
            for k, (x, y, yaw) in enumerate(poses)
        ]
        closest = np.min(np.abs(paths[1] - paths[0]))
        _, _, h = _barrier(poses, course, signs)
        assert h + 30.0 + COURSE_MARGIN_M == pytest.approx(closest, abs=0.05)


@pytest.mark.parametrize("latched", [False, True])
def test_the_barrier_is_symmetric_and_its_halves_sum_to_its_derivative(latched: bool) -> None:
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
        signs = _random_signs(rng, poses, course, latched)
        flipped = None if signs is None else signs[::-1]
        a_i, _, h_i = _barrier(poses, course, signs)
        a_j, _, h_j = _barrier(poses[::-1], course, flipped)
        assert h_i == pytest.approx(h_j, abs=1e-6)
        moved = step * np.column_stack(
            [z[:, 0] * np.cos(poses[:, 2]), z[:, 0] * np.sin(poses[:, 2]), z[:, 1]]
        )
        ahead, behind = (_barrier(poses + k * moved, course, signs)[2] for k in (1, -1))
        rate = (ahead - behind) / (2 * step)
        errors.append(abs(rate - (-(a_i @ z[0]) - (a_j @ z[1]))) / (1.0 + abs(rate)))
    assert np.median(errors) < 1e-6
    assert np.percentile(errors, 95) < 1e-3


@pytest.mark.parametrize("latched", [False, True])
def test_the_two_backups_together_never_decrease_the_barrier(latched: bool) -> None:
    # The feasibility of the halves: with both on their backups, dH/dt = L_i(b_i) + L_j(b_j)
    # >= 0 (the least distance over what is left of the backups can only grow), so each
    # UAV's backup meets its half L_i >= L_i(b_i) - gamma H / 2 whenever H >= 0 (checked
    # there: where the backups nearly collide the distance has a kink).
    rng = np.random.default_rng(5)
    backups = []
    for _ in range(1000):
        poses, course = _random_pair(rng), rng.uniform(-np.pi, np.pi)
        signs = _random_signs(rng, poses, course, latched)
        sums = 0.0
        for first, ways in ((poses, signs), (poses[::-1], None if signs is None else signs[::-1])):
            a, b, h = _barrier(first, course, ways)
            own = None if ways is None else ways[:1]
            turn = course_backup(first[:1, 2], np.array([course]), np.zeros((1, 1)), LIMITS, own)[2]
            backup = np.array([LIMITS.v_min_m_s, turn[0]])
            sums += -(a @ backup)
            assert b - a @ backup == pytest.approx(0.5 * COURSE.gamma_per_s * h)
        if h >= 0:
            backups.append(sums)
    assert len(backups) > 500
    assert np.min(backups) >= -1e-3 * LIMITS.v_min_m_s


def _latch(poses: np.ndarray, signs: list[float], course: float = 0.0) -> np.ndarray:
    """course_turn_signs of one flight of poses (n, 3) latched at ``signs``."""
    return course_turn_signs(
        poses[None, :, :2],
        poses[None, :, 2],
        np.full((1, len(poses)), course),
        np.array([signs]),
        COURSE,
        LIMITS,
    )[0]


def test_the_latch_keeps_the_barrier_continuous_across_the_heading_opposite_p() -> None:
    # Course east; aircraft 0 heads west, 1 on course 500 m behind and 320 m south (where a
    # left backup turn of 0 ends). Across west, the shorter way flips and H jumps; a latched
    # way of turn moves H by little (as a turn of 1 degree moves the backup).
    other = [-500.0, -320.0, 0.0]
    eps = math.radians(0.5)
    before, after = (np.array([[0.0, 0.0, math.pi + k * eps], other]) for k in (-1, 1))
    shorter = [_barrier(poses, 0.0)[2] for poses in (before, after)]
    latched = [_barrier(poses, 0.0, np.array([-1.0, 1.0]))[2] for poses in (before, after)]
    assert abs(shorter[1] - shorter[0]) > 100.0
    assert abs(latched[1] - latched[0]) < 5.0


def test_the_latch_keeps_a_long_turn_while_the_shorter_one_would_break_the_barrier() -> None:
    # Aircraft 0 heads 5 degrees past west, latched right (a turn of 185 degrees); its
    # shorter, left turn would end close ahead of aircraft 1, on course: the latch holds.
    poses = np.array([[0.0, 0.0, math.radians(-175.0)], [-500.0, -320.0, 0.0]])
    left, right = (_barrier(poses, 0.0, np.array([k, 1.0]))[2] for k in (1.0, -1.0))
    assert left < 0 < right
    assert _latch(poses, [-1.0, 1.0]).tolist() == [-1.0, 1.0]
    # Alone, or with the other far off, it takes the shorter way at once.
    assert _latch(poses[:1], [-1.0]).tolist() == [1.0]
    far = poses.copy()
    far[1, :2] = [-400.0, -1500.0]
    assert _latch(far, [-1.0, 1.0]).tolist() == [1.0, 1.0]
    # Past COURSE_LONGEST_TURN_RAD (heading 80 degrees, a left turn of 280) it takes the
    # shorter way whatever H; short of it (100 degrees, a left turn of 260), it holds.
    beyond = poses.copy()
    beyond[0, 2] = math.radians(80.0)
    assert _latch(beyond, [1.0, 1.0])[0] == -1.0
    beyond[0, 2] = math.radians(100.0)
    beyond[1] = [-121.0, 188.0, 0.0]  # where the right turn ends, as 0 gets there
    assert _barrier(beyond, 0.0, np.array([-1.0, 1.0]))[2] < 0
    assert _latch(beyond, [1.0, 1.0])[0] == 1.0


def test_the_latch_starts_on_the_shorter_way_and_follows_it_across_the_course() -> None:
    poses = np.array([[0.0, 0.0, 0.5], [0.0, 200.0, -2.5]])
    assert _latch(poses, [0.0, 0.0]).tolist() == [-1.0, 1.0]
    # A heading just across p from a left latch (a left turn of almost 360 degrees) takes
    # the right one: on course either way is the same backup.
    poses[0, 2] = 0.01
    assert _latch(poses, [1.0, 1.0])[0] == -1.0


def _least_barrier(
    poses: np.ndarray, i: int, course: float, own: float, theirs: np.ndarray
) -> float:
    """The least barrier of aircraft i of poses (n, 3) against the others, one pair at a
    time, its backup turning the way ``own`` and the others' the ways ``theirs`` (n,)."""
    return min(
        _barrier(poses[[i, j]], course, np.array([own, theirs[j]]))[2]
        for j in range(len(poses))
        if j != i
    )


def test_the_fleet_latch_follows_its_rule_pair_by_pair_in_every_flight() -> None:
    # Several flights at once, crowded so that ways are kept and changed: each aircraft that
    # asks for the shorter way gets it exactly when the rule holds, by the pairs' barriers
    # one at a time (the latch computes only the rows of the aircraft asking, for all flights).
    rng = np.random.default_rng(8)
    flights, n = 4, 6
    q = rng.uniform(-120.0, 120.0, (flights, n, 2))
    yaw = rng.uniform(-np.pi, np.pi, (flights, n))
    courses = np.repeat(rng.uniform(-np.pi, np.pi, (flights, 1)), n, axis=1)
    signs = rng.choice([-1.0, 0.0, 1.0], (flights, n))
    result = course_turn_signs(q, yaw, courses, signs, COURSE, LIMITS)
    outcomes = {"kept": 0, "changed": 0}
    for f in range(flights):
        delta = np.angle(np.exp(1j * (courses[f] - yaw[f])))
        shorter = np.where(delta >= 0.0, 1.0, -1.0)
        long_way = np.mod(signs[f] * delta, 2.0 * np.pi) > COURSE_LONGEST_TURN_RAD
        latched = np.where((signs[f] == 0.0) | long_way, shorter, signs[f])
        poses = np.column_stack([q[f], yaw[f]])
        for i in range(n):
            if latched[i] == shorter[i]:
                assert result[f, i] == shorter[i]
                continue
            now = _least_barrier(poses, i, courses[f, 0], latched[i], latched)
            then = _least_barrier(poses, i, courses[f, 0], shorter[i], latched)
            changed = then >= min(now, 0.0)
            assert result[f, i] == (shorter[i] if changed else latched[i])
            outcomes["changed" if changed else "kept"] += 1
    assert outcomes["kept"] >= 2 and outcomes["changed"] >= 2, outcomes


@pytest.mark.parametrize("latched", [False, True])
def test_fleet_filter_equals_the_on_board_filter(latched: bool) -> None:
    rng = np.random.default_rng(3)
    q = rng.uniform(-150.0, 150.0, (2, 4, 2))
    yaw = rng.uniform(-np.pi, np.pi, (2, 4))
    courses = rng.uniform(-np.pi, np.pi, (2, 1)) * np.ones((2, 4))
    nominal = np.stack([rng.uniform(24, 38, (2, 4)), rng.uniform(-0.15, 0.15, (2, 4))], -1)
    speed = rng.uniform(24.0, 38.0, (2, 4))
    signs = rng.choice([-1.0, 1.0], (2, 4)) if latched else None
    fleet, _ = filter_fleet(q, yaw, nominal, speed, COURSE, LIMITS, courses, signs)
    for f in range(2):
        for i in range(4):
            others = [j for j in range(4) if j != i]
            c, s = np.cos(yaw[f, i]), np.sin(yaw[f, i])
            rot = np.array([[c, s], [-s, c]])
            rel = (q[f, others] - q[f, i]) @ rot.T
            heading = np.stack([np.cos(yaw[f, others]), np.sin(yaw[f, others])], -1)
            vel = (speed[f, others, None] * heading) @ rot.T
            turns = None if signs is None else (signs[f, i], signs[f, others])
            one = filter_command(
                *nominal[f, i], rel, vel, COURSE, LIMITS, courses[f, i] - yaw[f, i], turns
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
    step = 0.05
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


def test_the_latch_keeps_apart_a_triangle_start_that_the_shorter_way_lets_close(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Start 334 of bench_safety's triangle (seed 12): agent 3 heads 177 degrees from p
    # (east) and the law turns it through west. With the shorter way its backup flips there
    # and the pair (3, 5) closes to 24 m; latched, every pair keeps D.
    mission = load_mission(MISSIONS / "j3cub-triangle.yaml")
    law = formation_law(mission, designed_gains(mission, tmp_path))
    start = np.array(
        [
            [171.79, -204.34, 1.38],
            [223.49, 189.42, 1.85],
            [-210.25, -50.34, 1.3],
            [-67.7, 97.05, 3.09],
            [97.45, -21.76, 2.31],
            [-195.62, 176.47, -1.7],
        ]
    )
    lowest = {}
    for label in ("latched", "shorter"):
        if label == "shorter":
            monkeypatch.setattr(
                "guidance.simulator.course_turn_signs",
                lambda q, yaw, courses, signs, config, limits: np.where(
                    np.angle(np.exp(1j * (courses - yaw))) >= 0, 1.0, -1.0
                ),
            )
        flight = simulate_batch(law, mission.plan, start[None], 20.0, 0.1, safety=COURSE)
        q = flight.poses[0, :, :, :2]
        gaps = np.linalg.norm(q[:, :, None] - q[:, None], axis=-1) + np.eye(6) * 1e9
        lowest[label] = float(np.min(gaps))
    assert lowest["latched"] >= COURSE.distance_m
    assert lowest["shorter"] < COURSE.distance_m


def test_mission_course_barrier_is_parsed_and_its_errors_name_the_key(tmp_path: Path) -> None:
    safety = {"distance_m": 30.0, "gamma_per_s": 8.0, "barrier": "course"}
    assert load_mission(mission_with(tmp_path, safety)).safety == COURSE
    # The triangle's closest pair is 89.4 m: 89 m plus the 3 m margin does not fit.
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


def test_the_node_latches_its_way_of_turn_across_decisions(tmp_path: Path) -> None:
    # Agent 0 heads 179 then 181 degrees ENU (course east), traffic 500 m behind its turn
    # and 320 m south flying east: past west the shorter backup turn is left, into the
    # traffic. The node that saw the heading cross keeps its right turn (its command meets
    # that barrier); a fresh node at the second state takes the left one and must change it.
    mission = load_mission(MISSIONS / "j3cub-triangle.yaml")
    gains = formation_law(mission, designed_gains(mission, tmp_path)).agent_gains(0)
    lat0, lon0 = math.radians(-35.36), math.radians(149.16)
    metre = 1.0 / 6_371_000.0

    def place(east: float, north: float) -> tuple[float, float]:
        return lat0 + north * metre, lon0 + east * metre / math.cos(lat0)

    def observe(node: GuidanceNode, time_s: float, yaw_deg: float) -> None:
        yaw = math.radians(yaw_deg)
        node.observe_own(
            OwnState(time_s, lat0, lon0, 400.0, 30 * math.sin(yaw), 30 * math.cos(yaw),
                     math.pi / 2 - yaw)
        )  # fmt: skip
        for j in gains.neighbours:  # far off: only the traffic matters to the latch
            node.observe_neighbour(
                NeighbourReport(j, time_s, *place(0.0, 3000.0 + 200.0 * j), 400.0, 0.0, -30.0)
            )
        node.observe_neighbour(NeighbourReport(5, time_s, *place(-500.0, -320.0), 400.0, 0.0, 30.0))

    second = np.array([[0.0, 0.0, math.radians(181.0)], [-500.0, -320.0, 0.0]])
    left, right = (_barrier(second, 0.0, np.array([k, 1.0]))[2] for k in (1.0, -1.0))
    assert left < 0 < right
    config = NodeConfig(0, gains, mission.law, mission.plan, safety=COURSE)
    seen, fresh = GuidanceNode(config), GuidanceNode(config)
    observe(seen, 10.0, 179.0)
    seen.decide(10.0)
    assert seen._course_turns[None] == -1.0
    decisions = []
    for node in (seen, fresh):
        observe(node, 11.0, 181.0)
        decisions.append(node.decide(11.0))
    assert seen._course_turns[None] == -1.0 and fresh._course_turns[None] == 1.0
    assert not decisions[0].safety_modified and decisions[1].safety_modified
    assert decisions[0].omega_enu_rad_s != pytest.approx(decisions[1].omega_enu_rad_s)


def test_a_course_barrier_on_an_aircraft_is_warned_once_and_the_turning_circles_are_not(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    # j3cub-triangle flies J3Cub: the course barrier has no lead states there.
    caplog.set_level(logging.WARNING, logger="mavlink_bridge.companion.mission_config")
    safety = {"distance_m": 30.0, "gamma_per_s": 8.0}
    turning = load_mission(mission_with(tmp_path, safety))
    assert safety_entry_rates(turning) is not None
    course = dataclasses.replace(turning, name=f"course-{tmp_path.name}", safety=COURSE)
    for _ in range(2):
        assert safety_entry_rates(course) is None
    warned = [r.getMessage() for r in caplog.records]
    assert len(warned) == 1
    assert course.name in warned[0] and "safety.barrier 'course'" in warned[0]
    assert "turning_circle" in warned[0]

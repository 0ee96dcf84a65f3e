"""The safety filter (guidance.safety): analytic encounters, the QP's optimum, the limits,
no NaN; the filter in the unicycle simulator, in the node and in the mission file."""

from __future__ import annotations

import itertools
import logging
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from guidance.control_laws import DubinsLimits
from guidance.errors import MissionError
from guidance.gain_cache import designed_gains
from guidance.mission import formation_law, load_mission
from guidance.node import (
    SAFETY_WARNING_INTERVAL_S,
    GuidanceNode,
    NeighbourReport,
    NodeConfig,
    NodeConfigError,
    OwnState,
)
from guidance.safety import (
    EntryRates,
    SafetyConfig,
    SafetyConfigError,
    backup_lead,
    barrier_constraints,
    filter_command,
    filter_fleet,
    lead_geometry,
    solve_filter,
    turn_radius_m,
)
from guidance.simulator import simulate_batch
from tests.guidance.safety_scenes import decide_with_traffic, mission_with

MISSIONS = Path(__file__).resolve().parents[2] / "missions"
LIMITS = DubinsLimits(24.0, 38.0, 0.15)
CONFIG = SafetyConfig(distance_m=30.0, gamma_per_s=0.3, barrier="lookahead", lookahead_m=15.0)
"""The look-ahead barrier: the tests below the turning circles' are its."""
TURNING = SafetyConfig(distance_m=30.0, gamma_per_s=8.0)
ENTRY = EntryRates(acceleration_m_s2=0.6, turn_acceleration_rad_s2=0.15 / 1.75)
"""J3Cub's: 0.6 m/s^2, and 35 degrees of bank reached at 20 degrees/s."""


def _slacks(v: float, omega: float, relative: Any, velocity: Any) -> np.ndarray:
    a, b, _ = barrier_constraints(np.atleast_2d(relative), np.atleast_2d(velocity), CONFIG, LIMITS)
    return np.asarray(b - a @ np.array([v, omega]))


def test_far_traffic_leaves_the_command_unchanged_bit_for_bit() -> None:
    nominal = (31.234567, 0.0123456)
    out = filter_command(*nominal, [[800.0, 30.0]], [[-30.0, 0.0]], CONFIG, LIMITS)
    assert (out.speed_m_s, out.omega_enu_rad_s) == nominal
    assert not out.modified and out.feasible


def test_no_traffic_leaves_the_command_unchanged() -> None:
    out = filter_command(30.0, -0.1, np.zeros((0, 2)), np.zeros((0, 2)), CONFIG, LIMITS)
    assert (out.speed_m_s, out.omega_enu_rad_s, out.modified) == (30.0, -0.1, False)
    assert out.min_barrier == math.inf


def test_overtaking_a_slower_aircraft_slows_down_to_the_constraint() -> None:
    # Same heading, 70 m ahead, flying 24 m/s: with omega unchanged (d_y = 0) the only
    # modification is v, to the value where the constraint is active.
    out = filter_command(36.0, 0.0, [[70.0, 0.0]], [[24.0, 0.0]], CONFIG, LIMITS)
    dx = 70.0 - CONFIG.lookahead_m
    barrier = dx**2 - CONFIG.barrier_radius_m**2
    expected_v = (2 * dx * 24.0 + CONFIG.gamma_per_s * barrier) / (2 * dx)
    assert out.modified and out.feasible
    assert out.omega_enu_rad_s == 0.0
    assert out.speed_m_s == pytest.approx(expected_v, rel=1e-12)


def test_crossing_traffic_gets_the_least_change_that_meets_the_constraint() -> None:
    relative, velocity = [[225.0, 162.0]], [[0.0, -30.0]]  # from the left, crossing
    out = filter_command(30.0, 0.0, relative, velocity, CONFIG, LIMITS)
    assert out.modified and out.feasible
    assert _slacks(out.speed_m_s, out.omega_enu_rad_s, relative, velocity)[0] >= -1e-9
    # The optimum of the scaled QP against a fine brute-force search of the feasible box.
    v = np.linspace(24.0, 38.0, 701)
    w = np.linspace(-0.15, 0.15, 701)
    vv, ww = np.meshgrid(v, w, indexing="ij")
    a, b, _ = barrier_constraints(np.array(relative), np.array(velocity), CONFIG, LIMITS)
    ok = a[0, 0] * vv + a[0, 1] * ww <= b[0]
    cost = ((vv - 30.0) / 14.0) ** 2 + (ww / 0.3) ** 2
    best = np.min(np.where(ok, cost, np.inf))
    got = ((out.speed_m_s - 30.0) / 14.0) ** 2 + (out.omega_enu_rad_s / 0.3) ** 2
    assert got <= best + 1e-9
    assert got >= best - 1e-3  # the grid is 0.02 m/s by 0.0004 rad/s


def test_head_on_at_v_min_is_infeasible_and_turns_right_at_the_safest_command() -> None:
    # On the line of approach the turn rate drops out of the constraint and v >= v_min
    # cannot close the gap: the QP has no solution.
    out = filter_command(30.0, 0.0, [[150.0, 0.0]], [[-30.0, 0.0]], CONFIG, LIMITS)
    assert not out.feasible and out.modified
    assert out.speed_m_s == LIMITS.v_min_m_s
    assert out.omega_enu_rad_s == -LIMITS.omega_max_rad_s  # a right turn (ENU: negative)


def test_head_on_offset_at_long_range_is_feasible_by_turning() -> None:
    relative, velocity = [[400.0, 20.0]], [[-30.0, 0.0]]
    out = filter_command(30.0, 0.0, relative, velocity, CONFIG, LIMITS)
    assert out.feasible and out.modified
    assert _slacks(out.speed_m_s, out.omega_enu_rad_s, relative, velocity)[0] >= -1e-9
    assert out.omega_enu_rad_s < 0.0  # away from the traffic on the left


def test_commands_are_finite_and_within_the_dubins_limits_whatever_the_traffic() -> None:
    rng = np.random.default_rng(12)
    for _ in range(300):
        k = int(rng.integers(1, 8))
        relative = rng.uniform(-200.0, 200.0, (k, 2))
        velocity = rng.uniform(-40.0, 40.0, (k, 2))
        nominal = (rng.uniform(24.0, 38.0), rng.uniform(-0.15, 0.15))
        out = filter_command(*nominal, relative, velocity, CONFIG, LIMITS)
        assert math.isfinite(out.speed_m_s) and math.isfinite(out.omega_enu_rad_s)
        assert 24.0 <= out.speed_m_s <= 38.0 and abs(out.omega_enu_rad_s) <= 0.15
        if out.feasible:
            assert np.all(_slacks(out.speed_m_s, out.omega_enu_rad_s, relative, velocity) >= -1e-6)


def test_a_coincident_aircraft_gives_a_finite_command() -> None:
    out = filter_command(30.0, 0.0, [[15.0, 0.0]], [[0.0, 0.0]], CONFIG, LIMITS)
    assert math.isfinite(out.speed_m_s) and math.isfinite(out.omega_enu_rad_s)
    assert not out.feasible


@pytest.mark.parametrize("config", [CONFIG, TURNING], ids=["lookahead", "turning_circle"])
def test_fleet_filter_equals_the_on_board_filter(config: SafetyConfig) -> None:
    rng = np.random.default_rng(3)
    q = rng.uniform(-150.0, 150.0, (2, 4, 2))
    yaw = rng.uniform(-np.pi, np.pi, (2, 4))
    nominal = np.stack([rng.uniform(24, 38, (2, 4)), rng.uniform(-0.15, 0.15, (2, 4))], -1)
    speed = rng.uniform(24.0, 38.0, (2, 4))
    fleet, _ = filter_fleet(q, yaw, nominal, speed, config, LIMITS)
    for f in range(2):
        for i in range(4):
            others = [j for j in range(4) if j != i]
            c, s = np.cos(yaw[f, i]), np.sin(yaw[f, i])
            rot = np.array([[c, s], [-s, c]])
            rel = (q[f, others] - q[f, i]) @ rot.T
            vel = (speed[f, others, None] * np.stack([np.cos(yaw[f, others]),
                   np.sin(yaw[f, others])], -1)) @ rot.T  # fmt: skip
            one = filter_command(*nominal[f, i], rel, vel, config, LIMITS)
            assert fleet[f, i] == pytest.approx([one.speed_m_s, one.omega_enu_rad_s], abs=1e-9)


# The turning-circle barrier (the default).


def _turning(relative: Any, velocity: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return barrier_constraints(np.asarray(relative), np.asarray(velocity), TURNING, LIMITS)


def test_the_backup_turn_meets_every_turning_circle_constraint_with_a_non_negative_barrier() -> (
    None
):
    # The backup (v_min, a right turn at omega_max) has L_i(backup) on the right-hand side:
    # it meets its half exactly when H >= 0, whatever the geometry. This is the feasibility.
    rng = np.random.default_rng(5)
    relative = rng.uniform(-600.0, 600.0, (4000, 2))
    heading = rng.uniform(-np.pi, np.pi, 4000)
    velocity = 30.0 * np.stack([np.cos(heading), np.sin(heading)], -1)
    a, b, barrier = _turning(relative, velocity)
    backup = np.array([LIMITS.v_min_m_s, -LIMITS.omega_max_rad_s])
    slack = b - a @ backup
    assert np.count_nonzero(barrier >= 0) > 1000 and np.count_nonzero(barrier < 0) > 100
    assert np.all(slack[barrier >= 0] >= -1e-9)
    assert np.all(slack[barrier < 0] < 0)


def _frame(pose: np.ndarray, other: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The other's position and unit heading in pose's frame (x forward, y left)."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    rot = np.array([[c, s], [-s, c]])
    return rot @ (other[:2] - pose[:2]), rot @ np.array([np.cos(other[2]), np.sin(other[2])])


def test_the_turning_circle_barrier_is_symmetric_and_its_halves_sum_to_its_derivative() -> None:
    # Two unicycles on random commands: H seen by i equals H seen by j, and the finite
    # difference of H equals L_i(z_i) + L_j(z_j) = -(A_i z_i) - (A_j z_j).
    rng = np.random.default_rng(8)
    step = 1e-5
    for _ in range(200):
        poses = np.column_stack([rng.uniform(-300, 300, (2, 2)), rng.uniform(-np.pi, np.pi, 2)])
        z = np.column_stack([rng.uniform(24.0, 38.0, 2), rng.uniform(-0.15, 0.15, 2)])
        a_i, _, h_i = _turning(*(x[None] for x in _frame(poses[0], poses[1])))
        a_j, _, h_j = _turning(*(x[None] for x in _frame(poses[1], poses[0])))
        assert h_i[0] == pytest.approx(h_j[0], abs=1e-9)
        moved = poses + step * np.column_stack(
            [z[:, 0] * np.cos(poses[:, 2]), z[:, 0] * np.sin(poses[:, 2]), z[:, 1]]
        )
        back = poses - (moved - poses)
        _, _, h_plus = _turning(*(x[None] for x in _frame(moved[0], moved[1])))
        _, _, h_minus = _turning(*(x[None] for x in _frame(back[0], back[1])))
        rate = (h_plus[0] - h_minus[0]) / (2 * step)
        assert rate == pytest.approx(-(a_i[0] @ z[0]) - (a_j[0] @ z[1]), abs=1e-4)


def test_turning_circle_barrier_is_clearance_beyond_d_at_equal_headings() -> None:
    # Side by side, same heading: the circles are as far apart as the aircraft and
    # H = gap - R eps - D.
    _, _, barrier = _turning([[0.0, 100.0]], [[30.0, 0.0]])
    clearance = TURNING.formation_clearance_m(LIMITS)
    assert clearance == pytest.approx(30.0 + 160.0 * 0.1)
    assert barrier[0] == pytest.approx(100.0 - clearance)


def test_head_on_on_the_line_of_approach_is_feasible_with_turning_circles() -> None:
    # The encounter that leaves the look-ahead barrier without a command (above): the
    # turning circles hold a feasible command there (their barrier is still positive), and
    # turn right; the filter acts late at gamma 8 (at 160 m it leaves the command alone).
    far = filter_command(30.0, 0.0, [[160.0, 0.0]], [[-30.0, 0.0]], TURNING, LIMITS)
    assert not far.modified
    out = filter_command(30.0, 0.0, [[150.0, 0.0]], [[-30.0, 0.0]], TURNING, LIMITS)
    assert out.feasible and out.modified
    assert out.omega_enu_rad_s < 0.0
    assert out.min_barrier > 0.0


@pytest.mark.parametrize("encounter", ["head-on", "crossing", "overtaking", "converging"])
def test_two_unicycles_keep_the_safety_distance_with_turning_circles(encounter: str) -> None:
    # Flying straight at each other, or turning towards each other at omega_max: filter off
    # they pass within D, on they keep D. In discrete time (Euler, 0.02 s) H rides its
    # boundary and dips below 0 by O(step): the QP is infeasible only then (the guarantee
    # is feasibility while H >= 0), and the safest command brings H back.
    poses = {
        "head-on": np.array([[0.0, 0.0, 0.0], [1500.0, 0.0, np.pi]]),
        "crossing": np.array([[0.0, 0.0, 0.0], [600.0, -600.0, np.pi / 2]]),
        "overtaking": np.array([[0.0, 0.0, 0.0], [200.0, 0.0, 0.0]]),
        "converging": np.array([[0.0, 0.0, 0.0], [0.0, 400.0, 0.0]]),
    }[encounter]
    turn = 0.15 if encounter == "converging" else 0.0
    nominal = np.array([[30.0, turn], [30.0, -turn]])
    if encounter == "overtaking":
        nominal[:, 0] = [38.0, 24.0]
    step = 0.02
    gaps = {}
    lowest = math.inf
    for on in (False, True):
        x = poses.copy()
        speed = nominal[:, 0].copy()
        gap = math.inf
        for _ in range(round(120.0 / step)):
            command = nominal[None]
            if on:
                _, _, barrier = _turning(*(v[None] for v in _frame(x[0], x[1])))
                lowest = min(lowest, float(barrier[0]))
                command, infeasible = filter_fleet(
                    x[None, :, :2], x[None, :, 2], nominal[None], speed[None], TURNING, LIMITS
                )
                assert barrier[0] < 0 or not np.any(infeasible)
            speed = command[0, :, 0]
            x = x + step * np.column_stack(
                [speed * np.cos(x[:, 2]), speed * np.sin(x[:, 2]), command[0, :, 1]]
            )
            gap = min(gap, float(np.linalg.norm(x[0, :2] - x[1, :2])))
        gaps[on] = gap
    assert gaps[False] < TURNING.distance_m
    assert gaps[True] >= TURNING.distance_m
    assert lowest > -0.5  # m: O(step * speed) of discretisation, not a drift


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan])
def test_config_rejects_non_positive_values(bad: float) -> None:
    with pytest.raises(SafetyConfigError, match=r"safety\.distance_m"):
        SafetyConfig(bad, 0.3)


def _two_aircraft(encounter: str) -> np.ndarray:
    """Poses (2, 3) [east, north, yaw] of a two-aircraft encounter."""
    if encounter == "head-on":
        return np.array([[0.0, 0.0, 0.0], [1500.0, 10.0, np.pi]])
    if encounter == "crossing":
        return np.array([[0.0, 0.0, 0.0], [600.0, -600.0, np.pi / 2]])
    return np.array([[0.0, 0.0, 0.0], [150.0, 0.0, 0.0]])  # overtaking


@pytest.mark.parametrize("encounter", ["head-on", "crossing", "overtaking"])
def test_two_unicycles_keep_the_safety_distance(encounter: str) -> None:
    # Both fly straight (nominal v, omega = 0) at each other; filter off they pass within D
    # (or collide), on they keep D: both filter, each hearing the other.
    poses = _two_aircraft(encounter)
    nominal = np.array([[30.0, 0.0], [24.0 if encounter == "overtaking" else 30.0, 0.0]])
    step = 0.02
    gaps = {}
    for on in (False, True):
        x = poses.copy()
        speed = nominal[:, 0].copy()
        gap = np.inf
        for _ in range(round(90.0 / step)):
            command = nominal
            if on:
                command = filter_fleet(
                    x[None, :, :2], x[None, :, 2], nominal[None], speed[None], CONFIG, LIMITS
                )[0][0]
            assert np.all(np.isfinite(command))
            speed = command[:, 0]
            x = x + step * np.column_stack(
                [speed * np.cos(x[:, 2]), speed * np.sin(x[:, 2]), command[:, 1]]
            )
            gap = min(gap, float(np.linalg.norm(x[0, :2] - x[1, :2])))
        gaps[on] = gap
    assert gaps[False] < CONFIG.distance_m
    assert gaps[True] >= CONFIG.distance_m


def test_an_infeasible_filter_does_no_worse_than_the_backup_on_any_broken_constraint() -> None:
    # Two constraints that no command meets: the least violation alone is the middle of the
    # box's right edge, which breaks the first row by more than the backup (v_min, right
    # turn) does; with the backup it may not, and it is the backup itself here.
    a = np.array([[[1.0, 0.0], [-1.0, 0.0]]])
    b = np.array([[20.0, -39.0]])  # v <= 20 and v >= 39: neither within [24, 38]
    backup = np.array([[24.0, -0.15]])
    alone, _, feasible = solve_filter(np.array([[30.0, 0.0]]), a, b, LIMITS)
    held, _, _ = solve_filter(np.array([[30.0, 0.0]]), a, b, LIMITS, backup)
    assert not feasible[0]
    reach_alone, reach_backup, reach_held = (a[0] @ x for x in (alone[0], backup[0], held[0]))
    assert np.any(reach_alone > np.maximum(b[0], reach_backup))
    assert np.all(reach_held <= np.maximum(b[0], reach_backup) + 1e-9)
    assert held[0].tolist() == backup[0].tolist()


def test_a_grid_start_pressed_together_by_its_formation_keeps_the_safety_distance(
    tmp_path: Path,
) -> None:
    # Start 212 of bench_safety's j3cub-grid draw (feasible: every pair's barrier >= 0): its
    # formation settles, unfiltered, with its closest pair 43.8 m apart, inside the turning
    # circles' 46 m at equal headings, so the filter is infeasible for long stretches. With
    # the least violation as the fallback it closed to 26.5 m; the backup's rule holds D.
    mission = load_mission(MISSIONS / "j3cub-grid.yaml")
    law = formation_law(mission, designed_gains(mission, tmp_path))
    x0 = np.array(
        [
            [-204.18954880718331, 34.478570213303215, 0.5854296543974282],
            [69.97441765363607, 48.247615408516594, 1.4137121939368873],
            [-153.75985749126698, -149.93912388251366, 0.2928374587852667],
            [-108.88853258879078, 114.18483756526518, 1.5764154077704564],
            [33.34497433215131, -117.31376896768663, -0.06627605144014881],
            [-206.09084584657893, -110.69231026520887, -0.292900455487358],
            [259.5531112408851, -33.71601032411354, 0.8793353958364465],
            [-187.99058956470327, -259.047517889639, -0.24722655690409434],
            [226.74233444446645, -141.96470706325752, -0.30874144388574853],
        ]
    )
    for i, j in itertools.permutations(range(9), 2):
        relative, heading = _frame(x0[i], x0[j])
        assert _turning(relative[None], heading[None])[2][0] >= 0
    on = simulate_batch(law, mission.plan, x0[None], mission.duration_s, 0.1, safety=TURNING)
    q = on.poses[0, :, :, :2]
    gaps = np.linalg.norm(q[:, :, None] - q[:, None], axis=-1) + np.eye(9) * 1e9
    assert on.safety_infeasible_steps is not None and on.safety_infeasible_steps[0] > 100
    assert np.min(gaps) >= TURNING.distance_m


@pytest.mark.parametrize("config", [CONFIG, TURNING], ids=["lookahead", "turning_circle"])
def test_simulator_with_the_filter_keeps_the_triangle_apart(
    tmp_path: Path, config: SafetyConfig
) -> None:
    mission = load_mission(MISSIONS / "j3cub-triangle.yaml")
    law = formation_law(mission, designed_gains(mission, tmp_path))
    x0 = mission.initial.poses[None]
    on = simulate_batch(law, mission.plan, x0, 120.0, 0.1, safety=config)
    q = on.poses[0, :, :, :2]
    gaps = np.linalg.norm(q[:, :, None] - q[:, None], axis=-1) + np.eye(6) * 1e9
    assert np.min(gaps) >= config.distance_m
    assert np.all(np.isfinite(on.commands))
    assert on.safety_infeasible_steps is not None
    limits = mission.law.limits
    assert np.all(on.commands[..., 0] >= limits.v_min_m_s)
    assert np.all(np.abs(on.commands[..., 1]) <= limits.omega_max_rad_s)


def test_mission_safety_key_is_parsed(tmp_path: Path) -> None:
    safety = {"distance_m": 30.0, "lookahead_m": 15.0, "gamma_per_s": 0.3, "barrier": "lookahead"}
    assert load_mission(mission_with(tmp_path, safety)).safety == CONFIG
    default = load_mission(mission_with(tmp_path, {"distance_m": 30.0, "gamma_per_s": 8.0}))
    assert default.safety == TURNING
    assert load_mission(MISSIONS / "j3cub-triangle.yaml").safety is None


LOOK = {"distance_m": 30.0, "lookahead_m": 15.0, "gamma_per_s": 0.3, "barrier": "lookahead"}


@pytest.mark.parametrize(
    ("safety", "key"),
    [
        ({**LOOK, "distance_m": 120.0}, "safety.distance_m"),
        ({**LOOK, "distance_m": 60.0, "lookahead_m": 60.0}, "safety.lookahead_m"),
        ({**LOOK, "distance_m": 0.0}, "safety.distance_m"),
        ({"distance_m": 30.0, "lookahead_m": 15.0, "barrier": "lookahead"}, "safety.gamma_per_s"),
        ({**LOOK, "horizon": 1}, "horizon"),
        ({"distance_m": 30.0, "gamma_per_s": 8.0, "lookahead_m": 15.0}, "safety.lookahead_m"),
        ({"distance_m": 30.0, "gamma_per_s": 8.0, "barrier": "cone"}, "safety.barrier"),
        ({"distance_m": 30.0, "gamma_per_s": 8.0, "barrier": "lookahead"}, "safety.lookahead_m"),
        # The triangle's closest pair is 89.4 m; 80 m + R eps (16 m) does not fit.
        ({"distance_m": 80.0, "gamma_per_s": 8.0}, "safety.distance_m"),
    ],
)
def test_mission_safety_errors_name_the_key(tmp_path: Path, safety: Any, key: str) -> None:
    with pytest.raises(MissionError, match=key.replace(".", r"\.")):
        load_mission(mission_with(tmp_path, safety))


def test_node_filters_against_traffic_that_is_not_a_neighbour(tmp_path: Path) -> None:
    off, on = (decide_with_traffic(tmp_path, safety, 150.0, 0.0) for safety in (None, CONFIG))
    assert not off.safety_modified and on.safety_modified
    assert (on.speed_m_s, on.omega_enu_rad_s) != (off.speed_m_s, off.omega_enu_rad_s)
    assert on.speed_m_s == LIMITS.v_min_m_s


@pytest.mark.parametrize(
    ("speed", "omega"), [(24.0, -0.15), (24.0, 0.0), (30.0, 0.0), (38.0, 0.15), (36.0, -0.1)]
)
def test_the_lead_state_flies_the_circle_of_a_rate_limited_entry(
    speed: float, omega: float
) -> None:
    # A unicycle whose speed and turn rate move towards the backup at ENTRY's rates, flown
    # until both are there: its circle and phase must be those of the lead state's instant
    # backup (the lead at offset, heading turned, from the start at the origin heading east).
    x, y, yaw, v, w, dt = 0.0, 0.0, 0.0, speed, omega, 0.002
    steps = int(40.0 / dt)
    for _ in range(steps):
        v = max(LIMITS.v_min_m_s, v - ENTRY.acceleration_m_s2 * dt)
        w = max(-LIMITS.omega_max_rad_s, w - ENTRY.turn_acceleration_rad_s2 * dt)
        x, y, yaw = x + v * math.cos(yaw) * dt, y + v * math.sin(yaw) * dt, yaw + w * dt
    radius = turn_radius_m(LIMITS)
    offset, heading = backup_lead(speed, omega, LIMITS, ENTRY)
    centre = (x + radius * math.sin(yaw), y - radius * math.cos(yaw))
    lead_centre = (offset[0] + radius * math.sin(heading), offset[1] - radius * math.cos(heading))
    assert math.dist(centre, lead_centre) < 0.5
    phase = math.remainder(yaw + LIMITS.omega_max_rad_s * steps * dt - float(heading), math.tau)
    assert abs(phase) < 1e-3
    if (speed, omega) == (24.0, -0.15):
        assert np.all(offset == 0.0) and heading == 0.0  # already in the backup: no lead


def test_the_barrier_of_lead_states_is_the_same_seen_from_either_aircraft() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = rng.uniform(-300.0, 300.0, (2, 2))
        yaw = rng.uniform(-np.pi, np.pi, 2)
        speed = rng.uniform(24.0, 38.0, 2)
        omega = rng.uniform(-0.15, 0.15, 2)
        seen = []
        for me, other in ((0, 1), (1, 0)):
            c, s = math.cos(yaw[me]), math.sin(yaw[me])
            d = q[other] - q[me]
            relative = np.array([[c * d[0] + s * d[1], -s * d[0] + c * d[1]]])
            dyaw = yaw[other] - yaw[me]
            velocity = speed[other] * np.array([[math.cos(dyaw), math.sin(dyaw)]])
            lead_r, lead_v = lead_geometry(
                relative, velocity, speed[me], omega[me], omega[other : other + 1], LIMITS, ENTRY
            )
            seen.append(barrier_constraints(lead_r, lead_v, TURNING, LIMITS)[2][0])
        assert seen[0] == pytest.approx(seen[1], abs=1e-9)


def test_lead_states_see_a_pair_the_instant_barrier_calls_safe_as_unsafe() -> None:
    # Both wings level at 38 m/s, the other 420 m ahead crossing to the right: the instant
    # backup (at v_min at once) clears by 48 m, the one they can fly (23 s to slow down,
    # 1.75 s to roll in) does not.
    relative, velocity = np.array([[420.0, 0.0]]), np.array([[0.0, -38.0]])
    instant = barrier_constraints(relative, velocity, TURNING, LIMITS)[2][0]
    lead_r, lead_v = lead_geometry(relative, velocity, 38.0, 0.0, np.zeros(1), LIMITS, ENTRY)
    lead = barrier_constraints(lead_r, lead_v, TURNING, LIMITS)[2][0]
    assert instant > 0.0 > lead


def test_entry_rates_need_the_turning_circle_filter(tmp_path: Path) -> None:
    mission = load_mission(MISSIONS / "j3cub-triangle.yaml")
    gains = formation_law(mission, designed_gains(mission, tmp_path)).agent_gains(0)
    for safety in (None, CONFIG):
        with pytest.raises(NodeConfigError, match="safety_entry"):
            NodeConfig(0, gains, mission.law, mission.plan, safety=safety, safety_entry=ENTRY)
    with pytest.raises(SafetyConfigError, match="acceleration_m_s2"):
        EntryRates(0.0, 0.1)


def test_node_with_entry_rates_filters_against_the_lead_states(tmp_path: Path) -> None:
    # The crossing above, flown by the node: east at 38 m/s, traffic 420 m ahead flying
    # south at 38 m/s. The instant barrier alone leaves the command; the lead states' not.
    mission = load_mission(MISSIONS / "j3cub-triangle.yaml")
    gains = formation_law(mission, designed_gains(mission, tmp_path)).agent_gains(0)
    lat0, lon0 = math.radians(-35.36), math.radians(149.16)
    east_of = lon0 + 420.0 / 6_371_000.0 / math.cos(lat0)
    decisions = []
    for entry in (None, ENTRY):
        config = NodeConfig(0, gains, mission.law, mission.plan, safety=TURNING, safety_entry=entry)
        node = GuidanceNode(config)
        node.observe_own(OwnState(10.0, lat0, lon0, 400.0, 0.0, 38.0, math.pi / 2))
        node.observe_neighbour(NeighbourReport(5, 10.0, lat0, east_of, 400.0, -38.0, 0.0))
        decisions.append(node.decide(10.0))
    instant, lead = decisions
    assert instant.safety_feasible and not instant.safety_modified
    assert lead.safety_modified


def test_an_encounter_that_flips_in_and_out_of_feasibility_warns_once_per_interval(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    # Traffic head-on 40 m ahead (every barrier broken: infeasible) at every other decision,
    # 2 km ahead (feasible) in between: one warning per SAFETY_WARNING_INTERVAL_S, which
    # counts the infeasible decisions it stands for; never a NaN command.
    mission = load_mission(MISSIONS / "j3cub-triangle.yaml")
    gains = formation_law(mission, designed_gains(mission, tmp_path)).agent_gains(0)
    node = GuidanceNode(NodeConfig(0, gains, mission.law, mission.plan, safety=TURNING))
    lat0, lon0 = math.radians(-35.36), math.radians(149.16)
    metre = 1.0 / 6_371_000.0 / math.cos(lat0)
    feasible = []
    caplog.set_level(logging.WARNING, logger="guidance.node")
    interval = SAFETY_WARNING_INTERVAL_S
    steps = round(1.5 * interval / 0.1)  # from 10 s to one and a half intervals later
    for k in range(steps + 1):
        t = 10.0 + 0.1 * k
        ahead_m = 40.0 if k % 2 == 0 else 2000.0
        node.observe_own(OwnState(t, lat0, lon0, 400.0, 0.0, 30.0, math.pi / 2))
        node.observe_neighbour(
            NeighbourReport(5, t, lat0, lon0 + ahead_m * metre, 400.0, -30.0, 0.0)
        )
        decision = node.decide(t)
        assert math.isfinite(decision.speed_m_s) and math.isfinite(decision.omega_enu_rad_s)
        feasible.append(decision.safety_feasible)
    assert feasible[::2] == [False] * (steps // 2 + 1) and all(feasible[1::2])
    warnings = [r.getMessage() for r in caplog.records if "infeasible" in r.getMessage()]
    assert len(warnings) == 2  # at 10.0 s and one interval later
    assert warnings[0].startswith("agent 0: safety filter infeasible at t = 10.00 s")
    since = round(interval / 0.2)  # infeasible decisions 0.2 s apart
    assert f"({since} infeasible decisions since the last warning)" in warnings[1]
    assert f"t = {10.0 + interval:.2f} s" in warnings[1]

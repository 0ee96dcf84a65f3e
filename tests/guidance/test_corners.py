"""Routes flown as one formation through their corners: ``guidance.corner: fillet``.

The fillet's geometry against its closed form, the reference point every agent of a
converged formation estimates (the same one, so all turn p at the same place), the
feed-forward of the rigid turn shared by the on-board and the vectorised law, the
load-time errors, and a unicycle flight through the 90 deg corner against the step corner.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from guidance.control_laws import (
    DubinsLimits,
    FeedForward,
    LawParameters,
    OrientationTerm,
    agent_command,
    rotate_to_direction,
)
from guidance.errors import MissionError
from guidance.frames import enu_m_to_geodetic, enu_yaw_rad_to_compass_rad
from guidance.gain_cache import designed_gains
from guidance.gain_design import design_gains
from guidance.kinematic_run import run_kinematic
from guidance.mission import Mission, formation_law, load_mission
from guidance.navigation import (
    RIGID_TURN_MARGIN,
    CornerFillet,
    DirectionPlan,
    RouteState,
    rigid_turn_rate_bound_rad_s,
)
from guidance.node import GuidanceNode, NodeConfig, OwnState
from tests.conftest import MISSIONS_DIR

STEP = MISSIONS_DIR / "j3cub-triangle-oriented-route.yaml"
FILLET = MISSIONS_DIR / "j3cub-triangle-oriented-route-fillet.yaml"
SHAPES = MISSIONS_DIR / "j3cub-triangle-shapes.yaml"


@pytest.fixture(scope="module")
def fillet() -> Mission:
    return load_mission(FILLET)


def rotation(angle_rad: float) -> np.ndarray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s], [s, c]])


def single_point_plan(
    waypoints: list[list[float]],
    rate_rad_s: float = 0.05,
    speed_m_s: float = 30.0,
    ramp_s: float = 0.0,
) -> DirectionPlan:
    """A filleted route for one agent at the reference point (offset 0)."""
    fillet = CornerFillet(rate_rad_s, speed_m_s, np.zeros((1, 2)), ramp_s)
    return DirectionPlan.route(waypoints).with_fillet(fillet)


@pytest.mark.parametrize("turn_deg", [90.0, 135.0, -90.0, -135.0, 30.0])
def test_fillet_geometry_is_the_arc_tangent_to_both_legs(turn_deg: float) -> None:
    turn = math.radians(turn_deg)
    after = np.array([math.cos(turn), math.sin(turn)])
    corner_at = np.array([2000.0, 0.0])
    plan = single_point_plan([[0.0, 0.0], corner_at.tolist(), (corner_at + 5000 * after).tolist()])
    radius = 30.0 / 0.05  # c / omega_p
    assert plan.fillet is not None
    assert plan.fillet.radius_m == pytest.approx(600.0)
    (corner,) = plan.fillet_corners()
    tangent = radius * math.tan(0.5 * abs(turn))
    assert corner.turn_rad == pytest.approx(turn)
    assert corner.tangent_length_m == pytest.approx(tangent)
    np.testing.assert_allclose(corner.entry_m, corner_at - [tangent, 0.0], atol=1e-9)
    np.testing.assert_allclose(corner.exit_m, corner_at + tangent * after, atol=1e-9)
    # The centre is R to the turn's side of the entry, and as far from the exit.
    np.testing.assert_allclose(
        corner.centre_m, corner.entry_m + np.array([0.0, math.copysign(radius, turn)]), atol=1e-9
    )
    assert np.linalg.norm(corner.exit_m - corner.centre_m) == pytest.approx(radius)
    assert corner.arc_length_m == pytest.approx(radius * abs(turn))


def test_p_is_the_tangent_of_the_arc_and_turns_at_omega_p() -> None:
    # 90 deg left at (2000, 0), radius 600 m: the arc from (1400, 0) to (2000, 600).
    plan = single_point_plan([[0.0, 0.0], [2000.0, 0.0], [2000.0, 5000.0]])
    centre = np.array([1400.0, 600.0])
    state = plan.follow(np.array([[1300.0, 0.0]]), None)
    np.testing.assert_array_equal(state.directions, [[1.0, 0.0]])
    assert state.turn_rates_rad_s[0] == 0.0
    assert state.legs[0] == 0
    # On the entry line: on the arc, not yet turned.
    state = plan.follow(np.array([[1400.0, 0.0]]), state)
    np.testing.assert_array_equal(state.directions, [[1.0, 0.0]])
    assert state.segments[0] == 1 and state.turn_rates_rad_s[0] == 0.0
    for angle in (0.2, math.pi / 4, 1.3):
        # The reference point a quarter of the way round, half, ...: p at that angle.
        point = centre + 600.0 * np.array([math.sin(angle), -math.cos(angle)])
        state = plan.follow(point[None, :], state)
        np.testing.assert_allclose(state.directions[0], [math.cos(angle), math.sin(angle)])
        assert state.turn_rates_rad_s[0] == pytest.approx(0.05)
        assert state.legs[0] == 1
    state = plan.follow(np.array([[2000.0, 601.0]]), state)
    np.testing.assert_allclose(state.directions[0], [0.0, 1.0], atol=1e-15)
    assert state.turn_rates_rad_s[0] == 0.0
    assert state.segments[0] == 2


def test_the_rate_ramps_smoothly_to_omega_p_and_back() -> None:
    # 90 deg left, radius 600 m, omega_p 0.05 rad/s, a 10 s ramp: phi_r = 0.25 rad.
    plan = single_point_plan([[0.0, 0.0], [2000.0, 0.0], [2000.0, 5000.0]], ramp_s=10.0)
    (corner,) = plan.fillet_corners()
    assert corner.ramp_rad == pytest.approx(0.25)
    assert corner.reach_m == pytest.approx(600.0 + 600.0 * math.tan(0.25))
    phi = np.linspace(-0.5, math.pi / 2 + 0.5, 2001)
    g, slope = corner.turned(phi)
    assert g[0] == 0.0 and g[-1] == pytest.approx(math.pi / 2)
    # C1: g' is the slope (numerically), continuous, within [0, 1], 1 on the arc's middle.
    np.testing.assert_allclose(np.gradient(g, phi), slope, atol=2e-3)
    # (a linear ramp over 2 phi_r: at most dphi / (2 phi_r) per sample)
    assert np.max(np.abs(np.diff(slope))) <= (phi[1] - phi[0]) / 0.5 * (1 + 1e-9)
    assert np.all((slope >= 0) & (slope <= 1))
    middle = (phi > 0.25 + 1e-9) & (phi < math.pi / 2 - 0.25 - 1e-9)
    np.testing.assert_array_equal(slope[middle], 1.0)
    np.testing.assert_allclose(g[middle], phi[middle])
    # Flown as the reference point: p's rate rises from 0 to omega_p and falls back to 0.
    state = plan.follow(np.array([[0.0, 0.0]]), None)
    q = np.array([0.0, 0.0])
    rates = []
    for _ in range(1200):  # 120 s at 0.1 s along p at 30 m/s
        q = q + 3.0 * state.directions[0]
        state = plan.follow(q[None, :], state)
        rates.append(state.turn_rates_rad_s[0])
    assert state.segments[0] == 2
    np.testing.assert_allclose(state.directions[0], [0.0, 1.0], atol=1e-15)
    r = np.array(rates)
    assert r.max() == pytest.approx(0.05, rel=1e-3) and r.min() == 0.0
    assert np.max(np.abs(np.diff(r))) < 0.05 * 3.0 / (600.0 * 0.5) * 1.1  # ramped, no step


def test_the_rigid_turn_bound_is_the_inner_aircrafts_speed_margin(fillet: Mission) -> None:
    offsets = fillet.formation.positions_m - fillet.formation.positions_m.mean(axis=0)
    r_max = float(np.max(np.linalg.norm(offsets, axis=1)))
    assert r_max == pytest.approx(119.256, abs=1e-3)  # the leader, 119 m ahead of the centroid
    bound = rigid_turn_rate_bound_rad_s(offsets, 30.0, 24.0, 38.0, 0.15)
    assert bound == pytest.approx(6.0 / r_max)
    assert fillet.plan.fillet is not None
    assert fillet.plan.fillet.turn_rate_rad_s == pytest.approx(RIGID_TURN_MARGIN * bound)
    # Turning rigidly at the bound, every aircraft's speed |c p + omega J d| stays in limits.
    speeds = np.linalg.norm(np.array([30.0, 0.0]) + bound * offsets @ [[0, 1], [-1, 0]], axis=1)
    assert np.all(speeds >= 24.0 - 1e-9) and np.all(speeds <= 38.0 + 1e-9)


def converged_positions(mission: Mission, reference_m: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(n, 2) the formation at R(p) q* with its centroid at ``reference_m``."""
    q_star = mission.formation.positions_m
    return reference_m + rotate_to_direction(q_star - q_star.mean(axis=0), p)


def test_a_converged_formation_turns_p_together_and_the_step_corner_does_not(
    fillet: Mission,
) -> None:
    plan = fillet.plan
    n = fillet.agent_count
    (first, _) = plan.fillet_corners()
    east = np.array([1.0, 0.0])
    state: RouteState | None = None
    # The formation at R(p) q* for the p its agents hold: the centroid before the corner's
    # rate ramp, on it, then round the arc of the 90 deg corner.
    ramp_m = first.reach_m - first.tangent_length_m
    for along in (-ramp_m - 100.0, -ramp_m - 1.0, -ramp_m + 1.0, -100.0, 1.0):
        centroid = first.entry_m + along * east
        p = east if state is None else state.directions[0]
        state = plan.follow(converged_positions(fillet, centroid, p), state)
        assert len(set(state.segments.tolist())) == 1, state.segments
        np.testing.assert_allclose(state.directions, np.tile(state.directions[0], (n, 1)))
    assert state is not None and state.segments[0] == 1
    radius = plan.fillet.radius_m if plan.fillet else 0.0
    for angle in np.linspace(0.05, 1.5, 8):
        centroid = first.centre_m + radius * np.array([math.sin(angle), -math.cos(angle)])
        p = state.directions[0]
        state = plan.follow(converged_positions(fillet, centroid, p), state)
        # Every agent's estimate q_i - R(p) d_i is the centroid: one p, one rate.
        np.testing.assert_allclose(state.directions, np.tile(state.directions[0], (n, 1)))
        rates = state.turn_rates_rad_s
        np.testing.assert_allclose(rates, rates[0])
        assert 0.0 < rates[0] <= plan.fillet.turn_rate_rad_s  # type: ignore[union-attr]
    # The step corner at the same place: the leader takes the new leg 119 m before the
    # aircraft behind it, p differs across the formation by the corner's 90 deg.
    step = load_mission(STEP).plan
    corner = step.waypoints_m[1] if step.waypoints_m is not None else None
    assert corner is not None
    legs = step.follow(converged_positions(fillet, corner - [60.0, 0.0], east), None).legs
    assert set(legs.tolist()) == {0, 1}


def test_the_feed_forward_is_the_rigid_turns_velocity(fillet: Mission) -> None:
    plan = fillet.plan
    assert plan.fillet is not None
    (first, _) = plan.fillet_corners()
    centroid = first.entry_m + np.array([1.0, 0.0])
    state = plan.follow(converged_positions(fillet, centroid, np.array([1.0, 0.0])), None)
    omega = float(state.turn_rates_rad_s[0])  # on the rate ramp: 0 < omega < omega_p
    assert 0.0 < omega < plan.fillet.turn_rate_rad_s
    d = plan.fillet.reference_offsets_m
    expected = omega * rotate_to_direction(d, state.directions) @ np.array([[0, 1], [-1, 0]])
    np.testing.assert_allclose(state.feedforward_m_s, expected)
    # The inner (left) aircraft slows, the outer speeds up, by omega times their offset.
    speed = np.linalg.norm(30.0 * state.directions + state.feedforward_m_s, axis=1)
    np.testing.assert_allclose(
        speed[[5, 3]], np.hypot(30.0 - omega * d[[5, 3], 1], omega * d[[5, 3], 0])
    )
    assert speed[5] < 30.0 < speed[3]
    ff = state.feedforward()
    assert ff is not None and np.all(ff.turn_rate_rad_s == state.turn_rates_rad_s)
    assert load_mission(STEP).plan.follow(d, None).feedforward() is None


def test_on_board_law_with_feed_forward_equals_the_vectorised_one(fillet: Mission) -> None:
    design = design_gains(fillet.formation, fillet.graph, norm_bound=fillet.norm_bound)
    law = formation_law(fillet, design)
    rng = np.random.default_rng(3)
    n = fillet.agent_count
    poses = np.column_stack([rng.normal(0, 150, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
    p = np.tile([math.cos(0.7), math.sin(0.7)], (n, 1))
    ff = FeedForward(rng.normal(0, 4, (n, 2)), np.full(n, 0.04))
    vectorised = law.commands(poses, p, ff)
    for i in range(n):
        g = law.agent_gains(i)
        yaw = float(poses[i, 2])
        r = rotation(-yaw)  # into the agent's body frame
        rel = (poses[list(g.neighbours), :2] - poses[i, :2]) @ r.T
        local_ff = FeedForward(r @ ff.velocity_m_s[i], ff.turn_rate_rad_s[i])
        v, w = agent_command(rel, np.array([1.0, 0.0]), r @ p[i], g, law.params, local_ff)
        assert v == pytest.approx(vectorised[i, 0], abs=1e-9)
        assert w == pytest.approx(vectorised[i, 1], abs=1e-9)
    assert not np.allclose(vectorised, law.commands(poses, p))


@settings(max_examples=60, deadline=None)
@given(
    velocity=st.tuples(st.floats(-1e4, 1e4), st.floats(-1e4, 1e4)),
    rate=st.floats(-10.0, 10.0),
    heading=st.floats(-math.pi, math.pi),
)
def test_the_feed_forward_keeps_the_dubins_limits(
    velocity: tuple[float, float], rate: float, heading: float
) -> None:
    from guidance.control_laws import unicycle_command

    limits = DubinsLimits(24.0, 38.0, 0.15)
    params = LawParameters(30.0, limits, orientation=OrientationTerm(0.05))
    h = np.array([math.cos(heading), math.sin(heading)])
    v, w = unicycle_command(np.array(velocity), h, np.array([1.0, 0.0]), params, rate)
    assert limits.v_min_m_s <= float(v) <= limits.v_max_m_s
    assert abs(float(w)) <= limits.omega_max_rad_s


def corner_span(directions: np.ndarray, before: np.ndarray, after: np.ndarray) -> np.ndarray:
    """(T,) True from the first agent's p leaving ``before`` to the last one's on ``after``."""
    left = np.any(directions @ before < 1.0 - 1e-12, axis=1)
    arrived = np.all(directions @ after > 1.0 - 1e-12, axis=1)
    start = int(np.argmax(left))
    end = start + int(np.argmax(arrived[start:]))
    span = np.zeros(len(directions), dtype=bool)
    span[start : end + 1] = True
    return span


def test_a_unicycle_formation_turns_the_90_deg_corner_as_one(
    fillet: Mission, tmp_path: Path
) -> None:
    # Regression for the step corner: each aircraft took the new leg at the corner's line,
    # every one saturated omega_max and the formation error peaked at 72 % of its size.
    step = load_mission(STEP)
    design = designed_gains(step, tmp_path)
    peaks = {}
    for name, mission in (("step", step), ("fillet", fillet)):
        run = run_kinematic(dataclasses.replace(mission, duration_s=170.0), design)
        r = run.result
        span = corner_span(r.directions, np.array([1.0, 0.0]), np.array([0.0, 1.0]))
        # ... and 20 s after the last aircraft's p is on the new leg.
        span[np.argmax(span) :][: int(span.sum()) + 200] = True
        peaks[name] = float(np.max(run.fit.relative_error[span]))
        omega = np.abs(r.commands[span, :, 1])
        v = r.commands[span, :, 0]
        if name == "fillet":
            # No aircraft at a limit through the corner; the inner ones slowed, outer sped.
            # (measured: |omega| <= 0.051 rad/s, v from 26.3 to 33.8 m/s)
            assert np.max(omega) < 0.06
            assert 26.0 < np.min(v) < 28.0 and 32.0 < np.max(v) < 34.0
        else:
            assert np.max(omega) == pytest.approx(step.law.limits.omega_max_rad_s)
    # (measured: 72 % with the step, 0.70 % with the fillet)
    assert peaks["step"] > 0.5
    assert peaks["fillet"] < 0.01


def mission_data(path: Path = FILLET) -> dict[str, Any]:
    data = yaml.safe_load(path.read_text())
    assert isinstance(data, dict)
    return data


def write(tmp_path: Path, data: dict[str, Any]) -> Path:
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_the_fillet_mission_loads_and_the_step_stays_the_default() -> None:
    assert load_mission(STEP).plan.corner == "step"
    mission = load_mission(FILLET)
    assert mission.plan.corner == "fillet"
    data = mission_data()
    data["guidance"]["corner_turn_rate_rad_s"] = 0.03
    assert data["guidance"]["corner"] == "fillet"


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (
            {"corner_turn_rate_rad_s": 0.2},
            r"guidance\.corner_turn_rate_rad_s: 0\.2 rad/s exceeds limits\.omega_max_rad_s",
        ),
        (
            {"corner_turn_rate_rad_s": 0.06},
            r"guidance\.corner_turn_rate_rad_s: 0\.06 rad/s exceeds 0\.05031 rad/s, "
            r"the fastest rigid turn",
        ),
        ({"corner": "round"}, r"guidance\.corner: .*round"),
        (
            {"corner": "step", "corner_turn_rate_rad_s": 0.03},
            r"guidance\.corner_turn_rate_rad_s: corner_turn_rate_rad_s needs corner: fillet",
        ),
        ({"orientation": None}, r"guidance\.corner: a fillet needs guidance\.orientation"),
        ({"waypoints_m": None, "heading_deg": 90.0}, r"guidance\.corner: a fillet needs a route"),
        # 0.04 rad/s: radius 750 m, so the 90 deg corner's tangent takes 750 m of leg 0 ...
        (
            {
                "corner_turn_rate_rad_s": 0.04,
                "corner_ramp_s": 0.0,
                "waypoints_m": [[0, 0], [700, 0], [700, 5000]],
            },
            r"guidance\.waypoints_m: leg 0 \(waypoints 0 -> 1\): 700\.0 m long, shorter "
            r"than the 750\.0 m its fillets take",
        ),
        # ... and its 20 s rate ramp (phi_r = 0.4 rad) 750 tan(0.4) = 317.1 m more.
        (
            {"corner_turn_rate_rad_s": 0.04, "waypoints_m": [[0, 0], [1000, 0], [1000, 5000]]},
            r"guidance\.waypoints_m: leg 0 \(waypoints 0 -> 1\): 1000\.0 m long, shorter "
            r"than the 1067\.1 m its fillets take",
        ),
        ({"corner_ramp_s": -1.0}, r"guidance\.corner_ramp_s: must be >= 0, got -1"),
        (
            {"corner": "step", "corner_ramp_s": 5.0},
            r"guidance\.corner_ramp_s: corner_ramp_s needs corner: fillet",
        ),
    ],
)
def test_bad_fillets_are_named(tmp_path: Path, change: dict[str, Any], match: str) -> None:
    data = mission_data()
    data["guidance"].update(change)
    with pytest.raises(MissionError, match=r"bad\.yaml: " + match):
        load_mission(write(tmp_path, data))


def test_a_fillet_with_a_shape_sequence_is_refused(tmp_path: Path) -> None:
    data = mission_data(SHAPES)
    data["guidance"]["corner"] = "fillet"
    with pytest.raises(MissionError, match=r"bad\.yaml: shape_sequence: guidance\.corner: fillet"):
        load_mission(write(tmp_path, data))


def test_the_node_takes_p_and_the_feed_forward_from_the_same_function(
    fillet: Mission, tmp_path: Path
) -> None:
    law = formation_law(fillet, designed_gains(fillet, tmp_path))
    assert fillet.aircraft is not None
    origin = fillet.aircraft.origin
    agent = 5
    node = GuidanceNode(
        NodeConfig(agent, law.agent_gains(agent), fillet.law, fillet.plan, origin=origin)
    )
    (first, _) = fillet.plan.fillet_corners()
    state: RouteState | None = None
    p = np.array([1.0, 0.0])
    slowed = []
    for k, along in enumerate(np.linspace(-400.0, 900.0, 27)):
        if along < 0:
            centroid = first.entry_m + along * np.array([1.0, 0.0])
        else:
            angle = along / 745.356
            centroid = first.centre_m + 745.356 * np.array([math.sin(angle), -math.cos(angle)])
        q = converged_positions(fillet, centroid, p)
        state = fillet.plan.follow(q[agent][None, :], state, [agent])
        p = state.directions[0]
        lat, lon, alt = enu_m_to_geodetic(np.array([[*q[agent], 400.0]]), origin)
        yaw = math.atan2(p[1], p[0])
        own = OwnState(
            float(k), float(lat[0]), float(lon[0]), float(alt[0]), 30.0 * p[1], 30.0 * p[0],
            float(enu_yaw_rad_to_compass_rad(yaw)),
        )  # fmt: skip
        node.observe_own(own)
        decision = node.decide(float(k))
        assert decision.direction_enu is not None
        np.testing.assert_allclose(decision.direction_enu, p, atol=1e-9)
        # No neighbours heard: along p at c plus the rigid turn's feed-forward, which slows
        # this inner aircraft (agent 5, 89 m to the left) by omega d_y once p turns.
        ff = state.feedforward()
        assert ff is not None
        expected = 30.0 + float(p @ ff.velocity_m_s[0])
        assert decision.speed_m_s == pytest.approx(expected, abs=1e-6)
        slowed.append(30.0 - decision.speed_m_s)
    assert node.leg == 1
    assert max(slowed) == pytest.approx(fillet.plan.fillet.turn_rate_rad_s * 89.442719, rel=1e-3)  # type: ignore[union-attr]

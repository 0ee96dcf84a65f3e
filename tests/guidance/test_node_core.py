"""The guidance node's sans-I/O core on a fake clock: frames, prediction, staleness, rate."""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np
import pytest

from guidance.control_laws import FormationLaw
from guidance.frames import (
    GeodeticOrigin,
    enu_m_to_geodetic,
    enu_yaw_rad_to_compass_rad,
    unit_vector,
)
from guidance.gain_cache import designed_gains
from guidance.mission import Mission, formation_law, load_mission
from guidance.navigation import DirectionPlan
from guidance.node import (
    AutopilotClock,
    GuidanceNode,
    NeighbourReport,
    NodeConfig,
    NodeConfigError,
    ObservationError,
    OwnState,
    SteeringMode,
    relative_positions_in_own_frame,
)

MISSIONS = Path(__file__).resolve().parents[2] / "missions"
ORIGIN = GeodeticOrigin(math.radians(-35.363261), math.radians(149.165230), 0.0)
ALTITUDE_M = 400.0


@pytest.fixture(scope="module")
def mission() -> Mission:
    return load_mission(MISSIONS / "j3cub-triangle.yaml")


@pytest.fixture(scope="module")
def law(mission: Mission, tmp_path_factory: pytest.TempPathFactory) -> FormationLaw:
    return formation_law(mission, designed_gains(mission, tmp_path_factory.mktemp("gains")))


def _states(
    poses: np.ndarray, velocity_m_s: np.ndarray, time_s: float, origin: GeodeticOrigin
) -> list[OwnState]:
    """OwnStates at ENU poses (n, 3) [east, north, yaw] with ENU velocities (n, 2)."""
    enu = np.column_stack([poses[:, :2], np.full(len(poses), ALTITUDE_M)])
    lat, lon, alt = enu_m_to_geodetic(enu, origin)
    heading = enu_yaw_rad_to_compass_rad(poses[:, 2])
    return [
        OwnState(
            time_s,
            float(lat[k]),
            float(lon[k]),
            float(alt[k]),
            float(velocity_m_s[k, 1]),
            float(velocity_m_s[k, 0]),
            float(heading[k]),
        )
        for k in range(len(poses))
    ]


def _report(agent: int, state: OwnState) -> NeighbourReport:
    return NeighbourReport(
        agent,
        state.time_s,
        state.latitude_rad,
        state.longitude_rad,
        state.altitude_msl_m,
        state.velocity_north_m_s,
        state.velocity_east_m_s,
    )


def _node_command(
    law: FormationLaw,
    mission: Mission,
    agent: int,
    states: list[OwnState],
    plan: DirectionPlan | None = None,
) -> tuple[float, float]:
    config = NodeConfig(agent, law.agent_gains(agent), mission.law, plan or mission.plan)
    node = GuidanceNode(config)
    node.observe_own(states[agent])
    for j in config.gains.neighbours:
        node.observe_neighbour(_report(j, states[j]))
    decision = node.tick(states[agent].time_s)
    assert decision is not None and decision.mode is SteeringMode.FORMATION
    return decision.speed_m_s, decision.omega_enu_rad_s


def test_node_matches_the_vectorised_law_in_mission_enu(
    mission: Mission, law: FormationLaw
) -> None:
    """From geodetic observations alone, each node gives FormationLaw.commands' row."""
    poses = mission.initial.poses
    directions = np.broadcast_to(mission.plan.directions(np.zeros(6, dtype=np.int64)), (6, 2))
    expected = law.commands(poses, directions)
    states = _states(poses, np.zeros((6, 2)), 12.0, ORIGIN)
    for agent in range(mission.agent_count):
        v, omega = _node_command(law, mission, agent, states)
        # The tangent plane at the UAV and the mission's differ by far less than a metre
        # over the formation's few hundred metres: 1e-4 relative covers that.
        assert v == pytest.approx(expected[agent, 0], rel=1e-4, abs=1e-4)
        assert omega == pytest.approx(expected[agent, 1], rel=1e-3, abs=1e-5)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_node_command_is_independent_of_rotation_and_place(
    mission: Mission, law: FormationLaw, seed: int
) -> None:
    """Rotating the whole scene (poses and p) and moving it elsewhere on Earth changes
    nothing: only relative quantities in the UAV's own frame enter the law."""
    rng = np.random.default_rng(seed)
    poses = mission.initial.poses.copy()
    angle = rng.uniform(-np.pi, np.pi)
    c, s = np.cos(angle), np.sin(angle)
    rotated = poses.copy()
    rotated[:, 0] = c * poses[:, 0] - s * poses[:, 1]
    rotated[:, 1] = s * poses[:, 0] + c * poses[:, 1]
    rotated[:, 2] = poses[:, 2] + angle
    p = mission.plan.directions(np.zeros(1, dtype=np.int64))[0]
    p_rot = np.array([c * p[0] - s * p[1], s * p[0] + c * p[1]])
    elsewhere = GeodeticOrigin(
        math.radians(rng.uniform(-60, 60)), math.radians(rng.uniform(-180, 180))
    )
    before = _states(poses, np.zeros((6, 2)), 5.0, ORIGIN)
    after = _states(rotated, np.zeros((6, 2)), 5.0, elsewhere)
    for agent in range(mission.agent_count):
        v0, w0 = _node_command(law, mission, agent, before)
        v1, w1 = _node_command(law, mission, agent, after, DirectionPlan.constant(p_rot))
        assert v1 == pytest.approx(v0, rel=1e-4, abs=1e-4)
        assert w1 == pytest.approx(w0, rel=1e-3, abs=1e-5)


def test_neighbour_predicted_along_its_velocity() -> None:
    """Own UAV heading north at the origin; a neighbour 100 m east flying north at 10 m/s,
    reported 2 s before: 20 m ahead and 100 m to the right (own frame y is left)."""
    own = OwnState(10.0, ORIGIN.latitude_rad, ORIGIN.longitude_rad, ALTITUDE_M, 0.0, 0.0, 0.0)
    lat, lon, alt = enu_m_to_geodetic(np.array([100.0, 0.0, ALTITUDE_M]), ORIGIN)
    neighbour = NeighbourReport(1, 8.0, float(lat), float(lon), float(alt), 10.0, 0.0)
    rel = relative_positions_in_own_frame(own, [neighbour], 10.0)
    np.testing.assert_allclose(rel, [[20.0, -100.0]], atol=1e-3)


def test_own_position_predicted_to_the_tick() -> None:
    """A tick 1 s after the own report moves the UAV 30 m along its velocity (east)."""
    heading_east = math.pi / 2
    own = OwnState(
        0.0, ORIGIN.latitude_rad, ORIGIN.longitude_rad, ALTITUDE_M, 0.0, 30.0, heading_east
    )
    lat, lon, alt = enu_m_to_geodetic(np.array([100.0, 0.0, ALTITUDE_M]), ORIGIN)
    neighbour = NeighbourReport(1, 1.0, float(lat), float(lon), float(alt), 0.0, 0.0)
    rel = relative_positions_in_own_frame(own, [neighbour], 1.0)
    np.testing.assert_allclose(rel, [[70.0, 0.0]], atol=1e-3)


def _one_node(mission: Mission, law: FormationLaw, timeout_s: float = 3.0) -> GuidanceNode:
    return GuidanceNode(
        NodeConfig(0, law.agent_gains(0), mission.law, mission.plan, neighbour_timeout_s=timeout_s)
    )


def test_stale_neighbours_fly_along_p_at_c_and_resume(
    mission: Mission, law: FormationLaw, caplog: pytest.LogCaptureFixture
) -> None:
    node = _one_node(mission, law)
    states = _states(mission.initial.poses, np.zeros((6, 2)), 0.0, ORIGIN)
    p_yaw = math.atan2(*mission.plan.directions(np.zeros(1, dtype=np.int64))[0][::-1])
    aligned = _states(np.array([[0.0, 0.0, p_yaw]]), np.zeros((1, 2)), 0.0, ORIGIN)[0]
    caplog.set_level(logging.INFO, logger="guidance.node")
    node.observe_own(aligned)
    first = node.tick(0.0)
    assert first is not None and first.mode is SteeringMode.DIRECTION_ONLY
    assert set(first.stale_neighbours) == set(node.config.gains.neighbours)
    # Heading along p: v = c, no turn (the formation term is off).
    assert first.speed_m_s == pytest.approx(mission.law.speed_m_s)
    assert first.omega_enu_rad_s == pytest.approx(0.0, abs=1e-12)
    # Just started, nothing heard yet: the fallback, announced without a warning.
    assert "waiting for neighbours" in caplog.text
    assert not [r for r in caplog.records if r.levelno >= logging.WARNING]
    for j in node.config.gains.neighbours:
        node.observe_neighbour(_report(j, states[j]))

    def at(t: float) -> OwnState:
        return OwnState(**{**aligned.__dict__, "time_s": t})

    node.observe_own(at(0.1))
    resumed = node.tick(0.1)
    assert resumed is not None and resumed.mode is SteeringMode.FORMATION
    # 3.05 s after the reports (timeout 3 s): stale again, with a warning.
    node.observe_own(at(3.1))
    stale = node.tick(3.1)
    assert stale is not None and stale.mode is SteeringMode.DIRECTION_ONLY
    assert "flying along p at c with the formation term off" in caplog.text
    for j in node.config.gains.neighbours:
        node.observe_neighbour(
            NeighbourReport(**{**_report(j, states[j]).__dict__, "time_s": 3.15})
        )
    node.observe_own(at(3.2))
    back = node.tick(3.2)
    assert back is not None and back.mode is SteeringMode.FORMATION
    assert "formation term on" in caplog.text


def test_the_first_arrival_of_every_neighbour_is_logged_once(
    mission: Mission, law: FormationLaw, caplog: pytest.LogCaptureFixture
) -> None:
    # Issue 9: the node logged "neighbour data back" after a lapse but never the
    # neighbours' first arrival, so a start-up log could not show guidance had them.
    node = _one_node(mission, law)
    states = _states(mission.initial.poses, np.zeros((6, 2)), 0.0, ORIGIN)
    caplog.set_level(logging.INFO, logger="guidance.node")
    neighbours = sorted(node.config.gains.neighbours)
    assert len(neighbours) >= 2
    heard = "every neighbour heard"
    for j in neighbours[:-1]:
        node.observe_neighbour(_report(j, states[j]))
    assert heard not in caplog.text
    node.observe_neighbour(_report(neighbours[-1], states[neighbours[-1]]))
    (line,) = [r.getMessage() for r in caplog.records if heard in r.getMessage()]
    assert line == (
        f"agent 0: every neighbour heard ({', '.join(map(str, neighbours))}) at t = 0.00 s: "
        "formation term on"
    )
    for j in neighbours:  # later reports say nothing more
        node.observe_neighbour(NeighbourReport(**{**_report(j, states[j]).__dict__, "time_s": 1.0}))
    assert caplog.text.count(heard) == 1
    node.clock_restarted()  # a reboot forgets the neighbours: their return is logged again
    for j in neighbours:
        node.observe_neighbour(_report(j, states[j]))
    assert caplog.text.count(heard) == 2


def test_own_state_stale_stops_steering(mission: Mission, law: FormationLaw) -> None:
    node = _one_node(mission, law)
    assert node.decide(0.0).mode is SteeringMode.STOP  # nothing yet
    own = _states(mission.initial.poses[:1], np.zeros((1, 2)), 0.0, ORIGIN)[0]
    node.observe_own(own)
    assert node.decide(0.5).steering
    stop = node.decide(1.2)  # own_state_timeout_s = 1 s
    assert stop.mode is SteeringMode.STOP and not stop.steering
    assert math.isnan(stop.speed_m_s)


def test_decisions_on_a_fixed_grid_of_the_autopilot_clock(
    mission: Mission, law: FormationLaw
) -> None:
    node = _one_node(mission, law)
    node.observe_own(_states(mission.initial.poses[:1], np.zeros((1, 2)), 0.0, ORIGIN)[0])
    times = np.arange(0.0, 1.0 + 1e-9, 0.05)  # telemetry at 20 Hz
    decided = [t for t in times if node.tick(float(t)) is not None]
    np.testing.assert_allclose(decided, np.arange(0.0, 1.0 + 1e-9, 0.1), atol=1e-9)
    # Late by several periods: one decision, not a burst.
    assert node.tick(5.0) is not None
    assert node.tick(5.01) is None


def test_older_reports_are_ignored(mission: Mission, law: FormationLaw) -> None:
    node = _one_node(mission, law)
    own = _states(mission.initial.poses[:1], np.zeros((1, 2)), 2.0, ORIGIN)[0]
    node.observe_own(own)
    node.observe_own(OwnState(**{**own.__dict__, "time_s": 1.0, "heading_rad": 1.0}))
    assert node.own is own


def test_invalid_configuration_and_observations(mission: Mission, law: FormationLaw) -> None:
    with pytest.raises(NodeConfigError, match="rate_hz"):
        NodeConfig(0, law.agent_gains(0), mission.law, mission.plan, rate_hz=0.0)
    with pytest.raises(NodeConfigError, match="own neighbour"):
        NodeConfig(law.agent_gains(0).neighbours[0], law.agent_gains(0), mission.law, mission.plan)
    route = DirectionPlan.route(np.array([[0.0, 0.0], [1000.0, 0.0]]))
    with pytest.raises(NodeConfigError, match="origin"):
        NodeConfig(0, law.agent_gains(0), mission.law, route)
    with pytest.raises(ObservationError, match="latitude_rad"):
        OwnState(0.0, math.nan, 0.0, 0.0, 0.0, 0.0, 0.0)


def test_route_legs_change_from_the_own_position(mission: Mission, law: FormationLaw) -> None:
    route = DirectionPlan.route(np.array([[0.0, 0.0], [500.0, 0.0], [500.0, 500.0]]))
    node = GuidanceNode(NodeConfig(0, law.agent_gains(0), mission.law, route, origin=ORIGIN))
    before = _states(np.array([[400.0, 0.0, 0.0]]), np.zeros((1, 2)), 0.0, ORIGIN)[0]
    node.observe_own(before)
    node.tick(0.0)
    assert node.leg == 0
    after = _states(np.array([[510.0, 0.0, 0.0]]), np.zeros((1, 2)), 0.1, ORIGIN)[0]
    node.observe_own(after)
    decision = node.tick(0.1)
    assert node.leg == 1 and decision is not None
    # Heading east, p north: a left turn (positive omega).
    assert decision.omega_enu_rad_s > 0


def test_autopilot_clock_follows_a_speedup() -> None:
    clock = AutopilotClock()
    assert clock.now(0.0) is None
    for k in range(100):
        local = 1000.0 + 0.01 * k
        clock.observe(50.0 + 0.1 * k, local)  # 10x
    assert clock.rate == pytest.approx(10.0, rel=1e-6)
    assert clock.now(1000.99 + 0.5) == pytest.approx(50.0 + 9.9 + 5.0, rel=1e-6)
    assert unit_vector(0.0)[0] == 1.0


def test_after_a_clock_restart_the_new_clock_is_taken_at_once(
    mission: Mission, law: FormationLaw
) -> None:
    """The bug of issue 9: after an autopilot reboot the node dropped own states older than
    the last and its tick grid stayed on the old clock, so it was silent until the new
    clock passed the old one (812 s here)."""
    node = _one_node(mission, law)
    old = _states(mission.initial.poses[:1], np.zeros((1, 2)), 812.3, ORIGIN)[0]
    node.observe_own(old)
    assert node.tick(812.3) is not None
    new = OwnState(**{**old.__dict__, "time_s": 4.1})
    node.observe_own(new)
    assert node.own is old and node.tick(4.1) is None  # what the node did without being told
    node.clock_restarted()
    assert node.own is None
    node.observe_own(new)
    assert node.own is new
    decision = node.tick(4.1)
    assert decision is not None and decision.steering
    assert node.tick(4.15) is None and node.tick(4.2) is not None  # the grid on the new clock


def test_a_grid_run_ahead_of_the_autopilot_clock_starts_again_on_request(
    mission: Mission, law: FormationLaw
) -> None:
    """The restart race of issue 15: while a killed SITL was silent, the link ticked on
    the autopilot clock extrapolated at the speed-up (stop decisions, own state stale), so
    the grid ran ahead; the restarted SITL's clock came back less than REBOOT_BACKSTEP_S
    behind the old one or past it (no reboot seen) and the node stayed silent, its
    aircraft failing safe, until the new clock reached the grid. The link now restarts
    the grid at the first own state after such ticks."""
    node = _one_node(mission, law)
    old = _states(mission.initial.poses[:1], np.zeros((1, 2)), 12.0, ORIGIN)[0]
    node.observe_own(old)
    assert node.tick(12.0) is not None
    ticks = [node.tick(12.0 + 0.1 * k) for k in range(1, 200)]  # 20 s, no own state
    assert all(t is not None for t in ticks) and not any(t.steering for t in ticks[10:] if t)
    fresh = OwnState(**{**old.__dict__, "time_s": 12.05})
    assert node.observe_own(fresh)
    assert not node.due(12.05)  # silent until 32 s of the autopilot clock
    node.restart_grid()
    decision = node.tick(12.05)
    assert decision is not None and decision.steering
    assert node.tick(12.1) is None and node.tick(12.15) is not None  # the grid from 12.05


def test_a_late_report_does_not_set_the_autopilot_clock_back() -> None:
    """The bug of issue 15: the clock followed the last report to arrive, so a report that
    a jittery link delivered late (200 ms here) set it back, and ticks taken on it fell
    behind the own states."""
    clock = AutopilotClock()
    for k in range(50):
        clock.observe(100.0 + 0.1 * k, 10.0 + 0.1 * k)
    assert not clock.observe(104.7, 14.95)  # late, not a reboot
    assert clock.latest_autopilot_s == pytest.approx(104.9)
    assert clock.now(15.0) == pytest.approx(105.0, abs=0.01)


def test_autopilot_clock_reports_a_reboot_and_starts_again() -> None:
    clock = AutopilotClock()
    assert not any(clock.observe(800.0 + 0.1 * k, 10.0 + 0.1 * k) for k in range(50))
    assert not clock.observe(804.5, 14.95)  # a late packet, not a reboot
    assert clock.observe(4.1, 16.0)
    assert clock.latest_autopilot_s == 4.1
    # Extrapolated from the new clock (at the rate estimated so far, about 1).
    assert clock.now(16.5) == pytest.approx(4.6, abs=0.05)

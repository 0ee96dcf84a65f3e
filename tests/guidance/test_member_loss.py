"""Member loss: the reduced problems, which losses break a formation (named), the reduced
designs in the gain file, and the node's switch on a fake clock (autopilot time only)."""

from __future__ import annotations

import dataclasses
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from guidance.control_laws import formation_term_for_agent
from guidance.errors import GainDesignError, MissionError
from guidance.frames import enu_m_to_geodetic
from guidance.gain_cache import designed_gains
from guidance.gain_file import gains_path, load_design, save_design
from guidance.gain_record import verify_gains
from guidance.graph import SensingGraph
from guidance.member_loss import design_reduced, loss_breaks, reduced_problem
from guidance.mission import Mission, load_mission
from guidance.node import GuidanceNode, NeighbourReport, NodeConfigError, OwnState, SteeringMode
from mavlink_bridge.companion import mission_config
from mavlink_bridge.companion.link import GuidanceLinkError
from tests.conftest import MISSIONS_DIR

MISSION = MISSIONS_DIR / "j3cub-triangle-member-loss.yaml"
FLYABLE = (0, 3, 5)
"""The triangle's agents whose loss leaves every other agent two neighbours."""


@pytest.fixture(scope="module")
def mission() -> Mission:
    return load_mission(MISSION)


@pytest.fixture(scope="module")
def cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("gains")


def test_the_reduced_problem_drops_the_agent_and_its_edges(mission: Mission) -> None:
    formation, graph, kept = reduced_problem(mission.formation, mission.graph, 3)
    assert kept == (0, 1, 2, 4, 5)
    np.testing.assert_array_equal(
        formation.positions_m, mission.formation.positions_m[[0, 1, 2, 4, 5]]
    )
    # (1, 3) and (3, 4) go; the others are renumbered: 4 -> 3, 5 -> 4.
    assert graph.edges == ((0, 1), (0, 2), (1, 2), (1, 3), (2, 3), (2, 4), (3, 4))


@pytest.mark.parametrize(
    ("removed", "message"),
    [
        (0, None),
        (1, r"losing agent 1 leaves agents \[0, 3\] with fewer than two neighbours"),
        (2, r"losing agent 2 leaves agents \[0, 5\] with fewer than two neighbours"),
        (3, None),
        (4, r"losing agent 4 leaves agents \[3, 5\] with fewer than two neighbours"),
        (5, None),
    ],
)
def test_which_losses_break_the_triangle(
    mission: Mission, removed: int, message: str | None
) -> None:
    reason = loss_breaks(mission.graph, removed)
    if message is None:
        assert reason is None
    else:
        assert reason is not None
        assert re.search(message, reason)


def test_a_cut_vertex_disconnects() -> None:
    # Two triangles joined at agent 2 (a bow tie): losing 2 leaves each side degree 1.
    bow = SensingGraph.from_edges(5, [(0, 1), (0, 2), (1, 2), (2, 3), (2, 4), (3, 4)])
    assert "fewer than two neighbours" in (loss_breaks(bow, 2) or "")
    # Two 4-cliques joined through agent 4 with two edges each side: losing 4 disconnects.
    edges = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3), (5, 6), (5, 7), (5, 8), (6, 7)]
    edges += [(6, 8), (7, 8), (4, 0), (4, 1), (4, 5), (4, 6)]
    graph = SensingGraph.from_edges(9, edges)
    assert "disconnects the sensing graph: components [[0, 1, 2, 3], [5, 6, 7, 8]]" in (
        loss_breaks(graph, 4) or ""
    )


def test_reduced_designs_are_verified_and_the_breaking_ones_named(mission: Mission) -> None:
    reduced = design_reduced(mission.formation, mission.graph, norm_bound=10.0, form="complex")
    assert [r.removed for r in reduced] == list(range(6))
    for r in reduced:
        if r.removed in FLYABLE:
            assert r.design is not None and r.breaks is None
            formation, _, _ = reduced_problem(mission.formation, mission.graph, r.removed)
            verify_gains(formation, r.design.gains, 1e-4, norm_bound=10.0)
            assert r.design.gamma > 0
        else:
            assert r.design is None and f"losing agent {r.removed}" in (r.breaks or "")


def test_each_agents_share_is_at_rest_in_the_sub_formation(mission: Mission, cache: Path) -> None:
    """Theorem 1's equilibrium, per agent: its reduced formation term vanishes when the
    others sit in the formation without the lost agent (at any rotation and scale)."""
    design = designed_gains(mission, cache)
    rotation = np.array([[math.cos(0.7), -math.sin(0.7)], [math.sin(0.7), math.cos(0.7)]])
    q = 1.3 * mission.formation.positions_m @ rotation.T + [50.0, -20.0]
    for agent in range(6):
        plan = mission_config.node_config(mission, design, agent).member_loss
        assert plan is not None
        assert sorted(plan.gains_without) == [k for k in FLYABLE if k != agent]
        full = mission.graph.neighbours(agent)
        for removed, share in plan.gains_without.items():
            assert share.neighbours == tuple(j for j in full if j != removed)
            u = formation_term_for_agent(q[list(share.neighbours)] - q[agent], share, None)
            np.testing.assert_allclose(u, 0.0, atol=1e-9)
            assert np.max(np.abs(share.blocks)) > 0


def test_the_gain_file_keeps_the_reduced_designs_and_refuses_tampered_ones(
    mission: Mission, cache: Path, tmp_path: Path
) -> None:
    design = designed_gains(mission, cache)
    path = tmp_path / "gains.json"
    save_design(mission, design, path)
    back = load_design(mission, path)
    assert [r.removed for r in back.reduced] == list(range(6))
    for a, b in zip(design.reduced, back.reduced, strict=True):
        assert a.breaks == b.breaks and a.kept == b.kept
        if a.design is not None:
            assert b.design is not None
            np.testing.assert_array_equal(a.design.gains.a, b.design.gains.a)
    payload = json.loads(path.read_text())
    payload["reduced"]["3"]["a_per_s"][0] += 5.0
    path.write_text(json.dumps(payload))
    with pytest.raises(GainDesignError, match="gains without agent 3: verification"):
        load_design(mission, path)


def test_a_cached_file_without_them_gets_them(mission: Mission, tmp_path: Path) -> None:
    plain = load_mission(MISSIONS_DIR / "j3cub-triangle.yaml")
    design = designed_gains(plain, tmp_path)
    assert design.reduced == ()
    # The same formation under the member-loss mission's name, cached without reduced.
    save_design(mission, design, gains_path(mission, tmp_path))
    with pytest.raises(GuidanceLinkError, match=r"guidance\.member_loss is on but the gains hold"):
        mission_config.node_config(mission, design, 0)
    assert len(designed_gains(mission, tmp_path).reduced) == 6
    assert len(load_design(mission, gains_path(mission, tmp_path)).reduced) == 6


@pytest.mark.parametrize(
    ("value", "key", "message"),
    [
        ({"after_s": 0.0}, "guidance.member_loss.after_s", "must be positive"),
        ({}, "guidance.member_loss.after_s", "missing"),
        ({"after_s": 10, "back_s": 1}, "guidance.member_loss.back_s", "unknown key"),
        (10.0, "guidance.member_loss", "expected a mapping"),
    ],
)
def test_bad_member_loss_names_the_key(
    tmp_path: Path, value: object, key: str, message: str
) -> None:
    data = yaml.safe_load(MISSION.read_text())
    data["guidance"]["member_loss"] = value
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(MissionError, match=rf"m\.yaml: {key}: .*{message}"):
        load_mission(path)


def test_after_s_must_exceed_the_neighbour_timeout(mission: Mission, cache: Path) -> None:
    design = designed_gains(mission, cache)
    with pytest.raises(NodeConfigError, match="must exceed neighbour_timeout_s"):
        mission_config.node_config(mission, design, 1, neighbour_timeout_s=10.0)


# -- the node on a fake clock ----------------------------------------------------------------


class Sky:
    """Every agent in formation, flying east at c; reports stamped on the caller's clock."""

    def __init__(self, mission: Mission) -> None:
        assert mission.aircraft is not None
        self.origin = mission.aircraft.origin
        self.q = mission.formation.positions_m
        self.c = mission.law.speed_m_s

    def _geodetic(self, agent: int, t: float) -> tuple[float, float]:
        east, north = self.q[agent] + [self.c * t, 0.0]
        lat, lon, _ = enu_m_to_geodetic(np.array([east, north, 400.0]), self.origin)
        return float(lat), float(lon)

    def own(self, agent: int, t: float) -> OwnState:
        lat, lon = self._geodetic(agent, t)
        return OwnState(t, lat, lon, 400.0, 0.0, self.c, math.pi / 2)

    def report(self, agent: int, t: float) -> NeighbourReport:
        lat, lon = self._geodetic(agent, t)
        return NeighbourReport(agent, t, lat, lon, 400.0, 0.0, self.c)


def _fly(node: GuidanceNode, sky: Sky, t0: float, t1: float, silent: set[int]) -> list:
    decisions = []
    for t in np.arange(t0, t1, 0.1):
        node.observe_own(sky.own(node.config.agent, t))
        for j in range(6):
            if j != node.config.agent and j not in silent:
                node.observe_neighbour(sky.report(j, t))
        decisions.append(node.decide(t))
    return decisions


def test_a_node_switches_to_the_reduced_gains_and_back(mission: Mission, cache: Path) -> None:
    design = designed_gains(mission, cache)
    node = GuidanceNode(mission_config.node_config(mission, design, 1))  # a neighbour of 3
    sky = Sky(mission)
    start = _fly(node, sky, 0.0, 5.0, set())
    assert {d.mode for d in start} == {SteeringMode.FORMATION}
    silent = _fly(node, sky, 5.0, 20.0, {3})
    # Last heard at 4.9 s; + 3 s: neighbour 3 stale -> along p; + 10 s: lost -> the gains
    # of the formation without it.
    modes = [(round(d.time_s, 1), d.mode) for d in silent]
    assert all(m is SteeringMode.FORMATION for t, m in modes if t <= 7.8)
    assert all(m is SteeringMode.DIRECTION_ONLY for t, m in modes if 8.0 <= t <= 14.8)
    assert all(m is SteeringMode.FORMATION for t, m in modes if t >= 15.0)
    assert node.flying_without == 3
    # In the sub-formation, on p at c: the reduced law commands c and no turn.
    assert silent[-1].speed_m_s == pytest.approx(mission.law.speed_m_s, abs=1e-6)
    assert silent[-1].omega_enu_rad_s == pytest.approx(0.0, abs=1e-6)
    back = _fly(node, sky, 20.0, 21.0, set())
    assert node.flying_without is None
    assert {d.mode for d in back} == {SteeringMode.FORMATION}


def test_a_loss_that_breaks_keeps_todays_fallback(mission: Mission, cache: Path) -> None:
    design = designed_gains(mission, cache)
    node = GuidanceNode(mission_config.node_config(mission, design, 0))  # a neighbour of 1
    sky = Sky(mission)
    _fly(node, sky, 0.0, 5.0, set())
    late = _fly(node, sky, 5.0, 30.0, {1})
    assert node.flying_without is None
    assert {d.mode for d in late if d.time_s > 8.1} == {SteeringMode.DIRECTION_ONLY}


def test_two_losses_keep_the_full_gains_and_an_agent_never_heard_is_not_lost(
    mission: Mission, cache: Path
) -> None:
    design = designed_gains(mission, cache)
    node = GuidanceNode(mission_config.node_config(mission, design, 2))
    sky = Sky(mission)
    _fly(node, sky, 0.0, 5.0, set())
    _fly(node, sky, 5.0, 20.0, {0, 3})
    assert node.flying_without is None
    never = GuidanceNode(mission_config.node_config(mission, design, 1))
    _fly(never, sky, 0.0, 20.0, {3})
    assert never.flying_without is None


def test_without_the_key_the_node_behaves_as_before(cache: Path) -> None:
    plain = load_mission(MISSIONS_DIR / "j3cub-triangle.yaml")
    design = designed_gains(plain, cache)
    config = mission_config.node_config(plain, design, 1)
    assert config.member_loss is None
    node = GuidanceNode(config)
    sky = Sky(dataclasses.replace(plain))
    _fly(node, sky, 0.0, 5.0, set())
    late = _fly(node, sky, 5.0, 30.0, {3})
    assert {d.mode for d in late if d.time_s > 8.1} == {SteeringMode.DIRECTION_ONLY}
    assert node.flying_without is None

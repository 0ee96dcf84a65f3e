"""Scenes shared by the safety filter's tests: the triangle mission with a ``safety`` section,
and agent 0 of the triangle deciding with its neighbours behind it and traffic ahead."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import yaml

from guidance.gain_cache import designed_gains
from guidance.mission import formation_law, load_mission
from guidance.node import Decision, GuidanceNode, NeighbourReport, NodeConfig, OwnState
from guidance.safety import SafetyConfig

MISSIONS = Path(__file__).resolve().parents[2] / "missions"


def mission_with(tmp_path: Path, safety: Any) -> Path:
    """j3cub-triangle with ``safety`` as its safety section, written under tmp_path."""
    data = yaml.safe_load((MISSIONS / "j3cub-triangle.yaml").read_text())
    data["safety"] = safety
    path = tmp_path / "safety.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def decide_with_traffic(
    tmp_path: Path, safety: SafetyConfig | None, east_m: float, north_m: float
) -> Decision:
    """Agent 0 of j3cub-triangle flying east at 30 m/s, its neighbours 90 m behind, and agent
    5 (not a neighbour of 0) at (east_m, north_m) flying west at 30 m/s: its decision."""
    mission = load_mission(MISSIONS / "j3cub-triangle.yaml")
    gains = formation_law(mission, designed_gains(mission, tmp_path)).agent_gains(0)
    lat0, lon0 = math.radians(-35.36), math.radians(149.16)
    metre = 1.0 / 6_371_000.0

    def report(agent: int, east: float, north: float, v_east: float) -> NeighbourReport:
        lon = lon0 + east * metre / math.cos(lat0)
        return NeighbourReport(agent, 10.0, lat0 + north * metre, lon, 400.0, 0.0, v_east)

    node = GuidanceNode(NodeConfig(0, gains, mission.law, mission.plan, safety=safety))
    node.observe_own(OwnState(10.0, lat0, lon0, 400.0, 0.0, 30.0, math.pi / 2))
    for j in gains.neighbours:
        node.observe_neighbour(report(j, -90.0, 45.0 * (1 if j % 2 else -1), 30.0))
    node.observe_neighbour(report(5, east_m, north_m, -30.0))
    return node.decide(10.0)

"""The control laws: the paper's Example 1, saturation, frame independence, limits."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from guidance.control_laws import (
    AgentGains,
    DubinsLimits,
    FormationLaw,
    LawParameters,
    ScaleTerm,
    agent_command,
    formation_term_for_agent,
    saturate_magnitude,
    unicycle_command,
)
from guidance.gain_design import design_gains
from guidance.gains import EdgeGains
from guidance.graph import SensingGraph
from guidance.mission import Mission

LIMITS = DubinsLimits(3.0, 5.0, np.pi / 4)


def test_example_1_of_the_paper() -> None:
    # Agent 1 with neighbours at q2 = [2, 3], q3 = [3, 1] and gains (4): u1 = [1, -2] (5).
    graph = SensingGraph.from_edges(3, [(0, 1), (0, 2)])
    gains = EdgeGains(graph, np.array([2.0, -1.0]), np.array([-1.0, 3.0]))
    agent = AgentGains.for_agent(gains, 0)
    np.testing.assert_array_equal(agent.blocks[0], [[2, -1], [1, 2]])
    np.testing.assert_array_equal(agent.blocks[1], [[-1, 3], [-3, -1]])
    u = formation_term_for_agent([[2.0, 3.0], [3.0, 1.0]], agent, None)
    np.testing.assert_allclose(u, [1.0, -2.0])


def test_saturation_keeps_the_sign() -> None:
    # As printed, (22) would give u_max/|x| = 0.2 for x = -5; the intended map gives -1.
    np.testing.assert_allclose(saturate_magnitude([-5.0, -0.5, 0.5, 5.0], 1.0), [-1, -0.5, 0.5, 1])


def test_vectorised_term_is_the_block_laplacian(triangle: Mission) -> None:
    # (2) for all agents stacked is A q of (6) with A the block Laplacian (7).
    design = design_gains(triangle.formation, triangle.graph)
    law = FormationLaw(design.gains, triangle.law)
    q = np.random.default_rng(3).normal(size=(6, 2)) * 10
    np.testing.assert_allclose(
        law.formation_term(q).reshape(-1), design.gains.real_matrix() @ q.reshape(-1), atol=1e-9
    )


def test_relative_equilibrium_flies_straight_at_c(paper_mission: Mission) -> None:
    # (27): in formation and heading along p, every agent gets v = c and omega = 0.
    m = paper_mission
    design = design_gains(m.formation, m.graph)
    distances = None if m.scale_term is None else np.array(m.scale_term.edge_distances_m)
    law = FormationLaw(design.gains, m.law, distances)
    p = m.plan.directions(np.zeros(m.agent_count, dtype=int))
    yaw = np.arctan2(p[:, 1], p[:, 0])
    commands = law.commands(np.column_stack([m.formation.positions_m, yaw]), p)
    np.testing.assert_allclose(commands[:, 0], m.law.speed_m_s, atol=1e-5)
    np.testing.assert_allclose(commands[:, 1], 0.0, atol=1e-5)


def test_scale_term_vanishes_at_the_desired_distance() -> None:
    term = ScaleTerm("arctan", 1.0)
    assert float(term.f(0.0)) == 0.0
    x = np.linspace(-20, 20, 41)
    assert np.all(x[x != 0] * term.f(x[x != 0]) > 0)
    assert np.all(np.abs(ScaleTerm("tanh", 2.0).f(x)) <= 2.0)


def test_unsaturated_law_is_the_projection_20() -> None:
    params = LawParameters(4.0, LIMITS, saturated=False)
    v, omega = unicycle_command([3.0, -2.0], [0.0, 1.0], [1.0, 0.0], params)
    # h = [0, 1], h_perp = [-1, 0]; u + c p = [7, -2].
    assert float(v) == pytest.approx(-2.0)
    assert float(omega) == pytest.approx(-7.0)


finite = st.floats(-50, 50, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(
    u=st.tuples(finite, finite),
    yaw=st.floats(-np.pi, np.pi),
    p_yaw=st.floats(-np.pi, np.pi),
    c=st.floats(3.0, 5.0),
)
def test_saturated_commands_respect_the_dubins_limits(
    u: tuple[float, float], yaw: float, p_yaw: float, c: float
) -> None:
    params = LawParameters(c, LIMITS, saturated=True)
    v, omega = unicycle_command(
        u, [np.cos(yaw), np.sin(yaw)], [np.cos(p_yaw), np.sin(p_yaw)], params
    )
    assert LIMITS.v_min_m_s <= float(v) <= LIMITS.v_max_m_s
    assert abs(float(omega)) <= LIMITS.omega_max_rad_s


@pytest.fixture(scope="module")
def triangle_gains() -> EdgeGains:
    from guidance.mission import load_mission
    from tests.conftest import MISSIONS_DIR

    m = load_mission(MISSIONS_DIR / "triangle-fixed-scale.yaml")
    return design_gains(m.formation, m.graph).gains


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    saturated=st.booleans(),
    fixed_scale=st.booleans(),
)
def test_commands_do_not_depend_on_the_local_frame(
    triangle_gains: EdgeGains, seed: int, saturated: bool, fixed_scale: bool
) -> None:
    # Each agent sees the world in its own frame, arbitrarily rotated and
    # translated; its (v, omega) must not change, and must equal the vectorised law.
    rng = np.random.default_rng(seed)
    n = 6
    scale = ScaleTerm("arctan", 1.0) if fixed_scale else None
    params = LawParameters(4.0, LIMITS, scale_term=scale, saturated=saturated)
    distances = np.full(len(triangle_gains.graph.edges), 10.0)
    law = FormationLaw(triangle_gains, params, distances if fixed_scale else None)
    poses = np.column_stack([rng.uniform(-30, 30, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
    p_yaw = rng.uniform(-np.pi, np.pi)
    p = np.tile([np.cos(p_yaw), np.sin(p_yaw)], (n, 1))
    expected = law.commands(poses, p)
    for i in range(n):
        angle = rng.uniform(-np.pi, np.pi)
        offset = rng.uniform(-1e3, 1e3, 2)
        rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])

        def local(x: np.ndarray, rot: np.ndarray = rot, offset: np.ndarray = offset) -> np.ndarray:
            return (x - offset) @ rot  # world -> frame rotated by angle and moved by offset

        gains = law.agent_gains(i)
        rel = local(poses[list(gains.neighbours), :2]) - local(poses[i, :2])
        heading = np.array([np.cos(poses[i, 2]), np.sin(poses[i, 2])]) @ rot
        v, omega = agent_command(rel, heading, p[i] @ rot, gains, params)
        assert v == pytest.approx(expected[i, 0], abs=1e-9)
        assert omega == pytest.approx(expected[i, 1], abs=1e-9)


def test_bad_shapes_are_named() -> None:
    graph = SensingGraph.from_edges(3, [(0, 1), (0, 2), (1, 2)])
    gains = AgentGains.for_agent(EdgeGains(graph, np.ones(3), np.zeros(3)), 0)
    with pytest.raises(ValueError, match=r"relative_positions_m: expected shape \(2, 2\)"):
        formation_term_for_agent(np.zeros((3, 2)), gains, None)


def test_limits_are_validated() -> None:
    with pytest.raises(ValueError, match="v_min < v_max"):
        DubinsLimits(5.0, 3.0, 1.0)
    with pytest.raises(ValueError, match="finite"):
        DubinsLimits(3.0, float("nan"), 1.0)

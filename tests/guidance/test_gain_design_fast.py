"""The fast gain design: its closed-form derivatives, its optimum against the exact SDP's,
the method choice, and the same failures as the exact design."""

from __future__ import annotations

import itertools
import json
import logging
from pathlib import Path

import numpy as np
import pytest

from guidance import gain_design
from guidance.errors import GainDesignError
from guidance.formation import Formation, jittered_grid
from guidance.gain_cache import designed_gains
from guidance.gain_design import AUTO_EXACT_MAX_AGENTS, design_gains, design_method
from guidance.gain_design_fast import (
    BarrierSettings,
    edge_array,
    edge_hessian,
    edge_traces,
    gain_matrix,
    kernel_constraint,
    null_space_basis,
)
from guidance.gain_file import gains_path
from guidance.gain_record import verify_gains
from guidance.gains import EdgeGains
from guidance.graph import SensingGraph
from guidance.mission import Mission


def test_edge_traces_and_hessian_match_their_definitions(triangle: Mission) -> None:
    # tr(E_e Y) and tr(E_e Y E_f Y) in closed form against the matrices themselves.
    graph = triangle.graph
    edges = edge_array(graph.edges)
    m = len(graph.edges)
    mats = [gain_matrix(edges[:, 0], edges[:, 1], 6, x).toarray() for x in np.eye(2 * m)]
    rng = np.random.default_rng(1)
    y = rng.normal(size=(6, 6)) + 1j * rng.normal(size=(6, 6))
    y = y + y.conj().T
    traces = [np.trace(e @ y).real for e in mats]
    hessian = [[np.trace(e @ y @ f @ y).real for f in mats] for e in mats]
    np.testing.assert_allclose(edge_traces(y, edges), traces, atol=1e-12)
    np.testing.assert_allclose(edge_hessian(y, edges), hessian, atol=1e-12)


def test_the_null_space_of_the_kernel_constraint_is_a_n_equals_0(grid: Mission) -> None:
    # Against the real 2n x 2n A of (7) built by EdgeGains: the gains with A N = 0 and A
    # symmetric have the same dimension, and A N = 0 on the basis.
    formation, graph = grid.formation, grid.graph
    m = len(graph.edges)
    kernel = formation.kernel_basis()

    def conditions(x: np.ndarray) -> np.ndarray:
        a_matrix = EdgeGains(graph, x[:m], x[m:]).real_matrix()
        return np.concatenate([(a_matrix @ kernel).ravel(), (a_matrix - a_matrix.T).ravel()])

    linear_map = np.column_stack([conditions(x) for x in np.eye(2 * m)])
    expected_dimension = 2 * m - np.linalg.matrix_rank(linear_map)
    basis = null_space_basis(
        kernel_constraint(formation.complex_positions(), edge_array(graph.edges))
    )
    assert basis.shape[1] == expected_dimension > 0
    x = basis @ np.random.default_rng(2).normal(size=basis.shape[1])
    a_matrix = EdgeGains(graph, x[:m], x[m:]).real_matrix()
    np.testing.assert_allclose(a_matrix @ kernel, 0.0, atol=1e-12)


# Each case: a formation and graph where the exact SDP runs in about a second.
CASES = ("triangle", "grid", "jittered-16", "jittered-20")


def case(name: str, triangle: Mission, grid: Mission) -> tuple[Formation, SensingGraph]:
    if name == "triangle":
        return triangle.formation, triangle.graph
    if name == "grid":
        return grid.formation, grid.graph
    n = int(name.split("-")[1])
    return jittered_grid(n, np.random.default_rng(3))


@pytest.mark.parametrize("name", CASES)
def test_fast_design_meets_theorem_1_and_the_exact_optimum(
    name: str, triangle: Mission, grid: Mission
) -> None:
    formation, graph = case(name, triangle, grid)
    exact = design_gains(formation, graph, method="exact")
    fast = design_gains(formation, graph, method="fast")
    assert (exact.method, fast.method, fast.solver) == ("exact", "fast", "barrier")
    assert fast.status == "optimal"
    # Far inside the 1 % asked for: the barrier stops at a 1e-5 gap bound.
    assert fast.gamma == pytest.approx(exact.gamma, rel=1e-4)
    # gamma is what the gains achieve, and they pass the independent check.
    eigenvalues = verify_gains(formation, fast.gains, 1e-4, norm_bound=10.0)
    assert -eigenvalues[-5] == pytest.approx(fast.gamma, rel=1e-9)
    assert np.max(np.abs(eigenvalues)) <= 10.0


@pytest.mark.parametrize("n", [3, 5])
def test_fast_design_on_a_complete_graph_reaches_the_norm_bound(n: int) -> None:
    # The analytic optimum (see test_gain_design): gamma = bound, every nonzero eigenvalue -bound.
    formation = Formation.from_positions(np.random.default_rng(7).uniform(-10, 10, size=(n, 2)))
    graph = SensingGraph.from_edges(n, itertools.combinations(range(n), 2))
    design = design_gains(formation, graph, norm_bound=4.0, method="fast")
    assert design.gamma == pytest.approx(4.0, rel=1e-4)
    nonzero = design.eigenvalues[np.abs(design.eigenvalues) > 1e-4]
    np.testing.assert_allclose(nonzero, -4.0, rtol=1e-3)


def test_auto_picks_exact_for_small_and_fast_for_large_formations() -> None:
    assert design_method("auto", AUTO_EXACT_MAX_AGENTS) == "exact"
    assert design_method("auto", AUTO_EXACT_MAX_AGENTS + 1) == "fast"
    assert design_method("exact", 1000) == "exact"
    formation, graph = jittered_grid(AUTO_EXACT_MAX_AGENTS + 4, np.random.default_rng(4))
    assert design_gains(formation, graph).method == "fast"


def test_triangle_is_designed_exactly_by_default(triangle: Mission) -> None:
    design = design_gains(triangle.formation, triangle.graph)
    assert design.method == "exact" and design.solver == "CLARABEL"


def test_options_of_the_method_that_does_not_run_are_refused(triangle: Mission) -> None:
    f, g = triangle.formation, triangle.graph
    with pytest.raises(ValueError, match=r"solvers .* apply to the exact method only"):
        design_gains(f, g, method="fast", solvers=("SCS",))
    with pytest.raises(ValueError, match="fast_settings apply to the fast method only"):
        design_gains(f, g, method="exact", fast_settings=BarrierSettings())
    with pytest.raises(ValueError, match="design method must be one of"):
        design_gains(f, g, method="quick")  # type: ignore[arg-type]


def test_a_short_step_budget_is_reported_as_inaccurate(
    triangle: Mission, caplog: pytest.LogCaptureFixture
) -> None:
    # Still strictly feasible and verified, but the gap bound was not met.
    with caplog.at_level(logging.WARNING):
        design = design_gains(
            triangle.formation,
            triangle.graph,
            method="fast",
            fast_settings=BarrierSettings(max_newton_steps=12),
        )
    assert design.status == "optimal_inaccurate"
    assert "stopped after 12 Newton steps" in caplog.text
    assert 0 < design.gamma < 1.42666


def test_structural_failures_are_the_same_for_the_fast_method() -> None:
    formation = Formation.from_positions([[0, 0], [1, 0], [0, 1], [5, 5], [6, 5], [5, 6]])
    graph = SensingGraph.from_edges(6, [(0, 1), (1, 2), (0, 2), (3, 4), (4, 5), (3, 5)])
    with pytest.raises(GainDesignError, match="disconnected"):
        design_gains(formation, graph, method="fast")
    formation = Formation.from_positions([[0, 0], [1, 0], [0, 1], [2, 2]])
    graph = SensingGraph.from_edges(4, [(0, 1), (1, 2), (0, 2), (2, 3)])
    with pytest.raises(GainDesignError, match=r"agents \[3\] have fewer than two neighbours"):
        design_gains(formation, graph, method="fast")


def test_too_few_edges_fail_the_fast_method_as_the_exact_one() -> None:
    # The generic quadrilateral on a 4-cycle of test_gain_design: no gain has A N = 0.
    formation = Formation.from_positions([[0, 0], [2, 0], [1.5, 1.7], [0.2, 1]])
    graph = SensingGraph.from_edges(4, [(0, 1), (1, 2), (2, 3), (0, 3)])
    with pytest.raises(GainDesignError, match=r"4 edges are too few.*A N = 0 forces A = 0"):
        design_gains(formation, graph, method="fast")


def test_a_zero_margin_fails_the_fast_method_naming_collinear_agents() -> None:
    # The crossing cycle on a line of test_gain_design: gains exist, but the best gamma is 0.
    formation = Formation.from_positions([[0, 0], [1, 0], [3, 0], [7, 0]])
    graph = SensingGraph.from_edges(4, [(0, 2), (2, 1), (1, 3), (3, 0)])
    with pytest.raises(GainDesignError, match="collinear"):
        design_gains(formation, graph, method="fast")


def test_the_cache_keeps_the_method_and_reads_old_files_as_exact(
    triangle: Mission, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    fast = designed_gains(triangle, tmp_path, method="fast")
    path = gains_path(triangle, tmp_path)
    assert json.loads(path.read_text())["method"] == "fast"
    # auto takes whatever is cached; asking for the other method designs again.
    assert designed_gains(triangle, tmp_path).method == "fast"
    exact = designed_gains(triangle, tmp_path, method="exact")
    assert exact.method == "exact"
    assert exact.gamma == pytest.approx(fast.gamma, rel=1e-4)
    # A file written before the field existed was designed by the exact SDP.
    payload = json.loads(path.read_text())
    del payload["method"]
    path.write_text(json.dumps(payload))

    def no_design(*args: object, **kwargs: object) -> None:
        raise AssertionError("the cached gains should have been used")

    monkeypatch.setattr(gain_design, "design_gains", no_design)
    assert designed_gains(triangle, tmp_path, method="exact").method == "exact"

"""Algorithm 1: reference problems with known optima, both SDP forms, and the failures."""

from __future__ import annotations

import itertools
import logging

import numpy as np
import pytest

from guidance.errors import GainDesignError
from guidance.formation import Formation
from guidance.gain_design import design_gains, reduced_basis
from guidance.gain_record import verify_gains
from guidance.gains import EdgeGains
from guidance.graph import SensingGraph
from guidance.mission import Mission


def complete_graph(n: int) -> SensingGraph:
    return SensingGraph.from_edges(n, itertools.combinations(range(n), 2))


@pytest.mark.parametrize("form", ["complex", "real"])
@pytest.mark.parametrize("n", [3, 5])
def test_complete_graph_reaches_the_norm_bound(form: str, n: int) -> None:
    # With every edge available, A = -bound * (projection onto range(N)'s complement)
    # is feasible and optimal: every nonzero eigenvalue equals -bound, so gamma = bound.
    rng = np.random.default_rng(7)
    formation = Formation.from_positions(rng.uniform(-10, 10, size=(n, 2)))
    design = design_gains(formation, complete_graph(n), norm_bound=4.0, form=form)  # type: ignore[arg-type]
    assert design.gamma == pytest.approx(4.0, rel=1e-5)
    nonzero = design.eigenvalues[np.abs(design.eigenvalues) > 1e-4]
    np.testing.assert_allclose(nonzero, -4.0, rtol=1e-4)


def test_real_and_complex_forms_agree(paper_mission: Mission) -> None:
    m = paper_mission
    complex_design = design_gains(m.formation, m.graph, norm_bound=m.norm_bound, form="complex")
    real_design = design_gains(m.formation, m.graph, norm_bound=m.norm_bound, form="real")
    assert complex_design.gamma == pytest.approx(real_design.gamma, rel=1e-5)
    # The spectra agree too (the optimum A need not be unique, its gamma is).
    assert complex_design.eigenvalues[-5] == pytest.approx(real_design.eigenvalues[-5], rel=1e-4)


def test_designed_gains_meet_theorem_1(paper_mission: Mission) -> None:
    m = paper_mission
    design = design_gains(m.formation, m.graph, norm_bound=m.norm_bound)
    a = design.gains.real_matrix()
    n = m.agent_count
    # A is symmetric, has the block-Laplacian structure, and annihilates N.
    np.testing.assert_allclose(a, a.T, atol=1e-6)
    np.testing.assert_allclose(a @ m.formation.kernel_basis(), 0.0, atol=1e-5)
    blocks = a.reshape(n, 2, n, 2).transpose(0, 2, 1, 3)
    edges = set(m.graph.edges)
    for i, j in itertools.product(range(n), repeat=2):
        if i != j and (min(i, j), max(i, j)) not in edges:
            np.testing.assert_array_equal(blocks[i, j], 0.0)
    eig = np.linalg.eigvalsh(0.5 * (a + a.T))
    assert int(np.sum(np.abs(eig) < 1e-4)) == 4
    assert np.all(eig[:-4] <= -design.gamma * (1 - 1e-4))
    assert np.max(np.abs(eig)) <= m.norm_bound * (1 + 1e-5)
    # Lemma 2: Q^T A Q has exactly the nonzero eigenvalues of A.
    q = reduced_basis(m.formation)
    np.testing.assert_allclose(np.linalg.eigvalsh(q.T @ a @ q), eig[:-4], atol=1e-5)


def test_paper_gain_values_are_reproducible(triangle: Mission) -> None:
    # The triangle's margin as this implementation finds it (both forms, both solvers);
    # a change here means the SDP changed.
    design = design_gains(triangle.formation, triangle.graph, norm_bound=10.0)
    assert design.gamma == pytest.approx(1.42666, abs=2e-5)


def test_disconnected_graph_is_refused() -> None:
    formation = Formation.from_positions([[0, 0], [1, 0], [0, 1], [5, 5], [6, 5], [5, 6]])
    graph = SensingGraph.from_edges(6, [(0, 1), (1, 2), (0, 2), (3, 4), (4, 5), (3, 5)])
    with pytest.raises(GainDesignError, match="disconnected"):
        design_gains(formation, graph)


def test_agent_with_one_neighbour_is_refused() -> None:
    formation = Formation.from_positions([[0, 0], [1, 0], [0, 1], [2, 2]])
    graph = SensingGraph.from_edges(4, [(0, 1), (1, 2), (0, 2), (2, 3)])
    with pytest.raises(GainDesignError, match=r"agents \[3\] have fewer than two neighbours"):
        design_gains(formation, graph)


def test_too_few_edges_gives_zero_margin() -> None:
    # A generic quadrilateral on a 4-cycle: every agent has two neighbours, yet no
    # Hermitian Laplacian on those edges has the kernel [z, 1] with the rest
    # negative. (A square, a parallelogram, does admit one.)
    formation = Formation.from_positions([[0, 0], [2, 0], [1.5, 1.7], [0.2, 1]])
    graph = SensingGraph.from_edges(4, [(0, 1), (1, 2), (2, 3), (0, 3)])
    with pytest.raises(GainDesignError, match=r"4 edges are too few.*A N = 0 forces A = 0"):
        design_gains(formation, graph)


def test_collinear_agents_are_named_in_the_failure() -> None:
    # Collinear agents are not always hopeless (a cycle along the line in order
    # can be stabilised); this crossing cycle cannot, and the message says collinear.
    formation = Formation.from_positions([[0, 0], [1, 0], [3, 0], [7, 0]])
    graph = SensingGraph.from_edges(4, [(0, 2), (2, 1), (1, 3), (3, 0)])
    with pytest.raises(GainDesignError, match="collinear"):
        design_gains(formation, graph)


def test_a_failing_solver_falls_back_to_the_next(
    triangle: Mission, caplog: pytest.LogCaptureFixture
) -> None:
    with caplog.at_level(logging.WARNING):
        design = design_gains(triangle.formation, triangle.graph, solvers=("NO_SUCH_SOLVER", "SCS"))
    assert design.solver == "SCS"
    assert "NO_SUCH_SOLVER failed" in caplog.text


def test_every_solver_failing_raises(triangle: Mission) -> None:
    with pytest.raises(GainDesignError, match="every solver failed"):
        design_gains(triangle.formation, triangle.graph, solvers=("NO_SUCH_SOLVER",))


def test_verification_catches_a_wrong_gain(triangle: Mission) -> None:
    design = design_gains(triangle.formation, triangle.graph)
    broken = EdgeGains(triangle.graph, design.gains.a * 1.0, design.gains.b + 0.3)
    with pytest.raises(GainDesignError, match="verification"):
        verify_gains(triangle.formation, broken, 1e-4)

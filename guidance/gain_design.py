"""Algorithm 1: the gain design as a semidefinite program, (12)-(13).

maximise gamma  subject to  Q^T A Q + gamma I <= 0,  A N = 0,  A of form (3) on
the sensing graph's edges only, and a bound on A. N = [q*, q*-bar, 1, 1-bar] is
the kernel the gain must have and Q (the last 2n - 4 left singular vectors of
N) spans its orthogonal complement. Scaling A scales gamma, so without a bound
the problem is unbounded: as the authors do, the spectral norm of A is bounded.
A is negative semidefinite at any feasible point (A = Q (Q^T A Q) Q^T), so the
bound ||A||_2 <= bound is the LMI Q^T A Q + bound I >= 0 on the reduced matrix.

Two methods solve it. The exact one hands the SDP to a conic solver (Clarabel
or SCS through cvxpy) in one of two equivalent forms: the paper's real 2n x 2n
form, or the complex Hermitian n x n form of the authors' code (N = [z, 1]).
It is the reference, and it stops scaling near 50 agents: the solver is given
a dense map from the edge gains to the (2n - 4)^2 entries of the reduced
matrix. The fast one (guidance/gain_design_fast.py) solves the same complex
problem by a structured barrier method that never forms that map. Whichever
runs, the gains are verified with numpy against Theorem 1 before they are
returned.
"""

from __future__ import annotations

import logging
import time
import warnings

import cvxpy as cp
import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from guidance.errors import GainDesignError
from guidance.formation import Formation
from guidance.gain_design_fast import (
    BarrierSettings,
    barrier_design,
    edge_array,
    kernel_constraint,
    null_space_basis,
)
from guidance.gain_record import (
    DESIGN_FORMS,
    METHOD_CHOICES,
    DesignForm,
    DesignMethod,
    GainDesign,
    MethodChoice,
    verify_gains,
)
from guidance.gains import EdgeGains
from guidance.graph import SensingGraph

logger = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]

# "auto" runs the exact SDP up to this many agents and the fast method above.
# Measured by benchmarks/bench_design.py on the shared 2-core machine: both
# reach the same gamma (to 1e-6) at n = 6, 9 and 20, where the exact solve
# takes 0.03-2.2 s and the fast one 0.02-0.08 s; at n = 50 the exact one takes
# 19-23 s, at n = 100 7-14 minutes, the fast one 0.2-0.3 s and 0.9 s. The
# small formations, the paper's among them, stay on the reference.
AUTO_EXACT_MAX_AGENTS = 20

# The default solver order: Clarabel first, SCS if Clarabel is missing or fails.
DEFAULT_SOLVERS: tuple[str, ...] = ("CLARABEL", "SCS")

# Above this many agents SCS goes first. An interior-point solver forms a dense
# block of side d(d+1)/2 per PSD cone (d = 2n - 4): for n = 50 Clarabel took
# 277 s (14 iterations) where SCS took 11 s to the same gamma (1e-7 tolerances),
# measured by benchmarks/bench_guidance.py's formations on a 2-core machine.
LARGE_FORMATION_AGENTS = 30

# Clarabel's defaults (1e-8) sit at the edge of what these problems reach: the
# optimum is degenerate (a multiple eigenvalue), Clarabel stalls near a 1e-7
# relative gap and reports "almost solved". 1e-6 is still far tighter than the
# 1e-5 gamma tolerance and the verification below.
SOLVER_OPTIONS: dict[str, dict[str, float]] = {
    "CLARABEL": {"tol_gap_abs": 1e-6, "tol_gap_rel": 1e-6, "tol_feas": 1e-7},
    "SCS": {"eps_abs": 1e-7, "eps_rel": 1e-7},
}


_HOPELESS_STATUSES = (
    cp.INFEASIBLE,
    cp.INFEASIBLE_INACCURATE,
    cp.UNBOUNDED,
    cp.UNBOUNDED_INACCURATE,
)


def reduced_basis(formation: Formation) -> FloatArray:
    """Q of (10): the last 2n - 4 columns of U from the full SVD of N, (2n, 2n - 4)."""
    u, _, _ = np.linalg.svd(formation.kernel_basis(), full_matrices=True)
    return np.asarray(u[:, 4:])


def complex_reduced_basis(formation: Formation) -> NDArray[np.complex128]:
    """The complex Q: the last n - 2 left singular vectors of [z, 1], (n, n - 2)."""
    n = formation.agent_count
    kernel = np.stack([formation.complex_positions(), np.ones(n, dtype=complex)], axis=1)
    u, _, _ = np.linalg.svd(kernel, full_matrices=True)
    return np.asarray(u[:, 2:])


def _real_gain_operators(graph: SensingGraph) -> tuple[sp.csc_matrix, sp.csc_matrix]:
    """Sparse (4 n^2, m) maps with vec(A) = Ma a + Mb b (column-major vec of the real A).

    Diagonal blocks take only the symmetric part -sum(a) I, so A is symmetric by
    construction; the rotational parts then cancel on each row because A 1 = 0
    is imposed as a constraint (that is where the paper's symmetry comes from).
    """
    n2 = 2 * graph.agent_count
    rows_a: list[int] = []
    cols_a: list[int] = []
    vals_a: list[float] = []
    rows_b: list[int] = []
    cols_b: list[int] = []
    vals_b: list[float] = []

    def put(
        rows: list[int], cols: list[int], vals: list[float], r: int, c: int, e: int, v: float
    ) -> None:
        rows.append(c * n2 + r)  # column-major
        cols.append(e)
        vals.append(v)

    for e, (i, j) in enumerate(graph.edges):
        xi, yi, xj, yj = 2 * i, 2 * i + 1, 2 * j, 2 * j + 1
        for r, c in ((xi, xj), (yi, yj), (xj, xi), (yj, yi)):
            put(rows_a, cols_a, vals_a, r, c, e, 1.0)
        for r, c in ((xi, xi), (yi, yi), (xj, xj), (yj, yj)):
            put(rows_a, cols_a, vals_a, r, c, e, -1.0)
        # A_ij = [[a, b], [-b, a]], A_ji = A_ij^T.
        for r, c, v in ((xi, yj, 1.0), (yi, xj, -1.0), (xj, yi, -1.0), (yj, xi, 1.0)):
            put(rows_b, cols_b, vals_b, r, c, e, v)
    m = len(graph.edges)
    ma = sp.csc_matrix((vals_a, (rows_a, cols_a)), shape=(n2 * n2, m))
    mb = sp.csc_matrix((vals_b, (rows_b, cols_b)), shape=(n2 * n2, m))
    return ma, mb


def _complex_gain_operator(graph: SensingGraph) -> sp.csc_matrix:
    """Sparse complex (n^2, 2m) map with vec(W) = M [a; b]: W_ij = a - i b, W_ji = conj."""
    n = graph.agent_count
    m = len(graph.edges)
    rows: list[int] = []
    cols: list[int] = []
    vals: list[complex] = []
    for e, (i, j) in enumerate(graph.edges):
        # column-major index of (r, c) is c * n + r
        rows += [j * n + i, i * n + j, i * n + i, j * n + j, j * n + i, i * n + j]
        cols += [e, e, e, e, m + e, m + e]
        vals += [1.0, 1.0, -1.0, -1.0, -1j, 1j]
    return sp.csc_matrix((vals, (rows, cols)), shape=(n * n, 2 * m), dtype=complex)


def _kernel_free_basis(constraint: NDArray[np.float64]) -> FloatArray:
    """Orthonormal basis (2m, k) of the edge gains (a, b) that satisfy ``constraint`` x = 0.

    Eliminating A N = 0 this way leaves the SDP with no equality constraints,
    which are rank-deficient here and make interior-point solvers fail.
    """
    _, s, vt = np.linalg.svd(constraint, full_matrices=True)
    tol = max(constraint.shape) * np.finfo(float).eps * (s[0] if s.size else 1.0) * 1e3
    rank = int(np.sum(s > tol))
    return np.asarray(vt[rank:].T)


def _reduced_operator(
    operator: sp.csc_matrix, q: NDArray[np.complex128], size: int
) -> NDArray[np.complex128]:
    """(d*d, cols) dense map from edge variables to vec(Q^H M Q), M of side ``size``."""
    d = q.shape[1]
    out = np.zeros((d * d, operator.shape[1]), dtype=complex)
    qh = q.conj().T
    coo = operator.tocoo()
    for r_vec, col, val in zip(coo.row, coo.col, coo.data, strict=True):
        c, r = divmod(int(r_vec), size)
        # Q^H E_rc Q = outer(conj(Q[r]), Q[c]); vec column-major.
        out[:, col] += val * np.outer(qh[:, r], q[c, :]).reshape(-1, order="F")
    return out


def _design_problem(
    formation: Formation, graph: SensingGraph, norm_bound: float, form: DesignForm
) -> tuple[cp.Problem, cp.Variable, cp.Variable, FloatArray]:
    """The SDP in the chosen form over y, with (a, b) = basis @ y; returns basis (2m, k)."""
    if form == "real":
        n2 = 2 * formation.agent_count
        ma, mb = _real_gain_operators(graph)
        operator = sp.hstack([ma, mb]).tocsc()
        # vec(A N) = (N^T kron I) vec(A); the 1-bar and q*-bar columns follow from
        # the other two for blocks of form (3), so they are left out.
        kernel = formation.kernel_basis()[:, [0, 2]]
        constraint = (sp.kron(kernel.T, sp.eye(n2)) @ operator).toarray()
        q = reduced_basis(formation).astype(complex)
        side = n2
    else:
        n = formation.agent_count
        operator = _complex_gain_operator(graph)
        kernel_c = np.stack([formation.complex_positions(), np.ones(n, dtype=complex)], axis=1)
        product = (sp.kron(kernel_c.T, sp.eye(n)) @ operator).toarray()
        constraint = np.vstack([product.real, product.imag])
        q = complex_reduced_basis(formation)
        side = n
    basis = _kernel_free_basis(constraint)
    if basis.shape[1] == 0:
        raise GainDesignError(_no_gain_message(graph))
    full_op = _reduced_operator(operator, q, side) @ basis
    reduced_op = full_op.real if form == "real" else full_op
    d = q.shape[1]
    y = cp.Variable(basis.shape[1])
    gamma = cp.Variable()
    flat = reduced_op @ y
    square = cp.reshape(flat, (d, d), order="F")
    reduced: cp.Expression = (
        cp.symmetric_wrap(square) if form == "real" else cp.hermitian_wrap(square)
    )
    eye = np.eye(d)
    constraints = [reduced + gamma * eye << 0, reduced + norm_bound * eye >> 0]
    return cp.Problem(cp.Maximize(gamma), constraints), y, gamma, basis


def structural_problems(formation: Formation, graph: SensingGraph) -> list[str]:
    """Conditions that make a stabilising gain impossible, each as a sentence (empty if none).

    An agent with fewer than two neighbours cannot have its relative positions
    combine to zero at the formation unless its one gain is zero, which leaves
    an extra zero eigenvalue; a disconnected graph has a kernel per component.
    """
    problems: list[str] = []
    if graph.agent_count != formation.agent_count:
        problems.append(
            f"the graph has {graph.agent_count} agents but the formation {formation.agent_count}"
        )
        return problems
    components = graph.components()
    if len(components) > 1:
        problems.append(f"the sensing graph is disconnected: components {components}")
    low = [int(i) for i in np.nonzero(graph.degrees() < 2)[0]]
    if low:
        problems.append(f"agents {low} have fewer than two neighbours (too few edges)")
    return problems


def design_method(method: MethodChoice, agent_count: int) -> DesignMethod:
    """The method ``method`` stands for at ``agent_count`` agents (resolves "auto")."""
    if method not in METHOD_CHOICES:
        raise ValueError(f"design method must be one of {METHOD_CHOICES}, got {method!r}")
    if method == "auto":
        return "exact" if agent_count <= AUTO_EXACT_MAX_AGENTS else "fast"
    return method


def design_gains(
    formation: Formation,
    graph: SensingGraph,
    *,
    norm_bound: float = 10.0,
    form: DesignForm = "complex",
    solvers: tuple[str, ...] | None = None,
    gamma_tolerance: float | None = None,
    method: MethodChoice = "auto",
    fast_settings: BarrierSettings | None = None,
) -> GainDesign:
    """Solve Algorithm 1 and verify the result; raise GainDesignError if it cannot stabilise.

    ``method``: exact (the SDP through cvxpy), fast (the structured barrier
    method), or auto: exact up to AUTO_EXACT_MAX_AGENTS agents, fast above.

    ``form`` and ``solvers`` belong to the exact method. ``solvers`` are tried
    in order until one returns an optimum; by default Clarabel then SCS, or SCS
    first above LARGE_FORMATION_AGENTS agents. ``fast_settings`` belong to the
    fast method; giving an option to the method that does not run is an error.

    ``gamma_tolerance`` defaults to 1e-5 times the norm bound: below it the
    formation is taken as not stabilisable by this graph.
    """
    if form not in DESIGN_FORMS:
        raise ValueError(f"design form must be one of {DESIGN_FORMS}, got {form!r}")
    if not (np.isfinite(norm_bound) and norm_bound > 0):
        raise ValueError(f"norm bound must be positive and finite, got {norm_bound}")
    chosen = design_method(method, formation.agent_count)
    if chosen == "fast" and solvers is not None:
        raise ValueError(f"solvers {solvers} apply to the exact method only (method {method!r})")
    if chosen == "exact" and fast_settings is not None:
        raise ValueError(f"fast_settings apply to the fast method only (method {method!r})")
    tolerance = 1e-5 * norm_bound if gamma_tolerance is None else gamma_tolerance
    problems = structural_problems(formation, graph)
    if problems:
        raise GainDesignError("cannot stabilise this formation: " + "; ".join(problems))
    if chosen == "fast":
        return _design_fast(formation, graph, norm_bound, tolerance, fast_settings)

    if solvers is None:
        large = formation.agent_count > LARGE_FORMATION_AGENTS
        solvers = tuple(reversed(DEFAULT_SOLVERS)) if large else DEFAULT_SOLVERS
    failures: list[str] = []
    m = len(graph.edges)
    for solver in solvers:
        problem, y, gamma, basis = _design_problem(formation, graph, norm_bound, form)
        start = time.perf_counter()
        try:
            with warnings.catch_warnings():
                # cvxpy warns on inaccurate solutions; the status is checked below.
                warnings.simplefilter("ignore", UserWarning)
                problem.solve(solver=solver, **SOLVER_OPTIONS.get(solver, {}))
        except (cp.error.SolverError, cp.error.DCPError) as err:
            failures.append(f"{solver}: {err}")
            logger.warning("gain design: solver %s failed (%s); trying the next", solver, err)
            continue
        elapsed = time.perf_counter() - start
        status = str(problem.status)
        if status in _HOPELESS_STATUSES:
            raise GainDesignError(f"the gain-design SDP is {status} (solver {solver})")
        if status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
            failures.append(f"{solver}: status {status}")
            logger.warning("gain design: solver %s returned %s; trying the next", solver, status)
            continue
        if status == cp.OPTIMAL_INACCURATE:
            logger.warning("gain design: solver %s reports an inaccurate optimum", solver)
        x = basis @ np.asarray(y.value, dtype=float)
        gains = EdgeGains(graph, x[:m].copy(), x[m:].copy())
        achieved = float(np.asarray(gamma.value))
        if achieved <= tolerance:
            raise GainDesignError(_not_stabilisable_message(formation, graph, achieved, tolerance))
        eigenvalues = verify_gains(formation, gains, tolerance, norm_bound=norm_bound)
        return GainDesign(
            gains=gains,
            gamma=achieved,
            eigenvalues=eigenvalues,
            form=form,
            solver=solver,
            status=status,
            solve_time_s=elapsed,
            norm_bound=norm_bound,
            method="exact",
        )
    raise GainDesignError("every solver failed: " + "; ".join(failures))


def _design_fast(
    formation: Formation,
    graph: SensingGraph,
    norm_bound: float,
    tolerance: float,
    settings: BarrierSettings | None,
) -> GainDesign:
    """The fast method: the complex problem by the structured barrier method, then verified."""
    start = time.perf_counter()
    edges = edge_array(graph.edges)
    basis = null_space_basis(kernel_constraint(formation.complex_positions(), edges))
    if basis.shape[1] == 0:
        raise GainDesignError(_no_gain_message(graph))
    if settings is None:
        # Stop once the optimum provably cannot reach the stabilisability tolerance.
        settings = BarrierSettings(absolute_gap_per_s=0.1 * tolerance)
    solution = barrier_design(edges, basis, complex_reduced_basis(formation), norm_bound, settings)
    elapsed = time.perf_counter() - start
    if solution.gamma_per_s <= tolerance:
        raise GainDesignError(
            _not_stabilisable_message(formation, graph, solution.gamma_per_s, tolerance)
        )
    status = cp.OPTIMAL if solution.converged else cp.OPTIMAL_INACCURATE
    if not solution.converged:
        logger.warning(
            "gain design: the barrier method stopped after %d Newton steps with gamma "
            "within %.2g 1/s of the optimum",
            solution.newton_steps,
            solution.gap_bound_per_s,
        )
    gains = EdgeGains(graph, solution.a, solution.b)
    eigenvalues = verify_gains(formation, gains, tolerance, norm_bound=norm_bound)
    return GainDesign(
        gains=gains,
        gamma=solution.gamma_per_s,
        eigenvalues=eigenvalues,
        form="complex",
        solver="barrier",
        status=str(status),
        solve_time_s=elapsed,
        norm_bound=norm_bound,
        method="fast",
    )


def _no_gain_message(graph: SensingGraph) -> str:
    return (
        f"cannot stabilise this formation: the graph's {len(graph.edges)} edges are too few or "
        "badly placed: no nonzero gain on them has the formation in its kernel "
        "(A N = 0 forces A = 0)"
    )


def _not_stabilisable_message(
    formation: Formation, graph: SensingGraph, gamma: float, tolerance: float
) -> str:
    reasons = [f"gamma = {gamma:.3g} <= tolerance {tolerance:.3g}: no gain on these edges"]
    reasons.append("makes every eigenvalue outside the formation's kernel negative")
    if formation.is_collinear():
        reasons.append("(the agents are collinear)")
    else:
        reasons.append(
            f"(the graph's {len(graph.edges)} edges are too few or badly placed for "
            f"{formation.agent_count} agents)"
        )
    return " ".join(reasons)

"""Algorithm 1 at scale: the same SDP solved by a structured barrier (interior-point) method.

The problem is (12)-(13) in the complex Hermitian form: with the edge gains x =
(a, b) = B y restricted to A N = 0 by a null-space basis B (2m, k), and the
reduced matrix S(y) = Q^H W(y) Q of side d = n - 2,

    maximise gamma  subject to  F1 = -S(y) - gamma I > 0,  F2 = S(y) + bound I > 0,

the second being ||A||_2 <= bound (A is negative semidefinite at feasible
points, so only its smallest eigenvalue can reach the bound). It is solved by
the log-barrier path-following method: minimise t (-gamma) - log det F1 -
log det F2 by damped Newton steps for an increasing t. A point on the central
path is within nu / t of the optimal gamma (nu = 2 d, the barrier parameter).

What makes it scale is that nothing of side d^2 is ever formed. A generic
conic solver is handed the dense map from the k variables to the d^2 entries
of S (for n = 500 about 2000 x 250,000 complex numbers). Here each edge's gain
matrix is supported on a 2 x 2 block, so the barrier's Hessian over the edge
gains follows in closed form from gathered entries of Y = Q F^-1 Q^H (n x n):
for the edge pair (e, f) it is tr(E_e Y E_f Y), assembled from four m x m
gathers of Y. A Newton step then costs O(n^3 + m^2 k + m k^2) dense work, with
a (k+1)-sized Cholesky solve; measured, under a second a step at n = 200.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
from numpy.typing import NDArray

logger = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]
IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class BarrierSettings:
    """Stopping rules of the barrier method (dimensionless unless stated)."""

    relative_gap: float = 1e-5
    """Stop when the central-path gap bound nu / t is below this fraction of gamma."""
    absolute_gap_per_s: float = 1e-7
    """...or below this absolute value, 1/s (for formations whose best gamma is 0)."""
    t_growth: float = 12.0
    """Factor by which t grows between centerings."""
    centering_decrement: float = 1e-7
    """A centering ends when half the squared Newton decrement is below this."""
    max_newton_steps: int = 400
    """Total Newton steps allowed over all centerings."""


@dataclass(frozen=True, eq=False)
class BarrierSolution:
    """The barrier method's last iterate: strictly feasible, ``gap_bound_per_s`` from optimal."""

    a: FloatArray
    """(m,) symmetric part of each edge's gain, 1/s."""
    b: FloatArray
    """(m,) rotational part of each edge's gain, 1/s."""
    gamma_per_s: float
    """The achieved margin -lambda_max(S), 1/s (at least the barrier's gamma variable)."""
    gap_bound_per_s: float
    """nu / t at the last centering: how far gamma may be below the optimum, 1/s."""
    newton_steps: int
    """Newton steps taken over all centerings."""
    converged: bool
    """True if the gap bound met the settings' tolerance within the step budget."""


class _Reduced:
    """S(x) = Q^H W(x) Q for edge gains x = (a, b): W sparse (n, n), Q dense (n, d)."""

    def __init__(self, edges: IntArray, q: ComplexArray) -> None:
        self.n = q.shape[0]
        self.q = q
        self.qh = np.ascontiguousarray(q.conj().T)
        self.i = edges[:, 0]
        self.j = edges[:, 1]
        self.m = edges.shape[0]

    def __call__(self, x: FloatArray) -> ComplexArray:
        s = self.qh @ (gain_matrix(self.i, self.j, self.n, x) @ self.q)
        return np.asarray(0.5 * (s + s.conj().T))


def gain_matrix(i: IntArray, j: IntArray, n: int, x: FloatArray) -> sp.csr_matrix:
    """The SDP's W (n, n) of edge gains x = (a; b), (2m,), on edges (i, j), i < j.

    W_ij = a - i b, W_ji = conj(W_ij), and the diagonal takes only the a's,
    -sum a: W is Hermitian and linear in x, and equals EdgeGains.complex_matrix
    wherever W 1 = 0 (the b's cancel on every row).
    """
    m = i.shape[0]
    a, b = x[:m], x[m:]
    w = a - 1j * b
    rows = np.concatenate([i, j, i, j])
    cols = np.concatenate([j, i, i, j])
    vals = np.concatenate([w, w.conj(), -a.astype(complex), -a.astype(complex)])
    return sp.csr_matrix((vals, (rows, cols)), shape=(n, n))


def edge_traces(y: ComplexArray, edges: IntArray) -> FloatArray:
    """(2m,) tr(E_e Y) for the a- then the b-basis matrix of every edge, Y Hermitian (n, n).

    E^a_e = -(e_i - e_j)(e_i - e_j)^T and E^b_e = i (e_j e_i^T - e_i e_j^T), so
    that W = sum a_e E^a_e + b_e E^b_e.
    """
    i, j = edges[:, 0], edges[:, 1]
    yij = y[i, j]
    trace_a = -(y[i, i].real + y[j, j].real - 2.0 * yij.real)
    trace_b = -2.0 * yij.imag
    return np.concatenate([trace_a, trace_b])


def edge_hessian(y: ComplexArray, edges: IntArray) -> FloatArray:
    """(2m, 2m) tr(E_e Y E_f Y) over the edge basis matrices (a's then b's), Y Hermitian.

    With G_qr[e, f] = Y[end q of e, end r of f] (ends 0 = i, 1 = j) and the row
    differences Gu_r = G_0r - G_1r, expanding the traces gives
    aa = |Gu_0 - Gu_1|^2, ab = 2 Im(Gu_1 conj(Gu_0)) and
    bb = 2 Re(G_00 conj(G_11)) - 2 Re(G_01 conj(G_10)).
    """
    i, j = edges[:, 0], edges[:, 1]
    rows_i = y[i]
    rows_j = y[j]
    g00 = rows_i[:, i]
    g01 = rows_i[:, j]
    g10 = rows_j[:, i]
    g11 = rows_j[:, j]
    gu0 = g00 - g10
    gu1 = g01 - g11
    guu = gu0 - gu1
    aa = guu.real**2 + guu.imag**2
    ab = 2.0 * (gu1 * gu0.conj()).imag
    bb = 2.0 * ((g00 * g11.conj()).real - (g01 * g10.conj()).real)
    m = edges.shape[0]
    out = np.empty((2 * m, 2 * m))
    out[:m, :m] = aa
    out[:m, m:] = ab
    out[m:, :m] = ab.T
    out[m:, m:] = bb
    return out


def _cholesky(matrix: ComplexArray) -> ComplexArray | None:
    """Lower Cholesky factor of a Hermitian matrix, or None if it is not positive definite."""
    try:
        return np.asarray(sla.cholesky(matrix, lower=True, check_finite=False))
    except np.linalg.LinAlgError:
        return None


def _log_det(factor: ComplexArray) -> float:
    return float(2.0 * np.sum(np.log(np.diag(factor).real)))


def _inverse(factor: ComplexArray) -> ComplexArray:
    eye = np.eye(factor.shape[0], dtype=complex)
    inv = sla.cho_solve((factor, True), eye, check_finite=False)
    return np.asarray(0.5 * (inv + inv.conj().T))


@dataclass(frozen=True, eq=False)
class _Iterate:
    """A strictly feasible point with the Cholesky factors of its two blocks."""

    y: FloatArray
    gamma: float
    s: ComplexArray
    l1: ComplexArray
    l2: ComplexArray


def _iterate(y: FloatArray, gamma: float, s: ComplexArray, norm_bound: float) -> _Iterate | None:
    """The iterate at (y, gamma) with reduced matrix s, or None if it is not strictly feasible."""
    eye = np.eye(s.shape[0])
    l1 = _cholesky(-s - gamma * eye)
    if l1 is None:
        return None
    l2 = _cholesky(s + norm_bound * eye)
    if l2 is None:
        return None
    return _Iterate(y, gamma, s, l1, l2)


def barrier_design(
    edges: IntArray,
    basis: FloatArray,
    q: ComplexArray,
    norm_bound: float,
    settings: BarrierSettings | None = None,
) -> BarrierSolution:
    """Maximise gamma over x = basis @ y by the barrier method (see the module docstring).

    edges: (m, 2) agent pairs (i < j); basis: (2m, k) orthonormal basis of the
    edge gains (a; b) with W z = 0 and W 1 = 0; q: (n, d) orthonormal basis of
    the complement of [z, 1]; norm_bound: the bound on ||A||_2, 1/s.
    """
    cfg = BarrierSettings() if settings is None else settings
    reduced = _Reduced(edges, q)
    d = q.shape[1]
    k = basis.shape[1]
    nu = 2.0 * d
    # At y = 0, gamma = -1 both blocks are multiples of I (strictly feasible);
    # start t where the gap bound nu / t is about as large as gamma can be.
    point = _iterate(np.zeros(k), -1.0, np.zeros((d, d), dtype=complex), norm_bound)
    if point is None:  # pragma: no cover - the start is feasible by construction
        raise RuntimeError("the barrier method's start is infeasible")
    t = nu / norm_bound
    steps = 0
    converged = False

    def objective(p: _Iterate) -> float:
        return -t * p.gamma - _log_det(p.l1) - _log_det(p.l2)

    while True:
        # Centering: damped Newton on the barrier for this t.
        while steps < cfg.max_newton_steps:
            steps += 1
            inv1 = _inverse(point.l1)
            inv2 = _inverse(point.l2)
            y1 = q @ inv1 @ reduced.qh
            y2 = q @ inv2 @ reduced.qh
            y1sq = q @ (inv1 @ inv1) @ reduced.qh
            grad_x = edge_traces(y1, edges) - edge_traces(y2, edges)
            grad_g = -t + float(np.trace(inv1).real)
            hess_x = edge_hessian(y1, edges)
            hess_x += edge_hessian(y2, edges)
            system = np.empty((k + 1, k + 1))
            system[:k, :k] = basis.T @ hess_x @ basis
            system[:k, k] = basis.T @ edge_traces(y1sq, edges)
            system[k, :k] = system[:k, k]
            system[k, k] = float(np.sum(np.abs(inv1) ** 2))
            rhs = -np.concatenate([basis.T @ grad_x, [grad_g]])
            try:
                step = sla.cho_solve(sla.cho_factor(system, check_finite=False), rhs)
            except np.linalg.LinAlgError:
                step = np.linalg.lstsq(system, rhs, rcond=None)[0]
            decrement_sq = float(rhs @ step)
            if decrement_sq / 2.0 <= cfg.centering_decrement:
                break
            ds = reduced(basis @ step[:k])
            moved = _line_search(point, step, ds, decrement_sq, objective, norm_bound)
            if moved is None:
                logger.debug("barrier: line search stalled at t = %.3g", t)
                break
            point = moved
        achieved = -float(np.linalg.eigvalsh(point.s)[-1])
        gap = nu / t
        logger.info(
            "barrier: t = %.3g, gamma = %.6g 1/s, gap bound %.2g, %d Newton steps",
            t, achieved, gap, steps,
        )  # fmt: skip
        if gap <= max(cfg.relative_gap * max(achieved, 0.0), cfg.absolute_gap_per_s):
            converged = True
            break
        if steps >= cfg.max_newton_steps:
            break
        t *= cfg.t_growth
    x = basis @ point.y
    m = edges.shape[0]
    return BarrierSolution(
        a=np.asarray(x[:m].copy()),
        b=np.asarray(x[m:].copy()),
        gamma_per_s=achieved,
        gap_bound_per_s=nu / t,
        newton_steps=steps,
        converged=converged,
    )


def _line_search(
    point: _Iterate,
    step: FloatArray,
    ds: ComplexArray,
    decrement_sq: float,
    objective: Callable[[_Iterate], float],
    norm_bound: float,
) -> _Iterate | None:
    """Backtracking along ``step`` (dy; dgamma), ds = S(dy): feasible and Armijo, or None."""
    k = point.y.shape[0]
    dy, dg = step[:k], float(step[k])
    f_now = objective(point)
    alpha = 1.0
    while alpha >= 1e-12:
        trial = _iterate(
            point.y + alpha * dy, point.gamma + alpha * dg, point.s + alpha * ds, norm_bound
        )
        if trial is not None and objective(trial) <= f_now - 0.01 * alpha * decrement_sq:
            return trial
        alpha *= 0.5
    return None


def edge_array(edges: tuple[tuple[int, int], ...]) -> IntArray:
    """(m, 2) int array of a graph's edges."""
    return np.asarray(edges, dtype=np.int64).reshape(-1, 2)


def kernel_constraint(z: ComplexArray, edges: IntArray) -> FloatArray:
    """(4n, 2m) real matrix C with C (a; b) = 0 exactly when W z = 0 and W 1 = 0: A N = 0.

    The diagonal of W takes only the a's, so W 1 = 0 is the condition that the
    rotational parts b cancel on every row.
    """
    n = z.shape[0]
    m = edges.shape[0]
    i, j = edges[:, 0], edges[:, 1]
    e = np.arange(m)
    dz = z[i] - z[j]
    ones = np.ones(m, dtype=complex)
    # Column a_e: E^a z = -(e_i - e_j)(z_i - z_j), E^a 1 = 0.
    # Column b_e: E^b z = i (e_j z_i - e_i z_j), E^b 1 = i (e_j - e_i).
    rows = np.concatenate([i, j, i, j, n + i, n + j])
    cols = np.concatenate([e, e, m + e, m + e, m + e, m + e])
    vals = np.concatenate([-dz, dz, -1j * z[j], 1j * z[i], -1j * ones, 1j * ones])
    product = sp.csr_matrix((vals, (rows, cols)), shape=(2 * n, 2 * m)).toarray()
    return np.asarray(np.vstack([product.real, product.imag]))


def null_space_basis(constraint: FloatArray) -> FloatArray:
    """Orthonormal basis (cols, k) of the null space of ``constraint``, by SVD."""
    _, s, vt = np.linalg.svd(constraint, full_matrices=True)
    tol = max(constraint.shape) * np.finfo(float).eps * (s[0] if s.size else 1.0) * 1e3
    rank = int(np.sum(s > tol))
    return np.asarray(vt[rank:].T)


def barrier_parameter(agent_count: int) -> float:
    """nu of the two reduced log-det barriers, 2 (n - 2)."""
    return float(2 * (agent_count - 2))

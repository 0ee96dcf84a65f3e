"""What a gain design produced, and its verification against Theorem 1 (numpy only).

Kept apart from the solver (:mod:`guidance.gain_design`, which needs cvxpy) so that a
companion computer can read and verify a gain file designed elsewhere without the SDP stack.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from guidance.errors import GainDesignError
from guidance.formation import Formation
from guidance.gains import EdgeGains

FloatArray = NDArray[np.float64]
DesignForm = Literal["complex", "real"]
DESIGN_FORMS: tuple[DesignForm, ...] = ("complex", "real")
DesignMethod = Literal["exact", "fast"]
DESIGN_METHODS: tuple[DesignMethod, ...] = ("exact", "fast")
MethodChoice = Literal["auto", "exact", "fast"]
METHOD_CHOICES: tuple[MethodChoice, ...] = ("auto", "exact", "fast")


@dataclass(frozen=True, eq=False)
class GainDesign:
    """The result of Algorithm 1, verified independently of the solver."""

    gains: EdgeGains
    """The designed per-edge gains (the control law's A, negative semidefinite)."""
    gamma: float
    """The achieved margin: every nonzero eigenvalue of A is <= -gamma, 1/s."""
    eigenvalues: FloatArray
    """(2n,) eigenvalues of the real A, ascending, 1/s."""
    form: DesignForm
    """Which SDP form was solved (the fast method always solves the complex one)."""
    solver: str
    """The solver that produced the accepted solution (barrier for the fast method)."""
    status: str
    """optimal, or optimal_inaccurate (cvxpy's word; for the fast method: the
    step budget ran out before the gap bound met its tolerance)."""
    solve_time_s: float
    """Wall time of the accepted solve, s (for the fast method including its setup)."""
    norm_bound: float
    """The bound on the spectral norm of A used in the design, 1/s."""
    method: DesignMethod = "exact"
    """exact (the SDP through cvxpy) or fast (the structured barrier method)."""
    reduced: tuple[ReducedDesign, ...] = ()
    """Designs of the graph with each single agent removed (``guidance.member_loss``), one
    per agent in agent order; empty when the mission does not enable member loss."""

    def reduced_for(self, removed: int) -> ReducedDesign | None:
        """The design without agent ``removed``, or None if none was made."""
        return next((r for r in self.reduced if r.removed == removed), None)


@dataclass(frozen=True, eq=False)
class ReducedDesign:
    """The gains of the formation with one agent removed, or why there are none.

    The reduced formation keeps the other agents in their order: its agent k is the
    original agent ``kept[k]``.
    """

    removed: int
    """The agent whose loss this design is for (original index)."""
    kept: tuple[int, ...]
    """The remaining agents (original indices), ascending: the reduced formation's order."""
    design: GainDesign | None
    """Verified gains on the reduced graph (its own indices), or None when it breaks."""
    breaks: str | None = None
    """Why the reduced formation cannot be stabilised (None when ``design`` is set)."""


def verify_gains(
    formation: Formation, gains: EdgeGains, tolerance: float, *, norm_bound: float | None = None
) -> FloatArray:
    """Check Theorem 1's conditions with numpy; return the eigenvalues, ascending.

    A must be symmetric, have exactly four eigenvalues within ``tolerance`` of
    zero whose eigenvectors span range(N), and all others below -tolerance;
    with ``norm_bound``, no eigenvalue may exceed it in magnitude by more than
    ``tolerance``. Dense eigh of the real (2n, 2n) A: 0.3 s at n = 500.
    """
    matrix = gains.real_matrix()
    scale = max(float(np.max(np.abs(matrix))), 1.0)
    asymmetry = float(np.max(np.abs(matrix - matrix.T)))
    if asymmetry > tolerance * scale:
        raise GainDesignError(f"verification: A is not symmetric (max |A - A^T| = {asymmetry:.3g})")
    symmetric = 0.5 * (matrix + matrix.T)
    eigenvalues, vectors = np.linalg.eigh(symmetric)
    near_zero = np.abs(eigenvalues) <= tolerance
    if int(near_zero.sum()) != 4:
        raise GainDesignError(
            f"verification: expected exactly 4 zero eigenvalues, found {int(near_zero.sum())} "
            f"within {tolerance:.3g} (largest eigenvalues {np.sort(eigenvalues)[-6:].tolist()})"
        )
    if np.any(eigenvalues[~near_zero] >= 0):
        raise GainDesignError(
            f"verification: positive eigenvalue {float(eigenvalues.max()):.3g} outside the kernel"
        )
    if norm_bound is not None and float(np.max(np.abs(eigenvalues))) > norm_bound + tolerance:
        raise GainDesignError(
            f"verification: ||A||_2 = {float(np.max(np.abs(eigenvalues))):.6g} exceeds the "
            f"bound {norm_bound:g}"
        )
    kernel = formation.kernel_basis()
    basis, _ = np.linalg.qr(kernel)
    found = vectors[:, near_zero]
    outside = float(np.linalg.norm(found - basis @ (basis.T @ found)))
    if outside > 1e-4:
        raise GainDesignError(
            f"verification: the kernel of A is not range(N) (distance {outside:.3g})"
        )
    return np.asarray(eigenvalues)

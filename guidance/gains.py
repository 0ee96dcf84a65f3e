"""Gain matrices of form (3) on the edges of the sensing graph, in real and complex form.

For an edge (i, j), i < j, the block A_ij = [[a, b], [-b, a]] acts on the
relative position q_j - q_i; A_ji = A_ij^T (the graph is undirected and A is
symmetric). In complex numbers z = x + i y the same block is multiplication by
w_ij = a - i b, and A_ji by conj(w_ij), so the real 2n x 2n matrix A of (7)
is the real form of an n x n Hermitian Laplacian W.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from guidance.errors import ShapeError
from guidance.graph import SensingGraph

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class EdgeGains:
    """Per-edge gain coefficients: A_ij = [[a, b], [-b, a]] for each edge (i, j), i < j."""

    graph: SensingGraph
    """The sensing graph the gains live on."""
    a: FloatArray
    """(m,) symmetric part of each edge's block, 1/s."""
    b: FloatArray
    """(m,) rotational part of each edge's block, 1/s (sign for the (i, j), i < j, direction)."""

    def __post_init__(self) -> None:
        m = len(self.graph.edges)
        if self.a.shape != (m,) or self.b.shape != (m,):
            raise ShapeError(
                f"edge gains: expected a and b of shape ({m},), got {self.a.shape}, {self.b.shape}"
            )

    @classmethod
    def from_real_matrix(cls, graph: SensingGraph, matrix: FloatArray) -> EdgeGains:
        """Read (a, b) off the off-diagonal blocks of a real (2n, 2n) gain matrix."""
        n = graph.agent_count
        if matrix.shape != (2 * n, 2 * n):
            raise ShapeError(f"gain matrix: expected ({2 * n}, {2 * n}), got {matrix.shape}")
        e = np.asarray(graph.edges, dtype=np.int64).reshape(-1, 2)
        i, j = e[:, 0], e[:, 1]
        a = 0.5 * (matrix[2 * i, 2 * j] + matrix[2 * i + 1, 2 * j + 1])
        b = 0.5 * (matrix[2 * i, 2 * j + 1] - matrix[2 * i + 1, 2 * j])
        return cls(graph, np.asarray(a, dtype=float), np.asarray(b, dtype=float))

    @classmethod
    def from_complex_matrix(cls, graph: SensingGraph, matrix: NDArray[np.complex128]) -> EdgeGains:
        """Read (a, b) off a complex (n, n) Hermitian gain matrix: w_ij = a - i b."""
        n = graph.agent_count
        if matrix.shape != (n, n):
            raise ShapeError(f"complex gain matrix: expected ({n}, {n}), got {matrix.shape}")
        e = np.asarray(graph.edges, dtype=np.int64).reshape(-1, 2)
        w = 0.5 * (matrix[e[:, 0], e[:, 1]] + np.conj(matrix[e[:, 1], e[:, 0]]))
        return cls(graph, np.asarray(w.real, dtype=float), np.asarray(-w.imag, dtype=float))

    def scaled(self, factor: float) -> EdgeGains:
        """These gains multiplied by ``factor``."""
        return EdgeGains(self.graph, self.a * factor, self.b * factor)

    def directed_blocks(self) -> tuple[NDArray[np.int64], NDArray[np.int64], FloatArray]:
        """(owner (2m,), neighbour (2m,), blocks (2m, 2, 2)): A_owner,neighbour, both ways."""
        owner, neighbour = self.graph.directed_edges()
        a = np.concatenate([self.a, self.a])
        b = np.concatenate([self.b, -self.b])
        blocks = np.empty((a.shape[0], 2, 2))
        blocks[:, 0, 0] = a
        blocks[:, 0, 1] = b
        blocks[:, 1, 0] = -b
        blocks[:, 1, 1] = a
        return owner, neighbour, blocks

    def agent_blocks(self, agent: int) -> tuple[tuple[int, ...], FloatArray]:
        """The neighbours of ``agent`` (ascending) and their blocks A_agent,j, (k, 2, 2)."""
        owner, neighbour, blocks = self.directed_blocks()
        mine = np.nonzero(owner == agent)[0]
        order = mine[np.argsort(neighbour[mine])]
        return tuple(int(j) for j in neighbour[order]), blocks[order]

    def real_matrix(self) -> FloatArray:
        """The paper's block-Laplacian A of (7), (2n, 2n): diagonal blocks are -sum of the row."""
        n = self.graph.agent_count
        owner, neighbour, blocks = self.directed_blocks()
        matrix = np.zeros((n, n, 2, 2))
        matrix[owner, neighbour] = blocks
        np.add.at(matrix, (owner, owner), -blocks)
        return np.asarray(matrix.transpose(0, 2, 1, 3).reshape(2 * n, 2 * n))

    def complex_matrix(self) -> NDArray[np.complex128]:
        """The Hermitian Laplacian W, (n, n), with W_ij = a - i b and rows summing to zero."""
        n = self.graph.agent_count
        owner, neighbour, blocks = self.directed_blocks()
        w = blocks[:, 0, 0] - 1j * blocks[:, 0, 1]
        matrix = np.zeros((n, n), dtype=complex)
        matrix[owner, neighbour] = w
        np.add.at(matrix, (owner, owner), -w)
        return matrix

"""The desired formation: agent coordinates in an arbitrary embedding."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from guidance.errors import FormationError, check_shape
from guidance.graph import SensingGraph

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Formation:
    """Desired agent positions q*, (n, 2) in metres, in any frame (ENU by convention)."""

    positions_m: FloatArray
    """(n, 2) desired coordinates of the agents, m."""

    @classmethod
    def from_positions(cls, positions_m: ArrayLike, min_separation_m: float = 1e-6) -> Formation:
        """Validate and freeze a formation; coincident agents raise FormationError."""
        q = np.array(positions_m, dtype=float)
        check_shape("formation positions_m", q.shape, (None, 2))
        if q.shape[0] < 2:
            raise FormationError(f"a formation needs at least 2 agents, got {q.shape[0]}")
        if not np.all(np.isfinite(q)):
            raise FormationError("formation positions must be finite")
        pairs = coincident_pairs(q, min_separation_m)
        if pairs:
            i, j = pairs[0]
            raise FormationError(
                f"agents {i} and {j} coincide at {q[i].tolist()} (closer than {min_separation_m} m)"
            )
        q.setflags(write=False)
        return cls(q)

    @property
    def agent_count(self) -> int:
        """Number of agents n."""
        return int(self.positions_m.shape[0])

    def complex_positions(self) -> NDArray[np.complex128]:
        """(n,) positions as complex numbers z = x + i y."""
        return np.asarray(self.positions_m[:, 0] + 1j * self.positions_m[:, 1])

    def stacked(self) -> FloatArray:
        """q* as the paper's stacked (2n,) vector [x1, y1, x2, y2, ...]."""
        return np.asarray(self.positions_m.reshape(-1))

    def rotated_stacked(self) -> FloatArray:
        """The paper's q*-bar: the formation rotated by 90 degrees, stacked (2n,)."""
        rotated = np.stack([-self.positions_m[:, 1], self.positions_m[:, 0]], axis=1)
        return np.asarray(rotated.reshape(-1))

    def kernel_basis(self) -> FloatArray:
        """N = [q*, q*-bar, 1, 1-bar], (2n, 4): the required kernel of the gain matrix."""
        n = self.agent_count
        ones = np.tile([1.0, 0.0], n)
        ones_bar = np.tile([0.0, 1.0], n)
        return np.stack([self.stacked(), self.rotated_stacked(), ones, ones_bar], axis=1)

    def edge_lengths_m(self, graph: SensingGraph) -> FloatArray:
        """(m,) length of each graph edge in the desired formation, m."""
        e = np.asarray(graph.edges, dtype=np.int64).reshape(-1, 2)
        return np.asarray(
            np.linalg.norm(self.positions_m[e[:, 1]] - self.positions_m[e[:, 0]], axis=1)
        )

    def size_m(self) -> float:
        """RMS distance of the agents from their centroid, m."""
        centred = self.positions_m - self.positions_m.mean(axis=0)
        return float(np.sqrt(np.mean(np.sum(centred**2, axis=1))))

    def is_collinear(self, tolerance: float = 1e-9) -> bool:
        """True if all agents lie on one line (relative to the formation's size)."""
        centred = self.positions_m - self.positions_m.mean(axis=0)
        s = np.linalg.svd(centred, compute_uv=False)
        return bool(s[1] <= tolerance * max(s[0], 1e-300))


def coincident_pairs(positions_m: FloatArray, min_separation_m: float) -> list[tuple[int, int]]:
    """All pairs (i, j), i < j, closer than ``min_separation_m``."""
    diff = positions_m[:, None, :] - positions_m[None, :, :]
    dist = np.linalg.norm(diff, axis=-1)
    i, j = np.nonzero(np.triu(dist < min_separation_m, k=1))
    return [(int(a), int(b)) for a, b in zip(i, j, strict=True)]


def jittered_grid(
    n: int,
    rng: np.random.Generator,
    spacing_m: float = 10.0,
    jitter_m: float = 1.0,
    *,
    row_sign: Literal[1, -1] = 1,
) -> tuple[Formation, SensingGraph]:
    """n agents on a square grid of ``spacing_m`` (row by row: along +x, the rows stepping
    along +y, or along -y with ``row_sign`` -1), each coordinate jittered by a normal of
    ``jitter_m``; the sensing graph has the 4-neighbour edges plus one diagonal per cell (a
    generic formation the graph can stabilise). The benchmarks', tests' and convergence
    study's large formations."""
    cols = int(np.ceil(np.sqrt(n)))
    index = np.arange(n)
    positions = np.column_stack([index % cols, row_sign * (index // cols)]).astype(float)
    positions *= spacing_m
    positions += rng.normal(scale=jitter_m, size=positions.shape)
    edges = []
    for k in range(n):
        r, c = divmod(k, cols)
        for dr, dc in ((0, 1), (1, 0), (1, 1)):
            j = (r + dr) * cols + c + dc
            if c + dc < cols and j < n:
                edges.append((k, j))
    return Formation.from_positions(positions), SensingGraph.from_edges(n, edges)

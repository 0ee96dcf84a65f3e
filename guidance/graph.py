"""The undirected sensing graph: who measures whose relative position."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from guidance.errors import GraphError


@dataclass(frozen=True)
class SensingGraph:
    """An undirected graph on agents 0..n-1; each edge (i, j) has i < j."""

    agent_count: int
    """Number of agents n."""
    edges: tuple[tuple[int, int], ...]
    """Undirected edges, each as (i, j) with i < j, sorted, no duplicates."""

    @classmethod
    def from_edges(cls, agent_count: int, edges: Iterable[Iterable[int]]) -> SensingGraph:
        """Build and validate a graph; raises GraphError naming the offending edge."""
        if agent_count < 1:
            raise GraphError(f"agent count must be positive, got {agent_count}")
        normalised: set[tuple[int, int]] = set()
        for k, edge in enumerate(edges):
            pair = tuple(edge)
            if len(pair) != 2:
                raise GraphError(f"edge {k}: expected two agent indices, got {list(pair)}")
            i, j = (int(x) for x in pair)
            for a in (i, j):
                if not 0 <= a < agent_count:
                    raise GraphError(
                        f"edge {k} ({i}, {j}): agent index {a} out of range 0..{agent_count - 1}"
                    )
            if i == j:
                raise GraphError(f"edge {k} ({i}, {j}): an agent cannot be its own neighbour")
            normalised.add((min(i, j), max(i, j)))
        graph = cls(agent_count, tuple(sorted(normalised)))
        return graph

    def neighbours(self, agent: int) -> tuple[int, ...]:
        """The neighbours of ``agent``, ascending."""
        out = [j for i, j in self.edges if i == agent] + [i for i, j in self.edges if j == agent]
        return tuple(sorted(out))

    def degrees(self) -> NDArray[np.int64]:
        """(n,) number of neighbours of each agent."""
        deg = np.zeros(self.agent_count, dtype=np.int64)
        for i, j in self.edges:
            deg[i] += 1
            deg[j] += 1
        return deg

    def directed_edges(self) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """(2m,) owner and neighbour arrays: each undirected edge in both directions."""
        e = np.asarray(self.edges, dtype=np.int64).reshape(-1, 2)
        owner = np.concatenate([e[:, 0], e[:, 1]])
        neighbour = np.concatenate([e[:, 1], e[:, 0]])
        return owner, neighbour

    def components(self) -> list[list[int]]:
        """Connected components, each a sorted list of agents."""
        parent = list(range(self.agent_count))

        def find(a: int) -> int:
            while parent[a] != a:
                parent[a] = parent[parent[a]]
                a = parent[a]
            return a

        for i, j in self.edges:
            parent[find(i)] = find(j)
        groups: dict[int, list[int]] = {}
        for a in range(self.agent_count):
            groups.setdefault(find(a), []).append(a)
        return sorted(groups.values())

    def is_connected(self) -> bool:
        """True if every agent is reachable from every other."""
        return len(self.components()) == 1

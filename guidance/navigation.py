"""The desired direction p: one heading, or the legs of a waypoint route.

Theorem 2 needs p identical for all agents. A route keeps it so: on leg k
every agent flies along wp[k] -> wp[k+1], and an agent moves to the next leg
when it passes the line through wp[k+1] perpendicular to the leg. Each agent
decides that from its own position, so no communication is needed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from guidance.errors import RouteError, check_shape

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True, eq=False)
class DirectionPlan:
    """A constant ENU direction, or a route of ENU waypoints (m)."""

    waypoints_m: FloatArray | None
    """(w, 2) route waypoints, east/north m, w >= 2; None for a constant direction."""
    constant_direction: FloatArray | None
    """(2,) unit ENU direction when there is no route."""

    @classmethod
    def constant(cls, direction: ArrayLike) -> DirectionPlan:
        """A plan that always points along ``direction`` (2,), normalised."""
        p = np.asarray(direction, dtype=float)
        check_shape("direction", p.shape, (2,))
        norm = float(np.linalg.norm(p))
        if not np.isfinite(norm) or norm < 1e-12:
            raise RouteError(f"the desired direction must be a nonzero vector, got {p.tolist()}")
        unit = p / norm
        unit.setflags(write=False)
        return cls(None, unit)

    @classmethod
    def route(cls, waypoints_m: ArrayLike) -> DirectionPlan:
        """A plan through ``waypoints_m`` (w, 2), w >= 2, consecutive points distinct."""
        w = np.array(waypoints_m, dtype=float)
        check_shape("waypoints_m", w.shape, (None, 2))
        if w.shape[0] < 2:
            raise RouteError("a route needs at least two waypoints")
        lengths = np.linalg.norm(np.diff(w, axis=0), axis=1)
        if np.any(lengths < 1e-9):
            k = int(np.argmin(lengths))
            raise RouteError(f"waypoints {k} and {k + 1} coincide")
        w.setflags(write=False)
        return cls(w, None)

    @property
    def leg_count(self) -> int:
        """Number of legs (1 for a constant direction)."""
        return 1 if self.waypoints_m is None else int(self.waypoints_m.shape[0] - 1)

    def leg_directions(self) -> FloatArray:
        """(legs, 2) unit direction of each leg."""
        if self.waypoints_m is None:
            if self.constant_direction is None:
                raise RouteError("a plan needs a direction or waypoints (use the constructors)")
            return self.constant_direction[None, :]
        d = np.diff(self.waypoints_m, axis=0)
        return np.asarray(d / np.linalg.norm(d, axis=1, keepdims=True))

    def advance(self, positions_m: ArrayLike, legs: ArrayLike) -> IntArray:
        """Each agent's leg (n,) after checking whether it passed its leg's end.

        positions_m: (n, 2) ENU positions; legs: (n,) current leg indices.
        """
        leg = np.asarray(legs, dtype=np.int64).copy()
        if self.waypoints_m is None:
            return leg
        q = np.asarray(positions_m, dtype=float)
        directions = self.leg_directions()
        for _ in range(self.leg_count):
            active = leg < self.leg_count - 1
            if not np.any(active):
                break
            end = self.waypoints_m[leg + 1]
            passed = np.sum((q - end) * directions[leg], axis=1) >= 0.0
            moved = active & passed
            if not np.any(moved):
                break
            leg[moved] += 1
        return leg

    def directions(self, legs: ArrayLike) -> FloatArray:
        """(n, 2) unit desired direction of each agent from its leg (n,)."""
        return np.asarray(self.leg_directions()[np.asarray(legs, dtype=np.int64)])

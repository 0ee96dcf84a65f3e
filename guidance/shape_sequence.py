"""Changing shape in flight: a sequence of formations, each starting at a time or waypoint.

Stage 0 is the mission's formation, in force from the start. Stage s >= 1 starts when its
condition holds: the agent's own clock reaches ``start_time_s`` (the same instant for
every UAV), or the agent reaches waypoint ``start_waypoint`` (it takes that leg of the
route, decided from its own position as the legs are). Each stage has its own gains,
designed before the flight. Over ``transition_s`` after its start the formation term
moves from the previous stages' blend to the new stage's by a smoothstep b(t) (C1, from
0 to 1): u = (1 - b) u_before + b u_s. The command (21) saturates whatever u is, so a
change never takes a command beyond the Dubins limits, and since b is continuous in time
the commands change continuously.

One blend function serves the on-board law and the vectorised one, so the two agree.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from guidance.control_laws import (
    AgentGains,
    FormationLaw,
    LawParameters,
    formation_term_for_agent,
    unicycle_command,
)
from guidance.formation import Formation

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class ShapeStage:
    """One formation of a sequence and when it starts."""

    name: str
    """The stage's name (for errors and tables)."""
    formation: Formation
    """q* of the stage (n, 2), m, in the mission's formation frame."""
    start_time_s: float | None = None
    """Start on each agent's own clock, s; None when the stage starts at a waypoint."""
    start_waypoint: int | None = None
    """Start when the agent takes the leg from this waypoint (index into the route)."""


@dataclass(frozen=True, eq=False)
class ShapeSequence:
    """The stages (stage 0: the mission's formation, from the start) and the blend time."""

    stages: tuple[ShapeStage, ...]
    """Stage 0 first; a stage starts only after the one before it has."""
    transition_s: float
    """Time over which the formation term moves to a new stage's, s (> 0)."""

    @property
    def stage_count(self) -> int:
        """Number of stages S."""
        return len(self.stages)


def smoothstep(x: ArrayLike) -> FloatArray:
    """3 x^2 - 2 x^3 on [0, 1], 0 below, 1 above: the blend progress."""
    s = np.clip(np.asarray(x, dtype=float), 0.0, 1.0)
    return np.asarray(s * s * (3.0 - 2.0 * s))


class StageClock:
    """When each stage started for each agent, fed the agents' clocks and legs.

    started_s: (S, n) start time of each stage per agent, s (NaN: not yet). A time
    condition starts at its ``start_time_s`` exactly; a waypoint one at the time the
    agent was seen on the new leg.
    """

    def __init__(self, sequence: ShapeSequence, agents: int) -> None:
        self.sequence = sequence
        self.started_s = np.full((sequence.stage_count, agents), np.nan)
        self.started_s[0] = -np.inf

    def update(self, time_s: float, legs: ArrayLike) -> None:
        """Start the stages whose conditions hold at ``time_s`` with the agents on ``legs`` (n,)."""
        leg = np.asarray(legs, dtype=np.int64)
        for s, stage in enumerate(self.sequence.stages[1:], start=1):
            ready = ~np.isnan(self.started_s[s - 1]) & np.isnan(self.started_s[s])
            if stage.start_time_s is not None:
                met = ready & (time_s >= stage.start_time_s - 1e-9)
                self.started_s[s, met] = np.maximum(stage.start_time_s, self.started_s[s - 1, met])
            else:
                met = ready & (leg >= (stage.start_waypoint or 0))
                self.started_s[s, met] = time_s

    def progress(self, time_s: float) -> FloatArray:
        """(S, n) blend progress b_s of each stage for each agent at ``time_s``."""
        elapsed = time_s - self.started_s
        with np.errstate(invalid="ignore"):
            b = smoothstep(np.where(np.isnan(elapsed), -1.0, elapsed / self.sequence.transition_s))
        b[0] = 1.0
        return b


def blend_terms(terms: Sequence[FloatArray], progress: Sequence[ArrayLike]) -> FloatArray:
    """u = (1 - b_s) u + b_s u_s for s = 1.. in order, from u_0: terms (..., 2) per stage,
    progress (...) per stage. Exactly u_0 while every later b_s is 0."""
    u = np.asarray(terms[0], dtype=float)
    for term, b in zip(terms[1:], progress[1:], strict=True):
        weight = np.asarray(b, dtype=float)[..., None]
        u = (1.0 - weight) * u + weight * np.asarray(term, dtype=float)
    return np.asarray(u)


@dataclass(frozen=True, eq=False)
class SequenceLaw:
    """The vectorised law of a shape sequence: one FormationLaw per stage, same parameters."""

    laws: tuple[FormationLaw, ...]
    """Stage s's law (its gains times the mission's gain scale)."""
    sequence: ShapeSequence
    """The stages and the transition time."""

    @property
    def agent_count(self) -> int:
        """Number of agents n."""
        return self.laws[0].agent_count

    @property
    def params(self) -> LawParameters:
        """The parameters all stages share."""
        return self.laws[0].params

    def commands(self, poses: ArrayLike, directions: ArrayLike, progress: ArrayLike) -> FloatArray:
        """(n, 2) [v_m_s, omega_rad_s] from poses (n, 3), directions (n, 2), progress (S, n)."""
        x = np.asarray(poses, dtype=float)
        p = np.asarray(directions, dtype=float)
        b = np.asarray(progress, dtype=float)
        terms = [law.formation_term(x[:, :2], p) for law in self.laws]
        u = blend_terms(terms, list(b))
        heading = np.stack([np.cos(x[:, 2]), np.sin(x[:, 2])], axis=-1)
        v, omega = unicycle_command(u, heading, p, self.params)
        return np.stack([v, omega], axis=-1)


@dataclass(frozen=True, eq=False)
class AgentShapes:
    """One UAV's share of a shape sequence: what its node loads before the mission."""

    sequence: ShapeSequence
    """The stages and the transition time."""
    stage_gains: tuple[AgentGains, ...]
    """Its gains for each stage (neighbours in the same order in every stage)."""

    def __post_init__(self) -> None:
        if len(self.stage_gains) != self.sequence.stage_count:
            raise ValueError(
                f"{len(self.stage_gains)} stage gains for {self.sequence.stage_count} stages"
            )
        first = self.stage_gains[0].neighbours
        if any(g.neighbours != first for g in self.stage_gains):
            raise ValueError("every stage must have the same neighbours (one sensing graph)")


def sequence_agent_command(
    relative_positions_m: ArrayLike,
    heading: ArrayLike,
    direction: ArrayLike,
    stage_gains: Sequence[AgentGains],
    progress: ArrayLike,
    params: LawParameters,
    formation_gain: float = 1.0,
) -> tuple[float, float]:
    """The on-board law of a sequence: as agent_command, with stage s's gains and the
    agent's blend progress (S,); all vectors in the agent's own frame."""
    h = np.asarray(heading, dtype=float)
    p = np.asarray(direction, dtype=float)
    b = np.asarray(progress, dtype=float)
    terms = [
        formation_term_for_agent(relative_positions_m, g, params.scale_term, params.orientation, p)
        for g in stage_gains
    ]
    u = blend_terms(terms, list(b))
    if formation_gain != 1.0:
        u = formation_gain * u
    v, omega = unicycle_command(u, h, p, params)
    return float(v), float(omega)

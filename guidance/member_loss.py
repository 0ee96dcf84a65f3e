"""Losing a member: gains for the formation without each single agent, and the node's switch.

Design time (:func:`design_reduced`): for every agent k, the formation and the sensing graph
with k removed (the others keep their order) are designed and verified like the full one.
A loss that leaves an agent with fewer than two neighbours, disconnects the graph, or makes
the design fail (any GainDesignError) is recorded with the reason, naming k: the remaining
UAVs then keep today's behaviour for that loss (the formation term off, flying along p,
for the neighbours of k).

Flight (:class:`MemberLossTracker`, inside the guidance node): the node notes when it last
heard each agent (graph neighbours and every other aircraft it hears: ADS-B or telemetry).
An agent heard at least once and then silent for ``after_s`` (longer than the node's
neighbour timeout, which turns the formation term off first) is lost. When exactly one
agent is lost and its reduced design exists, the node flies its own share of the reduced
gains; when the agent is heard again, the full gains come back. With two or more agents
lost the full gains stay (no design for that graph): the neighbours' staleness then turns
the formation term off as it does without member loss.

The decision is each node's own, from what it hears: UAVs that do not all hear the lost one
fall silent at the same time switch within the time their reports differ. An agent never
heard is not declared lost (it may be out of ADS-B range from the start).

Numpy only, except :func:`design_reduced`, which imports the gain design (cvxpy) when run.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from guidance.control_laws import AgentGains
from guidance.errors import GainDesignError
from guidance.formation import Formation
from guidance.gain_record import GainDesign, MethodChoice, ReducedDesign
from guidance.graph import SensingGraph

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class MemberLossConfig:
    """``guidance.member_loss``: switch to the reduced gains when a member goes silent."""

    after_s: float
    """An agent silent this long (autopilot clock) is lost, s; longer than the node's
    neighbour timeout."""


def reduced_problem(
    formation: Formation, graph: SensingGraph, removed: int
) -> tuple[Formation, SensingGraph, tuple[int, ...]]:
    """The formation and graph without agent ``removed``, and the kept agents (original
    indices, ascending; the reduced problem's agent k is ``kept[k]``)."""
    n = formation.agent_count
    if not 0 <= removed < n:
        raise ValueError(f"removed agent {removed} out of range 0..{n - 1}")
    kept = tuple(i for i in range(n) if i != removed)
    local = {agent: k for k, agent in enumerate(kept)}
    edges = [(local[i], local[j]) for i, j in graph.edges if removed not in (i, j)]
    reduced_graph = SensingGraph.from_edges(n - 1, edges)
    reduced_formation = Formation.from_positions(formation.positions_m[list(kept)])
    return reduced_formation, reduced_graph, kept


def loss_breaks(graph: SensingGraph, removed: int) -> str | None:
    """Why losing ``removed`` leaves a graph that cannot be stabilised (original indices),
    or None if the structure allows it."""
    degrees = graph.degrees().copy()
    for i, j in graph.edges:
        if removed in (i, j):
            degrees[j if i == removed else i] -= 1
    low = [int(i) for i in np.nonzero(degrees < 2)[0] if i != removed]
    if low:
        return f"losing agent {removed} leaves agents {low} with fewer than two neighbours"
    if graph.agent_count - 1 < 3:
        return f"losing agent {removed} leaves fewer than three agents"
    kept = [i for i in range(graph.agent_count) if i != removed]
    local = {agent: k for k, agent in enumerate(kept)}
    rest = SensingGraph.from_edges(
        len(kept), [(local[i], local[j]) for i, j in graph.edges if removed not in (i, j)]
    )
    if not rest.is_connected():
        parts = [[kept[k] for k in part] for part in rest.components()]
        return f"losing agent {removed} disconnects the sensing graph: components {parts}"
    return None


def design_reduced(
    formation: Formation,
    graph: SensingGraph,
    *,
    norm_bound: float,
    form: str,
    method: MethodChoice = "auto",
) -> tuple[ReducedDesign, ...]:
    """A design of the formation without each single agent, in agent order.

    Losses that break the formation are returned with ``breaks`` set (and logged as a
    warning naming the agent); nothing is raised for them.
    """
    from guidance import gain_design  # the SDP (cvxpy): only where gains are designed

    out = []
    for removed in range(formation.agent_count):
        reduced_formation, reduced_graph, kept = reduced_problem(formation, graph, removed)
        reason = loss_breaks(graph, removed)
        design: GainDesign | None = None
        if reason is None:
            try:
                design = gain_design.design_gains(
                    reduced_formation,
                    reduced_graph,
                    norm_bound=norm_bound,
                    form=form,  # type: ignore[arg-type]
                    method=gain_design.design_method(method, reduced_formation.agent_count),
                )
            except GainDesignError as err:
                reason = f"losing agent {removed}: the reduced formation's design failed: {err}"
        if reason is not None:
            logger.info("member loss: %s; the others keep the full gains for it", reason)
        out.append(ReducedDesign(removed, kept, design, reason))
    return tuple(out)


@dataclass(frozen=True, eq=False)
class MemberLossPlan:
    """One node's share of the reduced designs: what it flies when an agent is lost."""

    after_s: float
    """An agent silent this long is lost, s."""
    agents: tuple[int, ...]
    """Every other agent of the formation (original indices)."""
    gains_without: dict[int, AgentGains]
    """This agent's gains (original neighbour indices) in the formation without each agent
    whose loss can be flown; agents whose loss breaks the formation are absent."""


def agent_plan(
    reduced: tuple[ReducedDesign, ...],
    agent: int,
    agent_count: int,
    after_s: float,
    gain_scale: float,
    graph: SensingGraph,
    edge_distances_m: np.ndarray | None,
) -> MemberLossPlan:
    """``agent``'s :class:`MemberLossPlan` from the reduced designs of the formation.

    ``gain_scale`` multiplies the designed gains (the mission's); ``edge_distances_m`` are
    the full graph's (m,) desired distances of the fixed-scale law, or None.
    """
    lookup = {edge: k for k, edge in enumerate(graph.edges)}
    gains_without: dict[int, AgentGains] = {}
    for r in reduced:
        if r.removed == agent or r.design is None:
            continue
        kept = r.kept
        local = kept.index(agent)
        reduced_edges = r.design.gains.graph.edges
        distances = (
            None
            if edge_distances_m is None
            else np.array([edge_distances_m[lookup[(kept[i], kept[j])]] for i, j in reduced_edges])
        )
        share = AgentGains.for_agent(r.design.gains.scaled(gain_scale), local, distances)
        gains_without[r.removed] = AgentGains(
            tuple(kept[j] for j in share.neighbours), share.blocks, share.desired_distances_m
        )
    others = tuple(i for i in range(agent_count) if i != agent)
    return MemberLossPlan(after_s, others, gains_without)


class MemberLossTracker:
    """Sans-I/O: fed the times agents are heard, it says which gains the node flies."""

    def __init__(self, plan: MemberLossPlan, agent: int) -> None:
        self.plan = plan
        self.agent = agent
        self._heard_s: dict[int, float] = {}
        self._flying_without: int | None = None
        self._unflyable_reported: tuple[int, ...] = ()

    @property
    def flying_without(self) -> int | None:
        """The lost agent whose reduced gains are flown, or None (full gains)."""
        return self._flying_without

    def reset(self) -> None:
        """Forget every time heard (the autopilot clock restarted)."""
        self._heard_s.clear()
        self._flying_without = None
        self._unflyable_reported = ()

    def heard(self, agent: int, time_s: float) -> None:
        """A report of ``agent`` stamped ``time_s`` (autopilot clock) arrived."""
        if agent == self.agent:
            return
        previous = self._heard_s.get(agent)
        if previous is None or time_s > previous:
            self._heard_s[agent] = time_s

    def lost(self, now_s: float) -> tuple[int, ...]:
        """Agents heard before and silent for more than ``after_s`` at ``now_s``."""
        return tuple(
            j
            for j in self.plan.agents
            if j in self._heard_s and now_s - self._heard_s[j] > self.plan.after_s
        )

    def gains(self, now_s: float, full: AgentGains) -> AgentGains:
        """The gains to fly at ``now_s``: the reduced ones for a single lost agent whose
        loss can be flown, else ``full``."""
        lost = self.lost(now_s)
        without = lost[0] if len(lost) == 1 and lost[0] in self.plan.gains_without else None
        unflyable = lost if lost and without is None else ()
        if unflyable and unflyable != self._unflyable_reported:
            logger.warning(
                "agent %d: agents %s silent for more than %.1f s at t = %.2f s: no design "
                "without %s, full gains kept (neighbours of a lost agent fly along p)",
                self.agent,
                list(lost),
                self.plan.after_s,
                now_s,
                "them" if len(lost) > 1 else "it",
            )
        self._unflyable_reported = unflyable
        if without != self._flying_without:
            if without is not None:
                logger.warning(
                    "agent %d: agent %d silent for more than %.1f s at t = %.2f s: flying the "
                    "gains of the formation without it",
                    self.agent,
                    without,
                    self.plan.after_s,
                    now_s,
                )
            else:
                logger.warning(
                    "agent %d: %s at t = %.2f s: full gains back",
                    self.agent,
                    f"agents {list(lost)} lost" if lost else f"agent {self._flying_without} heard",
                    now_s,
                )
            self._flying_without = without
        return full if without is None else self.plan.gains_without[without]

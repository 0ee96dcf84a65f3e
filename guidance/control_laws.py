"""The control laws (2), (9), (20) and (21)-(24).

Every law is written once, on arrays with any leading batch shape, so that the
function one agent evaluates on board and the vectorised form the simulator
uses run the same lines. The on-board form takes only what the agent measures
in its own local frame: the relative positions of its neighbours, its own
heading and the desired direction, all in that frame.

Units: positions in m, speeds in m/s, turn rates in rad/s. As in the paper,
the turn-rate command (20) is the lateral component of u + c p, in m/s, read
as rad/s: ``turn_gain_rad_per_m`` (1 in the paper) makes that factor explicit.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from guidance.errors import ShapeError, check_shape
from guidance.gains import EdgeGains

FloatArray = NDArray[np.float64]
ShapingName = Literal["arctan", "tanh"]
SHAPINGS: tuple[ShapingName, ...] = ("arctan", "tanh")


@dataclass(frozen=True)
class DubinsLimits:
    """The Dubins constraints (15)."""

    v_min_m_s: float
    """Minimum airspeed, m/s (> 0)."""
    v_max_m_s: float
    """Maximum airspeed, m/s (> v_min_m_s)."""
    omega_max_rad_s: float
    """Maximum turn rate magnitude, rad/s (> 0)."""

    def __post_init__(self) -> None:
        values = (self.v_min_m_s, self.v_max_m_s, self.omega_max_rad_s)
        if not all(np.isfinite(v) for v in values):
            raise ValueError(f"Dubins limits must be finite, got {values}")
        if not 0 < self.v_min_m_s < self.v_max_m_s:
            raise ValueError(
                f"Dubins limits need 0 < v_min < v_max, got {self.v_min_m_s}, {self.v_max_m_s}"
            )
        if self.omega_max_rad_s <= 0:
            raise ValueError(f"omega_max must be positive, got {self.omega_max_rad_s}")

    @property
    def u_max_m_s(self) -> float:
        """The saturation level of the formation term in (22): (v_max - v_min) / 2, m/s."""
        return 0.5 * (self.v_max_m_s - self.v_min_m_s)

    @property
    def min_turn_radius_m(self) -> float:
        """R_min = v_min / omega_max, m."""
        return self.v_min_m_s / self.omega_max_rad_s


@dataclass(frozen=True)
class ScaleTerm:
    """The fixed-scale term of (9): f(d_ij - d*_ij) (q_j - q_i) with f = gain * shaping."""

    shaping: ShapingName
    """arctan or tanh."""
    gain_per_s: float
    """The factor 1/k in front of the shaping function, 1/s."""

    def __post_init__(self) -> None:
        if self.shaping not in SHAPINGS:
            raise ValueError(f"scale shaping must be one of {SHAPINGS}, got {self.shaping!r}")
        if not (np.isfinite(self.gain_per_s) and self.gain_per_s > 0):
            raise ValueError(f"scale gain must be positive, got {self.gain_per_s}")

    def f(self, distance_error_m: ArrayLike) -> FloatArray:
        """f(x) for distance errors x in m: bounded, odd, f(0) = 0, x f(x) > 0."""
        x = np.asarray(distance_error_m, dtype=float)
        shaped = np.arctan(x) if self.shaping == "arctan" else np.tanh(x)
        return np.asarray(self.gain_per_s * shaped)


@dataclass(frozen=True)
class OrientationTerm:
    """The orientation term added to (9): k_o sum_j ((q_j - q_i) - R(p) (q*_j - q*_i)).

    Displacement-based formation control (Oh, Park and Ahn, "A survey of multi-agent
    formation control", Automatica 53, 2015, section 4): each agent drives its measured
    displacements towards the desired ones, which needs the desired ones in a frame it
    shares with its neighbours. Here that frame is p's: R(p) turns the formation frame
    (+x along p, +y to its left) into the agent's, and every agent knows p in its own
    frame, so the term needs no common compass and is invariant to rotations and
    translations of the agent's frame, like (2).

    Why R(p) q* is then the only equilibrium up to translation: stacked, the term is
    -k_o (L (x) I2) (q - R q*), with L the graph Laplacian, and A (R q*) = 0 because R q*
    is a rotation of q* (in the kernel of the paper's A). So u = (A - k_o L (x) I2) e with
    e = q - R q*. Both A (designed negative semidefinite) and -L (x) I2 are negative
    semidefinite, so u = 0 iff e lies in both kernels: ker A = {translations, rotations
    and scalings of q*}, ker L (x) I2 = {translations} (the graph is connected). Their
    intersection is the translations, so the size is fixed as well as the orientation:
    neither the scale term nor the free-scale drift remains. With the fixed-scale term
    f vanishes at the same point (d_ij = d*_ij), so it keeps the equilibrium.
    """

    gain_per_s: float
    """k_o, 1/s (> 0)."""

    def __post_init__(self) -> None:
        if not (np.isfinite(self.gain_per_s) and self.gain_per_s > 0):
            raise ValueError(f"orientation gain must be positive, got {self.gain_per_s}")


def rotate_to_direction(offsets: ArrayLike, direction: ArrayLike) -> FloatArray:
    """R(p) d: formation-frame offsets (..., 2) (+x along p) into the frame p (..., 2) is in."""
    d = np.asarray(offsets, dtype=float)
    p = np.asarray(direction, dtype=float)
    px, py = p[..., 0], p[..., 1]
    dx, dy = d[..., 0], d[..., 1]
    return np.stack([px * dx - py * dy, py * dx + px * dy], axis=-1)


@dataclass(frozen=True)
class LawParameters:
    """What a UAV's law needs besides gains and measurements."""

    speed_m_s: float
    """The desired speed c, m/s."""
    limits: DubinsLimits
    """The Dubins constraints (15)."""
    scale_term: ScaleTerm | None = None
    """The fixed-scale term of (9); None for the free-scale law (2)."""
    saturated: bool = True
    """True for the saturated law (21), False for (20)."""
    turn_gain_rad_per_m: float = 1.0
    """Factor from the lateral component of u + c p (m/s) to a turn rate (rad/s); 1 in the paper."""
    orientation: OrientationTerm | None = None
    """The orientation term (formation held at R(p) q*); None for the paper's free rotation."""


def edge_terms(
    relative_m: FloatArray,
    blocks: FloatArray,
    desired_distance_m: FloatArray | None,
    scale_term: ScaleTerm | None,
    orientation: OrientationTerm | None = None,
    desired_offset_m: FloatArray | None = None,
    direction: FloatArray | None = None,
) -> FloatArray:
    """Each directed edge's contribution to u_owner, (k, 2), from (9) (or (2) without scale).

    relative_m: (k, 2) q_neighbour - q_owner; blocks: (k, 2, 2) A_owner,neighbour;
    desired_distance_m: (k,) d*, used only with a scale term; desired_offset_m: (k, 2)
    q*_neighbour - q*_owner in the formation frame and direction: (k, 2) or (2,) the
    owner's unit p in relative_m's frame, used only with an orientation term.
    """
    terms = np.einsum("kab,kb->ka", blocks, relative_m)
    if scale_term is not None:
        if desired_distance_m is None:
            raise ValueError("the fixed-scale term needs desired distances")
        distance = np.linalg.norm(relative_m, axis=1)
        terms = terms + scale_term.f(distance - desired_distance_m)[:, None] * relative_m
    if orientation is not None:
        if desired_offset_m is None or direction is None:
            raise ValueError("the orientation term needs desired offsets and the direction p")
        desired = rotate_to_direction(desired_offset_m, direction)
        terms = terms + orientation.gain_per_s * (relative_m - desired)
    return np.asarray(terms)


def saturate_magnitude(x: ArrayLike, limit: float) -> FloatArray:
    """The saturations s of (22) and r of (24), sign preserving.

    As printed, (22) and (24) return u_max / |x| for |x| > u_max, which is not a
    saturation (it shrinks as x grows and loses the sign). The intended map, as
    the authors' code implements, is x * u_max / |x|, i.e. clip(x, -u_max, u_max).
    """
    return np.asarray(np.clip(np.asarray(x, dtype=float), -limit, limit))


def unicycle_command(
    u_m_s: ArrayLike,
    heading: ArrayLike,
    direction: ArrayLike,
    params: LawParameters,
    turn_rate_rad_s: ArrayLike | None = None,
) -> tuple[FloatArray, FloatArray]:
    """(v, omega) from (20) or (21), for any leading batch shape.

    u_m_s: (..., 2) formation term u_i; heading: (..., 2) unit heading h_i;
    direction: (..., 2) unit desired direction p_i; all in one frame per agent.
    turn_rate_rad_s: (...,) the rate at which p turns (a filleted corner's omega_p, in
    the frame's counter-clockwise sense), the turn-rate feed-forward: added to omega
    before its final saturation, so that an agent aligned with p (+ feed-forward) keeps
    turning with it; None (no term) off a fillet. The saturation to omega_max stays last,
    so the command stays within (15) whatever the feed-forward.
    Returns v (...,) in m/s and omega (...,) in rad/s.
    """
    u = np.asarray(u_m_s, dtype=float)
    h = np.asarray(heading, dtype=float)
    p = np.asarray(direction, dtype=float)
    # Filled in place and summed by the ufunc itself (what np.stack and np.sum do, without
    # their overhead, which dominates on the node's one-agent arrays).
    h_perp = np.empty(np.shape(h))
    h_perp[..., 0] = -h[..., 1]
    h_perp[..., 1] = h[..., 0]
    c = params.speed_m_s
    k = params.turn_gain_rad_per_m
    add = np.add.reduce
    along_u = add(h * u, axis=-1)
    across_u = k * add(h_perp * u, axis=-1)
    along_p = c * add(h * p, axis=-1)
    across_p = k * c * add(h_perp * p, axis=-1)
    if turn_rate_rad_s is not None:
        across_p = across_p + np.asarray(turn_rate_rad_s, dtype=float)
    if not params.saturated:
        return np.asarray(along_u + along_p), np.asarray(across_u + across_p)
    limits = params.limits
    v = np.clip(
        saturate_magnitude(along_u, limits.u_max_m_s) + along_p,
        limits.v_min_m_s,
        limits.v_max_m_s,
    )
    omega = saturate_magnitude(
        saturate_magnitude(across_u, limits.omega_max_rad_s) + across_p, limits.omega_max_rad_s
    )
    return np.asarray(v), np.asarray(omega)


@dataclass(frozen=True, eq=False)
class AgentGains:
    """One agent's share of the gains: what is loaded on board before the mission."""

    neighbours: tuple[int, ...]
    """Indices of the neighbours, in the order measurements are given."""
    blocks: FloatArray
    """(k, 2, 2) gain blocks A_ij for each neighbour j, 1/s."""
    desired_distances_m: FloatArray
    """(k,) desired distance d*_ij to each neighbour, m (used by the fixed-scale law)."""
    desired_offsets_m: FloatArray | None = None
    """(k, 2) q*_j - q*_i of each neighbour in the formation frame (+x along p), m; used
    by the orientation term, None without it."""

    @classmethod
    def for_agent(
        cls,
        gains: EdgeGains,
        agent: int,
        edge_distances_m: FloatArray | None = None,
        formation_m: FloatArray | None = None,
    ) -> AgentGains:
        """Extract agent ``agent``'s gains; ``edge_distances_m`` is (m,), one per graph edge;
        ``formation_m`` (n, 2) is q* in the formation frame (for the orientation term)."""
        neighbours, blocks = gains.agent_blocks(agent)
        lookup = dict(zip(gains.graph.edges, range(len(gains.graph.edges)), strict=True))
        distances = np.full(len(neighbours), np.nan)
        if edge_distances_m is not None:
            for k, j in enumerate(neighbours):
                distances[k] = edge_distances_m[lookup[(min(agent, j), max(agent, j))]]
        offsets = None
        if formation_m is not None:
            q = np.asarray(formation_m, dtype=float)
            offsets = q[list(neighbours)] - q[agent]
        return cls(neighbours, blocks, distances, offsets)


def formation_term_for_agent(
    relative_positions_m: ArrayLike,
    gains: AgentGains,
    scale_term: ScaleTerm | None,
    orientation: OrientationTerm | None = None,
    direction: ArrayLike | None = None,
) -> FloatArray:
    """u_i of (2) or (9), (2,), from the neighbours' relative positions (k, 2) in any frame;
    with an orientation term, ``direction`` is the unit p (2,) in that same frame."""
    rel = np.asarray(relative_positions_m, dtype=float)
    check_shape("relative_positions_m", rel.shape, (len(gains.neighbours), 2))
    p = None
    if orientation is not None:
        if gains.desired_offsets_m is None or direction is None:
            raise ValueError("the orientation term needs the desired offsets and p on board")
        p = np.broadcast_to(np.asarray(direction, dtype=float), rel.shape)
    terms = edge_terms(
        rel,
        gains.blocks,
        gains.desired_distances_m,
        scale_term,
        orientation,
        gains.desired_offsets_m,
        p,
    )
    return np.asarray(terms.sum(axis=0))


@dataclass(frozen=True, eq=False)
class FeedForward:
    """What a formation turning rigidly with p adds to the law (a filleted corner).

    The desired positions R(p) q* rotate with p at omega_p, so each agent's desired
    velocity relative to the formation's reference point is omega_p J R(p) d_i (d_i its
    offset from the reference point): added to the formation term u_i, the law (21) asks
    for it without a formation error to drive it; and omega_p itself is added to the turn
    rate (:func:`unicycle_command`). Both come from guidance.navigation's RouteState.
    """

    velocity_m_s: FloatArray
    """(..., 2) omega_p J R(p) d_i, m/s, in the frame of the law's other vectors."""
    turn_rate_rad_s: FloatArray
    """(...,) omega_p, rad/s, counter-clockwise in that frame."""


def agent_command(
    relative_positions_m: ArrayLike,
    heading: ArrayLike,
    direction: ArrayLike,
    gains: AgentGains,
    params: LawParameters,
    feedforward: FeedForward | None = None,
    formation_gain: float = 1.0,
) -> tuple[float, float]:
    """The on-board law: (v in m/s, omega in rad/s) for one UAV.

    relative_positions_m: (k, 2) q_j - q_i of each neighbour in gains.neighbours'
    order; heading: (2,) own unit heading; direction: (2,) unit desired
    direction; all three in the agent's own local frame (in a body frame the
    heading is [1, 0]); feedforward (velocity (2,) in that frame) on a filleted
    corner, None elsewhere; formation_gain multiplies the formation term u_i (the node's
    latency schedule, guidance.node; 1 is the law as designed). Only relative quantities
    enter, so any rotation and translation of that frame gives the same command.
    """
    h = np.asarray(heading, dtype=float)
    p = np.asarray(direction, dtype=float)
    check_shape("heading", h.shape, (2,))
    check_shape("direction", p.shape, (2,))
    u = formation_term_for_agent(
        relative_positions_m, gains, params.scale_term, params.orientation, p
    )
    if formation_gain != 1.0:
        u = formation_gain * u
    if feedforward is None:
        v, omega = unicycle_command(u, h, p, params)
    else:
        v, omega = unicycle_command(
            u + feedforward.velocity_m_s, h, p, params, feedforward.turn_rate_rad_s
        )
    return float(v), float(omega)


@dataclass(frozen=True, eq=False)
class FormationLaw:
    """Everything the vectorised law needs for n agents: gains, distances and parameters."""

    gains: EdgeGains
    """The designed gains (already multiplied by the mission's gain scale)."""
    params: LawParameters
    """Speed, limits, scale term, saturation."""
    edge_distances_m: FloatArray | None = None
    """(m,) desired distance per graph edge, m; required with a scale term."""
    formation_m: FloatArray | None = None
    """(n, 2) q* in the formation frame (+x along p, +y to its left), m; required with an
    orientation term."""

    def __post_init__(self) -> None:
        if self.params.scale_term is not None:
            m = len(self.gains.graph.edges)
            if self.edge_distances_m is None or self.edge_distances_m.shape != (m,):
                raise ShapeError(f"the fixed-scale law needs edge_distances_m of shape ({m},)")
        if self.params.orientation is not None:
            n = self.gains.graph.agent_count
            if self.formation_m is None or np.shape(self.formation_m) != (n, 2):
                raise ShapeError(f"the oriented law needs formation_m of shape ({n}, 2)")

    @property
    def agent_count(self) -> int:
        """Number of agents n."""
        return self.gains.graph.agent_count

    def agent_gains(self, agent: int) -> AgentGains:
        """The on-board share of agent ``agent``."""
        return AgentGains.for_agent(self.gains, agent, self.edge_distances_m, self.formation_m)

    def formation_term(
        self, positions_m: ArrayLike, directions: ArrayLike | None = None
    ) -> FloatArray:
        """u of (2) or (9) for all agents, (..., n, 2), from positions (..., n, 2) in one frame.

        directions: (..., n, 2) each agent's unit p in that frame; needed (only) by the
        orientation term.

        Any leading batch shape (flights) passes through; each flight's u is
        computed with the same operations in the same order as a lone flight's,
        so a batch gives bit for bit what its flights give one at a time.
        """
        q = np.asarray(positions_m, dtype=float)
        n = self.agent_count
        if q.ndim < 2 or q.shape[-2:] != (n, 2):
            raise ShapeError(f"positions_m: expected shape (..., {n}, 2), got {q.shape}")
        batch = q.shape[:-2]
        flights = q.reshape(-1, n, 2)
        count = flights.shape[0]
        owner, neighbour, blocks = self.gains.directed_blocks()
        k = owner.shape[0]
        distances = (
            None
            if self.edge_distances_m is None
            else np.tile(np.concatenate([self.edge_distances_m, self.edge_distances_m]), count)
        )
        # edge_terms works on a flat list of directed edges: flights' edges one after another.
        relative = (flights[:, neighbour] - flights[:, owner]).reshape(count * k, 2)
        orientation = self.params.orientation
        offsets = p_owner = None
        if orientation is not None:
            if directions is None or self.formation_m is None:
                raise ValueError("the oriented law needs each agent's direction p")
            p_all = np.broadcast_to(np.asarray(directions, dtype=float), q.shape)
            p_owner = p_all.reshape(-1, n, 2)[:, owner].reshape(count * k, 2)
            q_star = np.asarray(self.formation_m, dtype=float)
            offsets = np.tile(q_star[neighbour] - q_star[owner], (count, 1))
        terms = edge_terms(
            relative,
            np.tile(blocks, (count, 1, 1)),
            distances,
            self.params.scale_term,
            orientation,
            offsets,
            p_owner,
        )
        u = np.zeros((count * n, 2))
        rows = (owner[None, :] + n * np.arange(count)[:, None]).reshape(-1)
        np.add.at(u, rows, terms)
        return u.reshape(*batch, n, 2)

    def commands(
        self, poses: ArrayLike, directions: ArrayLike, feedforward: FeedForward | None = None
    ) -> FloatArray:
        """(..., n, 2) commands [v in m/s, omega in rad/s] from poses (..., n, 3).

        poses: [east_m, north_m, yaw_rad] of each agent, ENU; directions: (..., n, 2)
        unit desired direction of each agent, ENU; feedforward: (..., n, 2) and (..., n),
        ENU, on a filleted corner (None: none). Any leading batch shape (flights) passes
        through, the same for all.
        """
        x = np.asarray(poses, dtype=float)
        n = self.agent_count
        if x.ndim < 2 or x.shape[-2:] != (n, 3):
            raise ShapeError(f"poses: expected shape (..., {n}, 3), got {x.shape}")
        p = np.asarray(directions, dtype=float)
        expected_shape = (*x.shape[:-1], 2)
        if p.shape != expected_shape:
            expected = ", ".join(str(d) for d in expected_shape)
            raise ShapeError(f"directions: expected shape ({expected}), got {p.shape}")
        u = self.formation_term(x[..., :2], p)
        heading = np.stack([np.cos(x[..., 2]), np.sin(x[..., 2])], axis=-1)
        if feedforward is None:
            v, omega = unicycle_command(u, heading, p, self.params)
        else:
            ff_v = np.asarray(feedforward.velocity_m_s, dtype=float).reshape(p.shape)
            ff_w = np.asarray(feedforward.turn_rate_rad_s, dtype=float).reshape(p.shape[:-1])
            v, omega = unicycle_command(u + ff_v, heading, p, self.params, ff_w)
        return np.stack([v, omega], axis=-1)

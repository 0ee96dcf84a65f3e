"""The desired direction p: one heading, or the legs of a waypoint route.

Theorem 2 needs p identical for all agents. A route keeps it so: on leg k
every agent flies along wp[k] -> wp[k+1]. How p turns at a corner is the plan's
``corner``:

- ``step`` (the default, and the only way before): an agent moves to the next leg
  when it passes the line through wp[k+1] perpendicular to the leg, from its own
  position. p steps by the corner's angle, aircraft by aircraft from the leader back.
- ``fillet``: the formation's reference point (the centroid of q*) follows the route
  with each corner replaced by a circular arc of radius c / omega_p tangent to both
  legs, and p is that path's tangent, so p turns at omega_p through the corner (its
  rate ramping from 0 over ``ramp_s`` at the ends: :meth:`FilletCorner.turned`). Each
  agent estimates the reference point from its own position, its own desired offset
  d_i = q*_i - mean q* (formation frame) and its current p as
  r_i = q_i - R(p) d_i; in a formation at R(p) q* + t every agent's estimate is the
  same point (the centroid), so all turn p at the same place, without communication.
  The plan also gives what a formation turning rigidly at omega_p needs besides p
  (:class:`RouteState`): each agent's velocity relative to the reference point,
  omega_p J R(p) d_i, and the turn rate omega_p itself, the law's feed-forward.

Each agent decides everything from its own position, so no communication is needed;
:meth:`DirectionPlan.follow` is the one function the node, the simulators and the
flight evaluation call.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from guidance.control_laws import FeedForward
from guidance.errors import RouteError, check_shape

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
CornerName = Literal["step", "fillet"]
CORNERS: tuple[CornerName, ...] = ("step", "fillet")

FILLET_RAMP_S = 20.0
"""Time over which p's turn rate ramps up to omega_p at a fillet's entry (and down at its
exit), s: the desired velocities of a rigid turn then change continuously instead of
stepping (an easement; the leader's heading cannot jump by omega_p r_max / c)."""

RIGID_TURN_MARGIN = 0.8
"""The default fillet turn rate is this fraction of the rigid-turn bound
(:func:`rigid_turn_rate_bound_rad_s`): room for the formation term to correct errors."""


def rigid_turn_rate_bound_rad_s(
    offsets_m: ArrayLike,
    speed_m_s: float,
    v_min_m_s: float,
    v_max_m_s: float,
    omega_max_rad_s: float,
) -> float:
    """The largest rate at which a formation can turn as one rigid body within (15), rad/s.

    An agent at offset d (m) from the reference point of a formation whose reference
    point moves at c along p while the formation turns at omega moves at
    c p + omega J R(p) d: its speed lies in [c - omega |d|, c + omega |d|] and its
    velocity turns at omega. So omega <= min(c - v_min, v_max - c) / r_max (r_max the
    largest |d|) and omega <= omega_max keep every agent within the limits.
    offsets_m: (n, 2) d_i, m.
    """
    d = np.asarray(offsets_m, dtype=float)
    check_shape("offsets_m", d.shape, (None, 2))
    r_max = float(np.max(np.linalg.norm(d, axis=1)))
    room = min(speed_m_s - v_min_m_s, v_max_m_s - speed_m_s)
    if room <= 0:
        return 0.0
    return min(omega_max_rad_s, room / r_max) if r_max > 0 else omega_max_rad_s


@dataclass(frozen=True, eq=False)
class CornerFillet:
    """How p turns at the corners of a filleted route (see the module docstring)."""

    turn_rate_rad_s: float
    """omega_p, the rate at which p turns along a fillet, rad/s (> 0)."""
    speed_m_s: float
    """c, the speed of the reference point along the path, m/s (> 0)."""
    reference_offsets_m: FloatArray
    """(n, 2) each agent's d_i = q*_i - mean q* in the formation frame (+x along p), m."""
    ramp_s: float = FILLET_RAMP_S
    """Time over which p's turn rate ramps between 0 and omega_p at each end, s (>= 0)."""

    def __post_init__(self) -> None:
        if not (np.isfinite(self.turn_rate_rad_s) and self.turn_rate_rad_s > 0):
            raise RouteError(f"the fillet turn rate must be positive, got {self.turn_rate_rad_s}")
        if not (np.isfinite(self.speed_m_s) and self.speed_m_s > 0):
            raise RouteError(f"the fillet speed must be positive, got {self.speed_m_s}")
        check_shape("reference_offsets_m", np.shape(self.reference_offsets_m), (None, 2))
        if not (np.isfinite(self.ramp_s) and self.ramp_s >= 0):
            raise RouteError(f"the fillet ramp must be >= 0 s, got {self.ramp_s}")

    @property
    def radius_m(self) -> float:
        """The fillet radius c / omega_p, m."""
        return self.speed_m_s / self.turn_rate_rad_s


@dataclass(frozen=True, eq=False)
class FilletCorner:
    """The geometry of one filleted corner (at waypoint k, between legs k - 1 and k)."""

    turn_rad: float
    """Signed turn, ENU (counter-clockwise, a left turn, positive), rad, |turn| < pi."""
    tangent_length_m: float
    """R tan(|turn| / 2): how far before and after the waypoint the arc meets the legs, m."""
    entry_m: FloatArray
    """(2,) the arc's first tangent point, on leg k - 1, ENU m."""
    exit_m: FloatArray
    """(2,) the arc's last tangent point, on leg k, ENU m."""
    centre_m: FloatArray
    """(2,) the arc's centre, ENU m."""
    ramp_rad: float = 0.0
    """phi_r, rad: seen from the centre, p's rate ramps from 0 to omega_p between the
    angles -phi_r and phi_r from the entry, and back between |turn| - phi_r and
    |turn| + phi_r (omega_p ramp_s / 2, at most |turn| / 2)."""

    @property
    def reach_m(self) -> float:
        """How much of each leg the corner takes, m: R (tan(|turn| / 2) + tan(phi_r))."""
        radius = float(np.linalg.norm(self.entry_m - self.centre_m))
        return self.tangent_length_m + radius * float(np.tan(self.ramp_rad))

    def turned(self, swept_rad: FloatArray) -> tuple[FloatArray, FloatArray]:
        """p's turn g (rad) from the entry leg, and dg/dphi, at swept angles phi (k,) rad.

        dg/dphi ramps linearly 0 -> 1 over [-phi_r, phi_r], is 1 up to |turn| - phi_r,
        and ramps 1 -> 0 over [|turn| - phi_r, |turn| + phi_r]; g runs from 0 to |turn|.
        Without a ramp g = clip(phi, 0, |turn|).
        """
        phi = np.asarray(swept_rad, dtype=float)
        total, ramp = abs(self.turn_rad), self.ramp_rad
        if ramp <= 0:
            inside = (phi > 0) & (phi < total)
            return np.clip(phi, 0.0, total), inside.astype(float)
        start = np.clip(phi + ramp, 0.0, 2 * ramp)
        end = np.clip(total + ramp - phi, 0.0, 2 * ramp)
        slope = np.minimum(np.minimum(start, end) / (2 * ramp), 1.0)
        g = np.where(
            phi <= ramp,
            start * start / (4 * ramp),
            np.where(phi >= total - ramp, total - end * end / (4 * ramp), phi),
        )
        return np.asarray(g), np.asarray(slope)

    @property
    def arc_length_m(self) -> float:
        """Length of the arc, m: R |turn|."""
        radius = float(np.linalg.norm(self.entry_m - self.centre_m))
        return radius * abs(self.turn_rad)


@dataclass(frozen=True, eq=False)
class RouteState:
    """What a route follower carries from one decision to the next, per agent (k agents).

    For a ``step`` plan the segment is the leg; for a ``fillet`` plan segment 2 l is the
    straight part of leg l and 2 l + 1 the arc of the corner at waypoint l + 1.
    """

    segments: IntArray
    """(k,) current segment of each agent."""
    directions: FloatArray
    """(k, 2) unit desired direction p (ENU)."""
    turn_rates_rad_s: FloatArray
    """(k,) the rate at which p turns, ENU (counter-clockwise positive), rad/s; 0 off arcs."""
    feedforward_m_s: FloatArray
    """(k, 2) the agent's velocity relative to the reference point in a rigid turn at that
    rate, omega_p J R(p) d_i, ENU m/s; zero off arcs."""
    corner: CornerName = "step"
    """Which kind of plan the state belongs to."""
    arc_centres_m: FloatArray | None = None
    """(k, 2) on a fillet, the centre of the arc each agent turns about, ENU m (NaN off
    arcs): the corner's, shifted by how far the agent's reference point was off the leg
    when it entered the arc, so that p turns at exactly c / R (the feed-forward's rate)
    along a formation path parallel to the route's."""

    def feedforward(self) -> FeedForward | None:
        """The law's feed-forward for these agents (ENU), None for a step plan."""
        if self.corner == "step":
            return None
        return FeedForward(self.feedforward_m_s, self.turn_rates_rad_s)

    @property
    def legs(self) -> IntArray:
        """(k,) each agent's leg: on a fillet, the arc counts as the leg after it."""
        if self.corner == "step":
            return self.segments
        return np.asarray((self.segments + 1) // 2, dtype=np.int64)


@dataclass(frozen=True, eq=False)
class DirectionPlan:
    """A constant ENU direction, or a route of ENU waypoints (m)."""

    waypoints_m: FloatArray | None
    """(w, 2) route waypoints, east/north m, w >= 2; None for a constant direction."""
    constant_direction: FloatArray | None
    """(2,) unit ENU direction when there is no route."""
    fillet: CornerFillet | None = None
    """How p turns at corners: None for ``step`` (each agent takes the next leg at the
    line through the corner), or the fillet (a route only)."""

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

    def with_fillet(self, fillet: CornerFillet) -> DirectionPlan:
        """This route with filleted corners; every corner must fit its legs
        (:meth:`fillet_corners`)."""
        if self.waypoints_m is None:
            raise RouteError("a fillet needs a route (waypoints), not a constant direction")
        plan = DirectionPlan(self.waypoints_m, None, fillet)
        plan.check_fillet_fits()
        return plan

    @property
    def corner(self) -> CornerName:
        """``step`` or ``fillet``."""
        return "step" if self.fillet is None else "fillet"

    def fillet_corners(self) -> tuple[FilletCorner, ...]:
        """The geometry of each inner waypoint's fillet (waypoints 1 .. w - 2)."""
        if self.fillet is None or self.waypoints_m is None:
            return ()
        radius = self.fillet.radius_m
        d = self.leg_directions()
        corners = []
        for k in range(1, self.leg_count):
            before, after = d[k - 1], d[k]
            cross = float(before[0] * after[1] - before[1] * after[0])
            turn = float(np.arctan2(cross, float(before @ after)))
            tangent = radius * float(np.tan(0.5 * abs(turn)))
            w = self.waypoints_m[k]
            entry = w - tangent * before
            left = np.array([-before[1], before[0]])
            centre = entry + float(np.sign(turn)) * radius * left
            ramp = min(0.5 * self.fillet.turn_rate_rad_s * self.fillet.ramp_s, 0.5 * abs(turn))
            corners.append(FilletCorner(turn, tangent, entry, w + tangent * after, centre, ramp))
        return tuple(corners)

    def check_fillet_fits(self) -> None:
        """RouteError naming the leg if a leg is shorter than its fillets' tangent lengths."""
        if self.waypoints_m is None or self.fillet is None:
            return
        lengths = np.linalg.norm(np.diff(self.waypoints_m, axis=0), axis=1)
        corners = self.fillet_corners()
        for leg in range(self.leg_count):
            if leg < self.leg_count - 1 and abs(corners[leg].turn_rad) > np.pi - 1e-6:
                raise RouteError(f"waypoint {leg + 1}: a reversal cannot be filleted")
            needed = (corners[leg - 1].reach_m if leg > 0 else 0.0) + (
                corners[leg].reach_m if leg < self.leg_count - 1 else 0.0
            )
            if lengths[leg] < needed:
                raise RouteError(
                    f"leg {leg} (waypoints {leg} -> {leg + 1}): {lengths[leg]:.1f} m long, "
                    f"shorter than the {needed:.1f} m its fillets take at radius "
                    f"{self.fillet.radius_m:.1f} m (c / omega_p), with their rate ramps"
                )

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

    def follow(
        self,
        positions_m: ArrayLike,
        state: RouteState | None,
        agents: ArrayLike | None = None,
    ) -> RouteState:
        """Each agent's route state after its position ``positions_m`` (k, 2) ENU m.

        ``state`` is the previous decision's (None at the start: every agent on the first
        leg, then advanced); ``agents`` (k,) the agent index of each row (default
        0 .. k - 1), which picks its desired offset on a fillet. A step plan is
        :meth:`advance` and :meth:`directions`. On a fillet each agent estimates the
        reference point r_i = q_i - R(p) d_i with the p of ``state``, moves on along the
        segments r_i has passed, and takes p as the path's tangent at r_i.
        """
        q = np.asarray(positions_m, dtype=float)
        check_shape("positions_m", q.shape, (None, 2))
        k = q.shape[0]
        if self.fillet is None:
            legs = np.zeros(k, dtype=np.int64) if state is None else state.segments
            legs = self.advance(q, legs)
            zeros = np.zeros(k)
            return RouteState(legs, self.directions(legs), zeros, np.zeros((k, 2)), "step")
        ids = np.arange(k) if agents is None else np.asarray(agents, dtype=np.int64)
        check_shape("agents", ids.shape, (k,))
        offsets = np.asarray(self.fillet.reference_offsets_m, dtype=float)[ids]
        d = self.leg_directions()
        if state is None or state.arc_centres_m is None:
            segment = np.zeros(k, dtype=np.int64)
            p = np.broadcast_to(d[0], (k, 2))
            centres = np.full((k, 2), np.nan)
        else:
            segment = np.asarray(state.segments, dtype=np.int64).copy()
            p = np.asarray(state.directions, dtype=float)
            centres = np.array(state.arc_centres_m, dtype=float)
        reference = q - _rotate(offsets, p)
        corners = self.fillet_corners()
        last = 2 * (self.leg_count - 1)
        for _ in range(last + 1):
            moved = np.zeros(k, dtype=bool)
            for s in range(last):
                on = segment == s
                if not np.any(on):
                    continue
                corner = corners[s // 2]
                rows = np.nonzero(on)[0]
                if s % 2 == 0:
                    # Straight part of leg s / 2: done at the line where the corner's rate
                    # ramp starts (the arc's entry without a ramp); the arc is centred R to
                    # the turn's side of the reference point there.
                    leg_d = d[s // 2]
                    start = corner.entry_m - (corner.reach_m - corner.tangent_length_m) * leg_d
                    done = np.sum((reference[on] - start) * leg_d, axis=1) >= 0.0
                    across = np.array([-leg_d[1], leg_d[0]]) * float(np.sign(corner.turn_rad))
                    off_leg = (reference[rows[done]] - start) @ across
                    centres[rows[done]] = corner.centre_m + off_leg[:, None] * across
                else:
                    angle = _swept_rad(corner, reference[on], centres[on])
                    done = angle >= abs(corner.turn_rad) + corner.ramp_rad
                    centres[rows[done]] = np.nan
                moved[rows[done]] = True
                segment[rows[done]] += 1
            if not np.any(moved):
                break
        leg = (segment + 1) // 2
        directions = d[leg].copy()
        rates = np.zeros(k)
        for s in np.unique(segment[segment % 2 == 1]):
            corner = corners[int(s) // 2]
            on = segment == s
            swept = _swept_rad(corner, reference[on], centres[on])
            turned, slope = corner.turned(swept)
            sign = float(np.sign(corner.turn_rad))
            directions[on] = _rotate_by(d[int(s) // 2], sign * turned)
            # p turns at dg/dphi times the reference point's angular rate about the centre,
            # c cos(p - tangent) / distance, at most omega_p (on the arc: exactly omega_p).
            distance = np.linalg.norm(reference[on] - centres[on], axis=1)
            angular = self.fillet.speed_m_s * np.cos(turned - swept) / np.maximum(distance, 1e-9)
            rates[on] = sign * slope * np.minimum(angular, self.fillet.turn_rate_rad_s)
        rotated = _rotate(offsets, directions)
        feedforward = rates[:, None] * np.stack([-rotated[:, 1], rotated[:, 0]], axis=1)
        return RouteState(segment, directions, rates, feedforward, "fillet", centres)


def follow_along(plan: DirectionPlan, positions_m: ArrayLike) -> tuple[FloatArray, IntArray]:
    """p (T, n, 2) and legs (T, n) of agents 0 .. n - 1 following ``plan`` along the
    sampled positions (T, n, 2) ENU m, from the start of the route (as the nodes do)."""
    q = np.asarray(positions_m, dtype=float)
    check_shape("positions_m", q.shape, (None, None, 2))
    directions = np.empty(q.shape)
    legs = np.empty(q.shape[:2], dtype=np.int64)
    state = None
    for k in range(q.shape[0]):
        state = plan.follow(q[k], state)
        directions[k] = state.directions
        legs[k] = state.legs
    return directions, legs


def _rotate(offsets: FloatArray, directions: FloatArray) -> FloatArray:
    """R(p) d for rows of formation-frame offsets (k, 2) and unit p (k, 2)."""
    px, py = directions[:, 0], directions[:, 1]
    return np.stack(
        [px * offsets[:, 0] - py * offsets[:, 1], py * offsets[:, 0] + px * offsets[:, 1]], axis=1
    )


def _rotate_by(vector: FloatArray, angles_rad: FloatArray) -> FloatArray:
    """(k, 2): ``vector`` (2,) turned counter-clockwise by each of ``angles_rad`` (k,)."""
    c, s = np.cos(angles_rad), np.sin(angles_rad)
    return np.stack([c * vector[0] - s * vector[1], s * vector[0] + c * vector[1]], axis=1)


def _swept_rad(corner: FilletCorner, points_m: FloatArray, centres_m: FloatArray) -> FloatArray:
    """(k,) angle each point (k, 2) has swept about its arc centre (k, 2) since the arc's
    entry direction (the corner's entry seen from its centre), in the turn's sense, rad."""
    a = corner.entry_m - corner.centre_m
    b = points_m - centres_m
    cross = a[0] * b[:, 1] - a[1] * b[:, 0]
    dot = b @ a
    return np.asarray(float(np.sign(corner.turn_rad)) * np.arctan2(cross, dot))

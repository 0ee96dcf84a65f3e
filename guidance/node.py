"""The guidance node of one UAV, sans-I/O: typed observations in, a steering decision out.

What would run on a companion computer, without the wire: it is fed its own state (from
its autopilot), reports of its neighbours (ADS-B traffic or their telemetry) and the
autopilot's clock, and it returns, at a fixed rate of that clock, either a command
(v in m/s, omega in rad/s, the paper's ENU sense: positive counter-clockwise) or the
decision to stop steering. It reads no clock and touches no socket, so the same object
flies a live link and replays a recorded one (feed the log's packets on the log's clock).

Only relative quantities enter the law: each neighbour, predicted to the current time
from its reported velocity, is placed in a local tangent plane (ENU) at this UAV and
rotated into the UAV's own frame (x along its heading); the desired direction is rotated
the same way, and the own heading is then [1, 0]. The law is
:func:`guidance.control_laws.agent_command`, the very function the simulators use.

Time: ``time_s`` of every observation and of :meth:`GuidanceNode.tick` is the autopilot's
clock (time since its boot, s; with a simulator speed-up it is simulated time).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, replace
from enum import Enum

import numpy as np
from numpy.typing import NDArray

from guidance.control_laws import AgentGains, LawParameters, agent_command, unicycle_command
from guidance.frames import (
    GeodeticOrigin,
    compass_rad_to_enu_yaw_rad,
    geodetic_to_enu_m,
    rotate_into_frame,
)
from guidance.member_loss import MemberLossPlan, MemberLossTracker
from guidance.navigation import DirectionPlan
from guidance.safety import SafetyConfig, filter_command

logger = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]


class NodeConfigError(ValueError):
    """A guidance-node setting is out of range or inconsistent."""


class ObservationError(ValueError):
    """An observation has a non-finite or out-of-range value."""


@dataclass(frozen=True)
class OwnState:
    """This UAV's state as its autopilot reports it."""

    time_s: float
    """Autopilot clock of the report (time_boot_ms / 1000), s."""
    latitude_rad: float
    """Geodetic latitude, rad (WGS84)."""
    longitude_rad: float
    """Longitude, rad."""
    altitude_msl_m: float
    """Altitude above mean sea level, m."""
    velocity_north_m_s: float
    """Ground velocity towards north, m/s."""
    velocity_east_m_s: float
    """Ground velocity towards east, m/s."""
    heading_rad: float
    """Compass heading (from north, clockwise), rad."""

    def __post_init__(self) -> None:
        _check_finite(self)


@dataclass(frozen=True)
class NeighbourReport:
    """Where another agent was, and how it moved, at ``time_s``."""

    agent: int
    """The neighbour's agent index (MAVLink system id - 1)."""
    time_s: float
    """Autopilot clock (of this UAV) at which the position held, s."""
    latitude_rad: float
    """Geodetic latitude, rad."""
    longitude_rad: float
    """Longitude, rad."""
    altitude_msl_m: float
    """Altitude above mean sea level, m (not used by the planar law)."""
    velocity_north_m_s: float
    """Ground velocity towards north, m/s (0 when the report has none)."""
    velocity_east_m_s: float
    """Ground velocity towards east, m/s."""

    def __post_init__(self) -> None:
        _check_finite(self)


def _check_finite(obs: OwnState | NeighbourReport) -> None:
    for name in obs.__dataclass_fields__:
        value = getattr(obs, name)
        if isinstance(value, float) and not math.isfinite(value):
            raise ObservationError(f"{type(obs).__name__}.{name} is not finite: {value}")


class SteeringMode(Enum):
    """What a decision is based on."""

    FORMATION = "formation"
    """The full law: formation term and desired direction."""
    DIRECTION_ONLY = "direction_only"
    """Neighbour data stale: fly along p at speed c, formation term off."""
    STOP = "stop"
    """Own state stale (or none yet): send nothing, let the autopilot's failsafe act."""


@dataclass(frozen=True)
class Decision:
    """The outcome of one tick of the node."""

    time_s: float
    """Autopilot clock of the tick, s."""
    mode: SteeringMode
    """FORMATION, DIRECTION_ONLY or STOP."""
    speed_m_s: float
    """Commanded speed v, m/s (NaN with STOP)."""
    turn_rate_rad_s: float
    """Commanded turn rate omega, rad/s, positive counter-clockwise seen from above (ENU;
    a left turn); NaN with STOP."""
    own: OwnState | None
    """The own state the decision was computed from."""
    stale_neighbours: tuple[int, ...] = ()
    """Neighbours whose data was older than the timeout (or missing)."""
    direction_enu: tuple[float, float] | None = None
    """The desired direction p (east, north unit vector) of the decision; None with STOP."""
    safety_modified: bool = False
    """True when the safety filter changed the law's command (guidance.safety)."""
    safety_feasible: bool = True
    """False when the filter found no command meeting every constraint (safest one sent)."""

    @property
    def steering(self) -> bool:
        """True when there is a command to send."""
        return self.mode is not SteeringMode.STOP


@dataclass(frozen=True, eq=False)
class NodeConfig:
    """Everything one UAV's node needs, loaded before the mission."""

    agent: int
    """This UAV's agent index (MAVLink system id - 1)."""
    gains: AgentGains
    """Its share of the gains (neighbour indices, blocks, desired distances)."""
    law: LawParameters
    """Speed c, Dubins limits, scale term, saturation."""
    plan: DirectionPlan
    """The desired direction p (ENU of the mission), constant or a route."""
    origin: GeodeticOrigin | None = None
    """The mission's ENU origin; needed only to follow a route (leg changes)."""
    rate_hz: float = 10.0
    """Decision rate on the autopilot's clock, Hz."""
    neighbour_timeout_s: float = 3.0
    """Neighbour data older than this (autopilot clock) turns the formation term off, s."""
    own_state_timeout_s: float = 1.0
    """Own state older than this stops steering, s."""
    safety: SafetyConfig | None = None
    """The horizontal safety filter on every aircraft heard (reports no older than
    neighbour_timeout_s), or None: off."""
    member_loss: MemberLossPlan | None = None
    """The gains to fly when one agent goes silent (guidance.member_loss), or None: off."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise NodeConfigError(f"rate_hz must be positive, got {self.rate_hz}")
        if not self.neighbour_timeout_s > 0 or not self.own_state_timeout_s > 0:
            raise NodeConfigError(
                "timeouts must be positive, got "
                f"{self.neighbour_timeout_s} s and {self.own_state_timeout_s} s"
            )
        if self.agent in self.gains.neighbours:
            raise NodeConfigError(f"agent {self.agent} is listed as its own neighbour")
        if self.plan.waypoints_m is not None and self.origin is None:
            raise NodeConfigError("a route needs the mission's origin to change legs")
        if self.member_loss is not None and not (
            self.member_loss.after_s > self.neighbour_timeout_s
        ):
            raise NodeConfigError(
                f"member_loss after_s ({self.member_loss.after_s} s) must exceed "
                f"neighbour_timeout_s ({self.neighbour_timeout_s} s)"
            )

    @property
    def period_s(self) -> float:
        """Time between decisions, s."""
        return 1.0 / self.rate_hz


def relative_positions_in_own_frame(
    own: OwnState, neighbours: list[NeighbourReport], at_time_s: float
) -> FloatArray:
    """(k, 2) neighbour positions relative to ``own``, in the UAV's own frame (x forward, y left).

    Each neighbour is first predicted to ``at_time_s`` along its reported ground velocity,
    then expressed in the ENU tangent plane at the UAV and rotated by its heading.
    """
    k = len(neighbours)
    if k == 0:
        return np.zeros((0, 2))
    lat = np.array([n.latitude_rad for n in neighbours])
    lon = np.array([n.longitude_rad for n in neighbours])
    alt = np.array([n.altitude_msl_m for n in neighbours])
    here = GeodeticOrigin(own.latitude_rad, own.longitude_rad, own.altitude_msl_m)
    enu = geodetic_to_enu_m(lat, lon, alt, here)[:, :2]
    dt = np.array([at_time_s - n.time_s for n in neighbours])
    velocity_en = np.array([[n.velocity_east_m_s, n.velocity_north_m_s] for n in neighbours])
    predicted = enu + velocity_en * dt[:, None]
    # The own position is predicted too when the tick is later than the own report.
    own_dt = at_time_s - own.time_s
    predicted -= own_dt * np.array([own.velocity_east_m_s, own.velocity_north_m_s])
    yaw = float(compass_rad_to_enu_yaw_rad(own.heading_rad))
    return rotate_into_frame(predicted, yaw)


class GuidanceNode:
    """One UAV's guidance: feed observations, call :meth:`tick`, send what it decides."""

    def __init__(self, config: NodeConfig) -> None:
        self.config = config
        self._own: OwnState | None = None
        self._neighbours: dict[int, NeighbourReport] = {}
        self._traffic: dict[int, NeighbourReport] = {}
        self._safety_infeasible = False
        self._next_tick_s: float | None = None
        self._leg = 0
        self._last_mode: SteeringMode | None = None
        self._last_stale: tuple[int, ...] = ()
        self._first_decision_s: float | None = None
        self._waiting_reported = False
        plan = config.member_loss
        self._loss = None if plan is None else MemberLossTracker(plan, config.agent)

    @property
    def flying_without(self) -> int | None:
        """The lost agent whose reduced gains the node flies, or None (full gains)."""
        return None if self._loss is None else self._loss.flying_without

    @property
    def own(self) -> OwnState | None:
        """The latest own state."""
        return self._own

    @property
    def leg(self) -> int:
        """Current leg of the route (0 for a constant direction)."""
        return self._leg

    def clock_restarted(self) -> None:
        """The autopilot's clock went back (it rebooted): forget everything stamped on the
        old clock (own state, neighbour reports, the decision grid), so the first report
        on the new clock is taken and a decision falls due at once."""
        self._own = None
        self._neighbours.clear()
        self._traffic.clear()
        self._next_tick_s = None
        self._first_decision_s = None
        self._waiting_reported = False
        self._last_mode = None
        self._last_stale = ()
        if self._loss is not None:
            self._loss.reset()

    def observe_own(self, state: OwnState) -> None:
        """A new own state from the autopilot (older reports than the latest are ignored)."""
        if self._own is not None and state.time_s < self._own.time_s:
            return
        self._own = state

    def observe_neighbour(self, report: NeighbourReport) -> None:
        """A report of another aircraft: the law uses its neighbours', the safety filter
        (when on) every aircraft's but its own."""
        if self._loss is not None:
            self._loss.heard(report.agent, report.time_s)
        if report.agent in self.config.gains.neighbours:
            reports = self._neighbours
        elif self.config.safety is not None and report.agent != self.config.agent:
            reports = self._traffic
        else:
            return
        previous = reports.get(report.agent)
        if previous is not None and report.time_s < previous.time_s:
            return
        reports[report.agent] = report

    def due(self, now_s: float) -> bool:
        """Whether a decision is due at ``now_s`` (autopilot clock)."""
        return self._next_tick_s is None or now_s >= self._next_tick_s - 1e-9

    def tick(self, now_s: float) -> Decision | None:
        """The decision at ``now_s`` if one is due at the node's rate, else None.

        Decisions fall on a fixed grid of the autopilot clock (one per period); a late
        call gives one decision, not a burst.
        """
        if not self.due(now_s):
            return None
        period = self.config.period_s
        if self._next_tick_s is None or now_s - self._next_tick_s > period:
            self._next_tick_s = now_s + period
        else:
            self._next_tick_s += period
        return self.decide(now_s)

    def decide(self, now_s: float) -> Decision:
        """The decision at ``now_s`` regardless of the rate (replay and tests use this)."""
        cfg = self.config
        own = self._own
        if own is None or now_s - own.time_s > cfg.own_state_timeout_s:
            decision = Decision(now_s, SteeringMode.STOP, math.nan, math.nan, own)
            self._report_transition(decision)
            return decision
        direction_enu = self._direction(own)
        p_enu = (float(direction_enu[0]), float(direction_enu[1]))
        yaw = float(compass_rad_to_enu_yaw_rad(own.heading_rad))
        direction = rotate_into_frame(direction_enu, yaw)
        heading = np.array([1.0, 0.0])
        gains = cfg.gains if self._loss is None else self._loss.gains(now_s, cfg.gains)
        stale = tuple(
            j
            for j in gains.neighbours
            if j not in self._neighbours
            or now_s - self._neighbours[j].time_s > cfg.neighbour_timeout_s
        )
        if stale:
            v, omega = unicycle_command(np.zeros(2), heading, direction, cfg.law)
            decision = Decision(
                now_s, SteeringMode.DIRECTION_ONLY, float(v), float(omega), own, stale, p_enu
            )
        else:
            reports = [self._neighbours[j] for j in gains.neighbours]
            relative = relative_positions_in_own_frame(own, reports, now_s)
            v_f, omega_f = agent_command(relative, heading, direction, gains, cfg.law)
            decision = Decision(
                now_s, SteeringMode.FORMATION, v_f, omega_f, own, direction_enu=p_enu
            )
        if cfg.safety is not None:
            decision = self._filtered(decision, own, cfg.safety)
        self._report_transition(decision)
        return decision

    def _filtered(self, decision: Decision, own: OwnState, safety: SafetyConfig) -> Decision:
        """The decision with the safety filter applied against every aircraft heard."""
        cfg = self.config
        now_s = decision.time_s
        heard = [
            r
            for r in (*self._neighbours.values(), *self._traffic.values())
            if now_s - r.time_s <= cfg.neighbour_timeout_s
        ]
        relative = relative_positions_in_own_frame(own, heard, now_s)
        yaw = float(compass_rad_to_enu_yaw_rad(own.heading_rad))
        velocity = rotate_into_frame(
            np.array([[r.velocity_east_m_s, r.velocity_north_m_s] for r in heard]).reshape(-1, 2),
            yaw,
        )
        result = filter_command(
            decision.speed_m_s,
            decision.turn_rate_rad_s,
            relative,
            velocity,
            safety,
            cfg.law.limits,
        )
        if result.feasible == self._safety_infeasible:
            self._safety_infeasible = not result.feasible
            if result.feasible:
                logger.warning(
                    "agent %d: safety filter feasible again at t = %.2f s", cfg.agent, now_s
                )
            else:
                logger.warning(
                    "agent %d: safety filter infeasible at t = %.2f s (closest barrier %.0f m^2): "
                    "flying the safest command v = %.1f m/s, omega = %.3f rad/s",
                    cfg.agent,
                    now_s,
                    result.min_barrier_m2,
                    result.speed_m_s,
                    result.turn_rate_rad_s,
                )
        return replace(
            decision,
            speed_m_s=result.speed_m_s,
            turn_rate_rad_s=result.turn_rate_rad_s,
            safety_modified=result.modified,
            safety_feasible=result.feasible,
        )

    def _direction(self, own: OwnState) -> FloatArray:
        plan = self.config.plan
        if plan.waypoints_m is not None and self.config.origin is not None:
            here = geodetic_to_enu_m(
                own.latitude_rad, own.longitude_rad, own.altitude_msl_m, self.config.origin
            )[:2]
            self._leg = int(plan.advance(here[None, :], np.array([self._leg]))[0])
        return np.asarray(plan.directions(np.array([self._leg]))[0])

    def _report_transition(self, decision: Decision) -> None:
        mode = decision.mode
        if self._first_decision_s is None and mode is not SteeringMode.STOP:
            self._first_decision_s = decision.time_s
        starting = (
            mode is SteeringMode.DIRECTION_ONLY
            and self._first_decision_s is not None
            and decision.time_s - self._first_decision_s <= self.config.neighbour_timeout_s
            and not any(j in self._neighbours for j in decision.stale_neighbours)
        )
        if starting:
            # Nothing heard yet from those neighbours, and the node has just started: the
            # same fallback, but not yet a loss of data worth a warning.
            if not self._waiting_reported:
                logger.info(
                    "agent %d: waiting for neighbours %s: flying along p at c meanwhile",
                    self.config.agent,
                    list(decision.stale_neighbours),
                )
                self._waiting_reported = True
            return
        if mode is self._last_mode and decision.stale_neighbours == self._last_stale:
            return
        agent = self.config.agent
        if mode is SteeringMode.STOP:
            logger.warning(
                "agent %d: own state stale or missing at t = %.2f s: steering stopped "
                "(the autopilot's failsafe takes over)",
                agent,
                decision.time_s,
            )
        elif mode is SteeringMode.DIRECTION_ONLY:
            logger.warning(
                "agent %d: no data from neighbours %s for %.1f s at t = %.2f s: flying along p "
                "at c with the formation term off",
                agent,
                list(decision.stale_neighbours),
                self.config.neighbour_timeout_s,
                decision.time_s,
            )
        elif self._last_mode is SteeringMode.DIRECTION_ONLY:
            logger.warning(
                "agent %d: neighbour data back at t = %.2f s: formation term on",
                agent,
                decision.time_s,
            )
        self._last_mode = mode
        self._last_stale = decision.stale_neighbours


REBOOT_BACKSTEP_S = 1.0
"""The autopilot clock going back by more than this is a reboot, s (less is reordering)."""


class AutopilotClock:
    """The autopilot's clock seen from the node's own (wall or log) clock.

    Fed pairs (autopilot time, local time) as reports arrive, it estimates the rate of
    the autopilot clock (the simulator's speed-up, 1 on a real aircraft) and extrapolates
    it, so that staleness is judged in autopilot time even when the reports stop.
    """

    def __init__(self, window_s: float = 5.0) -> None:
        """``window_s``: local time over which the rate is estimated, s."""
        self._window_s = window_s
        self._anchor: tuple[float, float] | None = None
        self._latest: tuple[float, float] | None = None
        self._rate = 1.0

    @property
    def rate(self) -> float:
        """Autopilot seconds per local second (estimated)."""
        return self._rate

    @property
    def synchronised(self) -> bool:
        """True once a report has been seen."""
        return self._latest is not None

    @property
    def latest_autopilot_s(self) -> float | None:
        """The newest autopilot time seen, s (None before any report)."""
        return None if self._latest is None else self._latest[0]

    def observe(self, autopilot_s: float, local_s: float) -> bool:
        """A report stamped ``autopilot_s`` arrived at ``local_s``; True if the clock went
        back by more than :data:`REBOOT_BACKSTEP_S` (the autopilot rebooted): the clock
        then starts again from this report."""
        rebooted = self._latest is not None and autopilot_s < self._latest[0] - REBOOT_BACKSTEP_S
        if rebooted:
            self._anchor = None
        if self._anchor is None:
            self._anchor = (autopilot_s, local_s)
        self._latest = (autopilot_s, local_s)
        a0, l0 = self._anchor
        if local_s - l0 > 0.2:
            self._rate = max(1e-3, (autopilot_s - a0) / (local_s - l0))
        if local_s - l0 > self._window_s:
            # Slide the anchor so the estimate follows changes of the speed-up.
            self._anchor = (a0 + 0.5 * (autopilot_s - a0), l0 + 0.5 * (local_s - l0))
        return rebooted

    def now(self, local_s: float) -> float | None:
        """The autopilot time at ``local_s`` (None before any report)."""
        if self._latest is None:
            return None
        a, t = self._latest
        return a + max(0.0, local_s - t) * self._rate

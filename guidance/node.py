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

import dataclasses
import logging
import math
from dataclasses import dataclass, replace
from enum import Enum

import numpy as np
from numpy.typing import NDArray

from guidance.control_laws import (
    AgentGains,
    FeedForward,
    LawParameters,
    agent_command,
    unicycle_command,
)
from guidance.frames import (
    GeodeticOrigin,
    compass_rad_to_enu_yaw_rad,
    geodetic_to_enu_m,
    rotate_into_frame,
)
from guidance.member_loss import MemberLossPlan, MemberLossTracker
from guidance.navigation import DirectionPlan, RouteState
from guidance.safety import (
    EntryRates,
    SafetyConfig,
    course_turn_signs,
    filter_command,
    lead_geometry,
)
from guidance.shape_sequence import AgentShapes, StageClock, sequence_agent_command

logger = logging.getLogger(__name__)

SAFETY_WARNING_INTERVAL_S = 10.0
"""Least time between two "safety filter infeasible" warnings of one node (decision clock), s:
an encounter flips in and out of feasibility every few decisions."""
GAIN_LOG_STEP = 0.1
"""The latency schedule's formation gain is logged when it moved by this much since the last
log (or left or came back to 1)."""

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
    for name, value in obs.__dict__.items():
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
    omega_enu_rad_s: float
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
    safety_entry: EntryRates | None = None
    """With the turning-circle barrier: how fast the aircraft enter the backup turn; the
    filter then keeps the barrier of their lead states too (guidance.safety.backup_lead),
    from the measured speeds and turn rates; None: entered at once (the unicycle)."""
    shapes: AgentShapes | None = None
    """The mission's shape sequence (its gains per stage); None for one formation."""
    max_latency_s: float = 3.0
    """Largest command latency the decisions compensate by prediction, s (a measured
    latency beyond it is clipped: predicting further is guessing)."""
    member_loss: MemberLossPlan | None = None
    """The gains to fly when one agent goes silent (guidance.member_loss), or None: off."""
    latency_reference_s: float | None = None
    """Command latency beyond which the formation term is scaled down by
    latency_reference_s / latency (:meth:`GuidanceNode.formation_gain`), s; None: never."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise NodeConfigError(f"rate_hz must be positive, got {self.rate_hz}")
        if not self.max_latency_s >= 0:
            raise NodeConfigError(f"max_latency_s must be >= 0, got {self.max_latency_s}")
        if self.latency_reference_s is not None and not (
            math.isfinite(self.latency_reference_s) and self.latency_reference_s > 0
        ):
            raise NodeConfigError(
                f"latency_reference_s must be positive, got {self.latency_reference_s}"
            )
        if not self.neighbour_timeout_s > 0 or not self.own_state_timeout_s > 0:
            raise NodeConfigError(
                "timeouts must be positive, got "
                f"{self.neighbour_timeout_s} s and {self.own_state_timeout_s} s"
            )
        if self.agent in self.gains.neighbours:
            raise NodeConfigError(f"agent {self.agent} is listed as its own neighbour")
        if self.safety_entry is not None and (
            self.safety is None or self.safety.barrier != "turning_circle"
        ):
            raise NodeConfigError("safety_entry needs the turning-circle safety filter")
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
    own: OwnState,
    neighbours: list[NeighbourReport],
    at_time_s: float,
    own_displacement_enu_m: FloatArray | None = None,
    turn_rates_ccw_rad_s: FloatArray | None = None,
) -> FloatArray:
    """(k, 2) neighbour positions relative to ``own``, in the UAV's own frame (x forward, y left).

    Each neighbour is first predicted to ``at_time_s`` along its reported ground velocity,
    then expressed in the ENU tangent plane at the UAV and rotated by its heading. The own
    position moves by ``own_displacement_enu_m`` (2,) from ``own.time_s`` to
    ``at_time_s`` (default: along its ground velocity). With ``turn_rates_ccw_rad_s``
    (k,) each neighbour is predicted along an arc at that rate (ENU, counter-clockwise).
    """
    k = len(neighbours)
    if k == 0:
        return np.zeros((0, 2))
    # One (k, 6) array for all the reports' numbers, then columns of it.
    table = np.array(
        [
            (
                n.latitude_rad,
                n.longitude_rad,
                n.altitude_msl_m,
                at_time_s - n.time_s,
                n.velocity_east_m_s,
                n.velocity_north_m_s,
            )
            for n in neighbours
        ]
    )
    here = GeodeticOrigin(own.latitude_rad, own.longitude_rad, own.altitude_msl_m)
    enu = geodetic_to_enu_m(table[:, 0], table[:, 1], table[:, 2], here)[:, :2]
    dt = table[:, 3]
    velocity_en = table[:, 4:6]
    if turn_rates_ccw_rad_s is None:
        predicted = enu + velocity_en * dt[:, None]
    else:
        angle = np.asarray(turn_rates_ccw_rad_s, dtype=float) * dt
        small = np.abs(angle) < 1e-6
        safe = np.where(small, 1.0, angle)
        along = np.where(small, dt, np.sin(safe) / safe * dt)
        across = np.where(small, 0.0, (1.0 - np.cos(safe)) / safe * dt)
        ve, vn = velocity_en[:, 0], velocity_en[:, 1]
        arc = np.empty((k, 2))
        arc[:, 0] = along * ve - across * vn
        arc[:, 1] = across * ve + along * vn
        predicted = enu + arc
    # The own position is predicted too when the tick is later than the own report.
    if own_displacement_enu_m is None:
        own_dt = at_time_s - own.time_s
        own_displacement_enu_m = own_dt * np.array([own.velocity_east_m_s, own.velocity_north_m_s])
    predicted -= own_displacement_enu_m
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
        self._infeasible_decisions = 0  # since the last warning
        self._infeasible_warned_s = -math.inf
        self._next_tick_s: float | None = None
        self._leg = 0
        self._route: RouteState | None = None
        self._last_mode: SteeringMode | None = None
        self._last_stale: tuple[int, ...] = ()
        self._first_decision_s: float | None = None
        self._waiting_reported = False
        self._all_heard_reported = False
        shapes = config.shapes
        self._stages = None if shapes is None else StageClock(shapes.sequence, 1)
        self._yaw_rate_rad_s = 0.0
        self._latency_s = 0.0
        self._logged_gain = 1.0
        self._neighbour_rates: dict[int, float] = {}
        """Course rate of each aircraft heard from its successive reports, rad/s ENU (CCW)."""
        self._history: list[tuple[float, float]] = []
        """(state time s, commanded omega rad/s ENU) of the recent steering decisions."""
        self._course_turns: dict[int | None, float] = {}
        """The course barrier's latched way of turn (+1 left, -1 right) of this UAV's backup
        (key None) and of each aircraft heard (guidance.safety.course_turn_signs)."""
        plan = config.member_loss
        self._loss = None if plan is None else MemberLossTracker(plan, config.agent)

    @property
    def latency_s(self) -> float:
        """The command latency the decisions compensate, s (autopilot clock)."""
        return self._latency_s

    def set_latency(self, latency_s: float) -> None:
        """The measured command latency: autopilot time from the stamp of the state a
        decision is computed from to the command's arrival at the autopilot (downlink age
        plus uplink delay), s. Decisions then predict the own state and the neighbours to
        when the command takes effect, as a Smith predictor does; clipped to
        ``[0, max_latency_s]``."""
        if not math.isfinite(latency_s):
            raise ObservationError(f"latency is not finite: {latency_s}")
        self._latency_s = min(max(0.0, latency_s), self.config.max_latency_s)
        gain = self.formation_gain
        if abs(gain - self._logged_gain) >= GAIN_LOG_STEP or (gain == 1.0) != (
            self._logged_gain == 1.0
        ):
            self._logged_gain = gain
            logger.info(
                "agent %d: command latency %.2f s, formation gain x%.2f (reference %s s)",
                self.config.agent,
                self._latency_s,
                gain,
                self.config.latency_reference_s,
            )

    @property
    def formation_gain(self) -> float:
        """The factor on the formation term at the measured latency L:
        min(1, latency_reference_s / L).

        Prediction removes what a delay does to the geometry, not what it does to the loop:
        a formation term that acts on states L old is stable only while its gain times L
        stays below a bound (for consensus with delay, Olfati-Saber and Murray 2004, gain
        lambda_max L < pi / 2). Scaling the gain by 1 / L beyond the reference keeps that
        product where the mission's gains were tuned, at the cost of a slower convergence;
        below the reference the law is flown as designed."""
        reference = self.config.latency_reference_s
        if reference is None or self._latency_s <= reference:
            return 1.0
        return reference / self._latency_s

    @property
    def yaw_rate_rad_s(self) -> float:
        """The own turn rate estimated from successive own states, rad/s (compass sense:
        positive clockwise)."""
        return self._yaw_rate_rad_s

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
        self._neighbour_rates.clear()
        self._course_turns.clear()
        self._next_tick_s = None
        self._first_decision_s = None
        self._waiting_reported = False
        self._all_heard_reported = False
        self._last_mode = None
        self._last_stale = ()
        self._yaw_rate_rad_s = 0.0
        self._history.clear()
        if self._loss is not None:
            self._loss.reset()

    def observe_own(self, state: OwnState) -> bool:
        """A new own state from the autopilot; True if it is the freshest by the autopilot's
        timestamp (an older one, late or reordered, changes nothing and returns False)."""
        previous = self._own
        if previous is not None and state.time_s <= previous.time_s:
            return False
        if (
            previous is not None
            and state.time_s - previous.time_s <= self.config.own_state_timeout_s
        ):
            dheading = math.remainder(state.heading_rad - previous.heading_rad, math.tau)
            self._yaw_rate_rad_s = dheading / (state.time_s - previous.time_s)
        self._own = state
        return True

    def listens_to(self, agent: int) -> bool:
        """Whether a report of ``agent`` would be used (:meth:`observe_neighbour` of any
        other agent does nothing): a source of many reports may skip decoding the rest."""
        return (
            self._loss is not None
            or agent in self.config.gains.neighbours
            or (self.config.safety is not None and agent != self.config.agent)
        )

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
        if previous is not None and 0.1 <= report.time_s - previous.time_s <= 2.0:
            before = math.atan2(previous.velocity_north_m_s, previous.velocity_east_m_s)
            after = math.atan2(report.velocity_north_m_s, report.velocity_east_m_s)
            rate = math.remainder(after - before, math.tau) / (report.time_s - previous.time_s)
            limit = self.config.law.limits.omega_max_rad_s
            self._neighbour_rates[report.agent] = max(-limit, min(limit, rate))
        reports[report.agent] = report
        if (
            reports is self._neighbours
            and not self._all_heard_reported
            and len(self._neighbours) == len(self.config.gains.neighbours)
        ):
            # The lapse is logged ("neighbour data back"), and so must the first arrival
            # be: without it a start-up log cannot tell a node that never heard its
            # neighbours from one that did.
            logger.info(
                "agent %d: every neighbour heard (%s) at t = %.2f s: formation term on",
                self.config.agent,
                ", ".join(str(j) for j in sorted(self._neighbours)),
                report.time_s,
            )
            self._all_heard_reported = True

    def restart_grid(self) -> None:
        """The next tick falls due at once, and the grid runs from it: for a grid that ran
        ahead on a clock extrapolated while the autopilot's stood still (a simulator
        killed and started again, its clock not back by ``REBOOT_BACKSTEP_S`` when first
        heard, or paused), which would otherwise hold every decision until the
        autopilot's clock reached it."""
        self._next_tick_s = None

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
        """The decision at ``now_s`` regardless of the rate (replay and tests use this).

        The geometry is predicted to ``now_s`` plus the measured latency
        (:meth:`set_latency`): the own position along its velocity, the own heading at its
        turn rate, each neighbour along its velocity."""
        cfg = self.config
        own = self._own
        if own is None or now_s - own.time_s > cfg.own_state_timeout_s:
            decision = Decision(now_s, SteeringMode.STOP, math.nan, math.nan, own)
            self._report_transition(decision)
            return decision
        direction_enu, ff_enu = self._direction(own)
        p_enu = (float(direction_enu[0]), float(direction_enu[1]))
        effect_s = now_s + self._latency_s
        displacement, heading_rad = self._predict_own(own, effect_s)
        predicted = dataclasses.replace(own, heading_rad=heading_rad)
        yaw = float(compass_rad_to_enu_yaw_rad(predicted.heading_rad))
        direction = rotate_into_frame(direction_enu, yaw)
        # The own frame is ENU rotated: the turn rate (counter-clockwise) carries over.
        ff = (
            None
            if ff_enu is None
            else FeedForward(rotate_into_frame(ff_enu.velocity_m_s, yaw), ff_enu.turn_rate_rad_s)
        )
        heading = np.array([1.0, 0.0])
        gains = cfg.gains if self._loss is None else self._loss.gains(now_s, cfg.gains)
        stale = tuple(
            j
            for j in gains.neighbours
            if j not in self._neighbours
            or now_s - self._neighbours[j].time_s > cfg.neighbour_timeout_s
        )
        if stale:
            if ff is None:
                v, omega = unicycle_command(np.zeros(2), heading, direction, cfg.law)
            else:
                v, omega = unicycle_command(
                    ff.velocity_m_s, heading, direction, cfg.law, ff.turn_rate_rad_s
                )
            decision = Decision(
                now_s, SteeringMode.DIRECTION_ONLY, float(v), float(omega), own, stale, p_enu
            )
        else:
            reports = [self._neighbours[j] for j in gains.neighbours]
            rates = (
                None
                if self._latency_s <= 0
                else np.array([self._neighbour_rates.get(j, 0.0) for j in gains.neighbours])
            )
            relative = relative_positions_in_own_frame(
                predicted, reports, effect_s, displacement, rates
            )
            if cfg.shapes is not None and self._stages is not None:
                # Stage starts on this UAV's own clock and leg (no communication).
                self._stages.update(now_s, np.array([self._leg]))
                progress = self._stages.progress(now_s)[:, 0]
                v_f, omega_f = sequence_agent_command(
                    relative,
                    heading,
                    direction,
                    cfg.shapes.stage_gains,
                    progress,
                    cfg.law,
                    self.formation_gain,
                )
            else:
                v_f, omega_f = agent_command(
                    relative, heading, direction, gains, cfg.law, ff, self.formation_gain
                )
            decision = Decision(
                now_s, SteeringMode.FORMATION, v_f, omega_f, own, direction_enu=p_enu
            )
        if cfg.safety is not None:
            decision = self._filtered(decision, own, cfg.safety)
        self._remember(decision)
        self._report_transition(decision)
        return decision

    def _latched_turns(
        self,
        heard: list[NeighbourReport],
        relative: FloatArray,
        velocity: FloatArray,
        course_rad: float,
        safety: SafetyConfig,
    ) -> tuple[float, FloatArray]:
        """The course backups' ways of turn of this UAV and of each aircraft heard (in the
        order of ``heard``), latched from the last decision: every node runs the same latch
        on what it hears (guidance.safety.course_turn_signs, all aircraft in its own frame),
        so nodes that hear the same aircraft infer the same ways with no communication."""
        keys: list[int | None] = [None, *(r.agent for r in heard)]
        positions = np.vstack([np.zeros((1, 2)), relative])
        yaw = np.concatenate([[0.0], np.arctan2(velocity[:, 1], velocity[:, 0])])
        signs = course_turn_signs(
            positions[None],
            yaw[None],
            np.full((1, len(keys)), course_rad),
            np.array([[self._course_turns.get(k, 0.0) for k in keys]]),
            safety,
            self.config.law.limits,
        )[0]
        self._course_turns = dict(zip(keys, signs.tolist(), strict=True))
        return float(signs[0]), signs[1:]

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
        if cfg.safety_entry is not None:
            # Both barriers: the instant one keeps D now, the lead states' the turn to come.
            lead_relative, lead_velocity = lead_geometry(
                relative,
                velocity,
                math.hypot(own.velocity_east_m_s, own.velocity_north_m_s),
                -self._yaw_rate_rad_s,
                np.array([self._neighbour_rates.get(r.agent, 0.0) for r in heard]),
                cfg.law.limits,
                cfg.safety_entry,
            )
            relative = np.vstack([relative, lead_relative])
            velocity = np.vstack([velocity, lead_velocity])
        course = turns = None
        if safety.barrier == "course":
            assert decision.direction_enu is not None  # FORMATION and DIRECTION_ONLY carry p
            east, north = decision.direction_enu
            course = math.atan2(north, east) - yaw
            turns = self._latched_turns(heard, relative, velocity, course, safety)
        result = filter_command(
            decision.speed_m_s,
            decision.omega_enu_rad_s,
            relative,
            velocity,
            safety,
            cfg.law.limits,
            course,
            turns,
        )
        if not result.feasible:
            self._infeasible_decisions += 1
        if result.feasible == self._safety_infeasible:
            self._safety_infeasible = not result.feasible
            if result.feasible:
                logger.debug(
                    "agent %d: safety filter feasible again at t = %.2f s", cfg.agent, now_s
                )
            elif now_s - self._infeasible_warned_s >= SAFETY_WARNING_INTERVAL_S:
                # An encounter flips in and out of feasibility: one line per interval.
                logger.warning(
                    "agent %d: safety filter infeasible at t = %.2f s (closest barrier %.1f): "
                    "flying the safest command v = %.1f m/s, omega = %.3f rad/s "
                    "(%d infeasible decisions since the last warning)",
                    cfg.agent,
                    now_s,
                    result.min_barrier,
                    result.speed_m_s,
                    result.omega_enu_rad_s,
                    self._infeasible_decisions,
                )
                self._infeasible_warned_s = now_s
                self._infeasible_decisions = 0
        return replace(
            decision,
            speed_m_s=result.speed_m_s,
            omega_enu_rad_s=result.omega_enu_rad_s,
            safety_modified=result.modified,
            safety_feasible=result.feasible,
        )

    _PREDICTION_STEP_S = 0.05

    def _remember(self, decision: Decision) -> None:
        history = self._history
        while history and history[-1][0] >= decision.time_s:
            history.pop()  # decided again for the same state (replay, tests)
        history.append((decision.time_s, decision.omega_enu_rad_s))
        horizon_s = decision.time_s - self.config.max_latency_s - 1.0
        while len(history) > 1 and history[1][0] < horizon_s:
            history.pop(0)

    def _predict_own(self, own: OwnState, at_time_s: float) -> tuple[FloatArray, float]:
        """The own displacement (2,) ENU m and compass heading (rad) from ``own.time_s`` to
        ``at_time_s``.

        Over a latency L the commands that act are the node's own of the last L seconds
        (a decision on the state of time t_k reaches the autopilot at t_k + L): the heading
        turns at those commanded rates (at the measured rate before any), and the ground
        velocity turns with it (a Smith predictor on the turn rate)."""
        span_s = at_time_s - own.time_s
        velocity = np.array([own.velocity_east_m_s, own.velocity_north_m_s])
        if span_s <= 0 or self._latency_s <= 0:
            return velocity * max(span_s, 0.0), own.heading_rad
        steps = max(1, math.ceil(span_s / self._PREDICTION_STEP_S))
        dt = span_s / steps
        heading, turned = own.heading_rad, 0.0
        displacement = np.zeros(2)
        for k in range(steps):
            t = own.time_s + (k + 0.5) * dt
            rate = self._commanded_compass_rate(t - self._latency_s)
            c, s_ = math.cos(turned), math.sin(turned)
            # Compass rate is clockwise: the ENU velocity rotates by -turned.
            displacement += dt * np.array(
                [c * velocity[0] + s_ * velocity[1], -s_ * velocity[0] + c * velocity[1]]
            )
            turned += rate * dt
        return displacement, heading + turned

    def _commanded_compass_rate(self, decided_at_s: float) -> float:
        """The compass turn rate (clockwise) of the decision in force at ``decided_at_s``
        (by state time), rad/s; the measured rate before the first."""
        rate = None
        for t_k, omega in self._history:
            if t_k > decided_at_s + 1e-9:
                break
            rate = omega
        return self._yaw_rate_rad_s if rate is None or not math.isfinite(rate) else -rate

    def _direction(self, own: OwnState) -> tuple[FloatArray, FeedForward | None]:
        """p (2,) ENU from the own position along the route (DirectionPlan.follow, as the
        simulators), and on a filleted corner the law's feed-forward (ENU)."""
        plan = self.config.plan
        if plan.waypoints_m is None or self.config.origin is None:
            return np.asarray(plan.directions(np.array([self._leg]))[0]), None
        here = geodetic_to_enu_m(
            own.latitude_rad, own.longitude_rad, own.altitude_msl_m, self.config.origin
        )[:2]
        self._route = plan.follow(here[None, :], self._route, np.array([self.config.agent]))
        self._leg = int(self._route.legs[0])
        ff = self._route.feedforward()
        if ff is None:
            return np.asarray(self._route.directions[0]), None
        return np.asarray(self._route.directions[0]), FeedForward(
            ff.velocity_m_s[0], ff.turn_rate_rad_s[0]
        )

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
        elif self._latest is not None and autopilot_s < self._latest[0]:
            return False  # late or reordered: it says nothing newer of the clock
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

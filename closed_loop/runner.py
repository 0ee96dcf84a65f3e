"""The formation law flown closed-loop on JSBSim aircraft with the low-level autopilot.

The guidance runs at its own rate (default 10 Hz) from the aircraft's true
states: every guidance tick reads the fleet, converts it into the mission's
ENU frame, evaluates the vectorised law (21) (with (2) or (9)) for all agents
and commands each autopilot with the law's airspeed v, the law's turn rate
omega and its altitude (its layer, if any). Between ticks the fleet flies (JSBSim at
120 Hz, autopilot at 30 Hz). Nothing here reads a clock.

Sign convention at the boundary: the law's omega is the rate of the ENU yaw
(counter-clockwise positive), the autopilot's turn rate is the heading rate
(clockwise positive): guidance.frames.enu_to_ned_turn_rate_rad_s converts.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from closed_loop.mission_fleet import EnuFleetState, aircraft_config, build_fleet, enu_state
from fdm import AutopilotCommand, Fleet, FleetState, SimulationDivergedError
from guidance.frames import enu_to_ned_turn_rate_rad_s
from guidance.gain_record import GainDesign
from guidance.metrics import FormationFit, RunMetrics, fit_formation, mission_run_metrics
from guidance.mission import AircraftConfig, Mission, formation_law, refuse_shape_sequence
from guidance.navigation import RouteState

logger = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]

TrackAngle = Literal["course", "heading"]
"""Which angle of the aircraft the law reads as the unicycle's theta."""
TRACK_ANGLES: tuple[TrackAngle, ...] = ("course", "heading")


class ClosedLoopError(RuntimeError):
    """A closed-loop flight diverged (an aircraft's state became non-finite)."""


@dataclass(frozen=True)
class ClosedLoopConfig:
    """How the guidance is run on the aircraft."""

    guidance_rate_hz: float = 10.0
    """Rate at which the law is evaluated and the autopilots commanded, Hz; it must
    divide JSBSim's 120 Hz into whole steps (1, 2, 3, 4, 5, 6, 8, 10, 12, 15, 20, 24,
    30, 40, 60 or 120 Hz)."""
    track_angle: TrackAngle = "course"
    """The angle the law reads as theta: ``course`` (direction of the ground velocity,
    so that p is flown over ground, as the paper's unicycle moves along theta) or
    ``heading`` (the nose; the formation then forms in the air mass and drifts with
    the wind). Identical in calm air up to sideslip."""
    progress_fraction: float = 0.1
    """Progress is logged every this fraction of the run (dimensionless, in (0, 1])."""

    def __post_init__(self) -> None:
        rate = self.guidance_rate_hz
        if not (math.isfinite(rate) and rate > 0):
            raise ValueError(f"guidance_rate_hz must be positive, got {rate!r}")
        ratio = 120.0 / rate
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(
                f"guidance_rate_hz must divide 120 Hz into whole JSBSim steps, got {rate!r}"
            )
        if self.track_angle not in TRACK_ANGLES:
            raise ValueError(f"track_angle must be one of {TRACK_ANGLES}, got {self.track_angle!r}")
        if not 0.0 < self.progress_fraction <= 1.0:
            raise ValueError(f"progress_fraction must lie in (0, 1], got {self.progress_fraction}")


@dataclass(frozen=True, eq=False)
class FlightHistory:
    """A closed-loop flight sampled at every guidance tick; agent axis after time."""

    times_s: FloatArray
    """(T,) simulation time of each sample, s."""
    poses: FloatArray
    """(T, n, 3) [east_m, north_m, theta_rad] the law was fed: ENU position from the
    mission origin and the track angle (course or heading, ENU yaw from east, CCW)."""
    position_enu_m: FloatArray
    """(T, n, 3) east, north, up from the mission origin, m."""
    heading_yaw_rad: FloatArray
    """(T, n) ENU yaw of the nose (from east, counter-clockwise), rad."""
    course_yaw_rad: FloatArray
    """(T, n) ENU angle of the ground velocity, rad."""
    directions: FloatArray
    """(T, n, 2) unit desired direction p of each agent, ENU."""
    commanded: FloatArray
    """(T, n, 2) the law's command issued at each sample: [airspeed_m_s, omega_rad_s],
    omega the ENU yaw rate (CCW positive), before the autopilot's envelope clamp."""
    achieved: FloatArray
    """(T, n, 2) measured [true airspeed_m_s, ENU heading rate_rad_s] (CCW positive)."""
    groundspeed_m_s: FloatArray
    """(T, n) horizontal speed over ground, m/s."""
    altitude_error_m: FloatArray
    """(T, n) altitude minus its command (the agent's layer when the mission has layers), m."""
    bank_rad: FloatArray
    """(T, n) roll angle, rad, positive right wing down."""
    wind_ned_m_s: FloatArray
    """(T, n, 3) total wind at each aircraft (steady plus turbulence), NED, m/s."""

    @property
    def agent_count(self) -> int:
        """Number of aircraft n."""
        return int(self.poses.shape[1])


@dataclass(frozen=True, eq=False)
class FlightRun:
    """A closed-loop flight and how it did."""

    history: FlightHistory
    """Everything sampled at the guidance rate."""
    metrics: RunMetrics
    """Final metrics, as for the unicycle (speeds are the achieved airspeeds)."""
    fit: FormationFit
    """Formation fit at every sample."""
    config: ClosedLoopConfig
    """How the guidance was run."""


def flight_metrics(mission: Mission, history: FlightHistory) -> tuple[RunMetrics, FormationFit]:
    """The unicycle's metrics (guidance.metrics.run_metrics) of a flight.

    The variant of guidance.kinematic_run.evaluate for flights: the same call,
    with the measured airspeeds in place of the commanded ones, and the poses
    the law was fed (so the heading metric is of the track angle).
    """
    return mission_run_metrics(
        mission, history.times_s, history.poses, history.achieved[..., 0], history.directions
    )


def fly_mission(
    mission: Mission,
    design: GainDesign,
    config: ClosedLoopConfig | None = None,
    rng: np.random.Generator | None = None,
    progress: Callable[[float, float], None] | None = None,
    fleet: Fleet | None = None,
) -> FlightRun:
    """Fly ``mission`` closed-loop on its JSBSim aircraft for ``mission.duration_s``.

    The fleet is built from the mission (trimmed at c at the mission's initial
    poses and altitude, wind and turbulence from the mission; ``rng`` seeds the
    turbulence) unless ``fleet`` is given. ``progress`` is called with the
    simulated time (s) and the relative formation error every
    ``config.progress_fraction`` of the run; the same is logged at INFO.
    Raises ClosedLoopError if an aircraft's state becomes non-finite.
    """
    refuse_shape_sequence(mission, "formation compare")
    cfg = config if config is not None else ClosedLoopConfig()
    aircraft = aircraft_config(mission)
    law = formation_law(mission, design)
    if fleet is None:
        fleet = build_fleet(mission, rng)
    if fleet.n != mission.agent_count:
        raise ValueError(f"the fleet has {fleet.n} aircraft, the mission {mission.agent_count}")
    dt = 1.0 / cfg.guidance_rate_hz
    steps = round(mission.duration_s * cfg.guidance_rate_hz)
    recorder = _Recorder(steps + 1, mission.agent_count)
    altitudes = aircraft.altitudes_msl_m(mission.agent_count)
    route: RouteState | None = None
    report_every = max(1, round(cfg.progress_fraction * steps))
    for k in range(steps + 1):
        try:
            state = fleet.state()
        except SimulationDivergedError as err:
            raise ClosedLoopError(f"{mission.source}: the flight diverged: {err}") from err
        enu = enu_state(state, aircraft.origin)
        heading = enu.yaw_rad
        theta = enu.course_rad if cfg.track_angle == "course" else heading
        poses = np.column_stack([enu.position_m[:, :2], theta])
        route = mission.plan.follow(poses[:, :2], route)
        directions = route.directions
        commands = law.commands(poses, directions, route.feedforward())
        recorder.record(k, state.time_s, poses, enu, directions, commands, state, altitudes)
        if k % report_every == 0 or k == steps:
            _report(mission, aircraft, poses, state.time_s, progress)
        if k == steps:
            break
        fleet.set_commands(
            [
                AutopilotCommand(
                    float(v), float(h), turn_rate_ned_rad_s=float(enu_to_ned_turn_rate_rad_s(w))
                )
                for (v, w), h in zip(commands, altitudes, strict=True)
            ]
        )
        try:
            fleet.step(dt)
        except SimulationDivergedError as err:
            raise ClosedLoopError(
                f"{mission.source}: the flight diverged at t = {fleet.time_s:.2f} s: {err}"
            ) from err
    history = recorder.history()
    metrics, fit = flight_metrics(mission, history)
    return FlightRun(history, metrics, fit, cfg)


def _report(
    mission: Mission,
    aircraft: AircraftConfig,
    poses: FloatArray,
    time_s: float,
    progress: Callable[[float, float], None] | None,
) -> None:
    fit = fit_formation(poses[:, :2], mission.formation, mission.scale_term is None)
    relative = float(fit.relative_error[0])
    logger.info(
        "%s on %s: flown %.0f / %.0f s, formation error %.3g %% of %.0f m",
        mission.name,
        aircraft.model,
        time_s,
        mission.duration_s,
        100.0 * relative,
        float(fit.size_m[0]),
    )
    if progress is not None:
        progress(time_s, relative)


class _Recorder:
    """Preallocated (T, n, ...) arrays filled one guidance tick at a time."""

    def __init__(self, samples: int, n: int) -> None:
        self.times = np.empty(samples)
        self.poses = np.empty((samples, n, 3))
        self.position = np.empty((samples, n, 3))
        self.heading = np.empty((samples, n))
        self.course = np.empty((samples, n))
        self.directions = np.empty((samples, n, 2))
        self.commanded = np.empty((samples, n, 2))
        self.achieved = np.empty((samples, n, 2))
        self.groundspeed = np.empty((samples, n))
        self.altitude_error = np.empty((samples, n))
        self.bank = np.empty((samples, n))
        self.wind = np.empty((samples, n, 3))

    def record(
        self,
        k: int,
        time_s: float,
        poses: FloatArray,
        enu: EnuFleetState,
        directions: FloatArray,
        commands: FloatArray,
        state: FleetState,
        altitudes_msl_m: FloatArray,
    ) -> None:
        self.times[k] = time_s
        self.poses[k] = poses
        self.position[k] = enu.position_m
        self.heading[k] = enu.yaw_rad
        self.course[k] = enu.course_rad
        self.directions[k] = directions
        self.commanded[k] = commands
        self.achieved[k, :, 0] = state.airspeed_m_s
        self.achieved[k, :, 1] = -state.heading_rate_rad_s
        self.groundspeed[k] = state.groundspeed_m_s
        self.altitude_error[k] = state.altitude_msl_m - altitudes_msl_m
        self.bank[k] = state.attitude_rad[:, 0]
        self.wind[k] = state.wind_ned_m_s

    def history(self) -> FlightHistory:
        return FlightHistory(
            times_s=self.times,
            poses=self.poses,
            position_enu_m=self.position,
            heading_yaw_rad=self.heading,
            course_yaw_rad=self.course,
            directions=self.directions,
            commanded=self.commanded,
            achieved=self.achieved,
            groundspeed_m_s=self.groundspeed,
            altitude_error_m=self.altitude_error,
            bank_rad=self.bank,
            wind_ned_m_s=self.wind,
        )

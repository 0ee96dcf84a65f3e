"""One mission flown twice from the same initial poses: on the Dubins unicycle and on JSBSim.

The unicycle run is guidance.kinematic_run.run_kinematic; the flight is
closed_loop.runner.fly_mission. The metrics of both come from
guidance.metrics; this module adds what only a flight has (altitude, bank,
how well the autopilot tracked the law) and the issue's acceptance criteria.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from closed_loop.runner import ClosedLoopConfig, FlightRun, fly_mission
from guidance.gain_record import GainDesign
from guidance.kinematic_run import KinematicRun, run_kinematic
from guidance.metrics import FormationFit, convergence_time_s, heading_error_rad
from guidance.mission import Mission

logger = logging.getLogger(__name__)

FORMATION_BAND = 0.02
"""Acceptance: the formation error stays below this fraction of the formation's size."""
ALTITUDE_BAND_M = 5.0
"""Acceptance: every aircraft stays within this of its commanded altitude throughout, m."""
HEADING_BAND_DEG = 2.0
"""Acceptance: every aircraft's track angle is within this of p at the end, deg."""


@dataclass(frozen=True)
class FlightSummary:
    """What a JSBSim flight adds to guidance.metrics.RunMetrics."""

    convergence_time_band_s: float | None
    """When the formation error fell and stayed below FORMATION_BAND of the size, s."""
    max_altitude_error_m: float
    """Largest |altitude - command| over aircraft and time, m."""
    rms_altitude_error_m: float
    """RMS of altitude - command over aircraft and time, m."""
    max_bank_deg: float
    """Largest |bank| over aircraft and time, deg."""
    rms_airspeed_error_m_s: float
    """RMS of true airspeed - the law's airspeed command, over aircraft and time, m/s."""
    rms_turn_rate_error_rad_s: float
    """RMS of heading rate - the law's turn-rate command, over aircraft and time, rad/s."""
    final_max_track_error_deg: float
    """Largest |track angle the law used - direction of p| at the end, deg."""
    final_max_nose_heading_error_deg: float
    """Largest |nose heading - direction of p| at the end, deg (differs by the crab angle
    in a crosswind)."""
    final_max_course_error_deg: float
    """Largest |ground-track angle - direction of p| at the end, deg."""
    mean_relative_error_last_fifth: float
    """Mean formation error / size over the last fifth of the run."""
    max_relative_error_last_fifth: float
    """Largest formation error / size over the last fifth of the run."""

    def as_dict(self) -> dict[str, float | None]:
        """Plain dictionary for metrics.json."""
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


@dataclass(frozen=True)
class Acceptance:
    """The issue's criteria for a JSBSim flight, each True when met."""

    formation_converged: bool
    """The formation error fell below FORMATION_BAND of the size and stayed there."""
    altitude_held: bool
    """|altitude error| <= ALTITUDE_BAND_M throughout."""
    heading_aligned: bool
    """|track angle - p| <= HEADING_BAND_DEG for every aircraft at the end."""

    @property
    def all_met(self) -> bool:
        """All three criteria hold."""
        return self.formation_converged and self.altitude_held and self.heading_aligned

    def as_dict(self) -> dict[str, bool]:
        """Plain dictionary for metrics.json."""
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


@dataclass(frozen=True, eq=False)
class Comparison:
    """Both runs of one mission and their summaries."""

    mission: Mission
    """The mission flown (with any wind override applied)."""
    unicycle: KinematicRun
    """The Dubins-unicycle run."""
    flight: FlightRun
    """The JSBSim run."""
    unicycle_convergence_time_band_s: float | None
    """The unicycle's time to FORMATION_BAND of the size, s."""
    flight_summary: FlightSummary
    """What only the flight has."""
    acceptance: Acceptance
    """The issue's criteria, for the flight."""


def _last_fifth(times_s: np.ndarray, fit: FormationFit) -> np.ndarray:
    start = times_s[0] + 0.8 * (times_s[-1] - times_s[0])
    return np.asarray(fit.relative_error[times_s >= start])


def summarise_flight(run: FlightRun) -> FlightSummary:
    """FlightSummary of ``run``."""
    h = run.history
    final_p = h.directions[-1]

    def final_error_deg(yaw: np.ndarray) -> float:
        return float(np.rad2deg(np.max(np.abs(heading_error_rad(yaw, final_p)))))

    last = _last_fifth(h.times_s, run.fit)
    return FlightSummary(
        convergence_time_band_s=convergence_time_s(
            h.times_s, run.fit.relative_error, FORMATION_BAND
        ),
        max_altitude_error_m=float(np.max(np.abs(h.altitude_error_m))),
        rms_altitude_error_m=float(np.sqrt(np.mean(h.altitude_error_m**2))),
        max_bank_deg=float(np.rad2deg(np.max(np.abs(h.bank_rad)))),
        rms_airspeed_error_m_s=float(
            np.sqrt(np.mean((h.achieved[..., 0] - h.commanded[..., 0]) ** 2))
        ),
        rms_turn_rate_error_rad_s=float(
            np.sqrt(np.mean((h.achieved[..., 1] - h.commanded[..., 1]) ** 2))
        ),
        final_max_track_error_deg=final_error_deg(h.poses[-1, :, 2]),
        final_max_nose_heading_error_deg=final_error_deg(h.heading_yaw_rad[-1]),
        final_max_course_error_deg=final_error_deg(h.course_yaw_rad[-1]),
        mean_relative_error_last_fifth=float(np.mean(last)),
        max_relative_error_last_fifth=float(np.max(last)),
    )


def acceptance(summary: FlightSummary) -> Acceptance:
    """The issue's criteria applied to a flight's summary."""
    return Acceptance(
        formation_converged=summary.convergence_time_band_s is not None,
        altitude_held=summary.max_altitude_error_m <= ALTITUDE_BAND_M,
        heading_aligned=summary.final_max_track_error_deg <= HEADING_BAND_DEG,
    )


def compare_mission(
    mission: Mission,
    design: GainDesign,
    config: ClosedLoopConfig | None = None,
    rng: np.random.Generator | None = None,
    kinematic_progress: Callable[[float], None] | None = None,
    flight_progress: Callable[[float, float], None] | None = None,
) -> Comparison:
    """Fly ``mission`` on the unicycle, then on JSBSim, from the mission's initial poses.

    ``rng`` seeds the aircraft's turbulence. The progress callbacks receive the
    simulated time in s (and, for the flight, the relative formation error).
    """
    logger.info("%s: flying the Dubins unicycle for %.0f s", mission.name, mission.duration_s)
    unicycle = run_kinematic(mission, design, progress=kinematic_progress)
    logger.info("%s: flying JSBSim for %.0f s", mission.name, mission.duration_s)
    flight = fly_mission(mission, design, config, rng=rng, progress=flight_progress)
    summary = summarise_flight(flight)
    return Comparison(
        mission=mission,
        unicycle=unicycle,
        flight=flight,
        unicycle_convergence_time_band_s=convergence_time_s(
            unicycle.result.times_s, unicycle.fit.relative_error, FORMATION_BAND
        ),
        flight_summary=summary,
        acceptance=acceptance(summary),
    )

"""The evaluation of a flight from its decoded logs: one path for ``report`` and ``run``.

``formation report`` and ``formation run`` both score a flight here, from the logs alone
(:func:`mavlink_bridge.logs.flight_log.decode_flight_log`), so they give one set of
metrics under one set of names. Every time is autopilot time (time_boot_ms), the first
agent's (system id 1) clock: a simulator sped up k times gives simulated seconds, not the
k times fewer wall-clock seconds its tlog stamps count. The other aircraft's clocks are
matched to it through the tlog clock (common to the links of a run). The aircraft are
sampled on one grid over the span every aircraft covers, and put in the mission's ENU
frame. The formation metrics are those of ``formation sim``
(:func:`guidance.metrics.run_metrics`), each agent scored against the direction p of the
leg it is on (:meth:`guidance.navigation.DirectionPlan.advance` along the flown positions); added
are the worst neighbour-distance error over the whole flight, altitude, the time in
failsafe, and commanded against achieved airspeed and turn rate.

Commanded values are what the autopilot received, held as the autopilot holds them: a
steering message (bank or velocity + yaw rate) for 3 s or until the next one or a mode
change; an airspeed (|v| of the velocity form, an ACCEPTED speed command) until the next
one or a mode change. A bank is turned into a turn rate g tan(bank) / V with the logged
airspeed V. The achieved turn rate is the rate of the course over ground. Turn rates are
in the guidance's ENU sense (counter-clockwise positive), as in ``formation sim``'s
figures.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from guidance.errors import MissionError
from guidance.frames import (
    compass_rad_to_enu_yaw_rad,
    ned_to_enu_turn_rate_rad_s,
    turn_rate_for_bank_rad_s,
)
from guidance.metrics import (
    FormationFit,
    RunMetrics,
    closest_approach,
    mission_formations,
    mission_run_metrics,
    neighbour_distances_m,
    stages_in_force,
)
from guidance.mission import Mission
from guidance.navigation import follow_along
from mavlink_bridge.autopilot.endpoint import GUIDED_STEERING_TIMEOUT_S
from mavlink_bridge.logs.flight_log import AircraftLog, FlightLog
from mavlink_bridge.wire.modes import PlaneMode

logger = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]

MISSION_FILE_NAME = "mission.yaml"
"""A run directory's copy of the mission flown (``formation report``'s default mission)."""
ENDPOINT_TLOG_PATTERN = "sysid*.tlog"
"""Names of the SITL endpoints' logs (one per aircraft) in a run directory."""
CLOCK = "autopilot (time_boot_ms of system id 1), s"
"""The clock of every time in the metrics."""


class ReportError(ValueError):
    """The logs and the mission do not make a report (missing aircraft, no overlap...)."""


@dataclass(frozen=True, eq=False)
class FlightSeries:
    """A flight sampled on one time grid, agent axis second (agent i = system id i + 1)."""

    times_s: FloatArray
    """(T,) autopilot time (system id 1's) from the first sample, s."""
    autopilot_time_s: FloatArray
    """(T,) the same instants on system id 1's autopilot clock (merged boot clock), s."""
    log_time_s: FloatArray
    """(T,) the same instants on the tlog clock, s after ``log_epoch_unix_s``."""
    log_epoch_unix_s: float
    """The Unix time the tlog clock counts from (a whole second), s."""
    poses: FloatArray
    """(T, n, 3) east m, north m (from the mission origin), ENU yaw of the heading rad."""
    altitude_msl_m: FloatArray
    """(T, n) altitude above mean sea level, m."""
    airspeed_m_s: FloatArray
    """(T, n) airspeed (VFR_HUD), m/s."""
    commanded_airspeed_m_s: FloatArray
    """(T, n) airspeed target in force, m/s (NaN: none received since the last mode change)."""
    turn_rate_enu_rad_s: FloatArray
    """(T, n) rate of the course over ground, rad/s, ENU (counter-clockwise positive)."""
    commanded_turn_rate_enu_rad_s: FloatArray
    """(T, n) turn rate asked for, rad/s, ENU (NaN: no steering in force)."""
    roll_rad: FloatArray
    """(T, n) roll, rad, positive right wing down."""
    commanded_bank_rad: FloatArray
    """(T, n) bank target in force, rad (NaN: none)."""
    directions: FloatArray
    """(T, n, 2) the mission's desired direction p for each agent (unit, ENU), from the
    leg each agent is on at each instant."""
    failsafe: NDArray[np.bool_]
    """(T, n) the autopilot reports a failsafe (HEARTBEAT system_status CRITICAL)."""


@dataclass(frozen=True, eq=False)
class FlightReport:
    """What ``formation report`` computes."""

    series: FlightSeries
    metrics: RunMetrics
    fit: FormationFit
    neighbour_distance_error_m: FloatArray
    """(T, m) distance across each graph edge minus its desired length, m."""
    summary: dict[str, Any]
    """Everything for metrics.json (plain types)."""


def _unwrap_interp(t: FloatArray, tp: FloatArray, angle_rad: FloatArray) -> FloatArray:
    return np.asarray(np.interp(t, tp, np.unwrap(angle_rad)))


def _held(
    grid_s: FloatArray,
    times_s: FloatArray,
    values: FloatArray,
    hold_s: float,
    breaks_s: FloatArray,
) -> FloatArray:
    """Each value held from its time until the next, ``hold_s`` later or a break (NaN after)."""
    out = np.full(grid_s.shape, np.nan)
    if times_s.size == 0:
        return out
    order = np.argsort(times_s, kind="stable")
    times_s, values = times_s[order], values[order]
    k = np.searchsorted(times_s, grid_s, side="right") - 1
    valid = k >= 0
    kk = np.where(valid, k, 0)
    since = times_s[kk]
    valid &= grid_s - since <= hold_s
    if breaks_s.size:
        b = np.searchsorted(breaks_s, since, side="right")
        next_break = np.where(b < breaks_s.size, breaks_s[np.minimum(b, breaks_s.size - 1)], np.inf)
        valid &= grid_s < next_break
    out[valid] = values[kk][valid]
    return out


def _agent_series(
    aircraft: AircraftLog, grid_boot_s: FloatArray, mission: Mission
) -> dict[str, FloatArray]:
    """One aircraft's tracks on the grid (instants on this aircraft's autopilot clock)."""
    if mission.aircraft is None:
        raise MissionError(f"{mission.source}: aircraft: missing (needed for the geodetic origin)")
    pos = aircraft.position
    att = aircraft.attitude
    air = aircraft.air_data
    enu = pos.enu_m(mission.aircraft.origin)
    east = np.interp(grid_boot_s, pos.time_s, enu[:, 0])
    north = np.interp(grid_boot_s, pos.time_s, enu[:, 1])
    altitude = np.interp(grid_boot_s, pos.time_s, pos.altitude_msl_m)
    if att.time_s.size:
        compass = _unwrap_interp(grid_boot_s, att.time_s, att.yaw_rad)
        roll = np.interp(grid_boot_s, att.time_s, att.roll_rad)
    else:
        compass = _unwrap_interp(grid_boot_s, pos.time_s, np.nan_to_num(pos.heading_rad))
        roll = np.full(grid_boot_s.shape, np.nan)
    yaw_enu = compass_rad_to_enu_yaw_rad(compass)
    if air.time_s.size:
        airspeed = np.interp(grid_boot_s, air.time_s, air.airspeed_m_s)
    else:
        airspeed = np.linalg.norm(pos.velocity_ned_m_s[:, :2], axis=1)
        airspeed = np.interp(grid_boot_s, pos.time_s, airspeed)
    course = np.unwrap(pos.course_rad)
    course_rate_ned = (
        np.gradient(course, pos.time_s) if pos.time_s.size > 1 else np.zeros_like(course)
    )
    turn_rate = ned_to_enu_turn_rate_rad_s(np.interp(grid_boot_s, pos.time_s, course_rate_ned))
    # Any mode change drops steering and speed targets, as in ArduPlane.
    breaks = aircraft.modes.time_s[1:]
    bank_cmd = aircraft.bank_commands
    vel_cmd = aircraft.velocity_commands
    bank_airspeed = (
        np.interp(bank_cmd.time_s, air.time_s, air.airspeed_m_s)
        if air.time_s.size
        else np.full(bank_cmd.time_s.shape, mission.law.speed_m_s)
    )
    bank_turn_enu = ned_to_enu_turn_rate_rad_s(
        turn_rate_for_bank_rad_s(bank_cmd.bank_rad, np.maximum(bank_airspeed, 1.0))
    )

    # Steering outside GUIDED is ignored by the autopilot, so it commands nothing.
    def guided(times_s: FloatArray) -> NDArray[np.bool_]:
        return np.array([aircraft.modes.mode_at(t) == PlaneMode.GUIDED for t in times_s], bool)

    bank_ok, vel_ok = guided(bank_cmd.time_s), guided(vel_cmd.time_s)
    steer_t = np.concatenate([bank_cmd.time_s[bank_ok], vel_cmd.time_s[vel_ok]])
    steer_turn = np.concatenate(
        [bank_turn_enu[bank_ok], ned_to_enu_turn_rate_rad_s(vel_cmd.yaw_rate_rad_s[vel_ok])]
    )
    steer_bank = np.concatenate([bank_cmd.bank_rad[bank_ok], np.full(vel_ok.sum(), np.nan)])
    hold = GUIDED_STEERING_TIMEOUT_S
    speed_cmd = aircraft.speed_commands
    accepted = speed_cmd.accepted
    speed_t = np.concatenate([vel_cmd.time_s[vel_ok], speed_cmd.time_s[accepted]])
    speed_v = np.concatenate([vel_cmd.speed_m_s[vel_ok], speed_cmd.speed_m_s[accepted]])
    return {
        "east": east,
        "north": north,
        "yaw": yaw_enu,
        "altitude": altitude,
        "airspeed": airspeed,
        "turn_rate": turn_rate,
        "roll": roll,
        "commanded_turn_rate": _held(grid_boot_s, steer_t, steer_turn, hold, breaks),
        "commanded_bank": _held(grid_boot_s, steer_t, steer_bank, hold, breaks),
        "commanded_airspeed": _held(grid_boot_s, speed_t, speed_v, math.inf, breaks),
        "failsafe": aircraft.states.critical(grid_boot_s).astype(float),
    }


def _directions(mission: Mission, positions_m: FloatArray) -> FloatArray:
    """(T, n, 2) desired direction of each agent, the route followed along the flown
    positions (guidance.navigation.DirectionPlan.follow, as the nodes follow it)."""
    return follow_along(mission.plan, positions_m)[0]


def flight_series(
    log: FlightLog,
    mission: Mission,
    step_s: float | None = None,
    start_s: float = 0.0,
    end_s: float | None = None,
    from_mode: PlaneMode | None = None,
) -> FlightSeries:
    """Sample the flight of ``mission``'s agents (system ids 1..n) on one time grid.

    Times are on system id 1's autopilot clock. The grid spans the time every aircraft
    has position telemetry for, at ``step_s`` (default: the median GLOBAL_POSITION_INT
    interval), cut to [start_s, end_s] s after its first instant. With ``from_mode`` the
    first instant is when the last aircraft first entered that mode (GUIDED: when guidance
    had them all).
    """
    n = mission.agent_count
    missing = [s for s in range(1, n + 1) if s not in log.aircraft]
    if missing:
        raise ReportError(
            f"mission {mission.name} has {n} agents (system ids 1..{n}) but the logs hold no "
            f"telemetry of system id {', '.join(map(str, missing))}"
        )
    extra = [s for s in log.aircraft if s > n]
    if extra:
        logger.warning("system ids %s are not agents of %s: left out", extra, mission.name)
    aircraft = [log.aircraft[s] for s in range(1, n + 1)]
    reference = aircraft[0]

    def on_reference(a: AircraftLog, times_s: FloatArray) -> FloatArray:
        """Instants of ``a``'s autopilot clock on the reference's, through the tlog clock."""
        if a is reference:
            return np.asarray(times_s, dtype=float)
        return reference.clock.to_boot_s(a.clock.to_log_s(times_s))

    spans = []
    intervals = []
    for a in aircraft:
        if a.position.time_s.size < 2:
            raise ReportError(f"system id {a.system_id}: fewer than 2 GLOBAL_POSITION_INT")
        t = on_reference(a, a.position.time_s[[0, -1]])
        spans.append((float(t[0]), float(t[-1])))
        intervals.append(np.diff(a.position.time_s))
    first = max(s[0] for s in spans)
    last = min(s[1] for s in spans)
    if from_mode is not None:
        entered = []
        for a in aircraft:
            k = np.nonzero(a.modes.custom_mode == int(from_mode))[0]
            if k.size == 0:
                raise ReportError(f"system id {a.system_id} never reported mode {from_mode.name}")
            entered.append(float(on_reference(a, a.modes.time_s[k[:1]])[0]))
        first = max(first, *entered)
    if step_s is None:
        step_s = float(np.median(np.concatenate(intervals)))
    if not step_s > 0:
        raise ReportError(f"the sample step must be > 0 s, got {step_s}")
    begin = first + start_s
    if end_s is not None:
        last = min(last, first + end_s)
    if last - begin < step_s:
        raise ReportError(
            f"the aircraft's logs overlap for {max(last - first, 0.0):.3g} s only"
            + (f" (from {start_s:g} s)" if start_s else "")
        )
    count = math.floor((last - begin) / step_s + 1e-9) + 1
    grid: FloatArray = begin + np.arange(count, dtype=float) * step_s
    grid_log = reference.clock.to_log_s(grid)
    per_agent = [
        _agent_series(a, grid if a is reference else a.clock.to_boot_s(grid_log), mission)
        for a in aircraft
    ]

    def stack(name: str) -> FloatArray:
        return np.stack([p[name] for p in per_agent], axis=1)

    poses = np.stack([stack("east"), stack("north"), stack("yaw")], axis=-1)
    return FlightSeries(
        times_s=grid - grid[0],
        autopilot_time_s=grid,
        log_time_s=grid_log,
        log_epoch_unix_s=log.log_epoch_unix_s,
        poses=poses,
        altitude_msl_m=stack("altitude"),
        airspeed_m_s=stack("airspeed"),
        commanded_airspeed_m_s=stack("commanded_airspeed"),
        turn_rate_enu_rad_s=stack("turn_rate"),
        commanded_turn_rate_enu_rad_s=stack("commanded_turn_rate"),
        roll_rad=stack("roll"),
        commanded_bank_rad=stack("commanded_bank"),
        directions=_directions(mission, poses[..., :2]),
        failsafe=stack("failsafe") > 0.5,
    )


def _rms_where_finite(error: FloatArray) -> float | None:
    finite = np.isfinite(error)
    return float(np.sqrt(np.mean(error[finite] ** 2))) if np.any(finite) else None


def _max_where_finite(error: FloatArray) -> float | None:
    finite = np.isfinite(error)
    return float(np.max(np.abs(error[finite]))) if np.any(finite) else None


def _rms_by_agent(error: FloatArray) -> list[float | None]:
    """RMS over time of each agent's column of a (T, n) error (None: nothing finite)."""
    return [_rms_where_finite(error[:, i]) for i in range(error.shape[1])]


def analyse_flight(series: FlightSeries, mission: Mission) -> FlightReport:
    """Formation, altitude and tracking metrics of a sampled flight."""
    distances = (
        None if mission.scale_term is None else np.array(mission.scale_term.edge_distances_m)
    )
    # A shape sequence is judged against the stage in force, its times on the agents' clock.
    metrics, fit = mission_run_metrics(
        mission,
        series.times_s,
        series.poses,
        series.airspeed_m_s,
        series.directions,
        series.autopilot_time_s,
    )
    lengths = neighbour_distances_m(series.poses[..., :2], mission.graph)
    if distances is None:
        stages = stages_in_force(
            mission, series.autopilot_time_s, series.directions, series.poses[..., :2]
        )
        stage_lengths = np.stack(
            [f.edge_lengths_m(mission.graph) for f in mission_formations(mission)]
        )
        desired = stage_lengths[stages] * fit.scale[:, None]
    else:
        desired = np.broadcast_to(distances, lengths.shape)
    edge_error = lengths - desired
    worst = np.unravel_index(int(np.argmax(np.abs(edge_error))), edge_error.shape)
    edges = [tuple(int(v) for v in e) for e in mission.graph.edges]
    target_alt = None if mission.aircraft is None else mission.aircraft.altitude_msl_m
    # Each agent's own target: its altitude layer when the mission has layers.
    targets = (
        None if mission.aircraft is None else mission.aircraft.altitudes_msl_m(mission.agent_count)
    )
    signed_altitude_error = None if targets is None else series.altitude_msl_m - targets[None, :]
    altitude_error = None if signed_altitude_error is None else np.abs(signed_altitude_error)
    airspeed_error = series.airspeed_m_s - series.commanded_airspeed_m_s
    turn_error = series.turn_rate_enu_rad_s - series.commanded_turn_rate_enu_rad_s
    bank_error = series.roll_rad - series.commanded_bank_rad
    summary: dict[str, Any] = {
        "mission": mission.name,
        "mission_hash": mission.content_hash,
        "agents": mission.agent_count,
        "samples": int(series.times_s.size),
        "sample_step_s": float(series.times_s[1] - series.times_s[0]),
        "clock": CLOCK,
        "start_autopilot_time_s": float(series.autopilot_time_s[0]),
        "start_unix_s": series.log_epoch_unix_s + float(series.log_time_s[0]),
        **metrics.as_dict(),
        "max_formation_error_m": float(np.max(fit.error_m)),
        "max_neighbour_distance_error_m": float(abs(edge_error[worst])),
        "max_neighbour_distance_error_time_s": float(series.times_s[worst[0]]),
        "max_neighbour_distance_error_edge": list(edges[int(worst[1])]),
        "final_max_neighbour_distance_error_m": float(np.max(np.abs(edge_error[-1]))),
        "altitude_target_msl_m": target_alt,
        "altitude_targets_by_agent_msl_m": None if targets is None else targets.tolist(),
        "altitude_band_by_agent_m": None
        if signed_altitude_error is None
        else _band_by_agent(signed_altitude_error),
        "max_altitude_error_m": None if altitude_error is None else float(np.max(altitude_error)),
        "final_max_altitude_error_m": None
        if altitude_error is None
        else float(np.max(altitude_error[-1])),
        "edge_lengths_m": lengths[-1].tolist(),
        "failsafe_fraction": float(np.mean(series.failsafe)),
        "airspeed_tracking_rms_m_s": _rms_where_finite(airspeed_error),
        "airspeed_tracking_rms_by_agent_m_s": _rms_by_agent(airspeed_error),
        "airspeed_tracking_max_m_s": _max_where_finite(airspeed_error),
        "turn_rate_tracking_rms_rad_s": _rms_where_finite(turn_error),
        "turn_rate_tracking_rms_by_agent_rad_s": _rms_by_agent(turn_error),
        "turn_rate_tracking_max_rad_s": _max_where_finite(turn_error),
        "bank_tracking_rms_rad": _rms_where_finite(bank_error),
        "steered_fraction": float(np.mean(np.isfinite(series.commanded_turn_rate_enu_rad_s))),
        **_closest_approach(series.times_s, series.poses[..., :2]),
        "safety_distance_m": None if mission.safety is None else mission.safety.distance_m,
    }
    return FlightReport(series, metrics, fit, edge_error, summary)


def closest_approach_text(summary: dict[str, Any]) -> str:
    """The summary's closest approach as the run and report tables print it."""
    if summary["min_separation_m"] is None:
        return "-"
    i, j = summary["min_separation_pair"]
    text = f"{summary['min_separation_m']:.3g} m (agents {i} and {j} at "
    text += f"{summary['min_separation_time_s']:.1f} s)"
    if summary["safety_distance_m"] is not None:
        text += f", safety distance {summary['safety_distance_m']:g} m"
    return text


def _closest_approach(times_s: FloatArray, positions_m: FloatArray) -> dict[str, Any]:
    """metrics.json's closest approach of the samples (guidance.metrics.closest_approach)."""
    closest = closest_approach(positions_m)
    if closest is None:
        return {
            "min_separation_m": None,
            "min_separation_time_s": None,
            "min_separation_pair": None,
        }
    return {
        "min_separation_m": closest.distance_m,
        "min_separation_time_s": float(times_s[closest.sample]),
        "min_separation_pair": list(closest.agents),
    }


def log_summary(log: FlightLog) -> dict[str, Any]:
    """What metrics.json says about the logs read: records and damaged spans."""
    return {
        "tlog_records": log.records,
        "tlog_damage": [
            {
                "file": str(d.path),
                "offset_bytes": d.offset_bytes,
                "length_bytes": d.length_bytes,
                "reason": d.reason,
            }
            for d in log.damage
        ],
    }


def evaluate_flight(
    log: FlightLog,
    mission: Mission,
    step_s: float | None = None,
    start_s: float = 0.0,
    end_s: float | None = None,
    from_mode: PlaneMode | None = None,
) -> FlightReport:
    """Sample a decoded flight (:func:`flight_series`) and score it (:func:`analyse_flight`):
    what ``formation report`` and ``formation run`` both compute."""
    return analyse_flight(flight_series(log, mission, step_s, start_s, end_s, from_mode), mission)


def _one_log_per_link(found: list[Path]) -> list[Path]:
    """The endpoints' logs of a run directory, without the guidance nodes' of the same links.

    ``formation run`` keeps both in RUN_DIR/tlogs/: each node logs the link its endpoint
    logs too, so reading both would count every packet of those aircraft twice.
    """
    endpoints = [p for p in found if p.match(ENDPOINT_TLOG_PATTERN)]
    if not endpoints:
        return found
    skipped = [p for p in found if p not in endpoints]
    if skipped:
        logger.info(
            "reading the endpoints' logs; left out the other logs of the same links: %s",
            ", ".join(p.name for p in skipped),
        )
    return endpoints


def find_flight_logs(paths: list[Path]) -> tuple[list[Path], Path | None]:
    """The .tlog files named or inside the directories named, and a run directory's mission.

    A directory stands for its *.tlog (else those below it); of a ``formation run``
    directory, the endpoints' sysid<N>.tlog only (see :func:`_one_log_per_link`).
    """
    tlogs: list[Path] = []
    mission: Path | None = None
    for path in paths:
        if path.is_dir():
            found = sorted(path.glob("*.tlog")) or sorted(path.rglob("*.tlog"))
            if not found:
                raise ReportError(f"{path}: no .tlog files in this directory")
            tlogs.extend(_one_log_per_link(found))
            if mission is None and (path / MISSION_FILE_NAME).is_file():
                mission = path / MISSION_FILE_NAME
        elif path.is_file():
            tlogs.append(path)
        else:
            raise ReportError(f"{path}: no such file or directory")
    return tlogs, mission


def _band_by_agent(signed_error: FloatArray) -> list[list[float | None]]:
    """[lowest, highest] of each agent's (T, n) signed error over the finite samples."""
    bands: list[list[float | None]] = []
    for column in signed_error.T:
        finite = column[np.isfinite(column)]
        bands.append([float(finite.min()), float(finite.max())] if finite.size else [None, None])
    return bands

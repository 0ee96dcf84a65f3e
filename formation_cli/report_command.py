"""``formation report``: the metrics and figures of a flight, from its .tlog files alone.

The logs are decoded by :mod:`mavlink_bridge.logs.flight_log`; every time is autopilot
time (time_boot_ms), the first agent's (system id 1) clock: a simulator sped up k times
gives simulated seconds, not the k times fewer wall-clock seconds its tlog stamps count.
The other aircraft's clocks are matched to it through the tlog clock (common to the links
of a run). The aircraft are sampled on one grid over the span every aircraft covers, and
put in the mission's ENU frame. The formation metrics are those of
``formation sim`` (:func:`guidance.metrics.run_metrics`); added are the worst
neighbour-distance error over the whole flight, altitude, and commanded against achieved
airspeed and turn rate.

Commanded values are what the autopilot received, held as the autopilot holds them: a
steering message (bank or velocity + yaw rate) for 3 s or until the next one or a mode
change; an airspeed (|v| of the velocity form, an ACCEPTED speed command) until the next
one or a mode change. A bank is turned into a turn rate g tan(bank) / V with the logged
airspeed V. The achieved turn rate is the rate of the course over ground. Turn rates are
in the guidance's ENU sense (counter-clockwise positive), as in ``formation sim``'s
figures.
"""

from __future__ import annotations

import argparse
import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from formation_cli.figures import (
    plot_snapshots,
    plot_time_series,
    plot_trajectories,
    snapshot_instants_s,
)
from formation_cli.report_figures import plot_flight
from formation_cli.run_directory import new_run_directory, write_metrics
from guidance.errors import MissionError
from guidance.frames import compass_rad_to_enu_yaw_rad
from guidance.metrics import FormationFit, RunMetrics, mission_run_metrics, neighbour_distances_m
from guidance.mission import Mission, load_mission
from mavlink_bridge.autopilot.endpoint import GUIDED_STEERING_TIMEOUT_S
from mavlink_bridge.logs.flight_log import AircraftLog, FlightLog, FlightLogError, decode_flight_log
from mavlink_bridge.wire.modes import PlaneMode
from mavlink_bridge.wire.tlog import TlogFormatError

logger = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]

STANDARD_GRAVITY_M_S2 = 9.80665
MISSION_FILE_NAME = "mission.yaml"
"""A run directory's copy of the mission flown, used when --mission is not given."""
ENDPOINT_TLOG_PATTERN = "sysid*.tlog"
"""Names of the SITL endpoints' logs (one per aircraft) in a run directory."""
REPORT_DIR_NAME = "report"
AUTOPILOT_TIME_LABEL = "autopilot time, system id 1 (s)"
"""The time axis of the report's figures: time_boot_ms, not the tlog's wall clock."""
"""Where the report goes inside a run directory given alone (unless --out)."""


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
    """(T,) the same instants on the tlog clock, Unix s."""
    poses: FloatArray
    """(T, n, 3) east m, north m (from the mission origin), ENU yaw of the heading rad."""
    altitude_msl_m: FloatArray
    """(T, n) altitude above mean sea level, m."""
    airspeed_m_s: FloatArray
    """(T, n) airspeed (VFR_HUD), m/s."""
    commanded_airspeed_m_s: FloatArray
    """(T, n) airspeed target in force, m/s (NaN: none received since the last mode change)."""
    turn_rate_rad_s: FloatArray
    """(T, n) rate of the course over ground, rad/s, ENU (counter-clockwise positive)."""
    commanded_turn_rate_rad_s: FloatArray
    """(T, n) turn rate asked for, rad/s, ENU (NaN: no steering in force)."""
    roll_rad: FloatArray
    """(T, n) roll, rad, positive right wing down."""
    commanded_bank_rad: FloatArray
    """(T, n) bank target in force, rad (NaN: none)."""
    directions: FloatArray
    """(T, n, 2) the mission's desired direction p for each agent (unit, ENU)."""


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
    turn_rate = -np.interp(grid_boot_s, pos.time_s, course_rate_ned)
    # Any mode change drops steering and speed targets, as in ArduPlane.
    breaks = aircraft.modes.time_s[1:]
    bank_cmd = aircraft.bank_commands
    vel_cmd = aircraft.velocity_commands
    bank_airspeed = (
        np.interp(bank_cmd.time_s, air.time_s, air.airspeed_m_s)
        if air.time_s.size
        else np.full(bank_cmd.time_s.shape, mission.law.speed_m_s)
    )
    bank_turn_enu = (
        -STANDARD_GRAVITY_M_S2 * np.tan(bank_cmd.bank_rad) / np.maximum(bank_airspeed, 1.0)
    )

    # Steering outside GUIDED is ignored by the autopilot, so it commands nothing.
    def guided(times_s: FloatArray) -> NDArray[np.bool_]:
        return np.array([aircraft.modes.mode_at(t) == PlaneMode.GUIDED for t in times_s], bool)

    bank_ok, vel_ok = guided(bank_cmd.time_s), guided(vel_cmd.time_s)
    steer_t = np.concatenate([bank_cmd.time_s[bank_ok], vel_cmd.time_s[vel_ok]])
    steer_turn = np.concatenate([bank_turn_enu[bank_ok], -vel_cmd.yaw_rate_rad_s[vel_ok]])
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
    }


def _directions(mission: Mission, positions_m: FloatArray) -> FloatArray:
    """(T, n, 2) desired direction of each agent, legs advanced along the flown positions."""
    plan = mission.plan
    t_count, n = positions_m.shape[:2]
    legs = np.zeros(n, dtype=np.int64)
    out = np.empty((t_count, n, 2))
    for k in range(t_count):
        legs = plan.advance(positions_m[k], legs)
        out[k] = plan.directions(legs)
    return out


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
        poses=poses,
        altitude_msl_m=stack("altitude"),
        airspeed_m_s=stack("airspeed"),
        commanded_airspeed_m_s=stack("commanded_airspeed"),
        turn_rate_rad_s=stack("turn_rate"),
        commanded_turn_rate_rad_s=stack("commanded_turn_rate"),
        roll_rad=stack("roll"),
        commanded_bank_rad=stack("commanded_bank"),
        directions=_directions(mission, poses[..., :2]),
    )


def _rms_where_finite(error: FloatArray) -> float | None:
    finite = np.isfinite(error)
    return float(np.sqrt(np.mean(error[finite] ** 2))) if np.any(finite) else None


def _max_where_finite(error: FloatArray) -> float | None:
    finite = np.isfinite(error)
    return float(np.max(np.abs(error[finite]))) if np.any(finite) else None


def analyse_flight(series: FlightSeries, mission: Mission) -> FlightReport:
    """Formation, altitude and tracking metrics of a sampled flight."""
    distances = (
        None if mission.scale_term is None else np.array(mission.scale_term.edge_distances_m)
    )
    metrics, fit = mission_run_metrics(
        mission, series.times_s, series.poses, series.airspeed_m_s, series.directions
    )
    lengths = neighbour_distances_m(series.poses[..., :2], mission.graph)
    desired = (
        mission.formation.edge_lengths_m(mission.graph)[None, :] * fit.scale[:, None]
        if distances is None
        else np.broadcast_to(distances, lengths.shape)
    )
    edge_error = lengths - desired
    worst = np.unravel_index(int(np.argmax(np.abs(edge_error))), edge_error.shape)
    edges = [tuple(int(v) for v in e) for e in mission.graph.edges]
    target_alt = None if mission.aircraft is None else mission.aircraft.altitude_msl_m
    altitude_error = None if target_alt is None else np.abs(series.altitude_msl_m - target_alt)
    airspeed_error = series.airspeed_m_s - series.commanded_airspeed_m_s
    turn_error = series.turn_rate_rad_s - series.commanded_turn_rate_rad_s
    bank_error = series.roll_rad - series.commanded_bank_rad
    summary: dict[str, Any] = {
        "mission": mission.name,
        "mission_hash": mission.content_hash,
        "agents": mission.agent_count,
        "samples": int(series.times_s.size),
        "sample_step_s": float(series.times_s[1] - series.times_s[0]),
        "clock": "autopilot (time_boot_ms of system id 1), s",
        "start_autopilot_time_s": float(series.autopilot_time_s[0]),
        "start_unix_s": float(series.log_time_s[0]),
        **metrics.as_dict(),
        "max_formation_error_m": float(np.max(fit.error_m)),
        "max_neighbour_distance_error_m": float(abs(edge_error[worst])),
        "max_neighbour_distance_error_time_s": float(series.times_s[worst[0]]),
        "max_neighbour_distance_error_edge": list(edges[int(worst[1])]),
        "final_max_neighbour_distance_error_m": float(np.max(np.abs(edge_error[-1]))),
        "altitude_target_msl_m": target_alt,
        "max_altitude_error_m": None if altitude_error is None else float(np.max(altitude_error)),
        "final_max_altitude_error_m": None
        if altitude_error is None
        else float(np.max(altitude_error[-1])),
        "airspeed_tracking_rms_m_s": _rms_where_finite(airspeed_error),
        "airspeed_tracking_max_m_s": _max_where_finite(airspeed_error),
        "turn_rate_tracking_rms_rad_s": _rms_where_finite(turn_error),
        "turn_rate_tracking_max_rad_s": _max_where_finite(turn_error),
        "bank_tracking_rms_rad": _rms_where_finite(bank_error),
        "steered_fraction": float(np.mean(np.isfinite(series.commanded_turn_rate_rad_s))),
    }
    return FlightReport(series, metrics, fit, edge_error, summary)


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


def _inputs(paths: list[Path]) -> tuple[list[Path], Path | None]:
    """The .tlog files named or inside the directories named, and a run directory's mission."""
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


def _print_summary(report: FlightReport, out: Path, log: FlightLog) -> None:
    s = report.summary
    m = report.metrics

    def fmt(value: float | None, unit: str, scale: float = 1.0, digits: str = ".3g") -> str:
        return "n/a" if value is None else f"{value * scale:{digits}} {unit}"

    converged = "never" if m.convergence_time_s is None else f"{m.convergence_time_s:.2f} s"
    edge = s["max_neighbour_distance_error_edge"]
    rows = [
        ("mission", f"{s['mission']} ({s['agents']} agents)"),
        ("logs", f"{len(log.files)} files, {log.records} records, {len(log.damage)} damaged"),
        ("duration", f"{m.duration_s:.1f} s ({s['samples']} samples)"),
        ("converged (<1 % size)", converged),
        (
            "formation error",
            f"{m.formation_error_m:.3g} m at the end "
            f"({100 * m.formation_error_fraction:.3g} % of {m.formation_size_m:.1f} m), "
            f"max {s['max_formation_error_m']:.3g} m",
        ),
        ("fitted scale", f"{m.fitted_scale:.4f}"),
        (
            "neighbour distance err",
            f"max {s['max_neighbour_distance_error_m']:.3g} m "
            f"(edge {edge[0]}-{edge[1]} at {s['max_neighbour_distance_error_time_s']:.1f} s), "
            f"{s['final_max_neighbour_distance_error_m']:.3g} m at the end",
        ),
        ("max heading error", f"{m.max_heading_error_deg:.3g} deg at the end"),
        ("altitude error", fmt(s["max_altitude_error_m"], "m") + " max"),
        (
            "airspeed vs command",
            f"rms {fmt(s['airspeed_tracking_rms_m_s'], 'm/s')}, "
            f"max {fmt(s['airspeed_tracking_max_m_s'], 'm/s')}",
        ),
        (
            "turn rate vs command",
            f"rms {fmt(s['turn_rate_tracking_rms_rad_s'], 'rad/s')}, "
            f"max {fmt(s['turn_rate_tracking_max_rad_s'], 'rad/s')}",
        ),
        *(("damaged, skipped", str(d)) for d in log.damage),
        ("results", str(out)),
    ]
    width = max(len(k) for k, _ in rows)
    for key, value in rows:
        print(f"{key:<{width}}  {value}")


def report_command(args: argparse.Namespace) -> int:
    """Decode the logs, compute the report, write metrics.json and figures, print a table."""
    try:
        tlogs, run_mission = _inputs(args.logs)
        mission_path = args.mission or run_mission
        if mission_path is None:
            raise ReportError(
                f"no mission: pass --mission, or a run directory with {MISSION_FILE_NAME}"
            )
        mission = load_mission(mission_path)
        log = decode_flight_log(tlogs, strict=args.strict)
        from_mode = PlaneMode.GUIDED if args.from_guided else None
        series = flight_series(log, mission, args.step_s, args.start_s, args.end_s, from_mode)
        report = analyse_flight(series, mission)
    except (ReportError, FlightLogError, TlogFormatError) as err:
        logger.error("%s", err)
        return 2
    if args.out is not None:
        out = args.out
        out.mkdir(parents=True, exist_ok=True)
    elif len(args.logs) == 1 and args.logs[0].is_dir():
        out = args.logs[0] / REPORT_DIR_NAME
        out.mkdir(exist_ok=True)
    else:
        out = new_run_directory(Path("runs"), f"{mission.name}-report")
    summary = {
        **report.summary,
        "mission_file": str(mission_path),
        "tlogs": [str(p) for p in log.files],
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
    write_metrics(out, summary)
    s = report.series
    title = f"{mission.name}: flight log (t: autopilot time of system id 1)"
    plot_trajectories(out / "trajectories.png", s.times_s, s.poses, mission.graph, title)
    instants = snapshot_instants_s(float(s.times_s[-1]), report.metrics.convergence_time_s)
    plot_snapshots(out / "snapshots.png", s.times_s, s.poses, mission.graph, title, instants)
    commands = np.stack([s.commanded_airspeed_m_s, s.commanded_turn_rate_rad_s], axis=-1)
    achieved = np.stack([s.airspeed_m_s, s.turn_rate_rad_s], axis=-1)
    plot_time_series(
        out / "time_series.png",
        s.times_s,
        report.fit.relative_error,
        commands,
        title,
        achieved,
        time_label=AUTOPILOT_TIME_LABEL,
    )
    plot_flight(
        out / "flight.png",
        s.times_s,
        s.altitude_msl_m,
        report.neighbour_distance_error_m,
        s.roll_rad,
        s.commanded_bank_rad,
        title,
        time_label=AUTOPILOT_TIME_LABEL,
    )
    _print_summary(report, out, log)
    return 0


def register(subparsers: Any) -> None:
    """Add ``formation report`` to the command line's subcommands."""
    parser = subparsers.add_parser(
        "report",
        help="metrics and figures of a flight from its .tlog files alone",
        description="Decode the .tlog files of a run (one per aircraft link; a run directory "
        "stands for all of its *.tlog; of a 'formation run', the endpoints' sysid<N>.tlog), "
        "merge the logs of each aircraft on its autopilot clock (time_boot_ms), align the "
        "aircraft through the tlog clock, and compute the "
        "formation metrics of 'formation sim' plus the worst neighbour-distance error, "
        "altitude, and commanded against achieved airspeed and turn rate. Writes metrics.json, "
        "trajectories.png, snapshots.png, time_series.png and flight.png, and prints a table. "
        "Damaged logs are read up to and after each damaged span, with a warning naming the "
        "file and the byte offset (--strict: exit 2 instead).",
    )
    parser.add_argument(
        "logs", type=Path, nargs="+", metavar="RUN_DIR_OR_TLOG", help="run directory or .tlog"
    )
    parser.add_argument(
        "--mission",
        type=Path,
        default=None,
        help=f"mission YAML (default: the run directory's {MISSION_FILE_NAME})",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help=f"output directory (default: RUN_DIR/{REPORT_DIR_NAME}, "
        "or runs/<mission>-report-<time>)",
    )
    parser.add_argument(
        "--step-s",
        type=float,
        default=None,
        help="sample step, autopilot s (default: telemetry's)",
    )
    parser.add_argument(
        "--start-s",
        type=float,
        default=0.0,
        help="skip this long after the common start, autopilot s",
    )
    parser.add_argument(
        "--end-s",
        type=float,
        default=None,
        help="stop this long after the common start, autopilot s",
    )
    parser.add_argument(
        "--from-guided",
        action="store_true",
        help="start when the last aircraft first entered GUIDED (the guidance's start)",
    )
    parser.add_argument("--strict", action="store_true", help="a damaged log is an error (exit 2)")
    parser.set_defaults(handler=report_command)

"""``formation report``: the metrics and figures of a flight, from its .tlog files alone.

The logs are decoded by :mod:`mavlink_bridge.logs.flight_log` and scored by
:mod:`formation_cli.flight_evaluation` (the evaluation ``formation run`` writes its own
metrics.json with, so a report of a run directory gives the run's numbers). Every time is
autopilot time (time_boot_ms) of system id 1; see that module for how commanded and
achieved values are taken. This module finds the logs, writes metrics.json and the
figures, and prints the table.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path
from typing import Any

import numpy as np

from formation_cli.figures import (
    plot_snapshots,
    plot_time_series,
    plot_trajectories,
    snapshot_instants_s,
)
from formation_cli.flight_evaluation import (
    MISSION_FILE_NAME,
    FlightReport,
    ReportError,
    closest_approach_text,
    evaluate_flight,
    find_flight_logs,
    log_summary,
)
from formation_cli.report_figures import plot_flight
from formation_cli.run_directory import new_run_directory, write_metrics
from guidance.mission import load_mission
from mavlink_bridge.logs.flight_log import FlightLog, FlightLogError, decode_flight_log
from mavlink_bridge.wire.modes import PlaneMode
from mavlink_bridge.wire.tlog import TlogFormatError

logger = logging.getLogger(__name__)

REPORT_DIR_NAME = "report"
"""Where the report goes inside a run directory given alone (unless --out)."""
AUTOPILOT_TIME_LABEL = "autopilot time, system id 1 (s)"
"""The time axis of the report's figures: time_boot_ms, not the tlog's wall clock."""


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
        ("closest approach", closest_approach_text(s)),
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
        tlogs, run_mission = find_flight_logs(args.logs)
        mission_path = args.mission or run_mission
        if mission_path is None:
            raise ReportError(
                f"no mission: pass --mission, or a run directory with {MISSION_FILE_NAME}"
            )
        mission = load_mission(mission_path)
        log = decode_flight_log(tlogs, strict=args.strict)
        from_mode = PlaneMode.GUIDED if args.from_guided else None
        report = evaluate_flight(log, mission, args.step_s, args.start_s, args.end_s, from_mode)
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
        **log_summary(log),
        "mission_file": str(mission_path),
        "tlogs": [str(p) for p in log.files],
    }
    write_metrics(out, summary)
    s = report.series
    title = f"{mission.name}: flight log (t: autopilot time of system id 1)"
    plot_trajectories(out / "trajectories.png", s.times_s, s.poses, mission.graph, title)
    instants = snapshot_instants_s(float(s.times_s[-1]), report.metrics.convergence_time_s)
    plot_snapshots(out / "snapshots.png", s.times_s, s.poses, mission.graph, title, instants)
    commands = np.stack([s.commanded_airspeed_m_s, s.commanded_turn_rate_enu_rad_s], axis=-1)
    achieved = np.stack([s.airspeed_m_s, s.turn_rate_enu_rad_s], axis=-1)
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

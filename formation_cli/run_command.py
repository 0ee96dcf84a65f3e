"""``formation run MISSION``: the SITL fleet and one guidance process per UAV, end to end.

This module is the command line: its arguments, the metrics.json it writes and the
summary it prints. The processes (``formation sitl``, one ``formation guide`` per UAV,
the shared-network relay), progress, the stop at convergence plus a margin and the end of
every process (Ctrl-C included) are :mod:`formation_cli.run_orchestration`'s. Once they
have ended, the run is scored from its endpoints' tlogs alone by
:mod:`formation_cli.flight_evaluation`, the evaluation ``formation report`` uses: a report
of the run directory gives the same metrics. It writes runs/<mission>-<time>/ with every
link's .tlog, the nodes' command logs and logs, a copy of the mission, metrics.json and
figures, then prints a summary.
"""

from __future__ import annotations

import argparse
import logging
import shutil
from pathlib import Path
from typing import Any

from formation_cli.fault_flags import (
    FaultFlagError,
    add_fault_arguments,
    fault_argv,
    with_fault_flags,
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
from formation_cli.run_directory import GAINS_FILE_NAME, new_run_directory, write_metrics
from formation_cli.run_figures import plot_run
from formation_cli.run_orchestration import (
    EXIT_USAGE,
    RunOutcome,
    RunSettings,
    exit_status,
    fly,
    fly_in_memory,
)
from guidance.gain_cache import designed_gains, stage_designs
from guidance.gain_file import save_design
from guidance.mission import Mission, load_mission
from mavlink_bridge.autopilot.adsb import AdsbConfig
from mavlink_bridge.logs.flight_log import FlightLogError, decode_flight_log
from mavlink_bridge.wire.tlog import TlogFormatError

logger = logging.getLogger(__name__)

REPO_ROOT = Path(__file__).resolve().parent.parent
DEFAULT_MISSION = REPO_ROOT / "missions" / "j3cub-triangle.yaml"


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``run`` to the ``formation`` command."""
    parser = subparsers.add_parser(
        "run",
        help="fly the mission end to end: SITL fleet + one guidance process per UAV",
        description="Start the mission's JSBSim fleet behind MAVLink endpoints and one "
        "`formation guide` process per UAV; show progress; stop at convergence plus a margin "
        "or at the mission's duration; write runs/<mission>-<time>/ (tlogs, mission.yaml, "
        "metrics.json computed as `formation report` computes them, figures) and print a "
        "summary. Exits 1 if the formation did not converge, 130 after Ctrl-C.",
    )
    parser.add_argument(
        "mission", type=Path, nargs="?", default=DEFAULT_MISSION, help="mission YAML file"
    )
    parser.add_argument("--profile", choices=("ardupilot", "velocity", "px4"), default="ardupilot")
    parser.add_argument("--neighbours", choices=("adsb", "telemetry"), default="adsb")
    parser.add_argument(
        "--clock",
        choices=("lockstep", "realtime"),
        default="lockstep",
        help="lockstep: the SITL steps only when every guide has answered each step and "
        "stops itself at convergence plus the margin, so the run is the same whatever the "
        "machine's load; realtime: the SITL runs at --speedup (default: %(default)s)",
    )
    parser.add_argument(
        "--network",
        choices=("udp", "memory"),
        default="udp",
        help="udp: formation sitl and one formation guide process per UAV over UDP; memory: "
        "the same endpoints, links and bytes in one process on the simulated clock, no "
        "sockets, bit-reproducible and as fast as the CPU allows (default: %(default)s)",
    )
    parser.add_argument(
        "--speedup",
        type=float,
        default=10.0,
        help="simulated s per wall s with --clock realtime (default: %(default)s)",
    )
    parser.add_argument(
        "--seed",
        type=int,
        default=0,
        help="seed of the turbulence, ADS-B noise and (without --fault-seed or the mission's "
        "links.fault_seed) link faults (default: %(default)s)",
    )
    parser.add_argument(
        "--margin-s", type=float, default=20.0, help="simulated s after convergence"
    )
    parser.add_argument("--duration-s", type=float, default=None, help="default: the mission's")
    parser.add_argument(
        "--adsb-rate-hz",
        type=float,
        default=None,
        help="ADSB_VEHICLE reports per second per other aircraft (default: the mission's "
        f"links.adsb_rate_hz, else {AdsbConfig().rate_hz:g}, ArduPilot's)",
    )
    parser.add_argument("--runs-dir", type=Path, default=Path("runs"))
    parser.add_argument("--cache-dir", type=Path, default=Path(".formation-cache/gains"))
    parser.add_argument("--wall-timeout-s", type=float, default=600.0)
    parser.add_argument(
        "--no-stop-at-convergence", action="store_true", help="run the whole duration"
    )
    parser.add_argument(
        "--gcs",
        metavar="CONNECTION",
        default=None,
        help="a ground station for the whole fleet, e.g. udpout:127.0.0.1:14550 "
        "(see formation sitl --gcs; default: off)",
    )
    add_fault_arguments(parser)
    parser.add_argument(
        "--sitl-restarts",
        type=int,
        default=0,
        metavar="N",
        help="start the SITL again, on the same ports, up to N times when it fails by itself "
        "(killed, crashed), then select the steering mode on every aircraft as a ground "
        "station would, so that the guidance resumes (udp network only; docs/node.md) "
        "(default: %(default)s: the run ends)",
    )
    parser.set_defaults(handler=run_command)


def run_command(args: argparse.Namespace) -> int:
    """Fly the mission end to end; see the module docstring."""
    if args.sitl_restarts < 0:
        logger.error("--sitl-restarts must be >= 0, got %d", args.sitl_restarts)
        return EXIT_USAGE
    mission_path = Path(args.mission).resolve()
    mission = load_mission(mission_path)
    try:
        mission = with_fault_flags(mission, args)
    except FaultFlagError as exc:
        logger.error("%s", exc)
        return EXIT_USAGE
    if mission.aircraft is None:
        logger.error("%s has no aircraft section: fly it with `formation sim`", mission_path)
        return EXIT_USAGE
    design = designed_gains(mission, args.cache_dir)  # before the nodes, so they read the cache
    stages = None
    if mission.shape_sequence is not None:
        stages = stage_designs(mission, args.cache_dir)
        if not args.no_stop_at_convergence:
            # The convergence rule judges the first formation: it would stop before a change.
            logger.info("%s changes shape in flight: flying the whole duration", mission.name)
            args.no_stop_at_convergence = True
    settings = RunSettings(
        mission_path=mission_path,
        profile=args.profile,
        neighbours=args.neighbours,
        speedup=args.speedup,
        margin_s=args.margin_s,
        duration_s=args.duration_s if args.duration_s is not None else mission.duration_s,
        adsb_rate_hz=args.adsb_rate_hz,
        cache_dir=Path(args.cache_dir).resolve(),
        wall_timeout_s=args.wall_timeout_s,
        stop_at_convergence=not args.no_stop_at_convergence,
        gcs=args.gcs,
        clock=args.clock,
        network=args.network,
        seed=args.seed,
        fault_flags=tuple(fault_argv(args)),
        sitl_restarts=args.sitl_restarts,
    )
    out = new_run_directory(args.runs_dir, mission.name).resolve()
    shutil.copyfile(mission_path, out / MISSION_FILE_NAME)
    save_design(mission, design, out / GAINS_FILE_NAME)
    if args.network == "memory":
        outcome = fly_in_memory(
            settings, mission, design, out, seed=args.seed, stage_designs=stages
        )
    else:
        outcome = fly(settings, mission, out)
    evaluated = evaluate_run(out, mission, settings, design.gamma, outcome)
    if evaluated is None:
        return exit_status(outcome, converged=False)
    report, metrics = evaluated
    print_summary(mission, report, metrics, out)
    return exit_status(outcome, report.metrics.convergence_time_s is not None)


def evaluate_run(
    out: Path, mission: Mission, settings: RunSettings, gamma_per_s: float, outcome: RunOutcome
) -> tuple[FlightReport, dict[str, Any]] | None:
    """Score the finished run in ``out`` from its endpoints' tlogs, as ``formation report
    RUN_DIR`` does; write metrics.json and the figures. None (logged) if the logs do not
    make a flight to score."""
    try:
        tlogs, _ = find_flight_logs([out])
        log = decode_flight_log(tlogs)
        report = evaluate_flight(log, mission)
    except (ReportError, FlightLogError, TlogFormatError) as err:
        logger.error("the logs in %s do not make a run to evaluate: %s", out / "tlogs", err)
        return None
    metrics = {
        **report.summary,
        **log_summary(log),
        **run_summary(settings, gamma_per_s, outcome),
    }
    write_metrics(out, metrics)
    title = (
        f"{mission.name} over MAVLink ({settings.profile} profile, "
        f"{settings.neighbours} neighbours)"
    )
    plot_run(out, mission, report, title)
    return report, metrics


def run_summary(settings: RunSettings, gamma_per_s: float, outcome: RunOutcome) -> dict[str, Any]:
    """What metrics.json says about the run itself (a report of its logs cannot know)."""
    return {
        "profile": settings.profile,
        "neighbours": settings.neighbours,
        "run_clock": "memory" if settings.network == "memory" else settings.clock,
        "network": settings.network,
        "speedup": settings.speedup if settings.clock == "realtime" else None,
        "gamma_per_s": gamma_per_s,
        "stopped": outcome.reason,
        "faults_injected": outcome.faults,
        "wall_time_s": outcome.wall_time_s,
    }


def print_summary(
    mission: Mission, report: FlightReport, metrics: dict[str, Any], out: Path
) -> None:
    """The summary table of a run (command output)."""
    m = report.metrics
    conv = m.convergence_time_s
    rows = [
        ("mission", f"{mission.name} ({mission.agent_count} agents)"),
        ("profile / neighbours", f"{metrics['profile']} / {metrics['neighbours']}"),
        ("stopped", metrics["stopped"]),
        ("simulated", f"{m.duration_s:.1f} s in {metrics['wall_time_s']:.1f} s wall"),
        ("converged (<1 % size)", "never" if conv is None else f"{conv:.1f} s"),
        (
            "formation error",
            f"{m.formation_error_m:.3g} m ({100 * m.formation_error_fraction:.3g} % "
            f"of {m.formation_size_m:.1f} m)",
        ),
        ("fitted scale", f"{m.fitted_scale:.4f}"),
        ("max edge-length error", f"{100 * m.max_edge_length_error_fraction:.3g} %"),
        ("max heading error", f"{m.max_heading_error_deg:.3g} deg"),
        ("max speed error", f"{100 * m.max_speed_error_fraction:.3g} % of c"),
        ("in failsafe", f"{100 * metrics['failsafe_fraction']:.3g} % of the time"),
        ("closest approach", closest_approach_text(metrics)),
        ("results", str(out)),
    ]
    width = max(len(k) for k, _ in rows)
    for key, value in rows:
        print(f"{key:<{width}}  {value}")
    print(f"{'agent':<6}{'airspeed rms (m/s)':>20}{'turn rate rms (rad/s)':>24}")
    airspeed = metrics["airspeed_tracking_rms_by_agent_m_s"]
    turn_rate = metrics["turn_rate_tracking_rms_by_agent_rad_s"]
    for i in range(mission.agent_count):
        a, w = airspeed[i], turn_rate[i]
        print(f"{i:<6}{'-' if a is None else f'{a:.3f}':>20}{'-' if w is None else f'{w:.4f}':>24}")

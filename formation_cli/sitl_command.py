"""``formation sitl MISSION``: the mission's JSBSim fleet, one MAVLink 2 endpoint per aircraft.

One process serves every aircraft of the mission (see docs/sitl.md). Once every port is
bound it prints, on stdout and nothing else, one line per aircraft and then ``ready``::

    agent 0 sysid 1 udpout:127.0.0.1:15500
    agent 1 sysid 2 udpout:127.0.0.1:15501
    ready

(``formation run`` parses these lines; logging goes to stderr.) With ``--tcp-base-port``,
one ``agent 0 sysid 1 also tcp:127.0.0.1:5760`` line per aircraft follows the UDP lines,
before ``ready`` (six words, so that readers of the five-word lines pass over them).
It runs until SIGINT or SIGTERM, or until ``--duration-s`` of simulated time, and exits 0
with the tlogs flushed.
Base port, signing key and ADS-B settings come from the flags, else from the mission's
optional ``links`` section, else from the defaults.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from closed_loop.mission_fleet import build_fleet, enu_state
from formation_cli.fault_flags import FaultFlagError, add_fault_arguments, with_fault_flags
from formation_cli.run_directory import new_run_directory
from guidance.metrics import ConvergenceWatch
from guidance.mission import LinksConfig, Mission, load_mission
from mavlink_bridge.autopilot.adsb import AdsbConfig, AdsbConfigError
from mavlink_bridge.autopilot.fleet_vehicle import FLEET_STEP_S, FdmFleetVehicle
from mavlink_bridge.autopilot.gcs import GcsConnectionError, parse_gcs_connection
from mavlink_bridge.autopilot.sitl import (
    AUTOPILOT_KINDS,
    DEFAULT_BASE_PORT,
    SitlConfig,
    SitlConfigError,
    serve_sitl,
)
from mavlink_bridge.autopilot.udp import UdpCounters
from mavlink_bridge.network.faults import FaultConfigError, fault_generator
from mavlink_bridge.wire.signing import SigningKeyError

logger = logging.getLogger(__name__)

T = TypeVar("T")

READY_LINE = "ready"
"""Last line printed once every aircraft's port is bound."""
STOPPED_LINE = "stopped"
"""First word of the line printed when the fleet stops: ``stopped converged``, ``stopped
duration`` or ``stopped stopped`` (a signal)."""
CONVERGENCE_CHECK_PERIOD_S = 0.1
"""Simulated time between two looks at the formation error by --stop-at-convergence-margin-s."""


def convergence_stop(
    mission: Mission, fleet: FdmFleetVehicle, margin_s: float
) -> Callable[[float], bool]:
    """A ``stop_when`` for the runner: true once the aircraft's true positions have held the
    formation (error < 1 % of its size) for ``margin_s`` (looked at every 0.1 s simulated)."""
    if mission.aircraft is None:
        raise ValueError(f"{mission.source}: no aircraft section")
    origin = mission.aircraft.origin
    watch = ConvergenceWatch(mission, margin_s)
    next_check = [0.0]

    def stop_when(time_s: float) -> bool:
        if time_s < next_check[0] - 1e-9:
            return False
        next_check[0] = time_s + CONVERGENCE_CHECK_PERIOD_S
        return watch.update(time_s, enu_state(fleet.fdm_fleet.state(), origin).position_m[:, :2])

    return stop_when


_NOTHING_REFUSED = UdpCounters(0, 0, 0, 0, {})


def refusal_summary(index: int, udp: UdpCounters) -> str:
    """One line of the stop summary: what agent ``index``'s UDP port refused."""
    sources = ", ".join(f"{k} {v}" for k, v in sorted(udp.rate_limited_by_source.items()))
    return (
        f"agent {index} UDP port: {udp.rate_limited} datagrams rate-limited"
        f"{f' ({sources})' if sources else ''}, {udp.ignored_datagrams} invalid from others, "
        f"{udp.refused_unsigned} unsigned and {udp.refused_bad_signature} wrongly signed "
        "refused as client"
    )


def agent_line(index: int, connection: str) -> str:
    """The announcement of agent ``index`` (0-based): ``agent i sysid i+1 CONNECTION``."""
    return f"agent {index} sysid {index + 1} {connection}"


def tcp_line(index: int, connection: str) -> str:
    """The TCP announcement of agent ``index``: ``agent i sysid i+1 also tcp:HOST:PORT``."""
    return f"agent {index} sysid {index + 1} also {connection}"


def register(subparsers: Any) -> None:
    """Add the ``sitl`` subcommand to ``formation``'s subparsers."""
    adsb_defaults = AdsbConfig()
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "sitl",
        help="serve the mission's JSBSim fleet, one MAVLink 2 UDP endpoint per aircraft",
        description="Start every aircraft of the mission in JSBSim (trimmed at its start pose "
        "and the mission's speed, CRUISE: holding course, altitude and airspeed until steered), "
        "each behind an ArduPlane-like MAVLink 2 endpoint on UDP base-port + agent index, "
        "system id agent index + 1. Prints 'agent <i> sysid <i+1> udpout:127.0.0.1:<port>' per "
        "aircraft, then 'ready', and serves until SIGINT/SIGTERM or --duration-s.",
    )
    parser.add_argument("mission", type=Path, help="mission YAML file with an aircraft section")
    parser.add_argument(
        "--base-port",
        type=int,
        default=None,
        help="UDP port of agent 0 (sysid 1); agent i gets base-port + i; 0 takes any free "
        f"ports (default: the mission's links.base_port, else {DEFAULT_BASE_PORT})",
    )
    parser.add_argument(
        "--tcp-base-port",
        type=int,
        default=None,
        help="also serve TCP (tcp:127.0.0.1:PORT, one client at a time, as ArduPilot SITL's "
        "5760): agent i on tcp-base-port + i; 0 takes any free ports (default: off)",
    )
    parser.add_argument(
        "--speedup",
        type=float,
        default=1.0,
        help="simulated seconds per wall-clock second; 0 = as fast as possible "
        "(default: %(default)s)",
    )
    parser.add_argument(
        "--tlog-dir",
        type=Path,
        default=None,
        help="where sysid<N>.tlog go (default: a new runs/<mission>-sitl-<time>/)",
    )
    parser.add_argument(
        "--signing-key",
        type=Path,
        default=None,
        help="MAVLink 2 signing key file (32 raw bytes, or a passphrase hashed with SHA-256 "
        "as MAVProxy does); commands must then be signed (default: the mission's "
        "links.signing_key_file, else signing off)",
    )
    parser.add_argument(
        "--adsb-rate-hz",
        type=float,
        default=None,
        help="ADSB_VEHICLE reports per second per other aircraft; 1 reproduces ArduPilot "
        f"(default: the mission's links.adsb_rate_hz, else {adsb_defaults.rate_hz:g})",
    )
    parser.add_argument(
        "--adsb-radius-m",
        type=float,
        default=None,
        help="horizontal range of the reported traffic, m "
        f"(default: the mission's links.adsb_radius_m, else {adsb_defaults.radius_m:g})",
    )
    parser.add_argument(
        "--adsb-noise-m",
        type=float,
        default=None,
        help="standard deviation of the ADS-B horizontal position noise per axis, m "
        "(default: the mission's links.adsb_noise_m, else "
        f"{adsb_defaults.position_noise_m:g})",
    )
    parser.add_argument(
        "--duration-s",
        type=float,
        default=None,
        help="stop after this much simulated time, s (default: run until stopped)",
    )
    parser.add_argument(
        "--seed",
        type=int,
        default=0,
        help="seed of the turbulence and ADS-B noise generators (default: %(default)s)",
    )
    parser.add_argument(
        "--runs-dir", type=Path, default=Path("runs"), help="where the default tlog directory goes"
    )
    parser.add_argument(
        "--gcs",
        metavar="CONNECTION",
        default=None,
        help="also send every vehicle's telemetry to one ground station and route its "
        "commands by target system, e.g. udpout:127.0.0.1:14550 (QGroundControl, Mission "
        "Planner) or udpin:HOST:PORT (default: off)",
    )
    parser.add_argument(
        "--stop-at-convergence-margin-s",
        type=float,
        default=None,
        metavar="S",
        help="stop S simulated seconds after the formation error (from the aircraft's true "
        "positions) stays below 1 %% of its size; decided on the simulated clock, so a "
        "lockstep run stops at the same step every time (default: off)",
    )
    parser.add_argument(
        "--clock",
        choices=("realtime", "lockstep"),
        default="realtime",
        help="realtime: pace the fleet at --speedup; lockstep: step only when every guidance "
        "node has answered the step's telemetry (TIMESYNC barrier), as fast as they allow "
        "(default: %(default)s)",
    )
    parser.add_argument(
        "--autopilot",
        choices=AUTOPILOT_KINDS,
        default="ardupilot",
        help="personality of the endpoints: ardupilot (ArduPlane GUIDED) or px4 (PX4 "
        "fixed-wing OFFBOARD: its modes, setpoint handling and offboard-loss failsafe; "
        "docs/node.md) (default: %(default)s)",
    )
    parser.add_argument(
        "--faults-json",
        type=Path,
        default=None,
        metavar="PATH",
        help="on exit, write what the fault injection did there, by channel (as "
        "metrics.json's faults_injected; default: not written)",
    )
    add_fault_arguments(parser)
    parser.set_defaults(handler=sitl_command)


def _first(flag: T | None, mission_value: T | None, default: T) -> T:
    """The command-line flag if given, else the mission's links value, else the default."""
    if flag is not None:
        return flag
    return mission_value if mission_value is not None else default


def _usage_error(message: str) -> int:
    logger.error("%s", message)
    return 2


def sitl_command(args: argparse.Namespace) -> int:
    """Build the mission's fleet and serve it; returns the exit status."""
    if args.speedup < 0 or not math.isfinite(args.speedup):
        return _usage_error(f"--speedup must be >= 0 (0: as fast as possible), got {args.speedup}")
    if args.duration_s is not None and not args.duration_s > 0:
        return _usage_error(f"--duration-s must be > 0, got {args.duration_s}")
    if args.gcs is not None:
        try:
            parse_gcs_connection(args.gcs)
        except GcsConnectionError as exc:
            return _usage_error(f"--gcs: {exc}")
    mission = load_mission(args.mission)
    try:
        mission = with_fault_flags(mission, args)
    except FaultFlagError as exc:
        return _usage_error(str(exc))
    links = mission.links or LinksConfig()
    defaults = AdsbConfig()
    base_port = _first(args.base_port, links.base_port, DEFAULT_BASE_PORT)
    signing_key = _first(args.signing_key, links.signing_key_file, None)
    try:
        adsb = AdsbConfig(
            radius_m=_first(args.adsb_radius_m, links.adsb_radius_m, defaults.radius_m),
            rate_hz=_first(args.adsb_rate_hz, links.adsb_rate_hz, defaults.rate_hz),
            position_noise_m=_first(
                args.adsb_noise_m, links.adsb_noise_m, defaults.position_noise_m
            ),
        )
    except AdsbConfigError as exc:
        return _usage_error(f"--adsb-*: {exc}")
    rng = np.random.default_rng(args.seed)
    fleet_rng, adsb_rng = rng.spawn(2)
    logger.info("trimming %d aircraft of %s", mission.agent_count, mission.name)
    fleet = FdmFleetVehicle(build_fleet(mission, rng=fleet_rng))
    tlog_dir = args.tlog_dir
    if tlog_dir is None:
        tlog_dir = new_run_directory(args.runs_dir, f"{mission.name}-sitl")
    logger.info("tlogs in %s", tlog_dir)

    tcp_connections: list[str] = []

    def announce(connections: list[str]) -> None:
        for index, connection in enumerate(connections):
            sys.stdout.write(agent_line(index, connection) + "\n")
        for index, connection in enumerate(tcp_connections):
            sys.stdout.write(tcp_line(index, connection) + "\n")
        sys.stdout.write(READY_LINE + "\n")
        sys.stdout.flush()

    stop_when = None
    if args.stop_at_convergence_margin_s is not None:
        stop_when = convergence_stop(mission, fleet, args.stop_at_convergence_margin_s)
    try:
        config = SitlConfig(
            base_port=base_port,
            speedup=args.speedup if args.speedup > 0 else math.inf,
            tlog_dir=tlog_dir,
            signing_key_file=signing_key,
            adsb=adsb,
            step_s=FLEET_STEP_S,
            gcs=args.gcs,
            lockstep=args.clock == "lockstep",
            tcp_base_port=args.tcp_base_port,
            autopilot=args.autopilot,
            faults=links.faults,
        )
        if links.faults:
            logger.info("injecting %d link fault(s) over UDP", len(links.faults))
        stats = serve_sitl(
            fleet,
            config,
            adsb_rng,
            fault_generator(links.fault_seed, args.seed),
            duration_s=args.duration_s,
            stop_when=stop_when,
            on_started=announce,
            on_tcp_started=tcp_connections.extend,
        )
    except (SitlConfigError, SigningKeyError, FaultConfigError) as exc:
        return _usage_error(str(exc))
    except OSError as exc:  # a port taken, typically
        tcp = "" if args.tcp_base_port is None else f" or TCP base port {args.tcp_base_port}"
        return _usage_error(f"cannot serve on base port {base_port}{tcp}: {exc}")
    logger.info(
        "served %.1f s simulated in %.1f s (%.1fx real time)",
        stats.sim_time_s,
        stats.wall_time_s,
        stats.real_time_factor,
    )
    for index, udp in enumerate(stats.udp):
        if udp != _NOTHING_REFUSED:
            logger.info("%s", refusal_summary(index, udp))
    for name, counts in stats.faults.items():
        logger.info("faults on %s: %s", name, counts.as_dict())
    if args.faults_json is not None:
        report = {name: counts.as_dict() for name, counts in stats.faults.items()}
        args.faults_json.write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    reason = "converged" if stats.reason == "condition" else stats.reason
    sys.stdout.write(f"{STOPPED_LINE} {reason}\n")
    sys.stdout.flush()
    if stats.lockstep is not None:
        logger.info(
            "lockstep: %d barrier rounds; stalls by agent %s; never connected %s",
            stats.lockstep.rounds,
            stats.lockstep.stalls or "none",
            stats.lockstep.never_connected or "none",
        )
    return 0

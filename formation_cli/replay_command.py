"""``formation replay``: a recorded guidance link, replayed offline against the current code.

The node and the link are built exactly as ``formation guide`` builds them
(:func:`formation_cli.guide_command.node_config` and
:func:`formation_cli.guide_command.guide_link_config`); the received packets of the log
are fed to them on the log's clock (:mod:`mavlink_bridge.companion.replay`). Exit status:
0 when every command is within tolerance of the recorded one, 1 beyond, 2 for unusable
input.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import sys
from pathlib import Path

from formation_cli.guide_command import add_link_arguments, guide_link_config, node_config
from formation_cli.run_directory import GAINS_FILE_NAME
from guidance.errors import GainDesignError
from guidance.mission import load_mission
from guidance.node import GuidanceNode
from mavlink_bridge.companion.link import GuidanceLink, GuidanceLinkError
from mavlink_bridge.companion.replay import (
    ReplayError,
    compare_commands,
    format_comparison,
    replay_link,
    written_by_autopilot,
)
from mavlink_bridge.wire.tlog import scan_tlog

logger = logging.getLogger(__name__)

EXIT_DIVERGED = 1
"""Exit status when a command differs from the recorded one beyond the tolerance."""
EXIT_UNUSABLE = 2
"""Exit status when the log or the arguments cannot be replayed."""


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``replay`` to the ``formation`` command."""
    parser = subparsers.add_parser(
        "replay",
        help="replay a guidance node's .tlog offline and compare its commands",
        description="Feed the packets a guidance node received (its --tlog, e.g. "
        "runs/<run>/tlogs/guide-agent<I>.tlog) to the current node and link code on the "
        "log's clock, without sockets, and compare every steering command with the one "
        "recorded. Exits 0 when all are within tolerance, 1 otherwise. Give the options "
        "the node was started with (formation run uses the defaults).",
    )
    parser.add_argument("tlog", type=Path, help="the guidance node's .tlog")
    parser.add_argument("--mission", type=Path, required=True, help="mission YAML file")
    parser.add_argument("--agent", type=int, required=True, help="agent index (sysid - 1)")
    add_link_arguments(parser)
    parser.add_argument(
        "--gain-scale-factor",
        type=float,
        default=1.0,
        help="multiply the mission's gain_scale (a deliberate change, to see replay catch it)",
    )
    parser.add_argument(
        "--tolerance-rad",
        type=float,
        default=0.0,
        help="accepted |difference| of angles and angular rates, rad (default: identical)",
    )
    parser.add_argument(
        "--tolerance-m-s",
        type=float,
        default=0.0,
        help="accepted |difference| of speeds and velocities, m/s (default: identical)",
    )
    parser.add_argument(
        "--gains",
        type=Path,
        metavar="FILE",
        help=f"the gains the node flew (default: the {GAINS_FILE_NAME} beside --mission, which "
        "formation run writes in its run directory; without one, the design cache)",
    )
    parser.add_argument(
        "--cache-dir", type=Path, default=Path(".formation-cache/gains"), help="designed gains"
    )
    parser.set_defaults(handler=replay_command)


def tolerances(tolerance_rad: float, tolerance_m_s: float) -> dict[str, float]:
    """Per-field tolerances from the angle and speed tolerances."""
    out: dict[str, float] = {}
    for name in ("roll_rad", "yaw_rad", "yaw_rate_rad_s"):
        out[name] = tolerance_rad
    for name in ("speed_m_s", "velocity_north_m_s", "velocity_east_m_s", "velocity_down_m_s"):
        out[name] = tolerance_m_s
    return out


def replay_command(args: argparse.Namespace) -> int:
    """Replay one node's log; print the comparison."""
    if not args.gain_scale_factor > 0:
        logger.error("--gain-scale-factor must be positive, got %g", args.gain_scale_factor)
        return EXIT_UNUSABLE
    mission = load_mission(args.mission)
    if args.gain_scale_factor != 1.0:
        mission = dataclasses.replace(
            mission, gain_scale=mission.gain_scale * args.gain_scale_factor
        )
        logger.info("gain_scale changed to %g", mission.gain_scale)
    gains = args.gains
    if gains is None and (args.mission.parent / GAINS_FILE_NAME).is_file():
        gains = args.mission.parent / GAINS_FILE_NAME
        logger.info("flying the run's gains, %s", gains)
    try:
        config = node_config(
            mission, args.agent, args.cache_dir, args.rate_hz, args.neighbour_timeout_s, gains
        )
        link_config = guide_link_config(mission, args, None)
    except (GuidanceLinkError, GainDesignError) as err:
        logger.error("%s", err)
        return EXIT_UNUSABLE
    try:
        scan = scan_tlog(args.tlog)
    except OSError as err:
        logger.error("%s: %s", args.tlog, err.strerror or err)
        return EXIT_UNUSABLE
    if scan.damage:
        first = scan.damage[0]
        logger.error(
            "%s; replaying the %d records before byte %d",
            first,
            sum(1 for r in scan.records if r.offset_bytes < first.offset_bytes),
            first.offset_bytes,
        )
    readable = [
        (r.timestamp_us, r.packet)
        for r in scan.records
        if not scan.damage or r.offset_bytes < scan.damage[0].offset_bytes
    ]
    # On one simulated clock (an in-memory run) both sides log an answer under its
    # request's stamp, so the hint can fire on a node's own log: it decides only when the
    # replay does not reproduce the log.
    autopilot_side = written_by_autopilot(readable, link_config.target_system)
    try:
        result = replay_link(
            readable,
            link_config.target_system,
            lambda local_s: GuidanceLink(link_config, GuidanceNode(config), local_s),
        )
    except (ReplayError, GuidanceLinkError) as err:
        if autopilot_side:
            return _wrong_log(args.tlog, link_config.target_system)
        logger.error("%s: %s", args.tlog, err)
        return EXIT_UNUSABLE
    comparison = compare_commands(result, tolerances(args.tolerance_rad, args.tolerance_m_s))
    if autopilot_side and not comparison.within_tolerance:
        return _wrong_log(args.tlog, link_config.target_system)
    sys.stdout.write(format_comparison(comparison, result) + "\n")
    if scan.damage:
        return EXIT_UNUSABLE if comparison.within_tolerance else EXIT_DIVERGED
    return 0 if comparison.within_tolerance else EXIT_DIVERGED


def _wrong_log(tlog: Path, system_id: int) -> int:
    logger.error(
        "%s is the autopilot side's log of system %d (a formation sitl sysid<N>.tlog: what "
        "its endpoint received and sent), not a guidance node's: replay the node's own "
        "--tlog (formation run writes it as runs/<run>/tlogs/guide-agent<I>.tlog)",
        tlog,
        system_id,
    )
    return EXIT_UNUSABLE

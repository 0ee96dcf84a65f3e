"""``formation guide``: the guidance node of one UAV, one OS process per UAV.

What would run on the companion computer: it loads the mission and its designed gains,
keeps only this agent's share, and flies the law over MAVLink to its autopilot through
:mod:`mavlink_bridge.companion.link` (sans-I/O) and its asyncio adapter
(:mod:`mavlink_bridge.companion.transport`: UDP, TCP client and server, serial). Logging
goes to stderr; stdout carries the two lines of :mod:`formation_cli.guide_lines` (loaded
and waiting for the autopilot; steering), which ``formation run`` waits for.
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import gc
import logging
import signal
import sys
import time
from pathlib import Path
from typing import Any

from formation_cli.guide_lines import steering_line, waiting_line
from guidance.gain_cache import designed_gains, stage_designs
from guidance.gain_file import load_design
from guidance.mission import Mission, load_mission
from guidance.node import GuidanceNode, NodeConfig
from mavlink_bridge.companion import mission_config
from mavlink_bridge.companion.connection import FORMS
from mavlink_bridge.companion.link import (
    AutopilotNotFoundError,
    GuidanceLink,
    GuidanceLinkError,
    LinkConfig,
)
from mavlink_bridge.companion.neighbours import NEIGHBOUR_SOURCES
from mavlink_bridge.companion.profiles import (
    PROFILES,
)
from mavlink_bridge.companion.transport import ConnectionStringError, LinkOpenError, run_link
from mavlink_bridge.wire.signing import (
    SigningConfig,
    SigningKeyError,
    current_signing_timestamp,
    load_key,
)

logger = logging.getLogger(__name__)

EXIT_NO_AUTOPILOT = 3
"""Exit status when the autopilot's HEARTBEAT never came."""
EXIT_NEVER_STEERED = 4
"""Exit status when the node was stopped without ever having steered (the reasons are
logged): a node refused by its autopilot must not look like a flight that went well."""
STEERING_WATCH_S = 0.05
"""Wall time between looks at whether the first steering command went out, s."""


def announce(line: str) -> None:
    """One of :mod:`formation_cli.guide_lines`' lines on stdout (logging is on stderr)."""
    sys.stdout.write(line + "\n")
    sys.stdout.flush()


async def announce_steering(link: GuidanceLink, agent: int) -> None:
    """Print the ready line once the link has sent its first steering command."""
    while link.counters.steering_messages == 0:
        await asyncio.sleep(STEERING_WATCH_S)
    announce(steering_line(agent))


def field_default(config_class: type, name: str) -> Any:
    """The default of a configuration dataclass's field: the one place each setting's
    default is defined, so the command line flies what a library caller gets."""
    for f in dataclasses.fields(config_class):
        if f.name == name:
            if f.default is dataclasses.MISSING:
                raise TypeError(f"{config_class.__name__}.{name} has no default")
            return f.default
    raise TypeError(f"{config_class.__name__} has no field {name!r}")


def add_link_arguments(parser: argparse.ArgumentParser) -> None:
    """The node and link settings ``guide`` and ``replay`` share, with the library's
    defaults (NodeConfig, LinkConfig)."""
    parser.add_argument("--profile", choices=PROFILES, default=field_default(LinkConfig, "profile"))
    parser.add_argument(
        "--neighbours",
        choices=NEIGHBOUR_SOURCES,
        default=field_default(LinkConfig, "neighbours"),
    )
    parser.add_argument(
        "--rate-hz",
        type=float,
        default=field_default(NodeConfig, "rate_hz"),
        help="decision rate (autopilot clock; default: %(default)s)",
    )
    parser.add_argument(
        "--neighbour-timeout-s",
        type=float,
        default=field_default(NodeConfig, "neighbour_timeout_s"),
    )
    parser.add_argument(
        "--heartbeat-timeout-s",
        type=float,
        default=field_default(LinkConfig, "heartbeat_timeout_s"),
        help="wall seconds",
    )
    parser.add_argument(
        "--speed-threshold-m-s",
        type=float,
        default=field_default(LinkConfig, "speed_threshold_m_s"),
        help="speed change that triggers a new GUIDED_CHANGE_SPEED (default: %(default)s)",
    )
    parser.add_argument(
        "--reposition-period-s",
        type=float,
        default=field_default(LinkConfig, "reposition_period_s"),
        help="ardupilot: move the GUIDED destination ahead along p this often (autopilot "
        "clock), so that a lapse ends in a loiter nearby; 0: never (default: %(default)s)",
    )
    parser.add_argument(
        "--reposition-lead-s",
        type=float,
        default=field_default(LinkConfig, "reposition_lead_s"),
        help="ardupilot: how far ahead, in seconds of flight (default: %(default)s)",
    )


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``guide`` to the ``formation`` command."""
    parser = subparsers.add_parser(
        "guide",
        help="fly one UAV's guidance over MAVLink (one process per UAV)",
        description="The on-board guidance node of agent I: reads its own state from its "
        "autopilot and its neighbours from ADS-B traffic (or their telemetry on a shared "
        "network), evaluates the law (21) at --rate-hz of the autopilot's clock and sends the "
        "command by the chosen profile. Ctrl-C stops steering and the autopilot's own "
        "navigation takes over: ArduPlane in GUIDED, 3 s after the last attitude target, flies "
        "to its GUIDED destination and circles it (the node keeps that destination a few "
        "seconds ahead along p, see --reposition-period-s; without it, the point where GUIDED "
        "was engaged). With --profile px4, Ctrl-C first sets FW_AIRSPD_TRIM back to its value "
        "at start-up (PX4's echo awaited up to 6 s); PX4 fails safe to Position mode 1 s "
        "after the last setpoint. A pilot's mode change stops steering until GUIDED is "
        "selected again; "
        "after an autopilot reboot the node waits for that too. On stdout (logging goes to "
        "stderr) it prints 'agent I waiting for its autopilot on CONNECTION' once loaded, "
        "then 'agent I steering' once its first steering command is sent.",
    )
    parser.add_argument("--mission", type=Path, required=True, help="mission YAML file")
    parser.add_argument("--agent", type=int, required=True, help="agent index (sysid - 1)")
    parser.add_argument(
        "--link",
        required=True,
        help=f"connection to the autopilot, in pymavlink's spelling: {FORMS} (serial default "
        "57600 baud; tcp: reconnects with back-off; tcpin: one client at a time). "
        "Examples: tcp:127.0.0.1:5760, /dev/ttyAMA0,921600, udpout:127.0.0.1:15500",
    )
    add_link_arguments(parser)
    parser.add_argument(
        "--shared",
        default=None,
        help="shared network for --neighbours telemetry (udpout:HOST:PORT of a relay; "
        "any --link form is accepted)",
    )
    parser.add_argument("--tlog", type=Path, default=None, help="write this link's .tlog")
    parser.add_argument("--command-log", type=Path, default=None, help="CSV of the decisions")
    parser.add_argument(
        "--signing-key",
        type=Path,
        default=None,
        help="MAVLink 2 signing key file (default: the mission's links.signing_key_file, "
        "else signing off)",
    )
    parser.add_argument(
        "--gains",
        type=Path,
        default=None,
        metavar="FILE",
        help="fly the gains of this file (from `formation design MISSION --export FILE`); "
        "refused unless designed for this mission. Without it, the design cache is used",
    )
    parser.add_argument(
        "--cache-dir", type=Path, default=Path(".formation-cache/gains"), help="designed gains"
    )
    parser.set_defaults(handler=guide_command)


def node_config(
    mission: Mission,
    agent: int,
    cache_dir: Path,
    rate_hz: float,
    timeout_s: float,
    gains_file: Path | None = None,
) -> NodeConfig:
    """The on-board configuration of ``agent``: its gains and the mission's law and plan.

    The gains come from ``gains_file`` when given (checked against the mission's design
    hash and verified), else from the design cache in ``cache_dir``.
    """
    if not 0 <= agent < mission.agent_count:
        raise GuidanceLinkError(
            f"--agent {agent}: the mission has agents 0..{mission.agent_count - 1}"
        )
    design = (
        designed_gains(mission, cache_dir)
        if gains_file is None
        else load_design(mission, gains_file)
    )
    stages = None
    if mission.shape_sequence is not None:
        # Every stage's gains before the flight; stage 0's are the ones loaded above.
        stages = (design, *stage_designs(mission, cache_dir)[1:])
    return mission_config.node_config(
        mission, design, agent, stages, rate_hz=rate_hz, neighbour_timeout_s=timeout_s
    )


def guide_link_config(
    mission: Mission, args: argparse.Namespace, signing: SigningConfig | None
) -> LinkConfig:
    """The link configuration of ``formation guide``'s arguments (``formation replay``
    builds its link with this too, so both fly the same link)."""
    return mission_config.link_config(
        mission,
        args.agent,
        profile=args.profile,
        neighbours=args.neighbours,
        heartbeat_timeout_s=args.heartbeat_timeout_s,
        speed_threshold_m_s=args.speed_threshold_m_s,
        reposition_period_s=args.reposition_period_s,
        reposition_lead_s=args.reposition_lead_s,
        signing=signing,
    )


def guide_command(args: argparse.Namespace) -> int:
    """Run one node until SIGINT/SIGTERM."""
    mission = load_mission(args.mission)
    try:
        config = node_config(
            mission,
            args.agent,
            args.cache_dir,
            args.rate_hz,
            args.neighbour_timeout_s,
            args.gains,
        )
    except GuidanceLinkError as err:
        logger.error("%s", err)
        return 2
    if args.neighbours == "telemetry" and args.shared is None:
        logger.error("--neighbours telemetry needs --shared CONNECTION (the shared network)")
        return 2
    signing = None
    # As formation sitl: the flag, else the mission's links.signing_key_file (formation
    # run passes no flag, so a mission that signs its SITL signs its nodes too).
    key_file = args.signing_key
    if key_file is None and mission.links is not None:
        key_file = mission.links.signing_key_file
    if key_file is not None:
        try:
            key = load_key(key_file)
        except SigningKeyError as err:
            logger.error("agent %d: %s", args.agent, err)
            return 2
        signing = SigningConfig(key, initial_timestamp=current_signing_timestamp())
    link_config = guide_link_config(mission, args, signing)

    async def _main() -> bool:
        """Run the node until stopped; whether it ever steered."""
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        link = GuidanceLink(link_config, GuidanceNode(config), time.time())
        logger.info(
            "agent %d: %s profile, %s neighbours %s, link %s",
            args.agent,
            args.profile,
            args.neighbours,
            list(config.gains.neighbours),
            args.link,
        )
        announce(waiting_line(args.agent, args.link))
        watcher = asyncio.create_task(announce_steering(link, args.agent))
        try:
            await run_link(link, args.link, stop, args.shared, args.tlog, args.command_log)
        finally:
            watcher.cancel()
            for sig in (signal.SIGINT, signal.SIGTERM):
                loop.remove_signal_handler(sig)
            c = link.counters
            logger.info(
                "agent %d: stopped; %d packets in, %d steering messages, %d refused ACKs",
                args.agent,
                c.packets_received,
                c.steering_messages,
                c.acks_refused,
            )
            if not link.steered:
                # Also for a run shorter than the link's own never-steered warning.
                logger.warning(
                    "agent %d: never steered: %s",
                    args.agent,
                    "; ".join(link.not_steering_reasons()) or "no reason seen",
                )
        return link.steered

    # Everything loaded so far lives as long as the process: keep it out of the cyclic
    # collector's generations, so its pauses stay short while flying.
    gc.collect()
    gc.freeze()
    try:
        steered = asyncio.run(_main())
    except AutopilotNotFoundError as err:
        logger.error("agent %d: %s", args.agent, err)
        return EXIT_NO_AUTOPILOT
    except (ConnectionStringError, LinkOpenError, GuidanceLinkError) as err:
        logger.error("agent %d: %s", args.agent, err)
        return 2
    return 0 if steered else EXIT_NEVER_STEERED

"""Entry point of the ``formation`` command.

Each subcommand lives in its own module, imported only when that subcommand runs: on a
companion computer with only the ``companion`` extra installed, ``formation guide`` must
start without JSBSim, cvxpy, scipy or matplotlib. ``formation --help`` imports them all
and lists a subcommand whose dependencies are missing with the extra that brings them.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence

from guidance.errors import GainDesignError, MissionError
from mavlink_bridge.errors import MavlinkBridgeError

logger = logging.getLogger("formation")

COMMAND_MODULES: dict[str, str] = {
    "design": "formation_cli.kinematic_commands",
    "sim": "formation_cli.kinematic_commands",
    "compare": "formation_cli.compare_command",
    "sitl": "formation_cli.sitl_command",
    "guide": "formation_cli.guide_command",
    "run": "formation_cli.run_command",
    "report": "formation_cli.report_command",
    "replay": "formation_cli.replay_command",
    "sweep": "formation_cli.sweep_command",
    "tune": "formation_cli.tune_command",
}
"""Subcommand -> the module whose ``register(subparsers)`` adds it (in --help order)."""

SIM_EXTRA_HINT = "pip install 'formation-guidance[sim]'"


def build_parser(commands: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The argument parser with ``commands`` (default: every subcommand)."""
    parser = argparse.ArgumentParser(
        prog="formation",
        description="Distributed formation guidance for fixed-wing UAVs (Fathian, Summers, Gans): "
        "design gains, simulate, and fly over MAVLink.",
    )
    parser.add_argument(
        "--log-level",
        default="INFO",
        choices=["DEBUG", "INFO", "WARNING", "ERROR"],
        help="logging level (default: %(default)s)",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    wanted = list(COMMAND_MODULES) if commands is None else list(commands)
    registered: set[str] = set()
    for command in wanted:
        module_name = COMMAND_MODULES[command]
        if module_name in registered:
            continue
        registered.add(module_name)
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as err:
            if err.name is None or err.name.split(".")[0] in ("formation_cli", "guidance"):
                raise
            for name, other in COMMAND_MODULES.items():
                if other == module_name:
                    _register_unavailable(sub, name, err.name)
            continue
        module.register(sub)
    return parser


def _register_unavailable(
    sub: argparse._SubParsersAction[argparse.ArgumentParser], command: str, missing: str
) -> None:
    """A subcommand whose dependencies are not installed: it says which, and how to get them."""
    message = f"needs {missing}, which is not installed here ({SIM_EXTRA_HINT})"
    parser = sub.add_parser(command, help=f"(unavailable: {message})", add_help=True)
    parser.add_argument("rest", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)

    def unavailable(_args: argparse.Namespace) -> int:
        logger.error("formation %s %s", command, message)
        return 2

    parser.set_defaults(handler=unavailable)


def requested_command(argv: Sequence[str]) -> str | None:
    """The subcommand named on the command line, or None (help, or a mistake)."""
    tokens = iter(argv)
    for token in tokens:
        if token == "--log-level":
            next(tokens, None)
        elif token.startswith("-"):
            continue
        else:
            return token if token in COMMAND_MODULES else None
    return None


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    arguments = list(sys.argv[1:] if argv is None else argv)
    command = requested_command(arguments)
    parser = build_parser(None if command is None else [command])
    args = parser.parse_args(arguments)
    logging.basicConfig(
        level=getattr(logging, args.log_level),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        datefmt="%H:%M:%S",
    )
    try:
        status: int = args.handler(args)
    except (MissionError, GainDesignError, MavlinkBridgeError) as err:
        logger.error("%s", err)
        return 2
    return status


if __name__ == "__main__":
    sys.exit(main())

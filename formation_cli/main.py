"""Entry point of the ``formation`` command."""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence
from pathlib import Path

from formation_cli import (
    compare_command,
    guide_command,
    kinematic_commands,
    replay_command,
    report_command,
    run_command,
    sitl_command,
)
from guidance.errors import GainDesignError, MissionError

logger = logging.getLogger("formation")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand."""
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

    design = sub.add_parser(
        "design",
        help="design the mission's gains (SDP of Algorithm 1); print gamma and the spectrum",
        description="Solve the SDP (12)-(13) for the mission's formation and sensing graph, "
        "verify the result (Theorem 1's conditions), print gamma, the spectrum, the solver and "
        "its time, and write the gains to the cache keyed by the mission's design hash.",
    )
    kinematic_commands.add_common_arguments(design)
    design.add_argument("--redesign", action="store_true", help="ignore cached gains")
    design.add_argument(
        "--method",
        choices=("auto", "exact", "fast"),
        default="auto",
        help="exact: the SDP through cvxpy; fast: the structured barrier method; auto: exact "
        "up to 20 agents, fast above (default: %(default)s)",
    )
    design.set_defaults(handler=kinematic_commands.design_command)

    sim = sub.add_parser(
        "sim",
        help="fly the mission on Dubins unicycles and write metrics and figures",
        description="Simulate the mission's law ((21) with (2) or (9)) on the Dubins unicycle "
        "(14)-(15), print the metrics and write runs/<mission>-<time>/ with metrics.json and "
        "figures like the paper's Figs. 4-7. Exits 1 if the formation did not converge.",
    )
    kinematic_commands.add_common_arguments(sim)
    sim.add_argument("--runs-dir", type=Path, default=Path("runs"), help="where run directories go")
    sim.set_defaults(handler=kinematic_commands.sim_command)
    compare_command.register(sub)
    sitl_command.register(sub)
    guide_command.register(sub)
    run_command.register(sub)
    report_command.register(sub)
    replay_command.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=getattr(logging, args.log_level),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        datefmt="%H:%M:%S",
    )
    kinematic_commands.np_print_options()
    try:
        status: int = args.handler(args)
    except (MissionError, GainDesignError) as err:
        logger.error("%s", err)
        return 2
    return status


if __name__ == "__main__":
    sys.exit(main())

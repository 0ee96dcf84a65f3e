"""Serve a line of STAND-IN kinematic aircraft over MAVLink, for trying clients by hand.

``python -m mavlink_bridge --aircraft 3`` prints one connection string per aircraft and
runs until Ctrl-C. The mission-driven JSBSim fleet is served by ``formation sitl``.
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
from pathlib import Path

from mavlink_bridge.autopilot.sitl import DEFAULT_BASE_PORT, SitlConfig, serve_sitl
from mavlink_bridge.autopilot.standin_fleet import line_abreast

logger = logging.getLogger("mavlink_bridge")


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; returns the exit status."""
    parser = argparse.ArgumentParser(prog="python -m mavlink_bridge", description=__doc__)
    parser.add_argument("--aircraft", type=int, default=3, help="number of aircraft")
    parser.add_argument("--base-port", type=int, default=DEFAULT_BASE_PORT)
    parser.add_argument("--speedup", type=float, default=1.0, help="0 = as fast as possible")
    parser.add_argument("--tlog-dir", type=Path, default=None)
    parser.add_argument("--signing-key", type=Path, default=None)
    parser.add_argument("--duration-s", type=float, default=None, help="simulated seconds")
    parser.add_argument("--log-level", default="INFO")
    args = parser.parse_args(argv)
    logging.basicConfig(level=args.log_level.upper(), format="%(levelname)s %(name)s: %(message)s")
    if args.aircraft < 1:
        parser.error("--aircraft must be at least 1")

    def announce(strings: list[str]) -> None:
        for system_id, text in enumerate(strings, start=1):
            sys.stdout.write(f"sysid {system_id}: {text}\n")
        sys.stdout.flush()

    config = SitlConfig(
        base_port=args.base_port,
        speedup=args.speedup if args.speedup > 0 else math.inf,
        tlog_dir=args.tlog_dir,
        signing_key_file=args.signing_key,
    )
    stats = serve_sitl(
        line_abreast(args.aircraft), config, duration_s=args.duration_s, on_started=announce
    )
    logger.info(
        "served %.1f s simulated in %.1f s (%.1fx)",
        stats.sim_time_s,
        stats.wall_time_s,
        stats.real_time_factor,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())

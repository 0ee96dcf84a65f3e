"""netem-style fault flags of ``formation run`` and ``formation sitl``: one fault on every link.

``--loss-pct 10 --delay-ms 300 --jitter-ms 60`` reads as ``tc qdisc ... netem loss 10%
delay 300ms 60ms``: the fault acts on every aircraft's autopilot link in both directions
(which carries the ADS-B neighbour data too), replacing the mission's ``links.faults``;
``--fault-seed`` replaces ``links.fault_seed``. Values out of range are usage errors.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import math

from guidance.mission import LinkFault, LinksConfig, Mission

PERCENT_FLAGS = {
    "loss_pct": "loss_percent",
    "duplicate_pct": "duplicate_percent",
    "reorder_pct": "reorder_percent",
    "corrupt_pct": "corrupt_percent",
}
"""Flag (argparse dest) -> LinkFault field, in %."""
MS_FLAGS = {"delay_ms": "delay_ms", "jitter_ms": "jitter_ms"}
"""Flag (argparse dest) -> LinkFault field, in ms of simulated time."""


logger = logging.getLogger(__name__)


class FaultFlagError(ValueError):
    """A fault flag is out of range."""


def add_fault_arguments(parser: argparse.ArgumentParser) -> None:
    """Add --loss-pct, --delay-ms, --jitter-ms, --duplicate-pct, --reorder-pct,
    --corrupt-pct and --fault-seed."""
    group = parser.add_argument_group(
        "link faults (netem-style, on every autopilot link, both directions; any of them "
        "replaces the mission's links.faults)"
    )
    group.add_argument("--loss-pct", type=float, default=None, help="independent loss, %%")
    group.add_argument(
        "--delay-ms", type=float, default=None, help="one-way delay, ms of simulated time"
    )
    group.add_argument(
        "--jitter-ms", type=float, default=None, help="uniform jitter on the delay, +- ms"
    )
    group.add_argument("--duplicate-pct", type=float, default=None, help="duplicated, %%")
    group.add_argument(
        "--reorder-pct", type=float, default=None, help="sent at once past the delay, %%"
    )
    group.add_argument("--corrupt-pct", type=float, default=None, help="one bit flipped, %%")
    group.add_argument(
        "--fault-seed",
        type=int,
        default=None,
        help="seed of the fault generator (default: the mission's links.fault_seed, else "
        "drawn from --seed)",
    )


def flag_fault(args: argparse.Namespace) -> LinkFault | None:
    """The fault the flags set (None if none is given); FaultFlagError if out of range."""
    values: dict[str, float] = {}
    for dest, name in (*PERCENT_FLAGS.items(), *MS_FLAGS.items()):
        value = getattr(args, dest, None)
        if value is None:
            continue
        flag = "--" + dest.replace("_", "-")
        if not math.isfinite(value) or value < 0:
            raise FaultFlagError(f"{flag} must be a finite number >= 0, got {value:g}")
        if dest in PERCENT_FLAGS and value > 100:
            raise FaultFlagError(f"{flag} must be a percentage in [0, 100], got {value:g}")
        values[name] = float(value)
    if not values:
        return None
    if values.get("reorder_percent", 0.0) > 0 and values.get("delay_ms", 0.0) == 0:
        logger.warning(
            "--reorder-pct does nothing without --delay-ms (as netem: reorder needs a delay)"
        )
    return LinkFault("autopilot", direction="both", **values)  # type: ignore[arg-type]


def with_fault_flags(mission: Mission, args: argparse.Namespace) -> Mission:
    """``mission`` with the flags' fault and seed in place of its own (unchanged if none)."""
    fault = flag_fault(args)
    seed = getattr(args, "fault_seed", None)
    if fault is None and seed is None:
        return mission
    links = mission.links or LinksConfig()
    if fault is not None:
        links = dataclasses.replace(links, faults=(fault,))
    if seed is not None:
        links = dataclasses.replace(links, fault_seed=seed)
    return dataclasses.replace(mission, links=links)


def fault_argv(args: argparse.Namespace) -> list[str]:
    """The flags as given, to pass on to a child ``formation sitl``."""
    argv = []
    for dest in (*PERCENT_FLAGS, *MS_FLAGS, "fault_seed"):
        value = getattr(args, dest, None)
        if value is not None:
            argv += [
                "--" + dest.replace("_", "-"),
                f"{value:g}" if dest != "fault_seed" else str(value),
            ]
    return argv

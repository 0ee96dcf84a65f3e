"""The robustness table: the J3Cub triangle on the in-memory network under link faults.

Each row flies ``missions/j3cub-triangle.yaml`` (6 JSBSim J3Cub behind their ArduPlane-like
endpoints, one guidance link and node per UAV, ADS-B neighbours, ardupilot profile) on the
in-memory network (:func:`closed_loop.mavlink_memory.memory_network`) for a fixed simulated
time, with one set of ``links.faults`` and a fixed fault seed, so every row is the same on
every machine. The faults act on all six autopilot links in both directions unless the row
says otherwise (the delay is one-way: the round trip is twice it).

Per row: when the formation error first fell below 1 % of the size, when it fell below and
stayed there to the end (converged), the worst formation error after it first fell below,
the time any aircraft spent in failsafe (summed over aircraft), the datagrams the faults
dropped (and corrupted) and the packets found missing in the tlogs (what the sender's tlog
holds and the receiver's does not, less what was still in flight at the end): the two must
agree, so nothing but the injected faults lost a packet.
The metrics are computed from the endpoints' tlogs as ``formation report`` computes them.

Usage: PYTHONPATH=. python benchmarks/bench_faults.py [--duration-s 150] [--rows loss-50 ...]
[--fault-seeds 15 1 2 ...] (one table per seed: how much a row owes to its one seed)
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from closed_loop.mavlink_memory import memory_network  # noqa: E402
from formation_cli.flight_evaluation import evaluate_flight  # noqa: E402
from guidance.gain_cache import designed_gains  # noqa: E402
from guidance.metrics import CONVERGENCE_FRACTION, convergence_time_s  # noqa: E402
from guidance.mission import BurstLoss, LinkFault, LinksConfig, load_mission  # noqa: E402
from mavlink_bridge.logs.flight_log import decode_flight_log  # noqa: E402
from mavlink_bridge.network.memory import Destination, MemoryNetwork  # noqa: E402
from mavlink_bridge.wire.framing import holds_valid_packet  # noqa: E402
from mavlink_bridge.wire.tlog import read_tlog  # noqa: E402

logger = logging.getLogger("bench_faults")
MISSION = REPO / "missions" / "j3cub-triangle.yaml"
CACHE = REPO / ".formation-cache" / "gains"
FAULT_SEED = 15
CUT_S = ((30.0, 40.0),)
"""The 10 s cut windows, s of simulated time (before convergence, so that convergence
shows the recovery)."""


def _delay(ms: float) -> tuple[LinkFault, ...]:
    return (LinkFault("autopilot", delay_ms=ms, jitter_ms=0.2 * ms),) if ms else ()


ROWS: dict[str, tuple[str, tuple[LinkFault, ...]]] = {
    "none": ("no fault", ()),
    "loss-10": ("10 % loss", (LinkFault("autopilot", loss_percent=10.0),)),
    "loss-30": ("30 % loss", (LinkFault("autopilot", loss_percent=30.0),)),
    "loss-50": ("50 % loss", (LinkFault("autopilot", loss_percent=50.0),)),
    "delay-100": ("100 ms +- 20 ms delay", _delay(100.0)),
    "delay-300": ("300 ms +- 60 ms delay", _delay(300.0)),
    "delay-500": ("500 ms +- 100 ms delay", _delay(500.0)),
    "delay-1000": ("1000 ms +- 200 ms delay", _delay(1000.0)),
    "delay-1500": ("1500 ms +- 300 ms delay", _delay(1500.0)),
    "burst": (
        "burst loss (GE p 5 %, r 25 %: 17 % lost in bursts of 4)",
        (LinkFault("autopilot", burst=BurstLoss(5.0, 25.0)),),
    ),
    "cut-adsb": (
        "10 s cut of all ADSB_VEHICLE (30-40 s)",
        (LinkFault("autopilot", direction="down", messages=("ADSB_VEHICLE",), cuts_s=CUT_S),),
    ),
    "cut-link": (
        "10 s cut of UAV 0's autopilot link (30-40 s)",
        (LinkFault("autopilot", agents=(0,), cuts_s=CUT_S),),
    ),
    "corrupt-5": ("5 % corruption", (LinkFault("autopilot", corrupt_percent=5.0),)),
}


@dataclass(frozen=True)
class Row:
    """One line of the table."""

    name: str
    first_below_s: float | None
    """First time the error was below 1 % of the size, s."""
    converged_s: float | None
    """Time from which the error stayed below 1 % to the end, s."""
    worst_after_percent: float | None
    """Worst error after first_below_s, % of the size."""
    late_worst_percent: float
    """Worst error over the last 50 s of the run, % of the size."""
    failsafe_s: float
    dropped: int
    corrupted: int
    missing: int
    error: str | None
    wall_s: float


def _packets(path: Path, source: tuple[int, int] | None, exclude: tuple[int, int] | None) -> int:
    """Packets in a tlog from ``source`` (system, component), or not from ``exclude``."""
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    count = 0
    for record in read_tlog(path):
        message = parser.decode(bytearray(record[1]))
        who = (message.get_srcSystem(), message.get_srcComponent())
        if source is not None:
            count += who == source
        elif exclude is not None:
            count += who != exclude
    return count


def _intact_in_flight(network: MemoryNetwork, destination: Destination, agent: int) -> int:
    """Datagrams (one packet each) still in flight that their receiver will accept: a
    corrupted one is lost already (the faults counted it as corrupted when it was sent)."""
    return sum(map(holds_valid_packet, network.datagrams_in_flight(destination, agent)))


def missing_packets(network: MemoryNetwork, tlogs: Path, agents: int) -> int:
    """Packets in a sender's tlog that the receiver's lacks, less those still in flight
    that will arrive intact."""
    missing = 0
    for i in range(agents):
        autopilot = (i + 1, mavlink.MAV_COMP_ID_AUTOPILOT1)
        endpoint, guide = tlogs / f"sysid{i + 1}.tlog", tlogs / f"guide-agent{i}.tlog"
        down = _packets(endpoint, autopilot, None) - _packets(guide, autopilot, None)
        up = _packets(guide, None, autopilot) - _packets(endpoint, None, autopilot)
        in_flight = _intact_in_flight(network, "link", i) + _intact_in_flight(
            network, "endpoint", i
        )
        missing += down + up - in_flight
    return missing


def fly_row(name: str, duration_s: float, fault_seed: int = FAULT_SEED) -> Row:
    """One row: fly, then score the endpoints' tlogs."""
    _, faults = ROWS[name]
    mission = load_mission(MISSION)
    mission = dataclasses.replace(mission, links=LinksConfig(faults=faults, fault_seed=fault_seed))
    design = designed_gains(mission, CACHE)
    start = time.monotonic()
    with tempfile.TemporaryDirectory() as tmp:
        tlogs = Path(tmp)
        network = memory_network(mission, design, seed=0, tlog_dir=tlogs)
        error = None
        try:
            stats = network.run(duration_s)
        except (RuntimeError, ValueError, OSError) as err:  # the table reports it
            error = f"{type(err).__name__}: {err}"
            stats = network.stats
        dropped = sum(c.dropped for c in stats.channels.values())
        corrupted = sum(c.corrupted for c in stats.channels.values())
        missing = missing_packets(network, tlogs, mission.agent_count)
        endpoint_logs = sorted(tlogs.glob("sysid*.tlog"))
        report = evaluate_flight(decode_flight_log(endpoint_logs), mission)
    series = report.series
    relative = report.fit.relative_error
    converged = convergence_time_s(series.times_s, relative)
    below = np.nonzero(relative < CONVERGENCE_FRACTION)[0]
    first = None if below.size == 0 else float(series.times_s[below[0]])
    worst = None
    if first is not None:
        worst = 100.0 * float(np.max(relative[series.times_s >= first]))
    late = series.times_s >= series.times_s[-1] - 50.0
    late_worst = 100.0 * float(np.max(relative[late]))
    step_s = float(series.times_s[1] - series.times_s[0])
    failsafe_s = float(np.sum(series.failsafe)) * step_s
    return Row(
        name,
        first,
        converged,
        worst,
        late_worst,
        failsafe_s,
        dropped,
        corrupted,
        missing,
        error,
        time.monotonic() - start,
    )


def table(rows: list[Row]) -> str:
    """The rows as a Markdown table."""
    lines = [
        "| fault | first below 1 % | converged (stays below) | worst error after first "
        "| worst in the last 50 s | in failsafe | dropped + corrupted | missing in tlogs "
        "| process error |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        label = ROWS[r.name][0]
        first = "never" if r.first_below_s is None else f"{r.first_below_s:.1f} s"
        converged = "never" if r.converged_s is None else f"{r.converged_s:.1f} s"
        worst = "-" if r.worst_after_percent is None else f"{r.worst_after_percent:.2f} %"
        lines.append(
            f"| {label} | {first} | {converged} | {worst} | {r.late_worst_percent:.2f} % "
            f"| {r.failsafe_s:.1f} s "
            f"| {r.dropped} + {r.corrupted} | {r.missing} | {r.error or 'none'} |"
        )
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration-s", type=float, default=150.0, help="simulated s per row")
    parser.add_argument("--rows", nargs="*", choices=sorted(ROWS), default=list(ROWS))
    parser.add_argument(
        "--fault-seeds",
        nargs="+",
        type=int,
        default=[FAULT_SEED],
        metavar="SEED",
        help=f"one table per seed of the faults (default {FAULT_SEED}, the docs' table)",
    )
    args = parser.parse_args()
    logging.basicConfig(level=logging.ERROR, format="%(levelname)s %(name)s: %(message)s")
    rows = []
    for seed in args.fault_seeds:
        seed_rows = []
        for name in args.rows:
            row = fly_row(name, args.duration_s, seed)
            print(f"{name} (seed {seed}): {row.wall_s:.1f} s wall", file=sys.stderr, flush=True)
            seed_rows.append(row)
        print(
            f"J3Cub triangle in memory, {args.duration_s:g} s simulated per row, fault seed "
            f"{seed}, all six autopilot links in both directions unless named"
        )
        print(table(seed_rows))
        rows += seed_rows
    agree = all(r.missing == r.dropped + r.corrupted for r in rows)
    print(f"dropped + corrupted == missing in tlogs on every row: {agree}")
    return 0 if agree and all(r.error is None for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())

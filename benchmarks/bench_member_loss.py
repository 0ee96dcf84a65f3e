"""Losing a member, in memory: the JSBSim triangle over MAVLink with agent 3 silent for a while.

Two ways of losing agent 3 (links.faults cut windows), with telemetry neighbours:

- uplink: its shared-network uplink is cut, so nobody hears it, but it hears the others
  and keeps flying;
- autopilot: its autopilot link is cut both ways, so its node gets nothing and shares
  nothing, and its aircraft loiters at its GUIDED destination.

Member loss is on (missions/j3cub-triangle-member-loss.yaml) and off (j3cub-triangle) from
the same start. Printed: the formation error of the other five against the formation
without 3, the error of all six against the full formation, and which agent each node flies
without, at fixed simulated times.

Usage: PYTHONPATH=. python benchmarks/bench_member_loss.py [--scenario uplink|autopilot]
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from closed_loop.mavlink_memory import memory_network  # noqa: E402
from closed_loop.mission_fleet import enu_state  # noqa: E402
from guidance.gain_cache import designed_gains  # noqa: E402
from guidance.member_loss import reduced_problem  # noqa: E402
from guidance.metrics import fit_formation  # noqa: E402
from guidance.mission import LinkFault, LinksConfig, load_mission  # noqa: E402

logger = logging.getLogger("bench_member_loss")
LOST = 3
SCENARIOS = {
    "uplink": (
        LinkFault(link="shared", direction="up", agents=(LOST,), cuts_s=((20.0, 140.0),)),
        (20.0, 40.0, 60.0, 80.0, 100.0, 120.0, 139.5, 160.0, 200.0, 260.0),
    ),
    "autopilot": (
        LinkFault(link="autopilot", direction="both", agents=(LOST,), cuts_s=((20.0, 100.0),)),
        (20.0, 40.0, 60.0, 80.0, 99.5, 150.0, 200.0, 300.0, 400.0),
    ),
}


def run(mission_name: str, scenario: str, cache: Path) -> list[tuple[float, float, float, list]]:
    """(t, sub-formation error, full error, flying_without per node) at the scenario's times."""
    fault, times = SCENARIOS[scenario]
    mission = load_mission(REPO / "missions" / f"{mission_name}.yaml")
    mission = dataclasses.replace(mission, links=LinksConfig(faults=(fault,)))
    assert mission.aircraft is not None
    design = designed_gains(mission, cache)
    network = memory_network(mission, design, link_settings={"neighbours": "telemetry"})
    sub, _, kept = reduced_problem(mission.formation, mission.graph, LOST)
    rows = []
    for t in times:
        network.run(t - network.time_s)
        q = enu_state(network.fleet.state(), mission.aircraft.origin).position_m[:, :2]
        sub_error = float(fit_formation(q[list(kept)], sub, True).relative_error[0])
        full_error = float(fit_formation(q, mission.formation, True).relative_error[0])
        without = [link.node.flying_without for link in network.links]
        rows.append((network.time_s, sub_error, full_error, without))
        logger.info("%s %s: t = %.1f s", mission_name, scenario, network.time_s)
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", choices=sorted(SCENARIOS), default="autopilot")
    parser.add_argument("--cache-dir", type=Path, default=REPO / ".formation-cache" / "gains")
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING, format="%(message)s")
    on = run("j3cub-triangle-member-loss", args.scenario, args.cache_dir)
    off = run("j3cub-triangle", args.scenario, args.cache_dir)
    print(f"agent {LOST} lost ({args.scenario}); errors are fractions of the formation's size")
    print(
        "| t (s) | sub error, on | sub error, off | full error, on | full error, off "
        "| on: without |"
    )
    print("|---|---|---|---|---|---|")
    for (t, s_on, f_on, w_on), (_, s_off, f_off, _) in zip(on, off, strict=True):
        print(
            f"| {t:.1f} | {100 * s_on:.2f} % | {100 * s_off:.2f} % | {100 * f_on:.2f} % "
            f"| {100 * f_off:.2f} % | {w_on} |"
        )
    return 0 if np.isfinite([r[1] for r in on]).all() else 1


if __name__ == "__main__":
    raise SystemExit(main())

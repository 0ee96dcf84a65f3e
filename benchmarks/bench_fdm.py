"""Benchmark of the fdm package: aircraft-steps per second and real-time factor.

For 1, 10 and 20 J3Cub aircraft, compares JSBSim stepping alone with the
whole fleet (vectorised autopilot at 30 Hz, states read at each cycle,
commands written).  Run from the repository root::

    python benchmarks/bench_fdm.py [--model J3Cub] [--sim-s 20] [--repeats 3]

Prints a Markdown table.  Single thread: the aircraft are stepped one after
another in this process.  Absolute numbers move by ~20 % between runs on a
shared machine; the best of ``--repeats`` runs is reported.
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import time
from collections.abc import Sequence

from fdm.aircraft import JSBSIM_RATE_HZ, Aircraft, Pose
from fdm.autopilot import AutopilotCommand
from fdm.fleet import Fleet

_log = logging.getLogger("bench_fdm")


def _poses(n: int) -> list[Pose]:
    # a line abreast, 100 m apart, at 400 m MSL
    lat0, lon0 = math.radians(30.0), math.radians(-97.0)
    metre_in_lon_rad = 1.0 / (6_378_137.0 * math.cos(lat0))
    return [Pose(lat0, lon0 + 100.0 * i * metre_in_lon_rad, 400.0, 0.0) for i in range(n)]


def bench_jsbsim_alone(model: str, n: int, sim_s: float) -> float:
    """Wall-clock seconds for ``n`` trimmed aircraft to run ``sim_s`` s with no autopilot."""
    planes = []
    for pose in _poses(n):
        plane = Aircraft(model)
        plane.initialise(pose, 30.0)
        planes.append(plane)
    steps = round(sim_s * JSBSIM_RATE_HZ)
    start = time.perf_counter()
    for plane in planes:
        plane.run(steps)
    return time.perf_counter() - start


def bench_fleet(model: str, n: int, sim_s: float) -> float:
    """Wall-clock seconds for a fleet of ``n`` with the autopilot to fly ``sim_s`` s.

    The fleet is stepped by 0.1 s (a 10 Hz guidance loop) with a turn-rate
    command changed every step and the fleet state read every step, as a
    simulator process would.
    """
    fleet = Fleet.from_poses(model, _poses(n), 30.0)
    step_s = 0.1
    start = time.perf_counter()
    k = 0
    while fleet.time_s < sim_s - 1e-9:
        omega = 0.1 * math.sin(0.05 * k)
        for i in range(n):
            fleet.set_command(i, AutopilotCommand(30.0, 400.0, turn_rate_rad_s=omega))
        fleet.step(step_s)
        fleet.state()
        k += 1
    return time.perf_counter() - start


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--model", default="J3Cub")
    parser.add_argument("--sim-s", type=float, default=20.0, help="simulated seconds per run")
    parser.add_argument("--repeats", type=int, default=3, help="runs per case (best reported)")
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 10, 20])
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)

    rows = []
    for n in args.sizes:
        alone = min(bench_jsbsim_alone(args.model, n, args.sim_s) for _ in range(args.repeats))
        fleet = min(bench_fleet(args.model, n, args.sim_s) for _ in range(args.repeats))
        steps = n * args.sim_s * JSBSIM_RATE_HZ
        rows.append((n, steps / alone, args.sim_s / alone, steps / fleet, args.sim_s / fleet))

    out = sys.stdout
    out.write(
        f"{args.model}, JSBSim at {JSBSIM_RATE_HZ:g} Hz, autopilot at 30 Hz, "
        f"{args.sim_s:g} s simulated, best of {args.repeats}\n\n"
    )
    out.write(
        "| aircraft | JSBSim alone: aircraft-steps/s | JSBSim alone: x real time "
        "| with autopilot: aircraft-steps/s | with autopilot: x real time |\n"
    )
    out.write("| ---: | ---: | ---: | ---: | ---: |\n")
    for n, a_sps, a_rt, f_sps, f_rt in rows:
        out.write(f"| {n} | {a_sps:,.0f} | {a_rt:,.0f} | {f_sps:,.0f} | {f_rt:,.0f} |\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

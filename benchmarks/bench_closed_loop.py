"""Real-time factor of `formation run` for n aircraft: in memory, lockstep over UDP, free.

For each formation size n (a jittered grid of J3Cub 100 m apart, 4-neighbour plus one
diagonal edge per cell, the J3Cub triangle's gains and speeds, ADS-B neighbours), one
table row with, all measured in the same run:

- bound: the JSBSim fleet with its low-level autopilot alone (``fdm.Fleet.step`` at
  ``formation sitl``'s step), holding its start commands: what no MAVLink loop can beat;
- memory: ``formation run --network memory`` (endpoints, links and nodes in one process);
- lockstep: ``formation run`` over UDP, lockstep (n + 1 processes), for the sizes in
  --udp-counts;
- free: ``formation run --clock realtime --speedup 10`` over UDP (today's free-running loop,
  paced at 10x), for the sizes in --udp-counts.

Each figure is simulated seconds per wall second over --sim-seconds (flown after start-up,
without stopping at convergence); memory and lockstep also as a share of the bound. For
every mode the wall time is the flight's, from the run's own clock (``RunOutcome``): the
bound does not count building the JSBSim fleet either. The in-memory run's set-up (building
the fleet, endpoints, nodes and tlogs) is shown apart, in the ``setup`` column. On a shared
machine wall time follows the load; ``cpu % bound`` is the in-memory share of the bound by
this process's CPU time instead (set-up included, so it errs low), which the load moves
much less.

A second table splits the in-memory flight's CPU time (the same flight, with timers around
two methods, two clock reads per call): ``fdm.Fleet.step`` (the JSBSim fleet, what the
bound measures), ``GuidanceNode.decide`` (the guidance law on what the node heard) and the
rest (the MAVLink endpoints, links, codec, virtual network and tlogs, and the set-up).
``cap % bound`` is the share of the bound the in-memory run would reach if the nodes'
decisions cost nothing: the simulated time over fleet + rest, as a share of the bound by
CPU time. ``fleet / bound`` is the fleet's CPU time inside the loop over the bound's for
the same simulated time (the same JSBSim work; both columns move with the bound's own
spread between runs, where the three shares do not).

``--adsb-radius-m`` (default: the endpoint's default) limits the traffic each aircraft
reports, as ArduPilot's ADSB_LIST_RADIUS does; ``--adsb-rate-hz`` (default: the endpoint's,
ArduPilot's 1 Hz) sets how often each target is reported; the title line says which.

Usage: PYTHONPATH=. python benchmarks/bench_closed_loop.py [--sim-seconds 20]
       [--counts 6 20 50 100] [--udp-counts 6] [--adsb-radius-m R] [--adsb-rate-hz F]
"""

from __future__ import annotations

import argparse
import logging
import math
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from closed_loop.mission_fleet import build_fleet
from fdm import AutopilotCommand, Fleet
from formation_cli.run_orchestration import RunSettings, fly, fly_in_memory
from guidance.formation import jittered_grid
from guidance.gain_cache import designed_gains
from guidance.mission import Mission, load_mission
from guidance.node import GuidanceNode
from mavlink_bridge.autopilot.adsb import AdsbConfig
from mavlink_bridge.autopilot.fleet_vehicle import FLEET_STEP_S

REPO = Path(__file__).resolve().parents[1]
PARTS = {"fleet": (Fleet, "step"), "node": (GuidanceNode, "decide")}
"""The methods timed inside the in-memory flight; the rest of its CPU time is the MAVLink
plumbing and the set-up."""
TEMPLATE = REPO / "missions" / "j3cub-triangle.yaml"
SPACING_M = 100.0


def grid_mission(n: int, directory: Path, rng: np.random.Generator, radius_m: float | None) -> Path:
    """A mission of n J3Cub on a jittered grid, written to ``directory``; returns its path."""
    data: dict[str, Any] = yaml.safe_load(TEMPLATE.read_text(encoding="utf-8"))
    formation, graph = jittered_grid(n, rng, SPACING_M, jitter_m=5.0)
    positions = formation.positions_m
    edges = [list(e) for e in graph.edges]
    starts = positions * 1.3 + rng.normal(scale=20.0, size=positions.shape)
    headings = 90.0 + rng.uniform(-30.0, 30.0, size=n)
    data["name"] = f"bench-grid-{n}"
    data["description"] = f"{n} J3Cub on a jittered grid (benchmarks/bench_closed_loop.py)"
    data["formation"] = {"positions_m": positions.round(3).tolist()}
    data["graph"] = {"edges": edges}
    data["initial"] = {
        "poses": [
            [float(x), float(y), float(h)] for (x, y), h in zip(starts, headings, strict=True)
        ]
    }
    if radius_m is not None:
        data["links"] = {"adsb_radius_m": radius_m}
    path = directory / f"bench-grid-{n}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return path


def bound_factor(mission: Mission, sim_s: float) -> tuple[float, float]:
    """Simulated s per wall s, and per CPU s of this process, of the JSBSim fleet with its
    autopilot alone."""
    fleet = build_fleet(mission, rng=np.random.default_rng(0))
    assert mission.aircraft is not None
    hold = AutopilotCommand(
        airspeed_m_s=mission.law.speed_m_s,
        altitude_msl_m=mission.aircraft.altitude_msl_m,
        turn_rate_ned_rad_s=0.0,
    )
    for i in range(mission.agent_count):
        fleet.set_command(i, hold)
    steps = round(sim_s / FLEET_STEP_S)
    start = time.perf_counter()
    cpu_start = time.process_time()
    for _ in range(steps):
        fleet.step(FLEET_STEP_S)
    cpu_s = time.process_time() - cpu_start
    return steps * FLEET_STEP_S / (time.perf_counter() - start), steps * FLEET_STEP_S / cpu_s


def run_factor(
    mission_path: Path,
    mission: Mission,
    sim_s: float,
    network: str,
    clock: str,
    out: Path,
    adsb_rate_hz: float | None,
    cache: Path | None = None,
) -> tuple[float, float, float]:
    """Simulated s per wall s of one `formation run` flight of ``sim_s`` (no early stop),
    the wall time spent before the flight started, s, and simulated s per CPU s of this
    process, set-up included (the last two in memory only; NaN over UDP)."""
    cache = out / "gains" if cache is None else cache
    design = designed_gains(mission, cache)
    settings = RunSettings(
        mission_path=mission_path,
        profile="ardupilot",
        neighbours="adsb",
        speedup=10.0,
        margin_s=20.0,
        duration_s=sim_s,
        adsb_rate_hz=adsb_rate_hz,
        cache_dir=cache,
        wall_timeout_s=1200.0,
        stop_at_convergence=False,
        clock=clock,
        network=network,
    )
    run_dir = out / f"{network}-{clock}-{mission.agent_count}"
    run_dir.mkdir(parents=True)
    if network == "memory":
        start = time.perf_counter()
        cpu_start = time.process_time()
        outcome = fly_in_memory(settings, mission, design, run_dir)
        cpu_s = time.process_time() - cpu_start
        setup_s = time.perf_counter() - start - outcome.wall_time_s
        factor = outcome.sim_time_s / max(outcome.wall_time_s, 1e-9)
        return factor, setup_s, outcome.sim_time_s / cpu_s
    outcome = fly(settings, mission, run_dir)
    return outcome.sim_time_s / max(outcome.wall_time_s, 1e-9), math.nan, math.nan


@contextmanager
def cpu_timers(targets: dict[str, tuple[type, str]]) -> Iterator[dict[str, float]]:
    """While open, the CPU time of this process spent inside each named method
    ``(owner, attribute)``, in the dict it yields; the methods are put back on exit."""
    seconds = dict.fromkeys(targets, 0.0)
    originals = {name: getattr(owner, attribute) for name, (owner, attribute) in targets.items()}

    def timed(name: str, method: Callable[..., Any]) -> Callable[..., Any]:
        def call(*args: Any, **kwargs: Any) -> Any:
            start = time.process_time()
            try:
                return method(*args, **kwargs)
            finally:
                seconds[name] += time.process_time() - start

        return call

    for name, (owner, attribute) in targets.items():
        setattr(owner, attribute, timed(name, originals[name]))
    try:
        yield seconds
    finally:
        for name, (owner, attribute) in targets.items():
            setattr(owner, attribute, originals[name])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sim-seconds", type=float, default=20.0)
    parser.add_argument("--counts", type=int, nargs="+", default=[6, 20, 50, 100])
    parser.add_argument("--udp-counts", type=int, nargs="*", default=[6])
    parser.add_argument("--adsb-radius-m", type=float, default=None)
    parser.add_argument("--adsb-rate-hz", type=float, default=None)
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    rng = np.random.default_rng(1)
    radius = "default" if args.adsb_radius_m is None else f"{args.adsb_radius_m:g} m"
    rate = AdsbConfig().rate_hz if args.adsb_rate_hz is None else args.adsb_rate_hz
    print(
        f"formation run real-time factor, {args.sim_seconds:g} s simulated, ADS-B radius "
        f"{radius}, {rate:g} Hz per target"
    )
    print(
        f"{'n':>4} {'bound':>8} {'memory':>8} {'% bound':>8} {'lockstep':>9} {'% bound':>8} "
        f"{'free':>6} {'setup':>6} {'cpu % bound':>11}"
    )
    breakdowns: list[tuple[int, float, dict[str, float]]] = []
    with tempfile.TemporaryDirectory() as tmp:
        directory = Path(tmp)
        for n in args.counts:
            path = grid_mission(n, directory, rng, args.adsb_radius_m)
            mission = load_mission(path)
            bound, bound_cpu = bound_factor(mission, args.sim_seconds)
            with cpu_timers(PARTS) as seconds:
                memory, setup_s, memory_cpu = run_factor(
                    path,
                    mission,
                    args.sim_seconds,
                    "memory",
                    "lockstep",
                    directory,
                    args.adsb_rate_hz,
                )
            rest_s = args.sim_seconds / memory_cpu - sum(seconds.values())
            breakdowns.append((n, bound_cpu, {**seconds, "rest": rest_s}))
            lockstep = free = math.nan
            if n in args.udp_counts:
                lockstep, _, _ = run_factor(
                    path, mission, args.sim_seconds, "udp", "lockstep", directory, args.adsb_rate_hz
                )
                free, _, _ = run_factor(
                    path, mission, args.sim_seconds, "udp", "realtime", directory, args.adsb_rate_hz
                )
            print(
                f"{n:>4} {bound:>7.1f}x {memory:>7.1f}x {100 * memory / bound:>7.0f}% "
                f"{lockstep:>8.1f}x {100 * lockstep / bound:>7.0f}% {free:>5.1f}x "
                f"{setup_s:>5.2f}s {100 * memory_cpu / bound_cpu:>10.0f}%",
                flush=True,
            )
    print("in-memory CPU time by part")
    print(
        f"{'n':>4} {'fleet':>7} {'node':>7} {'rest':>7} {'fleet / bound':>13} {'cap % bound':>11}"
    )
    for n, bound_cpu, parts in breakdowns:
        total = sum(parts.values())
        cap = args.sim_seconds / (parts["fleet"] + parts["rest"]) / bound_cpu
        fleet_over_bound = parts["fleet"] / (args.sim_seconds / bound_cpu)
        print(
            f"{n:>4} {100 * parts['fleet'] / total:>6.0f}% {100 * parts['node'] / total:>6.0f}% "
            f"{100 * parts['rest'] / total:>6.0f}% {fleet_over_bound:>12.2f}x {100 * cap:>10.0f}%"
        )


if __name__ == "__main__":
    main()

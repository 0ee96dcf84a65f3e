"""The safety filter (guidance.safety): its cost per decision, and separation with and without.

1. cost: GuidanceNode.decide() on one UAV of the triangle with the filter off (baseline) and on,
   in the same run, hearing k other aircraft (its neighbours plus ADS-B traffic).
2. separation: random feasible starts per formation flown on the batched unicycle
   (simulate_batch), filter off and on from the same starts: the minimum separation over each
   flight (sampled every RK4 step), the fraction of flights below the safety distance, and the
   convergence time (1 % formation error, guidance.metrics): its median over every flight
   (a flight that does not converge counts as slower than all) and the median of each
   flight's ratio on / off.
3. ``--jsbsim N``: N starts of each formation flown on JSBSim over MAVLink (the in-memory
   network: endpoints, links and nodes, the filter in the node with the aircraft's entry
   rates), off and on; drawn feasible for the lead states' barrier too (below).

A start is feasible when every ordered pair meets every measured filter's barrier at t = 0
(guidance.safety.barrier_constraints; for the turning circles: the two right-turn circles
of radius v_min / omega_max are D apart, headings considered; for the course barrier: the
two aircraft's turns onto the mission's course keep D + 1 m); positions are uniform in a
square of side ``--spread`` times the formation's size, headings uniform, drawn one aircraft
at a time (an aircraft that meets a barrier with one already placed is drawn again). The
JSBSim starts also meet the barrier of the lead states (guidance.safety.backup_lead) of
aircraft wings level at the mission's speed.

A free-scale formation settles at a size that its start sets, and one that settles with two
aircraft closer than D leaves the filter no command that both keeps D and converges. The
``room`` columns count only the starts whose flight without the filter ends with every pair
at least D + COURSE_MARGIN_M apart: the flights below D among them, and their median ratio.

Usage: PYTHONPATH=. python benchmarks/bench_safety.py [--flights 1000] [--chunk 100]
           [--barriers turning_circle course lookahead] [--jsbsim 10] [--jsbsim-filters 30:8 60:2]
           [--duration-s 1200]
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import math
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from closed_loop.mavlink_memory import memory_network  # noqa: E402
from closed_loop.mission_fleet import enu_state  # noqa: E402
from guidance.gain_cache import designed_gains  # noqa: E402
from guidance.metrics import closest_approach, convergence_time_s, fit_formation  # noqa: E402
from guidance.mission import InitialPoses, Mission, formation_law, load_mission  # noqa: E402
from guidance.node import GuidanceNode, NeighbourReport, NodeConfig, OwnState  # noqa: E402
from guidance.safety import (  # noqa: E402
    COURSE_MARGIN_M,
    EntryRates,
    SafetyConfig,
    barrier_constraints,
    lead_geometry,
)
from guidance.simulator import simulate_batch  # noqa: E402
from mavlink_bridge.companion.mission_config import safety_entry_rates  # noqa: E402

logger = logging.getLogger("bench_safety")
CACHE = REPO / ".formation-cache" / "gains"
SAFETY = SafetyConfig(distance_m=30.0, gamma_per_s=8.0)
LOOKAHEAD = SafetyConfig(distance_m=30.0, gamma_per_s=0.3, barrier="lookahead", lookahead_m=15.0)
SAMPLE_S = 0.1
"""Sampling period of the JSBSim flights' positions, s."""
MAX_DRAWS = 10_000
"""Draws of one aircraft before the start is begun again."""
ENTRY_STEP_S = 0.1
"""Step of the entry paths that JSBSim starts are checked along (_entry_path)."""


def measure_cost(
    mission: Mission, traffic: int, safety_on: SafetyConfig, decisions: int = 2000
) -> dict[str, float]:
    """p50 and p99 of decide(), us, filter off and on, with ``traffic`` other aircraft heard."""
    law = formation_law(mission, designed_gains(mission, CACHE))
    gains = law.agent_gains(0)
    rng = np.random.default_rng(0)
    lat0, lon0, metre = math.radians(-35.36), math.radians(149.16), 1.0 / 6_371_000.0
    out: dict[str, float] = {}
    # Random traffic breaks the barrier at most decisions (main() keeps the node's log of each
    # quiet): the infeasible path, the grid search, is the one timed at p99.
    # On: as the node flies the aircraft, the lead states' barrier too (twice the rows).
    entry = safety_entry_rates(dataclasses.replace(mission, safety=safety_on))
    for label, safety in (("off", None), ("on", safety_on)):
        config = NodeConfig(
            0,
            gains,
            mission.law,
            mission.plan,
            safety=safety,
            safety_entry=None if safety is None else entry,
        )
        node = GuidanceNode(config)
        durations = []
        for k in range(decisions):
            t = 10.0 + 0.1 * k
            node.observe_own(OwnState(t, lat0, lon0, 400.0, 0.0, 30.0, math.pi / 2))
            others = list(gains.neighbours) + [100 + j for j in range(traffic)]
            for j in others[: max(traffic, len(gains.neighbours))]:
                east, north = rng.uniform(-300.0, 300.0, 2)
                node.observe_neighbour(
                    NeighbourReport(
                        j,
                        t,
                        lat0 + north * metre,
                        lon0 + east * metre / math.cos(lat0),
                        400.0,
                        *rng.uniform(-30.0, 30.0, 2),
                    )
                )
            t0 = time.perf_counter()
            node.decide(t)
            durations.append(time.perf_counter() - t0)
        a = np.array(durations) * 1e6
        out[f"{label}_p50_us"] = float(np.percentile(a, 50))
        out[f"{label}_p99_us"] = float(np.percentile(a, 99))
    return out


def _meets(
    pose: np.ndarray,
    others: np.ndarray,
    configs: list[SafetyConfig],
    mission: Mission,
    entry: EntryRates | None,
) -> bool:
    """True when ``pose`` [x, y, yaw] and every pose of ``others`` (k, 3) meet each barrier,
    both ways (with ``entry``, the turning circles of the lead states too: wings level at c)."""
    if others.shape[0] == 0:
        return True
    for first, second in ((pose[None, :], others), (others, pose[None, :])):
        cos, sin = np.cos(first[:, 2]), np.sin(first[:, 2])
        d = second[:, :2] - first[:, :2]
        rel = np.column_stack([cos * d[:, 0] + sin * d[:, 1], -sin * d[:, 0] + cos * d[:, 1]])
        dyaw = second[:, 2] - first[:, 2]
        velocity = np.column_stack([np.cos(dyaw), np.sin(dyaw)]) * mission.law.speed_m_s
        for config in configs:
            if config.barrier == "course":
                # One pair per row, each seen against the course in the frame of ``first``.
                course = np.broadcast_to(_course_rad(mission) - first[:, 2], rel.shape[:1])
                pairs = barrier_constraints(
                    rel[:, None], velocity[:, None], config, mission.law.limits, course
                )
                if np.min(pairs[2]) < 0:
                    return False
                continue
            geometries = [(rel, velocity)]
            if entry is not None and config.barrier == "turning_circle":
                zero = np.zeros(rel.shape[0])
                speed = mission.law.speed_m_s
                limits = mission.law.limits
                geometries.append(lead_geometry(rel, velocity, speed, 0.0, zero, limits, entry))
            for r, v in geometries:
                if np.min(barrier_constraints(r, v, config, mission.law.limits)[2]) < 0:
                    return False
    if entry is not None:
        # Neither barrier bounds the entry itself: its paths must keep D too.
        own, their = _entry_path(pose[None, :], mission, entry), _entry_path(others, mission, entry)
        gap = np.min(np.abs(their - own), axis=-1)
        if np.min(gap) < min(config.distance_m for config in configs):
            return False
    return True


def _course_rad(mission: Mission) -> float:
    """The ENU angle of the mission's p at the start (its first leg on a route)."""
    east, north = mission.plan.leg_directions()[0]
    return float(np.arctan2(north, east))


def _entry_path(poses: np.ndarray, mission: Mission, entry: EntryRates) -> np.ndarray:
    """(k, steps) complex positions of aircraft at poses (k, 3), wings level at the
    mission's speed, entering the backup turn at ``entry``'s rates until they are in it."""
    limits, speed = mission.law.limits, mission.law.speed_m_s
    span = max(
        (speed - limits.v_min_m_s) / entry.acceleration_m_s2,
        limits.omega_max_rad_s / entry.turn_acceleration_rad_s2,
    )
    t = np.arange(0.0, span + ENTRY_STEP_S, ENTRY_STEP_S)
    v = np.maximum(speed - entry.acceleration_m_s2 * t, limits.v_min_m_s)
    omega = -np.minimum(entry.turn_acceleration_rad_s2 * t, limits.omega_max_rad_s)
    heading = poses[:, 2:3] + np.cumsum(omega * ENTRY_STEP_S)[None, :]
    start = poses[:, 0:1] + 1j * poses[:, 1:2]
    return start + np.cumsum(v[None, :] * np.exp(1j * heading) * ENTRY_STEP_S, axis=-1)


def feasible_starts(
    mission: Mission,
    flights: int,
    spread: float,
    rng: np.random.Generator,
    configs: list[SafetyConfig],
    entry: EntryRates | None = None,
) -> np.ndarray:
    """(flights, n, 3) random starts meeting every barrier at t = 0 (module docstring), of
    lead states with ``entry`` (the aircraft's rates of entry into the backup turn)."""
    n = mission.agent_count
    side = spread * float(np.ptp(mission.formation.positions_m, axis=0).max())
    starts = np.empty((flights, n, 3))
    for f in range(flights):
        placed = np.empty((0, 3))
        while placed.shape[0] < n:
            for _ in range(MAX_DRAWS):
                pose = np.r_[rng.uniform(-0.5 * side, 0.5 * side, 2), rng.uniform(-np.pi, np.pi)]
                if _meets(pose, placed, configs, mission, entry):
                    placed = np.vstack([placed, pose])
                    break
            else:
                placed = np.empty((0, 3))
        starts[f] = placed
    return starts


def fly(
    mission: Mission, starts: np.ndarray, safety: SafetyConfig | None, chunk: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Minimum separation (B,) m, convergence time (B,) s (NaN: none), the closest pair at
    the end of each flight (B,) m, and wall time."""
    law = formation_law(mission, designed_gains(mission, CACHE))
    separation, converged, settled = [], [], []
    t0 = time.perf_counter()
    for first in range(0, starts.shape[0], chunk):
        batch = simulate_batch(
            law,
            mission.plan,
            starts[first : first + chunk],
            mission.duration_s,
            mission.step_s,
            safety=safety,
        )
        q = batch.poses[..., :2]
        for f in range(q.shape[0]):
            separation.append(_separation_m(q[f]))
            settled.append(_separation_m(q[f, -1:]))
            fit = fit_formation(q[f], mission.formation, mission.scale_term is None)
            t = convergence_time_s(batch.times_s, fit.relative_error)
            converged.append(math.nan if t is None else t)
        logger.info("%s: %d/%d flights", mission.name, first + q.shape[0], starts.shape[0])
    return np.array(separation), np.array(converged), np.array(settled), time.perf_counter() - t0


def fly_jsbsim(
    mission: Mission, starts: np.ndarray, safety: SafetyConfig | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """As :func:`fly`, on JSBSim over MAVLink in memory (positions sampled every 0.1 s)."""
    design = designed_gains(mission, CACHE)
    assert mission.aircraft is not None
    origin = mission.aircraft.origin
    separation, converged, settled = [], [], []
    t0 = time.perf_counter()
    for f, start in enumerate(starts):
        flown = dataclasses.replace(mission, initial=InitialPoses(start, None), safety=safety)
        network = memory_network(flown, design)
        times, positions = [], []
        while network.time_s < mission.duration_s - 1e-9:
            network.run(SAMPLE_S)
            times.append(network.time_s)
            positions.append(enu_state(network.fleet.state(), origin).position_m[:, :2])
        network.close()
        q = np.array(positions)
        separation.append(_separation_m(q))
        settled.append(_separation_m(q[-1:]))
        fit = fit_formation(q, mission.formation, mission.scale_term is None)
        t = convergence_time_s(np.array(times), fit.relative_error)
        converged.append(math.nan if t is None else t)
        logger.info("%s JSBSim: %d/%d flights", mission.name, f + 1, starts.shape[0])
    return np.array(separation), np.array(converged), np.array(settled), time.perf_counter() - t0


def _separation_m(positions_m: np.ndarray) -> float:
    """The least distance between two aircraft over a flight's positions (T, n, 2), m."""
    closest = closest_approach(positions_m)
    assert closest is not None  # every formation here has several aircraft
    return closest.distance_m


def _row(
    name: str,
    label: str,
    sep: np.ndarray,
    conv: np.ndarray,
    off: np.ndarray,
    wall: float,
    room: np.ndarray,
) -> str:
    """One table row; ``off`` the convergence times of the same starts without the filter,
    ``room`` which starts settle without it with every pair at least D + COURSE_MARGIN_M
    apart (the last two columns count those alone)."""
    slow = np.where(np.isfinite(conv), conv, np.inf)
    ratio = np.where(np.isfinite(off), slow / off, np.nan)
    below = sep < SAFETY.distance_m
    roomy = (
        f"{np.sum(below & room)} of {np.sum(room)} | "
        f"{np.nanmedian(ratio[room]) if np.any(room) else math.nan:.3f}"
    )
    return (
        f"| {name} | {len(sep)} | {label} | {np.min(sep):.1f} / {np.percentile(sep, 1):.1f} / "
        f"{np.median(sep):.1f} | {100 * np.mean(below):.1f} % | "
        f"{100 * np.mean(np.isfinite(conv)):.1f} % | {np.median(slow):.1f} | "
        f"{np.nanmedian(ratio):.3f} | {roomy} | {wall:.0f} |"
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--flights", type=int, default=1000, help="random starts per formation")
    parser.add_argument("--chunk", type=int, default=100, help="flights per batch")
    parser.add_argument("--spread", type=float, default=3.0, help="start square / formation")
    parser.add_argument(
        "--missions", nargs="+", default=["j3cub-triangle", "j3cub-grid", "j3cub-grid-20"]
    )
    parser.add_argument(
        "--barriers",
        nargs="+",
        choices=["turning_circle", "course", "lookahead"],
        default=["turning_circle"],
    )
    parser.add_argument("--jsbsim", type=int, default=0, help="starts flown on JSBSim too")
    parser.add_argument(
        "--jsbsim-filters",
        nargs="+",
        metavar="D:GAMMA",
        help="turning-circle filters flown on the JSBSim starts (default: the first barrier's)",
    )
    parser.add_argument("--skip-cost", action="store_true")
    parser.add_argument("--distance-m", type=float, default=SAFETY.distance_m)
    parser.add_argument("--gamma-per-s", type=float, default=SAFETY.gamma_per_s)
    parser.add_argument(
        "--duration-s",
        type=float,
        help="flight length, s (default the mission's): longer, for flights the filter slows "
        "past the mission's end",
    )
    args = parser.parse_args()
    if args.duration_s is not None and not args.duration_s > 0:
        parser.error(f"--duration-s: must be positive, got {args.duration_s}")
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    for library in ("guidance", "closed_loop", "mavlink_bridge", "fdm"):
        # Their per-flight lines (gains, links, modes) would drown the table; progress is ours.
        logging.getLogger(library).setLevel(logging.WARNING)
    configs = {
        "turning_circle": SafetyConfig(args.distance_m, args.gamma_per_s),
        "course": SafetyConfig(args.distance_m, args.gamma_per_s, "course"),
        "lookahead": dataclasses.replace(LOOKAHEAD, distance_m=args.distance_m),
    }
    chosen = [configs[b] for b in args.barriers]
    jsbsim_filters = list(zip(args.barriers, chosen, strict=True))
    if args.jsbsim_filters:
        # The starts stay those drawn for the chosen barriers: only the flown filter changes.
        jsbsim_filters = []
        for text in args.jsbsim_filters:
            try:
                distance, gamma = (float(x) for x in text.split(":"))
            except ValueError:
                parser.error(f"--jsbsim-filters: expected D:GAMMA, got {text!r}")
            jsbsim_filters.append(
                (f"D {distance:g} gamma {gamma:g}", SafetyConfig(distance, gamma))
            )
    for config in chosen:
        print(f"safety: {config}")
    if not args.skip_cost:
        triangle = load_mission(REPO / "missions" / "j3cub-triangle.yaml")
        # Random traffic makes the node warn "infeasible" at most decisions: timed, not read.
        logging.getLogger("guidance.node").setLevel(logging.ERROR)
        for traffic in (2, 5, 19):
            c = measure_cost(triangle, traffic, chosen[0])
            print(
                f"decide() hearing {traffic:2d}: off p50 {c['off_p50_us']:6.0f} us "
                f"p99 {c['off_p99_us']:6.0f} us | on p50 {c['on_p50_us']:6.0f} us "
                f"p99 {c['on_p99_us']:6.0f} us"
            )
        logging.getLogger("guidance.node").setLevel(logging.NOTSET)
    print(
        "| formation | flights | filter | min sep min / p1 / p50 (m) | < D | converged | "
        "median conv. (s) | median ratio on/off | < D, room | ratio, room | wall (s) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name in args.missions:
        mission = load_mission(REPO / "missions" / f"{name}.yaml")
        if args.duration_s is not None:
            mission = dataclasses.replace(mission, duration_s=args.duration_s)
        starts = feasible_starts(
            mission, args.flights, args.spread, np.random.default_rng(12), chosen
        )
        sep, off, settled, wall = fly(mission, starts, None, args.chunk)
        room = settled >= args.distance_m + COURSE_MARGIN_M
        print(_row(name, "off", sep, off, off, wall, room), flush=True)
        for label, config in zip(args.barriers, chosen, strict=True):
            sep, conv, _, wall = fly(mission, starts, config, args.chunk)
            print(_row(name, label, sep, conv, off, wall, room), flush=True)
        if args.jsbsim > 0:
            # Starts feasible for the aircraft's backup as it can enter it (lead states).
            entry = safety_entry_rates(dataclasses.replace(mission, safety=chosen[0]))
            starts = feasible_starts(
                mission, args.jsbsim, args.spread, np.random.default_rng(12), chosen, entry
            )
            sep, off, settled, wall = fly_jsbsim(mission, starts, None)
            room = settled >= args.distance_m + COURSE_MARGIN_M
            print(_row(name, "JSBSim off", sep, off, off, wall, room), flush=True)
            for label, config in jsbsim_filters:
                sep, conv, _, wall = fly_jsbsim(mission, starts, config)
                print(_row(name, f"JSBSim {label}", sep, conv, off, wall, room), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

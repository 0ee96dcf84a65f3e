"""The safety filter (guidance.safety): its cost per decision, and separation with and without.

1. cost: GuidanceNode.decide() on one UAV of the triangle with the filter off (baseline) and on,
   in the same run, hearing k other aircraft (its neighbours plus ADS-B traffic).
2. separation: random feasible starts per formation flown on the batched unicycle
   (simulate_batch), filter off and on from the same starts: the minimum separation over each
   flight (sampled every RK4 step), the fraction of flights below the safety distance, and the
   median convergence time (1 % formation error, guidance.metrics).

A start is feasible when every ordered pair satisfies the filter's barrier at t = 0,
|q_j - (q_i + l h_i)| >= D + l, which implies a separation of at least D; positions are uniform
in a square of side ``--spread`` times the formation's size, headings uniform.

Usage: PYTHONPATH=. python benchmarks/bench_safety.py [--flights 1000] [--chunk 100]
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from guidance.gain_cache import designed_gains  # noqa: E402
from guidance.metrics import convergence_time_s, fit_formation  # noqa: E402
from guidance.mission import Mission, formation_law, load_mission  # noqa: E402
from guidance.node import GuidanceNode, NeighbourReport, NodeConfig, OwnState  # noqa: E402
from guidance.safety import SafetyConfig  # noqa: E402
from guidance.simulator import simulate_batch  # noqa: E402

logger = logging.getLogger("bench_safety")
CACHE = REPO / ".formation-cache" / "gains"
SAFETY = SafetyConfig(distance_m=30.0, lookahead_m=15.0, gamma_per_s=0.3)


def measure_cost(mission: Mission, traffic: int, decisions: int = 2000) -> dict[str, float]:
    """p50 and p99 of decide(), us, filter off and on, with ``traffic`` other aircraft heard."""
    law = formation_law(mission, designed_gains(mission, CACHE))
    gains = law.agent_gains(0)
    rng = np.random.default_rng(0)
    lat0, lon0, metre = math.radians(-35.36), math.radians(149.16), 1.0 / 6_371_000.0
    out: dict[str, float] = {}
    for label, safety in (("off", None), ("on", SAFETY)):
        node = GuidanceNode(NodeConfig(0, gains, mission.law, mission.plan, safety=safety))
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


def feasible_starts(
    mission: Mission,
    flights: int,
    spread: float,
    rng: np.random.Generator,
    safety: SafetyConfig = SAFETY,
) -> np.ndarray:
    """(flights, n, 3) random starts meeting every barrier at t = 0 (rejection sampling)."""
    n = mission.agent_count
    side = spread * float(np.ptp(mission.formation.positions_m, axis=0).max())
    starts = np.empty((flights, n, 3))
    for f in range(flights):
        while True:
            q = rng.uniform(-0.5 * side, 0.5 * side, (n, 2))
            yaw = rng.uniform(-np.pi, np.pi, n)
            ahead = q + safety.lookahead_m * np.column_stack([np.cos(yaw), np.sin(yaw)])
            gap = np.linalg.norm(q[None, :, :] - ahead[:, None, :], axis=-1) + np.eye(n) * 1e9
            if np.min(gap) >= safety.barrier_radius_m:
                starts[f] = np.column_stack([q, yaw])
                break
    return starts


def fly(
    mission: Mission, starts: np.ndarray, safety: SafetyConfig | None, chunk: int
) -> tuple[np.ndarray, np.ndarray, float]:
    """Minimum separation (B,) m and convergence time (B,) s (NaN: none), and wall time."""
    law = formation_law(mission, designed_gains(mission, CACHE))
    n = mission.agent_count
    separation, converged = [], []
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
            gaps = np.linalg.norm(q[f, :, :, None] - q[f, :, None], axis=-1)
            gaps[:, np.arange(n), np.arange(n)] = np.inf
            separation.append(float(gaps.min()))
            fit = fit_formation(q[f], mission.formation, mission.scale_term is None)
            t = convergence_time_s(batch.times_s, fit.relative_error)
            converged.append(math.nan if t is None else t)
        logger.info("%s: %d/%d flights", mission.name, first + q.shape[0], starts.shape[0])
    return np.array(separation), np.array(converged), time.perf_counter() - t0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--flights", type=int, default=1000, help="random starts per formation")
    parser.add_argument("--chunk", type=int, default=100, help="flights per batch")
    parser.add_argument("--spread", type=float, default=3.0, help="start square / formation")
    parser.add_argument("--missions", nargs="+", default=["j3cub-triangle", "j3cub-grid"])
    parser.add_argument("--skip-cost", action="store_true")
    parser.add_argument("--distance-m", type=float, default=SAFETY.distance_m)
    parser.add_argument("--lookahead-m", type=float, default=SAFETY.lookahead_m)
    parser.add_argument("--gamma-per-s", type=float, default=SAFETY.gamma_per_s)
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    safety_on = SafetyConfig(
        distance_m=args.distance_m, lookahead_m=args.lookahead_m, gamma_per_s=args.gamma_per_s
    )
    print(f"safety: {safety_on}")
    if not args.skip_cost:
        triangle = load_mission(REPO / "missions" / "j3cub-triangle.yaml")
        for traffic in (2, 5, 19):
            c = measure_cost(triangle, traffic)
            print(
                f"decide() hearing {traffic:2d}: off p50 {c['off_p50_us']:6.0f} us "
                f"p99 {c['off_p99_us']:6.0f} us | on p50 {c['on_p50_us']:6.0f} us "
                f"p99 {c['on_p99_us']:6.0f} us"
            )
    print(
        "| formation | flights | filter | min sep p1 / p50 (m) | < D | converged | "
        "median conv. (s) | wall (s) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for name in args.missions:
        mission = load_mission(REPO / "missions" / f"{name}.yaml")
        starts = feasible_starts(
            mission, args.flights, args.spread, np.random.default_rng(12), safety_on
        )
        for label, safety in (("off", None), ("on", safety_on)):
            sep, conv, wall = fly(mission, starts, safety, args.chunk)
            below = float(np.mean(sep < safety_on.distance_m))
            ok = np.isfinite(conv)
            median = float(np.median(conv[ok])) if np.any(ok) else math.nan
            print(
                f"| {name} | {len(sep)} | {label} | {np.percentile(sep, 1):.1f} / "
                f"{np.median(sep):.1f} | {100 * below:.1f} % | {100 * np.mean(ok):.0f} % | "
                f"{median:.1f} | {wall:.0f} |",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())

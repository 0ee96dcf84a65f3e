"""Gain design (exact SDP, both forms) for n = 6, 9, 20, 50, and simulator throughput.

Prints two tables. Formations: the paper's triangle and grid for 6 and 9; for
20 and 50, a jittered grid with 4-neighbour plus diagonal edges (a generic
formation that the graph can stabilise). benchmarks/bench_design.py puts the
exact SDP against the fast method up to 500 agents.

Throughput is agent-steps per second of the RK4 simulator (4 law evaluations
per step) with the saturated law (21), for 1,000 flights of the 6-agent
triangle (missions/triangle.yaml, designed gains, scattered starts) and for one
1,000-agent jittered grid (random gains: throughput does not depend on their
values). The baseline is the simulator as it was before the batch (commit
2b6c2dc: one flight at a time, FormationLaw.commands with np.add.at at every
stage), kept below verbatim and measured in the same run on fewer steps and
flights (its rate does not depend on them). Rates are given against wall time
and against the process's CPU time, each the best of three runs, since the
machine is shared.

    python benchmarks/bench_guidance.py              # both tables
    python benchmarks/bench_guidance.py --simulator  # the throughput table only
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from guidance.control_laws import (
    DubinsLimits,
    FormationLaw,
    LawParameters,
    edge_terms,
    unicycle_command,
)
from guidance.formation import Formation, jittered_grid
from guidance.gain_design import design_gains
from guidance.gains import EdgeGains
from guidance.graph import SensingGraph
from guidance.mission import load_mission
from guidance.navigation import DirectionPlan
from guidance.simulator import simulate_batch, unicycle_rates

MISSIONS = Path(__file__).resolve().parent.parent / "missions"


def design_table(rng: np.random.Generator) -> None:
    print("gain design (Clarabel, complex form unless noted)")
    print(f"{'n':>4} {'edges':>6} {'form':>8} {'gamma (1/s)':>12} {'time (s)':>9}")
    cases: list[tuple[str, Formation, SensingGraph]] = []
    for name in ("triangle", "grid"):
        m = load_mission(MISSIONS / f"{name}.yaml")
        cases.append((name, m.formation, m.graph))
    for n in (20, 50):
        f, g = jittered_grid(n, rng)
        cases.append((f"grid{n}", f, g))
    for _, formation, graph in cases:
        for form in ("complex", "real"):
            start = time.perf_counter()
            design = design_gains(formation, graph, form=form, method="exact")  # type: ignore[arg-type]
            elapsed = time.perf_counter() - start
            print(
                f"{formation.agent_count:>4} {len(graph.edges):>6} {form:>8} "
                f"{design.gamma:>12.4f} {elapsed:>9.3f}"
            )


def baseline_commands(law: FormationLaw, poses: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """FormationLaw.commands as of 2b6c2dc, for (n, 3) poses only."""
    q = poses[:, :2]
    owner, neighbour, blocks = law.gains.directed_blocks()
    distances = (
        None
        if law.edge_distances_m is None
        else np.concatenate([law.edge_distances_m, law.edge_distances_m])
    )
    terms = edge_terms(q[neighbour] - q[owner], blocks, distances, law.params.scale_term)
    u = np.zeros_like(q)
    np.add.at(u, owner, terms)
    heading = np.stack([np.cos(poses[:, 2]), np.sin(poses[:, 2])], axis=1)
    v, omega = unicycle_command(u, heading, directions, law.params)
    return np.stack([v, omega], axis=1)


def baseline_simulate(
    law: FormationLaw, plan: DirectionPlan, x0: np.ndarray, duration_s: float, step_s: float
) -> np.ndarray:
    """simulate's RK4 loop as of 2b6c2dc (one flight, every sample kept); returns the poses."""
    n = law.agent_count
    steps = round(duration_s / step_s)
    poses = np.empty((steps + 1, n, 3))
    commands = np.empty((steps + 1, n, 2))
    directions = np.empty((steps + 1, n, 2))
    legs = plan.advance(x0[:, :2], np.zeros(n, dtype=np.int64))

    def rates(state: np.ndarray, p: np.ndarray) -> np.ndarray:
        return unicycle_rates(state, baseline_commands(law, state, p))

    x = x0
    for k in range(steps + 1):
        p = plan.directions(legs)
        poses[k] = x
        directions[k] = p
        commands[k] = baseline_commands(law, x, p)
        if k == steps:
            continue
        k1 = rates(x, p)
        k2 = rates(x + 0.5 * step_s * k1, p)
        k3 = rates(x + 0.5 * step_s * k2, p)
        k4 = rates(x + step_s * k3, p)
        x = x + (step_s / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        legs = plan.advance(x[:, :2], legs)
    return poses


REPEATS = 3


def timed(run: Callable[..., object], *args: object) -> tuple[float, float]:
    """(wall s, CPU s) of run(*args), each the best of REPEATS calls (the machine is shared)."""
    walls, cpus = [], []
    for _ in range(REPEATS):
        wall, cpu = time.perf_counter(), time.process_time()
        run(*args)
        walls.append(time.perf_counter() - wall)
        cpus.append(time.process_time() - cpu)
    return min(walls), min(cpus)


def run_baseline(
    law: FormationLaw, plan: DirectionPlan, starts: np.ndarray, steps: int, step_s: float
) -> None:
    for start in starts:
        baseline_simulate(law, plan, start, steps * step_s, step_s)


def run_batched(
    law: FormationLaw, plan: DirectionPlan, starts: np.ndarray, steps: int, step_s: float
) -> None:
    simulate_batch(law, plan, starts, steps * step_s, step_s, sample_every_steps=20)


def throughput_table(rng: np.random.Generator) -> None:
    print()
    print("Dubins-unicycle simulator, RK4, saturated law (21), step 0.05 s")
    print(f"load average at start: {os.getloadavg()[0]:.2f} (2 cores, shared)")
    header = (
        f"{'case':<17} {'simulator':<22} {'flights':>7} {'steps':>6} "
        f"{'agent-steps/s wall':>19} {'per CPU s':>11} {'speed-up':>9}"
    )
    print(header)
    print("-" * len(header))
    step_s = 0.05
    triangle = load_mission(MISSIONS / "triangle.yaml")
    triangle_law = FormationLaw(
        design_gains(triangle.formation, triangle.graph).gains, triangle.law
    )
    flights = 1000
    starts = triangle.initial.poses[None] + rng.normal(size=(flights, 6, 3)) * [5.0, 5.0, 1.0]
    limits = DubinsLimits(3.0, 5.0, np.pi / 4)
    n = 1000
    formation, graph = jittered_grid(n, rng)
    gains = EdgeGains(
        graph, -rng.uniform(0.1, 1.0, len(graph.edges)), rng.normal(size=len(graph.edges)) * 0.1
    )
    big_law = FormationLaw(gains, LawParameters(4.0, limits))
    big_start = np.column_stack(
        [formation.positions_m + rng.normal(scale=5.0, size=(n, 2)), rng.uniform(-np.pi, np.pi, n)]
    )
    cases = [
        ("1000 x triangle", triangle_law, triangle.plan, starts, 10, 200, 1000),
        (
            "1 x 1000 agents",
            big_law,
            DirectionPlan.constant([1.0, 0.0]),
            big_start[None],
            1,
            50,
            400,
        ),
    ]
    for label, law, plan, x0, old_flights, old_steps, new_steps in cases:
        agents = law.agent_count

        old_wall, old_cpu = timed(run_baseline, law, plan, x0[:old_flights], old_steps, step_s)
        new_wall, new_cpu = timed(run_batched, law, plan, x0, new_steps, step_s)
        old_rate = old_flights * agents * old_steps / np.array([old_wall, old_cpu])
        new_rate = x0.shape[0] * agents * new_steps / np.array([new_wall, new_cpu])
        rows = (
            ("before (one at a time)", old_flights, old_steps, old_rate, ""),
            ("batched", x0.shape[0], new_steps, new_rate, f"{new_rate[1] / old_rate[1]:.0f}x"),
        )
        for name, count, steps, rate, gain in rows:
            print(
                f"{label:<17} {name:<22} {count:>7} {steps:>6} {rate[0]:>19,.0f} "
                f"{rate[1]:>11,.0f} {gain:>9}"
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--simulator", action="store_true", help="the throughput table only")
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    if not args.simulator:
        design_table(rng)
    throughput_table(rng)


if __name__ == "__main__":
    main()

"""Gain-design time and gamma for n = 6, 9, 20, 50, and simulator throughput.

Prints two tables. Formations: the paper's triangle and grid for 6 and 9; for
20 and 50, a jittered grid with 4-neighbour plus diagonal edges (a generic
formation that the graph can stabilise). Throughput is agent-steps per second
of the RK4 simulator (4 law evaluations per step) for n = 10, 100, 1000, with
one evaluation of the law alone as the baseline measured in the same run.

    python benchmarks/bench_guidance.py
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from guidance.control_laws import DubinsLimits, FormationLaw, LawParameters
from guidance.formation import Formation
from guidance.gain_design import design_gains
from guidance.gains import EdgeGains
from guidance.graph import SensingGraph
from guidance.mission import load_mission
from guidance.navigation import DirectionPlan
from guidance.simulator import simulate

MISSIONS = Path(__file__).resolve().parent.parent / "missions"


def grid_formation(n: int, rng: np.random.Generator) -> tuple[Formation, SensingGraph]:
    """About n agents on a jittered grid, 4-neighbour edges plus one diagonal per cell."""
    cols = int(np.ceil(np.sqrt(n)))
    idx = np.arange(n)
    pos = np.column_stack([idx % cols, idx // cols]).astype(float) * 10.0
    pos += rng.normal(scale=1.0, size=pos.shape)
    edges = []
    for k in range(n):
        r, c = divmod(k, cols)
        for dr, dc in ((0, 1), (1, 0), (1, 1)):
            rr, cc = r + dr, c + dc
            j = rr * cols + cc
            if cc < cols and j < n:
                edges.append((k, j))
    return Formation.from_positions(pos), SensingGraph.from_edges(n, edges)


def design_table(rng: np.random.Generator) -> None:
    print("gain design (Clarabel, complex form unless noted)")
    print(f"{'n':>4} {'edges':>6} {'form':>8} {'gamma (1/s)':>12} {'time (s)':>9}")
    cases: list[tuple[str, Formation, SensingGraph]] = []
    for name in ("triangle", "grid"):
        m = load_mission(MISSIONS / f"{name}.yaml")
        cases.append((name, m.formation, m.graph))
    for n in (20, 50):
        f, g = grid_formation(n, rng)
        cases.append((f"grid{n}", f, g))
    for _, formation, graph in cases:
        for form in ("complex", "real"):
            start = time.perf_counter()
            design = design_gains(formation, graph, form=form)  # type: ignore[arg-type]
            elapsed = time.perf_counter() - start
            print(
                f"{formation.agent_count:>4} {len(graph.edges):>6} {form:>8} "
                f"{design.gamma:>12.4f} {elapsed:>9.3f}"
            )


def throughput_table(rng: np.random.Generator) -> None:
    print()
    print("Dubins-unicycle simulator, RK4, saturated law (21)")
    print(f"{'n':>5} {'steps':>6} {'law evals/s':>12} {'agent-steps/s':>14} {'sim time/wall':>14}")
    limits = DubinsLimits(3.0, 5.0, np.pi / 4)
    params = LawParameters(4.0, limits)
    for n in (10, 100, 1000):
        formation, graph = grid_formation(n, rng)
        # Random gains on the graph: throughput does not depend on their values.
        gains = EdgeGains(
            graph, -rng.uniform(0.1, 1.0, len(graph.edges)), rng.normal(size=len(graph.edges)) * 0.1
        )
        law = FormationLaw(gains, params)
        start_poses = np.column_stack(
            [
                formation.positions_m + rng.normal(scale=5.0, size=(n, 2)),
                rng.uniform(-np.pi, np.pi, n),
            ]
        )
        plan = DirectionPlan.constant([1.0, 0.0])
        p = np.tile([1.0, 0.0], (n, 1))
        reps = max(20, 20000 // n)
        t0 = time.perf_counter()
        for _ in range(reps):
            law.commands(start_poses, p)
        evals = reps / (time.perf_counter() - t0)
        steps = max(50, 50000 // n)
        t0 = time.perf_counter()
        simulate(law, plan, start_poses, steps * 0.05, 0.05)
        wall = time.perf_counter() - t0
        print(
            f"{n:>5} {steps:>6} {evals:>12.0f} {n * steps / wall:>14.0f} "
            f"{steps * 0.05 / wall:>14.1f}"
        )


def main() -> None:
    rng = np.random.default_rng(0)
    design_table(rng)
    throughput_table(rng)


if __name__ == "__main__":
    main()

"""Gain design at scale: the exact SDP against the fast barrier method, n = 6 ... 500.

Prints one table: for each formation and method, the wall time, gamma, and
whether the design passed the numpy verification of Theorem 1 (every design
returned by design_gains has; a failure is printed as such). The paper's
triangle and grid give n = 6 and 9; above, two generic formations per size:
a jittered grid with 4-neighbour plus diagonal edges (benchmarks/bench_guidance.py's)
and uniform random points with their Delaunay triangulation as the graph,
both about 10 m between neighbours.

The exact SDP runs in a child process that is ended after
--exact-time-limit-s; a row then says how long it ran without finishing.
Sizes above --exact-max-n are not given to the exact SDP at all.

    python benchmarks/bench_design.py                # full table, takes tens of minutes
    python benchmarks/bench_design.py --max-n 100 --exact-time-limit-s 120
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import Delaunay

from guidance.errors import GainDesignError
from guidance.formation import Formation, jittered_grid
from guidance.gain_design import AUTO_EXACT_MAX_AGENTS, design_gains
from guidance.graph import SensingGraph
from guidance.mission import load_mission

MISSIONS = Path(__file__).resolve().parent.parent / "missions"
SIZES = (6, 9, 20, 50, 100, 200, 500)


def delaunay_formation(n: int, rng: np.random.Generator) -> tuple[Formation, SensingGraph]:
    """n uniform random points in a square of side 10 sqrt(n) m, Delaunay edges."""
    pos = rng.uniform(0.0, 10.0 * np.sqrt(n), size=(n, 2))
    edges = set()
    for simplex in Delaunay(pos).simplices:
        for a, b in ((0, 1), (1, 2), (0, 2)):
            i, j = sorted((int(simplex[a]), int(simplex[b])))
            edges.add((i, j))
    return Formation.from_positions(pos), SensingGraph.from_edges(n, sorted(edges))


@dataclass(frozen=True)
class Outcome:
    """One design: time, gamma and the verification, or why there is none."""

    time_s: float
    gamma: float | None
    note: str


def run_design(formation: Formation, graph: SensingGraph, method: str) -> Outcome:
    start = time.perf_counter()
    try:
        design = design_gains(formation, graph, method=method)  # type: ignore[arg-type]
    except GainDesignError as err:
        return Outcome(time.perf_counter() - start, None, f"failed: {err}")
    note = "passed" if design.status == "optimal" else f"passed ({design.status})"
    return Outcome(time.perf_counter() - start, design.gamma, note)


def _exact_child(positions: np.ndarray, edges: list[tuple[int, int]], queue: mp.Queue) -> None:
    formation = Formation.from_positions(positions)
    graph = SensingGraph.from_edges(positions.shape[0], edges)
    queue.put(run_design(formation, graph, "exact"))


def run_exact_capped(formation: Formation, graph: SensingGraph, limit_s: float) -> Outcome:
    """The exact design in a child process, ended after ``limit_s``."""
    ctx = mp.get_context("spawn")
    queue: mp.Queue = ctx.Queue()
    child = ctx.Process(
        target=_exact_child, args=(np.array(formation.positions_m), list(graph.edges), queue)
    )
    start = time.perf_counter()
    child.start()
    child.join(limit_s)
    if child.is_alive():
        child.terminate()
        child.join()
        return Outcome(time.perf_counter() - start, None, f"did not finish in {limit_s:g} s")
    outcome: Outcome = queue.get()
    return outcome


def cases(max_n: int, rng: np.random.Generator) -> list[tuple[str, Formation, SensingGraph]]:
    out: list[tuple[str, Formation, SensingGraph]] = []
    for name in ("triangle", "grid"):
        mission = load_mission(MISSIONS / f"{name}.yaml")
        if mission.agent_count <= max_n:
            out.append((name, mission.formation, mission.graph))
    for n in SIZES:
        if n < 20 or n > max_n:
            continue
        for label, make in (("jittered grid", jittered_grid), ("delaunay", delaunay_formation)):
            formation, graph = make(n, rng)
            out.append((label, formation, graph))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--max-n", type=int, default=500, help="largest formation (default 500)")
    parser.add_argument(
        "--exact-max-n", type=int, default=100, help="largest formation given to the exact SDP"
    )
    parser.add_argument(
        "--exact-time-limit-s", type=float, default=900.0, help="cap on one exact design, s"
    )
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    print(f"gain design, ||A||_2 <= 10; auto picks exact up to {AUTO_EXACT_MAX_AGENTS} agents")
    header = (
        f"{'formation':<14} {'n':>4} {'edges':>6} {'method':>6} {'time (s)':>9} "
        f"{'gamma (1/s)':>12} {'vs exact':>9}  verification"
    )
    print(header)
    print("-" * len(header))
    for label, formation, graph in cases(args.max_n, rng):
        n = formation.agent_count
        if n <= args.exact_max_n:
            exact = run_exact_capped(formation, graph, args.exact_time_limit_s)
        else:
            exact = Outcome(0.0, None, "not run (above --exact-max-n)")
        fast = run_design(formation, graph, "fast")
        for method, outcome in (("exact", exact), ("fast", fast)):
            gamma = "" if outcome.gamma is None else f"{outcome.gamma:.6f}"
            versus = ""
            if method == "fast" and outcome.gamma is not None and exact.gamma is not None:
                versus = f"{(outcome.gamma - exact.gamma) / exact.gamma:+.1e}"
            shown_time = f"{outcome.time_s:.2f}" if outcome.time_s else ""
            print(
                f"{label:<14} {n:>4} {len(graph.edges):>6} {method:>6} {shown_time:>9} "
                f"{gamma:>12} {versus:>9}  {outcome.note}",
                flush=True,
            )


if __name__ == "__main__":
    main()

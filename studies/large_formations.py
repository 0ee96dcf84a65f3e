"""The larger formations of the convergence study: jittered grids of 20 and 100 agents.

``python -m studies.large_formations`` writes missions/grid-jittered-20.yaml and
missions/grid-jittered-100.yaml: agents on a 10 m grid jittered by 1 m (seeded), the
4-neighbour edges plus one diagonal per cell (benchmarks/bench_design.py's grid), and the
paper's law, limits, speed and design bound. Their gains are designed by `formation
design` as for any mission (auto: the fast method above 20 agents).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import yaml

from guidance.formation import jittered_grid

MISSIONS_DIR = Path(__file__).resolve().parent.parent / "missions"
SIZES = (20, 100)
SPACING_M = 10.0
"""Grid spacing, m."""
JITTER_M = 1.0
"""Standard deviation of the jitter of each coordinate, m."""


def mission_data(n: int, seed: int, duration_s: float) -> dict[str, object]:
    """A mission of the paper's law on an n-agent jittered grid, started from the grid."""
    formation, graph = jittered_grid(
        n, np.random.default_rng(seed), SPACING_M, JITTER_M, row_sign=-1
    )
    q = formation.positions_m
    start = np.random.default_rng([seed, 1])
    return {
        "name": f"grid-jittered-{n}",
        "description": f"Jittered grid of {n} UAVs ({SPACING_M:g} m, jitter {JITTER_M:g} m, "
        f"seed {seed}), free scale, law (2) saturated by (21): the convergence study's "
        "larger formations (studies/large_formations.py)",
        "formation": {"positions_m": [[round(float(x), 6), round(float(y), 6)] for x, y in q]},
        "graph": {"edges": [list(e) for e in graph.edges]},
        "limits": {"v_min_m_s": 3.0, "v_max_m_s": 5.0, "omega_max_rad_s": float(np.pi / 4)},
        "guidance": {
            "speed_m_s": 4.0,
            "heading_deg": 90.0,
            "law": "saturated",
            "gain_scale": 1.0,
            "scale_term": "none",
        },
        "design": {"norm_bound": 10.0, "form": "complex"},
        "initial": {
            "poses": [
                [round(float(x), 3), round(float(y), 3), round(float(h), 3)]
                for x, y, h in zip(
                    start.uniform(-2 * SPACING_M, np.ptp(q[:, 0]) + 2 * SPACING_M, n),
                    start.uniform(-np.ptp(q[:, 1]) - 2 * SPACING_M, 2 * SPACING_M, n),
                    start.uniform(0.0, 360.0, n),
                    strict=True,
                )
            ]
        },
        "simulation": {"duration_s": duration_s, "step_s": 0.05, "integrator": "rk4"},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out-dir", type=Path, default=MISSIONS_DIR)
    parser.add_argument("--seed", type=int, default=11)
    args = parser.parse_args()
    for n, duration_s in ((20, 300.0), (100, 600.0)):
        path = args.out_dir / f"grid-jittered-{n}.yaml"
        header = (
            f"# Jittered grid of {n} UAVs for the convergence study (missions/studies/).\n"
            "# Written by `python -m studies.large_formations`; frame ENU, headings compass deg.\n"
        )
        text = yaml.safe_dump(mission_data(n, args.seed, duration_s), sort_keys=False, width=100)
        path.write_text(header + text, encoding="utf-8")
        print(path)


if __name__ == "__main__":
    main()

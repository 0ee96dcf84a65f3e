"""simulate_batch of two source trees, interleaved in one run: agent-steps per CPU second
for 1,000 flights of the triangle and for one 1,000-agent formation (bench_guidance.py's
cases: saturated law (21), RK4, step 0.05 s).

    git archive HEAD~1 | tar -x -C /tmp/before     # the code before a change
    python benchmarks/bench_batch_ab.py --before /tmp/before --after . [--rounds 5]

Each measurement is a fresh process of one tree; the trees alternate, and the best of
``--rounds`` is reported for each (the machine is shared).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

CASE = r"""
import time, numpy as np
from pathlib import Path
from guidance.control_laws import DubinsLimits, FormationLaw, LawParameters
from guidance.formation import jittered_grid
from guidance.gain_design import design_gains
from guidance.gains import EdgeGains
from guidance.mission import load_mission
from guidance.navigation import DirectionPlan
from guidance.simulator import simulate_batch
rng = np.random.default_rng(0)
case = CASE_NAME
if case == "triangle":
    m = load_mission(Path("missions/triangle.yaml"))
    law = FormationLaw(design_gains(m.formation, m.graph).gains, m.law)
    x0 = m.initial.poses[None] + rng.normal(size=(1000, 6, 3)) * [5.0, 5.0, 1.0]
    plan, steps = m.plan, 400
else:
    n = 1000
    formation, graph = jittered_grid(n, rng)
    gains = EdgeGains(graph, -rng.uniform(0.1, 1.0, len(graph.edges)),
                      rng.normal(size=len(graph.edges)) * 0.1)
    law = FormationLaw(gains, LawParameters(4.0, DubinsLimits(3.0, 5.0, np.pi / 4)))
    x0 = np.column_stack([formation.positions_m + rng.normal(scale=5.0, size=(n, 2)),
                          rng.uniform(-np.pi, np.pi, n)])[None]
    plan, steps = DirectionPlan.constant([1.0, 0.0]), 400
simulate_batch(law, plan, x0, 0.5, 0.05, sample_every_steps=20)
cpu = time.process_time()
simulate_batch(law, plan, x0, steps * 0.05, 0.05, sample_every_steps=20)
cpu = time.process_time() - cpu
print(x0.shape[0] * x0.shape[1] * steps / cpu)
"""


def measure(tree: Path, case: str) -> float:
    env = dict(os.environ, PYTHONPATH=str(tree.resolve()))
    code = CASE.replace("CASE_NAME", repr(case))
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, cwd=tree, capture_output=True, text=True, check=True
    )
    return float(out.stdout.strip().splitlines()[-1])


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--before", type=Path, required=True)
    parser.add_argument("--after", type=Path, required=True)
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args(argv)
    print(f"load average at start: {os.getloadavg()[0]:.2f}")
    print("| case | before: agent-steps/CPU s | after: agent-steps/CPU s | speed-up |")
    print("| --- | ---: | ---: | ---: |")
    for case, label in (("triangle", "1,000 x triangle (6 agents)"), ("big", "1 x 1,000 agents")):
        before, after = 0.0, 0.0
        for _ in range(args.rounds):
            before = max(before, measure(args.before, case))
            after = max(after, measure(args.after, case))
        print(f"| {label} | {before:,.0f} | {after:,.0f} | {after / before:.2f}x |")
    return 0


if __name__ == "__main__":
    sys.exit(main())

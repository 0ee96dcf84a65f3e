"""Convergence of the mission's start on the unicycle under several autopilot lags, for the
hand-tuned gains and a tuned copy's: how close to the edge of stability a tune landed.

    python benchmarks/lag_sensitivity.py missions/j3cub-triangle.yaml \\
        runs/tune/j3cub-triangle-tuned.yaml

Prints one line per lag: convergence time to 1 % of the size (or "no" and the final error).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import yaml

from guidance.gain_cache import designed_gains
from guidance.mission import load_mission
from guidance.simulator import ActuatorLag
from studies.engine import SerialExecutor
from studies.tune import Evaluation, Tuner, TuneSettings, mission_gains

LAGS: tuple[ActuatorLag | None, ...] = (
    None,
    ActuatorLag(2.0, 0.7, 0.6),
    ActuatorLag(2.0, 1.0, 0.6),
    ActuatorLag(4.0, 1.0, 0.6),
    ActuatorLag(2.0, 1.5, 0.6),
)


def _cell(evaluation: Evaluation) -> str:
    score = evaluation.scores[0]
    if score.convergence_time_s is None:
        return f"no ({100 * score.final_error_fraction:.1f} %)"
    return f"{score.convergence_time_s:.1f}"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("mission", type=Path)
    parser.add_argument("tuned", type=Path)
    parser.add_argument("--cache-dir", type=Path, default=Path(".formation-cache/gains"))
    args = parser.parse_args(argv)
    mission, tuned = load_mission(args.mission), load_mission(args.tuned)
    data = yaml.safe_load(args.mission.read_text(encoding="utf-8"))
    design = designed_gains(mission, args.cache_dir)
    print("| lags (tau_v, tau_omega, a_max) | hand-tuned (s) | tuned (s) |")
    print("| --- | ---: | ---: |")
    for lag in LAGS:
        lags = () if lag is None else (lag,)
        settings = TuneSettings("unicycle-lag", 2, 1, 0, lags)
        tuner = Tuner(mission, data, design, settings, SerialExecutor())
        hand, new = tuner.evaluate([mission_gains(mission), mission_gains(tuned)], "check")
        name = (
            "none"
            if lag is None
            else f"{lag.speed_time_constant_s:g} s, {lag.turn_rate_time_constant_s:g} s, "
            f"{lag.max_acceleration_m_s2:g} m/s^2"
        )
        print(f"| {name} | {_cell(hand)} | {_cell(new)} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())

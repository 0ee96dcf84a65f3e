"""The mission's hand-tuned gains against `formation tune`'s, flown from the same K starts.

For each pair MISSION TUNED (a mission and the tuned copy `formation tune` wrote), flies
both sets of gains from the tune's starts (the mission's own and K - 1 seeded random ones,
studies.tune.random_starts) on the chosen model, in the same run, and prints the tune's
before/after table for it. Run from the repository root::

    python benchmarks/bench_tune.py \\
        missions/j3cub-triangle.yaml runs/tune/j3cub-triangle-tuned.yaml \\
        [--model jsbsim] [--starts 8] [--seed 0] [--workers 2]
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence
from pathlib import Path

import yaml

from formation_cli.tune_command import format_table
from guidance.gain_cache import designed_gains
from guidance.mission import load_mission
from studies.engine import make_executor
from studies.tune import AIRFRAME_LAGS, TUNE_MODELS, Tuner, TuneSettings, mission_gains


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("pairs", nargs="+", type=Path, help="MISSION TUNED [MISSION TUNED ...]")
    parser.add_argument("--model", choices=TUNE_MODELS, default="jsbsim")
    parser.add_argument("--starts", type=int, default=8)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--cache-dir", type=Path, default=Path(".formation-cache/gains"))
    args = parser.parse_args(argv)
    if len(args.pairs) % 2:
        parser.error("give missions in pairs: MISSION TUNED")
    logging.basicConfig(level=logging.WARNING)
    for original, tuned_path in zip(args.pairs[::2], args.pairs[1::2], strict=True):
        mission = load_mission(original)
        tuned = load_mission(tuned_path)
        data = yaml.safe_load(Path(original).read_text(encoding="utf-8"))
        lags = ()
        if args.model == "unicycle-lag":
            assert mission.aircraft is not None
            lags = AIRFRAME_LAGS[mission.aircraft.model]
        settings = TuneSettings(args.model, 2 * args.starts, args.starts, args.seed, lags)
        executor = make_executor(None, args.workers)
        try:
            design = designed_gains(mission, args.cache_dir)
            tuner = Tuner(mission, data, design, settings, executor)
            before, after = tuner.evaluate([mission_gains(mission), mission_gains(tuned)], "check")
        finally:
            executor.close()
        print(format_table(mission, settings, before, after, 2, tuner.flown))
        print()
    return 0


if __name__ == "__main__":
    sys.exit(main())

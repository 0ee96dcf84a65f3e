"""What the ADS-B report rate costs the in-memory `formation run`: 1 Hz (ArduPilot's, the
endpoint's default) against 5 Hz (the SITL's former default), alternated.

For each formation size (bench_closed_loop's jittered J3Cub grid), the in-memory flight of
--sim-seconds is flown --repeats times at each rate, the two rates alternating so that a
change in the shared machine's load falls on both. Each figure is simulated seconds per CPU
second of this process, set-up included (bench_closed_loop's ``cpu`` measure, which the load
moves less than wall time); the last column is the ratio of the medians, 1 Hz over 5 Hz.

Usage: PYTHONPATH=. python benchmarks/bench_adsb_rate.py [--counts 6 20 100]
       [--sim-seconds 10] [--repeats 3]
"""

from __future__ import annotations

import argparse
import logging
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_closed_loop import grid_mission, run_factor

from guidance.mission import load_mission

RATES_HZ = (1.0, 5.0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--counts", type=int, nargs="+", default=[6, 20, 100])
    parser.add_argument("--sim-seconds", type=float, default=10.0)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    print(f"in-memory formation run, {args.sim_seconds:g} s simulated: sim s per CPU s")
    print(f"{'n':>4} {'1 Hz':>20} {'5 Hz':>20} {'1 Hz / 5 Hz':>12}")
    with tempfile.TemporaryDirectory() as tmp:
        directory = Path(tmp)
        for n in args.counts:
            path = grid_mission(n, directory, np.random.default_rng(1), None)
            mission = load_mission(path)
            results: dict[float, list[float]] = {rate: [] for rate in RATES_HZ}
            for repeat in range(args.repeats):
                for rate in RATES_HZ:
                    out = directory / f"n{n}-r{repeat}-{rate:g}hz"
                    out.mkdir()
                    _, _, per_cpu = run_factor(
                        path,
                        mission,
                        args.sim_seconds,
                        "memory",
                        "lockstep",
                        out,
                        rate,
                        cache=directory / "gains",
                    )
                    results[rate].append(per_cpu)
            cells = [" ".join(f"{x:5.2f}" for x in results[rate]) for rate in RATES_HZ]
            ratio = float(np.median(results[1.0]) / np.median(results[5.0]))
            print(f"{n:>4} {cells[0]:>20} {cells[1]:>20} {ratio:>12.2f}", flush=True)


if __name__ == "__main__":
    main()

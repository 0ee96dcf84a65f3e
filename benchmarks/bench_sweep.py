"""Study throughput: flights per minute on the local process pool and on a local Dask
cluster (LocalCluster, 2 worker processes, started here), for unicycle and JSBSim flights.

Unicycle: the paper's triangle, random starts, 150 s flights (batched, 50 per task).
JSBSim: the J3Cub triangle, 30 s flights (one per task). Each configuration flies a fresh
study into a temporary directory; the time includes starting the pool's processes (a
cluster's start is not counted: it is started before the clock). Run by hand:

    python benchmarks/bench_sweep.py [--unicycle-flights 400] [--jsbsim-flights 8]
"""

from __future__ import annotations

import argparse
import logging
import tempfile
from pathlib import Path
from typing import Any

import yaml

from studies.engine import (
    DaskExecutor,
    Executor,
    LocalPoolExecutor,
    ResultStore,
    prepare,
    run_study,
)
from studies.spec import load_study

MISSIONS = Path(__file__).resolve().parent.parent / "missions"
WORKERS = 2


def study(model: str, flights: int) -> dict[str, Any]:
    if model == "unicycle":
        return {
            "name": "bench-unicycle",
            "mission": str(MISSIONS / "triangle.yaml"),
            "model": "unicycle",
            "flights": flights,
            "seed": 1,
            "flights_per_task": 50,
            "duration_s": 150.0,
            "parameters": {
                "initial": {
                    "east_m": [-30.0, 15.0],
                    "north_m": [-20.0, 20.0],
                    "heading_deg": [0.0, 360.0],
                    "min_separation_m": 1.0,
                }
            },
            "record": {"sample_step_s": 0.25, "worst_flight_figure": False},
        }
    return {
        "name": "bench-jsbsim",
        "mission": str(MISSIONS / "j3cub-triangle.yaml"),
        "model": "jsbsim",
        "flights": flights,
        "seed": 1,
        "duration_s": 30.0,
        "parameters": {"gain_scale": {"range": [0.06, 0.1]}},
        "record": {"worst_flight_figure": False},
    }


def measure(model: str, flights: int, executor: Executor, folder: Path) -> tuple[float, int]:
    path = folder / f"{model}.yaml"
    path.write_text(yaml.safe_dump(study(model, flights)), encoding="utf-8")
    prepared = prepare(load_study(path), folder / "gains")
    out = folder / f"out-{model}-{executor.description.split()[1]}"
    run = run_study(prepared, ResultStore(out, prepared.spec, fresh=True), executor)
    failed = sum(1 for r in run.rows if r["error"])
    return run.flights_per_minute, failed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--unicycle-flights", type=int, default=400)
    parser.add_argument("--jsbsim-flights", type=int, default=8)
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    from distributed import LocalCluster

    counts = {"unicycle": args.unicycle_flights, "jsbsim": args.jsbsim_flights}
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for model, flights in counts.items():
            rate, failed = measure(model, flights, LocalPoolExecutor(WORKERS), folder)
            rows.append((model, flights, f"local pool, {WORKERS} processes", rate, failed))
            with LocalCluster(
                n_workers=WORKERS,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address=None,
            ) as cluster:
                executor = DaskExecutor(cluster.scheduler_address)
                rate, failed = measure(model, flights, executor, folder)
            rows.append((model, flights, f"Dask LocalCluster, {WORKERS} workers", rate, failed))
    print(f"{'model':<10} {'flights':>7}  {'executor':<32} {'flights/min':>11}  failed")
    for model, flights, where, rate, failed in rows:
        print(f"{model:<10} {flights:>7}  {where:<32} {rate:>11.1f}  {failed:>6}")


if __name__ == "__main__":
    main()

"""``formation sweep STUDY``: fly a study of many flights and write its table, summary and
figures (studies/)."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import numpy as np

from formation_cli.figures import plot_trajectories
from formation_cli.sweep_figures import plot_convergence_histogram, plot_success_rates
from guidance.gain_cache import designed_gains
from studies.engine import (
    PreparedStudy,
    ResultStore,
    StudyRun,
    check_mission,
    flight_mission_yaml,
    make_executor,
    refly,
    run_study,
    write_table,
)
from studies.errors import StudyError
from studies.spec import load_study
from studies.summary import StudySummary, format_summary, summarize

logger = logging.getLogger(__name__)


def add_executor_arguments(parser: argparse.ArgumentParser) -> None:
    """--scheduler and --workers: where a study's (or a tune's) flights run."""
    parser.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="Dask scheduler to run the flights on, e.g. tcp://HOST:8786 (default: local pool)",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=None,
        help="processes of the local pool (default: one per core; 0: in this process)",
    )


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``sweep`` to the ``formation`` command."""
    sweep = subparsers.add_parser(
        "sweep",
        help="fly a study of many flights (varied starts, gains, speed, wind, links)",
        description="Fly the flights a study file describes (see missions/studies/) on a local "
        "process pool, or on a Dask cluster with --scheduler, and write OUT/flights.csv (one "
        "row per flight: every input, every metric, the error of a flight that failed), "
        "summary.json, figures, and a mission file per flight that did not converge. Rows are "
        "written as flights complete: running the same study again resumes it.",
    )
    sweep.add_argument("study", type=Path, help="study YAML file")
    add_executor_arguments(sweep)
    sweep.add_argument(
        "--out", type=Path, default=None, help="output directory (default: runs/sweep-<name>)"
    )
    sweep.add_argument(
        "--fresh", action="store_true", help="discard earlier results in OUT instead of resuming"
    )
    sweep.add_argument(
        "--cache-dir",
        type=Path,
        default=Path(".formation-cache/gains"),
        help="where designed gains are kept (default: %(default)s)",
    )
    sweep.set_defaults(handler=sweep_command)


def sweep_command(args: argparse.Namespace) -> int:
    """Check the study, fly it, write its results; 2 on bad input, 130 if interrupted."""
    try:
        spec = load_study(args.study)
        if args.workers is not None and args.workers < 0:
            raise StudyError(f"--workers: must be >= 0, got {args.workers}")
        mission, data = check_mission(spec)
        out = args.out if args.out is not None else Path("runs") / f"sweep-{spec.name}"
        executor = make_executor(args.scheduler, args.workers)
    except StudyError as err:
        logger.error("%s", err)
        return 2
    try:
        store = ResultStore(out, spec, fresh=args.fresh)
        design = designed_gains(mission, args.cache_dir)
    except StudyError as err:
        executor.close()
        logger.error("%s", err)
        return 2
    except BaseException:
        executor.close()
        raise
    prepared = PreparedStudy(spec, mission, data, design)
    run = run_study(prepared, store, executor)
    summary = write_results(prepared, store, run)
    print(format_summary(summary))
    if run.flown:
        print(f"throughput         {run.flights_per_minute:.1f} flights/min ({run.flown} flown)")
    print(f"results            {out}")
    if run.interrupted:
        print("interrupted: run the same command again to resume")
        return 130
    return 0


def write_results(prepared: PreparedStudy, store: ResultStore, run: StudyRun) -> StudySummary:
    """flights.csv, summary.json, the figures and the non-converged flights' missions."""
    spec = prepared.spec
    out = store.out_dir
    write_table(out / "flights.csv", run.rows)
    summary = summarize(spec, run.rows)
    (out / "summary.json").write_text(summary.to_json(), encoding="utf-8")
    (out / "summary.txt").write_text(format_summary(summary) + "\n", encoding="utf-8")
    plot_convergence_histogram(out / "convergence_times.png", summary)
    plot_success_rates(out / "success_rates.png", summary)
    if spec.record.nonconverged_missions and summary.nonconverged:
        folder = out / "nonconverged"
        folder.mkdir(exist_ok=True)
        for index in summary.nonconverged:
            path = folder / f"flight-{index:06d}.yaml"
            path.write_text(flight_mission_yaml(prepared, index), encoding="utf-8")
        logger.info("%d non-converged flights written to %s", len(summary.nonconverged), folder)
    if spec.record.worst_flight_figure and summary.worst_flight is not None:
        row, trajectory = refly(prepared, summary.worst_flight)
        if trajectory is not None:
            state = "converged" if row["converged"] else "did not converge"
            # A converged flight flies on in formation: show it forming, not the cruise after.
            end = trajectory.times_s.size
            if row["converged"]:
                cut = 1.5 * float(row["convergence_time_s"]) + 5.0
                end = max(10, int(np.searchsorted(trajectory.times_s, cut)))
            plot_trajectories(
                out / "worst_flight.png",
                trajectory.times_s[:end],
                trajectory.poses[:end],
                prepared.mission.graph,
                f"{spec.name}: worst flight {summary.worst_flight} ({state})",
            )
            (out / "worst_flight.yaml").write_text(
                flight_mission_yaml(prepared, summary.worst_flight), encoding="utf-8"
            )
    return summary

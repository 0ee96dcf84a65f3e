"""Running a study: check everything, then fly the pending flights on a pool, writing
each task's rows to disk as it completes, so that an interrupted study resumes.

Where the flights run: a local process pool by default (``workers`` processes, spawned:
JSBSim and the design's solvers are not fork-safe), this process alone with
``workers=0``, or a Dask distributed cluster given its scheduler's address. Every check
(the study file, the mission against the model, the output directory, the scheduler)
comes before the first flight.

Output directory::

    study.json                       the study's name, source and content hash
    chunks/flights-FIRST-LAST.csv    one file per completed task, written atomically
    flights.csv                      every row, by flight index (written at the end)
"""

from __future__ import annotations

import concurrent.futures as cf
import csv
import json
import logging
import math
import multiprocessing
import os
import shutil
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import yaml

from guidance.gain_cache import designed_gains
from guidance.gain_record import GainDesign
from guidance.mission import Mission, load_mission
from studies.errors import StudyError
from studies.flights import (
    COLUMNS,
    FlightTask,
    Row,
    TaskResult,
    Trajectory,
    draw_inputs,
    flight_mission_data,
    run_task,
)
from studies.spec import StudySpec

logger = logging.getLogger(__name__)

SCHEDULER_TIMEOUT_S = 10.0
"""How long to try reaching a Dask scheduler before the study is refused, s."""
PROGRESS_PERIOD_S = 5.0
"""Least wall time between two progress lines, s (one is logged at the end too)."""
_INT_COLUMNS = frozenset({"flight_index", "seed", "turbulence_severity"})
_TEXT_COLUMNS = frozenset({"model", "initial_poses", "error"})


@dataclass(frozen=True, eq=False)
class PreparedStudy:
    """A checked study, its mission and the mission's gains."""

    spec: StudySpec
    mission: Mission
    mission_data: dict[str, Any]
    """The mission's YAML data, as loaded (the flights' missions are edits of it)."""
    design: GainDesign


@dataclass(frozen=True)
class StudyRun:
    """What a call of run_study did."""

    rows: list[Row]
    """Every row on disk, by flight index (this run's and earlier runs')."""
    flown: int
    """Flights flown by this call."""
    wall_s: float
    """Wall time of this call's flying, s."""
    interrupted: bool
    """True if stopped by Ctrl-C before every flight was flown."""

    @property
    def flights_per_minute(self) -> float:
        """This call's throughput (nan if it flew nothing)."""
        return self.flown / self.wall_s * 60.0 if self.flown and self.wall_s > 0 else math.nan


def check_mission(spec: StudySpec) -> tuple[Mission, dict[str, Any]]:
    """The study's mission, loaded and checked against the model (StudyError if it cannot fly)."""
    mission = load_mission(spec.mission_path)
    if spec.model in ("jsbsim", "memory") and mission.aircraft is None:
        raise StudyError(
            f"{spec.source}: model: the {spec.model} model flies aircraft, and "
            f"{spec.mission_path} has no aircraft section (only model unicycle can fly it)"
        )
    if spec.model == "unicycle" and mission.integrator != "rk4":
        raise StudyError(
            f"{spec.source}: mission: the unicycle model flies batches with rk4, and "
            f"{spec.mission_path} asks for simulation.integrator {mission.integrator}"
        )
    if "scale_gain_per_s" in spec.parameters and mission.scale_term is None:
        raise StudyError(
            f"{spec.source}: parameters.scale_gain_per_s: {spec.mission_path} flies the "
            "free-scale law (scale_term: none), which has no scale gain"
        )
    with spec.mission_path.open(encoding="utf-8") as f:
        data = yaml.safe_load(f)
    return mission, data


def prepare(spec: StudySpec, cache_dir: Path) -> PreparedStudy:
    """Check the mission against the model and design (or read) its gains."""
    mission, data = check_mission(spec)
    design = designed_gains(mission, cache_dir)
    return PreparedStudy(spec, mission, data, design)


# ---------------------------------------------------------------- executors


class Executor(Protocol):
    """Runs tasks somewhere and yields their results as they complete."""

    description: str

    def results(self, tasks: list[FlightTask]) -> Iterator[TaskResult]:
        """Results of ``tasks`` in completion order."""
        ...

    def close(self) -> None:
        """Stop whatever was started (idempotent)."""
        ...


class SerialExecutor:
    """Every task in this process, one after the other (tests, debugging)."""

    description = "this process"

    def results(self, tasks: list[FlightTask]) -> Iterator[TaskResult]:
        for task in tasks:
            yield run_task(task)

    def close(self) -> None:
        pass


class LocalPoolExecutor:
    """A pool of ``workers`` spawned processes on this machine."""

    def __init__(self, workers: int) -> None:
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self.workers = workers
        self.description = f"a local pool of {workers} processes"
        self._pool: cf.ProcessPoolExecutor | None = None

    def results(self, tasks: list[FlightTask]) -> Iterator[TaskResult]:
        # One pool for every call (formation tune sends a round of flights per call).
        if self._pool is None:
            self._pool = cf.ProcessPoolExecutor(
                max_workers=min(self.workers, max(1, len(tasks))),
                mp_context=multiprocessing.get_context("spawn"),
            )
        futures = [self._pool.submit(run_task, task) for task in tasks]
        try:
            for future in cf.as_completed(futures):
                yield future.result()
        finally:
            for future in futures:
                future.cancel()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


class DaskExecutor:
    """A Dask distributed cluster, reached at its scheduler's address."""

    def __init__(self, address: str, timeout_s: float = SCHEDULER_TIMEOUT_S) -> None:
        # Imported here: only a study sent to a cluster needs Dask.
        try:
            from distributed import Client
        except ImportError as err:
            raise StudyError(
                f"--scheduler {address}: Dask distributed is not installed here "
                "(pip install 'formation-guidance[studies]')"
            ) from err
        try:
            self._client = Client(address, timeout=f"{timeout_s}s", set_as_default=False)
        except (OSError, TimeoutError, ValueError) as err:
            raise StudyError(
                f"--scheduler {address}: cannot reach the Dask scheduler at {address} "
                f"within {timeout_s:g} s: {err}"
            ) from err
        workers = len(self._client.scheduler_info().get("workers", {}))
        self.description = f"the Dask cluster at {address} ({workers} workers)"

    def results(self, tasks: list[FlightTask]) -> Iterator[TaskResult]:
        from distributed import as_completed

        futures = [self._client.submit(run_task, task, pure=False) for task in tasks]
        try:
            # as_completed finds the client of the futures as the current one; this client
            # is not made the process-wide default (set_as_default=False).
            with self._client.as_current():
                completed = as_completed(futures)
            for future in completed:
                yield future.result()
        finally:
            self._client.cancel(futures)

    def close(self) -> None:
        self._client.close()


def make_executor(scheduler: str | None, workers: int | None) -> Executor:
    """A Dask executor if ``scheduler`` is given (reached now), else a local one."""
    if scheduler is not None:
        return DaskExecutor(scheduler)
    count = (os.cpu_count() or 1) if workers is None else workers
    return SerialExecutor() if count == 0 else LocalPoolExecutor(count)


# ---------------------------------------------------------------- results on disk


class ResultStore:
    """The study's output directory: one CSV per completed task, keyed by flight index."""

    def __init__(self, out_dir: Path, spec: StudySpec, fresh: bool = False) -> None:
        self.out_dir = out_dir
        self.chunks = out_dir / "chunks"
        marker = out_dir / "study.json"
        identity = {"name": spec.name, "source": spec.source, "content_hash": spec.content_hash}
        if fresh and out_dir.exists():
            shutil.rmtree(self.chunks, ignore_errors=True)
            marker.unlink(missing_ok=True)
        if marker.exists():
            try:
                known = json.loads(marker.read_text(encoding="utf-8"))
            except (OSError, ValueError) as err:
                raise StudyError(
                    f"{marker}: unreadable ({err}): pass --fresh to start over"
                ) from err
            if known.get("content_hash") != spec.content_hash:
                raise StudyError(
                    f"{out_dir}: holds the results of another study, or of {spec.source} "
                    "before it was edited: pass --fresh to start over, or --out elsewhere"
                )
        self.chunks.mkdir(parents=True, exist_ok=True)
        marker.write_text(json.dumps(identity, indent=2) + "\n", encoding="utf-8")

    def rows(self) -> list[Row]:
        """Every row written so far, by flight index (a flight written twice: the last)."""
        by_index: dict[int, Row] = {}
        for path in sorted(self.chunks.glob("flights-*.csv")):
            for row in read_table(path):
                by_index[int(row["flight_index"])] = row
        return [by_index[k] for k in sorted(by_index)]

    def write_chunk(self, rows: list[Row]) -> Path:
        """Write one task's rows atomically (a crash leaves the file whole or absent)."""
        indices = [int(r["flight_index"]) for r in rows]
        path = self.chunks / f"flights-{min(indices):06d}-{max(indices):06d}.csv"
        partial = path.with_suffix(".csv.partial")
        write_table(partial, rows)
        os.replace(partial, path)
        return path


def write_table(path: Path, rows: list[Row]) -> None:
    """Rows as CSV with COLUMNS in order (floats as repr: they read back exactly)."""
    with path.open("w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=COLUMNS, extrasaction="raise")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _cell(row.get(k)) for k in COLUMNS})


def _cell(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return "" if value is None else str(value)


def read_table(path: Path) -> list[Row]:
    """The rows of a table written by write_table, typed again."""
    with path.open(newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        if reader.fieldnames is None or tuple(reader.fieldnames) != COLUMNS:
            raise StudyError(f"{path}: not a study table (its columns differ)")
        return [_typed(raw) for raw in reader]


def _typed(raw: dict[str, str]) -> Row:
    row: Row = {}
    for key, text in raw.items():
        if key in _TEXT_COLUMNS:
            row[key] = text
        elif key == "converged":
            row[key] = text == "true"
        elif key in _INT_COLUMNS:
            row[key] = int(float(text)) if text not in ("", "nan") else 0
        else:
            row[key] = float(text) if text else math.nan
    return row


# ---------------------------------------------------------------- the study


class Progress:
    """Progress lines on the log: flights done, failed, throughput, time left."""

    def __init__(self, total: int, done_before: int) -> None:
        self.total = total
        self.done = done_before
        self.flown = 0
        self.failed = 0
        self.started = time.monotonic()
        self.last = -math.inf

    def update(self, rows: list[Row], final: bool = False) -> None:
        self.done += len(rows)
        self.flown += len(rows)
        self.failed += sum(1 for r in rows if r["error"])
        now = time.monotonic()
        if not final and now - self.last < PROGRESS_PERIOD_S:
            return
        self.last = now
        elapsed = max(now - self.started, 1e-9)
        rate = self.flown / elapsed * 60.0
        left = (self.total - self.done) / (rate / 60.0) if rate > 0 else math.inf
        width = 30
        filled = round(width * self.done / max(self.total, 1))
        logger.info(
            "[%s%s] %d / %d flights (%.0f %%), %d failed, %.1f flights/min, %s left",
            "#" * filled,
            "." * (width - filled),
            self.done,
            self.total,
            100.0 * self.done / max(self.total, 1),
            self.failed,
            rate,
            f"{left:.0f} s" if math.isfinite(left) else "?",
        )


def tasks_for(prepared: PreparedStudy, pending: list[int]) -> list[FlightTask]:
    """The pending flights grouped flights_per_task at a time, inputs drawn per flight."""
    spec = prepared.spec
    n = prepared.mission.agent_count
    inputs = [draw_inputs(spec, n, k) for k in pending]
    size = spec.flights_per_task
    return [
        FlightTask(spec, prepared.mission_data, prepared.design, tuple(inputs[i : i + size]))
        for i in range(0, len(inputs), size)
    ]


def run_study(prepared: PreparedStudy, store: ResultStore, executor: Executor) -> StudyRun:
    """Fly every flight not yet in ``store``; rows are written as each task completes.

    Ctrl-C stops the study between tasks' results (what completed is on disk; running
    the same study again resumes). The executor is closed on the way out.
    """
    spec = prepared.spec
    done = {int(r["flight_index"]) for r in store.rows()}
    pending = [k for k in range(spec.flights) if k not in done]
    if done:
        logger.info(
            "%s: %d of %d flights already flown: resuming", spec.name, len(done), spec.flights
        )
    progress = Progress(spec.flights, len(done))
    interrupted = False
    started = time.monotonic()
    try:
        if pending:
            tasks = tasks_for(prepared, pending)
            logger.info(
                "%s: %d flights (%s model) in %d tasks on %s",
                spec.name,
                len(pending),
                spec.model,
                len(tasks),
                executor.description,
            )
            for result in executor.results(tasks):
                store.write_chunk(result.rows)
                progress.update(result.rows)
    except KeyboardInterrupt:
        interrupted = True
        logger.warning("interrupted: the flights completed so far are in %s", store.chunks)
    finally:
        executor.close()
    wall_s = time.monotonic() - started
    progress.update([], final=True)
    return StudyRun(store.rows(), progress.flown, wall_s, interrupted)


def refly(prepared: PreparedStudy, index: int) -> tuple[Row, Trajectory | None]:
    """Fly flight ``index`` again in this process, keeping its trajectory."""
    spec = prepared.spec
    inputs = draw_inputs(spec, prepared.mission.agent_count, index)
    task = FlightTask(spec, prepared.mission_data, prepared.design, (inputs,), True)
    result = run_task(task)
    return result.rows[0], result.trajectories.get(index)


def flight_mission_yaml(prepared: PreparedStudy, index: int) -> str:
    """The mission file (YAML text) that flies flight ``index`` of the study."""
    spec = prepared.spec
    inputs = draw_inputs(spec, prepared.mission.agent_count, index)
    data = flight_mission_data(spec, prepared.mission_data, inputs)
    header = (
        f"# Flight {index} of study {spec.name} ({spec.source}), model {spec.model}, "
        f"flight seed {inputs.seed}.\n# Written by `formation sweep`: flying this mission "
        "reproduces the flight.\n"
    )
    return header + yaml.safe_dump(data, sort_keys=False, width=100)

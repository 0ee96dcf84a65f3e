"""The flights of a study: their inputs, drawn per flight, and how each model flies them.

Every flight is a mission: the study's mission with the flight's inputs written into
its YAML data (initial poses, gain scale, speed, wind, turbulence, link faults) and
parsed again, so that the mission file saved for a flight flies that flight. Flight k's
inputs come from ``numpy.random.default_rng([study seed, k])`` alone, so a flight is the
same whichever worker flies it, in whatever order, and a resumed study draws the rest
as the first run would have.

The functions here run in worker processes (local pool or Dask): their arguments and
results are plain picklable data, and they log nothing a worker would have to show.
"""

from __future__ import annotations

import copy
import json
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from guidance.control_laws import FormationLaw
from guidance.formation import coincident_pairs
from guidance.frames import enu_yaw_rad_to_compass_deg
from guidance.gain_record import GainDesign
from guidance.metrics import RunMetrics, mission_run_metrics
from guidance.mission import Mission, parse_mission
from guidance.navigation import follow_along
from guidance.simulator import simulate_batch
from studies.errors import StudyError
from studies.spec import (
    INTEGER_PARAMETERS,
    PARAMETERS,
    TURBULENCE_WINDSPEED_20FT_M_S,
    InitialSpread,
    ModelName,
    StudySpec,
)

FloatArray = NDArray[np.float64]

MAX_SEPARATION_DRAWS = 1000
"""Most draws of one flight's initial positions before giving up on min_separation_m."""
BATCH_HISTORY_BYTES = 50_000_000
"""Most bytes of sampled history one unicycle batch holds; larger chunks fly in parts."""
MEMORY_SAMPLE_STEP_S = 0.1
"""Default spacing of the samples taken from an in-memory flight, s."""

METRIC_COLUMNS: tuple[str, ...] = (
    "converged",
    "convergence_time_s",
    "formation_error_fraction",
    "formation_error_m",
    "formation_size_m",
    "fitted_scale",
    "max_heading_error_deg",
    "max_speed_error_fraction",
    "max_edge_length_error_fraction",
    "mean_edge_length_m",
    "duration_s",
)
INPUT_COLUMNS: tuple[str, ...] = ("flight_index", "model", "seed", *PARAMETERS, "initial_poses")
COLUMNS: tuple[str, ...] = (*INPUT_COLUMNS, *METRIC_COLUMNS, "error", "wall_time_s")
"""The table's columns, in order: one row per flight, every input and every metric.
initial_poses is JSON [[east_m, north_m, heading_deg], ...]; error is empty for a
flight that flew; scale_gain_per_s is 0 for the free-scale law (no scale term)."""

Row = dict[str, Any]


@dataclass(frozen=True)
class FlightInputs:
    """What one flight of a study is given."""

    index: int
    """Flight index in the study, from 0."""
    seed: int
    """Seed of the flight's own randomness (turbulence, ADS-B noise, link faults)."""
    initial_poses: tuple[tuple[float, float, float], ...] | None
    """[east_m, north_m, heading_deg] per agent, or None for the mission's own."""
    values: dict[str, float] = field(default_factory=dict)
    """Value of each varied scalar parameter (keys of studies.spec.PARAMETERS)."""


@dataclass(frozen=True)
class FlightTask:
    """Flights sent to one worker at once."""

    spec: StudySpec
    mission_data: dict[str, Any]
    """The study mission's YAML data, as loaded."""
    design: GainDesign
    """The mission's gains (one design serves every flight: no parameter changes it)."""
    flights: tuple[FlightInputs, ...]
    keep_trajectories: bool = False
    """Return each flight's sampled poses too (for the worst flight's figure)."""


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A flight's sampled poses."""

    times_s: FloatArray
    """(T,) s."""
    poses: FloatArray
    """(T, n, 3) [east_m, north_m, yaw_rad], ENU, yaw from east counter-clockwise."""


@dataclass(frozen=True, eq=False)
class TaskResult:
    """The rows of a task's flights (in the task's order) and any kept trajectories."""

    rows: list[Row]
    trajectories: dict[int, Trajectory]


def draw_inputs(spec: StudySpec, agent_count: int, index: int) -> FlightInputs:
    """Flight ``index``'s inputs, from ``default_rng([spec.seed, index])`` alone."""
    rng = np.random.default_rng([spec.seed, index])
    seed = int(rng.integers(2**31 - 1))
    poses = None if spec.initial is None else draw_poses(spec, spec.initial, agent_count, rng)
    values: dict[str, float] = {}
    for name, dist in spec.parameters.items():
        if dist.values is not None:
            value = dist.values[int(rng.integers(len(dist.values)))]
        else:
            value = float(rng.uniform(dist.low, dist.high))
        values[name] = float(int(value)) if name in INTEGER_PARAMETERS else value
    return FlightInputs(index, seed, poses, values)


def draw_poses(
    spec: StudySpec, spread: InitialSpread, n: int, rng: np.random.Generator
) -> tuple[tuple[float, float, float], ...]:
    for _ in range(MAX_SEPARATION_DRAWS):
        east = rng.uniform(*spread.east_m, size=n)
        north = rng.uniform(*spread.north_m, size=n)
        positions = np.column_stack([east, north])
        if not coincident_pairs(positions, max(spread.min_separation_m, 1e-6)):
            heading = rng.uniform(*spread.heading_deg, size=n)
            return tuple(
                (float(e), float(y), float(h)) for e, y, h in zip(east, north, heading, strict=True)
            )
    raise StudyError(
        f"{spec.source}: parameters.initial.min_separation_m: {MAX_SEPARATION_DRAWS} draws of "
        f"{n} agents in the box all had two agents closer than {spread.min_separation_m} m"
    )


def flight_mission_data(
    spec: StudySpec, mission_data: dict[str, Any], inputs: FlightInputs
) -> dict[str, Any]:
    """The YAML data of the mission that flight ``inputs`` flies (a new dict)."""
    data = copy.deepcopy(mission_data)
    base_name = str(data.get("name", "mission"))
    data["name"] = f"{base_name}-{spec.name}-flight{inputs.index:06d}"
    data["description"] = (
        f"flight {inputs.index} of study {spec.name} ({spec.source}, model {spec.model}, "
        f"flight seed {inputs.seed}); {data.get('description', '')}"
    )
    if inputs.initial_poses is not None:
        data["initial"] = {"poses": [list(p) for p in inputs.initial_poses]}
    if spec.duration_s is not None:
        data["simulation"]["duration_s"] = spec.duration_s
    values = inputs.values
    if "gain_scale" in values:
        data["guidance"]["gain_scale"] = values["gain_scale"]
    if "speed_m_s" in values:
        data["guidance"]["speed_m_s"] = values["speed_m_s"]
    if "turn_gain_rad_per_m" in values:
        data["guidance"]["turn_gain_rad_per_m"] = values["turn_gain_rad_per_m"]
    if "scale_gain_per_s" in values:
        scale_term = data["guidance"].get("scale_term")
        if not isinstance(scale_term, dict):
            raise StudyError(
                f"{spec.source}: parameters.scale_gain_per_s: the mission has no scale_term "
                "(a free-scale formation has no scale gain)"
            )
        data["guidance"]["scale_term"] = {**scale_term, "gain_per_s": values["scale_gain_per_s"]}
    if any(k in values for k in ("wind_north_m_s", "wind_east_m_s", "turbulence_severity")):
        wind = dict(data.get("wind") or {"north_m_s": 0.0, "east_m_s": 0.0, "down_m_s": 0.0})
        for key in ("north_m_s", "east_m_s"):
            if f"wind_{key}" in values:
                wind[key] = values[f"wind_{key}"]
        if "turbulence_severity" in values:
            severity = int(values["turbulence_severity"])
            if severity == 0:
                wind.pop("turbulence", None)
            else:
                turbulence = dict(
                    wind.get("turbulence") or {"windspeed_20ft_m_s": TURBULENCE_WINDSPEED_20FT_M_S}
                )
                turbulence["severity"] = severity
                wind["turbulence"] = turbulence
        data["wind"] = wind
    if "link_loss_percent" in values or "link_delay_ms" in values:
        links = dict(data.get("links") or {})
        fault = {
            "link": "autopilot",
            "loss_percent": values.get("link_loss_percent", 0.0),
            "delay_ms": values.get("link_delay_ms", 0.0),
        }
        links["faults"] = [*(links.get("faults") or []), fault]
        links["fault_seed"] = inputs.seed
        data["links"] = links
    return data


def run_task(task: FlightTask) -> TaskResult:
    """Fly a task's flights; a flight that fails is a row with its error, not an exception."""
    rows: list[Row] = []
    trajectories: dict[int, Trajectory] = {}
    missions: list[Mission | None] = []
    for inputs in task.flights:
        source = f"{task.spec.source} flight {inputs.index}"
        try:
            mission = parse_mission(
                flight_mission_data(task.spec, task.mission_data, inputs), source
            )
        except ValueError as err:  # MissionError: the drawn inputs make no valid mission
            missions.append(None)
            rows.append(_error_row(task.spec.model, inputs, err))
            continue
        missions.append(mission)
        rows.append(_input_row(task.spec.model, inputs, mission))
    if task.spec.model == "unicycle":
        _fly_unicycle(task, missions, rows, trajectories)
    else:
        for inputs, parsed, row in zip(task.flights, missions, rows, strict=True):
            if parsed is not None:
                _fly_one(task, inputs, parsed, row, trajectories)
    return TaskResult(rows, trajectories)


def _input_row(model: ModelName, inputs: FlightInputs, mission: Mission) -> Row:
    wind = mission.wind
    row: Row = {
        "flight_index": inputs.index,
        "model": model,
        "seed": inputs.seed,
        "gain_scale": mission.gain_scale,
        "speed_m_s": mission.law.speed_m_s,
        "turn_gain_rad_per_m": mission.law.turn_gain_rad_per_m,
        "scale_gain_per_s": (
            0.0 if mission.law.scale_term is None else mission.law.scale_term.gain_per_s
        ),
        "wind_north_m_s": 0.0 if wind is None else wind.north_m_s,
        "wind_east_m_s": 0.0 if wind is None else wind.east_m_s,
        "turbulence_severity": (
            0 if wind is None or wind.turbulence is None else wind.turbulence.severity
        ),
        "link_loss_percent": inputs.values.get("link_loss_percent", 0.0),
        "link_delay_ms": inputs.values.get("link_delay_ms", 0.0),
        "initial_poses": json.dumps(
            [
                [float(e), float(n), float(enu_yaw_rad_to_compass_deg(y))]
                for e, n, y in mission.initial.poses
            ]
            if inputs.initial_poses is None
            else [list(p) for p in inputs.initial_poses]
        ),
        "error": "",
        "wall_time_s": float("nan"),
    }
    for column in METRIC_COLUMNS:
        row[column] = float("nan")
    row["converged"] = False
    return row


def _error_row(model: ModelName, inputs: FlightInputs, err: BaseException) -> Row:
    row: Row = dict.fromkeys(COLUMNS, float("nan"))
    row.update(
        flight_index=inputs.index,
        model=model,
        seed=inputs.seed,
        initial_poses=json.dumps(None if inputs.initial_poses is None else inputs.initial_poses),
        converged=False,
        error=_describe(err),
    )
    row.update(inputs.values)
    return row


def _describe(err: BaseException) -> str:
    return f"{type(err).__name__}: {err}".replace("\n", " ")[:500]


def _set_metrics(row: Row, metrics: RunMetrics, wall_s: float) -> None:
    for column in METRIC_COLUMNS:
        if column != "converged":
            value = getattr(metrics, column)
            row[column] = float("nan") if value is None else float(value)
    row["converged"] = metrics.convergence_time_s is not None
    row["wall_time_s"] = wall_s


def _fly_unicycle(
    task: FlightTask,
    missions: list[Mission | None],
    rows: list[Row],
    trajectories: dict[int, Trajectory],
) -> None:
    """The valid flights of a task in batches of simulate_batch (a failing batch: one by one).

    A batch shares one law: flights are grouped by their turn gain and scale term first
    (the gain scale and the speed vary within a batch).

    The law carries the design's gains unscaled and each flight's gain scale multiplies
    them inside simulate_batch, as EdgeGains.scaled does: a flight equals `formation sim`
    of its mission file to the bit (its metrics are taken on the thinned samples).
    """
    groups: dict[tuple[Any, ...], list[tuple[int, Mission]]] = {}
    for k, m in enumerate(missions):
        if m is not None:
            key = (m.law.turn_gain_rad_per_m, m.law.scale_term)
            groups.setdefault(key, []).append((k, m))
    for flying in groups.values():
        _fly_unicycle_group(task, flying, rows, trajectories)


def _fly_unicycle_group(
    task: FlightTask,
    flying: list[tuple[int, Mission]],
    rows: list[Row],
    trajectories: dict[int, Trajectory],
) -> None:
    first = flying[0][1]
    every = 1
    if task.spec.record.sample_step_s is not None:
        every = max(1, round(task.spec.record.sample_step_s / first.step_s))
    samples = round(first.duration_s / first.step_s) // every + 2
    per_batch = max(1, int(BATCH_HISTORY_BYTES // (samples * first.agent_count * 56)))
    for start in range(0, len(flying), per_batch):
        part = flying[start : start + per_batch]
        try:
            batch_rows = [rows[k] for k, _ in part]
            _fly_unicycle_batch(task, [m for _, m in part], batch_rows, every, trajectories)
        except Exception:  # one bad flight must not lose the batch: fly each alone
            for k, mission in part:
                try:
                    _fly_unicycle_batch(task, [mission], [rows[k]], every, trajectories)
                except Exception as err:  # the flight's row records the error
                    rows[k]["error"] = _describe(err)


def _fly_unicycle_batch(
    task: FlightTask,
    missions: list[Mission],
    rows: list[Row],
    every: int,
    trajectories: dict[int, Trajectory],
) -> None:
    started = time.perf_counter()
    first = missions[0]
    distances = None if first.scale_term is None else np.array(first.scale_term.edge_distances_m)
    law = FormationLaw(task.design.gains, first.law, distances)
    result = simulate_batch(
        law,
        first.plan,
        np.stack([m.initial.poses for m in missions]),
        first.duration_s,
        first.step_s,
        gain_scales=[m.gain_scale for m in missions],
        speeds_m_s=[m.law.speed_m_s for m in missions],
        sample_every_steps=every,
        lag=task.spec.lag,
    )
    wall_s = (time.perf_counter() - started) / len(missions)
    for b, (mission, row) in enumerate(zip(missions, rows, strict=True)):
        flight = result.flight(b)
        metrics, _ = mission_run_metrics(
            mission, flight.times_s, flight.poses, flight.commands[..., 0], flight.directions
        )
        _set_metrics(row, metrics, wall_s)
        if task.keep_trajectories:
            trajectories[int(row["flight_index"])] = Trajectory(
                flight.times_s.copy(), flight.poses.copy()
            )


def _fly_one(
    task: FlightTask,
    inputs: FlightInputs,
    mission: Mission,
    row: Row,
    trajectories: dict[int, Trajectory],
) -> None:
    """One JSBSim or in-memory MAVLink flight; its error, if any, goes into its row."""
    started = time.perf_counter()
    try:
        if task.spec.model == "jsbsim":
            metrics, trajectory = _fly_jsbsim(task, inputs, mission)
        else:
            metrics, trajectory = _fly_memory(task, inputs, mission)
    except Exception as err:  # a failed flight is a row with its error
        row["error"] = _describe(err)
        row["wall_time_s"] = time.perf_counter() - started
        return
    _set_metrics(row, metrics, time.perf_counter() - started)
    if task.keep_trajectories:
        trajectories[inputs.index] = trajectory


def _fly_jsbsim(
    task: FlightTask, inputs: FlightInputs, mission: Mission
) -> tuple[RunMetrics, Trajectory]:
    # Imported here: a unicycle study's workers need no JSBSim.
    from closed_loop.runner import fly_mission

    run = fly_mission(mission, task.design, rng=np.random.default_rng(inputs.seed))
    return run.metrics, Trajectory(run.history.times_s, run.history.poses)


def _fly_memory(
    task: FlightTask, inputs: FlightInputs, mission: Mission
) -> tuple[RunMetrics, Trajectory]:
    """The full MAVLink loop in memory, sampled on the simulated clock for the metrics."""
    from closed_loop.mavlink_memory import memory_network
    from closed_loop.mission_fleet import enu_state

    network = memory_network(mission, task.design, seed=inputs.seed)
    assert mission.aircraft is not None  # engine.prepare refuses missions without one
    origin = mission.aircraft.origin
    step_s = task.spec.record.sample_step_s or MEMORY_SAMPLE_STEP_S
    fdm_fleet = network.fleet.fdm_fleet  # type: ignore[attr-defined]
    times: list[float] = []
    poses: list[FloatArray] = []
    speeds: list[FloatArray] = []
    next_sample = [0.0]

    def sample(t_s: float) -> bool:
        if t_s >= next_sample[0] - 1e-9:
            state = fdm_fleet.state()
            enu = enu_state(state, origin)
            times.append(t_s)
            poses.append(np.column_stack([enu.position_m[:, :2], enu.course_rad]))
            speeds.append(np.asarray(state.airspeed_m_s, dtype=float))
            next_sample[0] = t_s + step_s
        return False

    sample(0.0)
    network.run(mission.duration_s, stop=sample)
    t = np.array(times)
    q = np.stack(poses)
    directions, _ = follow_along(mission.plan, q[:, :, :2])
    metrics, _ = mission_run_metrics(mission, t, q, np.stack(speeds), directions)
    return metrics, Trajectory(t, q)

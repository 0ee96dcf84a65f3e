"""Tuning a mission's physical gains (``formation tune``): gain_scale, turn_gain_rad_per_m
and, for the fixed-scale law (9), the scale term's gain_per_s.

The SDP's gains are normalised by the spectral-norm bound, so the gains that fly well
depend on the formation's size and on the airframe. A candidate (a value for each tuned
gain) is flown from K starts (the mission's own and K - 1 seeded random ones in the box of
the mission's starts), on the unicycle with the airframe's measured lags
(guidance.simulator.ActuatorLag) or on JSBSim, with the sweep's machinery
(studies.flights.run_task on studies.engine's executors: a local pool or Dask).

Each flight's cost, in seconds (D: the flight's duration):

- converged and settled: its convergence time (the error stays below 1 % of the size);
- converged but not settled (the error at the end is not below SETTLED_FRACTION, a
  limit cycle inside the band, or the turn rate saturates after convergence): D + time;
- not converged: 2 D + D min(final error fraction, 1);
- failed (an exception): 4 D.

A candidate's objective is the worst cost over its flights: K starts, each flown with
every lag of the airframe (AIRFRAME_LAGS: the nominal and the slow end of the measured
range) on the unicycle-lag model. The search is a coarse
grid, GRID_SPAN below and above each starting value in log space, then a compass search
around the best point, halving the step when no neighbour improves, until the budget of
flights is spent or the step is below MIN_STEP_LOG. Everything is deterministic for a
seed: the starts are drawn from ``default_rng([seed, start])`` and every candidate flies
the same starts (and on JSBSim the same turbulence seeds).
"""

from __future__ import annotations

import itertools
import logging
import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml

from guidance.frames import enu_yaw_rad_to_compass_deg, wrap_angle_rad
from guidance.gain_record import GainDesign
from guidance.metrics import CONVERGENCE_FRACTION, convergence_time_s, fit_formation
from guidance.mission import Mission
from guidance.simulator import ActuatorLag
from studies.engine import Executor, Progress
from studies.errors import StudyError
from studies.flights import FlightInputs, FlightTask, Row, Trajectory, draw_poses
from studies.spec import InitialSpread, RecordSpec, StudySpec

logger = logging.getLogger(__name__)

TuneModel = Literal["unicycle-lag", "jsbsim"]
TUNE_MODELS: tuple[TuneModel, ...] = ("unicycle-lag", "jsbsim")

TUNABLE: tuple[str, ...] = ("gain_scale", "turn_gain_rad_per_m", "scale_gain_per_s")
"""The gains tuned: guidance.gain_scale, guidance.turn_gain_rad_per_m (rad/m) and
guidance.scale_term.gain_per_s (1/s, only for a mission with a scale term)."""

AIRFRAME_LAGS: dict[str, tuple[ActuatorLag, ...]] = {
    # benchmarks/measure_lags.py on JSBSim J3Cub (calm, 400 m MSL): speed-up steps follow
    # the 0.6 m/s^2 ramp (tau behind it <= 0.2 s), slow-down steps lag it by 2.2-3.5 s;
    # turn-rate steps 0 -> 0.05..0.15 rad/s at 25-35 m/s fit tau 0.49-1.06 s (median 0.70).
    # Both ends are flown: gains tuned on the nominal lags alone sat at the edge of
    # stability for a turn-rate lag of 1.0 s, within the measured range (docs/tune.md).
    "J3Cub": (
        ActuatorLag(
            speed_time_constant_s=2.0, turn_rate_time_constant_s=0.7, max_acceleration_m_s2=0.6
        ),
        ActuatorLag(
            speed_time_constant_s=3.5, turn_rate_time_constant_s=1.1, max_acceleration_m_s2=0.6
        ),
    ),
}
"""Measured lags of the autopilot on each aircraft model, for --model unicycle-lag: the
nominal ones and the slow end of the measured range; every candidate flies each."""

GRID_SPAN = 4.0
"""The coarse grid runs from start / GRID_SPAN to start x GRID_SPAN for each gain."""
GRID_SIZES = (7, 5, 3)
"""Points per gain of the coarse grid: the largest whose grid takes at most half the budget."""
MIN_STEP_LOG = math.log(2.0) / 16.0
"""The refinement stops at a step below this in natural-log units (a factor of 1.044)."""
SETTLED_FRACTION = CONVERGENCE_FRACTION / 10.0
"""A converged flight has settled when its final error is below this fraction of the size."""
SATURATION_FRACTION = 0.98
"""A sample whose turn rate is at least this fraction of omega_max counts as saturated."""
SIGNIFICANT_DIGITS = 4
"""Candidate gains are rounded to this many significant digits (as the mission writes them)."""
SAMPLE_STEP_S = 0.5
"""Sampling of the unicycle flights' trajectories, s (JSBSim keeps its guidance rate)."""


class TuneError(StudyError):
    """A tuning setting is invalid; the message names the flag or the mission's key."""


@dataclass(frozen=True)
class TuneSettings:
    """How to tune."""

    model: TuneModel
    """unicycle-lag (guidance.simulator with ``lag``) or jsbsim (closed_loop.runner)."""
    budget_flights: int
    """Most flights the search may fly (each candidate costs ``starts`` flights)."""
    starts: int
    """K: starts per candidate, the mission's own and K - 1 random ones."""
    seed: int
    """Seed of the random starts (start k: default_rng([seed, k]))."""
    lags: tuple[ActuatorLag, ...] = ()
    """The unicycle-lag model's lags, each flown from every start (empty for jsbsim)."""

    @property
    def flights_per_candidate(self) -> int:
        """K starts times the lags flown (one for JSBSim)."""
        return self.starts * max(1, len(self.lags))


@dataclass(frozen=True)
class FlightScore:
    """How one flight of a candidate went."""

    cost_s: float
    """The flight's cost (the module docstring), s."""
    convergence_time_s: float | None
    """When the error fell below 1 % of the size for good; None if it did not."""
    settled: bool
    """Converged, final error below SETTLED_FRACTION, no turn-rate saturation after."""
    final_error_fraction: float
    """Formation error at the end as a fraction of the size (nan if it failed)."""
    overshoot: float
    """Largest rebound of the error above its lowest value so far, after it first entered
    the 1 % band, in units of the band (0: it only fell; nan: it never entered)."""
    saturated_fraction: float
    """Fraction of the agents' samples flown at the turn-rate limit."""
    error: str = ""
    """The exception of a failed flight."""


@dataclass(frozen=True, eq=False)
class Evaluation:
    """A candidate and how its flights went."""

    index: int
    """Order of evaluation, from 0 (0 is the mission's own gains)."""
    phase: str
    """grid or refine."""
    gains: dict[str, float]
    """Value of each tuned gain (keys of TUNABLE)."""
    objective_s: float
    """The worst flight cost, s (lower is better)."""
    scores: tuple[FlightScore, ...] = field(default_factory=tuple)

    @property
    def converged_fraction(self) -> float:
        """Fraction of the flights that converged (nan without flights)."""
        if not self.scores:
            return math.nan
        return sum(s.convergence_time_s is not None for s in self.scores) / len(self.scores)

    @property
    def settled_fraction(self) -> float:
        """Fraction of the flights that converged and settled."""
        if not self.scores:
            return math.nan
        return sum(s.settled for s in self.scores) / len(self.scores)

    def convergence_times_s(self) -> list[float]:
        """Convergence times of the converged flights, s."""
        return [s.convergence_time_s for s in self.scores if s.convergence_time_s is not None]

    @property
    def median_convergence_s(self) -> float:
        times = self.convergence_times_s()
        return float(np.median(times)) if times else math.nan

    @property
    def worst_convergence_s(self) -> float:
        """Slowest convergence; inf if some flight did not converge."""
        times = self.convergence_times_s()
        if len(times) < len(self.scores):
            return math.inf
        return max(times) if times else math.nan

    @property
    def max_overshoot(self) -> float:
        values = [s.overshoot for s in self.scores if math.isfinite(s.overshoot)]
        return max(values) if values else math.nan

    @property
    def max_saturated_fraction(self) -> float:
        values = [s.saturated_fraction for s in self.scores if math.isfinite(s.saturated_fraction)]
        return max(values) if values else math.nan


Evaluator = Callable[[list[dict[str, float]], str], list[Evaluation]]
"""Flies candidates (in order) in one round, for a phase; their evaluations, in order."""


# ---------------------------------------------------------------- the search (pure)


def tuned_names(mission: Mission) -> tuple[str, ...]:
    """The gains tuned for ``mission``: the scale gain only where there is a scale term."""
    return TUNABLE if mission.scale_term is not None else TUNABLE[:2]


def mission_gains(mission: Mission) -> dict[str, float]:
    """The mission's own values of the gains ``tuned_names`` lists."""
    gains = {
        "gain_scale": float(mission.gain_scale),
        "turn_gain_rad_per_m": float(mission.law.turn_gain_rad_per_m),
    }
    if mission.scale_term is not None:
        gains["scale_gain_per_s"] = float(mission.scale_term.term.gain_per_s)
    return gains


def grid_size(budget_candidates: int, dimensions: int) -> int:
    """Points per gain of the coarse grid (TuneError if even 3 per gain do not fit)."""
    for size in GRID_SIZES:
        if size**dimensions <= budget_candidates // 2:
            return size
    if 3**dimensions <= budget_candidates:
        return 3
    raise TuneError(
        f"--budget: room for {budget_candidates} candidates, and the coarse grid needs "
        f"3^{dimensions} = {3**dimensions}"
    )


def minimum_budget_flights(dimensions: int, flights_per_candidate: int) -> int:
    """The smallest --budget that holds the coarsest grid: 3^d candidates x their flights."""
    return int(3**dimensions * flights_per_candidate)


def _rounded(value: float) -> float:
    return float(f"{value:.{SIGNIFICANT_DIGITS}g}")


def search(
    start: dict[str, float], budget_candidates: int, evaluate: Evaluator
) -> list[Evaluation]:
    """Coarse log grid around ``start``, then a compass search with step halving.

    ``start`` maps each tuned gain to its starting (positive) value; at most
    ``budget_candidates`` candidates are flown, the first being ``start`` itself. Returns
    every evaluation in order. Deterministic: ties keep the earlier point.
    """
    names = tuple(start)
    d = len(names)
    if d == 0 or any(not (math.isfinite(v) and v > 0) for v in start.values()):
        raise TuneError(f"the starting gains must be positive and finite, got {start}")
    size = grid_size(budget_candidates, d)
    offsets = np.linspace(-math.log(GRID_SPAN), math.log(GRID_SPAN), size)
    centre = (0.0,) * d
    grid = [centre] + [p for p in itertools.product(offsets.tolist(), repeat=d) if any(p)]
    evaluations: list[Evaluation] = []
    seen: dict[tuple[float, ...], Evaluation] = {}

    def key(point: Sequence[float]) -> tuple[float, ...]:
        return tuple(round(x, 9) for x in point)

    def gains_at(point: Sequence[float]) -> dict[str, float]:
        return {n: _rounded(start[n] * math.exp(x)) for n, x in zip(names, point, strict=True)}

    def fly(points: list[tuple[float, ...]], phase: str) -> None:
        results = evaluate([gains_at(p) for p in points], phase)
        for point, result in zip(points, results, strict=True):
            evaluation = Evaluation(
                len(evaluations), phase, result.gains, result.objective_s, result.scores
            )
            evaluations.append(evaluation)
            seen[key(point)] = evaluation

    fly(grid, "grid")
    best_point = min(grid, key=lambda p: (seen[key(p)].objective_s, seen[key(p)].index))
    step = float(offsets[1] - offsets[0]) / 2.0
    while step >= MIN_STEP_LOG and len(evaluations) < budget_candidates:
        neighbours = []
        for axis, sign in itertools.product(range(d), (1.0, -1.0)):
            point = tuple(x + (sign * step if k == axis else 0.0) for k, x in enumerate(best_point))
            if key(point) not in seen:
                neighbours.append(point)
        neighbours = neighbours[: budget_candidates - len(evaluations)]
        if neighbours:
            fly(neighbours, "refine")
        best_here = min(neighbours, key=lambda p: seen[key(p)].objective_s, default=None)
        if (
            best_here is not None
            and seen[key(best_here)].objective_s < seen[key(best_point)].objective_s
        ):
            best_point = best_here
        else:
            step /= 2.0
    return evaluations


def best(evaluations: Sequence[Evaluation]) -> Evaluation:
    """The lowest objective (the earliest of equals)."""
    return min(evaluations, key=lambda e: (e.objective_s, e.index))


# ---------------------------------------------------------------- flights and scores


def score_flight(
    mission: Mission, row: Row, trajectory: Trajectory | None, duration_s: float
) -> FlightScore:
    """A flight's score from its row and its sampled poses (the module docstring)."""
    if row.get("error") or trajectory is None:
        return FlightScore(4.0 * duration_s, None, False, math.nan, math.nan, math.nan,
                           str(row.get("error") or "no trajectory"))  # fmt: skip
    t = trajectory.times_s
    poses = trajectory.poses
    fit = fit_formation(poses[..., :2], mission.formation, mission.scale_term is None)
    relative = fit.relative_error
    converged_at = convergence_time_s(t, relative)
    final = float(relative[-1])
    inside = np.flatnonzero(relative < CONVERGENCE_FRACTION)
    overshoot = math.nan
    if inside.size:
        after_entry = relative[inside[0] :]
        rebound = after_entry - np.minimum.accumulate(after_entry)
        overshoot = float(np.max(rebound) / CONVERGENCE_FRACTION)
    saturated = np.zeros((max(t.size - 1, 0), mission.agent_count), dtype=bool)
    if t.size > 1:
        rate = wrap_angle_rad(np.diff(poses[..., 2], axis=0)) / np.diff(t)[:, None]
        saturated = np.abs(rate) >= SATURATION_FRACTION * mission.law.limits.omega_max_rad_s
    saturated_fraction = float(np.mean(saturated)) if saturated.size else 0.0
    if converged_at is None:
        cost = 2.0 * duration_s + duration_s * min(final, 1.0)
        return FlightScore(cost, None, False, final, overshoot, saturated_fraction)
    after = t[1:] > converged_at
    saturated_after = bool(np.any(saturated[after])) if saturated.size else False
    settled = final < SETTLED_FRACTION and not saturated_after
    cost = converged_at if settled else duration_s + converged_at
    return FlightScore(cost, converged_at, settled, final, overshoot, saturated_fraction)


def random_starts(mission: Mission, starts: int, seed: int, source: str) -> list[Any]:
    """K initial poses: None (the mission's own), then K - 1 drawn in the box of its starts.

    Drawn positions are uniform in the bounding box of the mission's initial positions,
    headings uniform between its smallest and largest initial compass heading (30 deg
    either side if they are all equal), no two agents closer than half the closest pair
    of the mission's start.
    """
    poses = mission.initial.poses
    east, north = poses[:, 0], poses[:, 1]
    heading = np.asarray(enu_yaw_rad_to_compass_deg(poses[:, 2]), dtype=float)
    low, high = float(np.min(heading)), float(np.max(heading))
    if high - low < 1e-6:
        low, high = low - 30.0, high + 30.0
    gaps = poses[:, None, :2] - poses[None, :, :2]
    distances = np.hypot(gaps[..., 0], gaps[..., 1])
    closest = float(np.min(distances[np.triu_indices(mission.agent_count, 1)]))
    spread = InitialSpread(
        east_m=(float(east.min()), float(east.max()) + 1e-6),
        north_m=(float(north.min()), float(north.max()) + 1e-6),
        heading_deg=(low, high),
        min_separation_m=0.5 * closest,
    )
    spec = _spec(mission, source, "unicycle", starts, seed, None)
    out: list[Any] = [None]
    for k in range(1, starts):
        out.append(draw_poses(spec, spread, mission.agent_count, np.random.default_rng([seed, k])))
    return out


def _spec(
    mission: Mission,
    source: str,
    model: Literal["unicycle", "jsbsim"],
    per_task: int,
    seed: int,
    lag: ActuatorLag | None,
) -> StudySpec:
    return StudySpec(
        name=f"tune-{mission.name}",
        source=source,
        mission_path=Path(source),
        model=model,
        flights=1,
        seed=seed,
        flights_per_task=per_task,
        duration_s=None,
        initial=None,
        parameters={},
        record=RecordSpec(SAMPLE_STEP_S, False, False),
        content_hash="",
        lag=lag,
    )


class Tuner:
    """Flies candidates from the same K starts on an executor, counting the flights."""

    def __init__(
        self,
        mission: Mission,
        mission_data: dict[str, Any],
        design: GainDesign,
        settings: TuneSettings,
        executor: Executor,
        progress: Progress | None = None,
    ) -> None:
        self.mission = mission
        self.mission_data = mission_data
        self.design = design
        self.settings = settings
        self.executor = executor
        self.progress = progress
        self.model: Literal["unicycle", "jsbsim"] = (
            "unicycle" if settings.model == "unicycle-lag" else "jsbsim"
        )
        lags: tuple[ActuatorLag | None, ...] = settings.lags if settings.lags else (None,)
        self.specs = [
            _spec(mission, mission.source, self.model, settings.starts, settings.seed, lag)
            for lag in lags
        ]
        self.starts = random_starts(mission, settings.starts, settings.seed, mission.source)
        # The same turbulence / noise seed for start k in every candidate.
        self.seeds = [
            int(np.random.default_rng([settings.seed, k, 1]).integers(2**31 - 1))
            for k in range(settings.starts)
        ]
        self.flown = 0

    def evaluate(self, candidates: list[dict[str, float]], phase: str) -> list[Evaluation]:
        """Fly every candidate from every start (with every lag) in one round of tasks."""
        k_starts = self.settings.starts
        per_candidate = k_starts * len(self.specs)
        tasks: list[FlightTask] = []
        index = self.flown
        for gains in candidates:
            for spec in self.specs:
                flights = []
                for k in range(k_starts):
                    flights.append(FlightInputs(index, self.seeds[k], self.starts[k], dict(gains)))
                    index += 1
                if self.model == "unicycle":
                    tasks.append(
                        FlightTask(spec, self.mission_data, self.design, tuple(flights), True)
                    )
                else:
                    tasks.extend(
                        FlightTask(spec, self.mission_data, self.design, (f,), True)
                        for f in flights
                    )
        rows: dict[int, Row] = {}
        trajectories: dict[int, Trajectory] = {}
        for result in self.executor.results(tasks):
            for row in result.rows:
                rows[int(row["flight_index"])] = row
            trajectories.update(result.trajectories)
            if self.progress is not None:
                self.progress.update(result.rows)
        evaluations = []
        duration = self.mission.duration_s
        for c, gains in enumerate(candidates):
            first = self.flown + c * per_candidate
            scores = tuple(
                score_flight(self.mission, rows[i], trajectories.get(i), duration)
                for i in range(first, first + per_candidate)
            )
            objective = max(s.cost_s for s in scores)
            evaluations.append(Evaluation(-1, phase, dict(gains), objective, scores))
        self.flown = index
        return evaluations


# ---------------------------------------------------------------- the tuned mission


_KEY_LINE = r"^(?P<head>\s+{key}:\s*)(?P<value>[^\s#,}}]+)(?P<tail>.*)$"


def tuned_mission_text(
    text: str, data: dict[str, Any], gains: dict[str, float], header: str
) -> tuple[str, bool]:
    """The mission file's text with the tuned gains written in; True if its comments and
    layout were kept (a line edit of the guidance section), False if it had to be written
    anew from its data (yaml.safe_dump: the comments are lost). ``header`` (comment lines)
    goes first."""
    expected = _tuned_data(data, gains)
    edited = _edit_lines(text, gains)
    if edited is not None:
        try:
            if yaml.safe_load(edited) == expected:
                return header + edited, True
        except yaml.YAMLError:
            pass
    return header + yaml.safe_dump(expected, sort_keys=False, width=100), False


def _tuned_data(data: dict[str, Any], gains: dict[str, float]) -> dict[str, Any]:
    out = yaml.safe_load(yaml.safe_dump(data))
    guidance = out["guidance"]
    guidance["gain_scale"] = gains["gain_scale"]
    guidance["turn_gain_rad_per_m"] = gains["turn_gain_rad_per_m"]
    if "scale_gain_per_s" in gains:
        guidance["scale_term"]["gain_per_s"] = gains["scale_gain_per_s"]
    return dict(out)


def _edit_lines(text: str, gains: dict[str, float]) -> str | None:
    lines = text.splitlines(keepends=True)
    start = next(
        (k for k, line in enumerate(lines) if re.match(r"^guidance:\s*(#.*)?$", line)), None
    )
    if start is None:
        return None
    end = next(
        (k for k in range(start + 1, len(lines)) if re.match(r"^[A-Za-z_]", lines[k])), len(lines)
    )
    keys = {"gain_scale": "gain_scale", "turn_gain_rad_per_m": "turn_gain_rad_per_m",
            "scale_gain_per_s": "gain_per_s"}  # fmt: skip
    gain_scale_line = None
    for name, value in gains.items():
        pattern = re.compile(_KEY_LINE.format(key=keys[name]))
        found = False
        for k in range(start + 1, end):
            match = pattern.match(lines[k].rstrip("\n"))
            if match is None:
                continue
            newline = "\n" if lines[k].endswith("\n") else ""
            lines[k] = f"{match['head']}{value:.{SIGNIFICANT_DIGITS}g}{match['tail']}{newline}"
            found = True
            if name == "gain_scale":
                gain_scale_line = k
            break
        if not found and name == "turn_gain_rad_per_m" and gain_scale_line is not None:
            indent = re.match(r"^\s+", lines[gain_scale_line])
            lines.insert(
                gain_scale_line + 1,
                f"{indent[0] if indent else '  '}turn_gain_rad_per_m: "
                f"{value:.{SIGNIFICANT_DIGITS}g}\n",
            )
            end += 1
        elif not found:
            return None
    return "".join(lines)

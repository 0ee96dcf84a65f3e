"""formation tune's pieces: the search on objectives with known optima, the flight score,
the tuned mission's text, a tiny tune that mends deliberately bad gains, and sweeps that
vary the turn gain (flights of several laws in one task)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from study_files import MISSIONS_DIR, study_data, write_study

from guidance.gain_cache import designed_gains
from guidance.mission import load_mission, parse_mission
from studies.engine import SerialExecutor, prepare, tasks_for
from studies.flights import FlightTask, Trajectory, run_task
from studies.spec import load_study
from studies.tune import (
    AIRFRAME_LAGS,
    MIN_STEP_LOG,
    Evaluation,
    TuneError,
    Tuner,
    TuneSettings,
    best,
    grid_size,
    score_flight,
    search,
    tuned_mission_text,
)

J3CUB_TRIANGLE = MISSIONS_DIR / "j3cub-triangle.yaml"


def _quadratic(optimum: dict[str, float]) -> tuple[list[dict[str, float]], object]:
    """An evaluator whose objective is a quadratic bowl in log space around ``optimum``."""
    calls: list[dict[str, float]] = []

    def evaluate(candidates: list[dict[str, float]], phase: str) -> list[Evaluation]:
        out = []
        for gains in candidates:
            calls.append(gains)
            value = sum(math.log(gains[k] / optimum[k]) ** 2 for k in gains) + 1.0
            out.append(Evaluation(-1, phase, gains, value))
        return out

    return calls, evaluate


@pytest.mark.parametrize(
    "optimum",
    [
        {"gain_scale": 0.03, "turn_gain_rad_per_m": 0.05},  # inside the grid, off its points
        {"gain_scale": 1.5, "turn_gain_rad_per_m": 0.02},  # beyond the grid's span (x 4)
        {"gain_scale": 0.1, "turn_gain_rad_per_m": 0.01, "scale_gain_per_s": 0.004},
    ],
)
def test_search_finds_a_known_optimum_within_budget(optimum: dict[str, float]) -> None:
    start = {"gain_scale": 0.08, "turn_gain_rad_per_m": 0.02, "scale_gain_per_s": 0.002}
    start = {k: start[k] for k in optimum}
    calls, evaluate = _quadratic(optimum)
    evaluations = search(start, 200, evaluate)  # type: ignore[arg-type]
    assert len(calls) <= 200
    assert evaluations[0].gains == start  # the mission's own gains come first
    found = best(evaluations).gains
    for k, value in optimum.items():
        # Within the final step's resolution, and the 4 significant digits.
        assert abs(math.log(found[k] / value)) <= 2 * MIN_STEP_LOG, (k, found[k], value)


def test_search_is_deterministic_and_keeps_its_budget() -> None:
    start = {"gain_scale": 0.08, "turn_gain_rad_per_m": 0.02}
    first_calls, first = _quadratic({"gain_scale": 0.5, "turn_gain_rad_per_m": 0.003})
    second_calls, second = _quadratic({"gain_scale": 0.5, "turn_gain_rad_per_m": 0.003})
    search(start, 13, first)  # type: ignore[arg-type]
    search(start, 13, second)  # type: ignore[arg-type]
    assert first_calls == second_calls
    assert len(first_calls) == 13  # 3 x 3 grid, then 4 refinements


def test_grid_needs_room() -> None:
    assert grid_size(400 // 8, 2) == 5
    assert grid_size(9, 2) == 3
    with pytest.raises(TuneError, match="--budget"):
        grid_size(8, 2)


def _trajectory(errors: np.ndarray, turn_rate: float = 0.0) -> Trajectory:
    """Poses of the mission's formation with agent 0 pushed off by an error sequence."""
    mission = load_mission(J3CUB_TRIANGLE)
    formation = mission.formation.positions_m
    t = np.arange(errors.size, dtype=float)
    poses = np.zeros((t.size, mission.agent_count, 3))
    poses[..., :2] = formation[None]
    size = mission.formation.size_m()
    # Moving one agent by d moves the fitted residual by roughly d; the score is read from
    # the fit, so push until the fitted relative error matches (monotone in d).
    poses[:, 0, 0] += errors * size * 2.0
    poses[..., 2] = turn_rate * t[:, None]
    return Trajectory(t, poses)


def test_score_penalises_unsettled_and_unconverged_flights() -> None:
    mission = load_mission(J3CUB_TRIANGLE)
    row = {"error": ""}
    decaying = _trajectory(0.2 * np.exp(-np.arange(300) / 10.0))
    settled = score_flight(mission, row, decaying, 300.0)
    assert settled.settled and settled.cost_s == settled.convergence_time_s < 100
    assert settled.overshoot == 0.0
    # Converges (below 1 %) but holds a residual of about 0.25 %: a limit cycle in the band.
    residual = _trajectory(np.maximum(0.2 * np.exp(-np.arange(300) / 10.0), 0.004))
    stuck = score_flight(mission, row, residual, 300.0)
    assert stuck.convergence_time_s is not None and not stuck.settled
    assert stuck.cost_s == 300.0 + stuck.convergence_time_s
    # Oscillates out of the band: never converges, costs more than any converged flight.
    ringing = _trajectory(
        0.2 * np.exp(-np.arange(300) / 10.0) + 0.05 * np.abs(np.sin(np.arange(300) / 3.0))
    )
    bad = score_flight(mission, row, ringing, 300.0)
    assert bad.convergence_time_s is None and bad.cost_s > 600.0
    assert bad.overshoot > 1.0
    # Saturated turn rate after convergence (circling at omega_max in formation).
    circling = _trajectory(
        0.2 * np.exp(-np.arange(300) / 10.0), turn_rate=mission.law.limits.omega_max_rad_s
    )
    assert not score_flight(mission, row, circling, 300.0).settled
    failed = score_flight(mission, {"error": "RuntimeError: boom"}, None, 300.0)
    assert failed.cost_s == 1200.0 and failed.error


def test_tuned_text_changes_only_the_gains_and_keeps_comments() -> None:
    for name in ("j3cub-triangle", "j3cub-triangle-fixed-scale", "triangle"):
        path = MISSIONS_DIR / f"{name}.yaml"
        text = path.read_text(encoding="utf-8")
        data = yaml.safe_load(text)
        gains = {"gain_scale": 0.1234, "turn_gain_rad_per_m": 0.0321}
        if isinstance(data["guidance"]["scale_term"], dict):
            gains["scale_gain_per_s"] = 0.00456
        tuned, kept = tuned_mission_text(text, data, gains, "# tuned\n")
        assert kept, name
        assert tuned.startswith("# tuned\n")
        # Every comment line of the original is still there.
        comments = [line for line in text.splitlines() if line.lstrip().startswith("#")]
        assert all(c in tuned.splitlines() for c in comments)
        new = yaml.safe_load(tuned)
        expected = yaml.safe_load(text)
        expected["guidance"]["gain_scale"] = 0.1234
        expected["guidance"]["turn_gain_rad_per_m"] = 0.0321  # inserted where absent
        if "scale_gain_per_s" in gains:
            expected["guidance"]["scale_term"]["gain_per_s"] = 0.00456
        assert new == expected
        parse_mission(new, name)


def test_a_tiny_tune_mends_bad_gains_and_writes_a_loadable_mission(tmp_path: Path) -> None:
    data = yaml.safe_load(J3CUB_TRIANGLE.read_text(encoding="utf-8"))
    data["guidance"]["gain_scale"] = 0.01  # 8 x too soft: does not converge in 150 s
    data["simulation"]["duration_s"] = 150.0
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    mission = load_mission(path)
    design = designed_gains(mission, tmp_path / "gains")
    settings = TuneSettings("unicycle-lag", 12, 1, 3, AIRFRAME_LAGS["J3Cub"][:1])

    def run() -> list[Evaluation]:
        tuner = Tuner(mission, data, design, settings, SerialExecutor())
        evaluations = search({"gain_scale": 0.01, "turn_gain_rad_per_m": 0.02}, 12, tuner.evaluate)
        assert tuner.flown == len(evaluations) <= 12
        return evaluations

    evaluations = run()
    before, after = evaluations[0], best(evaluations)
    assert before.converged_fraction < 1.0
    assert after.objective_s < before.objective_s
    assert after.settled_fraction == 1.0 and after.gains["gain_scale"] > 0.01
    again = run()  # deterministic for a seed
    assert [e.objective_s for e in again] == [e.objective_s for e in evaluations]
    text, kept = tuned_mission_text(path.read_text(encoding="utf-8"), data, after.gains, "")
    assert kept
    out = tmp_path / "tuned.yaml"
    out.write_text(text, encoding="utf-8")
    tuned = load_mission(out)
    assert tuned.gain_scale == after.gains["gain_scale"]
    assert tuned.law.turn_gain_rad_per_m == after.gains["turn_gain_rad_per_m"]


def test_a_task_of_several_turn_gains_flies_each_with_its_own(tmp_path: Path) -> None:
    """Batching a unicycle task's flights with its first flight's law (as the sweep did when
    no law parameter could vary) flies every turn gain with the first one: fails so."""
    data = study_data(
        flights=4,
        flights_per_task=4,
        duration_s=20.0,
        parameters={"turn_gain_rad_per_m": {"values": [0.3, 3.0]}},
    )
    spec = load_study(write_study(tmp_path, data))
    prepared = prepare(spec, tmp_path / "gains")
    together = run_task(tasks_for(prepared, list(range(4)))[0]).rows
    gains = [r["turn_gain_rad_per_m"] for r in together]
    assert sorted(set(gains)) == [0.3, 3.0]
    for k, row in enumerate(together):
        one = tasks_for(prepared, [k])[0]
        alone = run_task(FlightTask(one.spec, one.mission_data, one.design, one.flights)).rows[0]
        assert alone["formation_error_m"] == row["formation_error_m"]
        assert alone["turn_gain_rad_per_m"] == row["turn_gain_rad_per_m"]


def test_scale_gain_needs_a_scale_term(tmp_path: Path) -> None:
    data = study_data(parameters={"scale_gain_per_s": {"range": [0.1, 1.0]}})
    spec = load_study(write_study(tmp_path, data))
    with pytest.raises(ValueError, match=r"parameters\.scale_gain_per_s"):
        prepare(spec, tmp_path / "gains")


def test_a_study_lag_is_for_the_unicycle_only(tmp_path: Path) -> None:
    lag = {"speed_time_constant_s": 2.0, "turn_rate_time_constant_s": 0.7}
    spec = load_study(write_study(tmp_path, study_data(lag=lag)))
    assert spec.lag is not None and spec.lag.turn_rate_time_constant_s == 0.7
    bad = study_data(lag={"speed_time_constant_s": 2.0, "turn_rate_time_constant": 0.7})
    with pytest.raises(ValueError, match=r"lag\.turn_rate_time_constant"):
        load_study(write_study(tmp_path, bad))
    with pytest.raises(ValueError, match="lag: only the unicycle"):
        load_study(write_study(tmp_path, study_data(model="jsbsim", lag=lag)))

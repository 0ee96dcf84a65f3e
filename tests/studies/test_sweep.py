"""Studies flown end to end: rows per flight, failures as rows, resume, the command line."""

from __future__ import annotations

import socket
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from study_files import MISSIONS_DIR, study_data, write_study

import studies.flights
from formation_cli.main import main
from guidance.gain_cache import designed_gains
from guidance.kinematic_run import run_kinematic
from guidance.mission import load_mission
from studies.engine import (
    PreparedStudy,
    ResultStore,
    SerialExecutor,
    flight_mission_yaml,
    prepare,
    read_table,
    run_study,
)
from studies.flights import FlightTask, TaskResult
from studies.spec import load_study


@pytest.fixture
def tiny_study(tmp_path: Path) -> Path:
    """The study file of study_data()."""
    return write_study(tmp_path, study_data())


def _prepared(path: Path, cache: Path) -> PreparedStudy:
    return prepare(load_study(path), cache)


def test_every_flight_is_a_row_and_its_mission_reproduces_it(
    tiny_study: Path, tmp_path: Path
) -> None:
    prepared = _prepared(tiny_study, tmp_path / "gains")
    run = run_study(prepared, ResultStore(tmp_path / "out", prepared.spec), SerialExecutor())
    assert [r["flight_index"] for r in run.rows] == list(range(6))
    assert all(r["error"] == "" for r in run.rows)
    assert all(r["converged"] for r in run.rows)
    # Flight 4's mission file, flown by `formation sim`'s code, gives the same final poses.
    mission_file = tmp_path / "flight4.yaml"
    mission_file.write_text(flight_mission_yaml(prepared, 4), encoding="utf-8")
    mission = load_mission(mission_file)
    alone = run_kinematic(mission, designed_gains(mission, tmp_path / "gains"))
    row = run.rows[4]
    assert mission.gain_scale == row["gain_scale"]
    assert alone.metrics.formation_error_fraction == row["formation_error_fraction"]


def test_a_failing_flight_is_a_row_with_its_error(
    tiny_study: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    real = studies.flights.simulate_batch

    def fails_above_1_5(*args: object, **kwargs: object):  # type: ignore[no-untyped-def]
        if np.max(np.asarray(kwargs["gain_scales"])) > 1.5:
            raise FloatingPointError("gain scale too high for this test")
        return real(*args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(studies.flights, "simulate_batch", fails_above_1_5)
    prepared = _prepared(tiny_study, tmp_path / "gains")
    run = run_study(prepared, ResultStore(tmp_path / "out", prepared.spec), SerialExecutor())
    assert len(run.rows) == 6
    failed = [r for r in run.rows if r["error"]]
    flew = [r for r in run.rows if not r["error"]]
    assert failed and flew
    assert all(r["gain_scale"] > 1.5 for r in failed)
    assert all("FloatingPointError: gain scale too high" in r["error"] for r in failed)
    assert all(r["converged"] for r in flew)


class _InterruptAfter(SerialExecutor):
    """Runs ``tasks`` tasks, then behaves as if Ctrl-C was pressed."""

    def __init__(self, tasks: int) -> None:
        self.tasks = tasks

    def results(self, tasks: list[FlightTask]) -> Iterator[TaskResult]:
        for k, result in enumerate(super().results(tasks)):
            if k == self.tasks:
                raise KeyboardInterrupt
            yield result


def test_an_interrupted_study_resumes_where_it_stopped(tiny_study: Path, tmp_path: Path) -> None:
    prepared = _prepared(tiny_study, tmp_path / "gains")
    out = tmp_path / "out"
    first = run_study(prepared, ResultStore(out, prepared.spec), _InterruptAfter(2))
    assert first.interrupted
    assert [r["flight_index"] for r in first.rows] == [0, 1, 2, 3]
    second = run_study(prepared, ResultStore(out, prepared.spec), SerialExecutor())
    assert not second.interrupted and second.flown == 2
    whole = run_study(prepared, ResultStore(tmp_path / "whole", prepared.spec), SerialExecutor())
    assert second.rows == [
        {**r, "wall_time_s": s["wall_time_s"]} for r, s in zip(whole.rows, second.rows, strict=True)
    ]


def test_an_edited_study_does_not_resume_into_old_results(tmp_path: Path) -> None:
    out = tmp_path / "out"
    ResultStore(out, load_study(write_study(tmp_path, study_data())))
    edited = load_study(write_study(tmp_path, study_data(flights=7)))
    with pytest.raises(ValueError, match="another study"):
        ResultStore(out, edited)
    ResultStore(out, edited, fresh=True)


def test_sweep_command_writes_table_summary_figures(tmp_path: Path) -> None:
    path = write_study(
        tmp_path, study_data(record={"sample_step_s": 0.5, "worst_flight_figure": True})
    )
    out = tmp_path / "out"
    status = main(
        ["sweep", str(path), "--workers", "0", "--out", str(out), "--cache-dir", str(tmp_path)]
    )
    assert status == 0
    rows = read_table(out / "flights.csv")
    assert len(rows) == 6
    for name in ("summary.json", "convergence_times.png", "success_rates.png", "worst_flight.png"):
        assert (out / name).stat().st_size > 0


def test_sweep_command_refuses_bad_input_before_flying(tmp_path: Path) -> None:
    path = write_study(tmp_path, study_data(model="jsbsim", parameters={}))
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--workers", "0", "--out", str(out)]) == 2
    assert not out.exists()


def test_sweep_command_refuses_an_unreachable_scheduler_before_flying(tmp_path: Path) -> None:
    with socket.socket() as s:  # a free port with nothing listening on it
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    path = write_study(tmp_path, study_data())
    out = tmp_path / "out"
    assert (
        main(["sweep", str(path), "--scheduler", f"tcp://127.0.0.1:{port}", "--out", str(out)]) == 2
    )
    assert not out.exists()


@pytest.mark.slow
@pytest.mark.parametrize("model", ["jsbsim", "memory"])
def test_aircraft_models_fly_their_parameters(tmp_path: Path, model: str) -> None:
    parameters: dict[str, object] = {
        "gain_scale": {"range": [0.06, 0.1]},
        "wind_east_m_s": {"range": [0.0, 5.0]},
        "turbulence_severity": {"values": [3]},
    }
    if model == "memory":
        parameters |= {"link_loss_percent": {"values": [20.0]}, "link_delay_ms": {"values": [50]}}
    data = study_data(
        mission=str(MISSIONS_DIR / "j3cub-triangle.yaml"),
        model=model,
        flights=1,
        duration_s=3.0,
        parameters=parameters,
    )
    prepared = _prepared(write_study(tmp_path, data), tmp_path / "gains")
    run = run_study(prepared, ResultStore(tmp_path / "out", prepared.spec), SerialExecutor())
    (row,) = run.rows
    assert row["error"] == ""
    assert row["turbulence_severity"] == 3
    assert 0.0 <= row["wind_east_m_s"] < 5.0
    assert row["duration_s"] == pytest.approx(3.0, abs=0.11)
    assert np.isfinite(row["formation_error_fraction"])
    if model == "memory":
        assert (row["link_loss_percent"], row["link_delay_ms"]) == (20.0, 50.0)

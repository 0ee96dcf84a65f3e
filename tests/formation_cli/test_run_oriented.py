"""Oriented formations over MAVLink: `formation run --network memory --profile ardupilot`.

The node gets the orientation term through the mission (its law and its share of q*),
so the flight holds R(p) q* on the aircraft's own telemetry; `formation replay` of each
guide's log then reproduces every command exactly (the run is deterministic).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from formation_cli.flight_evaluation import evaluate_flight, find_flight_logs
from formation_cli.main import main
from guidance.metrics import fit_formation, orientation_error_rad
from guidance.mission import load_mission
from mavlink_bridge.logs.flight_log import decode_flight_log

REPO = Path(__file__).resolve().parents[2]
CACHE = REPO / ".formation-cache" / "gains"
ORIENTED = REPO / "missions" / "j3cub-triangle-oriented.yaml"
ROUTE = REPO / "missions" / "j3cub-triangle-oriented-route.yaml"
FILLET = REPO / "missions" / "j3cub-triangle-oriented-route-fillet.yaml"
SHAPES = REPO / "missions" / "j3cub-triangle-shapes.yaml"


def _run(tmp_path: Path, mission: Path, *extra: str) -> Path:
    runs = tmp_path / "runs"
    argv = ["--log-level", "WARNING", "run", str(mission), "--network", "memory"]
    argv += ["--profile", "ardupilot", "--runs-dir", str(runs), "--cache-dir", str(CACHE)]
    status = main([*argv, *extra])
    out = sorted(runs.iterdir())[-1]
    assert (out / "metrics.json").exists()
    assert status in (0, 1)
    return out


def _orientation_deg(out: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(T,) times, orientation error (deg) and relative formation error of a run's logs."""
    tlogs, mission_path = find_flight_logs([out])
    assert mission_path is not None
    mission = load_mission(mission_path)
    report = evaluate_flight(decode_flight_log(tlogs), mission)
    s = report.series
    error = orientation_error_rad(s.poses[..., :2], mission.formation, s.directions)
    return s.times_s, np.rad2deg(error), report.fit.relative_error


def _replays_exactly(out: Path, agents: int, capsys: pytest.CaptureFixture[str]) -> None:
    for agent in range(agents):
        argv = ["--log-level", "WARNING", "replay", str(out / "tlogs" / f"guide-agent{agent}.tlog")]
        argv += ["--mission", str(out / "mission.yaml"), "--agent", str(agent)]
        assert main([*argv, "--cache-dir", str(CACHE)]) == 0
        line = next(x for x in capsys.readouterr().out.splitlines() if " paired, " in x)
        paired = int(line.split()[0])
        assert paired > 300
        assert line.startswith(f"{paired} paired, {paired} identical, 0 beyond tolerance")


@pytest.mark.slow
def test_oriented_triangle_flies_over_mavlink_and_replays_exactly(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = _run(tmp_path, ORIENTED, "--duration-s", "150")
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["stopped"] == "converged"
    assert metrics["formation_error_fraction"] < 0.01
    # The orientation term fixes the size too: the free law settles at 0.92 on JSBSim.
    assert metrics["fitted_scale"] == pytest.approx(1.0, abs=0.01)
    _, orientation, _ = _orientation_deg(out)
    # The free law holds this start rotated by 148 deg.
    assert abs(orientation[-1]) < 2.0
    _replays_exactly(out, 6, capsys)


@pytest.mark.slow
def test_oriented_route_turns_at_both_corners_over_mavlink_and_replays_exactly(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = _run(tmp_path, ROUTE, "--duration-s", "330", "--no-stop-at-convergence")
    times, orientation, relative = _orientation_deg(out)
    # Oriented to each leg before the first corner (~97 s), between the corners (~249 s)
    # and after the second: p turned by 90 deg and then by 135 deg.
    for t in (90.0, 240.0, float(times[-1])):
        k = int(np.argmin(np.abs(times - t)))
        assert abs(orientation[k]) < 2.0, (t, orientation[k])
        assert relative[k] < 0.02, (t, relative[k])
    _replays_exactly(out, 6, capsys)


@pytest.mark.slow
def test_filleted_route_turns_as_one_formation_over_mavlink_and_replays_exactly(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # guidance.corner: fillet: every node turns p along the same arc from its own estimate
    # of the centroid, with the rigid turn's feed-forward; through the 90 deg corner
    # (p turning from ~70 s to ~125 s) the step corner peaks at 64 % on JSBSim; measured
    # here: at most 0.8 % from 75 s to the second corner's start (~168 s).
    out = _run(tmp_path, FILLET, "--duration-s", "200", "--no-stop-at-convergence")
    times, orientation, relative = _orientation_deg(out)
    corner = (times >= 75.0) & (times <= 165.0)
    assert np.max(relative[corner]) < 0.02, np.max(relative[corner])
    assert np.max(np.abs(orientation[corner])) < 3.0
    k = int(np.argmin(np.abs(times - 150.0)))
    assert abs(orientation[k]) < 1.0 and relative[k] < 0.01
    _replays_exactly(out, 6, capsys)


@pytest.mark.slow
def test_shape_changes_fly_over_mavlink_and_replay_exactly(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # Triangle, then a chevron at t = 100 s on each autopilot's clock, then a column of
    # pairs on taking the second leg (~200 s): each held where its stage holds.
    out = _run(tmp_path, SHAPES, "--duration-s", "330")
    tlogs, mission_path = find_flight_logs([out])
    assert mission_path is not None
    mission = load_mission(mission_path)
    assert mission.shape_sequence is not None
    series = evaluate_flight(decode_flight_log(tlogs), mission).series
    for stage, t in ((0, 95.0), (1, 190.0), (2, 320.0)):
        k = int(np.argmin(np.abs(series.autopilot_time_s - t)))
        formation = mission.shape_sequence.stages[stage].formation
        fit = fit_formation(series.poses[k, :, :2], formation, False)
        error = orientation_error_rad(series.poses[k, :, :2], formation, series.directions[k])
        assert fit.relative_error[0] < 0.015, (stage, t, fit.relative_error[0])
        assert abs(np.rad2deg(error[0])) < 1.0, (stage, t, error[0])
    # metrics.json judges the stage in force (the column of pairs at the end), not the
    # first formation, which the column misses by tens of percent.
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["formation_error_fraction"] < 0.015
    triangle = fit_formation(series.poses[-1, :, :2], mission.formation, True)
    assert triangle.relative_error[0] > 0.1
    _replays_exactly(out, 6, capsys)

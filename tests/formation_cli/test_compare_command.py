"""``formation compare`` end to end, in a temporary directory."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from closed_loop.runner import ClosedLoopError
from formation_cli import compare_command
from formation_cli.main import main
from tests.conftest import MISSIONS_DIR

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
FIGURES = (
    "trajectories_unicycle.png",
    "trajectories_jsbsim.png",
    "trajectories_overlay.png",
    "snapshots_jsbsim.png",
    "formation_error.png",
    "commands.png",
    "time_series_jsbsim.png",
    "altitude_bank.png",
)


@pytest.mark.slow
def test_compare_flies_both_and_writes_metrics_histories_and_figures(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level("INFO")
    runs = tmp_path / "runs"
    status = main(
        [
            "compare",
            str(MISSIONS_DIR / "j3cub-triangle.yaml"),
            "--cache-dir",
            str(tmp_path / "cache"),
            "--runs-dir",
            str(runs),
        ]
    )
    out = capsys.readouterr().out
    assert status == 0
    (run_dir,) = runs.iterdir()
    assert run_dir.name.startswith("j3cub-triangle-compare-")
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert metrics["guidance_rate_hz"] == 10.0
    assert metrics["wind"] is None and metrics["wind_overridden"] is False
    uni, jsb = metrics["unicycle"], metrics["jsbsim"]
    assert uni["convergence_time_s"] is not None and jsb["convergence_time_s"] is not None
    assert jsb["convergence_time_s"] > uni["convergence_time_s"]  # the aircraft lag
    assert jsb["formation_error_fraction"] < 0.02
    assert jsb["max_altitude_error_m"] < 5.0
    assert metrics["acceptance"] == {
        "formation_converged": True,
        "altitude_held": True,
        "heading_aligned": True,
        "all_met": True,
    }
    for figure in FIGURES:
        assert (run_dir / figure).read_bytes()[:8] == PNG_MAGIC, figure
    with np.load(run_dir / "histories.npz") as h:
        assert h["jsbsim_poses"].shape == (3001, 6, 3)
        assert h["jsbsim_commanded"].shape == (3001, 6, 2)
        assert h["jsbsim_achieved"].shape == (3001, 6, 2)
        assert h["jsbsim_altitude_error_m"].shape == (3001, 6)
        assert h["unicycle_poses"].shape == (3001, 6, 3)
        np.testing.assert_allclose(
            h["jsbsim_poses"][0, :, :2], h["unicycle_poses"][0, :, :2], atol=0.05
        )
    for row in (
        "converged (<1 % size)",
        "converged (<2 % size)",
        "max |altitude error|",
        "max |bank|",
    ):
        assert row in out
    assert "formation ok, altitude ok, heading ok" in out
    # Progress of the flight: simulated time and formation error every tenth of the run.
    progress = [r.getMessage() for r in caplog.records if "flown" in r.getMessage()]
    assert len(progress) == 11
    assert "flown 150 / 300 s, formation error" in progress[5]


def test_compare_wind_override_short_run_is_recorded_and_exits_1_when_not_converged(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A 20 s run cannot converge: exit 1; the wind given on the command line is used."""
    data = yaml.safe_load((MISSIONS_DIR / "j3cub-triangle.yaml").read_text())
    data["simulation"]["duration_s"] = 20.0
    mission = tmp_path / "short.yaml"
    mission.write_text(yaml.safe_dump(data))
    runs = tmp_path / "runs"
    status = main(
        [
            "compare",
            str(mission),
            "--cache-dir",
            str(tmp_path / "cache"),
            "--runs-dir",
            str(runs),
            "--guidance-rate-hz",
            "5",
            "--wind-north-m-s",
            "-4",
            "--wind-east-m-s",
            "3",
            "--turbulence-severity",
            "2",
        ]
    )
    assert status == 1
    (run_dir,) = runs.iterdir()
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert metrics["wind_overridden"] is True
    assert metrics["wind"]["north_m_s"] == -4.0 and metrics["wind"]["east_m_s"] == 3.0
    assert metrics["wind"]["turbulence_severity"] == 2
    assert metrics["guidance_rate_hz"] == 5.0
    assert metrics["acceptance"]["formation_converged"] is False
    with np.load(run_dir / "histories.npz") as h:
        assert h["jsbsim_times_s"].shape == (101,)  # 20 s at 5 Hz
        wind = h["jsbsim_wind_ned_m_s"]
        assert np.mean(wind[..., 0]) == pytest.approx(-4.0, abs=1.0)
        assert np.std(wind[..., 0]) > 0.1  # turbulence is on
    assert "turbulence severity 2" in capsys.readouterr().out


def test_compare_rejects_a_guidance_rate_that_does_not_divide_120_hz(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    status = main(
        [
            "compare",
            str(MISSIONS_DIR / "j3cub-triangle.yaml"),
            "--cache-dir",
            str(tmp_path),
            "--runs-dir",
            str(tmp_path / "runs"),
            "--guidance-rate-hz",
            "7",
        ]
    )
    assert status == 2
    assert "whole JSBSim steps" in caplog.text
    assert not (tmp_path / "runs").exists()


def test_compare_of_a_kinematic_only_mission_exits_2_naming_the_key(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    status = main(
        [
            "compare",
            str(MISSIONS_DIR / "triangle.yaml"),
            "--cache-dir",
            str(tmp_path),
            "--runs-dir",
            str(tmp_path / "runs"),
        ]
    )
    assert status == 2
    assert "aircraft: missing" in caplog.text


def test_a_diverged_flight_exits_1_and_writes_no_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    def diverge(*_args: object, **_kwargs: object) -> None:
        raise ClosedLoopError("j3cub-triangle.yaml: the flight diverged at t = 12.30 s")

    monkeypatch.setattr(compare_command, "compare_mission", diverge)
    status = main(
        [
            "compare",
            str(MISSIONS_DIR / "j3cub-triangle.yaml"),
            "--cache-dir",
            str(tmp_path),
            "--runs-dir",
            str(tmp_path / "runs"),
        ]
    )
    assert status == 1
    assert "diverged at t = 12.30 s" in caplog.text
    assert not (tmp_path / "runs").exists()

"""``formation design`` and ``formation sim`` end to end, in a temporary directory."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from formation_cli.main import main
from tests.conftest import MISSIONS_DIR


def test_design_prints_gamma_and_writes_the_gains(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cache = tmp_path / "cache"
    status = main(["design", str(MISSIONS_DIR / "grid.yaml"), "--cache-dir", str(cache)])
    out = capsys.readouterr().out
    assert status == 0
    assert "gamma        0.72" in out
    assert "spectrum" in out and "CLARABEL" in out
    files = list(cache.glob("grid-*.json"))
    assert len(files) == 1
    assert json.loads(files[0].read_text())["gamma_per_s"] == pytest.approx(0.7203, abs=1e-3)


def test_sim_writes_metrics_and_figures(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    runs = tmp_path / "runs"
    status = main(
        [
            "sim",
            str(MISSIONS_DIR / "triangle-fixed-scale.yaml"),
            "--cache-dir",
            str(tmp_path / "cache"),
            "--runs-dir",
            str(runs),
        ]
    )
    assert status == 0
    (run_dir,) = runs.iterdir()
    assert run_dir.name.startswith("triangle-fixed-scale-")
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert metrics["formation_error_fraction"] < 0.01
    assert metrics["max_edge_length_error_fraction"] < 0.01
    for figure in ("trajectories.png", "snapshots.png", "time_series.png"):
        assert (run_dir / figure).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "converged (<1 % size)" in capsys.readouterr().out


def test_a_bad_mission_exits_2_with_the_key(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    bad = tmp_path / "bad.yaml"
    shutil.copy(MISSIONS_DIR / "triangle.yaml", bad)
    bad.write_text(bad.read_text().replace("v_min_m_s: 3.0", "v_min_ms: 3.0"))
    assert main(["design", str(bad), "--cache-dir", str(tmp_path)]) == 2
    assert "limits.v_min_m_s: missing" in caplog.text


def test_every_subcommand_has_help(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    assert "design" in out and "sim" in out

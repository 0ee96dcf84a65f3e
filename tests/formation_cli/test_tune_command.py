"""``formation tune`` on the command line: a tiny tune end to end, and bad input refused
before any flight, with the flag or the mission's key named."""

from __future__ import annotations

import logging
from pathlib import Path

import pytest
import yaml

from formation_cli.main import main
from guidance.mission import load_mission
from tests.conftest import MISSIONS_DIR

TRIANGLE = MISSIONS_DIR / "triangle.yaml"  # the paper's: no aircraft section
J3CUB = MISSIONS_DIR / "j3cub-triangle.yaml"


def test_tune_writes_the_tuned_mission_table_and_figure(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = yaml.safe_load(J3CUB.read_text(encoding="utf-8"))
    data["simulation"]["duration_s"] = 120.0
    mission = tmp_path / "short.yaml"
    mission.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    out = tmp_path / "tuned" / "short-tuned.yaml"
    argv = ["tune", str(mission), "--budget", "22", "--starts", "1", "--workers", "0"]
    status = main([*argv, "--out", str(out), "--cache-dir", str(tmp_path / "gains")])
    printed = capsys.readouterr().out
    assert status == 0
    assert "| mission's | 0.08 | 0.02 |" in printed
    assert "| tuned |" in printed
    tuned = load_mission(out)
    assert out.read_text(encoding="utf-8").startswith("# Tuned by `formation tune")
    table = (tmp_path / "tuned" / "short-tuned-search.csv").read_text(encoding="utf-8")
    assert len(table.splitlines()) == 1 + 11  # header, then 3 x 3 grid and 2 refinements
    assert (tmp_path / "tuned" / "short-tuned-search.png").stat().st_size > 10_000
    # Only the tuned keys changed.
    written = yaml.safe_load(out.read_text(encoding="utf-8"))
    for key in ("gain_scale", "turn_gain_rad_per_m"):
        data["guidance"][key] = written["guidance"][key]
    assert written == data
    assert tuned.gain_scale == written["guidance"]["gain_scale"]


@pytest.mark.parametrize(
    ("mission", "extra", "named"),
    [
        (J3CUB, ["--budget", "17", "--starts", "2"], "--budget: 17 flights is too few"),
        (J3CUB, ["--starts", "0"], "--starts: must be >= 1"),
        (J3CUB, ["--workers", "-1"], "--workers: must be >= 0"),
        (TRIANGLE, ["--model", "jsbsim"], "--model jsbsim: "),
        (TRIANGLE, [], "give --lag-speed-s and --lag-turn-rate-s"),
        (J3CUB, ["--model", "jsbsim", "--lag-speed-s", "2"], "--lag-*: only --model unicycle-lag"),
        (J3CUB, ["--lag-turn-rate-s", "-1"], "--lag-turn-rate-s: must be positive"),
        (J3CUB, ["--out", str(J3CUB)], "--out: "),
        (MISSIONS_DIR / "j3cub-triangle-shapes.yaml", [], "shape_sequence"),
    ],
)
def test_bad_input_is_refused_naming_the_flag(
    mission: Path,
    extra: list[str],
    named: str,
    tmp_path: Path,
    caplog: pytest.LogCaptureFixture,
) -> None:
    caplog.set_level(logging.ERROR)
    status = main(["tune", str(mission), "--workers", "0", *extra, "--cache-dir", str(tmp_path)])
    assert status == 2
    assert named in caplog.text
    assert not list(tmp_path.glob("*.json"))  # refused before designing or flying

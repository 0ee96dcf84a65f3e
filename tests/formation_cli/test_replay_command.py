"""``formation replay`` and ``formation report`` on the recorded run tests/data/j3cub-run/.

The run (tests/data/record_run.py): 30 s of simulated time of the J3Cub triangle through
``formation run``, so its metrics.json is the live run's own.
"""

from __future__ import annotations

import json
import logging
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from formation_cli.main import main
from mavlink_bridge.companion.replay import written_by_autopilot
from mavlink_bridge.wire.tlog import scan_tlog

REPO = Path(__file__).resolve().parents[2]
RUN = REPO / "tests" / "data" / "j3cub-run"
CACHE = REPO / ".formation-cache" / "gains"


def _replay_argv(tlog: Path, agent: int, *extra: str) -> list[str]:
    return [
        "--log-level",
        "WARNING",
        "replay",
        str(tlog),
        "--mission",
        str(RUN / "mission.yaml"),
        "--agent",
        str(agent),
        "--cache-dir",
        str(CACHE),
        *extra,
    ]


def test_replay_of_unchanged_code_says_identical_and_exits_0(
    capsys: pytest.CaptureFixture[str],
) -> None:
    status = main(_replay_argv(RUN / "guide" / "guide-agent0.tlog", 0))
    out = capsys.readouterr().out
    assert status == 0
    line = next(x for x in out.splitlines() if " paired, " in x)
    paired = int(line.split()[0])
    assert paired > 300
    assert line.startswith(f"{paired} paired, {paired} identical, 0 beyond tolerance, 0 missing")
    assert "all commands within tolerance" in out


def test_replay_flies_the_gains_beside_the_mission_or_those_given(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    # A run directory's gains.json is what its nodes flew: replay takes it from beside the
    # mission (here a damaged one, refused by name) rather than designing the gains again.
    run = tmp_path / "run"
    shutil.copytree(RUN, run)
    (run / "gains.json").write_text("{", encoding="utf-8")
    argv = _replay_argv(run / "guide" / "guide-agent0.tlog", 0)
    argv[argv.index("--mission") + 1] = str(run / "mission.yaml")
    assert main(argv) == 2
    assert f"{run / 'gains.json'}: cannot read the gains" in caplog.text
    assert main([*argv, "--gains", str(RUN / "gains.json")]) == 0


def test_replay_with_a_changed_gain_exits_1_and_names_the_first_divergence() -> None:
    # A real process, so the exit status is the command's own.
    argv = [
        sys.executable,
        "-m",
        "formation_cli.main",
        *_replay_argv(RUN / "guide" / "guide-agent1.tlog", 1, "--gain-scale-factor", "1.1"),
        "--tolerance-rad",
        "1e-3",
        "--tolerance-m-s",
        "0.05",
    ]
    done = subprocess.run(argv, cwd=REPO, capture_output=True, text=True, timeout=60, check=False)
    assert done.returncode == 1, done.stderr
    lines = done.stdout.splitlines()
    first = next(x for x in lines if x.startswith("first divergence: "))
    assert "SET_ATTITUDE_TARGET at autopilot time " in first
    assert "roll_rad recorded" in first
    roll = next(x for x in lines if "SET_ATTITUDE_TARGET roll_rad:" in x)
    max_diff = float(roll.split("max |diff| ")[1].split()[0])
    assert max_diff > 1e-2


def test_replay_of_a_truncated_log_names_file_and_offset_and_replays_the_rest(
    tmp_path: Path, caplog: pytest.LogCaptureFixture, capsys: pytest.CaptureFixture[str]
) -> None:
    data = (RUN / "guide" / "guide-agent0.tlog").read_bytes()
    truncated = tmp_path / "guide-agent0.tlog"
    # About a third, mid-record (the replay does not compare its answer to the last
    # received packet, whose commands may have been cut off with the rest).
    truncated.write_bytes(data[: len(data) // 3 + 7])
    with caplog.at_level(logging.ERROR, logger="formation_cli.replay_command"):
        status = main(_replay_argv(truncated, 0))
    out = capsys.readouterr().out
    # Readable part identical, but the log was damaged: not a clean pass.
    assert status == 2
    errors = [r.getMessage() for r in caplog.records if r.levelno >= logging.ERROR]
    assert any(f"{truncated}: byte " in e and "truncated" in e for e in errors), errors
    line = next(x for x in out.splitlines() if " paired, " in x)
    paired = int(line.split()[0])
    assert 50 < paired < 200  # a third of the ~390 commands
    assert line.startswith(f"{paired} paired, {paired} identical")


def test_replay_of_an_endpoint_log_says_it_is_the_wrong_log_and_exits_2(
    caplog: pytest.LogCaptureFixture,
) -> None:
    # Issue 15: formation sitl's sysid1.tlog holds the same link seen from the autopilot;
    # replaying it compared commands and exited 1, as if the code had diverged.
    endpoint_log = RUN / "sysid1.tlog"
    with caplog.at_level(logging.ERROR, logger="formation_cli.replay_command"):
        status = main(_replay_argv(endpoint_log, 0))
    assert status == 2
    errors = [r.getMessage() for r in caplog.records if r.levelno >= logging.ERROR]
    assert any(f"{endpoint_log} is the autopilot side's log" in e for e in errors), errors
    assert any("guide-agent<I>.tlog" in e for e in errors), errors


@pytest.mark.parametrize(
    ("log", "system_id", "autopilot_side"),
    [
        ("sysid1.tlog", 1, True),  # formation sitl's log of agent 0's link
        ("sysid2.tlog", 2, True),
        ("guide/guide-agent0.tlog", 1, False),  # the node's log of the same link
        ("guide/guide-agent1.tlog", 2, False),
    ],
)
def test_which_side_wrote_a_log(log: str, system_id: int, autopilot_side: bool) -> None:
    records = [(r.timestamp_us, r.packet) for r in scan_tlog(RUN / log).records]
    assert written_by_autopilot(records, system_id) is autopilot_side


# Tolerances of the report against the live run. Both compute the metrics from the same
# telemetry with the same function (guidance.metrics.mission_run_metrics), but on
# different time grids: the live run from its followers' samples counted from the first
# telemetry, the report on the median telemetry interval (34 ms) from the first instant
# all six logs cover, cut at the live run's duration (--end-s). The 29 s flight has not
# converged, and at its end the formation error still falls by about 0.5 % of itself per
# telemetry interval, so the end-of-window metrics may differ by that much; measured
# differences: formation error 0.4 %, scale 4e-4, size and mean edge 0.1 %, heading
# 0.005 deg, speed error 5e-4 of c. Tolerances are about 3-5x those.
REPORT_TOLERANCES = {
    "formation_error_m": ("rel", 0.02),
    "formation_size_m": ("rel", 0.01),
    "mean_edge_length_m": ("rel", 0.01),
    "fitted_scale": ("abs", 0.005),
    "formation_error_fraction": ("abs", 0.01),
    "max_edge_length_error_fraction": ("abs", 0.005),
    "max_heading_error_deg": ("abs", 0.1),
    "max_speed_error_fraction": ("abs", 0.003),
    "duration_s": ("abs", 0.1),
}


def test_report_from_the_logs_agrees_with_the_live_runs_metrics(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    live = json.loads((RUN / "metrics.json").read_text())
    out = tmp_path / "report"
    argv = ["--log-level", "WARNING", "report", str(RUN), "--out", str(out)]
    status = main([*argv, "--end-s", f"{live['duration_s']:g}"])
    capsys.readouterr()
    assert status in (0, 1)  # 1: not converged, as the live run said
    report = json.loads((out / "metrics.json").read_text())
    assert report["tlog_records"] > 8000 and report["agents"] == 6
    assert live["convergence_time_s"] is None and report["convergence_time_s"] is None
    assert report["mission_hash"] == live["mission_hash"]
    for name, (kind, tolerance) in REPORT_TOLERANCES.items():
        expected = pytest.approx(live[name], **{kind: tolerance})
        assert report[name] == expected, name


def test_report_sees_the_commands_of_a_companion_computer(tmp_path: Path) -> None:
    # Regression: the guidance node shares its autopilot's system id (component 191, the
    # onboard computer), and the decoder used to drop every command whose target system was
    # its sender's, so a `formation run` log reported no commands at all.
    out = tmp_path / "report"
    main(["--log-level", "WARNING", "report", str(RUN), "--out", str(out)])
    report = json.loads((out / "metrics.json").read_text())
    assert report["steered_fraction"] > 0.9
    assert report["turn_rate_tracking_rms_rad_s"] is not None
    assert report["turn_rate_tracking_rms_rad_s"] < 0.05
